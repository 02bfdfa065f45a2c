//! The land summary (issue 10, item 6): a Reset starts the landing's figures over, body
//! contact has its time and depth, and the drift from the lock to the end is reported (roll,
//! pitch, CoM), in the text and in `--json`. Memory wire, lockstep: each landing is a
//! function of its seed; about 1 s per landing in the test profile.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
use std::time::Duration;

use landing_gear::controller::Event;
use landing_gear::cycle::CycleEvent;
use landing_gear::daemon::{CycleReport, DaemonEvent, Observer};
use landing_gear::land::{LandObserver, LandOptions, LandSummary};
use landing_gear::record::Truth;

#[path = "land_support/mod.rs"]
mod land_support;
use land_support::land_memory;

/// When the test observer asks for a landing reset.
#[derive(Clone, Copy)]
enum ResetAt {
    /// This long after the first touchdown.
    AfterTouchdown(f64),
    /// This long after the first lock.
    AfterLock(f64),
}

/// Asks for one landing reset and keeps its own account of the plant's truth, as the summary
/// should: the peaks between the first touchdown after the reset and the lock, the truth at
/// the lock and at the end.
struct Probe {
    reset_at: Option<ResetAt>,
    first_touchdown: Option<f64>,
    first_lock: Option<f64>,
    reset_done: Option<f64>,
    window_open: bool,
    locked: bool,
    now: f64,
    peak_before_reset: f64,
    peak_roll: f64,
    peak_pitch: f64,
    truth: Option<Truth>,
    truth_at_lock: Option<Truth>,
}

impl Probe {
    fn new(reset_at: Option<ResetAt>) -> Self {
        Self {
            reset_at,
            first_touchdown: None,
            first_lock: None,
            reset_done: None,
            window_open: false,
            locked: false,
            now: 0.0,
            peak_before_reset: 0.0,
            peak_roll: 0.0,
            peak_pitch: 0.0,
            truth: None,
            truth_at_lock: None,
        }
    }
}

