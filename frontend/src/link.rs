//! The WebSocket link as a state machine over a passed-in clock (s): when to (re)connect, with
//! what back-off, when a silent link counts as stale or dead, and the ping/pong latency.
//! The browser glue owns the socket and reports what happens; this decides what to do next.

use pneumarm::protocol::{ClientMsg, Token};

/// First reconnect delay, s.
pub const BACKOFF_FIRST_S: f64 = 0.25;
/// Longest reconnect delay, s.
pub const BACKOFF_MAX_S: f64 = 5.0;
/// A socket that has not opened after this long is given up and retried, s.
pub const CONNECT_TIMEOUT_S: f64 = 5.0;
/// Data older than this is shown as stale, s.
pub const STALE_AFTER_S: f64 = 1.0;
/// An open link with no message for this long is closed and retried, s.
pub const DEAD_AFTER_S: f64 = 5.0;
/// Ping spacing, s.
pub const PING_INTERVAL_S: f64 = 1.0;
/// State rate the console subscribes to, Hz.
pub const SUBSCRIBE_RATE_HZ: f64 = 30.0;

/// Where the link is.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// A socket is being opened.
    Connecting {
        /// When the attempt started, s.
        since_s: f64,
    },
    /// The socket is open.
    Open {
        /// When it opened, s.
        since_s: f64,
    },
    /// No socket; the next attempt is due at `retry_at_s`.
    Down {
        /// When to try again, s.
        retry_at_s: f64,
        /// Why the link went down, for the banner.
        reason: String,
    },
}

/// What the glue should do with the socket now.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing.
    None,
    /// Open a new socket (then call [`Link::connecting`]).
    Connect,
    /// Close the current socket (it timed out or went silent); the link is now down.
    Close,
}

/// The link state machine.
#[derive(Debug, Clone)]
pub struct Link {
    phase: Phase,
    failures: u32,
    last_msg_s: Option<f64>,
    last_state_s: Option<f64>,
    next_ping_id: u64,
    ping_out: Option<(u64, f64)>,
    last_ping_s: f64,
    latency_s: Option<f64>,
    connects: u32,
    /// The server's token, sent first on every connection (the `/ws` URL never carries it).
    token: Option<Token>,
}

impl Default for Link {
    fn default() -> Self {
        Self::new()
    }
}

impl Link {
    /// A link that wants to connect at once.
    pub fn new() -> Self {
        Self {
            phase: Phase::Down {
                retry_at_s: f64::NEG_INFINITY,
                reason: "not connected yet".into(),
            },
            failures: 0,
            last_msg_s: None,
            last_state_s: None,
            next_ping_id: 1,
            ping_out: None,
            last_ping_s: f64::NEG_INFINITY,
            latency_s: None,
            connects: 0,
            token: None,
        }
    }

    /// A link that authenticates every connection with `token` (the page's `#token=`) first.
    pub fn with_token(token: Option<Token>) -> Self {
        Self {
            token,
            ..Self::new()
        }
    }

    /// The current phase.
    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// True while the socket is open.
    pub fn is_open(&self) -> bool {
        matches!(self.phase, Phase::Open { .. })
    }

    /// Consecutive failed attempts since the last good connection.
    pub fn failures(&self) -> u32 {
        self.failures
    }

    /// How many times the socket has opened.
    pub fn connects(&self) -> u32 {
        self.connects
    }

    /// The reconnect delay after `failures` consecutive failures: doubling from
    /// [`BACKOFF_FIRST_S`], capped at [`BACKOFF_MAX_S`].
    pub fn backoff_s(failures: u32) -> f64 {
        let doublings = failures.saturating_sub(1).min(30);
        (BACKOFF_FIRST_S * f64::from(1u32 << doublings)).min(BACKOFF_MAX_S)
    }

    /// Called every frame: what to do with the socket.
    pub fn poll(&mut self, now_s: f64) -> Action {
        match &self.phase {
            Phase::Down { retry_at_s, .. } if now_s >= *retry_at_s => Action::Connect,
            Phase::Connecting { since_s } if now_s - since_s > CONNECT_TIMEOUT_S => {
                self.fail(now_s, "the server did not answer");
                Action::Close
            }
            Phase::Open { since_s } => {
                let heard_s = self.last_msg_s.unwrap_or(*since_s).max(*since_s);
                if now_s - heard_s > DEAD_AFTER_S {
                    self.fail(now_s, "the server went silent");
                    Action::Close
                } else {
                    Action::None
                }
            }
            _ => Action::None,
        }
    }

