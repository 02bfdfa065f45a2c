//! The runner both bad-input tables share (`tests/bad_input.rs`, `tests/bad_input_bench.rs`):
//! a case, one run of the binary under a time limit, the checks (exit code, message, no panic,
//! no hang) and the per-subcommand summary.
//!
//! `LG_BAD_INPUT_BIN=/path/to/landing-gear` runs the tables against that binary instead of the
//! built one and only reports: an old build is expected to fail cases, so nothing is asserted.
//! Either way one line per case goes to stdout (`--nocapture` shows it), and with
//! `LG_BAD_INPUT_TSV=FILE` the same lines are appended to FILE (`tests/bad_input_before_after.sh`
//! joins two such files into docs/BAD_INPUT.md). Fixtures are always made with the built binary:
//! only the binary under test is swapped.
#![allow(dead_code, clippy::unwrap_used, clippy::panic)]

use std::collections::BTreeMap;
use std::io::{Read, Write as _};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The binary cargo built for this test run (fixtures are made with it).
pub const BUILT: &str = env!("CARGO_BIN_EXE_landing-gear");

/// Wall time one case may take (a debug build on a loaded 2-core machine; every case is refused
/// up front, reads a small file or talks to a simulated bus briefly, so a case that needs this
/// long hangs, or, with an old binary, accepted the input and ran).
pub const LIMIT: Duration = Duration::from_secs(30);

/// One row: the subcommand it is counted under, the arguments (placeholders such as `{dir}`
/// replaced by the table), the exit code, a substring the output must contain and one it must
/// not.
pub struct Case {
    pub group: String,
    pub args: Vec<String>,
    pub code: i32,
    pub says: String,
    pub not: Option<String>,
}

impl Case {
    /// Arguments split on whitespace, counted under `group`.
    pub fn line(group: &str, args: &str, code: i32, says: &str) -> Self {
        Self {
            group: group.to_owned(),
            args: args.split_whitespace().map(str::to_owned).collect(),
            code,
            says: says.to_owned(),
            not: None,
        }
    }

    /// An argument vector (arguments may hold spaces or be empty), counted under its first
    /// argument, the subcommand.
    pub fn argv(args: &[&str], code: i32, says: &str) -> Self {
        Self {
            group: args.first().copied().unwrap_or("main").to_owned(),
            args: args.iter().map(|&a| a.to_owned()).collect(),
            code,
            says: says.to_owned(),
            not: None,
        }
    }

    /// The output must also lack `not`.
    pub fn lacking(mut self, not: &str) -> Self {
        self.not = Some(not.to_owned());
        self
    }

    /// The case as a reader knows it: its arguments before substitution.
    pub fn name(&self) -> String {
        self.args
            .iter()
            .map(|a| {
                if a.is_empty() {
                    "''".to_owned()
                } else {
                    a.clone()
                }
            })
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// What one run gave: the exit code (`None` when killed by a signal or on a hang), stdout +
/// stderr, and whether the time limit killed it.
pub struct Ran {
    pub code: Option<i32>,
    pub text: String,
    pub hung: bool,
}

/// Runs `bin args` in the crate root under [`LIMIT`]; a child still running then is killed.
pub fn run(bin: &str, args: &[String]) -> Ran {
    let mut child = Command::new(bin)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("LANDING_GEAR_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{bin}: {e}"));
    // Drain both pipes on threads so a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let start = Instant::now();
    let (code, hung) = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break (status.code(), false);
        }
        if start.elapsed() > LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            break (None, true);
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let text = t_out.join().unwrap() + &t_err.join().unwrap();
    Ran { code, text, hung }
}

/// The binary under test and whether it is the built one (assert) or another (report only).
pub fn under_test() -> (String, bool) {
    match std::env::var("LG_BAD_INPUT_BIN") {
        Ok(bin) if !bin.is_empty() => {
            assert!(
                std::path::Path::new(&bin).is_file(),
                "LG_BAD_INPUT_BIN={bin}: no such file"
            );
            (bin, false)
        }
        _ => (BUILT.to_owned(), true),
    }
}

/// One case's verdict.
struct Verdict {
    seen: String,
    message_ok: bool,
    panicked: bool,
    hung: bool,
    why: Vec<String>,
}

