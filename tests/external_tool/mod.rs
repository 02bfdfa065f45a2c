//! The one rule for tests that need a tool from outside the workspace (Python `mcap` and
//! `jsonschema`, ROBOTIS `dynamixel-sdk`, pyserial, gcc, the ARM compiler): such a test may skip
//! when the tool is missing on a developer's machine, never under CI (env `CI` set to anything
//! but empty, `0` or `false`), where a missing install fails the test so it cannot pass
//! silently. `.ci/run` sets `CI=1`.
//!
//! Shared by the three crates' tests: `tests/`, `hil/tests/` and `protocol/tests/` include this
//! file with `#[path]`.
#![allow(dead_code)] // each test binary uses the part it needs

use std::io::Write as _;
use std::process::Command;

/// True when the environment says this is CI.
pub fn under_ci() -> bool {
    ci_value_means_ci(std::env::var("CI").ok().as_deref())
}

/// The rule on the value of `CI`: unset, empty, `0` and `false` mean a developer's machine.
pub fn ci_value_means_ci(value: Option<&str>) -> bool {
    value.is_some_and(|v| !matches!(v.trim(), "" | "0" | "false"))
}

/// What a test does when `tool` is missing (`why`: what the probe said): under CI it panics
/// with the install command; locally it says SKIPPED on stderr (libtest captures `eprintln!`,
/// and a skip must be seen) and returns, so the caller returns too.
pub fn missing(test: &str, tool: &str, install: &str, why: &str) {
    if let Err(msg) = decide(under_ci(), test, tool, install, why) {
        panic!("{msg}");
    }
}

/// [`missing`]'s decision: `Ok` after saying SKIPPED (not CI), `Err` with the failure message
/// under CI.
pub fn decide(ci: bool, test: &str, tool: &str, install: &str, why: &str) -> Result<(), String> {
    let msg = format!("{test}: {tool} is not available ({why}); install it with `{install}`");
    if ci {
        return Err(format!("{msg} (required under CI)"));
    }
    let _ = writeln!(std::io::stderr(), "\n*** SKIPPED {msg} ***\n");
    Ok(())
}

/// Runs `probe` (program, then arguments); true when it exits 0. Otherwise [`missing`] decides:
/// a panic under CI, a SKIPPED line and `false` locally.
pub fn available(test: &str, tool: &str, install: &str, probe: &[&str]) -> bool {
    let Some((program, args)) = probe.split_first() else {
        return false;
    };
    let why = match Command::new(program).args(args).output() {
        Ok(o) if o.status.success() => return true,
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            err.lines().last().unwrap_or("").trim().to_owned()
        }
        Err(e) => format!("{program}: {e}"),
    };
    missing(test, tool, install, &why);
    false
}

/// Python 3 can import every module in `modules` (e.g. `["mcap", "jsonschema"]`).
pub fn python_modules(test: &str, modules: &[&str], install: &str) -> bool {
    let code = format!("import {}", modules.join(", "));
    available(
        test,
        &format!("python3 with {}", modules.join(" and ")),
        install,
        &["python3", "-c", &code],
    )
}
