//! The thrust rig as the thesis used it (issue 10, item 1): config/scenarios/slope20_thrust.toml,
//! eq. 3.55 with the lift bounded and faded after touchdown and the helicopter holding its
//! attitude with limited authority, landed with PD through the memory wire. Thesis Fig. 5-13:
//! roll about 2 deg, pitch under 1 deg, CoM drift about 5 cm. About 1 s per landing.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
use landing_gear::controller::AttitudeLaw;
use landing_gear::land::LandOptions;

#[path = "land_support/mod.rs"]
mod land_support;
use land_support::land_memory;

fn scenario() -> String {
    format!(
        "{}/config/scenarios/slope20_thrust.toml",
        env!("CARGO_MANIFEST_DIR")
    )
}

#[test]
fn slope20_pd_with_the_thrust_rig_lands_near_the_thesis_figure() {
    for seed in [1, 2] {
        let s = land_memory(
            LandOptions {
                scenario: scenario(),
                controller: Some(AttitudeLaw::Pd),
                seed: Some(seed),
                ..LandOptions::default()
            },
            None,
        );
        eprintln!(
            "seed {seed}: true peak roll {:.2} deg, pitch {:.2} deg, drift {:.3} m",
            s.true_peak_roll_deg, s.true_peak_pitch_deg, s.horizontal_drift_m
        );
        assert!(s.locked && !s.tipped && !s.body_contact, "{}", s.to_text());
        // Within +1 deg of the thesis' 2 deg roll, pitch under 1 deg, drift at most 5 cm.
        assert!(s.true_peak_roll_deg <= 3.0, "{}", s.to_text());
        assert!(s.true_peak_pitch_deg < 1.0, "{}", s.to_text());
        assert!(s.horizontal_drift_m <= 0.05, "{}", s.to_text());
    }
}
