//! `landing-gear reproduce`: the built binary writes REPORT.md with one row per check of every
//! case and a figure per case, and its exit code says whether every row is inside its band;
//! bad input exits 2 before any landing.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // tests may unwrap

use std::path::PathBuf;
use std::process::Command;

use landing_gear::reproduce::CASES;

const BIN: &str = env!("CARGO_BIN_EXE_landing-gear");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lg-reproduce-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn quick_writes_a_row_per_check_a_figure_per_case_and_exits_by_the_rows() {
    let dir = scratch("quick");
    let out = dir.join("out");
    let (code, stdout, stderr) = run(&["reproduce", "--quick", "--out", out.to_str().unwrap()]);
    assert!(code == 0 || code == 1, "exit {code}: {stderr}\n{stdout}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    let rows: Vec<&str> = report
        .lines()
        .filter(|l| l.starts_with("| c") && !l.starts_with("| case |"))
        .collect();
    let checks: usize = CASES.iter().map(|c| c.checks.len()).sum();
    assert_eq!(rows.len(), checks, "{report}");
    for case in CASES {
        let n = rows
            .iter()
            .filter(|r| r.starts_with(&format!("| {} |", case.id)))
            .count();
        assert_eq!(n, case.checks.len(), "rows of {}", case.id);
        let figure = out.join("report").join(format!("{}.png", case.id));
        let meta = std::fs::metadata(&figure).unwrap();
        assert!(
            meta.len() > 1000,
            "{} is {} bytes",
            figure.display(),
            meta.len()
        );
        assert!(report.contains(&format!("(report/{}.png)", case.id)));
    }
    let failed = rows.iter().filter(|r| r.contains("**FAIL**")).count();
    let passed = rows.iter().filter(|r| r.contains("| pass |")).count();
    assert_eq!(failed + passed, checks, "every row says pass or fail");
    assert_eq!(
        code,
        i32::from(failed > 0),
        "exit code vs {failed} failing rows"
    );
    // The recordings the figures were drawn from are not left behind.
    let leftovers: Vec<_> = std::fs::read_dir(out.join("report"))
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().ends_with(".mcap"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // What was printed is the report's table.
    for row in &rows {
        assert!(stdout.contains(row), "stdout lacks {row}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unwritable_out_exits_2_before_landing() {
    let dir = scratch("unwritable");
    // A regular file where a directory must be: no permission trick, so it holds as root too.
    let file = dir.join("file");
    std::fs::write(&file, b"x").unwrap();
    let out = file.join("out");
    let (code, stdout, stderr) = run(&["reproduce", "--quick", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}{stdout}");
    assert!(stderr.contains(out.to_str().unwrap()), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_exit_2() {
    let dir = scratch("args");
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    for (args, needle) in [
        (
            vec!["reproduce", "--quick", "--out", out, "--jobs", "0"],
            "--jobs 0",
        ),
        (
            vec!["reproduce", "--quick", "--out", out, "--jobs", "65"],
            "--jobs 65",
        ),
        (
            vec!["reproduce", "--quick", "--out", out, "--jobs", "x"],
            "invalid",
        ),
        (
            vec!["reproduce", "--quick", "--out", out, "--wire", "can"],
            "invalid",
        ),
        (vec!["reproduce", "--seeds", "1"], "unexpected argument"),
    ] {
        let (code, _, stderr) = run(&args);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
