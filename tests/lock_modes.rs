//! Lock modes (issue 10, item 3): `lock = "present"` (the firmware's goals := present
//! positions) against `lock = "goals"` (the last commanded goals), judged on the plant's true
//! roll and pitch for 5 s after the lock.
//!
//! The quick test lands slope20 PD once per mode. The ignored one runs the thesis scenarios
//! (flat, slope20, steps12) x (PD, SMC, super-twisting) x seeds 1-10 in both modes over the
//! memory wire, prints the share of landings whose true |roll| and |pitch| stay within
//! +-0.57 deg for 5 s after the lock, and asks at least 95 % for `"goals"` (180 landings, about
//! 2 minutes in the test profile):
//! `cargo test --release --test lock_modes -- --ignored --nocapture`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
use std::time::Duration;

use landing_gear::controller::{AttitudeLaw, LockMode};
use landing_gear::land::{LandOptions, LandSummary, LOCK_BAND_DEG};

#[path = "land_support/mod.rs"]
mod land_support;
use land_support::land_memory;

const AFTER_LOCK: Duration = Duration::from_secs(5);

fn landing(scenario: &str, law: AttitudeLaw, seed: u64, lock: LockMode) -> LandSummary {
    let opts = LandOptions {
        scenario: scenario.to_owned(),
        controller: Some(law),
        seed: Some(seed),
        lock: Some(lock),
        settle_after_lock: AFTER_LOCK,
        ..LandOptions::default()
    };
    land_memory(opts, None)
}

fn held(s: &LandSummary) -> bool {
    s.locked
        && s.after_lock
            .is_some_and(|a| a.within_band(LOCK_BAND_DEG, AFTER_LOCK.as_secs_f64()))
}

#[test]
fn goals_hold_the_body_where_present_positions_let_it_sag() {
    let present = landing("slope20", AttitudeLaw::Pd, 1, LockMode::Present);
    let goals = landing("slope20", AttitudeLaw::Pd, 1, LockMode::Goals);
    for s in [&present, &goals] {
        assert!(s.locked, "{}", s.to_text());
        let a = s.after_lock.expect("after lock");
        // The run went on 5 s after the lock, also past the scenario's nominal end.
        assert!(a.duration_s >= 5.0 - 1e-9, "{}", s.to_text());
    }
    // Both landed the same way up to the lock.
    assert_eq!(present.lock_s, goals.lock_s);
    let (p, g) = (present.after_lock.unwrap(), goals.after_lock.unwrap());
    let tilt_drift = |a: &landing_gear::land::AfterLock| a.roll_drift_deg.hypot(a.pitch_drift_deg);
    assert!(
        tilt_drift(&g) < 0.1 && tilt_drift(&p) > 3.0 * tilt_drift(&g),
        "present {p:?}\ngoals {g:?}"
    );
    assert!(held(&goals), "{}", goals.to_text());
}

#[test]
#[ignore = "180 landings, about 2 minutes; run with --release -- --ignored --nocapture"]
fn goals_keep_the_tilt_in_the_band_for_5_s_after_the_lock_in_95_percent_of_seeds() {
    let laws = [
        AttitudeLaw::Pd,
        AttitudeLaw::Smc,
        AttitudeLaw::SuperTwisting,
    ];
    let mut share = Vec::new();
    for mode in [LockMode::Present, LockMode::Goals] {
        let (mut ok, mut n) = (0u32, 0u32);
        for scenario in ["flat", "slope20", "steps12"] {
            for law in laws {
                for seed in 1..=10 {
                    let s = landing(scenario, law, seed, mode);
                    n += 1;
                    if held(&s) {
                        ok += 1;
                    } else {
                        eprintln!(
                            "{mode:?} {scenario} {law:?} seed {seed}: out of the band: {:?}",
                            s.after_lock
                        );
                    }
                }
            }
        }
        let pct = 100.0 * f64::from(ok) / f64::from(n);
        eprintln!(
            "lock = {mode:?}: {ok}/{n} ({pct:.1} %) within +-{LOCK_BAND_DEG} deg for 5 s after the lock"
        );
        share.push(pct);
    }
    assert!(share[1] >= 95.0, "goals: {:.1} %", share[1]);
}
