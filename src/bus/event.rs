//! The transaction log hook: every packet the master puts on or takes off the bus, with its time.
//!
//! The master calls a [`BusTap`] synchronously with a borrowed [`BusEvent`], so logging costs no
//! allocation unless the tap copies. Two taps:
//!
//! * [`ring_tap`], the recorder's: copies each packet into a preallocated fixed-size slot of a
//!   bounded ring ([`BusRing`]) that another thread drains. Nothing is allocated per packet and,
//!   by default, the bus never waits: a full ring drops the packet and counts it.
//! * [`channel_tap`]: an owned copy per packet into an unbounded channel. It allocates per
//!   packet and grows without bound when the reader stalls; for tests and tools, not for a
//!   control loop.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, TryLockError};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::time::Instant;

/// Which way bytes went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// An instruction packet written by the master.
    ToBus,
    /// A status packet decoded from the bus (including replies later rejected for a wrong ID).
    FromBus,
    /// Stale bytes found waiting before a request and thrown away.
    Discarded,
}

/// One packet (or run of discarded bytes) on the bus.
#[derive(Debug, Clone, Copy)]
pub struct BusEvent<'a> {
    /// When it was written, decoded or discarded (tokio clock, so paused test time works).
    pub t: Instant,
    /// Direction.
    pub dir: Direction,
    /// The bytes: a whole packet from header to checksum for `ToBus`/`FromBus`.
    pub bytes: &'a [u8],
}

impl BusEvent<'_> {
    /// A copy that owns its bytes (allocates).
    pub fn to_owned_event(&self) -> OwnedBusEvent {
        OwnedBusEvent {
            t: self.t,
            dir: self.dir,
            bytes: self.bytes.to_vec(),
        }
    }
}

/// A [`BusEvent`] that owns its bytes, for sending to another task.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OwnedBusEvent {
    /// When it happened.
    pub t: Instant,
    /// Direction.
    pub dir: Direction,
    /// The bytes.
    pub bytes: Vec<u8>,
}

/// Receives every bus event, synchronously, on the master's task. Must not block.
pub type BusTap = Box<dyn FnMut(&BusEvent<'_>) + Send>;

/// A tap that forwards owned copies into `tx`. Events are dropped silently once the receiver is
/// gone (recording stopped), so the bus never fails because of the reader.
///
/// It allocates for every packet and the channel is unbounded: use [`ring_tap`] where the bus
/// runs a control loop.
pub fn channel_tap(tx: mpsc::UnboundedSender<OwnedBusEvent>) -> BusTap {
    Box::new(move |event: &BusEvent<'_>| {
        let _ = tx.send(event.to_owned_event());
    })
}

/// Bytes one ring slot holds: the longest Dynamixel 1.0 packet (header, ID, LEN, LEN ≤ 255
/// bytes of instruction, parameters and checksum), rounded up. A longer run of discarded bytes
/// is cut to this and counted as truncated.
pub const BUS_SLOT_BYTES: usize = 260;

/// One packet copied out of a [`BusRing`].
#[derive(Debug, Clone, Copy)]
pub struct BusSlot {
    /// When it was written, decoded or discarded.
    pub t: Instant,
    /// Direction.
    pub dir: Direction,
    len: u16,
    original_len: usize,
    data: [u8; BUS_SLOT_BYTES],
}

impl BusSlot {
    fn empty() -> Self {
        Self {
            t: Instant::now(),
            dir: Direction::ToBus,
            len: 0,
            original_len: 0,
            data: [0; BUS_SLOT_BYTES],
        }
    }

    fn fill(&mut self, event: &BusEvent<'_>) -> bool {
        let kept = event.bytes.len().min(BUS_SLOT_BYTES);
        self.t = event.t;
        self.dir = event.dir;
        self.data[..kept].copy_from_slice(&event.bytes[..kept]);
        // kept <= BUS_SLOT_BYTES < u16::MAX.
        self.len = kept as u16;
        self.original_len = event.bytes.len();
        kept < event.bytes.len()
    }

