//! `landing-gear sim` through its library entry point: argument resolution, the printed device
//! paths, the end of the scenario, and configuration errors (exit 2, naming file, line and field).
#![allow(clippy::unwrap_used)] // tests may unwrap

use std::sync::atomic::AtomicBool;

use clap::Parser;
use landing_gear::sim::{run_sim_with, SimArgs, SimError};
use landing_gear_protocol::link::{Arrangement, Pacing};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    sim: SimArgs,
}

fn args(a: &[&str]) -> SimArgs {
    Cli::try_parse_from(std::iter::once("sim").chain(a.iter().copied()))
        .unwrap()
        .sim
}

fn lines(out: &[u8]) -> Vec<String> {
    String::from_utf8_lossy(out)
        .lines()
        .map(str::to_owned)
        .collect()
}

#[test]
fn defaults_are_slope20_split_realtime_without_bus_timing() {
    let plan = args(&[]).plan().unwrap();
    assert_eq!(plan.scenario.name, "slope20");
    assert_eq!(plan.arrangement, Arrangement::Split);
    assert_eq!(plan.serve.pacing, Pacing::Realtime);
    assert_eq!(plan.serve.time_scale, 1.0);
    assert!(!plan.serve.bus_timing);
    assert_eq!(plan.seed, plan.scenario.run.seed);
    assert_eq!(
        plan.serve.end_us,
        Some((plan.scenario.run.duration_s * 1e6).round() as u64)
    );
}

#[test]
fn options_resolve_into_the_plan() {
    let plan = args(&[
        "--scenario",
        "flat",
        "--seed",
        "42",
        "--faults",
        "drop=0.5,silent=3",
        "--bus-timing",
        "--baud",
        "57600",
        "--time-scale",
        "2",
    ])
    .plan()
    .unwrap();
    assert_eq!(plan.seed, 42);
    assert_eq!(plan.serve.faults.drop, 0.5);
    assert_eq!(plan.serve.faults.silent[0].id, 3);
    assert!(plan.serve.bus_timing);
    assert_eq!(plan.serve.bus_baud, 57600);
    assert_eq!(plan.serve.pacing, Pacing::Realtime);
    assert_eq!(plan.serve.time_scale, 2.0);
    // Lockstep never times the bus, whatever was asked.
    let plan = args(&["--lockstep", "--bus-timing", "--duration", "0"])
        .plan()
        .unwrap();
    assert_eq!(plan.serve.pacing, Pacing::Lockstep);
    assert!(!plan.serve.bus_timing);
    assert_eq!(plan.serve.end_us, None);
    // --single-link selects the single arrangement.
    let plan = args(&["--single-link", "/tmp/x"]).plan().unwrap();
    assert_eq!(plan.arrangement, Arrangement::Single);
    // --arrangement takes the protocol crate's lowercase names.
    let plan = args(&["--arrangement", "single"]).plan().unwrap();
    assert_eq!(plan.arrangement, Arrangement::Single);
    let plan = args(&["--arrangement", "split"]).plan().unwrap();
    assert_eq!(plan.arrangement, Arrangement::Split);
    assert!(Cli::try_parse_from(["sim", "--arrangement", "Single"]).is_err());
    assert!(args(&["--arrangement", "split", "--single-link", "/tmp/x"])
        .plan()
        .is_err());
    assert!(Cli::try_parse_from(["sim", "--single-link", "/a", "--bus-link", "/b"]).is_err());
    assert!(Cli::try_parse_from(["sim", "--lockstep", "--realtime"]).is_err());
}

#[test]
fn single_link_run_prints_its_pty_and_link_and_ends_with_the_scenario() {
    let link = std::env::temp_dir().join(format!("lg-sim-single-{}", std::process::id()));
    let a = args(&[
        "--scenario",
        "flat",
        "--single-link",
        link.to_str().unwrap(),
        "--time-scale",
        "50",
        "--duration",
        "0.2",
    ]);
    let mut out = Vec::new();
    let code = run_sim_with(&a, &mut out, &AtomicBool::new(false)).unwrap();
    assert_eq!(code, std::process::ExitCode::SUCCESS);
    let l = lines(&out);
    let single = l.iter().find_map(|x| x.strip_prefix("single: ")).unwrap();
    assert!(single.starts_with("/dev/pts/"), "{l:?}");
    assert!(
        l.contains(&format!("single-link: {}", link.display())),
        "{l:?}"
    );
    assert!(
        !l.iter()
            .any(|x| x.starts_with("bus: ") || x.starts_with("telemetry: ")),
        "{l:?}"
    );
    assert_eq!(l.iter().filter(|x| *x == "ready").count(), 1);
    assert_eq!(l.last().map(String::as_str), Some("end: scenario-ended"));
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "symlink left behind"
    );
}

#[test]
fn a_stop_request_ends_the_run_as_a_signal_would() {
    let a = args(&["--scenario", "flat", "--lockstep", "--duration", "0"]);
    let mut out = Vec::new();
    let code = run_sim_with(&a, &mut out, &AtomicBool::new(true)).unwrap();
    assert_eq!(code, std::process::ExitCode::SUCCESS);
    let l = lines(&out);
    assert!(
        l.iter().any(|x| x.starts_with("bus: /dev/pts/"))
            && l.iter().any(|x| x.starts_with("telemetry: /dev/pts/"))
    );
    assert_eq!(l.last().map(String::as_str), Some("end: interrupted"));
}

fn scenario_file(name: &str, faults: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("lg-sim-{name}-{}.toml", std::process::id()));
    let text = format!(
        "name = \"bad\"\n[plant]\nparams = \"thesis\"\n[terrain]\nkind = \"flat\"\n[rig]\nkind = \"free\"\n\
         [initial]\nheight = 0.5\npose = \"landing\"\n[run]\nduration_s = 1.0\n[faults]\n{faults}\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn bad_fault_values_in_a_scenario_name_file_line_and_field() {
    // Line 14 of the file is the [faults] entry.
    for (name, faults, field) in [
        ("range", "drop = 3.0", "outside 0..=1"),
        ("unknown", "dorp = 0.1", "dorp"),
    ] {
        let path = scenario_file(name, faults);
        let err = run_sim_with(
            &args(&["--scenario", path.to_str().unwrap()]),
            &mut Vec::new(),
            &AtomicBool::new(true),
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, SimError::Scenario(_)), "{err:?}");
        assert!(
            msg.contains(&path.display().to_string())
                && msg.contains(":14:")
                && msg.contains(field),
            "{msg}"
        );
        assert_eq!(err.exit_code(), std::process::ExitCode::from(2));
        std::fs::remove_file(&path).unwrap();
    }
}

#[test]
fn usage_errors_exit_2() {
    // (A time scale out of bounds is refused by the argument parser: tests/bad_input.rs.)
    for a in [
        &["--faults", "drop=2"][..],
        &["--scenario", "no-such-scenario"],
        &["--arrangement", "split", "--single-link", "/tmp/x"],
    ] {
        let err = run_sim_with(&args(a), &mut Vec::new(), &AtomicBool::new(true)).unwrap_err();
        assert_eq!(
            err.exit_code(),
            std::process::ExitCode::from(2),
            "{a:?}: {err}"
        );
    }
}
