//! The fast plant integrator (leapfrog, `integrator = "leapfrog"` in the plant parameters)
//! against the RK4 reference (the default, 1 ms) through whole landings: on the thesis
//! scenarios (flat, slope20, steps12) with PD and SMC, the true peak roll and pitch agree within
//! 0.2 deg and the lock times within one control cycle (50 ms at 20 Hz).
//!
//! Twelve landings through ptys: heavy, so ignored by default; run with
//! `cargo test --release --test plant_integrators -- --ignored --nocapture`.
//!
//! Status (issue 11, not met): flat agrees (PD and SMC: peaks within 0.03 deg, the same lock
//! time); slope20 and steps12 do not (lock times 0.1-1.1 s apart, peaks up to 2.9 deg). Leapfrog
//! with four sub-steps everywhere (0.25 ms, more accurate than RK4 at 1 ms through the undamped
//! drop) still misses by up to 0.4 s and 0.29 deg there: those landings react to differences
//! below the reference's own error, so RK4 at 1 ms is no converged reference at that tolerance.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
#![allow(clippy::print_stdout)]

use std::path::{Path, PathBuf};

use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{LandOptions, LandSummary};

#[path = "land_support/mod.rs"]
mod land_support;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn land_once(scenario: &str, law: AttitudeLaw) -> LandSummary {
    land_support::land_with(
        LandOptions {
            scenario: scenario.to_owned(),
            controller: Some(law),
            ..LandOptions::default()
        },
        None,
    )
}

/// A copy of the built-in scenario `name` whose plant is the thesis set with the leapfrog
/// integrator, written under `dir`.
fn leapfrog_scenario(dir: &Path, name: &str) -> PathBuf {
    let params = std::fs::read_to_string(format!("{ROOT}/config/plant/thesis.toml")).unwrap();
    let params = params.replacen("\ngravity", "\nintegrator = \"leapfrog\"\ngravity", 1);
    let params_path = dir.join("thesis_leapfrog.toml");
    std::fs::write(&params_path, params).unwrap();
    let scenario = std::fs::read_to_string(format!("{ROOT}/config/scenarios/{name}.toml")).unwrap();
    let scenario = scenario.replacen(
        "params = \"thesis\"",
        &format!("params = {:?}", params_path.display().to_string()),
        1,
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, scenario).unwrap();
    path
}

#[test]
#[ignore = "twelve landings through ptys; run with --release -- --ignored (fails today: module notes)"]
fn leapfrog_lands_as_the_rk4_reference() {
    let dir = std::env::temp_dir().join(format!("lg-plant-integrators-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut failures = Vec::new();
    for name in ["flat", "slope20", "steps12"] {
        let fast = leapfrog_scenario(&dir, name);
        for law in [AttitudeLaw::Pd, AttitudeLaw::Smc] {
            let reference = land_once(name, law);
            let candidate = land_once(&fast.display().to_string(), law);
            let d_roll = (candidate.true_peak_roll_deg - reference.true_peak_roll_deg).abs();
            let d_pitch = (candidate.true_peak_pitch_deg - reference.true_peak_pitch_deg).abs();
            let d_lock = match (reference.lock_s, candidate.lock_s) {
                (Some(a), Some(b)) => (a - b).abs(),
                _ => f64::INFINITY,
            };
            println!(
                "{name} {law:?}: peak roll {:.3} / {:.3} deg, pitch {:.3} / {:.3} deg, lock {:?} / {:?} s (rk4 / leapfrog)",
                reference.true_peak_roll_deg,
                candidate.true_peak_roll_deg,
                reference.true_peak_pitch_deg,
                candidate.true_peak_pitch_deg,
                reference.lock_s,
                candidate.lock_s
            );
            if d_roll > 0.2 || d_pitch > 0.2 || d_lock > 0.05 + 1e-9 {
                failures.push(format!(
                    "{name} {law:?}: peak roll off by {d_roll:.3} deg, pitch {d_pitch:.3} deg, lock {d_lock:.3} s"
                ));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{failures:#?}");
}
