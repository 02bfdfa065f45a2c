//! Signals end the long-running commands promptly: `sim` on SIGTERM at its largest time scale,
//! and `monitor` on a SIGINT that arrives while it waits on the bus (it used to make a new
//! Ctrl-C listener each refresh, so a signal during the reads was lost).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // tests may unwrap

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

/// The built binary, or `LG_BAD_INPUT_BIN` (as for the bad-input tables): these tests can then
/// be pointed at an older build to show what they catch.
fn bin() -> String {
    std::env::var("LG_BAD_INPUT_BIN")
        .ok()
        .filter(|b| !b.is_empty())
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_landing-gear").to_owned())
}

/// Kills the child on drop, so a failing test leaves no process behind.
struct Reaper(Child);

impl Drop for Reaper {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn signal(child: &Child, name: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill -{name} failed");
}

/// Waits up to `limit` for the child to exit; its exit code, or `None` on a hang.
fn exit_within(child: &mut Child, limit: Duration) -> Option<i32> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status.code().unwrap_or(-1));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// Reads stdout lines until `ready`; returns the `key: value` lines seen.
fn until_ready(out: &mut BufReader<ChildStdout>) -> Vec<String> {
    let mut lines = Vec::new();
    loop {
        let mut line = String::new();
        assert!(
            out.read_line(&mut line).unwrap() > 0,
            "sim ended before ready: {lines:?}"
        );
        if line.trim() == "ready" {
            return lines;
        }
        lines.push(line.trim().to_owned());
    }
}

fn spawn_sim(args: &[&str]) -> (Reaper, BufReader<ChildStdout>, Vec<String>) {
    let mut child = Command::new(bin())
        .arg("sim")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let facts = until_ready(&mut out);
    (Reaper(child), out, facts)
}

#[test]
fn sigterm_ends_sim_at_the_largest_time_scale_within_a_second() {
    let (mut sim, mut out, _) =
        spawn_sim(&["--realtime", "--time-scale", "100", "--duration", "0"]);
    std::thread::sleep(Duration::from_millis(500));
    signal(&sim.0, "TERM");
    let code = exit_within(&mut sim.0, Duration::from_secs(1));
    assert_eq!(code, Some(0), "sim did not end within 1 s of SIGTERM");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut out, &mut rest).unwrap();
    assert!(rest.contains("end: interrupted"), "{rest}");
}

#[test]
fn a_time_scale_the_plant_cannot_follow_is_refused() {
    // Under a time limit: a build that accepts 1e8 spins and ignores SIGTERM, and the test
    // must fail, not wait for it.
    let mut sim = Reaper(
        Command::new(bin())
            .args([
                "sim",
                "--realtime",
                "--time-scale",
                "1e8",
                "--duration",
                "2",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let code = exit_within(&mut sim.0, Duration::from_secs(10));
    assert_eq!(
        code,
        Some(2),
        "sim --time-scale 1e8: not refused within 10 s"
    );
    let mut err = String::new();
    std::io::Read::read_to_string(&mut sim.0.stderr.take().unwrap(), &mut err).unwrap();
    assert!(
        err.contains("--time-scale") && err.contains("0.01..=100"),
        "{err}"
    );
}

#[test]
fn monitor_keeps_a_sigint_that_arrives_during_bus_reads() {
    // Every byte to the servos is dropped, so each refresh is eight read timeouts: a signal
    // almost surely arrives while monitor waits on the bus, not between refreshes.
    let link = std::env::temp_dir().join(format!("lg-signals-bus-{}", std::process::id()));
    let link_s = link.to_str().unwrap();
    let (_sim, _out, _) = spawn_sim(&[
        "--realtime",
        "--duration",
        "0",
        "--faults",
        "drop=1",
        "--bus-link",
        link_s,
    ]);
    for round in 0..3 {
        let mut monitor = Reaper(
            Command::new(bin())
                .args(["monitor", "--port", link_s, "--plain", "--interval-ms", "1"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        );
        std::thread::sleep(Duration::from_millis(700 + 150 * round));
        signal(&monitor.0, "INT");
        let code = exit_within(&mut monitor.0, Duration::from_secs(3));
        assert!(
            code.is_some(),
            "round {round}: monitor still running 3 s after SIGINT"
        );
    }
}
