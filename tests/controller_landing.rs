//! The landing state machine (App. C `loop()`) against hand-computed steps, the physical sign
//! of the attitude loop, and rate independence (20 Hz vs 200 Hz).
#![allow(clippy::unwrap_used)] // tests may unwrap

use landing_gear::controller::config::AttitudeLaw;
use landing_gear::controller::config::ForceConfig;
use landing_gear::controller::config::LockMode;
use landing_gear::controller::{
    Controller, ControllerConfig, Event, LedMode, Leg, LegGeometry, Measurements, Output, Stage,
};
use std::time::Duration;

const G: f64 = 16384.0;

fn accel_for(roll: f64, pitch: f64) -> [i16; 3] {
    [
        (-pitch.sin() * G).round() as i16,
        (pitch.cos() * roll.sin() * G).round() as i16,
        (pitch.cos() * roll.cos() * G).round() as i16,
    ]
}

/// Drives a controller at a fixed period with scripted sensor values.
struct Rig {
    ctl: Controller,
    t_us: u64,
    period_us: u64,
    present: [Option<u16>; 8],
}

impl Rig {
    fn new(cfg: ControllerConfig, hz: u64) -> Self {
        Self {
            ctl: Controller::new(&cfg, &LegGeometry::prototype()).unwrap(),
            t_us: 1_000_000,
            period_us: 1_000_000 / hz,
            present: [None; 8],
        }
    }

    fn sim(hz: u64) -> Self {
        Self::new(ControllerConfig::simulator(), hz)
    }

    /// One step with level body and no gyro rate.
    fn step(&mut self, range: u16, fsr: [u16; 4]) -> Output {
        self.step_full(Some(range), fsr, 0.0, 0.0, [0.0; 2])
    }

