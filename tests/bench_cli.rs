//! The bench CLI (`scan`, `read`, `write`, `torque`, `monitor`, `eeprom`, `latency`) against
//! the simulated prototype on a real pty, in real time with bus timing on, clean and with
//! injected byte corruption.
//!
//! Commands are parsed from argument lists by clap exactly as the binary parses them, and run
//! through `run_bench`; what they print is checked against independent truth: the simulator's
//! own servo memory (read behind the bus), thesis eq. 4.7 for degrees, thesis Table 4-3 for
//! the angle limits.

#![cfg(target_os = "linux")]
#![allow(clippy::unwrap_used, clippy::panic)]

use std::sync::Arc;
use std::time::Duration;

use clap::Parser;
use landing_gear::bench::{run_bench, BenchCommand, BenchError};
use landing_gear::bus::{BusError, DxlMaster, MasterConfig};
use landing_gear::health::LinkHealth;
use landing_gear::transport::open_serial;
use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::faults::FaultConfig;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_pty, PtyLinks, ServeConfig, SimHandle};
use landing_gear_protocol::ax18::{reg, Register};
use landing_gear_protocol::dxl::ErrorBits;
use landing_gear_protocol::link::{Arrangement, Pacing};

type Sim = SimHandle<VirtualBoard>;

#[derive(Debug, Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: BenchCommand,
}

/// The prototype on a pty: real-time clock, replies delayed by their wire time and the servos'
/// return delay, `faults` on every byte (a `--faults` spec), a fixed fault seed.
fn sim(faults: &str) -> Sim {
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

fn bus_path(sim: &Sim) -> String {
    sim.ports()
        .bus
        .as_ref()
        .unwrap()
        .open_path()
        .display()
        .to_string()
}

/// Parses `landing-gear <args>` (with `{port}` replaced) and runs it; returns the outcome and
/// the report.
async fn bench(port: &str, args: &[&str]) -> (Result<(), BenchError>, String) {
    let argv: Vec<String> = std::iter::once("landing-gear".to_owned())
        .chain(args.iter().map(|a| a.replace("{port}", port)))
        .collect();
    let cmd = Cli::try_parse_from(&argv)
        .unwrap_or_else(|e| panic!("{argv:?}: {e}"))
        .cmd;
    let mut out = Vec::new();
    let r = run_bench(cmd, &mut out).await;
    (r, String::from_utf8(out).unwrap())
}

/// Like [`bench`], failing the test on an error.
async fn bench_ok(port: &str, args: &[&str]) -> String {
    let (r, text) = bench(port, args).await;
    if let Err(e) = r {
        panic!("{args:?} failed: {e}\n{text}");
    }
    text
}

/// A register of servo `id` as the simulator holds it (behind the bus).
fn truth(sim: &Sim, id: u8, r: &Register) -> u16 {
    sim.with_board(|b| b.servos().by_id(id).unwrap().memory().get(r))
}

/// `servo 1: present_position = 819 (+89.9 deg) ...` -> (819, 89.9).
fn raw_and_deg(text: &str, name: &str) -> (u16, f64) {
    let key = format!("{name} = ");
    let rest = &text[text.find(&key).unwrap_or_else(|| panic!("{key} in {text}")) + key.len()..];
    let (raw, rest) = rest.split_once(" (").unwrap();
    let deg = rest.split_once(" deg)").unwrap().0;
    (raw.parse().unwrap(), deg.parse().unwrap())
}

/// Checks a printed angle (one decimal) against eq. 4.7: `(ticks - 512) * 150 / 512` degrees.
fn assert_eq_4_7(ticks: u16, printed_deg: f64) {
    let exact = (f64::from(ticks) - 512.0) * 150.0 / 512.0;
    assert!(
        (printed_deg - exact).abs() <= 0.05 + 1e-9,
        "{ticks} ticks printed as {printed_deg} deg, eq. 4.7 gives {exact}"
    );
}

/// `raw` lies within the simulator's readings before and after it (2 ticks of slack for the
/// encoder's quantisation while the joint moves).
fn assert_between(raw: u16, before: u16, after: u16) {
    let (lo, hi) = (before.min(after), before.max(after));
    assert!(
        (lo.saturating_sub(2)..=hi + 2).contains(&raw),
        "read {raw}, simulator went {before} -> {after}"
    );
}

/// Sum of `N checksum failures` over every `link:` line of a report.
fn checksum_failures(text: &str) -> u64 {
    text.lines()
        .filter(|l| l.starts_with("link: "))
        .filter_map(|l| {
            let before = l.split(" checksum failures").next()?;
            before.rsplit(", ").next()?.trim().parse::<u64>().ok()
        })
        .sum()
}

#[tokio::test]
async fn scan_finds_the_eight_ax18a() {
    let sim = sim("");
    let port = bus_path(&sim);
    // The default scan: IDs 0..=253 at 1 Mbps.
    let text = bench_ok(&port, &["scan", "--port", "{port}"]).await;
    assert!(text.contains("scanning IDs 0-253 at 1000000 bps"), "{text}");
    for id in 1..=8u8 {
        let row = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(&id.to_string()))
            .unwrap_or_else(|| panic!("no row for servo {id}:\n{text}"));
        let cols: Vec<&str> = row.split_whitespace().collect();
        // ID, model name, model number 18 (AX-18A e-manual), firmware, baud.
        assert_eq!(cols[1], "AX-18A", "{row}");
        assert_eq!(cols[2], "18", "{row}");
        assert_eq!(
            cols[3],
            truth(&sim, id, &reg::FIRMWARE_VERSION).to_string(),
            "{row}"
        );
        assert_eq!(cols[4], "1000000", "{row}");
    }
    assert!(
        text.contains("found 8 servos (IDs 1, 2, 3, 4, 5, 6, 7, 8)"),
        "{text}"
    );
}