    /// The glue opened a socket.
    pub fn connecting(&mut self, now_s: f64) {
        self.phase = Phase::Connecting { since_s: now_s };
    }

    /// The socket opened: returns what to send first (the token's `auth`, if there is one, then
    /// the subscription), so that a reconnect authenticates and re-subscribes by itself.
    pub fn opened(&mut self, now_s: f64) -> Vec<ClientMsg> {
        self.phase = Phase::Open { since_s: now_s };
        self.connects += 1;
        self.ping_out = None;
        self.last_ping_s = f64::NEG_INFINITY;
        let auth = self
            .token
            .clone()
            .map(|token| ClientMsg::Auth { token, id: None });
        auth.into_iter()
            .chain([ClientMsg::Subscribe {
                rate_hz: SUBSCRIBE_RATE_HZ,
            }])
            .collect()
    }

    /// The socket closed or failed; schedules the next attempt with back-off.
    pub fn closed(&mut self, now_s: f64, reason: &str) {
        // A close while already down (e.g. the error and close events of one failure) counts once.
        if !matches!(self.phase, Phase::Down { .. }) {
            self.fail(now_s, reason);
        }
    }

    fn fail(&mut self, now_s: f64, reason: &str) {
        self.failures = self.failures.saturating_add(1);
        self.ping_out = None;
        self.phase = Phase::Down {
            retry_at_s: now_s + Self::backoff_s(self.failures),
            reason: reason.to_string(),
        };
    }

    /// Any message arrived. A message proves the connection good, so the back-off starts over.
    pub fn message(&mut self, now_s: f64) {
        self.last_msg_s = Some(now_s);
        self.failures = 0;
    }

    /// A state message arrived.
    pub fn state(&mut self, now_s: f64) {
        self.message(now_s);
        self.last_state_s = Some(now_s);
    }

    /// Age of the newest state, s, if there ever was one.
    pub fn state_age_s(&self, now_s: f64) -> Option<f64> {
        self.last_state_s.map(|t| (now_s - t).max(0.0))
    }

    /// True when the shown state cannot be trusted as current: the link is not open, or no state
    /// came for [`STALE_AFTER_S`].
    pub fn is_stale(&self, now_s: f64) -> bool {
        !self.is_open() || self.state_age_s(now_s).is_none_or(|a| a > STALE_AFTER_S)
    }

    /// A ping to send now, if one is due (one outstanding at a time).
    pub fn ping(&mut self, now_s: f64) -> Option<ClientMsg> {
        if !self.is_open() || now_s - self.last_ping_s < PING_INTERVAL_S {
            return None;
        }
        if let Some((_, sent_s)) = self.ping_out {
            // An unanswered ping older than the interval is abandoned, not waited for forever.
            if now_s - sent_s < PING_INTERVAL_S * 3.0 {
                return None;
            }
        }
        let id = self.next_ping_id;
        self.next_ping_id += 1;
        self.ping_out = Some((id, now_s));
        self.last_ping_s = now_s;
        Some(ClientMsg::Ping { id })
    }

    /// The outstanding ping `id` actually left at `now_s` (later than [`Self::ping`] asked for it
    /// when frames are slow): measure from here.
    pub fn ping_sent(&mut self, id: u64, now_s: f64) {
        if let Some((out, sent_s)) = &mut self.ping_out
            && *out == id
        {
            *sent_s = now_s;
        }
    }

    /// A pong arrived; updates the latency if it answers the outstanding ping.
    pub fn pong(&mut self, id: u64, now_s: f64) {
        self.message(now_s);
        if let Some((out, sent_s)) = self.ping_out
            && out == id
        {
            self.latency_s = Some((now_s - sent_s).max(0.0));
            self.ping_out = None;
        }
    }

