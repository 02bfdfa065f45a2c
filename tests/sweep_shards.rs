//! `sweep`: shards merged equal an unsharded run row for row; a rerun skips what is written;
//! unknown keys and out-of-range values are usage errors (exit code 2).

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
use std::path::{Path, PathBuf};

use landing_gear::land::IntegratorArg;
use landing_gear::sweep::{merge, run_sweep, SweepArgs};

fn args(out: &Path, jobs: usize, shard: Option<&str>) -> SweepArgs {
    SweepArgs {
        merge: None,
        scenario: "slope20".to_owned(),
        out: Some(out.to_path_buf()),
        vary: vec![
            "terrain.angle_deg=0,12".to_owned(),
            "rig.rate=-0.1,-0.3".to_owned(),
        ],
        controller: "pd,smc".to_owned(),
        seeds: "1..2".to_owned(),
        jobs,
        shard: shard.map(str::to_owned),
        integrator: None,
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lg-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn results(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("results.csv")).expect("results.csv")
}

#[test]
fn shards_merged_equal_an_unsharded_run_and_a_rerun_skips_written_rows() {
    let whole = scratch("whole");
    let report = run_sweep(&args(&whole, 2, None)).expect("sweep");
    assert_eq!((report.total, report.ran, report.skipped), (16, 16, 0));
    let text = results(&whole);
    assert_eq!(text.lines().count(), 17, "a header and 16 rows");
    // Rows are sorted by index whatever order the workers finished in.
    let indices: Vec<usize> = text
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .next()
                .and_then(|i| i.parse().ok())
                .expect("index")
        })
        .collect();
    assert_eq!(indices, (0..16).collect::<Vec<_>>());
    assert!(whole.join("envelope.png").exists() && whole.join("envelope.svg").exists());

    let (a, b, c) = (scratch("a"), scratch("b"), scratch("c"));
    let ra = run_sweep(&args(&a, 1, Some("1/3"))).expect("shard 1");
    let rb = run_sweep(&args(&b, 1, Some("2/3"))).expect("shard 2");
    let rc = run_sweep(&args(&c, 1, Some("3/3"))).expect("shard 3");
    assert_eq!(ra.ran + rb.ran + rc.ran, 16);
    let merged = scratch("merged");
    assert_eq!(
        merge(&[c.clone(), a.clone(), b.clone()], &merged).expect("merge"),
        16
    );
    assert_eq!(
        results(&merged),
        text,
        "merged shards differ from the unsharded run"
    );

    // Resume: nothing left to run, the file is unchanged.
    let again = run_sweep(&args(&whole, 2, None)).expect("rerun");
    assert_eq!((again.ran, again.skipped), (0, 16));
    assert_eq!(results(&whole), text);

    // A truncated file (a killed run) resumes with the missing rows only.
    let mut lines: Vec<&str> = text.lines().collect();
    lines.truncate(10);
    std::fs::write(whole.join("results.csv"), lines.join("\n") + "\n").expect("truncate");
    let resumed = run_sweep(&args(&whole, 1, None)).expect("resume");
    assert_eq!((resumed.ran, resumed.skipped), (7, 9));
    assert_eq!(results(&whole), text);

    // Another sweep into the same directory is refused, also one with another integrator.
    let mut other = args(&whole, 1, None);
    other.seeds = "1..3".to_owned();
    assert_eq!(run_sweep(&other).expect_err("other sweep").exit_code(), 2);
    let mut other = args(&whole, 1, None);
    other.integrator = Some(IntegratorArg::Leapfrog);
    assert_eq!(
        run_sweep(&other).expect_err("other integrator").exit_code(),
        2
    );
    for d in [whole, a, b, c, merged] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// One change to otherwise good arguments.
type Edit = fn(&mut SweepArgs);

#[test]
fn bad_keys_values_and_flags_are_usage_errors() {
    let out = scratch("bad");
    let cases: [(&str, Edit); 8] = [
        ("unknown key", |a| {
            a.vary = vec!["terrain.bogus=1".to_owned()]
        }),
        ("unknown section", |a| {
            a.vary = vec!["nope.angle_deg=1".to_owned()]
        }),
        ("slope out of range", |a| {
            a.vary = vec!["terrain.angle_deg=0:90:10".to_owned()]
        }),
        ("empty range", |a| {
            a.vary = vec!["terrain.angle_deg=5:1:1".to_owned()]
        }),
        ("jobs 0", |a| a.jobs = 0),
        ("shard 0/2", |a| a.shard = Some("0/2".to_owned())),
        ("seeds backwards", |a| a.seeds = "5..1".to_owned()),
        ("controller", |a| a.controller = "pid".to_owned()),
    ];
    for (what, edit) in cases {
        let mut a = args(&out, 1, None);
        edit(&mut a);
        let e = run_sweep(&a).expect_err(what);
        assert_eq!(e.exit_code(), 2, "{what}: {e}");
    }
    assert!(!out.join("results.csv").exists(), "no landing ran");
}

#[test]
fn the_integrator_override_reaches_the_plant_and_is_part_of_the_sweep() {
    let small = |out: &Path, integrator| SweepArgs {
        vary: vec!["terrain.angle_deg=12".to_owned()],
        controller: "pd".to_owned(),
        seeds: "1".to_owned(),
        integrator,
        ..args(out, 1, None)
    };
    let (rk4, leap) = (scratch("rk4"), scratch("leapfrog"));
    run_sweep(&small(&rk4, None)).expect("rk4 sweep");
    run_sweep(&small(&leap, Some(IntegratorArg::Leapfrog))).expect("leapfrog sweep");
    let def = std::fs::read_to_string(leap.join("sweep.json")).expect("sweep.json");
    assert!(def.contains("\"integrator\": \"leapfrog\""), "{def}");
    assert!(!std::fs::read_to_string(rk4.join("sweep.json"))
        .expect("sweep.json")
        .contains("integrator"));
    // Same landing, another integrator: the summary fields (peaks, times) differ.
    let row = |d: &Path| results(d).lines().nth(1).expect("one row").to_owned();
    assert_ne!(row(&rk4), row(&leap));
    for d in [rk4, leap] {
        let _ = std::fs::remove_dir_all(d);
    }
}
