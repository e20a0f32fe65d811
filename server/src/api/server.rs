//! Serving the router on accepted connections, with what `axum::serve` lacks: at most
//! `[server] max_connections` connections served normally and [`HEADROOM_CONNECTIONS`] more that
//! answer only stop and e-stop (any further one is closed at once), a header timeout counted
//! from the accept or from the first byte after an idle spell ([`HEADER_TIMEOUT`]), an idle
//! timeout between requests ([`IDLE_TIMEOUT`]), and a drain with a deadline on shutdown
//! ([`DRAIN_DEADLINE`]).
//!
//! Each request carries its connection's [`ConnInfo`] (local address, headroom, command rate
//! bucket) for the gates ([`super::gates`]).

use std::future::Future;
use std::io;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use axum::Router;
use axum::body::{Body, HttpBody};
use axum::serve::Listener;
use hyper::body::{Frame, Incoming, SizeHint};
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tower::ServiceExt;

use super::limits::{
    DRAIN_DEADLINE, HEADER_TIMEOUT, HEADROOM_CONNECTIONS, HEADROOM_HEADER_TIMEOUT, IDLE_TIMEOUT,
    RateLimit,
};

/// The local address a connection arrived on, where the transport has one.
pub trait LocalIp {
    /// The connection's own address.
    fn local_ip(&self) -> Option<IpAddr>;
}

impl LocalIp for tokio::net::TcpStream {
    fn local_ip(&self) -> Option<IpAddr> {
        self.local_addr().ok().map(|a| a.ip())
    }
}

impl LocalIp for tokio::io::DuplexStream {
    fn local_ip(&self) -> Option<IpAddr> {
        None
    }
}

/// What the gates know about a request's connection.
#[derive(Debug, Clone)]
pub struct ConnInfo {
    /// The address the connection arrived on.
    pub local_ip: Option<IpAddr>,
    /// Accepted beyond `[server] max_connections`: stop and e-stop only.
    pub headroom: bool,
    rate: Arc<Mutex<RateLimit>>,
}

impl ConnInfo {
    /// Takes one command from the connection's rate bucket at `now_s`; `false` when empty.
    pub fn take_command_token(&self, now_s: f64) -> bool {
        self.rate
            .lock()
            .map(|mut r| r.try_take(now_s))
            .unwrap_or(true)
    }
}

/// How the connections are served.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Connections served normally (`[server] max_connections`).
    pub max_connections: usize,
    /// Commands one connection may send per second (`[server] commands_per_s`).
    pub commands_per_s: f64,
    /// Header timeout of normal connections.
    pub header_timeout: Duration,
    /// Idle timeout between requests.
    pub idle_timeout: Duration,
    /// How long open connections get to finish after the shutdown signal.
    pub drain_deadline: Duration,
}

impl ServeOptions {
    /// The limits of `cfg` with the fixed timeouts of [`super::limits`].
    pub fn new(cfg: &pneumarm::config::ServerConfig) -> Self {
        Self {
            max_connections: cfg.max_connections,
            commands_per_s: cfg.commands_per_s,
            header_timeout: HEADER_TIMEOUT,
            idle_timeout: IDLE_TIMEOUT,
            drain_deadline: DRAIN_DEADLINE,
        }
    }
}

/// Connections open now: served normally and in the headroom.
#[derive(Debug, Default)]
pub struct ConnCounts {
    normal: AtomicUsize,
    headroom: AtomicUsize,
}

impl ConnCounts {
    /// Normal connections open.
    pub fn normal(&self) -> usize {
        self.normal.load(Ordering::Relaxed)
    }

    /// Headroom connections open.
    pub fn headroom(&self) -> usize {
        self.headroom.load(Ordering::Relaxed)
    }
}

/// Which slot a connection holds; released on drop (when the transport is dropped, also after
/// a WebSocket upgrade).
struct Slot {
    counts: Arc<ConnCounts>,
    headroom: bool,
}

impl Drop for Slot {
    fn drop(&mut self) {
        let c = if self.headroom {
            &self.counts.headroom
        } else {
            &self.counts.normal
        };
        c.fetch_sub(1, Ordering::Relaxed);
    }
}

fn take_slot(counts: &Arc<ConnCounts>, max: usize) -> Option<Slot> {
    let try_take = |c: &AtomicUsize, max: usize| {
        c.fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
            (n < max).then_some(n + 1)
        })
        .is_ok()
    };
    if try_take(&counts.normal, max) {
        return Some(Slot {
            counts: counts.clone(),
            headroom: false,
        });
    }
    try_take(&counts.headroom, HEADROOM_CONNECTIONS).then(|| Slot {
        counts: counts.clone(),
        headroom: true,
    })
}

/// Where a connection is between requests, for its timeouts.
const WAITING: u8 = 0; // idle: no byte of a next request yet
const READING_HEAD: u8 = 1; // a request's head has begun (or the connection is new)
const IN_REQUEST: u8 = 2; // a request is being answered

/// A connection's phase and when it began (ms since the connection's accept).
struct Phase {
    epoch: Instant,
    phase: AtomicU8,
    since_ms: AtomicU64,
    in_flight: AtomicUsize,
}

impl Phase {
    fn new() -> Self {
        Self {
            epoch: Instant::now(),
            phase: AtomicU8::new(READING_HEAD),
            since_ms: AtomicU64::new(0),
            in_flight: AtomicUsize::new(0),
        }
    }

    fn now_ms(&self) -> u64 {
        self.epoch.elapsed().as_millis() as u64
    }

    fn set(&self, phase: u8) {
        self.since_ms.store(self.now_ms(), Ordering::Release);
        self.phase.store(phase, Ordering::Release);
    }

