//! The synthetic landing (and a recovered copy of a cut one) read by the reference Python
//! `mcap` reader, with every message validated against its schema by the `jsonschema` package
//! (`tests/python/check_mcap.py`).
//!
//! Needs `pip install mcap jsonschema`. Without the packages the test is skipped with a message,
//! except under CI (`CI=1`), where it fails so that a missing install cannot pass silently
//! (`tests/external_tool`).
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

#[path = "external_tool/mod.rs"]
mod external_tool;
#[path = "record_support/mod.rs"]
mod support;

use std::path::Path;
use std::process::Command;

use landing_gear::record::{recover, EventKind, RecorderOptions};
use serde_json::json;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_mcap.py");

/// True when python3 with `mcap` and `jsonschema` is available; otherwise skips or fails.
fn python_ready() -> bool {
    external_tool::python_modules(
        "record_python",
        &["mcap", "jsonschema"],
        "python3 -m pip install mcap jsonschema",
    )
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

/// Python `mcap` reads every message of `file` (the index-using reader, as a lab script would).
fn python_reads(file: &Path) -> Result<u64, String> {
    let code = "import sys\nfrom mcap.reader import make_reader\n\
                with open(sys.argv[1], 'rb') as f:\n    \
                print(sum(1 for _ in make_reader(f).iter_messages()))";
    let out = Command::new("python3")
        .args(["-c", code])
        .arg(file)
        .output()
        .unwrap();
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).trim().parse().unwrap())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_owned())
    }
}

/// A file missing its last 10 bytes is not "complete" for our reader exactly when the reference
/// reader rejects it; its data section is intact, so no message is counted lost.
#[test]
fn a_file_cut_by_ten_bytes_is_damaged_for_us_and_for_python_mcap() {
    use landing_gear::record::reader::{DamageKind, RecordScan};
    if !python_ready() {
        return;
    }
    let dir = support::scratch("python-cut10");
    let path = dir.join("landing.mcap");
    support::write_landing(&path, RecorderOptions::default(), true);
    let whole = python_reads(&path).unwrap();
    let mut scan = RecordScan::open(&path).unwrap();
    let ours = scan
        .by_ref()
        .filter(|i| matches!(i, Ok(landing_gear::record::reader::Item::Message(_))))
        .count() as u64;
    assert!(scan.complete() && scan.damage().is_none());
    assert_eq!(ours, whole, "both readers count the same messages");

    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut10.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
    let py = python_reads(&cut);
    assert!(
        py.is_err(),
        "Python mcap read a file cut by 10 bytes: {py:?}"
    );
    let mut scan = RecordScan::open(&cut).unwrap();
    let n = scan.by_ref().filter(Result::is_ok).count();
    assert!(n > 0);
    assert!(!scan.complete(), "a cut file must not be complete");
    let d = scan.damage().unwrap();
    assert_eq!(d.kind, DamageKind::Footer, "{d}");
    assert!(!d.loses_messages());
    assert!(d.to_string().contains("Python mcap"), "{d}");
}
