//! The planar two-legged model (thesis 3.2, Appendix A) landed through the real wire (memory,
//! lockstep), one seed per scenario: the daemon learns it has two legs from the scenario's
//! `daemon_config` (config/sim_planar.toml) and talks to servos 1-4 only.
//!
//! Bands (issue 10): planar steps of 8 and 11 cm (thesis 5.4.2, Fig. 5-9) peak roll 1.5-2 deg
//! +-0.5, i.e. at most 2.5 deg, and the CoM shifted by at most 2 cm. The 14 cm step cannot be
//! levelled by this gear's stroke: the firmware's foot limits (App. C, 125 mm) with App. C's hip
//! limit, which stops the Table 5-1 leg's foot 39 mm below the hip, leave 121 mm with the feet
//! 0.287 m apart, so that case checks the geometry instead; with thesis 4.4's limits for the
//! Table 5-1 links (144.5 mm) it locks level but peaks above the band. Slope 20 deg with the 5.9
//! SMC gains: locked, below the 4-legged model's SMC peak (thesis 5.8: about 3.5 deg).
//!
//! Debug-build cost: the four landings take 1.2 s together (measured, 2 cores).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up

#[path = "land_support/mod.rs"]
mod land_support;

use landing_gear::config::DaemonConfig;
use landing_gear::controller::kinematics::{angle_to_ticks, Leg};
use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{LandOptions, LandSummary};

fn land_planar(scenario: &str, law: AttitudeLaw) -> LandSummary {
    land_planar_with(scenario, law, None)
}