    /// Round-trip time of the last answered ping, s.
    pub fn latency_s(&self) -> Option<f64> {
        self.latency_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_caps() {
        assert_eq!(Link::backoff_s(1), 0.25);
        assert_eq!(Link::backoff_s(2), 0.5);
        assert_eq!(Link::backoff_s(3), 1.0);
        assert_eq!(Link::backoff_s(10), BACKOFF_MAX_S);
        assert_eq!(Link::backoff_s(u32::MAX), BACKOFF_MAX_S);
    }

    #[test]
    fn connects_at_once_then_backs_off_and_resubscribes() {
        let mut l = Link::new();
        assert_eq!(l.poll(0.0), Action::Connect);
        l.connecting(0.0);
        assert_eq!(l.poll(0.1), Action::None);
        l.closed(0.2, "refused");
        l.closed(0.2, "refused (close after error)");
        assert_eq!(l.failures(), 1);
        assert_eq!(l.poll(0.3), Action::None, "waits 0.25 s");
        assert_eq!(l.poll(0.45), Action::Connect);
        l.connecting(0.45);
        l.closed(0.5, "refused");
        assert_eq!(l.poll(0.9), Action::None, "waits 0.5 s now");
        assert_eq!(l.poll(1.0), Action::Connect);
        l.connecting(1.0);
        let first = l.opened(1.1);
        assert_eq!(first, vec![ClientMsg::Subscribe { rate_hz: 30.0 }]);
        l.message(1.2);
        assert_eq!(l.failures(), 0, "a message resets the back-off");
        l.closed(2.0, "server restarted");
        assert!(matches!(l.phase(), Phase::Down { retry_at_s, .. } if *retry_at_s == 2.25));
        assert_eq!(l.poll(2.3), Action::Connect);
        l.connecting(2.3);
        assert_eq!(l.opened(2.4).len(), 1, "re-subscribes");
        assert_eq!(l.connects(), 2);
    }

    #[test]
    fn every_connection_authenticates_first_when_the_page_has_a_token() {
        let mut l = Link::with_token(Some(Token("T".into())));
        let auth = ClientMsg::Auth {
            token: Token("T".into()),
            id: None,
        };
        for at_s in [0.0, 3.0] {
            l.connecting(at_s);
            let first = l.opened(at_s);
            assert_eq!(first.len(), 2);
            assert_eq!(first[0], auth, "the token goes first, on every (re)connect");
            l.closed(at_s + 1.0, "server restarted");
        }
    }

    #[test]
    fn a_hanging_connect_or_a_silent_server_is_retried() {
        let mut l = Link::new();
        l.connecting(0.0);
        assert_eq!(l.poll(CONNECT_TIMEOUT_S + 0.1), Action::Close);
        assert!(matches!(l.phase(), Phase::Down { .. }));
        l.connecting(10.0);
        l.opened(10.0);
        l.state(10.5);
        assert_eq!(l.poll(15.0), Action::None);
        assert_eq!(l.poll(15.6), Action::Close);
        assert!(!l.is_open());
    }

    #[test]
    fn staleness() {
        let mut l = Link::new();
        assert!(l.is_stale(0.0), "nothing yet");
        l.connecting(0.0);
        l.opened(0.0);
        assert!(l.is_stale(0.1), "open but no state yet");
        l.state(0.2);
        assert!(!l.is_stale(0.3));
        assert!(!l.is_stale(1.2));
        assert!(l.is_stale(1.3), "no state for over a second");
        l.state(1.4);
        l.closed(1.5, "gone");
        assert!(l.is_stale(1.5), "a down link is stale at once");
        assert_eq!(l.state_age_s(2.4).map(|a| (a * 10.0).round()), Some(10.0));
    }

    #[test]
    fn ping_pong_measures_latency() {
        let mut l = Link::new();
        assert_eq!(l.ping(0.0), None, "not open");
        l.connecting(0.0);
        l.opened(0.0);
        let Some(ClientMsg::Ping { id }) = l.ping(0.0) else {
            panic!("no ping");
        };
        assert_eq!(l.ping(0.5), None, "one at a time, once a second");
        l.pong(id + 100, 0.01);
        assert_eq!(l.latency_s(), None, "a stray pong is ignored");
        l.ping_sent(id, 0.002);
        l.ping_sent(id + 7, 0.003);
        l.pong(id, 0.006);
        assert!(
            (l.latency_s().unwrap() - 0.004).abs() < 1e-12,
            "measured from the send"
        );
        assert!(l.ping(0.9).is_none());
        let Some(ClientMsg::Ping { id: id2 }) = l.ping(1.0) else {
            panic!("no second ping");
        };
        assert_ne!(id, id2);
        // Never answered: after three intervals a new ping goes out anyway.
        assert!(l.ping(2.0).is_none());
        assert!(l.ping(4.1).is_some());
    }
}
