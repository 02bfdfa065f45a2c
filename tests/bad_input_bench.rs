//! Bad input to the bench tools and the configuration loaders, through the built binary: every
//! case checks the exit code (0 ok, 1 ran and the answer is no, 2 usage/config/input,
//! 3 hardware/port), a substring of the output, that no panic is printed, and that the process
//! ends within its time limit (a hang is killed and fails the case).
//!
//! Bus cases run against the simulated prototype served on ptys in this process (a clean bus,
//! an echoing adapter and a bus dropping 5 % of bytes), in real time with bus timing, as
//! `tests/bench_cli.rs` does. The runner is `tests/bad_input_support`;
//! `LG_BAD_INPUT_BIN=/path/to/landing-gear` runs the table against another build and reports.

#![cfg(target_os = "linux")]
#![allow(clippy::unwrap_used, clippy::panic)]

mod bad_input_support;

use std::path::{Path, PathBuf};

use bad_input_support::Case;
use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::faults::FaultConfig;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_pty, PtyLinks, ServeConfig, SimHandle};
use landing_gear_protocol::link::{Arrangement, Pacing};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// One bad input: arguments (`{bus}`, `{echo}`, `{lossy}`, `{dir}` replaced), the exit code and
/// a substring the output must contain.
fn case(args: &[&str], code: i32, says: &str) -> Case {
    Case::argv(args, code, says)
}

/// Like [`case`], and the output must not contain `not`.
fn case_not(args: &[&str], code: i32, says: &str, not: &str) -> Case {
    Case::argv(args, code, says).lacking(not)
}

const NOPORT: &str = "/dev/ttyUSB-landing-gear-missing";

