//! The log filter of the `landing-gear` binary: `LANDING_GEAR_LOG`, else `RUST_LOG`, else
//! `warn`; a filter that does not parse is said on stderr and the run goes on at `warn`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up

use std::process::{Command, Output};

/// `land` on the flat scenario over the in-memory wire with the given log variables.
fn land(vars: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_landing-gear"));
    cmd.args([
        "land",
        "--scenario",
        "flat",
        "--wire",
        "memory",
        "--seed",
        "1",
    ])
    .env_remove("LANDING_GEAR_LOG")
    .env_remove("RUST_LOG");
    for (k, v) in vars {
        cmd.env(k, v);
    }
    cmd.output().expect("run landing-gear")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The per-cycle debug line of `land` (src/land.rs) carries the plant's true roll.
const DEBUG_FIELD: &str = "true_roll_deg";

#[test]
fn rust_log_is_read_when_ours_is_unset() {
    let out = land(&[("RUST_LOG", "landing_gear=debug")]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stderr(&out).contains(DEBUG_FIELD), "{}", stderr(&out));
}

#[test]
fn ours_wins_over_rust_log_and_the_default_is_warn() {
    let out = land(&[("LANDING_GEAR_LOG", "warn"), ("RUST_LOG", "debug")]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(!stderr(&out).contains(DEBUG_FIELD), "{}", stderr(&out));
    let out = land(&[]);
    assert!(!stderr(&out).contains(DEBUG_FIELD), "{}", stderr(&out));
    let out = land(&[("LANDING_GEAR_LOG", "landing_gear=debug")]);
    assert!(stderr(&out).contains(DEBUG_FIELD), "{}", stderr(&out));
}

#[test]
fn a_filter_that_does_not_parse_is_said_and_the_run_goes_on_at_warn() {
    let out = land(&[("LANDING_GEAR_LOG", "landing_gear=loud")]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("LANDING_GEAR_LOG=\"landing_gear=loud\" is not a log filter"),
        "{err}"
    );
    assert!(!err.contains(DEBUG_FIELD), "{err}");
}