#[tokio::test]
async fn read_shows_raw_ticks_and_degrees() {
    let sim = sim("");
    let port = bus_path(&sim);
    let before = truth(&sim, 1, &reg::PRESENT_POSITION);
    let text = bench_ok(
        &port,
        &["read", "--port", "{port}", "1", "present_position"],
    )
    .await;
    let after = truth(&sim, 1, &reg::PRESENT_POSITION);
    assert!(text.starts_with("servo 1: present_position = "), "{text}");
    let (raw, deg) = raw_and_deg(&text, "present_position");
    assert_eq_4_7(raw, deg);
    // The free legs swing as the gear hangs on the rope: the reading lies between the
    // simulator's encoder before and after it.
    assert_between(raw, before, after);

    // By address, and a register that is neither a name nor an address.
    let text = bench_ok(&port, &["read", "--port", "{port}", "3", "36"]).await;
    assert!(text.starts_with("servo 3: present_position = "), "{text}");
    let (r, _) = bench(&port, &["read", "--port", "{port}", "1", "position"]).await;
    let e = r.unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("did you mean"), "{e}");
}

#[tokio::test]
async fn goal_outside_the_angle_limits_is_refused_before_sending() {
    let sim = sim("");
    let port = bus_path(&sim);
    let goal_before = truth(&sim, 1, &reg::GOAL_POSITION);
    // A refused instruction lights the emulated servo's LED for 2 s when its Alarm LED mask
    // has the bit: arm it for the angle-limit bit, so a write that reached the servo shows.
    let mask = reg::ALARM_LED.initial.unwrap() | u16::from(ErrorBits::ANGLE_LIMIT);
    sim.with_board(|b| {
        b.servos_mut()
            .by_id_mut(1)
            .unwrap()
            .memory_mut()
            .set(&reg::ALARM_LED, mask)
    });
    let led = |sim: &Sim| sim.with_board(|b| b.servos().by_id(1).unwrap().led_on());
    assert!(!led(&sim));

    // Servo 1 is the LF hip, 611..963 (thesis Table 4-3); 600 is a valid tick count, but not
    // for this servo.
    let (r, _) = bench(
        &port,
        &["write", "--port", "{port}", "1", "goal_position", "600"],
    )
    .await;
    let e = r.unwrap_err();
    match &e {
        BenchError::OutOfRange { min, max, .. } => assert_eq!((*min, *max), (611, 963)),
        other => panic!("expected OutOfRange, got {other:?}"),
    }
    assert_eq!(e.exit_code(), 2);
    let msg = e.to_string();
    assert!(
        msg.contains("611..=963")
            && msg.contains("angle limits")
            && msg.contains("nothing was sent"),
        "{msg}"
    );
    assert_eq!(truth(&sim, 1, &reg::GOAL_POSITION), goal_before);
    assert!(!led(&sim), "the servo never saw the write");

    // Control: the same write sent directly does reach the servo, which refuses it.
    let link = open_serial(&port, 1_000_000, false).unwrap();
    let cfg = MasterConfig {
        timeout_padding: Duration::from_millis(50),
        ..MasterConfig::default()
    };
    let mut master = DxlMaster::new(link.stream, cfg, Arc::new(LinkHealth::new()));
    let refused = master.write_u16(1, reg::GOAL_POSITION.address, 600).await;
    assert!(
        matches!(refused, Err(BusError::Rejected { id: 1, .. })),
        "{refused:?}"
    );
    assert!(led(&sim), "a refused write lights the LED");

    // Table range and access are checked before the port is even opened: no such device is
    // ever reached.
    let nowhere = "/dev/ttyUSB-landing-gear-bench-missing";
    let (r, _) = bench(
        nowhere,
        &["write", "--port", "{port}", "1", "goal_position", "1024"],
    )
    .await;
    let e = r.unwrap_err();
    assert!(
        e.to_string().contains("0..=1023") && e.to_string().contains("control table"),
        "{e}"
    );
    let (r, _) = bench(
        nowhere,
        &["write", "--port", "{port}", "1", "present_position", "5"],
    )
    .await;
    assert!(
        matches!(
            r,
            Err(BenchError::ReadOnly {
                register: "present_position"
            })
        ),
        "{r:?}"
    );
}

