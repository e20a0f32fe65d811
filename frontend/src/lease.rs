//! The operator lease as the console sees it (docs/api.md, "The operator lease"): who holds it,
//! whether this console does, when to keep it alive, and what a motion or mode command must do
//! first. Pure: the console feeds it server messages and the time.

use pneumarm::protocol::{ClientMsg, LeaseReason, ServerMsg};

/// How often the console keeps its lease alive while it is open and visible, s (the server's
/// lease goes stale after `[safety] lease_timeout_ms`, 2 s by default). A browser timer sends
/// these retains, not the frame loop: a page whose frames are throttled or stalled (an
/// unfocused tab, a busy GPU) still keeps control while it is visible.
pub const RETAIN_PERIOD_S: f64 = 0.5;

/// The message id the keep-alive retains carry: never a command's (those count from 1), so
/// their answers are told apart and a refused one is handled quietly.
pub const KEEPALIVE_ID: u64 = 0;

/// The keep-alive a browser timer sends every [`RETAIN_PERIOD_S`]: a `lease_retain` while this
/// console holds a lease and its page is visible (a hidden page lets it go stale), else nothing.
pub fn keepalive(holds: bool, visible: bool) -> Option<ClientMsg> {
    (holds && visible).then_some(ClientMsg::LeaseRetain {
        id: Some(KEEPALIVE_ID),
    })
}

/// The lease id a server message grants, read as it arrives rather than in the next frame: the
/// keep-alive starts at once, however late that frame comes (a throttled page may draw once a
/// second, and the lease goes stale 2 s after its grant). Only a `lease_granted` is decoded.
pub fn granted_id(text: &str) -> Option<String> {
    if !text.contains("lease_granted") {
        return None;
    }
    match ServerMsg::from_json(text).ok()? {
        ServerMsg::LeaseGranted { lease_id, .. } => Some(lease_id),
        _ => None,
    }
}

/// What the operator is told when the server freed this console's lease as stale.
pub const LEASE_WENT_STALE: &str =
    "control lost: the lease went stale (the next command takes it again)";

/// What a motion or mode command needs before it goes out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Gate {
    /// This console holds the lease (or has asked for it just before): send.
    Send,
    /// The lease is free: acquire it first, then send.
    AcquireFirst,
    /// Another client holds it: not sent; the operator may take control.
    HeldBy(String),
}

/// The lease, from this console's side.
#[derive(Debug, Clone, Default)]
pub struct LeaseView {
    /// The id of the lease this console holds (for `X-Pneumarm-Lease` on REST).
    id: Option<String>,
    /// A `lease_acquire` or `lease_take` is out.
    asked: bool,
    /// Who holds it, as the server last said (state or event).
    holder: Option<String>,
    /// The name this console held its lease as, when a refused keep-alive ended it before the
    /// `lease` event that says why arrived.
    lost: Option<String>,
}

impl LeaseView {
    /// Whether this console holds the lease.
    pub fn holds(&self) -> bool {
        self.id.is_some()
    }

    /// The id of this console's lease.
    pub fn id(&self) -> Option<&str> {
        self.id.as_deref()
    }

    /// Who holds the lease, as the server last said.
    pub fn holder(&self) -> Option<&str> {
        self.holder.as_deref()
    }

    /// Whether a `lease_acquire` or `lease_take` is out.
    pub fn pending(&self) -> bool {
        self.asked
    }

    /// Whether another client holds it: the console is read-only but for E-STOP and Stop.
    pub fn watching(&self) -> bool {
        !self.holds() && !self.asked && self.holder.is_some()
    }

    /// What a motion or mode command must do first; an acquisition counts as asked.
    pub fn gate(&mut self) -> Gate {
        if self.holds() || self.asked {
            return Gate::Send;
        }
        match &self.holder {
            Some(h) => Gate::HeldBy(h.clone()),
            None => {
                self.asked = true;
                Gate::AcquireFirst
            }
        }
    }

    /// The operator asked to take control: a `lease_take` goes out.
    pub fn take(&mut self) {
        self.asked = true;
    }

    /// The server granted this console the lease `id`, as `holder`.
    pub fn granted(&mut self, id: String, holder: String) {
        self.id = Some(id);
        self.holder = Some(holder);
        self.asked = false;
        self.lost = None;
    }

    /// The server refused a keep-alive (`lease_required`): this console holds none. Nothing to
    /// tell yet: the `lease` event that ended the lease says why (taken, or stale), and it may
    /// arrive after the refusal (the event passes the control loop and the event relay on its
    /// way, the refusal is answered at once), so [`LeaseView::changed`] still counts it as lost.
    pub fn keepalive_refused(&mut self) {
        if self.holds() {
            self.lost.clone_from(&self.holder);
        }
        self.id = None;
        self.asked = false;
    }

    /// The server refused a lease message or a command for the lease (`lease_held`,
    /// `lease_required`): this console holds none.
    pub fn refused(&mut self) {
        self.id = None;
        self.asked = false;
    }

    /// This console returned its lease (a `lease_release` goes out).
    pub fn released(&mut self) {
        self.id = None;
        self.asked = false;
    }

    /// The holder a state shows (between events).
    pub fn holder_seen(&mut self, holder: Option<String>) {
        if !self.holds() {
            self.holder = holder;
        }
    }

