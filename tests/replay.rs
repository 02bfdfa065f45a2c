//! `replay`: a recorded simulated landing (flat, lockstep) replayed
//! * against the simulator: the recorded goal stream played to fresh simulated servos gives
//!   the recorded encoder readings back on every joint;
//! * through the cycle core: the unchanged core reproduces every recorded goal (zero
//!   differences), and a changed link length is caught with its first differing cycle;
//! * through the cycle core, with faults: the holds of a telemetry silence, a servo alarm and a
//!   servo that stops answering are reproduced goal for goal.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

use std::path::{Path, PathBuf};

use landing_gear::land::{LandOptions, LandSummary};
use landing_gear::record::{
    record_landing, replay_against_sim, replay_controller, ControllerReplayReport, Recording,
    SimReplayOptions,
};

fn runtime() -> tokio::runtime::Runtime {
    // As `replay` does.
    landing_gear::land::ports_runtime().unwrap()
}

fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lg-replay-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Lands `options` in the simulator (lockstep), recording to `dir/landing.mcap`.
fn recorded_landing(dir: &Path, options: LandOptions) -> (PathBuf, LandSummary) {
    let path = dir.join("landing.mcap");
    let plan = options.plan().unwrap();
    let (_tx, stop) = tokio::sync::watch::channel(false);
    let (summary, _) = runtime()
        .block_on(record_landing(&plan, &path, "replay test", &stop))
        .unwrap();
    (path, summary)
}

fn recorded_flat_landing(name: &str) -> (PathBuf, LandSummary) {
    let options = LandOptions {
        scenario: "flat".to_owned(),
        ..LandOptions::default()
    };
    let (path, summary) = recorded_landing(&scratch_dir(name), options);
    assert!(summary.locked, "the flat landing must lock");
    (path, summary)
}

/// The flat scenario cut to `duration_s` of simulated time, as a scenario file in `dir`.
fn short_flat_scenario(dir: &Path, duration_s: f64) -> String {
    let flat = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenarios/flat.toml");
    let text = std::fs::read_to_string(flat).unwrap();
    assert!(text.contains("duration_s = 20.0"), "flat.toml changed");
    let path = dir.join("short_flat.toml");
    std::fs::write(
        &path,
        text.replace(
            "duration_s = 20.0",
            &format!("duration_s = {duration_s:.1}"),
        ),
    )
    .unwrap();
    path.display().to_string()
}

/// Replays `path` through the recorded configuration's core and checks it held exactly where
/// and as long as the daemon did.
fn assert_holds_reproduced(path: &Path, summary: &LandSummary) -> ControllerReplayReport {
    let rec = Recording::load(path).unwrap();
    let report = replay_controller(&rec, &rec.config().unwrap()).unwrap();
    eprintln!("{}", report.to_text());
    let recorded = summary.fault_counts;
    assert!(recorded.holds > 0, "the fault must make the daemon hold");
    assert_eq!(report.compared, report.cycles);
    assert_eq!(report.cycles, u64::from(summary.cycles));
    assert_eq!(report.differing, 0, "{:?}", report.first_difference);
    assert!(report.first_difference.is_none());
    assert_eq!(report.faults.holds, recorded.holds);
    assert_eq!(report.faults.hold_cycles, recorded.hold_cycles);
    assert_eq!(report.held, u64::from(recorded.hold_cycles));
    assert_eq!(report.faults.servo_faults, recorded.servo_faults);
    assert_eq!(
        report.faults.telemetry_silences,
        recorded.telemetry_silences
    );
    report
}

