use super::*;
use crate::lease::LEASE_WENT_STALE;
use pneumarm::protocol::{Fault, Mode};

fn hello() -> ServerMsg {
    ServerMsg::Hello {
        protocol: PROTOCOL_VERSION,
        version: "0.1.0".into(),
        joints: 3,
        pitch_m: vec![0.1, 0.1, 0.1],
        base_rad: std::f64::consts::FRAC_PI_2,
        token_required: false,
    }
}

/// A console connected, said hello to, holding the operator lease.
fn open_console() -> Console {
    let mut c = watching_console();
    c.lease.granted("ab".repeat(16), "console".into());
    c
}

/// A console connected and said hello to, without the lease.
fn watching_console() -> Console {
    let mut c = Console::new();
    c.link.connecting(0.0);
    for m in c.link.opened(0.0) {
        c.queue(m);
    }
    c.handle_text(&hello().to_json(), 0.01);
    c
}

#[test]
fn the_first_command_takes_a_free_lease_and_says_so() {
    let mut c = watching_console();
    c.take_outbox();
    assert_eq!(c.command(Command::Goal([0.1, 0.2]), 0.1), Sent::Queued);
    let out = c.take_outbox();
    assert!(
        matches!(&out[..], [ClientMsg::LeaseAcquire { client, id: Some(1) }, ClientMsg::Goal { id: Some(2), .. }] if client == "console"),
        "{out:?}"
    );
    c.handle(
        ServerMsg::LeaseGranted {
            id: Some(1),
            lease_id: "cd".repeat(16),
            epoch: 1,
            holder: "console".into(),
            expires_s: 2.0,
        },
        0.12,
    );
    assert!(c.lease.holds());
    assert_eq!(
        c.notice.as_ref().unwrap().text,
        "took the free lease: you have control"
    );
    // The goal's answer keeps saying so.
    c.handle(
        ServerMsg::Ack {
            id: Some(2),
            goal_m: Some([0.1, 0.2]),
            clamped: Some(false),
            applied_time_s: None,
        },
        0.13,
    );
    assert_eq!(
        c.notice.as_ref().unwrap().text,
        "took the free lease: you have control; goal (100, 200) mm: accepted"
    );
    // A keep-alive's answer says nothing.
    c.handle(
        ServerMsg::Ack {
            id: Some(KEEPALIVE_ID),
            goal_m: None,
            clamped: None,
            applied_time_s: None,
        },
        0.5,
    );
    assert!(c.notice.as_ref().unwrap().text.ends_with("accepted"));
    // Released: watching, with the lease free.
    c.release_control(2.1);
    assert!(matches!(
        &c.take_outbox()[..],
        [ClientMsg::LeaseRelease { .. }]
    ));
    assert!(!c.lease.holds());
}

#[test]
fn a_watcher_is_read_only_but_for_estop_and_stop_and_may_take_control() {
    let mut c = watching_console();
    c.take_outbox();
    c.handle(
        ServerMsg::State(State {
            lease_holder: Some("script".into()),
            ..state(vec![0.0, 0.0, 0.0])
        }),
        0.1,
    );
    assert!(c.lease.watching());
    assert_eq!(c.command(Command::Reset, 0.2), Sent::Watching);
    assert!(c.take_outbox().is_empty());
    assert!(
        c.notice
            .as_ref()
            .unwrap()
            .text
            .contains("script has control")
    );
    assert_eq!(c.command(Command::Estop, 0.3), Sent::Queued);
    assert_eq!(c.command(Command::Stop, 0.3), Sent::Queued);
    assert!(matches!(
        &c.take_outbox()[..],
        [ClientMsg::Estop { .. }, ClientMsg::Stop { .. }]
    ));
    // Take control: the lease is taken, and commands go out.
    c.take_control(0.4);
    assert!(matches!(
        &c.take_outbox()[..],
        [ClientMsg::LeaseTake { .. }]
    ));
    assert_eq!(c.command(Command::Reset, 0.41), Sent::Queued);
    c.handle(
        ServerMsg::LeaseGranted {
            id: None,
            lease_id: "ef".repeat(16),
            epoch: 2,
            holder: "console".into(),
            expires_s: 2.0,
        },
        0.42,
    );
    // Taken back: said, and the console watches again.
    c.handle(taken_by_script(9), 0.5);
    assert!(c.lease.watching());
    assert!(
        c.notice
            .as_ref()
            .unwrap()
            .text
            .contains("script took control")
    );
    assert_eq!(
        c.events.back().unwrap(),
        "control: script took it from console"
    );
}

