//! The fault policy, row by row, against the sans-IO cycle core in virtual time (README "Fault
//! policy"). No links, no clock: the test hands the core the time, the samples and what each
//! servo answered, and checks the plan and the events.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use landing_gear::config::DaemonConfig;
use landing_gear::cycle::{CycleCore, CycleEvent, Plan, ServoFault, ServoRead};
use landing_gear::land::DEFAULT_SIM_CONFIG;
use landing_gear::telemetry_client::SensorSample;
use landing_gear_protocol::dxl::ErrorBits;
use landing_gear_protocol::telemetry::{RangeStatus, SensorFrame};
use proptest::prelude::*;

const PERIOD: Duration = Duration::from_millis(50);

fn config() -> DaemonConfig {
    DaemonConfig::from_toml_str(DEFAULT_SIM_CONFIG, "config/sim.toml").unwrap()
}

/// A level gear at `range_mm` with light FSR readings.
fn sample(t: Duration, range_mm: u16) -> SensorSample {
    sample_with(t, range_mm, [0, 0, 16384])
}

fn sample_with(t: Duration, range_mm: u16, accel: [i16; 3]) -> SensorSample {
    let us = t.as_micros() as u64;
    SensorSample {
        frame: SensorFrame {
            board_time_us: us as u32,
            seq: (us / 50_000) as u16,
            accel,
            range_mm,
            range_status: RangeStatus(RangeStatus::FRESH | RangeStatus::VALID),
            ..SensorFrame::default()
        },
        time_us: us,
        lost_before: 0,
    }
}

/// Positions in the middle of every configured range.
fn mid(cfg: &DaemonConfig) -> [u16; 8] {
    std::array::from_fn(|i| (cfg.servos.cw_limit[i] + cfg.servos.ccw_limit[i]) / 2)
}

fn all_read(ticks: &[u16; 8]) -> [ServoRead; 8] {
    ticks.map(|t| ServoRead::Position {
        ticks: t,
        alarms: ErrorBits::NONE,
    })
}

struct Rig {
    core: CycleCore,
    cfg: DaemonConfig,
    tick: u32,
    events: Vec<CycleEvent>,
}

impl Rig {
    fn started() -> Self {
        let cfg = config();
        let mut core = CycleCore::new(&cfg).unwrap();
        core.handle_startup_positions(&mid(&cfg).map(Some));
        Self {
            core,
            cfg,
            tick: 0,
            events: Vec::new(),
        }
    }

    fn now(&self) -> Duration {
        PERIOD * self.tick
    }

    /// One cycle: a sample (or none) at the cycle's time, then the reads.
    fn cycle(&mut self, with_sample: bool, range_mm: u16, reads: &[ServoRead; 8]) -> Plan {
        self.tick += 1;
        let now = self.now();
        let s = sample(now, range_mm);
        let plan = self
            .core
            .handle_sample(now, if with_sample { Some(&s) } else { None });
        self.core.handle_reads(now, reads);
        while let Some(e) = self.core.poll_event() {
            self.events.push(e);
        }
        plan
    }

    /// What integrates in the controller: leg adjustments, balanced time, stage.
    fn integration(&self) -> ([f64; 4], u64, landing_gear::controller::Stage) {
        let s = self.core.controller().state();
        (s.legs.map(|l| l.adjust_m), s.balanced_us, s.stage)
    }
}

#[test]
fn no_goal_reaches_a_servo_whose_position_is_unknown() {
    let cfg = config();
    let mut core = CycleCore::new(&cfg).unwrap();
    let s = sample(PERIOD, 700);
    let plan = core.handle_sample(PERIOD, Some(&s));
    assert!(plan.goals.is_none(), "{plan:?}");
    // Seven of eight known: still nothing.
    let mut known = mid(&cfg).map(Some);
    known[4] = None;
    core.handle_startup_positions(&known);
    let plan = core.handle_sample(PERIOD * 2, Some(&sample(PERIOD * 2, 700)));
    assert!(plan.goals.is_none(), "{plan:?}");
    core.handle_startup_positions(&mid(&cfg).map(Some));
    let plan = core.handle_sample(PERIOD * 3, Some(&sample(PERIOD * 3, 700)));
    assert!(plan.goals.is_some());
}

