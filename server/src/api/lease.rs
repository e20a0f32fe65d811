//! The operator lease (docs/api.md, "The operator lease"), after Boston Dynamics Spot's: many
//! watchers, one commander. Pure logic on time passed in (`now_s`, the loop's clock); the
//! [`super::AppState`] keeps one behind a lock and publishes each [`Change`] as a `lease` event.
//!
//! A client acquires the free lease under a name and gets a [`LeaseId`] of 128 bits from the OS
//! random source; motion and mode commands must carry it (gate 8). Every command carrying it and
//! every retain keeps it alive; after `[safety] lease_timeout_ms` without one it is stale and
//! freed. The teleop watchdog (`[safety] teleop_watchdog_ms`, shorter by validation) has then
//! already ended any teleop stream, since its goals needed the lease; a planned move runs to its
//! end. Another client may take the lease by force; the event names who lost it to whom.

use pneumarm::protocol::{LeaseGrant, LeaseInfo, LeaseReason};

/// Longest client name, characters.
pub const CLIENT_NAME_MAX_CHARS: usize = 64;

/// A lease's id: 128 bits from the OS random source, on the wire as 32 lower-case hex digits,
/// compared in constant time.
#[derive(Clone, Copy)]
pub struct LeaseId([u8; 16]);

impl std::fmt::Debug for LeaseId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never in logs.
        f.write_str("LeaseId(..)")
    }
}

impl LeaseId {
    /// A new id from the OS random source.
    pub fn random() -> Result<Self, getrandom::Error> {
        let mut b = [0u8; 16];
        getrandom::fill(&mut b)?;
        Ok(Self(b))
    }

    /// The id of `bytes` (tests).
    pub fn from_bytes(bytes: [u8; 16]) -> Self {
        Self(bytes)
    }

    /// The wire form: 32 lower-case hex digits.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Parses 32 hex digits (either case); `None` for anything else.
    pub fn parse(s: &str) -> Option<Self> {
        let s = s.trim().as_bytes();
        if s.len() != 32 {
            return None;
        }
        let mut b = [0u8; 16];
        for (i, pair) in s.chunks(2).enumerate() {
            let hex = std::str::from_utf8(pair).ok()?;
            b[i] = u8::from_str_radix(hex, 16).ok()?;
        }
        Some(Self(b))
    }

    /// Equality whose time does not depend on where the ids differ.
    pub fn ct_eq(&self, other: &Self) -> bool {
        let diff = self
            .0
            .iter()
            .zip(other.0.iter())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b));
        std::hint::black_box(diff) == 0
    }
}

/// The characters a client name may hold besides letters and digits. The name is shown to every
/// other operator as the holder: no control or format characters (a right-to-left override would
/// make one name read as another), no markup.
pub const CLIENT_NAME_PUNCTUATION: &str = " -_.:@()#+/";

/// Whether `name` may name a holder: 1 to [`CLIENT_NAME_MAX_CHARS`] characters, each a letter, a
/// digit or one of [`CLIENT_NAME_PUNCTUATION`], not only spaces.
pub fn valid_client_name(name: &str) -> bool {
    let n = name.chars().count();
    (1..=CLIENT_NAME_MAX_CHARS).contains(&n)
        && name
            .chars()
            .all(|c| c.is_alphanumeric() || CLIENT_NAME_PUNCTUATION.contains(c))
        && !name.trim().is_empty()
}

/// A change of holder, published as a `lease` event.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Change {
    /// The holder now (`None`: free).
    pub holder: Option<String>,
    /// The holder before.
    pub previous: Option<String>,
    /// Why.
    pub reason: LeaseReason,
}

/// Why a lease-carrying request is refused.
#[derive(Debug, Clone, PartialEq)]
pub enum Refused {
    /// The lease is held by someone else: who and since when (acquire).
    Held(LeaseInfo),
    /// The id given is not the current lease (missing, stale, taken, released): the holder
    /// now, if any.
    NotHolder(LeaseInfo),
}