    /// The bytes kept (all of them unless [`is_truncated`](Self::is_truncated)).
    pub fn bytes(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// How many bytes the event had.
    pub fn original_len(&self) -> usize {
        self.original_len
    }

    /// True when the event was longer than [`BUS_SLOT_BYTES`] and only its start was kept.
    pub fn is_truncated(&self) -> bool {
        self.original_len > usize::from(self.len)
    }
}

/// What [`ring_tap`] does with a packet when every slot is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RingFull {
    /// Drop the packet and count it: the bus never waits for the reader (real time).
    #[default]
    Drop,
    /// Wait, polling, for the reader to free a slot, at most this long per packet; then drop and
    /// count. For lockstep, where no simulated time passes while the bus waits and a complete
    /// recording is worth the wall time. Gives up at once when the reader is gone.
    Wait(Duration),
}

/// How often a waiting tap looks for a free slot.
const WAIT_POLL: Duration = Duration::from_micros(50);

struct Shared {
    slots: Box<[Mutex<BusSlot>]>,
    /// Packets committed so far; the producer alone stores it.
    written: AtomicU64,
    /// Packets taken so far; the reader alone stores it.
    read: AtomicU64,
    dropped: AtomicU64,
    truncated: AtomicU64,
    reader_gone: AtomicBool,
}

impl Shared {
    fn capacity(&self) -> u64 {
        self.slots.len() as u64
    }

    fn has_room(&self, written: u64) -> bool {
        written.wrapping_sub(self.read.load(Ordering::Acquire)) < self.capacity()
    }

    /// Producer side: copies `event` into the next slot, or counts it dropped.
    fn push(&self, event: &BusEvent<'_>, full: RingFull) {
        let w = self.written.load(Ordering::Relaxed);
        if !self.has_room(w) && !self.wait_for_room(w, full) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let index = (w % self.capacity()) as usize;
        // The reader only locks slots below `written` that it has not released, so this slot is
        // free and the lock uncontended; `try_lock` keeps the bus from ever blocking on it.
        let mut slot = match self.slots[index].try_lock() {
            Ok(s) => s,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                return;
            }
        };
        if slot.fill(event) {
            self.truncated.fetch_add(1, Ordering::Relaxed);
        }
        drop(slot);
        self.written.store(w.wrapping_add(1), Ordering::Release);
    }

    fn wait_for_room(&self, written: u64, full: RingFull) -> bool {
        let RingFull::Wait(limit) = full else {
            return false;
        };
        let start = std::time::Instant::now();
        loop {
            // Room first: a reader that freed a slot and then went away still gets the packet.
            if self.has_room(written) {
                return true;
            }
            if self.reader_gone.load(Ordering::Acquire) || start.elapsed() >= limit {
                return false;
            }
            std::thread::sleep(WAIT_POLL);
        }
    }

    fn lock(&self, index: usize) -> MutexGuard<'_, BusSlot> {
        match self.slots[index].lock() {
            Ok(s) => s,
            Err(p) => p.into_inner(),
        }
    }
}

/// The reading end of a [`ring_tap`]: a bounded single-producer, single-consumer ring of
/// fixed-size packet slots, all allocated up front.
///
/// Packets are numbered from 0 in the order the tap saw them; [`BusRingCounters::written`] is
/// the number of the next one, so a reader can take exactly the packets seen before some moment
/// ([`pop_before`](Self::pop_before)).
pub struct BusRing {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for BusRing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BusRing")
            .field("capacity", &self.shared.capacity())
            .field("counters", &self.counters())
            .finish()
    }
}

impl BusRing {
    /// Slots in the ring.
    pub fn capacity(&self) -> usize {
        self.shared.slots.len()
    }

    /// A handle on the ring's counters, for another thread or task.
    pub fn counters(&self) -> BusRingCounters {
        BusRingCounters {
            shared: Arc::clone(&self.shared),
        }
    }

    /// Takes the oldest packet, if any.
    pub fn pop(&mut self) -> Option<BusSlot> {
        self.pop_before(u64::MAX)
    }

    /// Takes the oldest packet if its number is below `mark` (a value of
    /// [`BusRingCounters::written`]).
    pub fn pop_before(&mut self, mark: u64) -> Option<BusSlot> {
        let s = &self.shared;
        let r = s.read.load(Ordering::Relaxed);
        let w = s.written.load(Ordering::Acquire);
        if r >= w || r >= mark {
            return None;
        }
        let slot = *s.lock((r % s.capacity()) as usize);
        s.read.store(r.wrapping_add(1), Ordering::Release);
        Some(slot)
    }
}

impl Drop for BusRing {
    fn drop(&mut self) {
        // A tap waiting for room must not wait for a reader that is gone.
        self.shared.reader_gone.store(true, Ordering::Release);
    }
}

