//! Loader robustness: random mutations of the shipped files under `config/` fed to the
//! daemon-config, plant-parameter and scenario loaders. Each must come back as an error or a
//! valid value, never a panic; a valid scenario must also build its plant, and a value that
//! loads respects the bounds the loaders document (the bus baud rate in the AX-18A table, the
//! plant step within 10 µs..10 ms, a run of at most an hour).
//!
//! The normal run tries a few thousand cases; the long run (CI, release) tries 10^5 or more:
//! `cargo test --release --test config_fuzz -- --ignored` (`LG_FUZZ_CASES=N` changes the
//! count). The mutations come from a fixed-seed generator, so a failure names its case number
//! and reproduces.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::panic::{catch_unwind, AssertUnwindSafe};

use landing_gear::config::DaemonConfig;
use landing_gear_hil::plant::PlantParams;
use landing_gear_hil::scenario::{Scenario, MAX_DURATION_S};
use landing_gear_protocol::ax18::units::ax18_baud_code;

/// The shipped files, by loader.
const DAEMON: [(&str, &str); 2] = [
    (
        "config/prototype.toml",
        include_str!("../config/prototype.toml"),
    ),
    ("config/sim.toml", include_str!("../config/sim.toml")),
];
const PLANT: [(&str, &str); 2] = [
    (
        "config/plant/thesis.toml",
        include_str!("../config/plant/thesis.toml"),
    ),
    (
        "config/plant/prototype.toml",
        include_str!("../config/plant/prototype.toml"),
    ),
];
const SCENARIO: [(&str, &str); 3] = [
    (
        "config/scenarios/flat.toml",
        include_str!("../config/scenarios/flat.toml"),
    ),
    (
        "config/scenarios/slope20.toml",
        include_str!("../config/scenarios/slope20.toml"),
    ),
    (
        "config/scenarios/steps12.toml",
        include_str!("../config/scenarios/steps12.toml"),
    ),
];

/// splitmix64: small, fixed, good enough to pick mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Values that probe the bounds and the types of a field.
const VALUES: [&str; 26] = [
    "0",
    "-1",
    "1",
    "255",
    "256",
    "65536",
    "4294967296",
    "18446744073709551616",
    "-9223372036854775809",
    "1e308",
    "-1e308",
    "1e-300",
    "nan",
    "inf",
    "-inf",
    "0.5",
    "-0.0",
    "\"x\"",
    "\"\"",
    "true",
    "[]",
    "[1, 2]",
    "{ a = 1 }",
    "1979-05-27",
    "[[0, 0], [0, 0]]",
    "\"\u{00e9}\u{1F600}\"",
];

/// Fragments of TOML syntax, to insert anywhere.
const FRAGMENTS: [&str; 16] = [
    "[",
    "]",
    "[[",
    "]]",
    "=",
    "\"",
    "'",
    "#",
    "\n",
    ".",
    ",",
    "{",
    "}",
    "\n[servos\n",
    "\nx = 1\n",
    "\u{0}",
];

/// One random edit of `text`.
fn mutate_once(rng: &mut Rng, text: &mut String) {
    let bytes = text.len();
    // Positions on character boundaries only: the loaders take &str.
    let at = |rng: &mut Rng, text: &str| {
        let mut i = rng.below(text.len() + 1);
        while !text.is_char_boundary(i) {
            i -= 1;
        }
        i
    };
    match rng.below(8) {
        // Replace the value of a random assignment line.
        0 | 1 => {
            let lines: Vec<&str> = text.lines().collect();
            let candidates: Vec<usize> = (0..lines.len())
                .filter(|&i| lines[i].contains('=') && !lines[i].trim_start().starts_with('#'))
                .collect();
            if candidates.is_empty() {
                return;
            }
            let i = *rng.pick(&candidates);
            let key = lines[i].split('=').next().unwrap_or("");
            let replaced = format!("{key}= {}", rng.pick(&VALUES[..]));
            let mut out: Vec<String> = lines.iter().map(|l| (*l).to_owned()).collect();
            out[i] = replaced;
            *text = out.join("\n");
        }
        // Replace one number inside a line (array elements included).
        2 => {
            let digits: Vec<usize> = text
                .char_indices()
                .filter(|(_, c)| c.is_ascii_digit())
                .map(|(i, _)| i)
                .collect();
            if digits.is_empty() {
                return;
            }
            let start = *rng.pick(&digits);
            let end = text[start..]
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '.' || c == '_'))
                .map_or(text.len(), |n| start + n);
            let v = *rng.pick(&VALUES[..]);
            text.replace_range(start..end, v);
        }
        // Delete a span.
        3 => {
            let a = at(rng, text);
            let len = 1 + rng.below(40);
            let mut b = (a + len).min(text.len());
            while !text.is_char_boundary(b) {
                b += 1;
            }
            text.replace_range(a..b, "");
        }
        // Insert a syntax fragment.
        4 => {
            let a = at(rng, text);
            let f = *rng.pick(&FRAGMENTS[..]);
            text.insert_str(a, f);
        }
        // Duplicate or drop a line.
        5 => {
            let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
            if lines.is_empty() {
                return;
            }
            let i = rng.below(lines.len());
            if rng.below(2) == 0 {
                let l = lines[i].clone();
                lines.insert(i, l);
            } else {
                lines.remove(i);
            }
            *text = lines.join("\n");
        }
        // Truncate.
        6 => {
            let a = at(rng, text);
            text.truncate(a);
        }
        // Flip a byte to another ASCII character.
        _ => {
            if bytes == 0 {
                return;
            }
            let a = at(rng, text);
            if a < text.len() {
                let c = text[a..].chars().next().map_or(1, char::len_utf8);
                let new = char::from(b' ' + (rng.below(95) as u8));
                text.replace_range(a..a + c, &new.to_string());
            }
        }
    }
}