fn cases() -> Vec<Case> {
    let mut t = vec![
        // --ids and --baud (checked before any port is opened).
        case(
            &["scan", "--port", NOPORT, "--ids", "0-254"],
            2,
            "out of range",
        ),
        case(
            &["scan", "--port", NOPORT, "--ids", "5-1"],
            2,
            "runs backwards",
        ),
        case(
            &["scan", "--port", NOPORT, "--ids", "1,3,1"],
            2,
            "ID 1 is listed twice",
        ),
        case(
            &["scan", "--port", NOPORT, "--ids", "1-3,2"],
            2,
            "ID 2 is listed twice",
        ),
        case(&["scan", "--port", NOPORT, "--ids", ""], 2, "empty item"),
        case(
            &["scan", "--port", NOPORT, "--ids", "abc"],
            2,
            "not a servo ID",
        ),
        case(
            &["scan", "--port", NOPORT, "--ids", "1,,2"],
            2,
            "empty item",
        ),
        case(
            &["scan", "--port", NOPORT, "--baud", "12345"],
            2,
            "accepted rates: 1000000",
        ),
        case(&["scan", "--port", NOPORT, "--baud", "666667"], 2, "AX-18A"),
        case(&["scan", "--port", NOPORT, "--baud", "2M"], 2, "AX-18A"),
        case(
            &["scan", "--port", NOPORT, "--baud", "fast"],
            2,
            "not a baud rate",
        ),
        case(
            &["scan", "--port", NOPORT, "--baud", "0"],
            2,
            "not a baud rate",
        ),
        case(
            &["scan", "--port", NOPORT, "--baud", "1M,300000"],
            2,
            "accepted rates",
        ),
        case(
            &["ping", "--port", NOPORT, "--baud", "300000", "1"],
            2,
            "AX-18A",
        ),
        case(&["ping", "--port", NOPORT, "254"], 2, "broadcast"),
        case(&["ping", "--port", NOPORT, "-1"], 2, "error"),
        case(&["scan", "--port", NOPORT, "--retries", "11"], 2, "retries"),
        case(
            &["monitor", "--port", NOPORT, "--interval-ms", "0"],
            2,
            "interval-ms",
        ),
        case(
            &["torque", "--port", NOPORT, "on", "1-300"],
            2,
            "out of range",
        ),
        // Registers and values (checked before the port).
        case(
            &["read", "--port", NOPORT, "1", "nosuch"],
            2,
            "unknown register",
        ),
        case(
            &["read", "--port", NOPORT, "1", "31"],
            2,
            "high byte of goal_position",
        ),
        case(
            &["write", "--port", NOPORT, "1", "goal_position", "1024"],
            2,
            "0..=1023",
        ),
        case(
            &["write", "--port", NOPORT, "1", "present_position", "5"],
            2,
            "read-only",
        ),
        case(
            &["write", "--port", NOPORT, "1", "goal_position", "on"],
            2,
            "goal_position",
        ),
        // --config for write and scan.
        case(
            &[
                "write",
                "--port",
                NOPORT,
                "--config",
                "{dir}/missing.toml",
                "1",
                "goal_position",
                "700",
            ],
            2,
            "cannot read config",
        ),
        case(
            &[
                "write",
                "--port",
                NOPORT,
                "--config",
                "{dir}/narrow.toml",
                "9",
                "goal_position",
                "700",
            ],
            2,
            "servo 9 is not one of",
        ),
        case(
            &[
                "write",
                "--port",
                NOPORT,
                "--config",
                "{dir}/narrow.toml",
                "1",
                "goal_position",
                "620",
            ],
            2,
            "650..=900",
        ),
        case(
            &["scan", "--port", NOPORT, "--config", "{dir}/baud12345.toml"],
            2,
            "link.baud",
        ),
        case(
            &["eeprom", "--port", NOPORT, "--config", "{dir}/missing.toml"],
            2,
            "cannot read config",
        ),
        // Ports.
        case(&["scan", "--port", NOPORT], 3, "no such serial device"),
        case(&["ping", "--port", "/dev/null", "1"], 3, "/dev/null"),
        case(&["latency", "--port", NOPORT], 3, "no such serial device"),
        // A clean simulated bus.
        case(
            &["scan", "--port", "{bus}", "--ids", "1-8"],
            0,
            "found 8 servos",
        ),
        case(
            &["scan", "--port", "{bus}", "--ids", "1-10"],
            1,
            "expected servos 9-10 did not answer",
        ),
        case(
            &[
                "scan",
                "--port",
                "{bus}",
                "--config",
                "config/prototype.toml",
            ],
            0,
            "found 8 servos",
        ),
        case(
            &["scan", "--port", "{bus}", "--config", "{dir}/id9.toml"],
            1,
            "expected servo 9",
        ),
        case(
            &["ping", "--port", "{bus}", "42"],
            1,
            "servo 42 did not answer",
        ),
        case(&["ping", "--port", "{bus}", "1"], 0, "answered PING"),
        case(
            &["read", "--port", "{bus}", "--timeout-ms", "nan", "1", "id"],
            2,
            "non-negative",
        ),
        case(
            &["write", "--port", "{bus}", "1", "cw_angle_limit", "1000"],
            2,
            "would invert",
        ),
        case(
            &["write", "--port", "{bus}", "1", "ccw_angle_limit", "600"],
            2,
            "would invert",
        ),
        case(
            &["write", "--port", "{bus}", "1", "goal_position", "600"],
            2,
            "angle limits",
        ),
        case(
            &[
                "write",
                "--port",
                "{bus}",
                "--config",
                "{dir}/narrow.toml",
                "1",
                "cw_angle_limit",
                "640",
            ],
            2,
            "650..=1023",
        ),
        case(
            &[
                "write",
                "--port",
                "{bus}",
                "--config",
                "{dir}/narrow.toml",
                "1",
                "ccw_angle_limit",
                "950",
            ],
            2,
            "0..=900",
        ),
        case(
            &[
                "write",
                "--port",
                "{bus}",
                "--config",
                "{dir}/narrow.toml",
                "1",
                "goal_position",
                "950",
            ],
            2,
            "joint limits for servo 1",
        ),
        case(
            &["read", "--port", "{bus}", "1", "cw_angle_limit"],
            0,
            "cw_angle_limit = 611",
        ),
        // An echoing adapter.
        case_not(
            &["scan", "--port", "{echo}", "--ids", "0-20"],
            3,
            "--echo-cancel",
            "found",
        ),
        case(
            &["ping", "--port", "{echo}", "200"],
            3,
            "echoes what it sends",
        ),
        case_not(
            &["read", "--port", "{echo}", "1", "cw_angle_limit"],
            3,
            "echoes",
            "angle limit",
        ),
        case(
            &["scan", "--port", "{echo}", "--ids", "1-8", "--echo-cancel"],
            0,
            "found 8 servos",
        ),
        case(
            &["ping", "--port", "{echo}", "--echo-cancel", "200"],
            1,
            "did not answer",
        ),
        case_not(
            &["land", "--scenario", "flat", "--faults", "echo"],
            3,
            "echoes",
            "angle limit",
        ),
        // Daemon configuration.
        case(
            &["land", "--seed", "-1"],
            2,
            "a seed is a whole number 0..=",
        ),
        case(&["land", "--seed", "1.5"], 2, "not a seed"),
        case(
            &["land", "--config", "{dir}/missing.toml"],
            2,
            "cannot read",
        ),
        case(
            &["land", "--config", "{dir}/baud12345.toml"],
            2,
            ":16: link.baud: 12345 is not in",
        ),
        case_not(
            &["land", "--config", "{dir}/header.toml"],
            2,
            "header.toml:38:8: invalid table header",
            "repeat_goals",
        ),
        case(
            &["land", "--config", "{dir}/telbaud.toml"],
            2,
            "link.telemetry_baud",
        ),
        case(
            &["land", "--config", "{dir}/typo.toml"],
            2,
            "unknown field `echo_cancle`",
        ),
        case(
            &["land", "--config", "{dir}/budget.toml"],
            2,
            "bus.read_budget_us",
        ),
        case(
            &["land", "--config", "{dir}/dupid.toml"],
            2,
            "appears twice",
        ),
        case(
            &["land", "--config", "{dir}/inverted.toml"],
            2,
            "must be below the CCW limit",
        ),
        case(&["land", "--rate", "0"], 2, "--rate 0"),
        // Scenarios and plant parameters.
        case(
            &["land", "--scenario", "moon"],
            2,
            "(flat, slope20, steps12)",
        ),
        case(
            &["sim", "--scenario", "moon"],
            2,
            "(flat, slope20, steps12)",
        ),
        case(
            &["land", "--scenario", "{dir}/hold.toml"],
            2,
            "unknown field `control`",
        ),
        case(
            &["land", "--scenario", "{dir}/noplant.toml"],
            2,
            "plant.params",
        ),
        case(
            &["sim", "--scenario", "{dir}/noplant.toml"],
            2,
            "plant.params",
        ),
        case(
            &["land", "--scenario", "{dir}/long.toml"],
            2,
            "run.duration_s",
        ),
        case(
            &["land", "--scenario", "{dir}/high.toml"],
            2,
            "initial.height",
        ),
        case(
            &["land", "--scenario", "{dir}/roll.toml"],
            2,
            "initial.roll_deg",
        ),
        case(
            &["land", "--scenario", "{dir}/latency.toml"],
            2,
            "faults.latency_us",
        ),
        case(
            &["land", "--scenario", "{dir}/syntax.toml"],
            2,
            "syntax.toml:",
        ),
        case(
            &["land", "--scenario", "{dir}/tinydt.toml"],
            2,
            "tinydt_plant.toml:6: field `dt`",
        ),
        case(
            &["land", "--scenario", "{dir}/heavy.toml"],
            2,
            "field `body.mass`",
        ),
        case(
            &["land", "--scenario", "{dir}/plantkey.toml"],
            2,
            "unknown field",
        ),
    ];
    // A bus that drops 5 % of bytes: each scan must still find all eight (three scans, as one
    // lucky scan proves little).
    t.extend((0..3).map(|_| {
        case(
            &["scan", "--port", "{lossy}", "--ids", "1-8"],
            0,
            "found 8 servos",
        )
    }));
    t
}