#[test]
fn first_hold_is_at_the_startup_positions() {
    // Telemetry never arrives: after the start-up grace the legs hold where start-up read them.
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    let grace = Duration::from_millis(u64::from(rig.cfg.cycle.startup_grace_ms));
    let mut held = None;
    for _ in 0..40 {
        let plan = rig.cycle(false, 700, &all_read(&start));
        if plan.holding {
            held = plan.goals;
            break;
        }
    }
    let held = held.expect("a hold after the grace");
    assert_eq!(held.ticks(), &start);
    assert!(rig.now() > grace, "held at {:?}", rig.now());
    assert!(rig
        .events
        .iter()
        .any(|e| matches!(e, CycleEvent::TelemetrySilent { .. })));
}

#[test]
fn a_missing_servo_holds_every_leg_freezes_the_controller_and_resumes() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    for _ in 0..5 {
        rig.cycle(true, 700, &all_read(&start));
    }
    let n = rig.cfg.cycle.missed_reads as usize;
    let mut reads = all_read(&start);
    reads[2] = ServoRead::Missed;
    // Fewer than N misses: no fault yet.
    for _ in 0..n - 1 {
        let plan = rig.cycle(true, 700, &reads);
        assert!(!plan.holding);
    }
    rig.cycle(true, 700, &reads);
    assert!(
        rig.events.iter().any(|e| matches!(
            e,
            CycleEvent::ServoFault {
                id: 3,
                fault: ServoFault::Missing { .. }
            }
        )),
        "{:?}",
        rig.events
    );
    let frozen = rig.integration();
    // While held: the goals are the last known positions, unchanged; the controller is not
    // stepped, even as the other servos report new positions.
    let mut moved = start;
    for k in 0..10u16 {
        moved[0] = start[0] + k;
        let mut r = all_read(&moved);
        r[2] = ServoRead::Missed;
        let plan = rig.cycle(true, 700, &r);
        assert!(plan.holding);
        assert_eq!(
            plan.goals.unwrap().ticks(),
            &start,
            "a hold never moves a leg"
        );
        assert!(!rig.core.is_locked());
    }
    assert_eq!(rig.integration(), frozen, "integration frozen");
    // Servo 3 answers again: it is said, and control resumes.
    rig.cycle(true, 700, &all_read(&moved));
    let plan = rig.cycle(true, 700, &all_read(&moved));
    assert!(!plan.holding);
    assert!(rig
        .events
        .iter()
        .any(|e| matches!(e, CycleEvent::ServoBack { id: 3 })));
    assert!(rig
        .events
        .iter()
        .any(|e| matches!(e, CycleEvent::Resumed { .. })));
}

#[test]
fn an_alarm_holds_and_is_named() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    let mut reads = all_read(&start);
    reads[5] = ServoRead::Position {
        ticks: start[5],
        alarms: ErrorBits(ErrorBits::OVERLOAD),
    };
    // One alarmed answer may be a damaged reply: set aside until a second one agrees.
    rig.cycle(true, 700, &reads);
    assert!(
        !rig.events
            .iter()
            .any(|e| matches!(e, CycleEvent::ServoFault { .. })),
        "{:?}",
        rig.events
    );
    assert_eq!(rig.core.counts().suspect_reads, 1);
    rig.cycle(true, 700, &reads);
    let plan = rig.cycle(true, 700, &reads);
    assert!(plan.holding);
    assert!(rig.events.iter().any(|e| matches!(
        e,
        CycleEvent::ServoFault {
            id: 6,
            fault: ServoFault::Alarm { bits }
        } if bits & ErrorBits::OVERLOAD != 0
    )));
    rig.cycle(true, 700, &all_read(&start));
    let plan = rig.cycle(true, 700, &all_read(&start));
    assert!(!plan.holding);
}