#[tokio::test]
async fn a_written_goal_reads_back() {
    let sim = sim("");
    let port = bus_path(&sim);
    let text = bench_ok(
        &port,
        &["write", "--port", "{port}", "1", "goal_position", "700"],
    )
    .await;
    // (700 - 512) * 150 / 512 = 55.08 deg.
    assert!(
        text.contains("servo 1: goal_position = 700 (+55.1 deg) (was "),
        "{text}"
    );
    assert_eq!(truth(&sim, 1, &reg::GOAL_POSITION), 700);
    let text = bench_ok(&port, &["read", "--port", "{port}", "1", "goal_position"]).await;
    assert_eq!(raw_and_deg(&text, "goal_position"), (700, 55.1), "{text}");

    // Degrees as typed by a person: +90 deg is tick 819 (eq. 4.7), inside 611..963.
    bench_ok(
        &port,
        &["write", "--port", "{port}", "1", "goal_position", "90deg"],
    )
    .await;
    assert_eq!(truth(&sim, 1, &reg::GOAL_POSITION), 819);
}

#[tokio::test]
async fn torque_switches_show_in_torque_enable() {
    let sim = sim("");
    let port = bus_path(&sim);
    let text = bench_ok(&port, &["torque", "--port", "{port}", "on"]).await;
    for id in 1..=8u8 {
        assert!(
            text.contains(&format!("servo {id}: torque_enable = 1 (on)")),
            "{text}"
        );
        assert_eq!(truth(&sim, id, &reg::TORQUE_ENABLE), 1, "servo {id}");
    }
    let text = bench_ok(&port, &["read", "--port", "{port}", "4", "torque_enable"]).await;
    assert!(text.contains("servo 4: torque_enable = 1 (on)"), "{text}");

    bench_ok(&port, &["torque", "--port", "{port}", "off", "1,3,5"]).await;
    for id in 1..=8u8 {
        let expect = if [1, 3, 5].contains(&id) { 0 } else { 1 };
        assert_eq!(truth(&sim, id, &reg::TORQUE_ENABLE), expect, "servo {id}");
    }
}

#[tokio::test]
async fn monitor_prints_a_row_per_servo_per_refresh() {
    let sim = sim("");
    let port = bus_path(&sim);
    let text = bench_ok(
        &port,
        &[
            "monitor",
            "--port",
            "{port}",
            "--count",
            "2",
            "--interval-ms",
            "20",
            "--plain",
        ],
    )
    .await;
    assert!(!text.contains('\x1b'), "plain output has no ANSI codes");
    assert_eq!(text.matches("refresh ").count(), 2, "{text}");
    for table in text.split("\n\n").filter(|t| !t.trim().is_empty()) {
        let rows: Vec<&str> = table
            .lines()
            .filter(|l| {
                l.split_whitespace()
                    .next()
                    .and_then(|w| w.parse::<u8>().ok())
                    .is_some()
            })
            .collect();
        assert_eq!(rows.len(), 8, "{table}");
        for (row, id) in rows.iter().zip(1..=8u8) {
            assert!(row.trim_start().starts_with(&id.to_string()), "{row}");
            for unit in [" deg)", " rpm", " %", " V", " C"] {
                assert!(row.contains(unit), "{unit:?} in {row}");
            }
        }
    }
}

