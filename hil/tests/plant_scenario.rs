//! Scenario and parameter files: the built-ins load and make sense, bad files are reported with
//! file, line and field.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use landing_gear_hil::plant::{ConfigError, PlantParams};
use landing_gear_hil::scenario::{Scenario, ScenarioError, BUILTIN};
use nalgebra::Vector3;

#[test]
fn builtin_parameter_sets_parse() {
    let thesis = PlantParams::from_toml_str(
        include_str!("../../config/plant/thesis.toml"),
        "thesis.toml",
    )
    .unwrap();
    assert_eq!(thesis, PlantParams::thesis());
    assert!((thesis.total_mass() - 3.5).abs() < 1e-12);
    assert_eq!(thesis.legs.upper_length, 0.0935);
    assert_eq!(thesis.foot_contact.stiffness, 900.0);
    let planar = PlantParams::from_toml_str(
        include_str!("../../config/plant/planar.toml"),
        "planar.toml",
    )
    .unwrap();
    assert_eq!(planar, PlantParams::planar());
    assert_eq!(PlantParams::named("planar"), Some(planar.clone()));
    // Table 5-1: 3 kg in all, the body and two legs (`total_mass` counts the 3-D plant's four).
    let two_legs = planar.body.mass
        + planar.body.rotor_mass
        + 2.0 * (planar.legs.upper_mass + planar.legs.lower_mass);
    assert!((two_legs - 3.0).abs() < 1e-9, "{two_legs}");
    let proto = PlantParams::prototype();
    assert_eq!(proto.name, "prototype");
    assert!((proto.total_mass() - 3.0).abs() < 1e-12);
    assert_eq!(
        (proto.legs.upper_length, proto.legs.lower_length),
        (0.093, 0.096)
    );
    assert_eq!(
        PlantParams::load("../config/plant/thesis.toml").unwrap(),
        thesis
    );
}

#[test]
fn builtin_scenarios_start_high_enough_for_the_landing_sequence() {
    for name in BUILTIN {
        let s = Scenario::builtin(name).unwrap();
        assert_eq!(s.name, name);
        let plant = s.build_plant().unwrap();
        // The range sensor on the body bottom must read > 500 mm so the controller starts in
        // the flight pose.
        let bottom = Vector3::new(0.0, 0.0, -0.5 * plant.params().body.size[2]);
        let range = plant.range_along_body_axis(bottom).unwrap();
        println!(
            "{name}: initial range {range:.3} m, max step {:.3}",
            plant.terrain().max_step()
        );
        assert!(range > 0.55, "{name}: range {range}");
        assert!(plant.foot_in_contact().iter().all(|c| !c));
        assert!(plant.truth().rope_tension > 0.0);
    }
    let steps = Scenario::builtin("steps12").unwrap().build_plant().unwrap();
    assert!((steps.terrain().max_step() - 0.12).abs() < 1e-12);
    assert!(matches!(
        Scenario::builtin("moon"),
        Err(ScenarioError::UnknownBuiltin(_))
    ));
}

#[test]
fn files_on_disk_match_the_builtins() {
    for name in BUILTIN {
        let disk = Scenario::load(format!("../config/scenarios/{name}.toml")).unwrap();
        let builtin = Scenario::builtin(name).unwrap();
        assert_eq!(disk.terrain, builtin.terrain);
        assert_eq!(disk.rig, builtin.rig);
        assert_eq!(disk.initial, builtin.initial);
    }
}