#[test]
fn a_servo_beyond_its_limits_holds_at_clamped_positions() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    // Servo 3 (a right hip, limits 61..413) reported at 1023: the wheel-mode runaway.
    let mut away = start;
    away[2] = 1023;
    rig.cycle(true, 700, &all_read(&away));
    rig.cycle(true, 700, &all_read(&away));
    let plan = rig.cycle(true, 700, &all_read(&away));
    assert!(plan.holding);
    let goals = plan.goals.unwrap();
    assert_eq!(goals.ticks()[2], rig.cfg.servos.ccw_limit[2], "clamped");
    assert!(rig.events.iter().any(|e| matches!(
        e,
        CycleEvent::ServoFault {
            id: 3,
            fault: ServoFault::OutOfLimits { ticks: 1023, .. }
        }
    )));
    // Within the margin is not a fault.
    let mut near = start;
    near[2] = rig.cfg.servos.ccw_limit[2] + rig.cfg.cycle.limit_margin_ticks;
    rig.cycle(true, 700, &all_read(&near));
    let plan = rig.cycle(true, 700, &all_read(&near));
    assert!(!plan.holding);
}

#[test]
fn one_implausible_answer_is_set_aside_and_never_held_at() {
    // On a noisy wire a damaged reply can pass the 8-bit checksum. Believed, it would start a
    // hold at a position the leg is not at (a hold that moves the leg) or lock there.
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    let before = rig.core.shutdown_goals().unwrap();
    for bad in [1023, 0] {
        // Beyond the limits once, then back: no fault, no hold, nothing moved.
        let mut once = start;
        once[2] = bad;
        rig.cycle(true, 700, &all_read(&once));
        let plan = rig.cycle(true, 700, &all_read(&start));
        assert!(!plan.holding);
    }
    // Inside the limits, but farther than the motor turns in one period (servo 1: 611..963,
    // mid 787; 97 rpm is about 100 ticks per 50 ms).
    let mut jump = start;
    jump[0] = rig.cfg.servos.ccw_limit[0];
    rig.cycle(true, 700, &all_read(&jump));
    assert_eq!(
        rig.core.present()[0],
        Some(start[0]),
        "the jump is not believed"
    );
    rig.cycle(true, 700, &all_read(&start));
    assert!(
        !rig.events
            .iter()
            .any(|e| matches!(e, CycleEvent::ServoFault { .. })),
        "{:?}",
        rig.events
    );
    assert_eq!(rig.core.counts().suspect_reads, 3);
    assert_eq!(rig.core.shutdown_goals().unwrap(), before);
}

#[test]
fn a_jump_confirmed_by_the_next_answer_is_believed() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    let mut moved = start;
    moved[0] = rig.cfg.servos.ccw_limit[0];
    rig.cycle(true, 700, &all_read(&moved));
    rig.cycle(true, 700, &all_read(&moved));
    assert_eq!(rig.core.present()[0], Some(moved[0]));
    assert_eq!(rig.core.counts().suspect_reads, 1);
}

#[test]
fn a_servo_that_keeps_answering_nonsense_ends_up_missing() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    // Never twice alike, never within reach: each answer is set aside and counts as a miss.
    let n = u32::from(rig.cfg.cycle.missed_reads);
    for k in 0..n {
        let mut r = start;
        r[0] = if k % 2 == 0 { 0 } else { 1023 };
        rig.cycle(true, 700, &all_read(&r));
    }
    assert!(
        rig.events.iter().any(|e| matches!(
            e,
            CycleEvent::ServoFault {
                id: 1,
                fault: ServoFault::Missing { .. }
            }
        )),
        "{:?}",
        rig.events
    );
    let plan = rig.cycle(true, 700, &all_read(&start));
    assert!(plan.goals.is_some());
}

