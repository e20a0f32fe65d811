//! [`CanTransport`] over UDP on the loopback interface, carrying cannelloni version-2 datagrams:
//! the way the `cannelloni` tool tunnels a SocketCAN bus, and what the node simulator and the
//! python-can peer speak. Loopback only, by construction.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use super::cannelloni::{self, HEADER_LEN, MAX_DATAGRAM, MAX_FRAME_BYTES};
use super::frame::CanFrame;
use super::transport::{CanTransport, TransportError};

/// Waits shorter than this poll the socket in short sleeps instead of setting its receive
/// timeout: a socket timeout counts in kernel ticks (a 0.1-2 ms `SO_RCVTIMEO` blocks about 8 ms
/// on the machine of docs/results.md), far longer than the emulated nodes' 1 ms step.
const COARSE_WAIT: Duration = Duration::from_millis(20);
/// Longest sleep between looks at the socket in a short wait.
const POLL_SLICE: Duration = Duration::from_micros(100);

/// One end of a UDP tunnel: frames go to `remote`, frames come from it.
pub struct UdpTransport {
    socket: UdpSocket,
    remote: SocketAddr,
    sequence: u8,
    outbox: Vec<CanFrame>,
    inbox: VecDeque<CanFrame>,
    datagram: Vec<u8>,
    decoded: Vec<CanFrame>,
    nonblocking: bool,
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
        let socket = UdpSocket::bind(local).map_err(|source| TransportError::Setup {
            what: format!("bind UDP {local}"),
            source,
        })?;
        // Only datagrams from the peer get through a connected socket.
        socket
            .connect(remote)
            .map_err(|source| TransportError::Setup {
                what: format!("connect UDP {remote}"),
                source,
            })?;
        Ok(Self {
            socket,
            remote,
            sequence: 0,
            outbox: Vec::with_capacity(64),
            inbox: VecDeque::with_capacity(64),
            datagram: Vec::with_capacity(MAX_DATAGRAM),
            decoded: Vec::with_capacity(64),
            nonblocking: false,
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

    /// Waits up to `timeout` (the socket's receive timeout; zero: no wait) for one datagram and
    /// returns its first frame, the rest queued.
    fn recv_datagram(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        self.set_wait(timeout)?;
        let mut buf = [0u8; 2048];
        let n = match self.socket.recv(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::ConnectionRefused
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

    fn set_wait(&mut self, timeout: Duration) -> std::io::Result<()> {
        if timeout.is_zero() {
            if !self.nonblocking {
                self.socket.set_nonblocking(true)?;
                self.nonblocking = true;
            }
        } else {
            if self.nonblocking {
                self.socket.set_nonblocking(false)?;
                self.nonblocking = false;
            }
            self.socket.set_read_timeout(Some(timeout))?;
        }
        Ok(())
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
        if timeout.is_zero() || timeout >= COARSE_WAIT {
            return self.recv_datagram(timeout);
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.recv_datagram(Duration::ZERO)? {
                return Ok(Some(f));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            std::thread::sleep((deadline - now).min(POLL_SLICE));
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

    #[test]
    fn two_ends_exchange_batched_frames() {
        let mut a = UdpTransport::loopback(0, 9).unwrap();
        let mut b = UdpTransport::loopback(0, 9).unwrap();
        a.set_remote(b.local_addr().unwrap()).unwrap();
        b.set_remote(a.local_addr().unwrap()).unwrap();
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
        let mut a = UdpTransport::loopback(0, 9).unwrap();
        let mut b = UdpTransport::loopback(0, 9).unwrap();
        a.set_remote(b.local_addr().unwrap()).unwrap();
        b.set_remote(a.local_addr().unwrap()).unwrap();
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
