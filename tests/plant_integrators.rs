//! The fast plant integrator (leapfrog, `integrator = "leapfrog"` in the plant parameters)
//! against the RK4 reference (the default, 1 ms) through whole landings: on the thesis
//! scenarios (flat, slope20, steps12) with PD and SMC, the true peak roll and pitch agree within
//! 0.2 deg and the lock times within one control cycle (50 ms at 20 Hz).
//!
//! Twelve landings through ptys: heavy, so ignored by default; run with
//! `cargo test --release --test plant_integrators -- --ignored --nocapture`.
//!
//! `leapfrog_departs_from_rk4_no_more_than_rk4_from_itself_at_half_the_step` (not ignored, over
//! the memory wire) is the yardstick that does hold: over slope20 and steps12, PD, seeds 1-5,
//! leapfrog's true peaks differ from RK4's at 1 ms on average no more than RK4's own at 0.5 ms do
//! (at 0.5 ms the servos are also updated twice as often: the board steps them with the plant).
//!
//! Status of the 0.2 deg / one-cycle bound (issue 11, not met): flat agrees (PD and SMC: peaks within 0.03 deg, the same lock
//! time); slope20 and steps12 do not (lock times 0.1-1.1 s apart, peaks up to 2.9 deg). Leapfrog
//! with four sub-steps everywhere (0.25 ms, more accurate than RK4 at 1 ms through the undamped
//! drop) still misses by up to 0.4 s and 0.29 deg there: those landings react to differences
//! below the reference's own error, so RK4 at 1 ms is no converged reference at that tolerance.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
#![allow(clippy::print_stdout)]

use std::path::Path;

use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{land, memory_runtime, LandOptions, LandSummary, Wire};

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
fn leapfrog_scenario(dir: &Path, name: &str) -> String {
    plant_variant(dir, name, "leapfrog", &|p| {
        p.replacen("\ngravity", "\nintegrator = \"leapfrog\"\ngravity", 1)
    })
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
            let candidate = land_once(&fast, law);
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

/// A copy of built-in scenario `name` with the thesis plant set, `edit` applied to its text,
/// written under `dir` as `tag`.
fn plant_variant(dir: &Path, name: &str, tag: &str, edit: &dyn Fn(String) -> String) -> String {
    let params = std::fs::read_to_string(format!("{ROOT}/config/plant/thesis.toml")).unwrap();
    let params_path = dir.join(format!("thesis_{tag}.toml"));
    std::fs::write(&params_path, edit(params)).unwrap();
    let scenario = std::fs::read_to_string(format!("{ROOT}/config/scenarios/{name}.toml")).unwrap();
    let scenario = scenario.replacen(
        "params = \"thesis\"",
        &format!("params = {:?}", params_path.display().to_string()),
        1,
    );
    let path = dir.join(format!("{name}_{tag}.toml"));
    std::fs::write(&path, scenario).unwrap();
    path.display().to_string()
}

/// One PD landing over the memory wire, as `land --wire memory` runs it.
fn land_memory(scenario: &str, seed: u64) -> LandSummary {
    let plan = LandOptions {
        scenario: scenario.to_owned(),
        controller: Some(AttitudeLaw::Pd),
        seed: Some(seed),
        wire: Wire::Memory,
        ..LandOptions::default()
    }
    .plan()
    .unwrap();
    let rt = memory_runtime(false).unwrap();
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    rt.block_on(land(&plan, None, &stop_rx)).unwrap()
}

#[test]
fn leapfrog_departs_from_rk4_no_more_than_rk4_from_itself_at_half_the_step() {
    let dir = std::env::temp_dir().join(format!("lg-plant-yardstick-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // (roll, pitch) sums of |peak - RK4 1 ms peak|, for leapfrog and for RK4 at 0.5 ms.
    let (mut leap, mut half) = ([0.0; 2], [0.0; 2]);
    let mut n = 0.0;
    for name in ["slope20", "steps12"] {
        let leapfrog = leapfrog_scenario(&dir, name);
        let rk4_half = plant_variant(&dir, name, "rk4_half", &|p| {
            p.replacen("\ndt = 0.001", "\ndt = 0.0005", 1)
        });
        for seed in 1..=5 {
            let r = land_memory(name, seed);
            let l = land_memory(&leapfrog, seed);
            let h = land_memory(&rk4_half, seed);
            let peaks = |s: &LandSummary| [s.true_peak_roll_deg, s.true_peak_pitch_deg];
            for k in 0..2 {
                leap[k] += (peaks(&l)[k] - peaks(&r)[k]).abs();
                half[k] += (peaks(&h)[k] - peaks(&r)[k]).abs();
            }
            n += 1.0;
            println!(
                "{name} seed {seed}: true peak roll / pitch (deg) rk4 1 ms {:.3} / {:.3}, leapfrog {:.3} / {:.3}, rk4 0.5 ms {:.3} / {:.3}",
                peaks(&r)[0], peaks(&r)[1], peaks(&l)[0], peaks(&l)[1], peaks(&h)[0], peaks(&h)[1]
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    for (k, what) in ["roll", "pitch"].iter().enumerate() {
        let (l, h) = (leap[k] / n, half[k] / n);
        println!("mean |peak {what} - rk4 1 ms|: leapfrog {l:.3} deg, rk4 0.5 ms {h:.3} deg");
        assert!(
            l <= h,
            "{what}: leapfrog {l:.3} deg vs rk4 at half the step {h:.3} deg"
        );
    }
}
