//! Zero allocations per cycle, once warm: in the cycle core (plan, reads, events) and in
//! `Controller::step`, and in the `--live` observer's `on_cycle`/`on_event` (its publisher
//! thread and server may allocate; the cycle may not). A counting global allocator sees every
//! allocation of the thread that is counting (tests run in parallel, and the live server's
//! threads allocate by design).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use landing_gear::config::DaemonConfig;
use landing_gear::cycle::{CycleCore, ServoRead};
use landing_gear::land::DEFAULT_SIM_CONFIG;
use landing_gear::telemetry_client::SensorSample;
use landing_gear_protocol::dxl::ErrorBits;
use landing_gear_protocol::telemetry::{RangeStatus, SensorFrame};

struct Counting;

thread_local! {
    // Const-initialised, no destructor: reading it never allocates.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_one() {
    let _ = COUNTING.try_with(|c| {
        if c.get() {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
        }
    });
}

fn counting(on: bool) {
    if on {
        ALLOCATIONS.with(|a| a.set(0));
    }
    COUNTING.with(|c| c.set(on));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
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
    counting(true);
    let events = run(&mut core, 20, 400);
    counting(false);
    let n = allocations();
    assert_eq!(n, 0, "{n} allocations in 380 cycles");
    assert!(
        events > 3,
        "the run went through stages and faults ({events} events)"
    );
}

/// The live view's observer, fed cycles with an estimate, goals and positions and an event per
/// cycle, allocates nothing on the caller's thread, while its server runs (and would
/// allocate on its own threads).
#[test]
fn the_live_observer_allocates_nothing_per_cycle() {
    use landing_gear::bus::{PositionReadout, Reply};
    use landing_gear::daemon::{CycleReport, DaemonEvent, Observer};
    use landing_gear::live::{Feed, LiveServer};

    let cfg = DaemonConfig::from_toml_str(DEFAULT_SIM_CONFIG, "config/sim.toml").unwrap();
    let mut core = CycleCore::new(&cfg).unwrap();
    let start: [u16; 8] =
        std::array::from_fn(|i| (cfg.servos.cw_limit[i] + cfg.servos.ccw_limit[i]) / 2);
    core.handle_startup_positions(&start.map(Some));
    let scenario = landing_gear_hil::scenario::Scenario::builtin("flat").unwrap();
    let mut live = LiveServer::start(
        "127.0.0.1:0".parse().unwrap(),
        Feed::Daemon,
        landing_gear::land::live_setup(&scenario, cfg.kinematics),
    )
    .unwrap();
    let mut readout = PositionReadout {
        attempted: 8,
        ..PositionReadout::default()
    };
    for (i, p) in readout.positions.iter_mut().enumerate() {
        *p = Some(Reply {
            value: start[i],
            alarms: ErrorBits::NONE,
        });
    }
    let period = Duration::from_millis(50);
    let feed = |core: &mut CycleCore, live: &mut LiveServer, from: u32, to: u32| {
        for k in from..to {
            let now = period * k;
            let s = sample(now.as_micros() as u64, 300, [0; 4], [0, 0, 16384]);
            core.handle_sample(now, Some(&s));
            let report = CycleReport {
                tick: k,
                host_time: now,
                sample: Some(&s),
                measurements: core.measurements(),
                output: core.output(),
                goals: core.last_goals(),
                holding: false,
                hold_causes: core.hold_causes(),
                readout: &readout,
                health: Default::default(),
                faults: *core.counts(),
            };
            live.on_cycle(&report);
            live.on_event(now, Some(s.time_us), &DaemonEvent::TelemetryBack);
        }
    };
    feed(&mut core, &mut live, 1, 20);
    // The counter sees this thread's allocations.
    counting(true);
    std::hint::black_box(Box::new(1u64));
    counting(false);
    assert_eq!(allocations(), 1);
    counting(true);
    feed(&mut core, &mut live, 20, 400);
    counting(false);
    let n = allocations();
    let stats = live.finish();
    assert_eq!(n, 0, "{n} allocations in 380 cycles");
    assert!(stats.published > 0, "{stats:?}");
}