/// Writes the case files into `dir`: edits of the shipped files.
fn write_files(dir: &Path) {
    let read = |p: &str| std::fs::read_to_string(Path::new(ROOT).join(p)).unwrap();
    let proto = read("config/prototype.toml");
    let sim = read("config/sim.toml");
    let flat = read("config/scenarios/flat.toml");
    let plant = read("config/plant/thesis.toml");
    let edit = |name: &str, base: &str, from: &str, to: &str| {
        assert!(base.contains(from), "{from:?} not in the base of {name}");
        std::fs::write(dir.join(name), base.replacen(from, to, 1)).unwrap();
    };
    let cw = "cw_limit = [611, 51, 61, 512, 611, 51, 61, 512]";
    let ccw = "ccw_limit = [963, 512, 413, 973, 963, 512, 413, 973]";
    let narrow = proto
        .replace(cw, "cw_limit = [650, 51, 61, 512, 611, 51, 61, 512]")
        .replace(ccw, "ccw_limit = [900, 512, 413, 973, 963, 512, 413, 973]");
    std::fs::write(dir.join("narrow.toml"), narrow).unwrap();
    let ids = "ids = [1, 2, 3, 4, 5, 6, 7, 8]";
    edit("id9.toml", &proto, ids, "ids = [1, 2, 3, 4, 5, 6, 7, 9]");
    edit("dupid.toml", &sim, ids, "ids = [1, 2, 3, 4, 5, 6, 7, 7]");
    edit("baud12345.toml", &sim, "baud = 1_000_000", "baud = 12345");
    edit("header.toml", &sim, "[servos]", "[servos");
    edit(
        "telbaud.toml",
        &sim,
        "telemetry_baud = 1_000_000",
        "telemetry_baud = 0",
    );
    edit("typo.toml", &sim, "[bus]\n", "[bus]\necho_cancle = true\n");
    edit(
        "budget.toml",
        &sim,
        "read_budget_us = 6_000",
        "read_budget_us = 5_000_000",
    );
    edit(
        "inverted.toml",
        &sim,
        cw,
        "cw_limit = [611, 51, 500, 512, 611, 51, 61, 512]",
    );
    edit("hold.toml", &flat, "[run]\n", "[run]\ncontrol = \"hold\"\n");
    edit(
        "noplant.toml",
        &flat,
        "params = \"thesis\"",
        "params = \"nope.toml\"",
    );
    edit("long.toml", &flat, "duration_s = 20.0", "duration_s = 1e9");
    edit("high.toml", &flat, "height = 0.85", "height = 1000.0");
    edit(
        "roll.toml",
        &flat,
        "[initial]\n",
        "[initial]\nroll_deg = 200.0\n",
    );
    edit(
        "latency.toml",
        &flat,
        "[faults]",
        "[faults]\nlatency_us = 1000000000",
    );
    edit("syntax.toml", &flat, "[rig]", "[rig");
    for (name, plant_name, from, to) in [
        (
            "tinydt.toml",
            "tinydt_plant.toml",
            "dt = 0.001",
            "dt = 1e-9",
        ),
        ("heavy.toml", "heavy_plant.toml", "mass = 2.5", "mass = 1e9"),
        (
            "plantkey.toml",
            "key_plant.toml",
            "gravity = 9.81",
            "gravity = 9.81\nwind = 3.0",
        ),
    ] {
        edit(plant_name, &plant, from, to);
        edit(
            name,
            &flat,
            "params = \"thesis\"",
            &format!("params = \"{plant_name}\""),
        );
    }
}