#[derive(Debug, Clone)]
struct Held {
    id: LeaseId,
    holder: String,
    since_s: f64,
    last_s: f64,
    /// Requests carrying it whose answer is not out yet ([`Lease::begin`]).
    in_flight: u32,
}

impl Held {
    /// Unused for longer than `timeout_s` with no request of its own still being answered.
    fn stale(&self, now_s: f64, timeout_s: f64) -> bool {
        self.in_flight == 0 && now_s - self.last_s > timeout_s
    }
}

/// The one operator lease of a server.
#[derive(Debug, Clone)]
pub struct Lease {
    timeout_s: f64,
    held: Option<Held>,
    epoch: u64,
}

impl Lease {
    /// A free lease that goes stale `timeout_s` after its last use.
    pub fn new(timeout_s: f64) -> Self {
        Self {
            timeout_s,
            held: None,
            epoch: 0,
        }
    }

    /// How long a lease lives without a use, s.
    pub fn timeout_s(&self) -> f64 {
        self.timeout_s
    }

    /// Frees a lease unused for longer than the timeout: the change, if it was.
    pub fn expire(&mut self, now_s: f64) -> Option<Change> {
        let stale = self
            .held
            .as_ref()
            .is_some_and(|h| h.stale(now_s, self.timeout_s));
        if !stale {
            return None;
        }
        let previous = self.held.take().map(|h| h.holder);
        Some(Change {
            holder: None,
            previous,
            reason: LeaseReason::Expired,
        })
    }

    /// Who holds it now (stale leases freed first: the changes that made).
    pub fn info(&mut self, now_s: f64) -> (LeaseInfo, Option<Change>) {
        let expired = self.expire(now_s);
        (self.info_now(now_s), expired)
    }

    fn info_now(&self, now_s: f64) -> LeaseInfo {
        match &self.held {
            None => LeaseInfo {
                epoch: self.epoch,
                ..LeaseInfo::default()
            },
            Some(h) => LeaseInfo {
                holder: Some(h.holder.clone()),
                since_s: Some(h.since_s),
                epoch: self.epoch,
                // A request still being answered holds it whole.
                expires_s: Some(if h.in_flight > 0 {
                    self.timeout_s
                } else {
                    (h.last_s + self.timeout_s - now_s).max(0.0)
                }),
            },
        }
    }

    /// The holder's name now, without freeing a stale lease (for states between checks).
    pub fn holder(&self, now_s: f64) -> Option<&str> {
        self.held
            .as_ref()
            .filter(|h| !h.stale(now_s, self.timeout_s))
            .map(|h| h.holder.as_str())
    }

    fn grant(&mut self, client: &str, id: LeaseId, now_s: f64) -> LeaseGrant {
        self.epoch += 1;
        self.held = Some(Held {
            id,
            holder: client.to_owned(),
            since_s: now_s,
            last_s: now_s,
            in_flight: 0,
        });
        LeaseGrant {
            lease_id: id.to_hex(),
            epoch: self.epoch,
            holder: client.to_owned(),
            expires_s: self.timeout_s,
        }
    }

    /// Acquires the lease for `client` under `id` if it is free (or stale); else who holds it.
    /// The changes: a stale lease freed, then the grant.
    pub fn acquire(
        &mut self,
        client: &str,
        id: LeaseId,
        now_s: f64,
    ) -> Result<(LeaseGrant, Vec<Change>), Refused> {
        let mut changes: Vec<Change> = self.expire(now_s).into_iter().collect();
        if self.held.is_some() {
            return Err(Refused::Held(self.info_now(now_s)));
        }
        let grant = self.grant(client, id, now_s);
        changes.push(Change {
            holder: Some(client.to_owned()),
            previous: None,
            reason: LeaseReason::Acquired,
        });
        Ok((grant, changes))
    }

