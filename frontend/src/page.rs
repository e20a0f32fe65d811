//! What the console exchanges with its page: the URLs it talks to, and the state it exposes for
//! tests and scripts (`#console-state`, JSON, and the document title).

use serde::Serialize;

/// The WebSocket URL for a page served with `protocol` (`http:`/`https:`) and `host`. It never
/// carries the token: that goes in the first message ([`crate::link::Link::with_token`]).
pub fn ws_url(protocol: &str, host: &str) -> String {
    let scheme = if protocol == "https:" { "wss" } else { "ws" };
    format!("{scheme}://{host}/ws")
}

/// The server's token from the page's fragment `hash` (`#token=T`, or `token=T` among
/// `&`-separated pairs): a fragment never reaches the server, so the token stays out of request
/// lines, proxy logs and `Referer`s.
pub fn token_from_hash(hash: &str) -> Option<String> {
    hash.trim_start_matches('#')
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .filter(|t| !t.is_empty())
        .map(str::to_owned)
}

/// The fragment `hash` without its `token=` pair (the rest kept, `""` if nothing is left): what
/// the address bar shows once the console has read the token.
pub fn hash_without_token(hash: &str) -> String {
    let rest: Vec<&str> = hash
        .trim_start_matches('#')
        .split('&')
        .filter(|kv| !kv.is_empty() && !kv.starts_with("token="))
        .collect();
    if rest.is_empty() {
        String::new()
    } else {
        format!("#{}", rest.join("&"))
    }
}

/// The name a console holds the lease under, from 16 random bits: `console-` and four hex digits,
/// so that every operator can tell which console has control.
pub fn console_name(random16: u16) -> String {
    format!("console-{random16:04x}")
}

/// The URL of the IK preview request for a goal.
pub fn ik_url(target_m: [f64; 2]) -> String {
    format!("/api/ik?x_m={:.5}&y_m={:.5}", target_m[0], target_m[1])
}

/// What the page exposes for tests (`#console-state`, JSON): enough to wait on state instead of
/// sleeping, and to know where on screen the arm and the buttons are.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PageState {
    /// Frames drawn so far.
    pub frames: u64,
    /// Supervisor mode, as on the wire, or `null` before the first state.
    pub mode: Option<String>,
    /// `connecting`, `open` or `down`.
    pub link: String,
    /// True when the shown data is stale.
    pub stale: bool,
    /// True once a frame has drawn the measured arm.
    pub arm_drawn: bool,
    /// Milliseconds from page navigation to the first frame that drew the arm.
    pub first_arm_ms: Option<f64>,
    /// The drawn arm's joints on screen, CSS px, base first.
    pub joints_px: Vec<[f32; 2]>,
    /// Screen position of the base origin, CSS px.
    pub origin_px: Option<[f32; 2]>,
    /// Pixels per metre of the arm view.
    pub px_per_m: Option<f64>,
    /// Centre of the e-stop button, CSS px.
    pub estop_px: Option<[f32; 2]>,
    /// Last ping round trip, ms.
    pub latency_ms: Option<f64>,
    /// The latest notice.
    pub notice: Option<String>,
    /// How often the socket has opened.
    pub connects: u32,
    /// The banner over the arm view (link down, stale), as drawn; `null` while all is well.
    pub banner: Option<String>,
    /// Server time of the state shown, s (a restarted server starts again near 0).
    pub time_s: Option<f64>,
    /// True while a drag streams teleop goals.
    pub dragging: bool,
    /// Teleop goals queued for the socket so far (the throttle's output, for rate checks).
    pub teleop_sent: u64,
    /// The payload of the reachable region shaded, kg (`null` before it is fetched).
    pub workspace_payload_kg: Option<f64>,
    /// The closest reachable point the preview shows for a hovered point out of reach, m.
    pub preview_closest_m: Option<[f64; 2]>,
    /// The replay's time bar, when the server replays a recording; `null` on a live arm.
    pub replay: Option<ReplayPage>,
    /// Who holds the operator lease, as the console shows it (`null`: free).
    pub lease_holder: Option<String>,
    /// Whether this console holds it.
    pub lease_mine: bool,
    /// Centre of the "Take control" button, px (shown while this console does not hold it).
    pub take_control_px: Option<[f32; 2]>,
    /// Centre of the "Release" button, px (shown while this console holds it).
    pub release_px: Option<[f32; 2]>,
}

/// The time bar of a replay, as the page shows it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ReplayPage {
    /// Whether it plays.
    pub playing: bool,
    /// The position shown, s from the recording's start.
    pub t_s: f64,
    /// Length of the recording, s.
    pub duration_s: f64,
    /// Centre of the play/pause button, CSS px.
    pub button_px: Option<[f32; 2]>,
    /// The bar: left and right end and vertical centre, CSS px.
    pub bar_px: Option<[f32; 3]>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn websocket_urls_carry_no_token() {
        assert_eq!(ws_url("http:", "127.0.0.1:8080"), "ws://127.0.0.1:8080/ws");
        assert_eq!(ws_url("https:", "arm.lab"), "wss://arm.lab/ws");
    }

    #[test]
    fn the_token_comes_from_the_fragment() {
        assert_eq!(token_from_hash("#token=abc").as_deref(), Some("abc"));
        assert_eq!(token_from_hash("#x=1&token=abc").as_deref(), Some("abc"));
        assert_eq!(token_from_hash("#token="), None);
        assert_eq!(token_from_hash(""), None);
        // What the address bar keeps once the token is read.
        assert_eq!(hash_without_token("#token=abc"), "");
        assert_eq!(hash_without_token("#x=1&token=abc&y=2"), "#x=1&y=2");
        assert_eq!(hash_without_token(""), "");
    }

    #[test]
    fn console_names_are_distinct_and_plain() {
        assert_eq!(console_name(0x3fa2), "console-3fa2");
        assert_eq!(console_name(7), "console-0007");
        assert_ne!(console_name(1), console_name(2));
    }

    #[test]
    fn ik_urls() {
        assert_eq!(ik_url([0.1, -0.25]), "/api/ik?x_m=0.10000&y_m=-0.25000");
    }

    #[test]
    fn page_state_json() {
        let json = serde_json::to_string(&PageState::default()).unwrap();
        assert!(json.contains(r#""arm_drawn":false"#), "{json}");
    }
}
