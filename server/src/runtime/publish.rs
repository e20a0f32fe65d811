//! The control loop's ways out, none of which can make the real-time thread wait for a
//! normal-priority one (a lock a reader holds, preempted, would stall the loop: priority
//! inversion).
//!
//! - State: a lock-free latest-value cell ([`ArcSwap`]); readers load the newest snapshot
//!   without blocking the writer or each other. The writer recycles the snapshot it published
//!   two cycles ago when no reader still holds it, so in steady state publishing allocates
//!   nothing.
//! - Faults: the same kind of cell, written on the rare fault and reset paths.
//! - Events and command replies: waking a tokio task from the loop thread would take the async
//!   runtime's scheduler locks, and `broadcast::send` takes the channel's tail lock that every
//!   subscriber's `recv` takes too. So the loop pushes them into a lock-free bounded queue and
//!   unparks a relay thread (a futex wake, no lock), which delivers them, in order, at normal
//!   priority, and logs them (so the loop never writes a log line while it runs).
//! - Recording: every cycle's snapshot, copied into a bounded lock-free queue of its own
//!   ([`RecordTap`]) while a recording runs; the latest-value cell skips cycles, a recording may
//!   not. A full queue drops the snapshot and counts it; the loop never waits for the writer.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

use arc_swap::ArcSwap;
use crossbeam_queue::ArrayQueue;
use pneumarm::protocol::{EventKind, Fault, Mode};
use tokio::sync::{broadcast, oneshot};

use super::stop_lane::{Application, StopLane};
use super::{Event, Reply, Snapshot};

/// Items the relay queue holds; the loop pushes at most a few per cycle, so the relay must fall
/// this far behind (hundreds of ms) before anything is lost.
pub const RELAY_QUEUE: usize = 4096;
/// The relay looks at its queue at least this often even if never unparked.
const RELAY_POLL: Duration = Duration::from_millis(50);

/// The shared latest snapshot.
pub type StateCell = Arc<ArcSwap<Snapshot>>;
/// The shared list of active faults.
pub type FaultCell = Arc<ArcSwap<Vec<Fault>>>;

/// A new state cell holding the default snapshot.
pub fn state_cell() -> StateCell {
    Arc::new(ArcSwap::from_pointee(Snapshot::default()))
}

/// A new, empty fault list.
pub fn fault_cell() -> FaultCell {
    Arc::new(ArcSwap::from_pointee(Vec::new()))
}

/// The loop's side of the state cell.
#[derive(Debug)]
pub struct StateWriter {
    cell: StateCell,
    current: Arc<Snapshot>,
    spare: Option<Arc<Snapshot>>,
    allocations: u64,
}

impl StateWriter {
    /// A writer into `cell`.
    pub fn new(cell: StateCell) -> Self {
        let current = cell.load_full();
        Self {
            cell,
            current,
            spare: None,
            allocations: 0,
        }
    }

    /// Publishes the latest snapshot changed by `fill` (which starts from the last one).
    pub fn publish(&mut self, fill: impl FnOnce(&mut Snapshot)) {
        // A spare a reader still holds stays with that reader (freed on its thread when done);
        // one only the writer holds is reused. No reader can newly reach it: it left the cell.
        let reusable = self.spare.take().filter(|s| Arc::strong_count(s) == 1);
        let mut next = match reusable {
            Some(s) => s,
            None => {
                self.allocations += 1;
                Arc::new(Snapshot::default())
            }
        };
        // Never copies: `next` is held only here.
        let s = Arc::make_mut(&mut next);
        s.clone_from(&self.current);
        fill(s);
        self.cell.store(next.clone());
        self.spare = Some(std::mem::replace(&mut self.current, next));
    }

    /// The snapshot published last.
    pub fn latest(&self) -> &Snapshot {
        &self.current
    }

    /// Snapshots allocated because a reader still held the spare one (steady state: none).
    pub fn allocations(&self) -> u64 {
        self.allocations
    }
}

/// The loop's queue of snapshots for a recording: the loop pushes a copy of every cycle's
/// snapshot while a recording is open (fixed-size: no allocation), the recorder's thread pops
/// them. Nothing here can block the loop: a full queue loses the snapshot and counts it.
#[derive(Debug)]
pub struct RecordTap {
    queue: ArrayQueue<Snapshot>,
    open: AtomicBool,
    dropped: AtomicU64,
}

impl RecordTap {
    /// A closed tap holding up to `capacity` snapshots.
    pub fn new(capacity: usize) -> Self {
        Self {
            queue: ArrayQueue::new(capacity.max(1)),
            open: AtomicBool::new(false),
            dropped: AtomicU64::new(0),
        }
    }