fn judge(c: &Case, ran: &Ran) -> Verdict {
    let seen = match (ran.hung, ran.code) {
        (true, _) => "hang".to_owned(),
        (false, Some(code)) => code.to_string(),
        (false, None) => "signal".to_owned(),
    };
    let mut why = Vec::new();
    if ran.hung {
        why.push(format!("no exit within {LIMIT:?} (killed)"));
    } else if ran.code != Some(c.code) {
        why.push(format!("exit {seen}, expected {}", c.code));
    }
    let mut message_ok = ran.text.contains(&c.says);
    if !message_ok {
        why.push(format!("no {:?} in the output", c.says));
    }
    if let Some(not) = &c.not {
        if ran.text.contains(not.as_str()) {
            message_ok = false;
            why.push(format!("the output has {not:?}"));
        }
    }
    let panicked = ran.text.contains("panicked");
    if panicked {
        why.push("panicked".to_owned());
    }
    Verdict {
        seen,
        message_ok,
        panicked,
        hung: ran.hung,
        why,
    }
}

/// Tab-separated fields may not hold tabs or line breaks.
fn field(s: &str) -> String {
    s.replace(['\t', '\n', '\r'], " ")
}

/// Runs every case of table `table` (`fill` replaces the placeholders of an argument), prints
/// one line per case and a summary per subcommand, and, against the built binary, fails the
/// test on any case that did not keep its contract.
pub fn run_table(table: &str, cases: &[Case], fill: &dyn Fn(&str) -> String) {
    let (bin, assert) = under_test();
    let mut tsv = std::env::var_os("LG_BAD_INPUT_TSV").map(|p| {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(PathBuf::from(&p))
            .unwrap_or_else(|e| panic!("LG_BAD_INPUT_TSV={}: {e}", p.to_string_lossy()))
    });
    // Straight to stdout (not captured by the test harness): the per-case lines only when
    // reporting, the summary always.
    let mut out = std::io::stdout();
    if !assert {
        let _ = writeln!(
            out,
            "# {table}: {} cases against {bin}\n# table\tindex\tsubcommand\tcase\texpected\
             \tseen\tmessage ok\tpanic\thang\tresult\twhy",
            cases.len()
        );
    }
    let mut failures = Vec::new();
    // Per subcommand: cases, passes, and how often each exit code was seen.
    let mut summary: BTreeMap<&str, (usize, usize, BTreeMap<String, usize>)> = BTreeMap::new();
    for (index, c) in cases.iter().enumerate() {
        let args: Vec<String> = c.args.iter().map(|a| fill(a)).collect();
        let ran = run(&bin, &args);
        let v = judge(c, &ran);
        let pass = v.why.is_empty();
        let entry = summary.entry(c.group.as_str()).or_default();
        entry.0 += 1;
        entry.1 += usize::from(pass);
        *entry.2.entry(v.seen.clone()).or_default() += 1;
        let yes_no = |b: bool| if b { "yes" } else { "no" };
        let row = format!(
            "{table}\t{index}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\n",
            field(&c.group),
            field(&c.name()),
            c.code,
            v.seen,
            yes_no(v.message_ok),
            yes_no(v.panicked),
            yes_no(v.hung),
            if pass { "pass" } else { "FAIL" },
            field(&v.why.join("; ")),
        );
        if !assert {
            let _ = out.write_all(row.as_bytes());
        }
        if let Some(f) = tsv.as_mut() {
            f.write_all(row.as_bytes()).unwrap();
        }
        if !pass {
            failures.push(format!(
                "`landing-gear {}`: {}\n---\n{}\n---",
                args.join(" "),
                v.why.join("; "),
                ran.text.trim()
            ));
        }
    }
    let mut report = format!("{table}: {} cases against {bin}\n", cases.len());
    for (group, (n, passed, codes)) in &summary {
        let codes: Vec<String> = codes.iter().map(|(c, k)| format!("{c}: {k}")).collect();
        report.push_str(&format!(
            "  {group:<8} {n:>3} cases, {passed:>3} pass, {:>3} fail, exit codes {}\n",
            n - passed,
            codes.join(", ")
        ));
    }
    let _ = out.write_all(report.as_bytes());
    if assert {
        assert!(
            failures.is_empty(),
            "{} of {} cases failed:\n{}",
            failures.len(),
            cases.len(),
            failures.join("\n")
        );
    }
}
