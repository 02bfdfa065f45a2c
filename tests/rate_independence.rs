//! The same landing at 20, 50, 100 and 200 Hz, through the real wire (simulator and daemon on
//! ptys, lockstep): a faster loop must not land worse (issue 10).
//!
//! slope20 PD, seeds 1-5: per seed, the plant's true peak |roll| at the four rates lies within
//! 0.5 deg, and no faster rate exceeds the 20 Hz peak by more than 0.5 deg. steps12 and flat
//! (PD) lock at every rate within the acceptance bound of tests/land_e2e.rs (4.5 deg).
//!
//! About 60 landings: `cargo test --release --test rate_independence -- --ignored --nocapture`.

use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{LandOptions, LandSummary};

#[path = "land_support/mod.rs"]
mod land_support;
use land_support::land_with;

const RATES: [u32; 4] = [20, 50, 100, 200];
const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

fn run(scenario: &str, rate_hz: u32, seed: u64) -> LandSummary {
    let opts = LandOptions {
        scenario: scenario.to_owned(),
        controller: Some(AttitudeLaw::Pd),
        rate_hz: Some(rate_hz),
        seed: Some(seed),
        ..LandOptions::default()
    };
    land_with(opts, None)
}

/// True peak roll per rate for one scenario and seed, every landing locked without body contact.
fn peaks(scenario: &str, seed: u64) -> [(f64, f64); 4] {
    RATES.map(|hz| {
        let s = run(scenario, hz, seed);
        assert!(
            s.locked && !s.body_contact,
            "{scenario} {hz} Hz seed {seed}\n{}",
            s.to_text()
        );
        (s.true_peak_roll_deg, s.true_peak_pitch_deg)
    })
}

#[test]
#[ignore = "about 60 landings; run with --release -- --ignored"]
fn slope20_pd_lands_the_same_at_20_50_100_and_200_hz() {
    for seed in SEEDS {
        let p = peaks("slope20", seed);
        let rolls = p.map(|(r, _)| r);
        eprintln!("slope20 pd seed {seed}: true peak roll/pitch (deg) at {RATES:?} Hz: {p:.2?}");
        let (lo, hi) = rolls
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), r| (lo.min(*r), hi.max(*r)));
        assert!(hi - lo <= 0.5, "seed {seed}: spread {:.2} deg", hi - lo);
        for (hz, r) in RATES.iter().zip(rolls).skip(1) {
            assert!(
                r <= rolls[0] + 0.5,
                "seed {seed}: {hz} Hz peaks {r:.2} deg, 20 Hz {:.2}",
                rolls[0]
            );
        }
        // The 20 Hz anchor stays inside tests/land_e2e.rs's acceptance bound.
        assert!(p[0].0 <= 4.5 && p[0].1 <= 4.5, "seed {seed}: {p:?}");
    }
    for scenario in ["steps12", "flat"] {
        for seed in SEEDS {
            let p = peaks(scenario, seed);
            eprintln!(
                "{scenario} pd seed {seed}: true peak roll/pitch (deg) at {RATES:?} Hz: {p:.2?}"
            );
            for (hz, (r, q)) in RATES.iter().zip(p) {
                assert!(
                    r <= 4.5 && q <= 4.5,
                    "{scenario} {hz} Hz seed {seed}: {r:.2} / {q:.2}"
                );
            }
        }
    }
}
