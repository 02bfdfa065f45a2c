//! The shipped daemon configs load with the values the thesis gives, and a bad file is reported
//! with its file name, line and field.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};

use landing_gear::config::{ConfigError, DaemonConfig};
use landing_gear_protocol::link::Arrangement;

fn config_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(name)
}

fn prototype_source() -> String {
    std::fs::read_to_string(config_path("prototype.toml")).unwrap()
}

/// 1-based line of the first line of `source` starting with `prefix`.
fn line_of(source: &str, prefix: &str) -> usize {
    source
        .lines()
        .position(|l| l.trim_start().starts_with(prefix))
        .map(|i| i + 1)
        .unwrap_or_else(|| panic!("no line starts with {prefix:?}"))
}

/// Parses `source` as if it were `config/prototype.toml`.
fn load_as_prototype(source: &str) -> Result<DaemonConfig, ConfigError> {
    DaemonConfig::from_toml_str(source, "config/prototype.toml")
}

#[test]
fn prototype_config_loads_with_the_prototype_values() {
    let c = DaemonConfig::load(config_path("prototype.toml")).unwrap();
    assert_eq!(c.link.arrangement, Arrangement::Split);
    assert_eq!(c.link.bus_path.as_deref(), Some(Path::new("/dev/ttyUSB0")));
    assert_eq!(
        c.link.telemetry_path.as_deref(),
        Some(Path::new("/dev/ttyACM0"))
    );
    assert_eq!(c.link.baud, 1_000_000);
    // App. C L1, L2 and kinematic limits.
    assert_eq!((c.kinematics.l1, c.kinematics.l2), (0.093, 0.096));
    assert_eq!((c.kinematics.y_max, c.kinematics.y_min), (-0.16, -0.035));
    // Table 4-3 limits, App. C IDs and speeds.
    assert_eq!(c.servos.ids, [1, 2, 3, 4, 5, 6, 7, 8]);
    assert_eq!(c.servos.cw_limit, [611, 51, 61, 512, 611, 51, 61, 512]);
    assert_eq!(c.servos.ccw_limit, [963, 512, 413, 973, 963, 512, 413, 973]);
    assert_eq!(
        (c.controller.speed_positioning, c.controller.speed_landing),
        (150, 300)
    );
    assert_eq!(c.servos.model_number, 18);
    assert_eq!(c.cycle.rate_hz, 20);
    assert_eq!(c.period(), std::time::Duration::from_millis(50));
    assert_eq!(c.controller.estimator.roll_offset_rad, -0.17);
    assert_eq!(
        c.servos.joint_limits().unwrap(),
        landing_gear::safety::JointLimits::default()
    );
}

