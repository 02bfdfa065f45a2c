//! The synthetic landing (and a recovered copy of a cut one) read by the reference Python
//! `mcap` reader, with every message validated against its schema by the `jsonschema` package
//! (`tests/python/check_mcap.py`).
//!
//! Needs `pip install mcap jsonschema`. Without the packages the test is skipped with a message,
//! except under CI (`CI` set), where it fails so that a missing install cannot pass silently.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

#[path = "record_support/mod.rs"]
mod support;

use std::path::Path;
use std::process::Command;

use landing_gear::record::{recover, EventKind, RecorderOptions};
use serde_json::json;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_mcap.py");

/// True when python3 with `mcap` (and `jsonschema`) is available; otherwise skips or fails.
#[path = "python_support/mod.rs"]
mod python_support;

fn python_ready() -> bool {
    python_support::python_ready("mcap, jsonschema", "mcap jsonschema", "record_python")
}

fn run_check(file: &Path, expected: &serde_json::Value) {
    let exp_path = file.with_extension("expected.json");
    std::fs::write(&exp_path, expected.to_string()).unwrap();
    let out = Command::new("python3")
        .arg(SCRIPT)
        .arg(file)
        .arg(&exp_path)
        .arg("--require-jsonschema")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "python check failed on {}:\n{stdout}\n{stderr}",
        file.display()
    );
    eprintln!("{}", stdout.trim());
}

fn kind_name(k: EventKind) -> String {
    serde_json::to_value(k)
        .unwrap()
        .as_str()
        .unwrap()
        .to_owned()
}

#[test]
fn python_mcap_reads_the_landing_and_a_recovered_file() {
    if !python_ready() {
        return;
    }
    let dir = support::scratch("python");
    let path = dir.join("landing.mcap");
    let exp = support::write_landing(&path, RecorderOptions::default(), true);
    let events: Vec<_> = exp
        .events
        .iter()
        .map(|(k, leg, _)| json!([kind_name(*k), leg]))
        .collect();
    run_check(
        &path,
        &json!({
            "counts": exp.counts,
            "events": events,
            "test_name": "Slope landing 20°",
            "metadata": ["test", "config", "eeprom"],
        }),
    );

    // Cut in the middle, recovered: the Python reader sees a complete file with the counts
    // recover reported.
    let bytes = std::fs::read(&path).unwrap();
    let broken = dir.join("broken.mcap");
    std::fs::write(&broken, &bytes[..bytes.len() / 2]).unwrap();
    let fixed = dir.join("fixed.mcap");
    let report = recover::recover(&broken, &fixed).unwrap();
    assert!(report.total_messages() > 0);
    run_check(
        &fixed,
        &json!({ "counts": report.messages, "metadata": ["test", "config", "eeprom"] }),
    );
}
