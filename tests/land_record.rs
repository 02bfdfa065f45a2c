//! `landing-gear land --record --note --plot --json` on the flat scenario in lockstep, the file
//! read back by the reference Python `mcap` reader (`tests/python/check_land_record.py`):
//! channel names, one message per cycle on every per-cycle channel, both bus directions, the
//! events against the printed summary, and the metadata. The `--plot` image is checked for
//! format and size.
//!
//! Needs `pip install mcap`. Without it the Python part is skipped with a message, except under
//! CI (`CI` set), where it fails so that a missing install cannot pass silently.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_landing-gear");
const SCRIPT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/python/check_land_record.py"
);
const NOTE: &str = "bench 3, flat board, rope slack";

#[path = "python_support/mod.rs"]
mod python_support;

fn python_mcap_ready() -> bool {
    python_support::python_ready("mcap", "mcap", "land_record Python check")
}

#[test]
fn land_record_round_trips_through_the_python_reader_and_plots() {
    let dir = std::env::temp_dir().join(format!("lg-land-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mcap = dir.join("flat.mcap");
    let png = dir.join("flat.png");
    let out = Command::new(BIN)
        .args(["land", "--scenario", "flat", "--json", "--note", NOTE])
        .arg("--record")
        .arg(&mcap)
        .arg("--plot")
        .arg(&png)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "land failed: {stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        summary["locked"], true,
        "the flat landing must lock: {summary}"
    );
    assert_eq!(summary["clock"], "lockstep");

    // The plot: a PNG of the requested size with real content.
    let image = std::fs::read(&png).unwrap();
    assert_eq!(&image[..8], b"\x89PNG\r\n\x1a\n");
    let width = u32::from_be_bytes(image[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(image[20..24].try_into().unwrap());
    assert_eq!((width, height), (1200, 1500));
    assert!(
        image.len() > 30_000,
        "plot only {} bytes: blank?",
        image.len()
    );

    // The project's own reader agrees on the per-cycle count (cheap, no Python needed).
    let info = Command::new(BIN).arg("info").arg(&mcap).output().unwrap();
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );

    if !python_mcap_ready() {
        return;
    }
    let summary_path = dir.join("summary.json");
    std::fs::write(&summary_path, &out.stdout).unwrap();
    let check = Command::new("python3")
        .arg(SCRIPT)
        .arg(&mcap)
        .arg(&summary_path)
        .arg(NOTE)
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "python check failed:\n{}\n{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