#[test]
fn sim_config_loads_with_the_thesis_simulation_lengths() {
    let c = DaemonConfig::load(config_path("sim.toml")).unwrap();
    // Thesis Table 5-1.
    assert_eq!((c.kinematics.l1, c.kinematics.l2), (0.0935, 0.1045));
    assert_eq!(
        c.controller.estimator.imu_to_body,
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(c.controller.setpoints.pitch_rad, 0.0);
    assert_eq!(c.servos.cw_limit, [611, 51, 61, 512, 611, 51, 61, 512]);
}

#[test]
fn prototype_locks_at_the_present_positions_and_the_simulator_keeps_the_goals() {
    use landing_gear::controller::{ControllerConfig, LockMode};
    let p = DaemonConfig::load(config_path("prototype.toml")).unwrap();
    let s = DaemonConfig::load(config_path("sim.toml")).unwrap();
    assert_eq!(p.controller.lock, LockMode::Present);
    assert_eq!(s.controller.lock, LockMode::Goals);
    // An omitted key keeps the prototype preset (the firmware's behaviour).
    assert_eq!(ControllerConfig::default().lock, LockMode::Present);
    assert_eq!(ControllerConfig::simulator().lock, LockMode::Goals);
    let bad = prototype_source().replacen("lock = \"present\"", "lock = \"nowhere\"", 1);
    let err = load_as_prototype(&bad).unwrap_err().to_string();
    assert!(
        err.contains("controller.lock") || err.contains("nowhere"),
        "{err}"
    );
}

#[test]
fn both_configs_share_the_wiring() {
    let p = DaemonConfig::load(config_path("prototype.toml")).unwrap();
    let s = DaemonConfig::load(config_path("sim.toml")).unwrap();
    assert_eq!(p.servos, s.servos);
    assert_eq!(p.bus.status_return_level, s.bus.status_return_level);
}

#[test]
fn unknown_key_reports_file_line_column_and_field() {
    let src = prototype_source().replacen("baud = 1_000_000", "baudd = 1_000_000", 1);
    let line = line_of(&src, "baudd");
    let err = load_as_prototype(&src).unwrap_err();
    match &err {
        ConfigError::Parse {
            file,
            line: l,
            column,
            message,
            ..
        } => {
            assert_eq!(file, Path::new("config/prototype.toml"));
            assert_eq!((*l, *column), (line, 1));
            assert!(message.contains("unknown field `baudd`"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    let shown = err.to_string();
    assert!(
        shown.starts_with(&format!(
            "config/prototype.toml:{line}:1: unknown field `baudd`, expected one of"
        )),
        "{shown}"
    );
}

#[test]
fn wrong_type_names_the_dotted_field() {
    let src = prototype_source().replacen("rate_hz = 20", "rate_hz = \"fast\"", 1);
    let line = line_of(&src, "rate_hz");
    let err = load_as_prototype(&src).unwrap_err();
    let shown = err.to_string();
    assert!(
        shown.starts_with(&format!("config/prototype.toml:{line}:")),
        "{shown}"
    );
    assert!(shown.contains("loop.rate_hz: "), "{shown}");
    assert!(shown.contains("invalid type"), "{shown}");
}

#[test]
fn wrong_array_length_is_reported_on_its_line() {
    let src = prototype_source().replacen(
        "ids = [1, 2, 3, 4, 5, 6, 7, 8]",
        "ids = [1, 2, 3, 4, 5, 6, 7]",
        1,
    );
    let line = line_of(&src, "ids =");
    let shown = load_as_prototype(&src).unwrap_err().to_string();
    assert!(
        shown.starts_with(&format!("config/prototype.toml:{line}:")),
        "{shown}"
    );
    assert!(shown.contains("servos.ids"), "{shown}");
}

#[test]
fn missing_section_is_reported() {
    let src = "[link]\narrangement = \"single\"\nsingle_path = \"/dev/ttyACM0\"\n";
    let shown = DaemonConfig::from_toml_str(src, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(shown.starts_with("x.toml:"), "{shown}");
    assert!(shown.contains("missing field `kinematics`"), "{shown}");
}

#[test]
fn cw_not_below_ccw_is_rejected_naming_the_servo() {
    // Right hips are index 2: make its CW limit 413 = its CCW limit.
    let src = prototype_source().replacen(
        "cw_limit = [611, 51, 61, 512, 611, 51, 61, 512]",
        "cw_limit = [611, 51, 413, 512, 611, 51, 61, 512]",
        1,
    );
    let line = line_of(&src, "cw_limit");
    let err = load_as_prototype(&src).unwrap_err();
    assert!(
        matches!(&err, ConfigError::Invalid { field, line: Some(l), .. } if field == "servos.cw_limit[2]" && *l == line),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        format!("config/prototype.toml:{line}: servos.cw_limit[2]: CW limit 413 must be below the CCW limit 413")
    );
}

#[test]
fn duplicate_ids_are_rejected() {
    let src = prototype_source().replacen(
        "ids = [1, 2, 3, 4, 5, 6, 7, 8]",
        "ids = [1, 2, 3, 4, 5, 6, 7, 1]",
        1,
    );
    let err = load_as_prototype(&src).unwrap_err().to_string();
    assert!(err.contains("servos.ids[7]: ID 1 appears twice"), "{err}");
}

#[test]
fn rate_outside_1_to_1000_hz_is_rejected() {
    for bad in ["0", "1001"] {
        let src = prototype_source().replacen("rate_hz = 20", &format!("rate_hz = {bad}"), 1);
        let line = line_of(&src, "rate_hz");
        let err = load_as_prototype(&src).unwrap_err().to_string();
        assert!(
            err.starts_with(&format!("config/prototype.toml:{line}: loop.rate_hz: ")),
            "{err}"
        );
    }
    for good in ["1", "1000"] {
        let src = prototype_source().replacen("rate_hz = 20", &format!("rate_hz = {good}"), 1);
        load_as_prototype(&src).unwrap();
    }
}

#[test]
fn split_arrangement_needs_both_paths() {
    let src: String = prototype_source()
        .lines()
        .filter(|l| !l.starts_with("telemetry_path"))
        .map(|l| format!("{l}\n"))
        .collect();
    let err = load_as_prototype(&src).unwrap_err().to_string();
    assert!(
        err.contains("link.telemetry_path: required when arrangement = \"split\""),
        "{err}"
    );
}

#[test]
fn controller_values_are_checked_against_the_file() {
    let src = prototype_source().replacen(
        "attitude = \"pd\"",
        "attitude = \"pd\"\nforce_setpoint = -1.0",
        1,
    );
    let line = line_of(&src, "force_setpoint");
    let err = load_as_prototype(&src).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!(
            "config/prototype.toml:{line}: controller.force_setpoint: "
        )),
        "{err}"
    );
}

#[test]
fn unknown_controller_key_is_reported_on_its_line() {
    let src = prototype_source().replacen("speed_landing = 300", "speed_landingg = 300", 1);
    let line = line_of(&src, "speed_landingg");
    let err = load_as_prototype(&src).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!(
            "config/prototype.toml:{line}:1: unknown field `speed_landingg`"
        )),
        "{err}"
    );
}

#[test]
fn unreachable_geometry_is_rejected() {
    let src = prototype_source().replacen("l1 = 0.093", "l1 = 0.01", 1);
    let line = line_of(&src, "[kinematics]");
    let err = load_as_prototype(&src).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!("config/prototype.toml:{line}: kinematics: ")),
        "{err}"
    );
}