/// The `lease` event of "script" taking the lease from this console.
fn taken_by_script(seq: u64) -> ServerMsg {
    ServerMsg::Event {
        seq,
        time_s: 1.0,
        kind: EventKind::Lease {
            holder: Some("script".into()),
            previous: Some("console".into()),
            reason: LeaseReason::Taken,
        },
    }
}

/// A refused keep-alive, as the server answers one that carried a lease no longer current.
fn keepalive_refused() -> ServerMsg {
    ServerMsg::Error {
        code: ErrorCode::LeaseRequired,
        message: "no lease".into(),
        id: Some(KEEPALIVE_ID),
        closest_m: None,
    }
}

#[test]
fn a_refused_keepalive_leaves_the_lease_event_to_say_why_before_or_after_it() {
    // The keep-alive crossed the event that gave the lease to another: the event's notice stands.
    let mut c = open_console();
    c.handle(taken_by_script(3), 0.5);
    c.handle(keepalive_refused(), 0.51);
    assert!(c.lease.watching());
    let text = &c.notice.as_ref().unwrap().text;
    assert!(text.contains("script took control"), "{text}");
    // The refusal came first (the event passes the loop and the relay): the lease is gone at
    // once, and the event that follows says it was taken, not that it went stale.
    let mut c = open_console();
    c.handle(keepalive_refused(), 0.6);
    assert!(!c.lease.holds());
    assert!(c.notice.as_ref().is_none_or(|n| n.text != LEASE_WENT_STALE));
    c.handle(taken_by_script(4), 0.61);
    let text = &c.notice.as_ref().unwrap().text;
    assert!(text.contains("script took control"), "{text}");
    // Or that it went stale.
    let mut c = open_console();
    c.handle(keepalive_refused(), 0.7);
    let stale = ServerMsg::Event {
        seq: 5,
        time_s: 1.0,
        kind: EventKind::Lease {
            holder: None,
            previous: Some("console".into()),
            reason: LeaseReason::Expired,
        },
    };
    c.handle(stale, 0.71);
    assert_eq!(c.notice.as_ref().unwrap().text, LEASE_WENT_STALE);
}

fn state(q: Vec<f64>) -> State {
    State {
        time_s: 1.0,
        mode: Mode::Holding,
        q_ref_rad: q.iter().map(|q| q * 0.5).collect(),
        q_limit_rad: vec![[-0.5, 0.5]; q.len()],
        q_rad: q,
        ..State::default()
    }
}

#[test]
fn hello_then_state_gives_the_arm_to_draw() {
    let mut c = open_console();
    assert_eq!(
        c.take_outbox(),
        vec![ClientMsg::Subscribe { rate_hz: 30.0 }]
    );
    assert!(c.arm_points_m().is_none(), "no state yet");
    c.handle_text(&ServerMsg::State(state(vec![0.0, 0.0, 0.0])).to_json(), 0.1);
    let pts = c.arm_points_m().unwrap();
    assert_eq!(pts.len(), 4);
    assert!(
        (pts[3][0]).abs() < 1e-12 && (pts[3][1] - 0.3).abs() < 1e-12,
        "{pts:?}"
    );
    c.handle(ServerMsg::State(state(vec![0.3, 0.2, -0.45])), 0.2);
    let ghost = c.ref_points_m().unwrap();
    assert_ne!(
        ghost,
        c.arm_points_m().unwrap(),
        "the reference is its own pose"
    );
    let m = c.margins();
    assert!(
        (m[0] - 0.4).abs() < 1e-12 && (m[2] - 0.1).abs() < 1e-12,
        "{m:?}"
    );
    assert!(!c.link.is_stale(0.3));
    assert_eq!(c.history.len(), 1, "same time_s: kept once");
}

#[test]
fn states_of_the_wrong_length_are_not_drawn() {
    let mut c = open_console();
    c.handle(ServerMsg::State(state(vec![0.0, 0.0])), 0.1);
    assert!(c.arm_points_m().is_none());
    c.handle(ServerMsg::State(state(vec![0.0, f64::NAN, 0.0])), 0.2);
    assert!(c.arm_points_m().is_none());
}

