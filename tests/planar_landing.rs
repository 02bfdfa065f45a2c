//! The planar two-legged model (thesis 3.2, Appendix A) landed through the real wire (memory,
//! lockstep), one seed per scenario: the daemon learns it has two legs from the scenario's
//! `daemon_config` (config/sim_planar.toml) and talks to servos 1-4 only.
//!
//! Bands (issue 10): planar steps of 8 and 11 cm (thesis 5.4.2, Fig. 5-9) peak roll 1.5-2 deg
//! +-0.5, i.e. at most 2.5 deg, and the CoM shifted by at most 2 cm. The 14 cm step cannot be
//! levelled by this gear's stroke (125 mm between the firmware's limits, feet 0.287 m apart:
//! at least 3.0 deg of residual tilt), so that case checks the geometry instead. Slope 20 deg with
//! the 5.9 SMC gains: locked, below the 4-legged model's SMC peak (thesis 5.8: about 3.5 deg).
//!
//! Debug-build cost: the four landings take 1.2 s together (measured, 2 cores).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up

#[path = "land_support/mod.rs"]
mod land_support;

use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{LandOptions, LandSummary};

fn land_planar(scenario: &str, law: AttitudeLaw) -> LandSummary {
    land_support::land_memory(
        LandOptions {
            scenario: format!(
                "{}/config/scenarios/{scenario}.toml",
                env!("CARGO_MANIFEST_DIR")
            ),
            controller: Some(law),
            seed: Some(1),
            ..LandOptions::default()
        },
        None,
    )
}

fn assert_in_step_band(s: &LandSummary) {
    assert!(s.locked, "{}: not locked ({s:?})", s.scenario);
    assert!(!s.body_contact, "{}: body contact", s.scenario);
    // Only the two fitted legs touch.
    assert!(s.touchdown_s[0].is_some() && s.touchdown_s[1].is_some());
    assert!(s.touchdown_s[2].is_none() && s.touchdown_s[3].is_none());
    // "Due to the step, the right foot will make ground contact first" (5.4.2).
    assert!(s.touchdown_s[1] < s.touchdown_s[0], "{:?}", s.touchdown_s);
    assert!(
        s.true_peak_roll_deg <= 2.5,
        "{}: peak roll {} deg",
        s.scenario,
        s.true_peak_roll_deg
    );
    assert!(
        s.horizontal_drift_m <= 0.02,
        "{}: CoM shift {} m",
        s.scenario,
        s.horizontal_drift_m
    );
    assert_eq!(s.true_peak_pitch_deg, 0.0, "the planar body cannot pitch");
}

#[test]
fn step8_pd_locks_level() {
    assert_in_step_band(&land_planar("planar_step8", AttitudeLaw::Pd));
}

#[test]
fn step11_pd_locks_level() {
    let s = land_planar("planar_step11", AttitudeLaw::Pd);
    assert_in_step_band(&s);
    // The summary speaks of the gear's two legs only: no LB/RB, two feet to load.
    assert_eq!(s.legs, 2);
    let text = s.to_text();
    assert!(!text.contains("LB") && !text.contains("RB"), "{text}");
    assert!(
        text.contains("FSR at lock    LF ") && text.contains("/2, body contact"),
        "{text}"
    );
}

#[test]
fn step14_exceeds_the_stroke_and_stays_tilted_without_crashing() {
    let s = land_planar("planar_step14", AttitudeLaw::Pd);
    assert!(!s.body_contact);
    // (0.14 - 0.125) m over 0.287 m between the feet: the legs cannot take up the last 15 mm.
    let min_tilt = (0.015f64 / 0.287).atan().to_degrees();
    assert!(
        s.true_final_roll_deg >= min_tilt,
        "final roll {} deg below the geometric {min_tilt} deg",
        s.true_final_roll_deg
    );
    assert!(!s.locked, "locked outside the balanced band?");
    assert!(s.true_peak_roll_deg < 10.0, "peak {}", s.true_peak_roll_deg);
}

#[test]
fn slope20_smc_with_the_5_9_gains_locks_below_the_four_legged_peak() {
    let s = land_planar("planar_slope20", AttitudeLaw::Smc);
    assert!(s.locked && !s.body_contact, "{s:?}");
    assert!(s.true_peak_roll_deg < 3.5, "peak {}", s.true_peak_roll_deg);
}
