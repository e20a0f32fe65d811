//! Serving the API from a subcommand (`serve`, `replay`, the benches): the async runtime, the
//! listener, the connection layer ([`crate::api::server`]) and the signals that stop it. SIGINT,
//! SIGTERM and SIGHUP run the subcommand's own safe-state step first, then the connections drain
//! for at most [`api::limits::DRAIN_DEADLINE`].

use std::net::SocketAddr;

use anyhow::Context;
use axum::serve::{ListenerExt, TapIo};
use tokio::net::{TcpListener, TcpStream};

use crate::api::{self, AppState};

/// Serves `state` on `addr` until SIGINT, SIGTERM or SIGHUP. Once listening it calls
/// `announce` with the real address (the first line a subcommand prints is that address: tests
/// and scripts read it); on the signal it calls `make_safe` with the signal's name (on a
/// blocking-capable thread: it may wait for the control loop), then tells WebSocket clients to
/// close and drains the connections.
pub(crate) fn serve_blocking(
    addr: SocketAddr,
    state: AppState,
    announce: impl FnOnce(SocketAddr),
    make_safe: impl FnOnce(&'static str) + Send,
) -> anyhow::Result<()> {
    let tokio_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("http")
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    tokio_rt.block_on(async {
        // Before the address goes out: a signal right after it is handled.
        let signals = Signals::new().context("installing the signal handlers")?;
        let (listener, local) = listen(addr).await?;
        check_descriptor_limit(&state.cfg.server);
        let state = state.bound_to(local);
        announce(local);
        let ws_down = state.shutdown.clone();
        let shutdown = async move {
            let name = signals.recv().await;
            tokio::task::block_in_place(|| make_safe(name));
            tracing::info!(
                "{name}: draining connections (at most {} s)",
                api::limits::DRAIN_DEADLINE.as_secs_f64()
            );
            let _ = ws_down.send(true);
        };
        let left = serve_until(listener, state, shutdown).await;
        if left == 0 {
            tracing::info!("all connections drained");
        } else {
            tracing::warn!("{left} connections still open at the drain deadline: closed");
        }
        anyhow::Ok(())
    })
}

/// Serves the API on `listener` with the connection limits of `state.cfg.server` until
/// `shutdown`, then drains; returns the connections left open at the drain deadline.
pub(crate) async fn serve_until(
    listener: Listener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()>,
) -> usize {
    let opts = api::server::ServeOptions::new(&state.cfg.server);
    let counts = std::sync::Arc::default();
    let expiry = tokio::spawn(api::operator::expire_stale(state.clone()));
    let left = api::server::serve(listener, api::app(state), opts, counts, shutdown).await;
    expiry.abort();
    left
}

/// The API served on a loopback port in the background of a bench: its own async runtime
/// (threads named `thread_name`, so a bench can read their CPU time), the connection layer of
/// `state.cfg.server`, until [`Background::stop`].
pub(crate) struct Background {
    rt: tokio::runtime::Runtime,
    addr: SocketAddr,
    stop: std::sync::Arc<tokio::sync::Notify>,
    task: tokio::task::JoinHandle<usize>,
}

impl Background {
    /// Listens on a free loopback port and serves `state` there.
    pub(crate) fn start(state: AppState, thread_name: &str) -> anyhow::Result<Self> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name(thread_name)
            .enable_all()
            .build()
            .context("server runtime")?;
        let (listener, addr) =
            rt.block_on(listen("127.0.0.1:0".parse().context("loopback address")?))?;
        let stop = std::sync::Arc::new(tokio::sync::Notify::new());
        let stopped = stop.clone();
        let task = rt.spawn(async move {
            serve_until(listener, state.bound_to(addr), async move {
                stopped.notified().await;
            })
            .await
        });
        Ok(Self {
            rt,
            addr,
            stop,
            task,
        })
    }

    /// The address it serves on.
    pub(crate) fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops serving and waits for the connections to drain.
    pub(crate) fn stop(self) {
        self.stop.notify_waiters();
        let _ = self.rt.block_on(self.task);
    }
}

/// The listener type [`listen`] gives.
pub(crate) type Listener = TapIo<TcpListener, fn(&mut TcpStream)>;

/// Listens on `addr` with `TCP_NODELAY` on every accepted connection: the server writes small
/// WebSocket frames and a browser rarely answers, so with Nagle on a frame can wait for the
/// delayed ACK of the previous one (tens of ms). Returns the listener and its real address.
pub(crate) async fn listen(addr: SocketAddr) -> anyhow::Result<(Listener, SocketAddr)> {
    let listener = TcpListener::bind(addr)
        .await
        .with_context(|| format!("cannot listen on {addr}"))?;
    let local = listener.local_addr()?;
    let nodelay: fn(&mut TcpStream) = |tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::warn!("cannot set TCP_NODELAY on a connection: {e}");
        }
    };
    Ok((listener.tap_io(nodelay), local))
}

/// Warns when the process may open fewer files than the connection caps need (each connection
/// is a descriptor; a full table would refuse even the e-stop's connection).
fn check_descriptor_limit(server: &pneumarm::config::ServerConfig) {
    #[cfg(target_os = "linux")]
    {
        let need = server.max_connections + api::limits::HEADROOM_CONNECTIONS + 64;
        let soft = rustix::process::getrlimit(rustix::process::Resource::Nofile).current;
        if let Some(soft) = soft
            && soft < need as u64
        {
            tracing::warn!(
                "the descriptor limit ({soft}) is below [server] max_connections + headroom + \
                 64 = {need}: raise it (ulimit -n, LimitNOFILE=) or lower max_connections"
            );
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = server;
}

/// SIGINT, SIGTERM and SIGHUP, installed at once (elsewhere: Ctrl-C).
struct Signals {
    #[cfg(unix)]
    handlers: [(tokio::signal::unix::Signal, &'static str); 3],
}

impl Signals {
    fn new() -> std::io::Result<Self> {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            Ok(Self {
                handlers: [
                    (signal(SignalKind::interrupt())?, "SIGINT"),
                    (signal(SignalKind::terminate())?, "SIGTERM"),
                    (signal(SignalKind::hangup())?, "SIGHUP"),
                ],
            })
        }
        #[cfg(not(unix))]
        Ok(Self {})
    }

    /// The name of the first signal to arrive.
    async fn recv(mut self) -> &'static str {
        #[cfg(unix)]
        {
            let [(a, na), (b, nb), (c, nc)] = &mut self.handlers;
            tokio::select! {
                _ = a.recv() => na,
                _ = b.recv() => nb,
                _ = c.recv() => nc,
            }
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
            "Ctrl-C"
        }
    }
}