    /// A `lease` event: the new holder; what to tell the operator when this console lost it.
    pub fn changed(
        &mut self,
        holder: Option<String>,
        previous: Option<&str>,
        reason: LeaseReason,
    ) -> Option<String> {
        let mine = if self.holds() {
            self.holder.as_deref()
        } else {
            self.lost.as_deref()
        };
        let lost = mine.is_some()
            && previous == mine
            && matches!(reason, LeaseReason::Taken | LeaseReason::Expired);
        self.holder = holder.clone();
        if !lost {
            return None;
        }
        self.id = None;
        self.lost = None;
        Some(match (reason, holder) {
            (LeaseReason::Taken, Some(h)) => {
                format!("{h} took control: watching (Take control to command)")
            }
            _ => LEASE_WENT_STALE.into(),
        })
    }

    /// The socket closed: the server returned the lease with it.
    pub fn link_lost(&mut self) {
        self.id = None;
        self.asked = false;
        self.holder = None;
        self.lost = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_free_lease_is_acquired_by_the_first_command() {
        let mut l = LeaseView::default();
        assert!(!l.watching());
        assert_eq!(l.gate(), Gate::AcquireFirst);
        // Commands right after it go out behind the acquisition.
        assert_eq!(l.gate(), Gate::Send);
        l.granted("ab".repeat(16), "console".into());
        assert!(l.holds() && !l.watching());
        assert_eq!(l.id(), Some("ab".repeat(16).as_str()));
    }

    #[test]
    fn a_grant_is_read_from_the_text_and_nothing_else_is() {
        let grant = ServerMsg::LeaseGranted {
            id: Some(1),
            lease_id: "ab".repeat(16),
            epoch: 1,
            holder: "console".into(),
            expires_s: 2.0,
        };
        assert_eq!(granted_id(&grant.to_json()), Some("ab".repeat(16)));
        // A state or an event that merely names the message type is not a grant.
        let ack = ServerMsg::Ack {
            id: Some(2),
            goal_m: None,
            clamped: None,
            applied_time_s: None,
        };
        assert_eq!(granted_id(&ack.to_json()), None);
        assert_eq!(granted_id(r#"{"type":"lease_granted""#), None);
    }

    #[test]
    fn the_keepalive_goes_out_only_for_a_held_lease_on_a_visible_page() {
        let retain = ClientMsg::LeaseRetain {
            id: Some(KEEPALIVE_ID),
        };
        assert_eq!(keepalive(true, true), Some(retain));
        // Hidden: no retains (the lease goes stale and is freed); none without a lease.
        assert_eq!(keepalive(true, false), None);
        assert_eq!(keepalive(false, true), None);
    }

    #[test]
    fn another_holder_makes_the_console_a_watcher_until_it_takes_control() {
        let mut l = LeaseView::default();
        l.holder_seen(Some("script".into()));
        assert!(l.watching());
        assert_eq!(l.gate(), Gate::HeldBy("script".into()));
        l.take();
        assert!(!l.watching());
        assert_eq!(l.gate(), Gate::Send);
        l.granted("cd".repeat(16), "console".into());
        // The state still shows the old holder for a moment: ours stands.
        l.holder_seen(Some("script".into()));
        assert_eq!(l.holder(), Some("console"));
        // The script takes it back: the console says so and watches.
        let said = l.changed(Some("script".into()), Some("console"), LeaseReason::Taken);
        assert!(said.unwrap().contains("script took control"));
        assert!(l.watching() && !l.holds());
        // It goes stale at the script: free again, the next command acquires it.
        assert_eq!(l.changed(None, Some("script"), LeaseReason::Expired), None);
        assert_eq!(l.gate(), Gate::AcquireFirst);
    }

    #[test]
    fn a_keepalive_refused_before_the_lease_event_leaves_the_event_to_say_why() {
        for (holder, reason, says) in [
            (Some("script"), LeaseReason::Taken, "script took control"),
            (None, LeaseReason::Expired, LEASE_WENT_STALE),
        ] {
            let mut l = LeaseView::default();
            l.granted("ab".repeat(16), "console".into());
            l.keepalive_refused();
            assert!(!l.holds());
            // The state shows the new holder before the event comes.
            l.holder_seen(holder.map(String::from));
            let said = l.changed(holder.map(String::from), Some("console"), reason);
            assert!(
                said.as_deref().is_some_and(|t| t.contains(says)),
                "{said:?}"
            );
            // Said once: a later event about the same lease is not this console's loss.
            assert_eq!(l.changed(None, Some("console"), LeaseReason::Expired), None);
        }
        // A keep-alive refused after the event: the event said it, the refusal adds nothing.
        let mut l = LeaseView::default();
        l.granted("ab".repeat(16), "console".into());
        assert!(
            l.changed(Some("script".into()), Some("console"), LeaseReason::Taken)
                .is_some()
        );
        l.keepalive_refused();
        assert_eq!(
            l.changed(Some("b".into()), Some("script"), LeaseReason::Taken),
            None
        );
    }

    #[test]
    fn refusals_and_a_lost_link_drop_the_lease() {
        let mut l = LeaseView::default();
        assert_eq!(l.gate(), Gate::AcquireFirst);
        l.refused();
        assert!(!l.holds());
        l.granted("ef".repeat(16), "console".into());
        l.link_lost();
        assert!(!l.holds() && l.holder().is_none());
        l.granted("ef".repeat(16), "console".into());
        l.released();
        assert!(!l.holds());
        assert_eq!(keepalive(l.holds(), true), None);
    }
}