    /// The loop's side: queues a copy of `snapshot` if a recording is open.
    pub fn push(&self, snapshot: &Snapshot) {
        if !self.open.load(Ordering::Acquire) {
            return;
        }
        if self.queue.push(snapshot.clone()).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// The recorder's side: the oldest queued snapshot.
    pub fn pop(&self) -> Option<Snapshot> {
        self.queue.pop()
    }

    /// Starts queueing, from an empty queue and no drops.
    pub fn open(&self) {
        while self.queue.pop().is_some() {}
        self.dropped.store(0, Ordering::Relaxed);
        self.open.store(true, Ordering::Release);
    }

    /// Stops queueing (what is queued stays for [`RecordTap::pop`]).
    pub fn close(&self) {
        self.open.store(false, Ordering::Release);
    }

    /// Snapshots lost to a full queue since [`RecordTap::open`].
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// How many snapshots it holds at most.
    pub fn capacity(&self) -> usize {
        self.queue.capacity()
    }
}

/// Something the loop hands out through the relay.
#[derive(Debug)]
pub enum Outgoing {
    /// An event for the subscribers.
    Event(Event),
    /// A command's answer.
    Reply(oneshot::Sender<Reply>, Reply),
    /// The stop lane's requests up to a number were applied.
    Applied(Arc<StopLane>, Application),
}

/// Delivers outgoing items: what the relay thread does (and the loop itself when built without
/// threads, for tests that drive cycles by hand).
#[derive(Debug, Clone)]
pub struct Delivery {
    events_tx: broadcast::Sender<Event>,
}

impl Delivery {
    /// Delivery to `events_tx`'s subscribers.
    pub fn new(events_tx: broadcast::Sender<Event>) -> Self {
        Self { events_tx }
    }

    fn deliver(&self, item: Outgoing) {
        match item {
            Outgoing::Event(e) => {
                log(&e.kind);
                // No subscriber is fine: events are for whoever listens.
                let _ = self.events_tx.send(e);
            }
            // The requester may have gone away; nothing to do then.
            Outgoing::Reply(tx, r) => {
                let _ = tx.send(r);
            }
            Outgoing::Applied(lane, app) => lane.publish(app),
        }
    }
}

/// The log line of an event: mode changes and faults.
fn log(kind: &EventKind) {
    match kind {
        EventKind::ModeChanged {
            from,
            to: Mode::Fault,
        } => tracing::error!(?from, "mode: fault, valves to the safe state"),
        EventKind::ModeChanged { from, to } => tracing::info!(?from, ?to, "mode"),
        EventKind::Fault(f) => tracing::error!(code = %f.code, message = %f.message, "fault"),
        _ => {}
    }
}

/// The loop's side of the relay.
#[derive(Debug)]
pub struct Outbox {
    queue: Arc<ArrayQueue<Outgoing>>,
    relay: Option<Thread>,
    inline: Option<Delivery>,
    pushed: bool,
    lost: Arc<AtomicU64>,
}

impl Outbox {
    /// An outbox that delivers at once on the calling thread (no relay thread).
    pub fn inline(delivery: Delivery) -> Self {
        Self {
            queue: Arc::new(ArrayQueue::new(1)),
            relay: None,
            inline: Some(delivery),
            pushed: false,
            lost: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Hands `item` out: queued for the relay (or delivered, inline).
    pub fn push(&mut self, item: Outgoing) {
        if let Some(d) = &self.inline {
            d.deliver(item);
            return;
        }
        match self.queue.push(item) {
            Ok(()) => self.pushed = true,
            // Counted here, logged by the relay.
            Err(_) => {
                self.lost.fetch_add(1, Ordering::Relaxed);
                self.pushed = true;
            }
        }
    }

    /// Wakes the relay if anything was queued since the last call (once per cycle).
    pub fn flush(&mut self) {
        if std::mem::take(&mut self.pushed)
            && let Some(t) = &self.relay
        {
            t.unpark();
        }
    }
}

/// The running relay thread.
#[derive(Debug)]
pub struct Relay {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Relay {
    /// Starts the relay thread and returns it with the loop's outbox into it. A panic while
    /// delivering an item calls `on_panic` (the runtime has the loop latch `fault`) and the relay
    /// goes on with the next item.
    pub fn start(
        delivery: Delivery,
        on_panic: impl Fn() + Send + 'static,
    ) -> std::io::Result<(Self, Outbox)> {
        let queue = Arc::new(ArrayQueue::new(RELAY_QUEUE));
        let stop = Arc::new(AtomicBool::new(false));
        let lost = Arc::new(AtomicU64::new(0));
        let (q, s, l) = (queue.clone(), stop.clone(), lost.clone());
        let thread = std::thread::Builder::new()
            .name("loop-relay".into())
            .spawn(move || {
                let mut lost_seen = 0;
                loop {
                    // Read the flag before draining, so the items of the loop's last cycle
                    // (pushed before it set the flag) are delivered.
                    let stopping = s.load(Ordering::Acquire);
                    while let Some(item) = q.pop() {
                        let delivered =
                            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                                delivery.deliver(item)
                            }));
                        if delivered.is_err() {
                            on_panic();
                        }
                    }
                    let lost_now = l.load(Ordering::Relaxed);
                    if lost_now > lost_seen {
                        tracing::error!(
                            lost = lost_now,
                            "the relay fell {RELAY_QUEUE} items behind: events or replies were lost"
                        );
                        lost_seen = lost_now;
                    }
                    if stopping {
                        break;
                    }
                    std::thread::park_timeout(RELAY_POLL);
                }
            })?;
        let outbox = Outbox {
            queue,
            relay: Some(thread.thread().clone()),
            inline: None,
            pushed: false,
            lost,
        };
        Ok((
            Self {
                stop,
                thread: Some(thread),
            },
            outbox,
        ))
    }

