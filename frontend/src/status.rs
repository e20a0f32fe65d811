//! The words the console shows for its status: mode and controller names as on the wire, the
//! link phase, and the banner over the arm view when the link is down or the data stale.

use pneumarm::protocol::{ControllerKind, Mode};

use crate::link::{Link, Phase};

/// The display name of a controller.
pub fn controller_name(kind: ControllerKind) -> &'static str {
    kind.name()
}

/// The display name of a mode, as on the wire.
pub fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Idle => "idle",
        Mode::Holding => "holding",
        Mode::Moving => "moving",
        Mode::Teleop => "teleop",
        Mode::Stopped => "stopped",
        Mode::Estop => "estop",
        Mode::Fault => "fault",
    }
}

/// The banner over the arm view: why the link is down and when it retries, or that the data is
/// stale; `None` while all is well.
pub fn banner_text(link: &Link, now_s: f64) -> Option<String> {
    match link.phase() {
        Phase::Down { retry_at_s, reason } => Some(format!(
            "LINK DOWN — {reason}; reconnecting in {:.1} s (attempt {})",
            (retry_at_s - now_s).max(0.0),
            link.failures() + 1
        )),
        Phase::Connecting { .. } => Some(format!(
            "LINK DOWN — connecting… (attempt {})",
            link.failures() + 1
        )),
        Phase::Open { .. } if link.is_stale(now_s) => Some(match link.state_age_s(now_s) {
            Some(age) => format!("STALE — no state for {age:.1} s"),
            None => "waiting for the first state…".to_string(),
        }),
        Phase::Open { .. } => None,
    }
}

/// The document title: what a person sees on the browser tab, with the link's trouble first.
pub fn page_title(link: &Link, now_s: f64) -> &'static str {
    match link.phase() {
        Phase::Open { .. } if !link.is_stale(now_s) => "pneumarm console",
        Phase::Open { .. } => "STALE · pneumarm console",
        Phase::Connecting { .. } | Phase::Down { .. } => "LINK DOWN · pneumarm console",
    }
}

/// The link phase as a word.
pub fn link_word(link: &Link) -> &'static str {
    match link.phase() {
        Phase::Connecting { .. } => "connecting",
        Phase::Open { .. } => "open",
        Phase::Down { .. } => "down",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_banner_says_down_stale_or_nothing() {
        let mut l = Link::new();
        assert!(banner_text(&l, 0.0).unwrap().starts_with("LINK DOWN"));
        l.connecting(0.0);
        assert_eq!(
            banner_text(&l, 0.1).unwrap(),
            "LINK DOWN — connecting… (attempt 1)"
        );
        l.closed(0.2, "connection failed");
        let t = banner_text(&l, 0.3).unwrap();
        assert!(
            t.contains("connection failed") && t.contains("in 0.2 s") && t.contains("attempt 2"),
            "{t}"
        );
        l.connecting(1.0);
        l.opened(1.0);
        assert!(banner_text(&l, 1.1).unwrap().starts_with("waiting"));
        l.state(1.2);
        assert_eq!(banner_text(&l, 1.3), None);
        assert_eq!(banner_text(&l, 3.7).unwrap(), "STALE — no state for 2.5 s");
        assert_eq!(page_title(&l, 1.3), "pneumarm console");
        assert_eq!(page_title(&l, 3.7), "STALE · pneumarm console");
        l.closed(3.8, "closed (code 1006)");
        assert!(page_title(&l, 3.9).starts_with("LINK DOWN"));
    }

    #[test]
    fn names_are_the_wire_names() {
        for (mode, wire) in [(Mode::Teleop, "\"teleop\""), (Mode::Estop, "\"estop\"")] {
            assert_eq!(serde_json::to_string(&mode).unwrap(), wire);
            assert_eq!(format!("\"{}\"", mode_name(mode)), wire);
        }
        assert_eq!(controller_name(ControllerKind::Baseline), "baseline");
        let mut l = Link::new();
        assert_eq!(link_word(&l), "down");
        l.connecting(0.0);
        assert_eq!(link_word(&l), "connecting");
        l.opened(0.1);
        assert_eq!(link_word(&l), "open");
    }
}