#[test]
fn telemetry_silence_is_judged_in_the_cycles_time_and_resumes() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    let silence = Duration::from_millis(u64::from(rig.cfg.cycle.telemetry_silence_ms));
    let cycles_to_silence = (silence.as_millis() / PERIOD.as_millis()) as usize;
    // A frame merely late keeps the last goals and does not hold.
    for _ in 0..cycles_to_silence {
        let plan = rig.cycle(false, 700, &all_read(&start));
        assert!(!plan.holding);
    }
    let plan = rig.cycle(false, 700, &all_read(&start));
    assert!(plan.holding);
    rig.cycle(true, 700, &all_read(&start));
    assert!(rig
        .events
        .iter()
        .any(|e| matches!(e, CycleEvent::TelemetryBack)));
}

#[test]
fn overruns_are_skipped_and_counted() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    let before = rig.core.tick();
    rig.core.handle_overrun(3);
    assert_eq!(rig.core.tick(), before + 3);
    assert_eq!(rig.core.counts().overruns, 3);
    assert!(matches!(
        rig.core.poll_event(),
        Some(CycleEvent::Overrun { skipped: 3 })
    ));
}

#[test]
fn a_tipped_gear_is_said_and_holds() {
    let mut rig = Rig::started();
    let start = mid(&rig.cfg);
    rig.cycle(true, 700, &all_read(&start));
    // Gravity along the IMU's Y axis: 90 deg of roll; the Kalman estimate follows within a
    // few seconds.
    let mut tipped = false;
    for _ in 0..200 {
        rig.tick += 1;
        let now = rig.now();
        let s = sample_with(now, 700, [0, 16384, 0]);
        rig.core.handle_sample(now, Some(&s));
        rig.core.handle_reads(now, &all_read(&start));
        while let Some(e) = rig.core.poll_event() {
            tipped |= matches!(e, CycleEvent::Tipped { .. });
        }
        if tipped {
            break;
        }
    }
    assert!(tipped);
    assert!(rig.core.hold_causes().tipped);
    let plan = rig.cycle(true, 700, &all_read(&start));
    assert!(plan.holding);
}

proptest! {
    /// Whatever arrives (samples, positions anywhere in 0..=1023, alarms, misses), every goal the
    /// core plans is inside the configured limits, and a hold's goals never change.
    #[test]
    fn goals_stay_in_limits_and_holds_hold(
        steps in proptest::collection::vec(
            (any::<bool>(), 0u16..2000, proptest::array::uniform8(0u16..1024), any::<u8>(), any::<u8>()),
            1..120,
        )
    ) {
        let mut rig = Rig::started();
        let limits = rig.core.limits().to_owned();
        let mut hold: Option<[u16; 8]> = None;
        for (with_sample, range, ticks, miss_mask, alarm_mask) in steps {
            let reads: [ServoRead; 8] = std::array::from_fn(|i| {
                if miss_mask & (1 << i) != 0 {
                    ServoRead::Missed
                } else {
                    ServoRead::Position {
                        ticks: ticks[i],
                        alarms: if alarm_mask & (1 << i) != 0 && i % 3 == 0 {
                            ErrorBits(ErrorBits::OVERHEATING)
                        } else {
                            ErrorBits::NONE
                        },
                    }
                }
            });
            let seen = rig.events.len();
            let plan = rig.cycle(with_sample, range, &reads);
            // A new hold (after a resume) may hold elsewhere; within one hold nothing moves.
            let restarted = rig.events[seen..]
                .iter()
                .any(|e| matches!(e, CycleEvent::HoldStarted { .. } | CycleEvent::Resumed { .. }));
            if restarted {
                hold = None;
            }
            if let Some(g) = plan.goals {
                prop_assert!(limits.contains_all(g.ticks()), "{:?}", g);
                if plan.holding {
                    if let Some(h) = hold {
                        prop_assert_eq!(&h, g.ticks());
                    }
                    hold = Some(*g.ticks());
                } else {
                    hold = None;
                }
            }
        }
    }
}