/// One landing (seed 1), with `config` instead of the scenario's own and its EEPROM written.
fn land_planar_with(
    scenario: &str,
    law: AttitudeLaw,
    config: Option<std::path::PathBuf>,
) -> LandSummary {
    land_support::land_memory(
        LandOptions {
            scenario: format!(
                "{}/config/scenarios/{scenario}.toml",
                env!("CARGO_MANIFEST_DIR")
            ),
            controller: Some(law),
            seed: Some(1),
            write_eeprom: config.is_some(),
            config,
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
    // The body's own CoM (y_B, what 5.4.2 reports) and the system's differ only by the legs'
    // share of the 3 kg: the legs keep their feet 93.5 mm out from the hips.
    assert!(
        (s.body_shift_m - s.horizontal_drift_m).abs() < 0.003,
        "{}: body {} m, system CoM {} m",
        s.scenario,
        s.body_shift_m,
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

fn planar_config() -> DaemonConfig {
    DaemonConfig::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/sim_planar.toml"
    ))
    .unwrap()
}

/// The retracted foot's height below the hip (m) when the right leg's goal for `y_min` is
/// clamped to the configured joint limits, as `ClampedGoals` does before the wire.
fn clamped_retraction(config: &DaemonConfig) -> f64 {
    let g = config.kinematics;
    let limits = config.servos.joint_limits().unwrap();
    let leg = Leg::from_index(1).unwrap();
    let (x, _) = g.landing_pose(leg);
    let goal = g.ik_ticks(leg, x, g.y_min).unwrap();
    let clamped = [0, 1].map(|j| {
        let i = leg.servo_index(j);
        goal[j].clamp(limits.cw[i], limits.ccw[i])
    });
    -g.hip_foot_from_ticks(leg, clamped).1
}

#[test]
fn app_c_hip_limit_cuts_the_table_5_1_legs_retraction_to_39_mm() {
    let config = planar_config();
    // The firmware's y_min asks for 35 mm, the hip limit (App. C 61 ticks on RH, 963 on LH)
    // stops the longer Table 5-1 leg at about 39 mm.
    assert_eq!(config.kinematics.y_min, -0.035);
    let r = clamped_retraction(&config);
    assert!((r - 0.0393).abs() < 0.0005, "retracted to {r} m");
    // Stroke left for a step under the right foot: extension to y_max plus this retraction.
    let stroke = -config.kinematics.y_max - r;
    assert!((stroke - 0.1207).abs() < 0.0005, "stroke {stroke} m");
}

/// Thesis 4.4's limits for the Table 5-1 links: feet 93.5 mm out, "limited to 30 mm" retracted,
/// the leg straight extended (eq. 4.1); the servo limits enclose those poses (4.4: "restricted
/// to the area between the fully retracted and fully extended leg positions").
fn section_4_4_config() -> DaemonConfig {
    let mut config = planar_config();
    let g = &mut config.kinematics;
    let reach = ((g.l1 + g.l2).powi(2) - g.l1 * g.l1).sqrt();
    g.y_max = -(reach - 0.000_05);
    g.y_min = -0.030;
    let straight = (g.l1 / reach).atan();
    let g = config.kinematics;
    let left = Leg::from_index(0).unwrap();
    let retracted = g.ik(left, -g.l1, g.y_min).unwrap();
    let tick = |a: f64| angle_to_ticks(a).unwrap();
    // LH, LK, RH, RK (right mirrored); the unfitted servos 5-8 keep their values.
    let cw = [
        tick(straight),
        tick(retracted[1]),
        tick(-retracted[0]),
        tick(0.0),
    ];
    let ccw = [
        tick(retracted[0]) + 1,
        tick(0.0),
        tick(-straight) + 1,
        tick(-retracted[1]) + 1,
    ];
    config.servos.cw_limit[..4].copy_from_slice(&cw);
    config.servos.ccw_limit[..4].copy_from_slice(&ccw);
    config
}

/// One landing (seed 1) with [`section_4_4_config`], its limits written to the servos.
fn land_with_4_4_limits(scenario: &str, law: AttitudeLaw) -> LandSummary {
    let dir = std::env::temp_dir().join(format!("planar-4-4-{scenario}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("sim_planar_4_4.toml");
    std::fs::write(&path, toml::to_string(&section_4_4_config()).unwrap()).unwrap();
    let s = land_planar_with(scenario, law, Some(path));
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("{}", s.to_text());
    s
}

#[test]
fn step14_with_the_4_4_limits_locks_level_but_peaks_above_the_band() {
    let r = clamped_retraction(&section_4_4_config());
    assert!((r - 0.030).abs() < 0.000_5, "retracted to {r} m");
    let s = land_with_4_4_limits("planar_step14", AttitudeLaw::Pd);
    assert!(s.locked && !s.body_contact, "{}", s.to_text());
    assert!(
        s.true_final_roll_deg < 0.57,
        "final {}",
        s.true_final_roll_deg
    );
    // The left leg extends at App. C's 0.04 m/s and is far from its reach when it touches
    // 0.85 s after the right: the body tilts about the right foot meanwhile.
    assert!(s.true_peak_roll_deg > 2.5, "peak {}", s.true_peak_roll_deg);
}

#[test]
fn step14_exceeds_the_stroke_and_stays_tilted_without_crashing() {
    let s = land_planar("planar_step14", AttitudeLaw::Pd);
    assert!(!s.body_contact);
    // (0.14 - 0.1207) m over 0.287 m between the feet: the legs cannot take up the last 19 mm.
    let min_tilt = (0.019f64 / 0.287).atan().to_degrees();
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

#[test]
fn slope20_smc_with_the_4_4_limits_rolls_over() {
    // Why config/sim_planar.toml keeps App. C's limits (src/reproduce.rs, c5-planar-step14's
    // known cause): with the uphill leg free to retract to 30 mm, the 5.9 SMC gains at 20 Hz
    // swing the body until it rolls over, where App. C's hip limit holds that leg at 39 mm.
    let s = land_with_4_4_limits("planar_slope20", AttitudeLaw::Smc);
    assert!(!s.locked, "{}", s.to_text());
    assert!(s.true_peak_roll_deg > 20.0, "peak {}", s.true_peak_roll_deg);
}
