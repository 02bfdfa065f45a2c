//! `land --mavlink` seen by pymavlink as the flight controller (`tests/python/mavlink_autopilot.py`):
//! the gear's HEARTBEAT identity, landed_state IN_AIR -> LANDING at the first touchdown ->
//! ON_GROUND at the lock, each within one cycle of the times `land --json` prints, and the
//! gear-up command answered ACCEPTED and followed by a landing reset (IN_AIR) and a new lock.
//!
//! Needs `pip install pymavlink`. Without it the test is skipped with a message, except under
//! CI (`CI` set), where it fails.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};

const SCRIPT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/python/mavlink_autopilot.py"
);

// MAVLink common.xml values, as pymavlink reports them.
const IN_AIR: u64 = 2;
const LANDING: u64 = 4;
const ON_GROUND: u64 = 1;
const MAV_TYPE_ONBOARD_CONTROLLER: u64 = 18;
const MAV_AUTOPILOT_INVALID: u64 = 8;
const MAV_CMD_AIRFRAME_CONFIGURATION: u64 = 2520;
const MAV_SEVERITY_INFO: u64 = 6;

#[path = "external_tool/mod.rs"]
mod external_tool;

fn pymavlink_ready() -> bool {
    external_tool::python_modules(
        "mavlink_pymavlink",
        &["pymavlink.mavutil"],
        "python3 -m pip install pymavlink",
    )
}

/// Runs the autopilot and `land --json --mavlink` (plus `extra` flags); returns (what pymavlink
/// saw, the summary).
fn land_with_autopilot(extra: &[&str], reset: bool) -> (serde_json::Value, serde_json::Value) {
    let mut py = Command::new("python3");
    py.arg(SCRIPT).arg("0");
    if !reset {
        py.arg("--no-reset");
    }
    let mut py = py
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(py.stdout.take().unwrap()).lines();
    let ready = lines.next().unwrap().unwrap();
    let port: u16 = ready
        .strip_prefix("ready ")
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("autopilot said {ready:?}"));

    let addr = format!("udpout:127.0.0.1:{port}");
    let mut args = vec!["land", "--json", "--mavlink", &addr];
    args.extend_from_slice(extra);
    let land = Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(&args)
        .output()
        .unwrap();
    let summary: serde_json::Value = serde_json::from_slice(&land.stdout).unwrap_or_else(|e| {
        panic!(
            "land printed no JSON ({e}):\n{}\n{}",
            String::from_utf8_lossy(&land.stdout),
            String::from_utf8_lossy(&land.stderr)
        )
    });

    let status = py.wait().unwrap();
    let mut err = String::new();
    py.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(status.success(), "autopilot failed: {err}");
    let seen: serde_json::Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    (seen, summary)
}

fn transitions(seen: &serde_json::Value) -> Vec<(u64, f64)> {
    seen["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| (t[0].as_u64().unwrap(), t[1].as_f64().unwrap() * 1e-3))
        .collect()
}

/// The landing's transitions (since the last reset) against the summary's first touchdown and
/// lock.
fn check_first_landing(seen: &serde_json::Value, summary: &serde_json::Value) -> Vec<(u64, f64)> {
    let cycle_s = 1.0 / summary["rate_hz"].as_f64().unwrap();
    let hb = &seen["heartbeat"];
    assert_eq!(hb["type"], MAV_TYPE_ONBOARD_CONTROLLER, "{seen}");
    assert_eq!(hb["autopilot"], MAV_AUTOPILOT_INVALID, "{seen}");
    assert_eq!(hb["component"], 25, "{seen}");
    assert_eq!(hb["system"], 1, "{seen}");
    assert_eq!(seen["bad_crc"], 0, "{seen}");

    let tr = transitions(seen);
    let states: Vec<u64> = tr.iter().map(|t| t.0).collect();
    assert!(
        states.starts_with(&[IN_AIR, LANDING, ON_GROUND]),
        "landed_state sequence {states:?}\n{summary}"
    );
    let first_td = summary["touchdown_s"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .fold(f64::INFINITY, f64::min);
    let lock = summary["lock_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("no lock in the summary: {summary}\n{tr:?}"));
    // The summary describes the landing since the last reset (a gear-up clears its touchdowns
    // and lock): compare with the transitions after the last IN_AIR.
    let since = tr.iter().rposition(|t| t.0 == IN_AIR).unwrap();
    let after = &tr[since..];
    let at = |state: u64| {
        after
            .iter()
            .find(|t| t.0 == state)
            .map(|t| t.1)
            .unwrap_or_else(|| panic!("no state {state} after the last IN_AIR: {tr:?}"))
    };
    let (landing_at, on_ground_at) = (at(LANDING), at(ON_GROUND));
    eprintln!(
        "LANDING at {landing_at:.3} s (first touchdown {first_td:.3} s), ON_GROUND at \
         {on_ground_at:.3} s (lock {lock:.3} s), cycle {cycle_s:.3} s"
    );
    assert!(
        (landing_at - first_td).abs() <= cycle_s,
        "LANDING at {landing_at} s, first touchdown {first_td} s"
    );
    assert!(
        (on_ground_at - lock).abs() <= cycle_s,
        "ON_GROUND at {on_ground_at} s, lock {lock} s"
    );
    let texts: Vec<&str> = seen["statustext"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t[0] == MAV_SEVERITY_INFO)
        .filter_map(|t| t[1].as_str())
        .collect();
    assert!(texts.contains(&"locked"), "{texts:?}");
    assert!(
        texts.iter().any(|t| t.starts_with("touchdown ")),
        "{texts:?}"
    );
    tr
}

#[test]
fn realtime_landing_is_told_to_the_autopilot_and_gear_up_resets_it() {
    if !pymavlink_ready() {
        return;
    }
    // On flat ground: a gear-up while standing resets the landing, and the gear lands again
    // where it stands (on slope20 the reset's flight pose tilts the standing body past what the
    // legs recover within the run).
    let (seen, summary) = land_with_autopilot(&["--realtime", "--scenario", "flat"], true);
    let tr = check_first_landing(&seen, &summary);
    // Gear up after the lock: accepted, a reset, and the gear (still on the ground) lands again.
    assert_eq!(
        seen["ack"]["command"], MAV_CMD_AIRFRAME_CONFIGURATION,
        "{seen}"
    );
    assert_eq!(seen["ack"]["result"], 0, "ACCEPTED expected: {seen}");
    let states: Vec<u64> = tr.iter().map(|t| t.0).collect();
    assert!(
        states.starts_with(&[IN_AIR, LANDING, ON_GROUND, IN_AIR]),
        "no reset after gear up: {states:?}"
    );
    assert_eq!(states.last(), Some(&ON_GROUND), "{states:?}");
    assert!(
        seen["statustext"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t[1] == "reset (gear lifted)"),
        "{seen}"
    );
    assert_eq!(summary["locked"], true, "{summary}");
}

#[test]
fn lockstep_landing_is_told_to_the_autopilot() {
    if !pymavlink_ready() {
        return;
    }
    let (seen, summary) = land_with_autopilot(&[], false);
    check_first_landing(&seen, &summary);
}
