//! The bad-input table: the built binary on bad inputs to every subcommand except the bench
//! tools (those are `tests/bad_input_bench.rs`): `plot`, `export`, `info`, `recover`, `replay`,
//! `land`, `run`, `sim`, `sweep` and main-level usage, plus damaged recordings whose readable
//! part is used. Each case runs under a time limit (the child is killed and the case fails on a
//! hang) and checks the exit code of the contract (README, "Exit codes"), a substring of the
//! message and that nothing panicked (the runner is `tests/bad_input_support`).
//!
//! `cargo test --test bad_input -- --nocapture` prints the cases and exit codes per subcommand;
//! `LG_BAD_INPUT_BIN=/path/to/landing-gear` runs the table against another build and reports.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // tests may unwrap

#[path = "record_support/mod.rs"]
mod support;

mod bad_input_support;

use std::path::Path;

use bad_input_support::{Case, BUILT};
use landing_gear::record::RecorderOptions;

fn case(group: &str, args: &str, code: i32, needle: &str) -> Case {
    Case::line(group, args, code, needle)
}

/// The fixtures are made with the built binary, also when the table runs another one.
fn run(args: &[String]) -> bad_input_support::Ran {
    bad_input_support::run(BUILT, args)
}

/// The damaged and non-recording inputs every reading tool is tried on.
fn write_fixtures(dir: &Path) {
    let good = dir.join("good.mcap");
    support::write_landing(&good, RecorderOptions::default(), true);
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(dir.join("half.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    std::fs::write(dir.join("cut10.mcap"), &bytes[..bytes.len() - 10]).unwrap();
    std::fs::write(dir.join("magic.mcap"), &bytes[..8]).unwrap();
    std::fs::write(dir.join("empty.mcap"), b"").unwrap();
    std::fs::write(dir.join("text.mcap"), b"hello, this is not a recording\n").unwrap();
    // Deterministic "random" bytes (an LCG): no magic, no structure.
    let mut x: u32 = 12345;
    let random: Vec<u8> = (0..4096)
        .map(|_| {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            (x >> 16) as u8
        })
        .collect();
    std::fs::write(dir.join("random.mcap"), random).unwrap();
    // The MCAP magic, then garbage: readable header, no record.
    let mut garbage = bytes[..8].to_vec();
    garbage.extend_from_slice(&[0xEE; 64]);
    std::fs::write(dir.join("garbage.mcap"), garbage).unwrap();
    std::fs::create_dir_all(dir.join("adir")).unwrap();
    std::fs::write(dir.join("bad.toml"), "[servos\nids = [1, 2]\n").unwrap();
    std::fs::write(dir.join("scen_bad.toml"), "name = \"x\"\n[run\n").unwrap();

    // A real (short) lockstep landing for replay: its configuration metadata is the daemon's.
    let flat = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenarios/flat.toml");
    let text = std::fs::read_to_string(flat).unwrap();
    assert!(text.contains("duration_s = 20.0"), "flat.toml changed");
    let short = dir.join("short_flat.toml");
    std::fs::write(
        &short,
        text.replace("duration_s = 20.0", "duration_s = 3.0"),
    )
    .unwrap();
    // `[servos]`: the PID's numbers are required with "pid", bounded, refused with "ax18a".
    for (name, servos) in [
        (
            "servos_missing",
            "joint_controller = \"pid\"\nkp = 10.0\nki = 14.0\nkd = 0.4\n",
        ),
        (
            "servos_ax_gain",
            "joint_controller = \"ax18a\"\nkp = 10.0\n",
        ),
        (
            "servos_huge",
            "joint_controller = \"pid\"\nkp = 1e6\nki = 14.0\nkd = 0.4\nmax_torque_nm = 1.76\n",
        ),
    ] {
        std::fs::write(
            dir.join(format!("{name}.toml")),
            format!("{text}\n[servos]\n{servos}"),
        )
        .unwrap();
    }
    let land = dir.join("land.mcap");
    let ran = run(&[
        "land".to_owned(),
        "--scenario".to_owned(),
        short.display().to_string(),
        "--record".to_owned(),
        land.display().to_string(),
    ]);
    assert!(!ran.hung && land.exists(), "{}", ran.text);
    let bytes = std::fs::read(&land).unwrap();
    std::fs::write(dir.join("land_half.mcap"), &bytes[..bytes.len() * 3 / 4]).unwrap();
}

/// The not-an-MCAP inputs: (file, message).
const NOT_RECORDINGS: [(&str, &str); 6] = [
    ("{dir}/missing.mcap", "No such file"),
    ("{dir}/empty.mcap", "empty file"),
    ("{dir}/text.mcap", "not an MCAP file"),
    ("{dir}/random.mcap", "not an MCAP file"),
    ("{dir}/adir", "a directory"),
    ("{dir}/garbage.mcap", "unreadable"),
];

fn table() -> Vec<Case> {
    let mut t = vec![
        // Main-level usage.
        case("main", "bogus", 2, "unrecognized subcommand"),
        case("main", "--bogus", 2, "unexpected argument"),
        case("main", "help bogus", 2, "unrecognized subcommand"),
        case("main", "--version", 0, "landing-gear"),
        case("main", "--help", 0, "Exit codes (every subcommand)"),
        case("main", "land --bogus", 2, "unexpected argument"),
        case("main", "info", 2, "required"),
        case("main", "plot", 2, "required"),
        case("main", "export", 2, "required"),
        case("main", "recover", 2, "required"),
        case("main", "replay", 2, "required"),
    ];
    // Every subcommand's --help states the contract (bench tools' included).
    for sub in [
        "land", "run", "sim", "plot", "export", "info", "recover", "replay", "ports", "scan",
        "ping", "read", "write", "torque", "monitor", "eeprom", "latency",
    ] {
        t.push(case(
            "help",
            &format!("{sub} --help"),
            0,
            "4 tipped or body contact",
        ));
    }

    // plot
    t.extend([
        case("plot", "plot {dir}/good.mcap", 2, "--output"),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.jpg",
            2,
            ".png or .svg",
        ),
        case("plot", "plot {dir}/good.mcap -o {dir}/x", 2, ".png or .svg"),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/adir/",
            2,
            ".png or .svg",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/nodir/x.png",
            2,
            "does not exist",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width 0 --height 0",
            2,
            "too small",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width 299",
            2,
            "too small",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --height 399",
            2,
            "too small",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width 100000 --height 100000",
            2,
            "too large",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width 38000 --height 38000",
            2,
            "too large",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width 8192 --height 8192",
            2,
            "at most 33554432 pixels",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width 8193",
            2,
            "too large",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width -5",
            2,
            "unexpected argument",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width abc",
            2,
            "invalid value",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --width 1e3",
            2,
            "invalid value",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --fsr-threshold NaN",
            2,
            "0..=4095",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --fsr-setpoint=-1",
            2,
            "0..=4095",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --fsr-threshold 1e9",
            2,
            "0..=4095",
        ),
        case(
            "plot",
            "plot {dir}/good.mcap -o {dir}/x.png --fsr-setpoint x",
            2,
            "invalid value",
        ),
        case(
            "plot",
            "plot {dir}/magic.mcap -o {dir}/x.png",
            2,
            "no message could be read",
        ),
        case(
            "plot",
            "plot {dir}/half.mcap -o {dir}/half.png",
            0,
            "truncated at byte",
        ),
        case(
            "plot",
            "plot {dir}/cut10.mcap -o {dir}/cut10.svg",
            0,
            "no message is lost",
        ),
    ]);
    for (file, msg) in NOT_RECORDINGS {
        t.push(case(
            "plot",
            &format!("plot {file} -o {{dir}}/y.png"),
            2,
            msg,
        ));
    }

    // export
    t.extend([
        case("export", "export {dir}/good.mcap", 2, "--output"),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/e.csv --channel /nope",
            2,
            "no channel named \"/nope\" (channels: /bus, /controller/state",
        ),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/e.csv --channel",
            2,
            "a value is required",
        ),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/e.csv --channel estimate",
            2,
            "/estimate",
        ),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/nodir/x.csv",
            2,
            "does not exist",
        ),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/nodir/x.csv --channel /estimate",
            2,
            "nodir does not exist",
        ),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/nodir/",
            2,
            "does not exist",
        ),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/adir --channel /estimate",
            2,
            "is a directory",
        ),
        case(
            "export",
            "export {dir}/magic.mcap -o {dir}/m.csv",
            2,
            "no JSON messages",
        ),
        case(
            "export",
            "export {dir}/half.mcap -o {dir}/h.csv",
            0,
            "truncated at byte",
        ),
        case(
            "export",
            "export {dir}/half.mcap -o {dir}/h.csv --channel /estimate",
            0,
            "channels still recording at the cut",
        ),
        case(
            "export",
            "export {dir}/cut10.mcap -o {dir}/c.csv",
            0,
            "summary/footer",
        ),
        case(
            "export",
            "export {dir}/good.mcap -o {dir}/ok.csv --bogus",
            2,
            "unexpected argument",
        ),
    ]);
    for (file, msg) in NOT_RECORDINGS {
        t.push(case(
            "export",
            &format!("export {file} -o {{dir}}/z.csv"),
            2,
            msg,
        ));
    }

    // info
    t.extend([
        case("info", "info {dir}/good.mcap", 0, "state:      complete"),
        case(
            "info",
            "info {dir}/half.mcap",
            0,
            "DAMAGED: truncated at byte",
        ),
        case("info", "info {dir}/half.mcap", 0, "messages after"),
        case("info", "info {dir}/cut10.mcap", 0, "DAMAGED: data complete"),
        case(
            "info",
            "info {dir}/magic.mcap",
            2,
            "no message could be read",
        ),
        case(
            "info",
            "info {dir}/good.mcap {dir}/half.mcap",
            2,
            "unexpected argument",
        ),
        case(
            "info",
            "info {dir}/good.mcap --json",
            2,
            "unexpected argument",
        ),
    ]);
    for (file, msg) in NOT_RECORDINGS {
        t.push(case("info", &format!("info {file}"), 2, msg));
    }

    // recover
    t.extend([
        case("recover", "recover {dir}/half.mcap", 2, "--output"),
        case(
            "recover",
            "recover {dir}/half.mcap -o {dir}/half.mcap",
            2,
            "must not be the input",
        ),
        case(
            "recover",
            "recover {dir}/half.mcap -o {dir}/adir/../half.mcap",
            2,
            "must not be the input",
        ),
        case(
            "recover",
            "recover {dir}/half.mcap -o {dir}/nodir/f.mcap",
            2,
            "No such file",
        ),
        case(
            "recover",
            "recover {dir}/magic.mcap -o {dir}/m2.mcap",
            2,
            "nothing to recover",
        ),
        case(
            "recover",
            "recover {dir}/half.mcap -o {dir}/fixed.mcap",
            0,
            "truncated at byte",
        ),
        case(
            "recover",
            "recover {dir}/cut10.mcap -o {dir}/fixed10.mcap",
            0,
            "recovered",
        ),
        case(
            "recover",
            "recover {dir}/good.mcap -o {dir}/copy.mcap",
            0,
            "complete file",
        ),
    ]);
    for (file, msg) in NOT_RECORDINGS {
        t.push(case(
            "recover",
            &format!("recover {file} -o {{dir}}/r.mcap"),
            2,
            msg,
        ));
    }

    // replay
    t.extend([
        case("replay", "replay {dir}/land.mcap", 2, "required"),
        case(
            "replay",
            "replay {dir}/land.mcap --against sim --controller",
            2,
            "cannot be used",
        ),
        case(
            "replay",
            "replay {dir}/land.mcap --against moon",
            2,
            "invalid value",
        ),
        case(
            "replay",
            "replay {dir}/land.mcap --controller --scenario flat",
            2,
            "--against",
        ),
        case(
            "replay",
            "replay {dir}/land.mcap --controller -o {dir}/r.mcap",
            2,
            "--against",
        ),
        case(
            "replay",
            "replay {dir}/land.mcap --against sim --scenario moon",
            2,
            "moon",
        ),
        case(
            "replay",
            "replay {dir}/land.mcap --against sim --scenario {dir}/missing.toml",
            2,
            "missing.toml",
        ),
        case(
            "replay",
            "replay {dir}/magic.mcap --controller",
            2,
            "no /goals messages",
        ),
        case(
            "replay",
            "replay {dir}/good.mcap --controller",
            2,
            "config metadata",
        ),
        case(
            "replay",
            "replay {dir}/land_half.mcap --controller",
            0,
            "truncated at byte",
        ),
        case(
            "replay",
            "replay {dir}/land.mcap --controller",
            0,
            "0 with different goals",
        ),
    ]);
    for (file, msg) in NOT_RECORDINGS {
        t.push(case(
            "replay",
            &format!("replay {file} --controller"),
            2,
            msg,
        ));
    }

    // land: every refusal comes before the landing starts.
    t.extend([
        case("land", "land --scenario moon", 2, "moon"),
        case(
            "land",
            "land --scenario {dir}/missing.toml",
            2,
            "missing.toml",
        ),
        case(
            "land",
            "land --scenario {dir}/scen_bad.toml",
            2,
            "scen_bad.toml",
        ),
        case("land", "land --scenario {dir}/adir", 2, "adir"),
        case("land", "land --controller foo", 2, "invalid value"),
        case("land", "land --rate 0", 2, "1..=1000"),
        case("land", "land --rate 5000", 2, "1..=1000"),
        case("land", "land --rate -1", 2, "unexpected argument"),
        case("land", "land --rate abc", 2, "invalid value"),
        case("land", "land --rate 99999999999", 2, "invalid value"),
        case("land", "land --seed -1", 2, "a seed is a whole number"),
        case("land", "land --seed 1.5", 2, "a seed is a whole number"),
        case(
            "land",
            "land --seed 99999999999999999999999",
            2,
            "a seed is a whole number",
        ),
        case(
            "land",
            "land --config {dir}/missing.toml",
            2,
            "missing.toml",
        ),
        case("land", "land --config {dir}/bad.toml", 2, "bad.toml"),
        case("land", "land --config {dir}/adir", 2, "adir"),
        case("land", "land --faults junk", 2, "--faults"),
        case("land", "land --faults drop=2", 2, "--faults"),
        case("land", "land --plot {dir}/x.jpg", 2, ".png or .svg"),
        case("land", "land --plot {dir}/nodir/x.png", 2, "does not exist"),
        // A note is stored in the recording: without --record it would be dropped.
        case("land", "land --note hello", 2, "--record <FILE.mcap>"),
        case(
            "land",
            "land --note hello --plot {dir}/n.png",
            2,
            "--record <FILE.mcap>",
        ),
        // How long the landing runs on after the lock, and what the legs hold there.
        case("land", "land --after-lock 61", 2, "outside 0..=60 seconds"),
        case("land", "land --after-lock nan", 2, "outside 0..=60 seconds"),
        case("land", "land --after-lock -1", 2, "unexpected argument"),
        case(
            "land",
            "land --lock maybe",
            2,
            "possible values: present, goals",
        ),
    ]);

    // run: configuration and usage before any port is opened; then the ports.
    t.extend([
        case("run", "run --config {dir}/missing.toml", 2, "missing.toml"),
        case("run", "run --config {dir}/bad.toml", 2, "bad.toml"),
        case("run", "run --config {dir}/adir", 2, "adir"),
        case("run", "run --rate 0", 2, "1..=1000"),
        case("run", "run --rate 2000", 2, "1..=1000"),
        case("run", "run --rate x", 2, "invalid value"),
        case(
            "run",
            "run --telemetry /dev/null --single-link /dev/null",
            2,
            "cannot be used",
        ),
        case("run", "run --bogus", 2, "unexpected argument"),
        case("run", "run --note hello", 2, "--record <FILE.mcap>"),
        case(
            "run",
            "run --bus {dir}/no-bus --telemetry {dir}/no-telemetry",
            3,
            "no-",
        ),
    ]);

    // sim: every number bounded, before any pty is made.
    t.extend([
        case(
            "sim",
            "sim --realtime --time-scale 1e8 --duration 2",
            2,
            "0.01..=100",
        ),
        case("sim", "sim --time-scale 0", 2, "0.01..=100"),
        case("sim", "sim --time-scale -1", 2, "0.01..=100"),
        case("sim", "sim --time-scale NaN", 2, "0.01..=100"),
        case("sim", "sim --time-scale inf", 2, "0.01..=100"),
        case("sim", "sim --time-scale fast", 2, "is not a number"),
        case("sim", "sim --duration -1", 2, "0..=86400"),
        case("sim", "sim --duration NaN", 2, "0..=86400"),
        case("sim", "sim --duration 1e9", 2, "0..=86400"),
        case("sim", "sim --duration soon", 2, "not a number of seconds"),
        case("sim", "sim --seed -1", 2, "a seed is a whole number"),
        case("sim", "sim --seed abc", 2, "a seed is a whole number"),
        case("sim", "sim --baud 0", 2, "baud"),
        case(
            "sim",
            "sim --baud 3",
            2,
            "not in the AX-18A's Baud Rate table",
        ),
        case("sim", "sim --baud abc", 2, "not a baud rate"),
        case(
            "sim",
            "sim --bus-timing --usb-latency-ms 0",
            2,
            "not in 1..=255",
        ),
        case(
            "sim",
            "sim --bus-timing --usb-latency-ms 256",
            2,
            "not in 1..=255",
        ),
        case(
            "sim",
            "sim --bus-timing --usb-latency-ms soon",
            2,
            "invalid digit",
        ),
        case("sim", "sim --usb-latency-ms 16", 2, "--bus-timing"),
        case("sim", "sim --scenario moon", 2, "moon"),
        case(
            "sim",
            "sim --scenario {dir}/missing.toml",
            2,
            "missing.toml",
        ),
        case(
            "sim",
            "sim --scenario {dir}/scen_bad.toml",
            2,
            "scen_bad.toml",
        ),
        case("sim", "sim --faults junk", 2, "--faults"),
        case("sim", "sim --lockstep --realtime", 2, "cannot be used"),
        case(
            "sim",
            "sim --arrangement split --single-link {dir}/l",
            2,
            "single arrangement",
        ),
        case("sim", "sim --arrangement ring", 2, "invalid value"),
        case(
            "sim",
            "sim --single-link {dir}/l --bus-link {dir}/b",
            2,
            "cannot be used",
        ),
    ]);

    // sweep: a bad --vary is named as the user wrote it, not by a line of the scenario TOML the
    // sweep writes internally for each grid point.
    t.extend([
        Case::line(
            "sweep",
            "sweep --scenario flat --out {dir}/sw1 --vary terrain.nosuch=1",
            2,
            "--vary terrain.nosuch=1: unknown field `nosuch`",
        )
        .lacking("flat.toml with"),
        Case::line(
            "sweep",
            "sweep --scenario flat --out {dir}/sw2 --vary initial.height=0.5,1000",
            2,
            "--vary initial.height=0.5,1000: field `initial.height`: 1000 is outside 0..=10",
        )
        .lacking("flat.toml with"),
        Case::line(
            "sweep",
            "sweep --scenario flat --out {dir}/sw3 --vary nosec.x=1",
            2,
            "--vary nosec.x=1: unknown field `nosec`",
        )
        .lacking("flat.toml with"),
        case(
            "sweep",
            "sweep --scenario flat --out {dir}/sw4 --vary terrain.angle_deg=abc",
            2,
            "`abc` is not a number",
        ),
        case("sweep", "sweep --scenario flat", 2, "--out DIR is required"),
        case(
            "sweep",
            "sweep --scenario moon --out {dir}/sw5",
            2,
            "(flat, slope20, steps12)",
        ),
        case(
            "sweep",
            "sweep --scenario flat --out {dir}/sw6 --jobs 0",
            2,
            "--jobs 0",
        ),
        case(
            "sweep",
            "sweep --scenario flat --out {dir}/sw7 --integrator euler",
            2,
            "possible values: rk4, leapfrog",
        ),
        case(
            "land",
            "land --scenario flat --wire memory --integrator rk5",
            2,
            "possible values: rk4, leapfrog",
        ),
        case(
            "land",
            "land --scenario config/scenarios/planar_step11.toml --wire memory --integrator leapfrog",
            2,
            "the planar model integrates with RK4 only",
        ),
        case(
            "land",
            "land --scenario {dir}/servos_missing.toml --wire memory",
            2,
            "max_torque_nm`: required with joint_controller = \"pid\"",
        ),
        case(
            "land",
            "land --scenario {dir}/servos_ax_gain.toml --wire memory",
            2,
            "kp`: only with joint_controller = \"pid\"",
        ),
        case(
            "land",
            "land --scenario {dir}/servos_huge.toml --wire memory",
            2,
            "1000000 is outside 0..=1000",
        ),
    ]);
    t
}

#[test]
fn every_bad_input_gets_its_exit_code_and_a_clear_message() {
    let dir = support::scratch("bad-input");
    write_fixtures(&dir.join(""));
    let dir_s = dir
        .join("")
        .to_str()
        .unwrap()
        .trim_end_matches('/')
        .to_owned();
    let cases = table();
    assert!(cases.len() >= 100, "{} cases", cases.len());
    bad_input_support::run_table("bad_input", &cases, &|a| a.replace("{dir}", &dir_s));
}
