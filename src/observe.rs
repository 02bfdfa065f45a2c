//! Observer plumbing: one daemon, several sinks (recorder, `--mavlink`, `--live`).
//!
//! The daemon takes one `&mut dyn Observer`; [`Tee`] hands every cycle and event to two, and
//! nests for more. With a [`LandObserver`] first (the recorder), the tee is a `LandObserver`
//! too: the bus tap, the start-up report and the plant's ground truth go to the first only.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::time::Duration;

use crate::bus::BusTap;
use crate::daemon::{CycleReport, DaemonEvent, Observer, StartupReport};
use crate::land::LandObserver;
use crate::record::Truth;

/// Two observers as one: each gets every cycle and event, the first before the second.
pub struct Tee<'a, 'b, A: ?Sized, B: ?Sized> {
    /// Called first.
    pub first: &'a mut A,
    /// Called second.
    pub second: &'b mut B,
}

impl<A: Observer + ?Sized, B: Observer + ?Sized> Observer for Tee<'_, '_, A, B> {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        self.first.on_cycle(report);
        self.second.on_cycle(report);
    }

    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        self.first.on_event(host_time, board_time_us, event);
        self.second.on_event(host_time, board_time_us, event);
    }

    fn take_landing_reset(&mut self) -> bool {
        // Both are polled: a request must not stay queued behind the other's answer.
        let a = self.first.take_landing_reset();
        let b = self.second.take_landing_reset();
        a || b
    }

    fn live_counters(&self) -> Option<crate::live::LiveCounters> {
        self.first
            .live_counters()
            .or_else(|| self.second.live_counters())
    }
}

impl<A: LandObserver + ?Sized, B: Observer + ?Sized> LandObserver for Tee<'_, '_, A, B> {
    fn bus_tap(&mut self) -> Option<BusTap> {
        self.first.bus_tap()
    }

    fn on_startup(&mut self, report: &StartupReport) {
        self.first.on_startup(report);
    }

    fn on_truth(&mut self, truth: &Truth) {
        self.first.on_truth(truth);
    }
}

/// Hands `item` to a sink's bounded queue without waiting: a full (or closed) queue drops it
/// and counts it in `dropped`. What an observer that feeds a thread does in the cycle.
pub fn offer_or_count<T>(tx: &SyncSender<T>, dropped: &AtomicU64, item: T) {
    match tx.try_send(item) {
        Ok(()) => {}
        Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
            dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}