/// A simulated prototype on ptys (real time, bus timing), `faults` as `sim --faults`.
fn serve(faults: &str) -> SimHandle<VirtualBoard> {
    let scenario = Scenario::builtin("flat").unwrap();
    let board = VirtualBoard::new(&scenario, Arrangement::Split, 7).unwrap();
    let mut f = FaultConfig::default();
    f.apply_spec(faults).unwrap();
    let cfg = ServeConfig {
        pacing: Pacing::Realtime,
        time_scale: 1.0,
        bus_timing: true,
        faults: f,
        fault_seed: 42,
        ..ServeConfig::default()
    };
    start_pty(board, &cfg, &PtyLinks::default()).unwrap()
}

fn bus_of(sim: &SimHandle<VirtualBoard>) -> String {
    let p = sim.ports().bus.as_ref().unwrap().open_path();
    p.display().to_string()
}

#[test]
fn bench_and_config_bad_inputs_keep_the_contract() {
    let dir: PathBuf =
        std::env::temp_dir().join(format!("lg-bad-input-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    write_files(&dir);
    let clean = serve("");
    let echo = serve("echo");
    let lossy = serve("drop=0.05");
    let (bus, echo_bus, lossy_bus) = (bus_of(&clean), bus_of(&echo), bus_of(&lossy));
    let dir_s = dir.display().to_string();
    let cases = cases();
    assert!(cases.len() >= 60, "{} cases", cases.len());
    bad_input_support::run_table("bad_input_bench", &cases, &|a| {
        a.replace("{bus}", &bus)
            .replace("{echo}", &echo_bus)
            .replace("{lossy}", &lossy_bus)
            .replace("{dir}", &dir_s)
    });
    let _ = std::fs::remove_dir_all(&dir);
}