    fn bytes_read(&self) {
        if self.phase.load(Ordering::Acquire) == WAITING {
            self.set(READING_HEAD);
        }
    }

    fn request_started(&self) {
        self.in_flight.fetch_add(1, Ordering::AcqRel);
        self.set(IN_REQUEST);
    }

    fn request_done(&self) {
        if self.in_flight.fetch_sub(1, Ordering::AcqRel) == 1 {
            self.set(WAITING);
        }
    }

    /// How long until the current phase's timeout, or `None` if it has passed.
    fn remaining(&self, header: Duration, idle: Duration) -> Option<Duration> {
        let limit = match self.phase.load(Ordering::Acquire) {
            WAITING => idle,
            READING_HEAD => header,
            // Answering: the request timeout (gates) bounds it; look again later.
            _ => return Some(header),
        };
        let since = Duration::from_millis(self.since_ms.load(Ordering::Acquire));
        let elapsed = self.epoch.elapsed().saturating_sub(since);
        limit.checked_sub(elapsed).filter(|d| !d.is_zero())
    }
}

/// The transport with its slot, noting when bytes arrive.
struct Conn<I> {
    io: I,
    phase: Arc<Phase>,
    _slot: Slot,
}

impl<I: AsyncRead + Unpin> AsyncRead for Conn<I> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.io).poll_read(cx, buf);
        if buf.filled().len() > before {
            self.phase.bytes_read();
        }
        r
    }
}

impl<I: AsyncWrite + Unpin> AsyncWrite for Conn<I> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.io).poll_write_vectored(cx, bufs)
    }
    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }
}

/// A response body that tells the connection when the answer is done (written or dropped).
struct Tracked {
    inner: Body,
    _done: Done,
}

struct Done(Arc<Phase>);

impl Drop for Done {
    fn drop(&mut self) {
        self.0.request_done();
    }
}

impl HttpBody for Tracked {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }
    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }
    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// Serves `router` on `listener` until `shutdown` resolves, then drains: idle connections close
/// at once, requests in progress get `opts.drain_deadline` to finish. Returns the connections
/// still open at the deadline (0 when all finished).
///
/// One piece: the accept loop and the drain share the connection set and the drain signal; apart
/// they would pass both back and forth.
pub async fn serve<L>(
    mut listener: L,
    router: Router,
    opts: ServeOptions,
    counts: Arc<ConnCounts>,
    shutdown: impl Future<Output = ()>,
) -> usize
where
    L: Listener,
    L::Io: LocalIp,
{
    let (drain_tx, drain_rx) = tokio::sync::watch::channel(false);
    let mut tasks = tokio::task::JoinSet::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let (io, _peer) = tokio::select! {
            accepted = listener.accept() => accepted,
            () = &mut shutdown => break,
        };
        // Reap finished connections so the set holds only open ones.
        while tasks.try_join_next().is_some() {}
        let Some(slot) = take_slot(&counts, opts.max_connections) else {
            // Beyond the headroom too: closed at once, costing nothing but the accept.
            drop(io);
            continue;
        };
        let headroom = slot.headroom;
        let info = ConnInfo {
            local_ip: io.local_ip(),
            headroom,
            rate: Arc::new(Mutex::new(RateLimit::new(opts.commands_per_s))),
        };
        let phase = Arc::new(Phase::new());
        let conn = Conn {
            io,
            phase: phase.clone(),
            _slot: slot,
        };
        let svc_phase = phase.clone();
        let router = router.clone();
        let svc = hyper::service::service_fn(move |mut req: hyper::Request<Incoming>| {
            req.extensions_mut().insert(info.clone());
            svc_phase.request_started();
            let done = Done(svc_phase.clone());
            let call = router.clone().oneshot(req.map(Body::new));
            async move {
                let resp = match call.await {
                    Ok(r) => r,
                    Err(never) => match never {},
                };
                Ok::<_, std::convert::Infallible>(
                    resp.map(|inner| Body::new(Tracked { inner, _done: done })),
                )
            }
        });
        let mut builder = hyper::server::conn::http1::Builder::new();
        builder
            .timer(TokioTimer::new())
            // The header timeout is ours (counted from the first byte after an idle spell).
            .header_read_timeout(None)
            .keep_alive(!headroom);
        let served = builder
            .serve_connection(TokioIo::new(conn), svc)
            .with_upgrades();
        let header_timeout = if headroom {
            HEADROOM_HEADER_TIMEOUT
        } else {
            opts.header_timeout
        };
        let idle_timeout = opts.idle_timeout;
        let mut drain = drain_rx.clone();
        tasks.spawn(async move {
            let mut served = std::pin::pin!(served);
            let mut draining = false;
            loop {
                let Some(wait) = phase.remaining(header_timeout, idle_timeout) else {
                    // Timed out: dropping the connection closes it.
                    return;
                };
                tokio::select! {
                    _ = &mut served => return,
                    () = tokio::time::sleep(wait) => {}
                    changed = drain.changed(), if !draining => {
                        draining = true;
                        if changed.is_ok() {
                            // Idle connections close now; a request in progress finishes first.
                            served.as_mut().graceful_shutdown();
                        }
                    }
                }
            }
        });
    }
    drop(listener);
    let _ = drain_tx.send(true);
    let drained = tokio::time::timeout(opts.drain_deadline, async {
        while tasks.join_next().await.is_some() {}
    })
    .await;
    match drained {
        Ok(()) => 0,
        Err(_) => {
            let left = tasks.len();
            tasks.abort_all();
            left
        }
    }
}