#[tokio::test]
async fn eeprom_matches_the_prototype_config() {
    let sim = sim("");
    let port = bus_path(&sim);
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/config/prototype.toml");
    let text = bench_ok(
        &port,
        &["eeprom", "--port", "{port}", "--config", config, "--diff"],
    )
    .await;
    let limit_rows: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("cw_angle_limit"))
        .collect();
    assert_eq!(limit_rows.len(), 16, "cw and ccw for 8 servos:\n{text}");
    assert!(limit_rows.iter().all(|l| !l.contains("differs")), "{text}");
    assert!(text.contains("no mismatches"), "{text}");

    // Knock one limit off: the diff names it, --write without --yes refuses, --yes fixes it.
    sim.with_board(|b| {
        b.servos_mut()
            .by_id_mut(5)
            .unwrap()
            .memory_mut()
            .set(&reg::CW_ANGLE_LIMIT, 600)
    });
    let (r, text) = bench(&port, &["eeprom", "--port", "{port}", "--config", config]).await;
    assert_eq!(
        r.unwrap_err().exit_code(),
        1,
        "a difference fails the check"
    );
    let row = text
        .lines()
        .find(|l| l.contains("differs"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        row.trim_start().starts_with('5') && row.contains("cw_angle_limit"),
        "{row}"
    );
    assert!(text.contains("1 mismatch on 1 servo"), "{text}");

    let (r, _) = bench(
        &port,
        &["eeprom", "--port", "{port}", "--config", config, "--write"],
    )
    .await;
    let e = r.unwrap_err();
    assert!(
        matches!(e, BenchError::Refused(_)) && e.to_string().contains("--yes"),
        "{e}"
    );
    assert_eq!(truth(&sim, 5, &reg::CW_ANGLE_LIMIT), 600, "nothing written");

    let text = bench_ok(
        &port,
        &[
            "eeprom", "--port", "{port}", "--config", config, "--write", "--yes",
        ],
    )
    .await;
    assert!(text.contains("servo 5: cw_angle_limit = 611"), "{text}");
    assert_eq!(truth(&sim, 5, &reg::CW_ANGLE_LIMIT), 611);
}

#[tokio::test]
async fn latency_says_a_pty_is_not_ftdi() {
    let sim = sim("");
    let port = bus_path(&sim);
    let text = bench_ok(&port, &["latency", "--port", "{port}"]).await;
    assert!(text.contains("is not an FTDI adapter"), "{text}");
    assert!(text.contains("pseudo-terminal"), "{text}");
    let text = bench_ok(&port, &["latency", "--port", "{port}", "--fix"]).await;
    assert!(text.contains("nothing to fix"), "{text}");
}

#[tokio::test]
async fn ports_lists_or_says_none() {
    // Whatever this machine has; the simulator's ptys are never among them.
    let text = bench_ok("", &["ports"]).await;
    assert!(!text.is_empty());
    assert!(!text.contains("/dev/pts/"), "{text}");
}