    /// Takes the lease for `client` under `id`, from its holder if there is one.
    pub fn take(&mut self, client: &str, id: LeaseId, now_s: f64) -> (LeaseGrant, Vec<Change>) {
        let mut changes: Vec<Change> = self.expire(now_s).into_iter().collect();
        let previous = self.held.take().map(|h| h.holder);
        let reason = if previous.is_some() {
            LeaseReason::Taken
        } else {
            LeaseReason::Acquired
        };
        let grant = self.grant(client, id, now_s);
        changes.push(Change {
            holder: Some(client.to_owned()),
            previous,
            reason,
        });
        (grant, changes)
    }

    /// Whether `id` is the current, live lease; if so it is kept alive from `now_s`. The changes:
    /// a stale lease freed.
    pub fn retain(
        &mut self,
        id: Option<&LeaseId>,
        now_s: f64,
    ) -> (Result<LeaseInfo, Refused>, Option<Change>) {
        let expired = self.expire(now_s);
        let r = match (&mut self.held, id) {
            (Some(h), Some(id)) if h.id.ct_eq(id) => {
                h.last_s = now_s;
                Ok(self.info_now(now_s))
            }
            _ => Err(Refused::NotHolder(self.info_now(now_s))),
        };
        (r, expired)
    }

    /// [`Lease::retain`] for a request that is answered later: until its [`Lease::end`] the
    /// lease cannot go stale, so a command that takes long (a far goal's first workspace)
    /// never outlives the lease it carried.
    pub fn begin(
        &mut self,
        id: Option<&LeaseId>,
        now_s: f64,
    ) -> (Result<LeaseInfo, Refused>, Option<Change>) {
        let (r, expired) = self.retain(id, now_s);
        if r.is_ok()
            && let Some(h) = &mut self.held
        {
            h.in_flight += 1;
        }
        (r, expired)
    }

    /// The answer to a request of [`Lease::begin`] is out: the lease is kept alive from `now_s`
    /// if it is still `id` (a take-over or release in between leaves the new state alone).
    pub fn end(&mut self, id: &LeaseId, now_s: f64) {
        if let Some(h) = &mut self.held
            && h.id.ct_eq(id)
        {
            h.in_flight = h.in_flight.saturating_sub(1);
            h.last_s = now_s;
        }
    }

