//! An external client against `landing-gear sim`: ROBOTIS's Python `dynamixel-sdk` (Protocol 1.0)
//! pings, reads, writes and sync-writes the emulated AX-18A servos through the bus pty, with the
//! real-time clock and bus timing on (the SDK uses wall-clock timeouts).
//!
//! Needs `python3 -m pip install dynamixel-sdk` (it brings pyserial). Without it the test is skipped
//! with a loud message, except under CI (`CI=1`), where it fails (`tests/external_tool`).
#![allow(clippy::unwrap_used)] // tests may unwrap

#[path = "external_tool/mod.rs"]
mod external_tool;

use std::io::Write;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::Parser;
use landing_gear::sim::{run_sim_with, SimArgs};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    sim: SimArgs,
}

#[derive(Clone, Default)]
struct SharedOut(Arc<Mutex<Vec<u8>>>);

impl Write for SharedOut {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SharedOut {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
    fn value(&self, key: &str) -> Option<String> {
        let prefix = format!("{key}: ");
        self.text()
            .lines()
            .find_map(|l| l.strip_prefix(&prefix).map(str::to_owned))
    }
}

#[test]
fn robotis_python_sdk_drives_the_simulated_servos() {
    if !external_tool::python_modules(
        "robotis_python_sdk_drives_the_simulated_servos",
        &["dynamixel_sdk", "serial"],
        "python3 -m pip install dynamixel-sdk pyserial",
    ) {
        return;
    }
    let link = std::env::temp_dir().join(format!("lg-sdk-bus-{}", std::process::id()));
    let args = Cli::parse_from([
        "sim",
        "--scenario",
        "slope20",
        "--realtime",
        "--bus-timing",
        "--duration",
        "0",
        "--bus-link",
        link.to_str().unwrap(),
    ])
    .sim;
    let out = SharedOut::default();
    let stop = Arc::new(AtomicBool::new(false));
    let sim = {
        let (mut out, stop) = (out.clone(), stop.clone());
        std::thread::spawn(move || run_sim_with(&args, &mut out, &stop).map_err(|e| e.to_string()))
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    while !out.text().lines().any(|l| l == "ready") {
        assert!(!sim.is_finished(), "sim ended early: {}", out.text());
        assert!(Instant::now() < deadline, "sim not ready: {}", out.text());
        std::thread::sleep(Duration::from_millis(10));
    }
    let bus = out.value("bus").unwrap();
    assert!(bus.starts_with("/dev/pts/"), "{bus}");
    assert_eq!(out.value("bus-link").as_deref(), link.to_str());
    assert!(out.value("telemetry").is_some());
    assert_eq!(out.value("clock").as_deref(), Some("realtime"));

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/dxl_sdk_check.py");
    // Through the stable symlink, as a lab script would be configured.
    let run = Command::new("python3")
        .arg(&script)
        .arg(&link)
        .output()
        .unwrap();
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    eprintln!("{report}");

    stop.store(true, Ordering::Relaxed);
    let code = sim.join().unwrap();
    assert!(code.is_ok(), "sim failed: {code:?}");
    assert_eq!(out.value("end").as_deref(), Some("interrupted"));
    // Every reply the SDK waited for went out under bus timing, its lateness counted.
    let late = out.value("bus-reply-lateness").unwrap();
    let replies: u64 = late.split(',').next().unwrap().parse().unwrap();
    assert!(replies > 0 && late.contains("p99 < "), "{late}");
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "bus symlink left behind"
    );
    assert!(
        run.status.success(),
        "dynamixel-sdk check failed:\n{report}"
    );
    assert!(report.contains("OK: 0 failure(s)"), "{report}");
}

/// The daemon's own way in: tokio-serial (non-exclusive) on the bus pty of a lockstep simulator,
/// a PING answered with the e-manual's status packet, then close, reopen and ask again.
#[tokio::test]
async fn tokio_serial_client_opens_and_reopens_the_bus_pty() {
    use landing_gear_hil::board::VirtualBoard;
    use landing_gear_hil::scenario::Scenario;
    use landing_gear_hil::serve::{start_pty, PtyLinks, ServeConfig};
    use landing_gear_protocol::link::{Arrangement, Pacing};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_serial::SerialPortBuilderExt;

    let scenario = Scenario::builtin("flat").unwrap();
    let board = VirtualBoard::new(&scenario, Arrangement::Split, 1).unwrap();
    let config = ServeConfig::for_scenario(&scenario, Pacing::Lockstep, 1);
    let sim = start_pty(board, &config, &PtyLinks::default()).unwrap();
    let bus = sim
        .ports()
        .bus
        .as_ref()
        .unwrap()
        .path
        .to_string_lossy()
        .into_owned();
    // e-manual (Protocol 1.0): PING to ID 1 and its status packet (no error, no parameters).
    let ping = [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB];
    let status = [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC];
    for _ in 0..2 {
        let mut port = tokio_serial::new(&bus, 1_000_000)
            .exclusive(false)
            .open_native_async()
            .unwrap();
        // Even while open, another non-exclusive client may open the same pty.
        let other = tokio_serial::new(&bus, 1_000_000)
            .exclusive(false)
            .open_native_async();
        assert!(other.is_ok(), "{:?}", other.err());
        drop(other);
        AsyncWriteExt::write_all(&mut port, &ping).await.unwrap();
        let mut reply = [0u8; 6];
        tokio::time::timeout(Duration::from_secs(5), port.read_exact(&mut reply))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(reply, status);
    }
    assert_eq!(sim.now_us(), 0, "lockstep: bus traffic does not move time");
    sim.shutdown().unwrap();
}