#[tokio::test]
async fn a_silent_servo_is_named() {
    let sim = sim("silent=5");
    let port = bus_path(&sim);
    let (r, _) = bench(
        &port,
        &["read", "--port", "{port}", "5", "present_position"],
    )
    .await;
    let e = r.unwrap_err();
    assert!(
        matches!(
            e,
            BenchError::Timeout {
                id: 5,
                attempts: 4,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("servo 5 did not answer (timeout after 4 attempts of "),
        "{e}"
    );
    assert_eq!(e.exit_code(), 1);
    // The others carry on; the error names the silent one.
    let (r, text) = bench(&port, &["torque", "--port", "{port}", "on"]).await;
    assert!(text.contains("servo 5 did not answer"), "{text}");
    assert!(matches!(r, Err(BenchError::Timeout { id: 5, .. })), "{r:?}");
    assert_eq!(truth(&sim, 4, &reg::TORQUE_ENABLE), 1);
    // --ids names the servos expected: the silent one fails the scan (exit 1).
    let (r, text) = bench(&port, &["scan", "--port", "{port}", "--ids", "1-8"]).await;
    let e = r.unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(
        e.to_string().contains("expected servo 5 did not answer"),
        "{e}"
    );
    assert!(
        text.contains("found 7 servos (IDs 1, 2, 3, 4, 6, 7, 8)"),
        "{text}"
    );
}

#[tokio::test]
async fn scan_and_read_survive_byte_corruption() {
    // 2 % of the bytes altered in both directions: one PING + reply in five is hit.
    let sim = sim("corrupt=0.02");
    let port = bus_path(&sim);
    let mut reports = String::new();

    let text = bench_ok(&port, &["scan", "--port", "{port}", "--ids", "1-8"]).await;
    assert!(
        text.contains("found 8 servos (IDs 1, 2, 3, 4, 5, 6, 7, 8)"),
        "{text}"
    );
    reports.push_str(&text);
    for id in 1..=8u8 {
        let before = truth(&sim, id, &reg::PRESENT_POSITION);
        let text = bench_ok(
            &port,
            &[
                "read",
                "--port",
                "{port}",
                &id.to_string(),
                "present_position",
            ],
        )
        .await;
        let after = truth(&sim, id, &reg::PRESENT_POSITION);
        let (raw, deg) = raw_and_deg(&text, "present_position");
        assert_eq_4_7(raw, deg);
        assert_between(raw, before, after);
        reports.push_str(&text);
    }
    let text = bench_ok(
        &port,
        &[
            "monitor",
            "--port",
            "{port}",
            "--count",
            "5",
            "--interval-ms",
            "10",
            "--plain",
        ],
    )
    .await;
    reports.push_str(&text);

    // The simulator corrupted bytes, and the master saw (and counted) bad checksums.
    assert!(sim.counters().bus.corrupted > 0);
    assert!(checksum_failures(&reports) > 0, "{reports}");
}

/// The real binary, once `main.rs` flattens `BenchCommand` into the top-level CLI.
#[test]
fn the_binary_scans_the_simulator() {
    let sim = sim("");
    let port = bus_path(&sim);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["scan", "--port", &port, "--ids", "1-8"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("found 8 servos"), "{text}");
    // Expected IDs 9 and 10 are not there: the answer is no.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["scan", "--port", &port, "--ids", "1-10"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected servos 9-10 did not answer"));
    // A usage error exits 2, a silent servo 1.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["write", "--port", &port, "1", "goal_position", "5000"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["ping", "--port", &port, "42"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("servo 42 did not answer"));
}

#[tokio::test]
async fn an_echoing_adapter_is_named_not_taken_for_servos() {
    // The adapter sends our own bytes back before each reply (half duplex, no suppression).
    let sim = sim("echo");
    let port = bus_path(&sim);
    let (r, text) = bench(&port, &["scan", "--port", "{port}", "--ids", "0-20"]).await;
    let e = r.unwrap_err();
    assert!(matches!(e, BenchError::Bus(BusError::Echo { .. })), "{e:?}");
    assert_eq!(e.exit_code(), 3);
    let msg = e.to_string();
    assert!(
        msg.contains("echoes") && msg.contains("--echo-cancel"),
        "{msg}"
    );
    assert!(!text.contains("found"), "{text}");
    // ID 200 does not exist: its PING's echo is no answer.
    let (r, _) = bench(&port, &["ping", "--port", "{port}", "200"]).await;
    assert!(r.unwrap_err().to_string().contains("--echo-cancel"));
    // A READ's echo decodes as the angle-limit bit: it must be named as the echo instead.
    let (r, _) = bench(&port, &["read", "--port", "{port}", "1", "cw_angle_limit"]).await;
    let msg = r.unwrap_err().to_string();
    assert!(
        msg.contains("echoes") && !msg.contains("angle limit"),
        "{msg}"
    );

    // With echo cancelling the same bus works.
    let text = bench_ok(
        &port,
        &["scan", "--port", "{port}", "--ids", "1-8", "--echo-cancel"],
    )
    .await;
    assert!(
        text.contains("found 8 servos (IDs 1, 2, 3, 4, 5, 6, 7, 8)"),
        "{text}"
    );
    let (r, t) = bench(&port, &["ping", "--port", "{port}", "--echo-cancel", "200"]).await;
    assert!(
        matches!(r, Err(BenchError::Timeout { id: 200, .. })),
        "{r:?} {t}"
    );
    let text = bench_ok(
        &port,
        &[
            "read",
            "--port",
            "{port}",
            "--echo-cancel",
            "1",
            "cw_angle_limit",
        ],
    )
    .await;
    assert!(text.contains("cw_angle_limit = 611"), "{text}");
}

#[tokio::test]
async fn scan_misses_no_servo_on_a_bus_dropping_5_percent_of_bytes() {
    // 5 % of bytes lost each way: about 46 % of PING exchanges (12 bytes) fail, which four
    // attempts per ID (the old noise-triggered passes) miss one servo in 20 times.
    let sim = sim("drop=0.05");
    let port = bus_path(&sim);
    for run in 0..6 {
        let (r, text) = bench(&port, &["scan", "--port", "{port}", "--ids", "1-8"]).await;
        assert!(r.is_ok(), "run {run}: {r:?}\n{text}");
        assert!(
            text.contains("found 8 servos (IDs 1, 2, 3, 4, 5, 6, 7, 8)"),
            "run {run}:\n{text}"
        );
    }
    assert!(sim.counters().bus.dropped > 0);
}

#[tokio::test]
async fn angle_limit_writes_refuse_inverted_limits() {
    let sim = sim("");
    let port = bus_path(&sim);
    // Servo 1 (LF hip) holds 611..963: CW 1000 would sit above CCW.
    for (register, value) in [("cw_angle_limit", "1000"), ("ccw_angle_limit", "600")] {
        let (r, _) = bench(&port, &["write", "--port", "{port}", "1", register, value]).await;
        let e = r.unwrap_err();
        assert_eq!(e.exit_code(), 2, "{e}");
        assert!(e.to_string().contains("would invert"), "{e}");
    }
    assert_eq!(truth(&sim, 1, &reg::CW_ANGLE_LIMIT), 611);
    assert_eq!(truth(&sim, 1, &reg::CCW_ANGLE_LIMIT), 963);
    // Tightening within the other limit is written.
    bench_ok(
        &port,
        &["write", "--port", "{port}", "1", "cw_angle_limit", "620"],
    )
    .await;
    assert_eq!(truth(&sim, 1, &reg::CW_ANGLE_LIMIT), 620);
}

#[tokio::test]
async fn with_a_config_goals_and_limits_stay_inside_its_joint_limits() {
    let sim = sim("");
    let port = bus_path(&sim);
    // The configuration narrows servo 1 (EEPROM 611..963) to 650..900.
    let source = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/prototype.toml"
    ))
    .unwrap()
    .replace(
        "cw_limit = [611, 51, 61, 512, 611, 51, 61, 512]",
        "cw_limit = [650, 51, 61, 512, 611, 51, 61, 512]",
    )
    .replace(
        "ccw_limit = [963, 512, 413, 973, 963, 512, 413, 973]",
        "ccw_limit = [900, 512, 413, 973, 963, 512, 413, 973]",
    );
    let dir = std::env::temp_dir().join(format!("lg-bench-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("narrow.toml");
    std::fs::write(&cfg, source).unwrap();
    let cfg = cfg.to_str().unwrap();
    let goal_before = truth(&sim, 1, &reg::GOAL_POSITION);
    for (register, value, bound) in [
        ("goal_position", "620", "650..=900"),
        ("goal_position", "950", "650..=900"),
        ("cw_angle_limit", "640", "650..=1023"),
        ("ccw_angle_limit", "950", "0..=900"),
    ] {
        let (r, _) = bench(
            &port,
            &[
                "write", "--port", "{port}", "--config", cfg, "1", register, value,
            ],
        )
        .await;
        let e = r.unwrap_err();
        assert_eq!(e.exit_code(), 2, "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains(bound) && msg.contains("joint limits for servo 1"),
            "{msg}"
        );
    }
    assert_eq!(truth(&sim, 1, &reg::GOAL_POSITION), goal_before);
    assert_eq!(truth(&sim, 1, &reg::CW_ANGLE_LIMIT), 611);
    assert_eq!(truth(&sim, 1, &reg::CCW_ANGLE_LIMIT), 963);
    // Inside the configuration's limits: written.
    bench_ok(
        &port,
        &[
            "write",
            "--port",
            "{port}",
            "--config",
            cfg,
            "1",
            "goal_position",
            "700",
        ],
    )
    .await;
    assert_eq!(truth(&sim, 1, &reg::GOAL_POSITION), 700);
    // An ID the configuration does not have is a usage error.
    let (r, _) = bench(
        &port,
        &[
            "write",
            "--port",
            "{port}",
            "--config",
            cfg,
            "9",
            "goal_position",
            "700",
        ],
    )
    .await;
    assert_eq!(r.unwrap_err().exit_code(), 2);
    let _ = std::fs::remove_dir_all(&dir);
}
