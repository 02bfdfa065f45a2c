//! `--live` watched by independent clients of the Foxglove WebSocket protocol
//! (`tests/python/live_client.py`, the `websockets` package).
//!
//! `land --realtime --live`: one client subscribes to every channel and receives at least 90 %
//! of the cycles on `/estimate` while subscribed (board time span of what it got); every JSON
//! message validates against its advertised JSON Schema (`jsonschema`) and every `/tf` and
//! `/scene` message decodes with its advertised protobuf descriptors (`protobuf`) and has the
//! scene's structure (each force arrow starts at its foot as `/tf` puts it, the terrain is
//! there). At the same time a second client reads slowly: the server drops for it, while the
//! first still gets its 90 % and the daemon's publisher drops nothing; the summary counts the
//! messages dropped for the slow client, per client and in total.
//!
//! `run --live` against the simulator on ptys (as `tests/run_against_sim.rs`): a client
//! receives the attitude channel `/estimate` (at least 90 % of the cycles while subscribed),
//! `/tf` and `/scene`, all validating, until SIGTERM ends the run.
//!
//! `sim --live`: a client receives the simulator's ground truth, `/tf` and `/scene` (with the
//! scenario's steps), all validating.
//!
//! Needs `pip install websockets jsonschema protobuf`. Without them the tests are skipped with
//! a message, except under CI (`CI` set), where they fail.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

#[path = "external_tool/mod.rs"]
mod external_tool;

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, Stdio};

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/live_client.py");
const LAYOUT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/foxglove-layout.json");

fn python_ready(test: &str) -> bool {
    external_tool::python_modules(
        test,
        &["websockets", "jsonschema", "google.protobuf"],
        "python3 -m pip install websockets jsonschema protobuf",
    )
}

