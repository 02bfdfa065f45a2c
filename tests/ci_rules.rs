//! The project's CI rules, read from the tree: `.ci/run` gates formatting and clippy with
//! warnings denied, the workspace denies `unwrap_used`, `expect_used` and `print_stdout`, and
//! every test that needs an external tool decides to skip through the one helper
//! (`tests/external_tool`), no other gate.
//!
//! `LG_TREE=DIR` reads another checkout instead of this one (to show what an older tree
//! breaks); by default the crate root.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};

fn tree() -> PathBuf {
    std::env::var_os("LG_TREE")
        .filter(|t| !t.is_empty())
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn ci_gates_formatting_and_clippy_with_warnings_denied() {
    let run = read(&tree().join(".ci/run"));
    // Commands, not comments: a gate that is only mentioned gates nothing.
    let commands: Vec<&str> = run
        .lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#'))
        .collect();
    for gate in [
        "cargo fmt --all -- --check",
        "cargo clippy --workspace --all-targets -- -D warnings",
    ] {
        assert!(commands.contains(&gate), ".ci/run does not run `{gate}`");
    }
}

#[test]
fn the_workspace_denies_unwrap_expect_and_print_stdout() {
    let manifest: toml::Table = toml::from_str(&read(&tree().join("Cargo.toml"))).unwrap();
    let lints = manifest
        .get("workspace")
        .and_then(|w| w.get("lints"))
        .and_then(|l| l.get("clippy"));
    for lint in ["unwrap_used", "expect_used", "print_stdout"] {
        let level = lints
            .and_then(|l| l.get(lint))
            .and_then(toml::Value::as_str);
        assert_eq!(
            level,
            Some("deny"),
            "[workspace.lints.clippy] {lint} is {level:?}, not \"deny\""
        );
    }
}

/// The test sources of the three crates: `(path, text)` of every `.rs` under their `tests/`.
fn test_sources(root: &Path) -> Vec<(PathBuf, String)> {
    let mut out = Vec::new();
    let mut dirs: Vec<PathBuf> = ["tests", "hil/tests", "protocol/tests"]
        .iter()
        .map(|d| root.join(d))
        .collect();
    while let Some(dir) = dirs.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = read(&path);
                out.push((path, text));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn tests_that_need_an_external_tool_skip_through_the_one_helper() {
    let root = tree();
    // Spelt in pieces so this file does not match itself.
    let tools = [
        concat!("python", "3"),
        concat!("\"g", "cc\""),
        concat!("arm-none", "-eabi"),
    ];
    let gates = [
        concat!("var(\"", "CI\")"),
        concat!("var_os(\"", "CI\")"),
        concat!("LG_REQUIRE", "_"),
    ];
    let mut wrong = Vec::new();
    for (path, text) in test_sources(&root) {
        let rel = path.strip_prefix(&root).unwrap().display().to_string();
        if rel.ends_with("external_tool/mod.rs") || rel.ends_with("ci_rules.rs") {
            continue;
        }
        if let Some(g) = gates.iter().find(|g| text.contains(*g)) {
            wrong.push(format!("{rel}: its own gate `{g}`"));
        }
        let needs_tool = tools.iter().any(|t| text.contains(t));
        if needs_tool && !text.contains("mod external_tool") {
            wrong.push(format!(
                "{rel}: runs an external tool without tests/external_tool"
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
