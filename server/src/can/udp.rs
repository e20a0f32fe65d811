//! [`CanTransport`] over UDP on the loopback interface, carrying cannelloni version-2 datagrams:
//! the way the `cannelloni` tool tunnels a SocketCAN bus, and what the node simulator and the
//! python-can peer speak. Loopback only, by construction.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::Duration;

use super::cannelloni::{self, HEADER_LEN, MAX_DATAGRAM, MAX_FRAME_BYTES};
use super::frame::CanFrame;
use super::transport::{CanTransport, TransportError};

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