fn client(url: &str, extra: &[&str]) -> Child {
    Command::new("python3")
        .arg(SCRIPT)
        .arg(url)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn client_result(c: Child) -> serde_json::Value {
    let out = c.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "client failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn count(seen: &serde_json::Value, topic: &str) -> u64 {
    seen["counts"][topic].as_u64().unwrap_or(0)
}

/// The checks every client's report must pass: no validation error, the scene's structure, the
/// arrows at the feet.
fn assert_scene(seen: &serde_json::Value, terrain_cubes: u64) {
    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    assert!(seen.get("timed_out").is_none(), "{seen}");
    assert_eq!(
        seen["scene_ids"],
        serde_json::json!(["body", "forces", "legs", "terrain"]),
        "{seen}"
    );
    assert_eq!(seen["terrain_cubes"], terrain_cubes, "{seen}");
    assert_eq!(seen["tf_frames"].as_array().unwrap().len(), 13, "{seen}");
    assert!(seen["arrow_foot_checked"].as_u64().unwrap() > 0, "{seen}");
    let off = seen["arrow_foot_max_m"].as_f64().unwrap();
    assert!(off < 1e-6, "an arrow is {off} m from its foot: {seen}");
}

#[test]
fn a_foxglove_client_watches_a_realtime_landing() {
    if !python_ready("live_foxglove") {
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
    let fast = client(&url, &["--layout", LAYOUT]);
    // Reads one frame per 50 ms, a sixth of what the server sends.
    let slow = client(&url, &["--slow-ms", "50"]);
    let land_out = land.wait_with_output().unwrap();
    let land_err = drain.join().unwrap();
    let summary: serde_json::Value = serde_json::from_slice(&land_out.stdout)
        .unwrap_or_else(|e| panic!("land printed no JSON ({e}): {said}{land_err}"));
    let seen = client_result(fast);
    let slow_seen = client_result(slow);

    assert_scene(&seen, 1);
    // The share of the cycles while subscribed: from the first /estimate the client got to the
    // last, in board time (the cycles before the client connected are not the server's to keep).
    let cycles = summary["cycles"].as_u64().unwrap();
    let rate = summary["rate_hz"].as_f64().unwrap();
    let estimates = count(&seen, "/estimate");
    let first = seen["estimate_first_board_us"].as_f64().unwrap();
    let last = seen["estimate_last_board_us"].as_f64().unwrap();
    let span_cycles = ((last - first) * 1e-6 * rate).round() + 1.0;
    let share = estimates as f64 / span_cycles;
    let slow_estimates = count(&slow_seen, "/estimate");
    eprintln!(
        "/estimate: {estimates} messages over {span_cycles} cycles while subscribed ({:.1} %), \
         {cycles} cycles in the run; counts {}; slow client: {slow_estimates} /estimate, counts {}; \
         summary live {}, overruns {}",
        100.0 * share,
        seen["counts"],
        slow_seen["counts"],
        summary["live"],
        summary["fault_counts"]["overruns"],
    );
    assert!(
        share >= 0.9,
        "/estimate {estimates} of {span_cycles} cycles\n{seen}"
    );
    assert!(
        estimates as f64 >= 0.5 * cycles as f64,
        "the client saw too little of the run: {estimates} of {cycles}"
    );
    for topic in ["/tf", "/scene", "/present", "/goals", "/events", "/panel"] {
        assert!(count(&seen, topic) > 0, "{topic} never arrived: {seen}");
    }
    // The slow client was dropped from (it got clearly less), what it got is still valid, and
    // the daemon's side never waited: nothing dropped before the server, all of it counted.
    assert_eq!(slow_seen["errors"], serde_json::json!([]), "{slow_seen}");
    assert!(
        (slow_estimates as f64) < 0.8 * estimates as f64,
        "the slow client was not dropped from: {slow_estimates} of {estimates}"
    );
    assert_eq!(summary["live"]["dropped"], 0, "{summary}");
    assert!(
        summary["live"]["published"].as_u64().unwrap() >= cycles,
        "{summary}"
    );
    // Its losses are counted: per client (two clients) and in total.
    let clients = summary["live"]["clients"].as_array().unwrap();
    assert_eq!(clients.len(), 2, "{summary}");
    let per_client: u64 = clients.iter().map(|c| c["dropped"].as_u64().unwrap()).sum();
    let total = summary["live"]["client_dropped"].as_u64().unwrap();
    assert!(total > 0, "nothing counted for the slow client: {summary}");
    assert_eq!(per_client, total, "{summary}");
    // The layout: a 3D panel beside the four plots and the stage strip, every path streamed.
    assert_eq!(
        seen["layout_panels"],
        serde_json::json!(["3D", "Plot", "Plot", "Plot", "Plot", "StateTransitions"])
    );
    assert_eq!(seen["layout_paths_checked"], 16, "{seen}");
    assert_eq!(summary["locked"], true, "{summary}");
}

#[test]
fn a_foxglove_client_watches_the_simulators_ground_truth() {
    if !python_ready("live_foxglove") {
        return;
    }
    let mut sim = Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args([
            "sim",
            "--scenario",
            "steps12",
            "--duration",
            "3",
            "--live",
            "127.0.0.1:0",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(sim.stdout.take().unwrap());
    let mut said = String::new();
    let url = loop {
        let mut line = String::new();
        assert!(
            stdout.read_line(&mut line).unwrap() > 0,
            "sim ended without a live address: {said}"
        );
        said.push_str(&line);
        if let Some(u) = line.trim().strip_prefix("live: ") {
            break u.to_owned();
        }
    };
    let c = client(&url, &[]);
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    assert!(sim.wait().unwrap().success(), "{said}{rest}");
    let seen = client_result(c);
    let field = |key: &str| -> u64 {
        rest.lines()
            .find_map(|l| l.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in {rest}"))
            .trim()
            .parse()
            .unwrap()
    };
    let published = field("live-published:");
    let dropped = field("live-dropped:");
    let truths = count(&seen, "/sim/truth");
    eprintln!(
        "sim --live: published {published}, dropped {dropped}; client counts {}",
        seen["counts"]
    );
    // steps12: the base plane and three raised patches.
    assert_scene(&seen, 4);
    assert_eq!(dropped, 0);
    assert_eq!(count(&seen, "/tf"), truths);
    assert_eq!(count(&seen, "/scene"), truths);
    // The client subscribes after `live:` is printed; the samples before are not its.
    assert!(
        truths * 2 >= published && truths > 0,
        "{truths} of {published}: {seen}"
    );
    assert!(rest.contains("end: scenario-ended"), "{rest}");
}

#[test]
fn sim_refuses_a_remote_live_address_without_the_flag() {
    let out = Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["sim", "--duration", "1", "--live", "0.0.0.0:0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--live-allow-remote"), "{err}");
    // Refused before any pty was made: nothing on stdout.
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn a_foxglove_client_watches_run_against_the_simulator() {
    use landing_gear_hil::board::VirtualBoard;
    use landing_gear_hil::scenario::Scenario;
    use landing_gear_hil::serve::{start_pty, PtyLinks, ServeConfig};
    use landing_gear_protocol::link::{Arrangement, Pacing};
    use std::time::{Duration, Instant};

    if !python_ready("live_foxglove") {
        return;
    }
    let scenario = Scenario::builtin("flat").unwrap();
    let board = VirtualBoard::new(&scenario, Arrangement::Split, 1).unwrap();
    let cfg = ServeConfig {
        pacing: Pacing::Realtime,
        time_scale: 1.0,
        bus_timing: true,
        ..ServeConfig::default()
    };
    let sim = start_pty(board, &cfg, &PtyLinks::default()).unwrap();
    let bus = sim.ports().bus.as_ref().unwrap().open_path().to_owned();
    let tel = sim
        .ports()
        .telemetry
        .as_ref()
        .unwrap()
        .open_path()
        .to_owned();
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml");
    let mut run = Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["run", "--config", config, "--live", "127.0.0.1:0", "--bus"])
        .arg(&bus)
        .arg("--telemetry")
        .arg(&tel)
        .env("LANDING_GEAR_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(run.stderr.take().unwrap());
    let mut said = String::new();
    let url = loop {
        let mut line = String::new();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "run ended without a live address: {said}"
        );
        said.push_str(&line);
        if let Some(u) = line.trim().strip_prefix("landing-gear: live view at ") {
            break u.to_owned();
        }
    };
    let drain = std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = stderr.read_to_string(&mut rest);
        rest
    });
    let c = client(&url, &[]);
    // As in run_against_sim: all four feet down, then the second of level contact to lock.
    let start = Instant::now();
    let mut down = false;
    while start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(200));
        assert!(run.try_wait().unwrap().is_none(), "run exited early");
        let truth = sim.truth();
        if truth.foot_normal_force.iter().all(|f| *f > 1.0) && truth.rope_tension == 0.0 {
            std::thread::sleep(Duration::from_millis(2500));
            down = true;
            break;
        }
    }
    assert!(down, "the gear did not come down on all four feet");
    // SAFETY: kill(2) on our own child's pid has no memory-safety preconditions.
    let rc = unsafe { libc::kill(run.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let status = run.wait().unwrap();
    let log = drain.join().unwrap();
    assert!(status.success(), "exit {status:?}\n{said}{log}");
    let seen = client_result(c);
    let estimates = count(&seen, "/estimate");
    let first = seen["estimate_first_board_us"].as_f64().unwrap();
    let last = seen["estimate_last_board_us"].as_f64().unwrap();
    // config/sim.toml: 20 Hz.
    let span_cycles = ((last - first) * 1e-6 * 20.0).round() + 1.0;
    let share = estimates as f64 / span_cycles;
    eprintln!(
        "run --live: /estimate {estimates} messages over {span_cycles} cycles while subscribed \
         ({:.1} %); counts {}",
        100.0 * share,
        seen["counts"]
    );
    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    assert!(seen.get("timed_out").is_none(), "{seen}");
    assert!(
        share >= 0.9,
        "/estimate {estimates} of {span_cycles} cycles\n{seen}"
    );
    for topic in ["/tf", "/scene", "/present", "/goals", "/events", "/panel"] {
        assert!(count(&seen, topic) > 0, "{topic} never arrived: {seen}");
    }
    // On hardware the terrain is not known: no ground in the scene.
    assert_eq!(
        seen["scene_ids"],
        serde_json::json!(["body", "forces", "legs"]),
        "{seen}"
    );
    assert!(log.contains("Locked"), "no lock event in the log\n{log}");
    assert!(log.contains("live view closed"), "{log}");
}
