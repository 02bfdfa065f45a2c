//! `land --realtime --live` watched by an independent client of the Foxglove WebSocket protocol
//! (`tests/python/live_client.py`, the `websockets` package): it subscribes to every channel,
//! receives at least 90 % of the cycles on `/estimate` while subscribed (board
//! time span of what it got), every JSON message validates against its
//! advertised JSON Schema (`jsonschema`) and every `/tf` and `/scene` message decodes with its
//! advertised protobuf descriptors (`protobuf`) and has the scene's structure.
//!
//! Needs `pip install websockets jsonschema protobuf`. Without them the test is skipped with a
//! message, except under CI (`CI` set), where it fails.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

#[path = "external_tool/mod.rs"]
mod external_tool;

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/live_client.py");
const LAYOUT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/foxglove-layout.json");

#[test]
fn a_foxglove_client_watches_a_realtime_landing() {
    if !external_tool::python_modules(
        "live_foxglove",
        &["websockets", "jsonschema", "google.protobuf"],
        "python3 -m pip install websockets jsonschema protobuf",
    ) {
        return;
    }
    let mut land = Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["land", "--realtime", "--json", "--live", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(land.stderr.take().unwrap());
    let mut said = String::new();
    let url = loop {
        let mut line = String::new();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "land ended without a live address: {said}"
        );
        said.push_str(&line);
        if let Some(u) = line.trim().strip_prefix("landing-gear: live view at ") {
            break u.to_owned();
        }
    };
    // Keep draining land's stderr so it never blocks on a full pipe.
    let drain = std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = stderr.read_to_string(&mut rest);
        rest
    });
    let client = Command::new("python3")
        .arg(SCRIPT)
        .arg(&url)
        .arg("--layout")
        .arg(LAYOUT)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let land_out = land.wait_with_output().unwrap();
    let land_err = drain.join().unwrap();
    let summary: serde_json::Value = serde_json::from_slice(&land_out.stdout)
        .unwrap_or_else(|e| panic!("land printed no JSON ({e}): {said}{land_err}"));
    let client_out = client.wait_with_output().unwrap();
    assert!(
        client_out.status.success(),
        "client failed: {}",
        String::from_utf8_lossy(&client_out.stderr)
    );
    let seen: serde_json::Value = serde_json::from_slice(&client_out.stdout).unwrap();

    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    assert!(seen.get("timed_out").is_none(), "{seen}");
    // The share of the cycles while subscribed: from the first /estimate the client got to the
    // last, in board time (the cycles before the client connected are not the server's to keep).
    let cycles = summary["cycles"].as_u64().unwrap();
    let rate = summary["rate_hz"].as_f64().unwrap();
    let estimates = seen["counts"]["/estimate"].as_u64().unwrap_or(0);
    let first = seen["estimate_first_board_us"].as_f64().unwrap();
    let last = seen["estimate_last_board_us"].as_f64().unwrap();
    let span_cycles = ((last - first) * 1e-6 * rate).round() + 1.0;
    let share = estimates as f64 / span_cycles;
    eprintln!(
        "/estimate: {estimates} messages over {span_cycles} cycles while subscribed ({:.1} %), \
         {cycles} cycles in the run; counts {}",
        100.0 * share,
        seen["counts"]
    );
    assert!(
        share >= 0.9,
        "/estimate {estimates} of {span_cycles} cycles\n{seen}"
    );
    assert!(
        estimates as f64 >= 0.5 * cycles as f64,
        "the client saw too little of the run: {estimates} of {cycles}"
    );
    for topic in ["/tf", "/scene", "/present", "/goals", "/events"] {
        assert!(
            seen["counts"][topic].as_u64().unwrap_or(0) > 0,
            "{topic} never arrived: {seen}"
        );
    }
    assert_eq!(
        seen["scene_ids"],
        serde_json::json!(["body", "fsr", "ground", "legs"])
    );
    assert_eq!(seen["tf_frames"].as_array().unwrap().len(), 13, "{seen}");
    // The layout: a 3D panel beside the four plot panels, every plot path in the stream.
    assert_eq!(
        seen["layout_panels"],
        serde_json::json!(["3D", "Plot", "Plot", "Plot", "Plot"])
    );
    assert_eq!(seen["layout_paths_checked"], 11, "{seen}");
    assert_eq!(summary["locked"], true, "{summary}");
}