#[test]
fn replay_against_the_simulator_reproduces_the_encoder_readings() {
    let (path, summary) = recorded_flat_landing("sim");
    let rec = Recording::load(&path).unwrap();
    assert_eq!(rec.cycles.len() as u32, summary.cycles);
    let out = path.with_file_name("replayed.mcap");
    let report = runtime()
        .block_on(replay_against_sim(
            &rec,
            &SimReplayOptions {
                scenario: None,
                output: Some(out.clone()),
            },
        ))
        .unwrap();
    eprintln!("{}", report.to_text());
    assert_eq!(report.joints.len(), 8);
    assert_eq!(report.lost_frames, 0);
    for j in &report.joints {
        assert_eq!(j.compared, u64::from(summary.cycles), "servo {}", j.id);
        assert_eq!(
            j.max_ticks, 0,
            "servo {}: max |Δ| {} ticks",
            j.id, j.max_ticks
        );
    }
    // The landing moved the legs: the comparison was not between two resting servos.
    let first = rec.cycles.first().unwrap().present.unwrap().ticks;
    let last = rec.cycles.last().unwrap().present.unwrap().ticks;
    assert!(first.iter().zip(last).any(|(a, b)| a.abs_diff(b) > 50));
    let replayed = Recording::load(&out).unwrap();
    assert_eq!(replayed.cycles.len(), rec.cycles.len());
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn controller_replay_of_the_same_controller_has_no_differences_and_a_change_is_caught() {
    let (path, _) = recorded_flat_landing("controller");
    let rec = Recording::load(&path).unwrap();
    let config = rec.config().unwrap();
    let same = replay_controller(&rec, &config).unwrap();
    eprintln!("{}", same.to_text());
    assert_eq!(same.compared, same.cycles, "every cycle is compared");
    assert_eq!(same.held, 0, "a clean landing never holds");
    assert_eq!(same.differing, 0);
    assert!(same.first_difference.is_none());

    // A regression: a longer upper link changes the inverse kinematics of the landing
    // adjustments; the report must find the first cycle where the goals differ.
    let mut changed = config.clone();
    changed.kinematics.l1 += 0.005;
    let diff = replay_controller(&rec, &changed).unwrap();
    eprintln!("{}", diff.to_text());
    let first = diff
        .first_difference
        .expect("changed kinematics must change the goals");
    assert_eq!(diff.compared, same.compared);
    assert_ne!(first.recorded, first.replayed);
    assert!(diff.differing > 0 && diff.differing <= diff.compared);
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

/// The board vanishes for half a second every 3 s: the daemon holds on each silence (judged in
/// simulated time); the replayed core, fed the same cycles without samples, holds the same.
#[test]
fn controller_replay_reproduces_the_holds_of_a_telemetry_silence() {
    let dir = scratch_dir("silence");
    let options = LandOptions {
        scenario: "flat".to_owned(),
        faults: Some("board_flap=3s/0.5s".to_owned()),
        ..LandOptions::default()
    };
    let (path, summary) = recorded_landing(&dir, options);
    assert!(
        summary.fault_counts.telemetry_silences > 0,
        "{}",
        summary.to_text()
    );
    assert_holds_reproduced(&path, &summary);
    let _ = std::fs::remove_dir_all(dir);
}

/// Servo 3 goes into overload alarm mid-landing: the alarm bits come back in its status
/// replies (recorded on `/bus`), the daemon holds for good; so does the replayed core.
#[test]
fn controller_replay_reproduces_the_holds_of_a_servo_alarm() {
    let dir = scratch_dir("alarm");
    let options = LandOptions {
        scenario: "flat".to_owned(),
        faults: Some("overload=3@5s".to_owned()),
        ..LandOptions::default()
    };
    let (path, summary) = recorded_landing(&dir, options);
    assert!(!summary.locked, "a faulted gear never locks");
    let report = assert_holds_reproduced(&path, &summary);
    assert!(report.faults.servo_faults > 0);
    let _ = std::fs::remove_dir_all(dir);
}

/// Servo 3 stops answering: its READs are on `/bus` without replies, so the replay hands the
/// core misses (not "not asked") and it holds after the same number of cycles. The scenario is
/// cut short: every unanswered read costs the lockstep timeout in wall time.
#[test]
fn controller_replay_reproduces_the_holds_of_a_silent_servo() {
    let dir = scratch_dir("silent-servo");
    let options = LandOptions {
        scenario: short_flat_scenario(&dir, 4.0),
        faults: Some("silent=3@2s".to_owned()),
        ..LandOptions::default()
    };
    let (path, summary) = recorded_landing(&dir, options);
    let report = assert_holds_reproduced(&path, &summary);
    assert!(report.faults.servo_faults > 0);
    let _ = std::fs::remove_dir_all(dir);
}
