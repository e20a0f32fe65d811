//! WebSocket client helpers over any byte stream (TCP to the binary, or in-memory).

use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::CloseFrame;

/// A client of the real binary.
pub type TcpWs = WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Connects to `url` (`ws://…`).
pub async fn connect(url: &str) -> TcpWs {
    let (ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    ws
}

/// Sends `v` as a text message.
pub async fn send<S: AsyncRead + AsyncWrite + Unpin>(ws: &mut WebSocketStream<S>, v: Value) {
    ws.send(Message::Text(v.to_string().into())).await.unwrap();
}

/// Takes the operator lease for this connection as `client` (`lease_take`, id `id`) and waits
/// for the `lease_granted`; panics on a refusal. Returns the lease id.
pub async fn take_lease<S: AsyncRead + AsyncWrite + Unpin>(
    ws: &mut WebSocketStream<S>,
    client: &str,
    id: u64,
) -> String {
    send(
        ws,
        serde_json::json!({"type": "lease_take", "client": client, "id": id}),
    )
    .await;
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let msg = tokio::time::timeout(left, ws.next())
            .await
            .expect("an answer to lease_take within 5 s")
            .unwrap()
            .unwrap();
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["id"] == id && (v["type"] == "lease_granted" || v["type"] == "error") {
                assert_eq!(v["type"], "lease_granted", "lease_take refused: {v}");
                return v["lease_id"].as_str().unwrap().to_owned();
            }
        }
    }
}

/// The next message whose `type` is `ty` (skipping others), within `within`.
pub async fn next_of<S: AsyncRead + AsyncWrite + Unpin>(
    ws: &mut WebSocketStream<S>,
    ty: &str,
    within: Duration,
) -> Value {
    let deadline = Instant::now() + within;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let msg = tokio::time::timeout(left, ws.next())
            .await
            .unwrap_or_else(|_| panic!("no {ty} within {within:?}"))
            .unwrap()
            .unwrap();
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["type"] == ty {
                return v;
            }
        }
    }
}

/// Everything the server sends until it closes (or `within` passes): the text messages as JSON
/// and the close frame, if one came.
pub async fn read_to_close<S: AsyncRead + AsyncWrite + Unpin>(
    ws: &mut WebSocketStream<S>,
    within: Duration,
) -> (Vec<Value>, Option<CloseFrame>) {
    let deadline = Instant::now() + within;
    let mut texts = Vec::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => {
                texts.push(serde_json::from_str(t.as_str()).unwrap());
            }
            Ok(Some(Ok(Message::Close(frame)))) => return (texts, frame),
            Ok(Some(Ok(_))) => {}
            Ok(Some(Err(_)) | None) | Err(_) => return (texts, None),
        }
    }
}
