//! The WebSocket event queue (docs/api.md): a client that lets its bounded event queue overflow is
//! closed with 1008, never silently skipped, while the other clients get every event in order
//! and the loop keeps its pace. The router is served in this process over in-memory connections
//! whose buffers the test sizes, so "never reads" fills the pipe at once, as a stalled TCP peer
//! does after its socket buffers.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

mod common;

use std::time::Duration;

use common::in_process::{duplex_listener, server_with};
use common::ws::{next_of, read_to_close, send};
use pneumarm::protocol::Mode;
use pneumarm_server::api::{app, ws::CLOSE_OVERFLOW};
use pneumarm_server::runtime::CommandKind;
use serde_json::{Value, json};

const T: Duration = Duration::from_secs(5);
/// The per-client event queue of this test: small, so a few commands overflow it.
const QUEUE: usize = 8;
/// Stop/reset pairs sent: 2 events each, several queues' worth.
const PAIRS: usize = 16;
/// Pause between commands, so only the stalled client can fall a queue behind.
const PACE: Duration = Duration::from_millis(5);

fn seqs(msgs: &[Value]) -> Vec<u64> {
    msgs.iter()
        .filter(|m| m["type"] == "event")
        .map(|m| m["seq"].as_u64().unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_lets_its_event_queue_overflow_is_closed_with_1008() {
    let s = server_with(None, QUEUE);
    let (listener, connector) = duplex_listener();
    let served = tokio::spawn(axum::serve(listener, app(s.state.clone())).into_future());

    // The good client: a roomy pipe, reads all the time.
    let io = connector.connect(1 << 20).await;
    let (mut good, _) = tokio_tungstenite::client_async("ws://localhost/ws", io)
        .await
        .unwrap();
    next_of(&mut good, "hello", T).await;
    send(&mut good, json!({"type":"subscribe","rate_hz":10})).await;

    // The stalled client: a 2 KiB pipe, states at 100 Hz, and it stops reading after hello.
    let io = connector.connect(2048).await;
    let (mut stalled, _) = tokio_tungstenite::client_async("ws://localhost/ws", io)
        .await
        .unwrap();
    next_of(&mut stalled, "hello", T).await;
    send(&mut stalled, json!({"type":"subscribe","rate_hz":100})).await;
    // A few states (≈ 1 KiB each) fill the pipe: its server task now waits in a send.
    tokio::time::sleep(Duration::from_millis(150)).await;

    let rt = s.state.rt.clone();
    for _ in 0..PAIRS {
        assert_eq!(rt.request(CommandKind::Stop).await.unwrap(), Mode::Stopped);
        tokio::time::sleep(PACE).await;
        assert_eq!(rt.request(CommandKind::Reset).await.unwrap(), Mode::Holding);
        tokio::time::sleep(PACE).await;
    }
    let events = 2 * PAIRS;

    // The stalled client reads again: what it got before the close has no gap, and it ends with
    // a 1008 close instead of the events it missed.
    let (got, close) = read_to_close(&mut stalled, T).await;
    let close = close.expect("a close frame, not a silent drop");
    assert_eq!(u16::from(close.code), CLOSE_OVERFLOW, "{close:?}");
    let seen = seqs(&got);
    assert!(
        seen.len() < events,
        "it cannot have got all {events} events: {seen:?}"
    );
    assert!(
        seen.windows(2).all(|w| w[1] == w[0] + 1),
        "no event skipped before the close: {seen:?}"
    );

    // The good client got every event, in order, without gaps.
    let mut good_seqs = Vec::new();
    while good_seqs.len() < events {
        let ev = next_of(&mut good, "event", T).await;
        good_seqs.push(ev["seq"].as_u64().unwrap());
    }
    let first = good_seqs[0];
    assert_eq!(
        good_seqs,
        (first..first + events as u64).collect::<Vec<_>>()
    );
    // ... and states keep coming, newer than the overflow.
    let st = next_of(&mut good, "state", T).await;
    assert_eq!(st["mode"], "holding");

    // The loop still cycles.
    let cycle = rt.snapshot().cycle;
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(rt.snapshot().cycle > cycle);
    served.abort();
}
