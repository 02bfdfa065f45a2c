//! Zero allocations per cycle, once warm: in the cycle core (plan, reads, events) and in
//! `Controller::step`. A counting global allocator sees every allocation of this test binary.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use landing_gear::config::DaemonConfig;
use landing_gear::cycle::{CycleCore, ServoRead};
use landing_gear::land::DEFAULT_SIM_CONFIG;
use landing_gear::telemetry_client::SensorSample;
use landing_gear_protocol::dxl::ErrorBits;
use landing_gear_protocol::telemetry::{RangeStatus, SensorFrame};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn sample(us: u64, range_mm: u16, fsr: [u16; 4], accel: [i16; 3]) -> SensorSample {
    SensorSample {
        frame: SensorFrame {
            board_time_us: us as u32,
            seq: (us / 50_000) as u16,
            accel,
            fsr,
            range_mm,
            range_status: RangeStatus(RangeStatus::FRESH | RangeStatus::VALID),
            ..SensorFrame::default()
        },
        time_us: us,
        lost_before: 0,
    }
}

/// One descent through every stage (flight, approach, touchdowns, landing, lock), with
/// faults (a missing servo, silence) on the way, driven through the core.
#[test]
fn the_core_and_the_controller_allocate_nothing_per_cycle() {
    let cfg = DaemonConfig::from_toml_str(DEFAULT_SIM_CONFIG, "config/sim.toml").unwrap();
    let mut core = CycleCore::new(&cfg).unwrap();
    let start: [u16; 8] =
        std::array::from_fn(|i| (cfg.servos.cw_limit[i] + cfg.servos.ccw_limit[i]) / 2);
    core.handle_startup_positions(&start.map(Some));
    let period = Duration::from_millis(50);
    let run = |core: &mut CycleCore, from: u32, to: u32| {
        let mut events = 0u64;
        for k in from..to {
            let now = period * k;
            let us = now.as_micros() as u64;
            // Descend from 800 mm to touchdown at k = 80, feet loaded from k = 90 on.
            let range = 800u16.saturating_sub((k as u16).saturating_mul(8)).max(40);
            let fsr = if k > 90 {
                [1300; 4]
            } else if k > 80 {
                [500, 0, 500, 0]
            } else {
                [0; 4]
            };
            let s = sample(us, range, fsr, [0, 0, 16384]);
            let silent = (150..160).contains(&k);
            core.handle_sample(now, (!silent).then_some(&s));
            let reads: [ServoRead; 8] = std::array::from_fn(|i| {
                if (120..130).contains(&k) && i == 2 {
                    ServoRead::Missed
                } else {
                    ServoRead::Position {
                        ticks: start[i],
                        alarms: ErrorBits::NONE,
                    }
                }
            });
            core.handle_reads(now, &reads);
            while core.poll_event().is_some() {
                events += 1;
            }
        }
        events
    };
    // Warm up: the first cycles may size nothing, but let any lazy state settle.
    run(&mut core, 1, 20);
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.store(true, Ordering::Relaxed);
    let events = run(&mut core, 20, 400);
    COUNTING.store(false, Ordering::Relaxed);
    let n = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(n, 0, "{n} allocations in 380 cycles");
    assert!(
        events > 3,
        "the run went through stages and faults ({events} events)"
    );
}