    /// Delivers what is queued, then ends the thread.
    pub fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            if t.join().is_err() {
                tracing::error!("the relay thread panicked");
            }
        }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pneumarm::protocol::{EventKind, Mode};

    #[test]
    fn publishing_recycles_snapshots_no_reader_holds() {
        let cell = state_cell();
        let mut w = StateWriter::new(cell.clone());
        for k in 1..=100 {
            w.publish(|s| s.cycle = k);
        }
        // Two buffers in turn (the cell's initial one and one more): one allocation in all.
        assert_eq!(w.allocations(), 1);
        assert_eq!(cell.load().cycle, 100);
        // A reader holding a snapshot gets to keep it; the writer allocates a fresh one.
        let held = cell.load_full();
        w.publish(|s| s.cycle = 101);
        w.publish(|s| s.cycle = 102);
        assert_eq!(held.cycle, 100);
        assert_eq!(cell.load().cycle, 102);
        assert_eq!(w.allocations(), 2);
        // Fields `fill` leaves alone carry over from the last snapshot.
        w.publish(|s| s.time_s = 1.5);
        let s = cell.load();
        assert_eq!((s.cycle, s.time_s), (102, 1.5));
    }

    fn event(seq: u64) -> Outgoing {
        Outgoing::Event(Event {
            seq,
            time_s: 0.0,
            kind: EventKind::ModeChanged {
                from: Mode::Idle,
                to: Mode::Holding,
            },
        })
    }

    #[test]
    fn the_relay_delivers_in_order_and_drains_on_shutdown() {
        let (tx, mut rx) = broadcast::channel(64);
        let (mut relay, mut outbox) = Relay::start(Delivery::new(tx), || {}).unwrap();
        let (reply_tx, mut reply_rx) = oneshot::channel();
        for seq in 1..=10 {
            outbox.push(event(seq));
        }
        outbox.push(Outgoing::Reply(reply_tx, Ok(Mode::Holding)));
        outbox.flush();
        relay.shutdown();
        let seqs: Vec<u64> = std::iter::from_fn(|| rx.try_recv().ok().map(|e| e.seq)).collect();
        assert_eq!(seqs, (1..=10).collect::<Vec<_>>());
        assert_eq!(reply_rx.try_recv().unwrap(), Ok(Mode::Holding));
    }

    #[test]
    fn the_record_tap_queues_only_while_open_and_counts_what_does_not_fit() {
        let tap = RecordTap::new(3);
        let snap = |cycle| Snapshot {
            cycle,
            ..Snapshot::default()
        };
        tap.push(&snap(1));
        assert!(tap.pop().is_none(), "closed: nothing queued");
        tap.open();
        for k in 2..=6 {
            tap.push(&snap(k));
        }
        assert_eq!(tap.dropped(), 2);
        let cycles: Vec<u64> = std::iter::from_fn(|| tap.pop().map(|s| s.cycle)).collect();
        assert_eq!(cycles, [2, 3, 4]);
        tap.close();
        tap.push(&snap(7));
        assert!(tap.pop().is_none());
        tap.open();
        assert_eq!(tap.dropped(), 0, "a new recording starts without drops");
    }

    #[test]
    fn an_inline_outbox_delivers_at_once() {
        let (tx, mut rx) = broadcast::channel(4);
        let mut outbox = Outbox::inline(Delivery::new(tx));
        outbox.push(event(7));
        assert_eq!(rx.try_recv().unwrap().seq, 7);
    }
}