/// One piece: one console through a run of refusals (unreachable goals, a latched e-stop), each
/// checked on the notice it leaves.
#[test]
fn a_refusal_names_the_command_and_the_reason() {
    let mut c = open_console();
    c.take_outbox();
    assert_eq!(c.command(Command::Goal([0.9, 0.1]), 1.0), Sent::Queued);
    let out = c.take_outbox();
    let Some(ClientMsg::Goal { id: Some(id), .. }) = out.first().cloned() else {
        panic!("{out:?}");
    };
    let refusal = ServerMsg::Error {
        code: ErrorCode::Unreachable,
        message: "goal is unreachable; closest reachable point (0.2900, 0.0300) m".into(),
        id: Some(id),
        closest_m: Some([0.29, 0.03]),
    };
    c.handle_text(&refusal.to_json(), 1.1);
    let n = c.notice.clone().unwrap();
    assert!(n.error);
    assert!(
        n.text
            .starts_with("goal (900, 100) mm refused (unreachable)"),
        "{}",
        n.text
    );
    // The closest point comes from the structured field, in mm, and is said once.
    assert!(
        n.text.ends_with("closest reachable point (290, 30) mm"),
        "{}",
        n.text
    );
    assert_eq!(n.text.matches("closest").count(), 1, "{}", n.text);
    // Without the structured field, the server's words are shown as they are.
    c.handle(
        ServerMsg::Error {
            code: ErrorCode::Unreachable,
            message: "too far".into(),
            id: None,
            closest_m: None,
        },
        1.2,
    );
    assert_eq!(
        c.notice.as_ref().unwrap().text,
        "command refused (unreachable): too far"
    );
    c.command(Command::Reset, 2.0);
    c.command(Command::Estop, 2.0);
    let ids: Vec<_> = c
        .take_outbox()
        .into_iter()
        .map(|m| match m {
            ClientMsg::Reset { id } | ClientMsg::Estop { id } => id,
            other => panic!("{other:?}"),
        })
        .collect();
    assert!(ids[0].is_some() && ids[0] != ids[1], "{ids:?}");
    c.handle(
        ServerMsg::Ack {
            id: ids[1],
            goal_m: None,
            clamped: None,
            applied_time_s: None,
        },
        2.1,
    );
    assert_eq!(c.notice.as_ref().unwrap().text, "e-stop: accepted");
    c.handle(
        ServerMsg::Error {
            code: ErrorCode::Latched,
            message: "e-stop is latched; reset first".into(),
            id: None,
            closest_m: None,
        },
        2.2,
    );
    assert!(
        c.notice
            .as_ref()
            .unwrap()
            .text
            .starts_with("command refused (latched)")
    );
}

fn workspace_json(payload_kg: f64) -> String {
    serde_json::to_string(&WorkspaceAnswer {
        payload_kg,
        polygons: vec![vec![[0.0, 0.4], [0.1, 0.4], [0.1, 0.5]]],
        area_m2: 0.005,
    })
    .unwrap()
}

#[test]
fn the_workspace_is_fetched_on_connect_and_again_when_the_server_says_it_changed() {
    let mut c = Console::new();
    assert!(
        !c.workspace_request(0.0),
        "no arm yet: nothing to shade it on"
    );
    let mut c = open_console();
    assert!(c.workspace_request(0.1));
    assert!(!c.workspace_request(0.2), "one request at a time");
    c.workspace_answer(200, &workspace_json(0.0), 0.3);
    let mut st = state(vec![0.0; 3]);
    st.payload_kg = 0.0;
    c.handle(ServerMsg::State(st.clone()), 0.3);
    assert_eq!(c.workspace.as_ref().unwrap().region.polygons[0].len(), 3);
    assert!(!c.workspace_request(0.4), "up to date");
    // The payload changes: the event asks for the new region at once.
    st.payload_kg = 0.2;
    c.handle(ServerMsg::State(st), 0.5);
    c.handle(
        ServerMsg::Event {
            seq: 1,
            time_s: 0.5,
            kind: EventKind::Workspace { payload_kg: 0.2 },
        },
        0.5,
    );
    assert!(c.workspace_request(0.5));
    // A bad answer keeps the old region and says so; the mismatch retries, but not at once.
    c.workspace_answer(500, "oops", 0.6);
    assert_eq!(c.workspace.as_ref().unwrap().payload_kg, 0.0);
    assert!(c.notice.as_ref().unwrap().text.contains("reachable region"));
    assert!(!c.workspace_request(0.7));
    assert!(c.workspace_request(1.6));
    c.workspace_answer(200, &workspace_json(0.2), 1.7);
    assert_eq!(c.workspace.as_ref().unwrap().payload_kg, 0.2);
    assert!(!c.workspace_request(5.0));
}