    /// Returns the lease `id` (its holder leaves): the change, or a refusal if `id` is not the
    /// current lease.
    pub fn release(
        &mut self,
        id: Option<&LeaseId>,
        reason: LeaseReason,
        now_s: f64,
    ) -> Result<Vec<Change>, Refused> {
        let mut changes: Vec<Change> = self.expire(now_s).into_iter().collect();
        match &self.held {
            Some(h) if id.is_some_and(|id| h.id.ct_eq(id)) => {
                let previous = self.held.take().map(|h| h.holder);
                changes.push(Change {
                    holder: None,
                    previous,
                    reason,
                });
                Ok(changes)
            }
            _ => Err(Refused::NotHolder(self.info_now(now_s))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(k: u8) -> LeaseId {
        LeaseId::from_bytes([k; 16])
    }

    /// A fake clock: seconds advanced by hand.
    struct Clock(f64);

    impl Clock {
        fn now(&self) -> f64 {
            self.0
        }
        fn advance(&mut self, dt_s: f64) -> f64 {
            self.0 += dt_s;
            self.0
        }
    }

    #[test]
    fn ids_are_random_hex_and_compare_whole() {
        let a = LeaseId::random().unwrap();
        let b = LeaseId::random().unwrap();
        assert!(!a.ct_eq(&b), "two draws of 128 bits differ");
        let hex = a.to_hex();
        assert_eq!(hex.len(), 32);
        assert!(LeaseId::parse(&hex).unwrap().ct_eq(&a));
        assert!(LeaseId::parse(&hex.to_uppercase()).unwrap().ct_eq(&a));
        for bad in ["", "00", &hex[..31], &format!("{hex}0"), &"zz".repeat(16)] {
            assert!(LeaseId::parse(bad).is_none(), "{bad}");
        }
        let mut one_off = [7u8; 16];
        one_off[15] = 8;
        assert!(!id(7).ct_eq(&LeaseId::from_bytes(one_off)));
        assert_eq!(format!("{a:?}"), "LeaseId(..)", "never printed");
    }

    #[test]
    fn client_names_are_short_and_plain() {
        for good in [
            "console",
            "console-3fa2",
            "Élodie (bench 2)",
            "ops@lab:1",
            &"x".repeat(64),
        ] {
            assert!(valid_client_name(good), "{good:?}");
        }
        for bad in [
            "",
            "   ",
            "a\nb",
            &"x".repeat(65),
            "evil\u{202e}elosnoc",
            "<b>console</b>",
            "a\u{200b}b",
        ] {
            assert!(!valid_client_name(bad), "{bad:?}");
        }
    }

    #[test]
    fn one_holder_at_a_time_and_the_second_is_told_who() {
        let mut c = Clock(10.0);
        let mut l = Lease::new(2.0);
        let (g, ch) = l.acquire("alice", id(1), c.now()).unwrap();
        assert_eq!((g.epoch, g.holder.as_str(), g.expires_s), (1, "alice", 2.0));
        assert_eq!(g.lease_id, id(1).to_hex());
        assert_eq!(
            ch,
            vec![Change {
                holder: Some("alice".into()),
                previous: None,
                reason: LeaseReason::Acquired
            }]
        );
        c.advance(0.5);
        match l.acquire("bob", id(2), c.now()) {
            Err(Refused::Held(info)) => {
                assert_eq!(info.holder.as_deref(), Some("alice"));
                assert_eq!(info.since_s, Some(10.0));
                assert_eq!(info.epoch, 1);
                assert!((info.expires_s.unwrap() - 1.5).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(l.holder(c.now()), Some("alice"));
    }

    #[test]
    fn use_keeps_it_alive_and_silence_frees_it() {
        let mut c = Clock(0.0);
        let mut l = Lease::new(2.0);
        l.acquire("alice", id(1), c.now()).unwrap();
        // Retained every 1.5 s: alive at 6 s.
        for _ in 0..4 {
            let (r, expired) = l.retain(Some(&id(1)), c.advance(1.5));
            assert!(r.is_ok() && expired.is_none());
        }
        // A wrong id does not keep it alive.
        assert!(matches!(
            l.retain(Some(&id(9)), c.advance(1.0)).0,
            Err(Refused::NotHolder(_))
        ));
        assert!(matches!(
            l.retain(None, c.now()).0,
            Err(Refused::NotHolder(_))
        ));
        // 2 s exactly is still alive; beyond it is stale and freed once.
        assert!(l.expire(c.advance(1.0)).is_none());
        assert_eq!(l.holder(c.now()), Some("alice"));
        assert_eq!(l.holder(c.now() + 0.001), None);
        let ch = l.expire(c.advance(0.001)).unwrap();
        assert_eq!(
            ch,
            Change {
                holder: None,
                previous: Some("alice".into()),
                reason: LeaseReason::Expired
            }
        );
        assert!(l.expire(c.now()).is_none());
        let (r, _) = l.retain(Some(&id(1)), c.now());
        assert!(matches!(r, Err(Refused::NotHolder(ref i)) if i.holder.is_none()));
        // Free again: the next client acquires, under a new epoch.
        let (g, _) = l.acquire("bob", id(2), c.advance(5.0)).unwrap();
        assert_eq!(g.epoch, 2);
    }

    #[test]
    fn a_request_being_answered_keeps_its_lease_and_its_answer_retains_it() {
        let mut c = Clock(0.0);
        let mut l = Lease::new(2.0);
        l.acquire("alice", id(1), c.now()).unwrap();
        // Two requests carry it; the first takes 5 s to answer.
        assert!(l.begin(Some(&id(1)), c.advance(0.5)).0.is_ok());
        assert!(l.begin(Some(&id(1)), c.now()).0.is_ok());
        l.end(&id(1), c.advance(0.1));
        assert!(l.expire(c.advance(4.4)).is_none());
        assert_eq!(l.holder(c.now()), Some("alice"));
        assert_eq!(l.info(c.now()).0.expires_s, Some(2.0));
        // Its answer at 5 s keeps it alive 2 s from then, and no longer.
        l.end(&id(1), c.now());
        assert!(l.expire(c.advance(2.0)).is_none());
        assert!(l.expire(c.advance(0.001)).is_some());
        // A wrong id neither counts nor keeps it; an end for a lease taken meanwhile is ignored.
        l.acquire("bob", id(2), c.now()).unwrap();
        assert!(l.begin(Some(&id(9)), c.now()).0.is_err());
        assert!(l.begin(Some(&id(2)), c.now()).0.is_ok());
        l.take("carol", id(3), c.advance(0.1));
        l.end(&id(2), c.advance(0.1));
        assert!(
            l.expire(c.advance(2.1)).is_some(),
            "carol's lease carries no request"
        );
    }

    #[test]
    fn a_stale_lease_is_freed_before_the_next_acquire() {
        let mut c = Clock(0.0);
        let mut l = Lease::new(2.0);
        l.acquire("alice", id(1), c.now()).unwrap();
        let (g, ch) = l.acquire("bob", id(2), c.advance(3.0)).unwrap();
        assert_eq!(g.holder, "bob");
        let reasons: Vec<_> = ch.iter().map(|c| c.reason).collect();
        assert_eq!(reasons, [LeaseReason::Expired, LeaseReason::Acquired]);
        assert_eq!(ch[0].previous.as_deref(), Some("alice"));
        assert_eq!(ch[1].previous, None);
    }

    #[test]
    fn take_names_who_lost_it_to_whom_and_the_old_id_stops_working() {
        let mut c = Clock(0.0);
        let mut l = Lease::new(2.0);
        l.acquire("alice", id(1), c.now()).unwrap();
        let (g, ch) = l.take("bob", id(2), c.advance(0.5));
        assert_eq!((g.epoch, g.holder.as_str()), (2, "bob"));
        assert_eq!(
            ch,
            vec![Change {
                holder: Some("bob".into()),
                previous: Some("alice".into()),
                reason: LeaseReason::Taken
            }]
        );
        let (r, _) = l.retain(Some(&id(1)), c.now());
        assert!(matches!(r, Err(Refused::NotHolder(ref i)) if i.holder.as_deref() == Some("bob")));
        assert!(l.retain(Some(&id(2)), c.now()).0.is_ok());
        // Taking a free lease is acquiring it.
        let mut free = Lease::new(2.0);
        let (_, ch) = free.take("carol", id(3), 0.0);
        assert_eq!(ch[0].reason, LeaseReason::Acquired);
    }

    #[test]
    fn only_the_holder_releases() {
        let mut l = Lease::new(2.0);
        l.acquire("alice", id(1), 0.0).unwrap();
        assert!(matches!(
            l.release(Some(&id(2)), LeaseReason::Released, 0.1),
            Err(Refused::NotHolder(_))
        ));
        assert!(matches!(
            l.release(None, LeaseReason::Released, 0.1),
            Err(Refused::NotHolder(_))
        ));
        let ch = l
            .release(Some(&id(1)), LeaseReason::Disconnected, 0.2)
            .unwrap();
        assert_eq!(
            ch,
            vec![Change {
                holder: None,
                previous: Some("alice".into()),
                reason: LeaseReason::Disconnected
            }]
        );
        let (info, _) = l.info(0.3);
        assert_eq!((info.holder, info.epoch, info.since_s), (None, 1, None));
        assert!(l.release(Some(&id(1)), LeaseReason::Released, 0.4).is_err());
    }
}