/// Loads `text` with loader `kind`: `Err(())` refused, `Ok(None)` loaded within its bounds,
/// `Ok(Some(what))` loaded with `what` outside them.
fn load(kind: usize, text: &str, file: &str) -> Result<Option<String>, ()> {
    match kind {
        0 => {
            let c = DaemonConfig::from_toml_str(text, file).map_err(|_| ())?;
            Ok(ax18_baud_code(c.link.baud)
                .is_none()
                .then(|| format!("link.baud {}", c.link.baud)))
        }
        1 => {
            let p = PlantParams::from_toml_str(text, file).map_err(|_| ())?;
            Ok((!(1e-5..=0.01).contains(&p.dt)).then(|| format!("dt {}", p.dt)))
        }
        _ => {
            let s = Scenario::from_toml_str(text, file).map_err(|_| ())?;
            // A scenario that loads must also give its plant (or a clean error).
            s.build_plant().map_err(|_| ())?;
            Ok((s.run.duration_s > MAX_DURATION_S)
                .then(|| format!("run.duration_s {}", s.run.duration_s)))
        }
    }
}

/// Tallies of one run.
#[derive(Debug, Default)]
struct Tally {
    ok: usize,
    errors: usize,
}

/// Runs `cases` mutated inputs through the three loaders; panics (failing the test) with the
/// case number and the input on the first loader panic.
fn fuzz(cases: usize, seed: u64) -> Tally {
    let mut rng = Rng(seed);
    let mut tally = Tally::default();
    for case in 0..cases {
        let kind = rng.below(3);
        let (file, original) = match kind {
            0 => *rng.pick(&DAEMON),
            1 => *rng.pick(&PLANT),
            _ => *rng.pick(&SCENARIO),
        };
        let mut text = original.to_owned();
        for _ in 0..1 + rng.below(4) {
            mutate_once(&mut rng, &mut text);
        }
        let outcome = catch_unwind(AssertUnwindSafe(|| load(kind, &text, file)));
        match outcome {
            Ok(Ok(None)) => tally.ok += 1,
            Ok(Ok(Some(bound))) => {
                panic!("case {case} (seed {seed}, {file}) loaded {bound}, out of bounds:\n{text}")
            }
            Ok(Err(())) => tally.errors += 1,
            Err(_) => panic!("case {case} (seed {seed}, {file}) panicked on:\n{text}"),
        }
    }
    tally
}

#[test]
fn mutated_config_files_load_or_fail_cleanly() {
    let t = fuzz(3_000, 1);
    // Both outcomes occur: the mutations are neither all fatal nor all harmless.
    assert!(t.ok > 100 && t.errors > 100, "{t:?}");
}

/// The long run for CI: `cargo test --release --test config_fuzz -- --ignored`.
#[test]
#[ignore = "10^5 cases: run in release with --ignored"]
fn mutated_config_files_load_or_fail_cleanly_long() {
    let cases = std::env::var("LG_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    let t = fuzz(cases, 0x5EED_0009);
    assert_eq!(t.ok + t.errors, cases);
    let mut err = std::io::stderr();
    let _ = std::io::Write::write_all(
        &mut err,
        format!(
            "{cases} mutated config files: {} loaded, {} refused, 0 panics\n",
            t.ok, t.errors
        )
        .as_bytes(),
    );
}
