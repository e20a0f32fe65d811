//! The boundary to a bus: [`CanTransport`] and its in-memory backend. The UDP (cannelloni) and
//! SocketCAN backends live in `udp.rs` and `socketcan.rs`.

use std::collections::VecDeque;
use std::os::fd::AsFd;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::Duration;

use rustix::event::{PollFd, PollFlags, Timespec};

use super::frame::CanFrame;

/// Why a transport call failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The transmit queue stayed full after the retries (ENOBUFS on SocketCAN).
    #[error("transmit queue full after {retries} retries over {waited_us} µs (ENOBUFS)")]
    TxQueueFull {
        /// Retries made.
        retries: u32,
        /// Time spent retrying, µs.
        waited_us: u64,
    },
    /// The other end is gone.
    #[error("peer disconnected")]
    Disconnected,
    /// Something arrived that is not a valid frame (bad datagram).
    #[error("malformed input: {0}")]
    Malformed(String),
    /// Opening or configuring the transport failed.
    #[error("{what}: {source}")]
    Setup {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Another I/O error.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// A CAN bus as one node sees it. Frames queued by `send` may be batched until `flush` (the UDP
/// backend packs one datagram per flush); `recv` returns one frame, waiting at most `timeout`
/// (zero = poll).
pub trait CanTransport: Send {
    /// Queues or sends one frame.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;
    /// Pushes out anything `send` batched.
    fn flush(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
    /// Receives one frame, waiting at most `timeout`; `Ok(None)` when nothing came.
    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError>;
    /// A description for logs (`can0`, `udp 127.0.0.1:5000 → :5001`, `memory`).
    fn describe(&self) -> String;
}

/// Blocks until `fd` has something to read or `timeout` has passed, whichever is first, using
/// no CPU meanwhile: `poll` (`ppoll` on Linux, with a nanosecond timeout) sleeps on a
/// high-resolution timer, so a 0.1-2 ms wait ends on time. A socket receive timeout
/// (`SO_RCVTIMEO`) counts in kernel ticks instead and blocks about 8 ms for those (docs/can.md).
/// A signal ends the wait early; callers loop to their deadline.
pub(crate) fn wait_readable(fd: &impl AsFd, timeout: Duration) -> Result<(), TransportError> {
    let ts = Timespec::try_from(timeout)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "wait beyond time_t"))?;
    let mut fds = [PollFd::new(fd, PollFlags::IN)];
    match rustix::event::poll(&mut fds, Some(&ts)) {
        Ok(_) | Err(rustix::io::Errno::INTR) => Ok(()),
        Err(e) => Err(std::io::Error::from(e).into()),
    }
}

/// One end of an in-memory bus between exactly two parties (the master and the node set).
/// Bounded: a full queue is [`TransportError::TxQueueFull`], as ENOBUFS is on a real interface.
pub struct MemoryTransport {
    tx: SyncSender<CanFrame>,
    rx: Receiver<CanFrame>,
    pending: VecDeque<CanFrame>,
}

impl MemoryTransport {
    /// Two connected ends, each able to queue `capacity` frames towards the other.
    pub fn pair(capacity: usize) -> (Self, Self) {
        let (tx_a, rx_b) = std::sync::mpsc::sync_channel(capacity);
        let (tx_b, rx_a) = std::sync::mpsc::sync_channel(capacity);
        (
            Self {
                tx: tx_a,
                rx: rx_a,
                pending: VecDeque::new(),
            },
            Self {
                tx: tx_b,
                rx: rx_b,
                pending: VecDeque::new(),
            },
        )
    }
}

impl CanTransport for MemoryTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        match self.tx.try_send(*frame) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => Err(TransportError::TxQueueFull {
                retries: 0,
                waited_us: 0,
            }),
            Err(TrySendError::Disconnected(_)) => Err(TransportError::Disconnected),
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        if let Some(f) = self.pending.pop_front() {
            return Ok(Some(f));
        }
        let got = if timeout.is_zero() {
            self.rx.try_recv().map_err(|e| match e {
                std::sync::mpsc::TryRecvError::Empty => None,
                std::sync::mpsc::TryRecvError::Disconnected => Some(TransportError::Disconnected),
            })
        } else {
            self.rx.recv_timeout(timeout).map_err(|e| match e {
                std::sync::mpsc::RecvTimeoutError::Timeout => None,
                std::sync::mpsc::RecvTimeoutError::Disconnected => {
                    Some(TransportError::Disconnected)
                }
            })
        };
        match got {
            Ok(f) => Ok(Some(f)),
            Err(None) => Ok(None),
            Err(Some(e)) => Err(e),
        }
    }

    fn describe(&self) -> String {
        "memory".into()
    }
}

/// Bounded retry with exponential backoff for a full transmit queue: the tx queue of a real
/// interface holds 10 frames by default and the master queues up to 8 per cycle, so a short
/// wait for the controller to drain it is normal; a queue that stays full is an error.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    /// First wait.
    pub first: Duration,
    /// Longest single wait.
    pub max_step: Duration,
    /// Total time budget; past it the send fails.
    pub budget: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        // 13 frames of ≤ 135 bits at 1 Mbit/s drain in ≈ 1.8 ms: a 2 ms budget covers a full
        // cycle's burst without letting one send eat a 5 ms control period.
        Self {
            first: Duration::from_micros(50),
            max_step: Duration::from_micros(400),
            budget: Duration::from_millis(2),
        }
    }
}

impl Backoff {
    /// Runs `attempt` until it stops reporting "queue full" (`Ok(false)`), sleeping with
    /// exponential backoff in between, within the budget.
    pub fn run(
        &self,
        mut attempt: impl FnMut() -> Result<bool, TransportError>,
    ) -> Result<(), TransportError> {
        let start = std::time::Instant::now();
        let mut step = self.first;
        let mut retries = 0;
        loop {
            if attempt()? {
                return Ok(());
            }
            let waited = start.elapsed();
            if waited >= self.budget {
                return Err(TransportError::TxQueueFull {
                    retries,
                    waited_us: waited.as_micros() as u64,
                });
            }
            std::thread::sleep(step.min(self.budget - waited));
            step = (step * 2).min(self.max_step);
            retries += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_pair_carries_frames_and_reports_a_full_queue() {
        let (mut a, mut b) = MemoryTransport::pair(2);
        let f = CanFrame::new(0x80, &[]).unwrap();
        a.send(&f).unwrap();
        a.send(&f).unwrap();
        assert!(matches!(
            a.send(&f),
            Err(TransportError::TxQueueFull { .. })
        ));
        assert_eq!(b.recv(Duration::ZERO).unwrap(), Some(f));
        assert_eq!(b.recv(Duration::from_millis(1)).unwrap(), Some(f));
        assert_eq!(b.recv(Duration::ZERO).unwrap(), None);
        drop(a);
        assert!(matches!(
            b.recv(Duration::ZERO),
            Err(TransportError::Disconnected)
        ));
    }

    #[test]
    fn backoff_retries_then_gives_up() {
        let b = Backoff {
            first: Duration::from_micros(10),
            max_step: Duration::from_millis(2),
            // Generous: sleeps overshoot on a loaded machine; the bound, not the count, matters.
            budget: Duration::from_millis(30),
        };
        let mut n = 0;
        b.run(|| {
            n += 1;
            Ok(n == 3)
        })
        .unwrap();
        assert_eq!(n, 3);
        let e = b.run(|| Ok(false)).unwrap_err();
        assert!(
            matches!(e, TransportError::TxQueueFull { retries, waited_us } if retries >= 1 && waited_us >= 30_000),
            "{e}"
        );
    }
}