/// Read-only view of a [`BusRing`]'s counters (cheap atomics; no allocation).
#[derive(Clone)]
pub struct BusRingCounters {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for BusRingCounters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BusRingCounters")
            .field("written", &self.written())
            .field("dropped", &self.dropped())
            .field("truncated", &self.truncated())
            .finish()
    }
}

impl BusRingCounters {
    /// Packets committed to the ring so far (also the number of the next one).
    pub fn written(&self) -> u64 {
        self.shared.written.load(Ordering::Acquire)
    }

    /// Packets dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Packets longer than [`BUS_SLOT_BYTES`], kept cut.
    pub fn truncated(&self) -> u64 {
        self.shared.truncated.load(Ordering::Relaxed)
    }
}

/// A tap that copies every packet into a ring of `capacity` (at least 1) preallocated slots,
/// and the ring's reading end. `full` says what a packet meets when the reader is behind.
pub fn ring_tap(capacity: usize, full: RingFull) -> (BusTap, BusRing) {
    let slots: Box<[Mutex<BusSlot>]> = (0..capacity.max(1))
        .map(|_| Mutex::new(BusSlot::empty()))
        .collect();
    let shared = Arc::new(Shared {
        slots,
        written: AtomicU64::new(0),
        read: AtomicU64::new(0),
        dropped: AtomicU64::new(0),
        truncated: AtomicU64::new(0),
        reader_gone: AtomicBool::new(false),
    });
    let producer = Arc::clone(&shared);
    let tap: BusTap = Box::new(move |event: &BusEvent<'_>| producer.push(event, full));
    (tap, BusRing { shared })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn event(dir: Direction, bytes: &[u8]) -> BusEvent<'_> {
        BusEvent {
            t: Instant::now(),
            dir,
            bytes,
        }
    }

    #[test]
    fn ring_keeps_order_counts_drops_and_truncations() {
        let (mut tap, mut ring) = ring_tap(3, RingFull::Drop);
        let counters = ring.counters();
        for k in 0..5u8 {
            tap(&event(Direction::ToBus, &[0xFF, 0xFF, k]));
        }
        assert_eq!(counters.written(), 3);
        assert_eq!(counters.dropped(), 2);
        let got: Vec<u8> = std::iter::from_fn(|| ring.pop())
            .map(|s| s.bytes()[2])
            .collect();
        assert_eq!(got, [0, 1, 2]);

        let long = [0xAB; 300];
        tap(&event(Direction::Discarded, &long));
        let s = ring.pop().unwrap();
        assert!(s.is_truncated());
        assert_eq!((s.bytes().len(), s.original_len()), (BUS_SLOT_BYTES, 300));
        assert_eq!(s.dir, Direction::Discarded);
        assert_eq!(counters.truncated(), 1);
    }

    #[test]
    fn pop_before_stops_at_the_mark() {
        let (mut tap, mut ring) = ring_tap(8, RingFull::Drop);
        tap(&event(Direction::ToBus, &[1]));
        tap(&event(Direction::FromBus, &[2]));
        let mark = ring.counters().written();
        tap(&event(Direction::ToBus, &[3]));
        assert_eq!(ring.pop_before(mark).unwrap().bytes(), [1]);
        assert_eq!(ring.pop_before(mark).unwrap().bytes(), [2]);
        assert!(ring.pop_before(mark).is_none());
        assert_eq!(ring.pop().unwrap().bytes(), [3]);
        assert!(ring.pop().is_none());
    }

    #[test]
    fn a_waiting_tap_waits_for_the_reader_and_gives_up_when_it_is_gone() {
        let (mut tap, mut ring) = ring_tap(1, RingFull::Wait(Duration::from_secs(5)));
        let counters = ring.counters();
        tap(&event(Direction::ToBus, &[1]));
        let reader = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            let first = ring.pop().map(|s| s.bytes()[0]);
            // Gone: the next full-ring wait gives up at once.
            drop(ring);
            first
        });
        tap(&event(Direction::ToBus, &[2]));
        assert_eq!(reader.join().unwrap(), Some(1));
        assert_eq!(counters.dropped(), 0);
        let t = std::time::Instant::now();
        tap(&event(Direction::ToBus, &[3]));
        assert!(t.elapsed() < Duration::from_secs(1));
        assert_eq!(counters.dropped(), 1);
    }
}
