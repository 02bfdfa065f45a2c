//! The one skip rule for tests that need an external tool (`tests/external_tool/mod.rs`): a
//! missing tool skips on a developer's machine and fails under CI; a present one runs.

#[path = "external_tool/mod.rs"]
mod external_tool;

use external_tool::{available, ci_value_means_ci, decide};

#[test]
fn ci_values() {
    for v in ["1", "true", "yes"] {
        assert!(ci_value_means_ci(Some(v)), "{v}");
    }
    assert!(!ci_value_means_ci(None));
    for v in ["", "0", "false"] {
        assert!(!ci_value_means_ci(Some(v)), "{v:?}");
    }
}

#[test]
fn a_missing_tool_fails_under_ci_and_skips_elsewhere() {
    let err = decide(
        true,
        "t",
        "python3 with mcap",
        "pip install mcap",
        "No module",
    )
    .unwrap_err();
    assert!(
        err.contains("required under CI") && err.contains("pip install mcap"),
        "{err}"
    );
    assert_eq!(
        decide(false, "t", "gcc", "apt-get install gcc", "not found"),
        Ok(())
    );
}

#[test]
fn a_present_tool_is_available() {
    // `sh -c true` is on every machine the suite runs on: no skip and no failure.
    assert!(available("t", "sh", "-", &["sh", "-c", "true"]));
}