    fn step_full(
        &mut self,
        range: Option<u16>,
        fsr: [u16; 4],
        roll: f64,
        pitch: f64,
        rates: [f64; 2],
    ) -> Output {
        let m = Measurements {
            now: Duration::from_micros(self.t_us),
            board_time_us: self.t_us,
            accel: accel_for(roll, pitch),
            gyro: [
                (rates[0].to_degrees() * 131.0).round() as i16,
                (rates[1].to_degrees() * 131.0).round() as i16,
                0,
            ],
            fsr,
            range_mm: range,
            present_ticks: self.present,
        };
        let out = *self.ctl.step(&m);
        self.t_us += self.period_us;
        out
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

const LANDING_TICKS: [u16; 8] = [819, 205, 205, 819, 819, 205, 205, 819];
const FLIGHT_TICKS: [u16; 8] = [959, 58, 65, 966, 959, 58, 65, 966];

#[test]
fn range_bands_flight_landing_pose_and_armed() {
    let mut r = Rig::sim(20);
    let o = r.step(800, [0; 4]);
    assert_eq!(o.stage, Stage::Flight);
    assert_eq!(o.goals_ticks, FLIGHT_TICKS);
    assert_eq!(
        (o.moving_speed, o.led, o.hold),
        (Some(150), LedMode::Off, false)
    );
    // Filter seeded at 800, then y_n = 400 + 400 * 0.75^n: 700, 625, 568.75, 526.56, 494.92.
    for want in [700.0, 625.0, 568.75, 526.5625] {
        let o = r.step(400, [0; 4]);
        assert_eq!(o.range_mm_filtered, Some(want));
        assert_eq!(o.stage, Stage::Flight);
        assert_eq!(o.moving_speed, None); // no change to report
    }
    let o = r.step(400, [0; 4]);
    assert_eq!(o.range_mm_filtered, Some(494.921875));
    assert_eq!((o.stage, o.goals_ticks), (Stage::Approach, LANDING_TICKS));
    // Toward 100: 396.19, 322.14 (still the landing pose band), 266.61 (armed).
    for _ in 0..2 {
        let o = r.step(100, [0; 4]);
        assert_eq!((o.stage, o.moving_speed), (Stage::Approach, None));
    }
    let o = r.step(100, [0; 4]);
    assert!(o.range_mm_filtered.unwrap() < 300.0);
    // Armed: Moving Speed 300 (App. C GOAL_SPEED2), legs still in the landing pose.
    assert_eq!(
        (o.stage, o.moving_speed, o.goals_ticks),
        (Stage::Approach, Some(300), LANDING_TICKS)
    );
    assert_eq!(o.led, LedMode::Off);
    // A range sample missing: the filter holds.
    let held = o.range_mm_filtered;
    let o = r.step_full(None, [0; 4], 0.0, 0.0, [0.0; 2]);
    assert_eq!(o.range_mm_filtered, held);
}

/// Brings a rig to "armed below 300 mm" with every filter settled.
fn armed(hz: u64) -> Rig {
    armed_with(hz, ControllerConfig::simulator().force)
}

/// As [`armed`] with another force law.
fn armed_with(hz: u64, force: ForceConfig) -> Rig {
    armed_cfg(
        hz,
        ControllerConfig {
            force,
            ..ControllerConfig::simulator()
        },
    )
}

/// As [`armed`] with another configuration.
fn armed_cfg(hz: u64, cfg: ControllerConfig) -> Rig {
    let mut r = Rig::new(cfg, hz);
    r.step(100, [0; 4]);
    for _ in 0..hz {
        r.step(100, [0; 4]);
    }
    r
}

#[test]
fn stage1_force_pd_eq_5_1_touched_latch_and_fixed_extension_by_hand() {
    let mut r = armed_with(20, ForceConfig::firmware());
    // LF touches: FSR filter 0.75*1000 = 750 > 300 -> touched; contact only from the next sample.
    let o = r.step(100, [1000, 0, 0, 0]);
    assert!(o.events.contains(Event::Touchdown(Leg::LF)));
    assert_eq!(o.events.iter().count(), 1);
    assert_eq!((o.stage, o.led), (Stage::Landing1, LedMode::Blink));
    assert!(o.legs[0].touched && !o.legs[0].contact);
    // Touched, not in contact: holds. Others extend 0.04 m/s * 0.05 s = 2 mm.
    assert_eq!(o.legs[0].adjust_m, 0.0);
    for i in 1..4 {
        assert!(close(o.legs[i].adjust_m, -0.002, 1e-15));
    }
    // Contact: FSR 750 + 0.75*250 = 937.5, e = 400 - 937.5 = -537.5, e_prev = 0:
    // PD = 0.00025*(-537.5) + 0.000025*(-537.5)/0.05 = -0.403125 -> retract 0.403125*0.05.
    let o = r.step(100, [1000, 0, 0, 0]);
    assert!(o.legs[0].contact);
    let a1 = 0.403125 * 0.05;
    assert!(
        close(o.legs[0].adjust_m, a1, 1e-12),
        "{}",
        o.legs[0].adjust_m
    );
    // FSR 984.375, e = -584.375: PD = -0.14609375 + 0.000025*(-46.875)/0.05 = -0.16953125.
    let o = r.step(100, [1000, 0, 0, 0]);
    let a2 = a1 + 0.16953125 * 0.05;
    assert!(
        close(o.legs[0].adjust_m, a2, 1e-12),
        "{}",
        o.legs[0].adjust_m
    );
    // The foot target follows: y = -L2 + adjust.
    assert!(close(o.legs[0].foot_target.1, -0.096 + a2, 1e-12));
    assert!(close(o.legs[1].adjust_m, -0.006, 1e-12));
    // Unloading: FSR 508.6 then 389.6, 359.9: the PD output turns to "extend" (its derivative
    // and, below 400, its proportional term) but a touched leg never extends again.
    for raw in [350, 350, 350] {
        let o = r.step(100, [raw, 0, 0, 0]);
        assert!(o.legs[0].contact);
        assert!(
            close(o.legs[0].adjust_m, a2, 1e-12),
            "{}",
            o.legs[0].adjust_m
        );
    }
    // Contact lost (FSR 90): holds.
    let o = r.step(100, [0, 0, 0, 0]);
    assert!(o.legs[0].touched && !o.legs[0].contact);
    assert!(close(o.legs[0].adjust_m, a2, 1e-12));
    assert_eq!(r.ctl.state().legs[0].force_e_prev, 0.0);
    // Untouched legs keep extending at the fixed rate until full extension (y = Y_max).
    for _ in 0..40 {
        r.step(100, [0, 0, 0, 0]);
    }
    let o = r.step(100, [0, 0, 0, 0]);
    assert!(
        close(o.legs[1].adjust_m, -0.16 + 0.096, 1e-12),
        "{}",
        o.legs[1].adjust_m
    );
    assert!(close(o.legs[1].foot_target.1, -0.16, 1e-12));
    assert_eq!(o.stage, Stage::Landing1);
}

#[test]
fn stage2_lock_after_exactly_one_second_at_20_hz_and_200_hz() {
    for (hz, lock) in [
        (20u64, LockMode::Present),
        (200, LockMode::Present),
        (20, LockMode::Goals),
    ] {
        let mut r = armed_cfg(
            hz,
            ControllerConfig {
                lock,
                ..ControllerConfig::simulator()
            },
        );
        let dt = 1.0 / hz as f64;
        r.present = [
            Some(800),
            Some(210),
            Some(215),
            Some(820),
            Some(818),
            Some(204),
            Some(206),
            Some(821),
        ];
        // RF, LB, RB touch first (stage 1, LF extending at 0.04 m/s), then LF. The FSR filter
        // keeps its 50 ms time constant, so at 200 Hz the threshold takes several samples.
        let mut stage1_samples = 0;
        let mut o = r.step(100, [0, 1000, 1000, 1000]);
        while o.stage != Stage::Landing1 || o.legs.iter().filter(|l| l.touched).count() < 3 {
            stage1_samples += usize::from(o.stage == Stage::Landing1);
            o = r.step(100, [0, 1000, 1000, 1000]);
        }
        stage1_samples += 1;
        o = r.step(100, [1000; 4]);
        while !o.events.contains(Event::AllDown) {
            assert!(o.stage == Stage::Landing1 && !o.events.contains(Event::Touchdown(Leg::LF)));
            stage1_samples += 1;
            o = r.step(100, [1000; 4]);
        }
        assert!(o.events.contains(Event::Touchdown(Leg::LF)));
        assert_eq!(o.stage, Stage::Landing2);
        // LF touched this very sample: not yet in contact, so it extends at the stage-2 rate
        // (0.004 m/s) on top of what it extended in stage 1.
        let lf = o.legs[0].adjust_m;
        let want = -0.04 * dt * stage1_samples as f64 - 0.004 * dt;
        assert!(close(lf, want, 1e-12), "{hz} Hz: {lf} vs {want}");
        // All four in contact and level from the next sample: the 1 s timer runs.
        let n = hz as usize; // samples in one second
        let mut last_goals = o.goals_ticks;
        for k in 1..n {
            let o = r.step(100, [1000; 4]);
            last_goals = o.goals_ticks;
            assert_eq!(o.stage, Stage::Landing2, "{hz} Hz sample {k}");
            assert_eq!(r.ctl.state().balanced_us, k as u64 * 1_000_000 / hz);
            assert_eq!(o.led, LedMode::Blink);
        }
        let o = r.step(100, [1000; 4]);
        assert_eq!(o.stage, Stage::Locked, "{hz} Hz");
        assert!(o.events.contains(Event::Locked));
        assert_eq!(
            (o.hold, o.led, o.moving_speed),
            (true, LedMode::On, Some(150))
        );
        let latched = match lock {
            // fixPosition: goals := present positions.
            LockMode::Present => [800, 210, 215, 820, 818, 204, 206, 821],
            // The last commanded goals stay.
            LockMode::Goals => last_goals,
        };
        assert_ne!(last_goals, [800, 210, 215, 820, 818, 204, 206, 821]);
        assert_eq!(o.goals_ticks, latched, "{hz} Hz {lock:?}");
        // Locked: stays locked and keeps the latched goals whatever the sensors say.
        r.present = [Some(1); 8];
        let o = r.step_full(Some(100), [0; 4], 0.2, -0.1, [0.0; 2]);
        assert_eq!((o.stage, o.hold), (Stage::Locked, true));
        assert_eq!(o.goals_ticks, latched);
    }
}

#[test]
fn balanced_timer_restarts_when_tilted_or_a_foot_unloads() {
    let mut r = armed(20);
    r.step(100, [1000; 4]);
    for _ in 0..10 {
        r.step(100, [1000; 4]);
    }
    assert_eq!(r.ctl.state().balanced_us, 500_000);
    // Tilted outside the +-0.01 rad band: the timer restarts.
    let mut restarted = false;
    for _ in 0..20 {
        r.step_full(Some(100), [1000; 4], 0.3, 0.0, [0.0; 2]);
        if r.ctl.state().balanced_us == 0 {
            restarted = true;
            break;
        }
    }
    assert!(restarted && r.ctl.state().roll_rad.abs() >= 0.01);
    let mut counting = false;
    for _ in 0..400 {
        r.step(100, [1000; 4]);
        if r.ctl.state().balanced_us > 0 {
            counting = true;
            break;
        }
    }
    assert!(counting);
    // RB unloads (filtered FSR 1000 -> 250 < 300): contact lost, timer restarts.
    r.step(100, [1000, 1000, 1000, 0]);
    assert!(!r.ctl.state().legs[3].contact);
    assert_eq!(r.ctl.state().balanced_us, 0);
    assert_eq!(r.ctl.state().stage, Stage::Landing2);
}

#[test]
fn reset_when_lifted_after_lock_and_above_500_mm() {
    let mut r = armed(20);
    r.present = [Some(812); 8];
    r.step(100, [1000; 4]);
    let mut o = r.step(100, [1000; 4]);
    while o.stage != Stage::Locked {
        o = r.step(100, [1000; 4]);
    }
    // Lifted: the filter climbs from 100 toward 400: 175, 231.25, 273.4 (> 250 while locked).
    let o1 = r.step(400, [0; 4]);
    assert_eq!(o1.stage, Stage::Locked);
    let o2 = r.step(400, [0; 4]);
    assert_eq!(o2.stage, Stage::Locked);
    let o3 = r.step(400, [0; 4]);
    assert!(o3.range_mm_filtered.unwrap() > 250.0 && o3.range_mm_filtered.unwrap() < 300.0);
    assert!(o3.events.contains(Event::Reset));
    assert_eq!(
        (o3.stage, o3.hold, o3.led),
        (Stage::Approach, false, LedMode::Off)
    );
    assert_eq!(o3.goals_ticks, LANDING_TICKS);
    assert_eq!(o3.moving_speed, Some(300)); // armed again below 300 mm
    assert!(o3.legs.iter().all(|l| !l.touched && l.adjust_m == 0.0));
    assert_eq!(r.ctl.state().touched_count, 0);

    // Mid-landing (stage 1) and lifted above 500 mm: flight pose and reset.
    let mut r = armed(20);
    r.step(100, [1000, 0, 0, 0]);
    r.step(100, [1000, 0, 0, 0]);
    assert_eq!(r.ctl.state().stage, Stage::Landing1);
    // A bounce into the landing-pose band keeps the landing's state (firmware).
    let mut o = r.step(700, [0; 4]);
    while o.range_mm_filtered.unwrap() < 300.0 {
        o = r.step(700, [0; 4]);
    }
    assert_eq!(o.stage, Stage::Approach);
    assert_eq!(o.goals_ticks, LANDING_TICKS);
    assert!(o.legs[0].touched && o.led == LedMode::Blink);
    let mut saw_reset = false;
    while o.range_mm_filtered.unwrap() <= 500.0 {
        o = r.step(700, [0; 4]);
        saw_reset |= o.events.contains(Event::Reset);
    }
    assert!(saw_reset);
    assert_eq!(
        (o.stage, o.goals_ticks, o.led),
        (Stage::Flight, FLIGHT_TICKS, LedMode::Off)
    );
    assert!(o.legs.iter().all(|l| !l.touched && l.adjust_m == 0.0));
}

#[test]
fn repeated_or_backward_board_time_integrates_nothing() {
    let mut r = armed(20);
    r.step(100, [0, 1000, 0, 0]);
    let before = r.ctl.state().legs;
    r.t_us -= r.period_us; // same timestamp again
    let o = r.step(100, [0, 1000, 0, 0]);
    assert_eq!(o.dt_s, 0.0);
    for (l, b) in o.legs.iter().zip(&before) {
        assert_eq!(l.adjust_m, b.adjust_m);
    }
    // A long gap is integrated as max_dt_s (0.25 s): 10 mm at 0.04 m/s, not 2 s worth.
    r.t_us += 2_000_000;
    let o = r.step(100, [0, 1000, 0, 0]);
    assert!(close(o.dt_s, 0.25, 1e-12));
    assert!(close(o.legs[0].adjust_m, before[0].adjust_m - 0.01, 1e-12));
}

/// Runs stage 2 with a tilted body; returns the adjustments after `secs`.
fn stage2_tilted(cfg: ControllerConfig, roll: f64, pitch: f64, secs: f64) -> [f64; 4] {
    let mut r = Rig::new(cfg, 20);
    for _ in 0..30 {
        r.step_full(Some(100), [0; 4], roll, pitch, [0.0; 2]);
    }
    let mut o = r.step_full(Some(100), [1000; 4], roll, pitch, [0.0; 2]);
    assert_eq!(o.stage, Stage::Landing2);
    for _ in 0..(secs * 20.0) as usize {
        o = r.step_full(Some(100), [1000; 4], roll, pitch, [0.0; 2]);
    }
    o.legs.map(|l| l.adjust_m)
}

#[test]
fn attitude_loop_levels_the_body_for_every_law() {
    for law in [
        AttitudeLaw::Pd,
        AttitudeLaw::Smc,
        AttitudeLaw::SuperTwisting,
    ] {
        let cfg = ControllerConfig {
            attitude: law,
            ..ControllerConfig::simulator()
        };
        // Left side up: left legs retract (adjust up), right legs extend.
        let a = stage2_tilted(cfg.clone(), 0.05, 0.0, 0.5);
        assert!(
            a[0] > 0.0 && a[2] > 0.0 && a[1] < 0.0 && a[3] < 0.0,
            "{law:?} roll: {a:?}"
        );
        // Nose down: front legs extend, back legs retract.
        let a = stage2_tilted(cfg, 0.0, 0.05, 0.5);
        assert!(
            a[0] < 0.0 && a[1] < 0.0 && a[2] > 0.0 && a[3] > 0.0,
            "{law:?} pitch: {a:?}"
        );
    }
}

#[test]
fn prototype_imu_preset_levels_a_physically_tilted_prototype() {
    // Raw IMU readings of the prototype whose body is rolled left side up by 0.05 rad beyond
    // its calibrated level: body = M imu with M = [[0,-1,0],[-1,0,0],[0,0,1]] (M^-1 = M), and
    // the calibration offset -0.17 means the IMU reads level at FLU roll 0.17.
    let mut ctl =
        Controller::new(&ControllerConfig::prototype(), &LegGeometry::prototype()).unwrap();
    let roll: f64 = 0.17 + 0.05;
    let pitch: f64 = 0.02; // the prototype's set-point
    let body = [
        -pitch.sin() * G,
        pitch.cos() * roll.sin() * G,
        pitch.cos() * roll.cos() * G,
    ];
    let imu = [-body[1], -body[0], body[2]].map(|v| v.round() as i16);
    let mut out = None;
    for k in 0..60u64 {
        let fsr = if k < 30 { [0; 4] } else { [1000; 4] };
        let m = Measurements {
            now: Duration::from_millis(50 * k),
            board_time_us: 50_000 * k,
            accel: imu,
            fsr,
            range_mm: Some(100),
            ..Measurements::default()
        };
        out = Some(*ctl.step(&m));
    }
    let o = out.unwrap();
    assert!(close(o.roll_rad, 0.05, 2e-3), "{}", o.roll_rad);
    let a = o.legs.map(|l| l.adjust_m);
    assert!(
        a[0] > a[1] && a[2] > a[3],
        "left legs must retract relative to right: {a:?}"
    );
}

/// A scripted landing, open loop: range descending at 0.1 m/s, feet loading one after another
/// with FSR ramps, the body rolling and pitching smoothly and settling.
fn scripted(hz: u64, law: AttitudeLaw) -> (Vec<(u64, [f64; 4])>, Option<f64>) {
    let mut cfg = ControllerConfig {
        attitude: law,
        ..ControllerConfig::simulator()
    };
    // The firmware's force law: the default's `tau_s` step assumes a closed loop (the error
    // shrinks within the sample), which these open-loop FSR ramps lack, and its integral turns
    // the one-sample contact latency into up to 4 mm. The closed loop is measured through the
    // wire by tests/rate_independence.rs; this test pins the filters, attitude laws and lock.
    cfg.force = ForceConfig::firmware();
    let mut ctl = Controller::new(&cfg, &LegGeometry::prototype()).unwrap();
    let period = 1_000_000 / hz;
    // Filtered range crosses 300 mm at about 3.2 s; touchdowns RF, RB, LF, LB.
    let touch = [4.3, 3.6, 4.6, 3.9];
    let mut trace = Vec::new();
    let mut lock_t = None;
    for k in 0..=(9 * hz) {
        let t_us = k * period;
        let t = t_us as f64 * 1e-6;
        let range = (600.0 - 100.0 * t).max(80.0);
        let fsr = touch.map(|t0: f64| (1600.0 * (t - t0)).clamp(0.0, 450.0) as u16);
        // Roll: 0.04 rad wobble, decaying from 5 s; pitch: 0.03 rad, decaying from 5.5 s.
        let (roll, droll) = if t < 5.0 {
            (0.04 * (2.0 * t).sin(), 0.08 * (2.0 * t).cos())
        } else {
            let a = 0.04 * 10f64.sin();
            (
                a * (-3.0 * (t - 5.0)).exp(),
                -3.0 * a * (-3.0 * (t - 5.0)).exp(),
            )
        };
        let (pitch, dpitch) = if t < 5.5 {
            (0.03, 0.0)
        } else {
            (
                0.03 * (-2.5 * (t - 5.5)).exp(),
                -0.075 * (-2.5 * (t - 5.5)).exp(),
            )
        };
        let m = Measurements {
            now: Duration::from_micros(t_us),
            board_time_us: t_us,
            accel: accel_for(roll, pitch),
            gyro: [
                (droll.to_degrees() * 131.0).round() as i16,
                (dpitch.to_degrees() * 131.0).round() as i16,
                0,
            ],
            fsr,
            range_mm: Some(range.round() as u16),
            present_ticks: [Some(512); 8],
        };
        let o = ctl.step(&m);
        if o.events.contains(Event::Locked) {
            lock_t = Some(t);
        }
        if t_us.is_multiple_of(50_000) {
            trace.push((t_us, o.legs.map(|l| l.adjust_m)));
        }
    }
    (trace, lock_t)
}

#[test]
fn same_scenario_at_20_hz_and_200_hz_gives_the_same_leg_trajectories() {
    for law in [
        AttitudeLaw::Pd,
        AttitudeLaw::Smc,
        AttitudeLaw::SuperTwisting,
    ] {
        let (slow, lock_slow) = scripted(20, law);
        let (fast, lock_fast) = scripted(200, law);
        assert_eq!(slow.len(), fast.len());
        // Touchdown is detected on the sample grid, so an untouched leg extending at 0.04 m/s
        // can differ by one 50 ms cycle of extension (2 mm) for good once it latches; 1 mm on
        // top for the filters' and laws' discretisation (1.5 mm for super-twisting, whose
        // |e|^0.75 term is not Lipschitz at e = 0 and whose integral switches on sgn(e)).
        let tol = if law == AttitudeLaw::SuperTwisting {
            3.5e-3
        } else {
            3e-3
        };
        let mut worst = 0.0f64;
        let mut moved = 0.0f64;
        for ((t, a), (_, b)) in slow.iter().zip(&fast) {
            for i in 0..4 {
                worst = worst.max((a[i] - b[i]).abs());
                moved = moved.max(a[i].abs());
                assert!(
                    (a[i] - b[i]).abs() < tol,
                    "{law:?} t = {t} us leg {i}: {} vs {}",
                    a[i],
                    b[i]
                );
            }
        }
        assert!(
            moved > 0.01,
            "{law:?}: the scenario must move the legs ({moved})"
        );
        let (ls, lf) = (lock_slow.unwrap(), lock_fast.unwrap());
        assert!((ls - lf).abs() <= 0.1, "{law:?}: lock at {ls} s vs {lf} s");
        eprintln!(
            "{law:?}: worst 20/200 Hz difference {:.2} mm, lock {ls:.3} s / {lf:.3} s",
            worst * 1e3
        );
    }
}

#[test]
fn force_law_by_hand_no_kick_at_retouch_bounded_step_and_integral() {
    use landing_gear::controller::{force_law, ForceDerivative, LegState};
    let f = ForceConfig::default();
    assert_eq!(f.derivative, ForceDerivative::Measurement);
    let (kp, kd, ki, tau) = (f.kp, f.kd, f.ki, f.tau_s);
    let dt = 0.05;
    // First sample in contact: FSR 600, e = -200; no previous FSR, so no derivative at all.
    let mut s = LegState {
        fsr_filtered: 600.0,
        ..LegState::default()
    };
    let kp_step = kp * tau / dt * (1.0 - (-dt / tau).exp());
    let bound = |i: f64| i.clamp(-f.integral_max_m_s, 0.0);
    let i1 = bound(ki * -200.0 * dt);
    assert!(i1 > -f.integral_max_m_s);
    let u = force_law(&f, 400.0, &mut s, dt);
    assert!(close(u, kp_step * -200.0 + i1, 1e-15), "{u}");
    // At 20 Hz the proportional step is a fifth of kp's (1 - e^-5 of tau/dt = 0.2).
    assert!(close(kp_step / kp, 0.2 * (1.0 - (-5.0f64).exp()), 1e-12));
    // Next sample, FSR 700: derivative of the measurement, -(700 - 600)/dt.
    s.fsr_filtered = 700.0;
    let i2 = bound(i1 + ki * -300.0 * dt);
    let u = force_law(&f, 400.0, &mut s, dt);
    assert!(
        close(u, kp_step * -300.0 + kd * -100.0 / dt + i2, 1e-15),
        "{u}"
    );
    // A contact loss clears the previous FSR (as `update_contacts` does): the re-touch at
    // FSR 1200 carries no derivative, where the firmware's law kicks by kd * (e - 0) / dt.
    s.force_fsr_prev = None;
    s.force_e_prev = 0.0;
    s.fsr_filtered = 1200.0;
    let mut fw = LegState {
        force_integral: 0.0,
        ..s
    };
    let i3 = bound(i2 + ki * -800.0 * dt);
    let u = force_law(&f, 400.0, &mut s, dt);
    assert!(close(u, kp_step * -800.0 + i3, 1e-15), "{u}");
    let u_fw = force_law(&ForceConfig::firmware(), 400.0, &mut fw, dt);
    assert!(close(u_fw, kp * -800.0 + kd * -800.0 / dt, 1e-15), "{u_fw}");
    // The integral only ever retracts, and at most integral_max_m_s.
    for _ in 0..1000 {
        force_law(&f, 400.0, &mut s, dt);
    }
    assert_eq!(s.force_integral, -f.integral_max_m_s);
    s.fsr_filtered = 0.0;
    for _ in 0..1000 {
        force_law(&f, 400.0, &mut s, dt);
    }
    assert_eq!(s.force_integral, 0.0);
    // For dt << tau the step tends to kp itself (the continuous law).
    let mut s = LegState {
        fsr_filtered: 500.0,
        ..LegState::default()
    };
    let u = force_law(&f, 400.0, &mut s, 1e-6);
    assert!(close(u, kp * -100.0, 1e-6), "{u}");
}