impl Observer for Probe {
    fn on_cycle(&mut self, _report: &CycleReport<'_>) {}

    fn on_event(&mut self, _host: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        let t = board_time_us.map_or(self.now, |us| us as f64 * 1e-6);
        match event {
            CycleEvent::Controller(Event::Reset) => {
                self.reset_done.get_or_insert(t);
                self.peak_before_reset = self.peak_before_reset.max(self.peak_roll);
                self.peak_roll = 0.0;
                self.peak_pitch = 0.0;
                self.window_open = false;
                self.locked = false;
                self.truth_at_lock = None;
            }
            CycleEvent::Controller(Event::Touchdown(_)) => {
                self.first_touchdown.get_or_insert(t);
                if !self.locked {
                    self.window_open = true;
                }
            }
            CycleEvent::Controller(Event::Locked) => {
                self.first_lock.get_or_insert(t);
                self.window_open = false;
                self.locked = true;
                self.truth_at_lock = self.truth;
            }
            _ => {}
        }
    }

    fn take_landing_reset(&mut self) -> bool {
        if self.reset_done.is_some() {
            return false;
        }
        match self.reset_at {
            Some(ResetAt::AfterTouchdown(d)) => {
                self.first_touchdown.is_some_and(|t| self.now >= t + d)
            }
            Some(ResetAt::AfterLock(d)) => self.first_lock.is_some_and(|t| self.now >= t + d),
            None => false,
        }
    }
}

impl LandObserver for Probe {
    fn on_truth(&mut self, truth: &Truth) {
        self.now = truth.time_s;
        if self.window_open {
            self.peak_roll = self.peak_roll.max(truth.rpy_rad[0].to_degrees().abs());
            self.peak_pitch = self.peak_pitch.max(truth.rpy_rad[1].to_degrees().abs());
        }
        self.truth = Some(*truth);
    }
}

fn landing(scenario: &str, seed: u64, after_lock: f64, probe: &mut Probe) -> LandSummary {
    let opts = LandOptions {
        scenario: scenario.to_owned(),
        seed: Some(seed),
        settle_after_lock: Duration::from_secs_f64(after_lock),
        ..LandOptions::default()
    };
    land_memory(opts, Some(probe))
}

fn json(s: &LandSummary) -> serde_json::Value {
    serde_json::to_value(s).unwrap()
}

#[test]
fn a_reset_during_the_landing_starts_the_peaks_over() {
    let mut probe = Probe::new(Some(ResetAt::AfterTouchdown(0.5)));
    let s = landing("slope20", 1, 1.0, &mut probe);
    let reset = probe
        .reset_done
        .expect("the reset was asked for and happened");
    assert_eq!(s.resets, 1, "{}", s.to_text());
    assert!(s.locked, "{}", s.to_text());
    // The figures are of the landing after the reset: touchdowns after it, peaks of its window.
    for t in s.touchdown_s {
        assert!(t.expect("touched") >= reset, "{}", s.to_text());
    }
    assert!(probe.peak_before_reset > 0.5, "{}", probe.peak_before_reset);
    assert!(
        (s.true_peak_roll_deg - probe.peak_roll).abs() < 1e-9
            && (s.true_peak_pitch_deg - probe.peak_pitch).abs() < 1e-9,
        "summary {} / {}, probe {} / {}",
        s.true_peak_roll_deg,
        s.true_peak_pitch_deg,
        probe.peak_roll,
        probe.peak_pitch
    );
    assert!(s.to_text().contains("resets         1"), "{}", s.to_text());
    assert_eq!(json(&s)["resets"], 1);
}

#[test]
fn a_reset_after_the_lock_lands_again_and_the_drift_is_from_the_new_lock() {
    let mut probe = Probe::new(Some(ResetAt::AfterLock(0.5)));
    let s = landing("slope20", 1, 2.0, &mut probe);
    let (first_lock, reset) = (probe.first_lock.unwrap(), probe.reset_done.unwrap());
    assert_eq!(s.resets, 1, "{}", s.to_text());
    // On the ground the legs re-touch in the step of the reset: the landing starts over and locks
    // again, one balanced second later at the earliest.
    assert!(s.locked, "{}", s.to_text());
    let lock = s.lock_s.unwrap();
    assert!(lock >= reset + 1.0 && reset > first_lock, "{}", s.to_text());
    assert!(s.touchdown_s.iter().all(|t| t.is_some_and(|t| t >= reset)));
    let a = s.after_lock.unwrap();
    assert!((a.duration_s - 2.0).abs() < 0.051, "{a:?}");
}

#[test]
fn the_drift_after_the_lock_is_the_truth_from_the_lock_to_the_end() {
    let mut probe = Probe::new(None);
    let s = landing("slope20", 2, 3.0, &mut probe);
    assert!(s.locked && s.resets == 0, "{}", s.to_text());
    let (at, end) = (probe.truth_at_lock.unwrap(), probe.truth.unwrap());
    let a = s.after_lock.unwrap();
    assert!(
        (a.duration_s - (end.time_s - at.time_s)).abs() < 0.051,
        "{a:?}"
    );
    assert!((a.duration_s - 3.0).abs() < 0.051, "{a:?}");
    let deg = |r: f64| r.to_degrees();
    // The summary samples the truth at the lock event, the probe at the cycle before it: one
    // 50 ms cycle of a locked gear apart.
    assert!(
        (a.roll_drift_deg - deg(end.rpy_rad[0] - at.rpy_rad[0])).abs() < 0.05,
        "{a:?}"
    );
    assert!(
        (a.pitch_drift_deg - deg(end.rpy_rad[1] - at.rpy_rad[1])).abs() < 0.05,
        "{a:?}"
    );
    let dz = end.com_m[2] - at.com_m[2];
    let dh = (end.com_m[0] - at.com_m[0]).hypot(end.com_m[1] - at.com_m[1]);
    assert!((a.com_vertical_m - dz).abs() < 1e-3 && (a.com_horizontal_m - dh).abs() < 1e-3);
    assert!(a.true_peak_roll_deg >= deg(end.rpy_rad[0]).abs() - 1e-9);
    let text = s.to_text();
    assert!(text.contains("after lock     3.00 s"), "{text}");
    let j = json(&s);
    for key in [
        "duration_s",
        "true_peak_roll_deg",
        "true_peak_pitch_deg",
        "roll_drift_deg",
        "pitch_drift_deg",
        "com_horizontal_m",
        "com_vertical_m",
    ] {
        assert!(j["after_lock"][key].is_number(), "{key}: {j}");
    }
    // A clean landing: no body contact, no time, no depth.
    assert!(!s.body_contact && s.body_contact_s.is_none() && s.body_contact_depth_m == 0.0);
    assert!(j["body_contact_s"].is_null());
}

/// Flat ground with a narrow pillar under the body: the body comes down on it between the feet.
const PILLAR: &str = r#"
name = "pillar"
description = "flat ground, a 6 cm pillar 0.45 m high under the body"
[plant]
params = "thesis"
[terrain]
kind = "multi_level"
height = 0.0
[[terrain.patches]]
x_min = -0.03
x_max = 0.03
y_min = -0.03
y_max = 0.03
height = 0.45
[rig]
kind = "pulley"
anchor_height = 2.5
rate = -0.1
attachment_height = 0.3
[initial]
height = 0.85
pose = "flight"
[run]
duration_s = 12.0
seed = 1
"#;

#[test]
fn body_contact_has_its_time_and_depth() {
    let path =
        std::env::temp_dir().join(format!("land-summary-pillar-{}.toml", std::process::id()));
    std::fs::write(&path, PILLAR).unwrap();
    let mut probe = Probe::new(None);
    let s = landing(path.to_str().unwrap(), 1, 1.0, &mut probe);
    let _ = std::fs::remove_file(&path);
    assert!(s.body_contact && s.exit_code == 4, "{}", s.to_text());
    let t = s.body_contact_s.expect("time of the body contact");
    // 0.85 m - 0.45 m of pillar at 0.1 m/s, less the body's half-height and the rope's stretch.
    assert!((3.0..=s.duration_s).contains(&t), "{}", s.to_text());
    assert!(
        s.body_contact_depth_m > 0.0 && s.body_contact_depth_m < 0.05,
        "{}",
        s.to_text()
    );
    assert!(
        s.to_text()
            .contains(&format!("body contact   first at {t:.2} s")),
        "{}",
        s.to_text()
    );
    let j = json(&s);
    assert!(j["body_contact_s"].is_number() && j["body_contact_depth_m"].is_number());
}
