//! [`CanTransport`] over UDP on the loopback interface, carrying cannelloni version-2 datagrams:
//! the way the `cannelloni` tool tunnels a SocketCAN bus, and what the node simulator and the
//! python-can peer speak. Loopback only, by construction.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use super::cannelloni::{self, HEADER_LEN, MAX_DATAGRAM, MAX_FRAME_BYTES};
use super::frame::CanFrame;
use super::transport::{CanTransport, TransportError, wait_readable};

/// One end of a UDP tunnel: frames go to `remote`, frames come from it.
pub struct UdpTransport {
    socket: UdpSocket,
    remote: SocketAddr,
    sequence: u8,
    outbox: Vec<CanFrame>,
    inbox: VecDeque<CanFrame>,
    datagram: Vec<u8>,
    decoded: Vec<CanFrame>,
    /// Datagrams that were not valid cannelloni (skipped).
    pub malformed: u64,
}

impl UdpTransport {
    /// Binds `127.0.0.1:local_port` (0 = any free port) and talks to `127.0.0.1:remote_port`.
    pub fn loopback(local_port: u16, remote_port: u16) -> Result<Self, TransportError> {
        Self::bind(
            SocketAddr::from((Ipv4Addr::LOCALHOST, local_port)),
            SocketAddr::from((Ipv4Addr::LOCALHOST, remote_port)),
        )
    }

    /// Binds `local` and talks to `remote`; both must be loopback addresses.
    pub fn bind(local: SocketAddr, remote: SocketAddr) -> Result<Self, TransportError> {
        for (what, a) in [("local", local), ("remote", remote)] {
            if !a.ip().is_loopback() {
                return Err(TransportError::Setup {
                    what: format!("{what} address {a}"),
                    source: std::io::Error::new(
                        ErrorKind::InvalidInput,
                        "the UDP CAN tunnel is loopback only",
                    ),
                });
            }
        }
        let setup = |what: String| move |source| TransportError::Setup { what, source };
        let socket = UdpSocket::bind(local).map_err(setup(format!("bind UDP {local}")))?;
        // Only datagrams from the peer get through a connected socket.
        socket
            .connect(remote)
            .map_err(setup(format!("connect UDP {remote}")))?;
        // Reads never block; a wait is `poll` on the socket ([`wait_readable`]).
        socket
            .set_nonblocking(true)
            .map_err(setup(format!("non-blocking UDP {local}")))?;
        Ok(Self {
            socket,
            remote,
            sequence: 0,
            outbox: Vec::with_capacity(64),
            inbox: VecDeque::with_capacity(64),
            datagram: Vec::with_capacity(MAX_DATAGRAM),
            decoded: Vec::with_capacity(64),
            malformed: 0,
        })
    }

    /// The bound local address (to learn the port after binding port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, TransportError> {
        Ok(self.socket.local_addr()?)
    }

    /// Points the tunnel at another peer port (tests bind both ends on port 0 first).
    pub fn set_remote(&mut self, remote: SocketAddr) -> Result<(), TransportError> {
        self.socket.connect(remote)?;
        self.remote = remote;
        Ok(())
    }

    /// Takes one datagram if one is queued (no waiting) and returns its first frame, the rest
    /// queued; `Ok(None)` when none is there.
    fn take_datagram(&mut self) -> Result<Option<CanFrame>, TransportError> {
        let mut buf = [0u8; 2048];
        let n = match self.socket.recv(&mut buf) {
            Ok(n) => n,
            // Nothing queued; or the ICMP "port unreachable" of an earlier send to a peer not
            // listening yet (taking the error clears it).
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::ConnectionRefused
                ) =>
            {
                return Ok(None);
            }
            Err(e) => return Err(e.into()),
        };
        self.decoded.clear();
        if let Err(e) = cannelloni::decode(&buf[..n], &mut self.decoded) {
            self.malformed += 1;
            return Err(TransportError::Malformed(e.to_string()));
        }
        self.inbox.extend(self.decoded.drain(..));
        Ok(self.inbox.pop_front())
    }
}