#[test]
fn goals_ask_to_be_clamped_and_a_clamped_goal_says_where_it_goes() {
    let mut c = open_console();
    c.take_outbox();
    c.command(Command::Goal([0.0, 0.2]), 1.0);
    c.command(Command::Teleop([0.0, 0.2]), 1.0);
    let out = c.take_outbox();
    let id = match out.as_slice() {
        [
            ClientMsg::Goal {
                clamp: true,
                id: Some(id),
                ..
            },
            ClientMsg::TeleopGoal { clamp: true, .. },
        ] => *id,
        other => panic!("{other:?}"),
    };
    c.handle(
        ServerMsg::Ack {
            id: Some(id),
            goal_m: Some([0.012, 0.478]),
            clamped: Some(true),
            applied_time_s: None,
        },
        1.1,
    );
    assert_eq!(
        c.notice.as_ref().unwrap().text,
        "goal (0, 200) mm: out of reach, going to the closest reachable point (12, 478) mm"
    );
}

#[test]
fn commands_need_an_open_link() {
    let mut c = Console::new();
    assert_eq!(c.command(Command::Estop, 0.0), Sent::LinkDown);
    assert!(c.take_outbox().is_empty());
    assert!(c.notice.as_ref().unwrap().text.contains("link is down"));
    c.notice = None;
    assert_eq!(c.command(Command::Teleop([0.1, 0.2]), 0.0), Sent::LinkDown);
    assert!(c.notice.is_none(), "a drag does not flood the notice");
}

#[test]
fn a_lost_link_drops_queued_commands() {
    let mut c = open_console();
    c.command(Command::Goal([0.1, 0.2]), 1.0);
    c.link_lost(1.1, "closed");
    assert!(c.take_outbox().is_empty());
    assert!(
        c.notice
            .as_ref()
            .unwrap()
            .text
            .contains("1 command(s) not sent")
    );
    assert!(c.link.is_stale(1.2));
}

#[test]
fn events_are_kept_in_order_and_bounded() {
    let mut c = open_console();
    for i in 0..20 {
        c.handle(
            ServerMsg::Event {
                seq: i,
                time_s: 0.0,
                kind: EventKind::Fault(Fault {
                    code: ErrorCode::Plant,
                    message: format!("f{i}"),
                }),
            },
            0.1,
        );
    }
    c.handle(
        ServerMsg::Event {
            seq: 20,
            time_s: 0.0,
            kind: EventKind::ModeChanged {
                from: Mode::Moving,
                to: Mode::Estop,
            },
        },
        0.1,
    );
    assert_eq!(c.events.len(), EVENT_LINES);
    assert_eq!(c.events.back().unwrap(), "mode moving → estop");
    assert_eq!(c.events.front().unwrap(), "fault plant: f9");
}

#[test]
fn ik_previews() {
    let mut c = open_console();
    c.ik_answer(
        [0.1, 0.25],
        200,
        r#"{"q_rad":[0.1,0.2,0.3],"q_limit_rad":[[-0.5,0.5],[-0.5,0.5],[-0.5,0.5]],"iterations":7}"#,
    );
    assert_eq!(c.preview_points_m().unwrap().len(), 4);
    c.ik_answer(
        [1.0, 0.0],
        422,
        r#"{"error":{"code":"unreachable","message":"too far","closest_m":[0.3,0.0]}}"#,
    );
    assert_eq!(
        c.preview,
        Some(Preview::Unreachable {
            target_m: [1.0, 0.0],
            message: "too far".into(),
            closest_m: Some([0.3, 0.0])
        })
    );
    assert!(c.preview_points_m().is_none());
    c.ik_answer([1.0, 0.0], 502, "<html>bad gateway</html>");
    assert!(
        matches!(&c.preview, Some(Preview::Unreachable { message, .. }) if message == "HTTP 502")
    );
}

#[test]
fn bad_input_is_reported_not_fatal() {
    let mut c = open_console();
    c.handle_text("{not json", 0.5);
    c.handle_text(r#"{"type":"from_the_future"}"#, 0.6);
    assert_eq!(c.bad_messages, 2);
    c.handle(
        ServerMsg::Hello {
            protocol: 99,
            version: "9".into(),
            joints: 1,
            pitch_m: vec![-1.0],
            base_rad: 0.0,
            token_required: false,
        },
        0.7,
    );
    assert!(c.notice.as_ref().unwrap().text.contains("cannot draw"));
    assert!(c.arm.is_some(), "the previous arm stays");
    assert!(c.link.is_open(), "bad messages do not close the link");
}