fn parse_error(text: &str) -> (String, usize, usize, String) {
    match Scenario::from_toml_str(text, "bad.toml") {
        Err(ScenarioError::Parse {
            file,
            line,
            column,
            message,
        }) => (file, line, column, message),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

const GOOD: &str = include_str!("../../config/scenarios/flat.toml");

#[test]
fn a_bad_scenario_names_file_line_and_field() {
    // Misspelt key in [initial].
    let bad = GOOD.replace("height = 0.85", "hieght = 0.85");
    let (file, line, _, message) = parse_error(&bad);
    let expected_line = bad.lines().position(|l| l.starts_with("hieght")).unwrap() + 1;
    println!("{file}:{line}: {message}");
    assert_eq!(file, "bad.toml");
    assert_eq!(line, expected_line);
    assert!(message.contains("hieght"), "{message}");

    // Wrong type.
    let bad = GOOD.replace("rate = -0.1", "rate = \"slow\"");
    let (_, line, column, message) = parse_error(&bad);
    let expected_line = bad.lines().position(|l| l.starts_with("rate")).unwrap() + 1;
    println!("bad.toml:{line}:{column}: {message}");
    assert_eq!(line, expected_line);
    assert_eq!(column, 8);

    // Semantically wrong value: named with its line too.
    let bad = GOOD.replace("duration_s = 20.0", "duration_s = -1.0");
    match Scenario::from_toml_str(&bad, "bad.toml") {
        Err(e @ ScenarioError::Invalid { .. }) => {
            let text = e.to_string();
            let expected_line = bad
                .lines()
                .position(|l| l.starts_with("duration_s"))
                .unwrap()
                + 1;
            println!("{text}");
            assert!(
                text.starts_with(&format!("bad.toml:{expected_line}: field `run.duration_s`")),
                "{text}"
            );
        }
        other => panic!("expected an invalid-value error, got {other:?}"),
    }

    // A field the rig kind does not use.
    let bad = GOOD.replace("rate = -0.1", "rate = -0.1\ngain = 3.0");
    assert!(matches!(
        Scenario::from_toml_str(&bad, "bad.toml"),
        Err(ScenarioError::Invalid { field, .. }) if field == "rig.gain"
    ));

    // From disk, the path is in the message.
    let path = std::env::temp_dir().join("plant_scenario_bad.toml");
    std::fs::write(&path, GOOD.replace("kind = \"flat\"", "kind = \"ice\"")).unwrap();
    let e = Scenario::load(&path).unwrap_err();
    println!("{e}");
    assert!(e.to_string().starts_with(&format!("{}:", path.display())));
    assert!(e.to_string().contains("ice"));
}

#[test]
fn a_bad_parameter_file_names_file_line_and_field() {
    let text = include_str!("../../config/plant/thesis.toml")
        .replace("stiffness = 900.0", "stifness = 900.0");
    match PlantParams::from_toml_str(&text, "p.toml") {
        Err(ConfigError::Parse {
            file,
            line,
            message,
            ..
        }) => {
            let expected = text
                .lines()
                .position(|l| l.starts_with("stifness"))
                .unwrap()
                + 1;
            assert_eq!((file.as_str(), line), ("p.toml", expected));
            assert!(message.contains("stifness"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    let text = include_str!("../../config/plant/thesis.toml")
        .replace("mu_dynamic = 0.6", "mu_dynamic = 0.9");
    assert!(matches!(
        PlantParams::from_toml_str(&text, "p.toml"),
        Err(ConfigError::Invalid { field, .. }) if field == "foot_contact.mu_dynamic"
    ));
}

#[test]
fn the_servos_section_selects_the_joint_controller_of_the_simulated_servos() {
    use landing_gear_hil::servo::{JointController, PidGains};
    // Default: the AX-18A's own controller.
    let ax = Scenario::from_toml_str(GOOD, "flat.toml").unwrap();
    assert_eq!(ax.servo_params().joint_controller, JointController::Ax18a);
    // The thesis' Table 5-4 joint PID reaches the servo parameters as written.
    let text = format!(
        "{GOOD}\n[servos]\njoint_controller = \"pid\"\nkp = 10.0\nki = 14.0\nkd = 0.4\nmax_torque_nm = 1.76\n"
    );
    let pid = Scenario::from_toml_str(&text, "pid.toml").unwrap();
    assert_eq!(
        pid.servo_params().joint_controller,
        JointController::Pid(PidGains {
            kp: 10.0,
            ki: 14.0,
            kd: 0.4,
            max_torque_nm: 1.76
        })
    );
    // ... and the board built from the scenario runs its servos with it.
    let board = landing_gear_hil::board::VirtualBoard::new(
        &pid,
        landing_gear_protocol::link::Arrangement::Split,
        1,
    )
    .unwrap();
    assert!(board
        .servos()
        .iter()
        .all(|s| s.params().joint_controller == pid.servo_params().joint_controller));
    // A gain without "pid" would do nothing: refused, naming its line.
    let stray = format!("{GOOD}\n[servos]\nkd = 0.4\n");
    match Scenario::from_toml_str(&stray, "stray.toml") {
        Err(e) => assert!(e.to_string().contains("servos.kd"), "{e}"),
        Ok(_) => panic!("a PID gain with the AX-18A model must be refused"),
    }
}