impl CanTransport for UdpTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.outbox.push(*frame);
        if HEADER_LEN + (self.outbox.len() + 1) * MAX_FRAME_BYTES > MAX_DATAGRAM {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), TransportError> {
        if self.outbox.is_empty() {
            return Ok(());
        }
        cannelloni::encode(self.sequence, &self.outbox, &mut self.datagram);
        self.sequence = self.sequence.wrapping_add(1);
        self.outbox.clear();
        match self.socket.send(&self.datagram) {
            Ok(_) => Ok(()),
            // Nobody listening yet (ICMP port unreachable): like a frame nobody acknowledges,
            // the frames are lost; the protocol's timeouts notice.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(()),
            Err(e) if e.raw_os_error() == Some(105) => Err(TransportError::TxQueueFull {
                retries: 0,
                waited_us: 0,
            }),
            Err(e) => Err(e.into()),
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        if let Some(f) = self.inbox.pop_front() {
            return Ok(Some(f));
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.take_datagram()? {
                return Ok(Some(f));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            wait_readable(&self.socket, left)?;
        }
    }

    fn describe(&self) -> String {
        let local = self
            .socket
            .local_addr()
            .map(|a| a.to_string())
            .unwrap_or_else(|_| "?".into());
        format!("cannelloni/UDP {local} → {}", self.remote)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two ends on free loopback ports, each pointed at the other.
    fn pair() -> (UdpTransport, UdpTransport) {
        let mut a = UdpTransport::loopback(0, 9).unwrap();
        let mut b = UdpTransport::loopback(0, 9).unwrap();
        a.set_remote(b.local_addr().unwrap()).unwrap();
        b.set_remote(a.local_addr().unwrap()).unwrap();
        (a, b)
    }

    #[test]
    fn two_ends_exchange_batched_frames() {
        let (mut a, mut b) = pair();
        let frames: Vec<CanFrame> = (1..=200u16)
            .map(|i| CanFrame::new(0x180 + (i % 6), &i.to_le_bytes()).unwrap())
            .collect();
        for f in &frames {
            a.send(f).unwrap();
        }
        a.flush().unwrap();
        let mut got = Vec::new();
        while let Some(f) = b.recv(Duration::from_millis(200)).unwrap() {
            got.push(f);
            if got.len() == frames.len() {
                break;
            }
        }
        assert_eq!(got, frames, "200 frames need two datagrams, order kept");
        assert_eq!(b.recv(Duration::ZERO).unwrap(), None);
    }

    #[test]
    fn a_wait_shorter_than_a_kernel_tick_ends_on_time_or_at_the_frame() {
        let (mut a, mut b) = pair();
        // Nothing comes: a 1 ms wait takes about 1 ms (a socket timeout would take a tick or
        // two, 4-8 ms on a 250 Hz kernel). The median of 21, so one late wake-up of a loaded
        // machine does not decide.
        let mut waited_us: Vec<u128> = (0..21)
            .map(|_| {
                let t0 = Instant::now();
                assert_eq!(b.recv(Duration::from_millis(1)).unwrap(), None);
                t0.elapsed().as_micros()
            })
            .collect();
        waited_us.sort_unstable();
        assert!(
            (1_000..3_000).contains(&waited_us[10]),
            "median wait {} µs for 1 ms: {waited_us:?}",
            waited_us[10]
        );
        // A frame that is there is taken within the wait.
        let f = CanFrame::new(0x181, &[1, 2]).unwrap();
        a.send(&f).unwrap();
        a.flush().unwrap();
        assert_eq!(b.recv(Duration::from_millis(10)).unwrap(), Some(f));
    }

    /// This thread's voluntary context switches so far (each time it went to sleep).
    fn sleeps_so_far() -> u64 {
        let status = std::fs::read_to_string("/proc/thread-self/status").unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
            .and_then(|v| v.trim().parse().ok())
            .unwrap()
    }

    #[test]
    fn a_wait_sleeps_once_instead_of_polling() {
        // The master's control thread waits in here for the nodes' feedback: a wait that wakes
        // up to look (every 100 µs, 10 times a millisecond) takes CPU from the nodes it waits
        // for on a 2-core machine. A blocking wait goes to sleep once.
        let (_a, mut b) = pair();
        let waits = 20;
        let before = sleeps_so_far();
        for _ in 0..waits {
            assert_eq!(b.recv(Duration::from_millis(1)).unwrap(), None);
        }
        let slept = sleeps_so_far() - before;
        assert!(
            (waits..2 * waits).contains(&slept),
            "{slept} sleeps in {waits} waits of 1 ms"
        );
    }

    #[test]
    fn refuses_non_loopback_and_reports_garbage() {
        let e = UdpTransport::bind("0.0.0.0:0".parse().unwrap(), "127.0.0.1:1".parse().unwrap());
        assert!(e.is_err());
        let mut b = UdpTransport::loopback(0, 9).unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        b.set_remote(raw.local_addr().unwrap()).unwrap();
        raw.send_to(&[1, 2, 3], b.local_addr().unwrap()).unwrap();
        assert!(matches!(
            b.recv(Duration::from_millis(500)),
            Err(TransportError::Malformed(_))
        ));
        assert_eq!(b.malformed, 1);
    }
}