#[test]
fn unreadable_file_names_the_file() {
    let err = DaemonConfig::load("config/does-not-exist.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("config/does-not-exist.toml: cannot read config"),
        "{err}"
    );
}

#[test]
fn planar_config_declares_two_legs_and_differs_from_sim_only_there_and_in_the_5_9_gains() {
    let p = DaemonConfig::load(config_path("sim_planar.toml")).unwrap();
    let s = DaemonConfig::load(config_path("sim.toml")).unwrap();
    assert_eq!(p.controller.legs, 2);
    assert_eq!(s.controller.legs, 4);
    assert_eq!(p.absent_servos(), 0xF0);
    assert_eq!(s.absent_servos(), 0);
    // Thesis 5.9.
    assert_eq!(
        (p.controller.smc.roll.k_d, p.controller.smc.roll.delta),
        (0.3, 0.08)
    );
    let st = p.controller.super_twisting.roll;
    assert_eq!((st.lambda, st.w), (0.5, 0.1));
    let mut q = p.clone();
    q.controller.legs = 4;
    q.controller.smc = s.controller.smc;
    q.controller.super_twisting = s.controller.super_twisting;
    assert_eq!(q, s);
}

#[test]
fn leg_count_other_than_2_or_4_is_rejected() {
    let src = prototype_source().replacen("attitude = \"pd\"", "attitude = \"pd\"\nlegs = 3", 1);
    let err = load_as_prototype(&src).unwrap_err().to_string();
    assert!(err.contains("controller.legs"), "{err}");
}
