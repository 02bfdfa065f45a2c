//! The C board library (protocol/c) against the Rust codec, both directions.
//!
//! Compiles `protocol/c/lg_telemetry.c` with the test driver `protocol/c/test/interop.c` using
//! the host's gcc (strict warnings, -Werror) into Cargo's per-test temporary directory, then:
//! C encodes the golden messages (and random ones) -> compared byte for byte with the vectors
//! and the Rust encoder, decoded by Rust; Rust encodes frames and mutated streams -> C decodes
//! them -> its results and counters must equal the Rust decoders'.
//! If gcc is not installed the tests say so and skip, except under CI (`CI=1`), where they fail
//! (`tests/external_tool/mod.rs` at the workspace root decides).
#![allow(clippy::unwrap_used)]

#[path = "../../tests/external_tool/mod.rs"]
mod external_tool;
mod telemetry_common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use landing_gear_protocol::telemetry::{
    decode_board_frame, decode_host_frame, encode_board_to_vec, encode_host_to_vec, BoardDecoder,
    HostDecoder, TelemetryStats,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use telemetry_common::*;

const CFLAGS: &[&str] = &[
    "-std=c99",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Wconversion",
    "-Wshadow",
    "-Werror",
];

fn c_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("c")
}

/// Builds the driver once per test binary; `None` (with a message) when gcc is missing.
fn driver() -> Option<&'static Path> {
    static DRIVER: OnceLock<Option<PathBuf>> = OnceLock::new();
    DRIVER
        .get_or_init(|| {
            if !external_tool::available(
                "c_interop",
                "gcc",
                "apt-get install gcc",
                &["gcc", "--version"],
            ) {
                return None;
            }
            let out_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("lg_telemetry_interop");
            std::fs::create_dir_all(&out_dir).unwrap();
            let exe = out_dir.join("interop");
            let c = c_dir();
            let output = Command::new("gcc")
                .args(CFLAGS)
                .arg("-I")
                .arg(&c)
                .arg(c.join("lg_telemetry.c"))
                .arg(c.join("test").join("interop.c"))
                .arg("-o")
                .arg(&exe)
                .output()
                .unwrap();
            assert!(
                output.status.success(),
                "gcc failed:\n{}",
                String::from_utf8_lossy(&output.stderr)
            );
            Some(exe)
        })
        .as_deref()
}

fn run(exe: &Path, args: &[&str], stdin: &str) -> String {
    let mut child = Command::new(exe)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut pipe = child.stdin.take().unwrap();
    let input = stdin.to_owned();
    // Write from a thread so a large output cannot deadlock against a full stdin pipe.
    let writer = std::thread::spawn(move || pipe.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(
        out.status.success(),
        "driver {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn c_encodes_the_golden_messages_exactly() {
    let Some(exe) = driver() else { return };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/vectors/telemetry.txt");
    let out = run(exe, &["encode", path.to_str().unwrap()], "");
    let produced: Vec<(String, Vec<u8>)> = out
        .lines()
        .map(|l| {
            let (name, hex) = l.split_once('|').unwrap();
            assert!(!hex.starts_with('!'), "C refused {name}: {hex}");
            (name.to_string(), unhex(hex))
        })
        .collect();
    let expected: Vec<Vector> = vectors()
        .into_iter()
        .filter(|v| matches!(v.expect, Expect::Message(_)))
        .collect();
    assert_eq!(produced.len(), expected.len());
    for ((name, wire), v) in produced.iter().zip(&expected) {
        assert_eq!(name, &v.name);
        assert_eq!(
            hex(wire),
            hex(&v.wire),
            "{name}: C bytes differ from the golden vector"
        );
        // ... and the Rust decoder reads the C bytes back as the same message.
        let Expect::Message(m) = v.expect else {
            unreachable!()
        };
        let decoded = match m {
            AnyMessage::Board(_) => AnyMessage::Board(decode_board_frame(wire).unwrap()),
            AnyMessage::Host(_) => AnyMessage::Host(decode_host_frame(wire).unwrap()),
        };
        assert_eq!(decoded, m, "{name}");
    }
}

#[test]
fn c_encodes_random_messages_like_rust() {
    let Some(exe) = driver() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(0xC0DE);
    let mut file = String::new();
    let mut expected = Vec::new();
    for i in 0..1000 {
        let (text, wire) = if i % 2 == 0 {
            let m = random_board(&mut rng);
            (format_board(&m), encode_board_to_vec(&m))
        } else {
            let m = random_host(&mut rng);
            (format_host(&m), encode_host_to_vec(&m))
        };
        file.push_str(&format!("random_{i}|{text}|-\n"));
        expected.push(format!("random_{i}|{}", hex(&wire)));
    }
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("lg_telemetry_random_vectors.txt");
    std::fs::write(&path, file).unwrap();
    let out = run(exe, &["encode", path.to_str().unwrap()], "");
    let got: Vec<&str> = out.lines().collect();
    assert_eq!(got.len(), expected.len());
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!(g, e);
    }
}

/// What the C driver prints for the same input lines, computed with the Rust decoders.
fn rust_decode(lines: &[(bool, Vec<u8>)]) -> String {
    let mut board = BoardDecoder::new();
    let mut host = HostDecoder::new();
    let mut out = String::new();
    for (is_board, bytes) in lines {
        if *is_board {
            board.handle_bytes(bytes);
            for r in drain_board(&mut board) {
                out += &match r {
                    Ok(m) => format!("board {}\n", format_board(&m)),
                    Err(e) => format!("board !{}\n", error_kind(&e)),
                };
            }
        } else {
            host.handle_bytes(bytes);
            for r in drain_host(&mut host) {
                out += &match r {
                    Ok(m) => format!("host {}\n", format_host(&m)),
                    Err(e) => format!("host !{}\n", error_kind(&e)),
                };
            }
        }
    }
    let stats = |dir: &str, s: TelemetryStats| {
        format!(
            "stats {dir} {} {} {} {} {} {} {} {}\n",
            s.bytes_in,
            s.dropped_bytes,
            s.frames,
            s.frame_bytes,
            s.crc_failures,
            s.version_mismatches,
            s.oversize,
            s.malformed
        )
    };
    out += &stats("board", board.stats());
    out += &stats("host", host.stats());
    out
}

fn c_decode(exe: &Path, lines: &[(bool, Vec<u8>)]) -> String {
    let input: String = lines
        .iter()
        .map(|(b, bytes)| format!("{} {}\n", if *b { "board" } else { "host" }, hex(bytes)))
        .collect();
    run(exe, &["decode"], &input)
}

fn assert_same_output(c: &str, rust: &str) {
    let (c, r): (Vec<&str>, Vec<&str>) = (c.lines().collect(), rust.lines().collect());
    for (i, (a, b)) in c.iter().zip(&r).enumerate() {
        assert_eq!(a, b, "line {i}: C vs Rust");
    }
    assert_eq!(
        c.len(),
        r.len(),
        "C and Rust yielded a different number of results"
    );
}

#[test]
fn c_decodes_the_golden_vectors_like_rust() {
    let Some(exe) = driver() else { return };
    let lines: Vec<(bool, Vec<u8>)> = vectors()
        .into_iter()
        .map(|v| {
            let is_board = match &v.expect {
                Expect::Message(AnyMessage::Board(_)) => true,
                Expect::Message(AnyMessage::Host(_)) => false,
                Expect::Error { direction, .. } => direction == "board",
            };
            (is_board, v.wire)
        })
        .collect();
    let c = c_decode(exe, &lines);
    assert_same_output(&c, &rust_decode(&lines));
    // And each line is what the vector file says.
    let mut results = c.lines();
    for v in vectors() {
        let line = results.next().unwrap();
        let (_, what) = line.split_once(' ').unwrap();
        let expected = match &v.expect {
            Expect::Error { kind, .. } => format!("!{kind}"),
            Expect::Message(_) => v.text.clone(),
        };
        assert_eq!(what, expected, "{}", v.name);
    }
}

#[test]
fn c_decodes_rust_frames_and_mutated_streams_like_rust() {
    let Some(exe) = driver() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(0x1D7E_C0DE);
    let mut lines = Vec::new();
    for i in 0..3000 {
        let is_board = rng.gen_bool(0.5);
        let mut stream = Vec::new();
        for _ in 0..rng.gen_range(1..4) {
            if is_board {
                stream.extend(encode_board_to_vec(&random_board(&mut rng)));
            } else {
                stream.extend(encode_host_to_vec(&random_host(&mut rng)));
            }
        }
        // A third of the streams are damaged: flips, zeros, insertions, deletions, noise.
        if i % 3 == 0 && !stream.is_empty() {
            for _ in 0..rng.gen_range(1..4) {
                let p = rng.gen_range(0..stream.len());
                match rng.gen_range(0..5) {
                    0 => stream[p] ^= 1 << rng.gen_range(0..8),
                    1 => stream[p] = 0,
                    2 => {
                        stream.remove(p);
                    }
                    3 => stream.insert(p, rng.gen()),
                    _ => {
                        let tail = stream.split_off(p);
                        let noise = rng.gen_range(0..400);
                        stream.extend((0..noise).map(|_| rng.gen_range(1..=255u8)));
                        stream.extend(tail);
                    }
                }
                if stream.is_empty() {
                    break;
                }
            }
        }
        // Random chunking into lines: partial frames span lines.
        let mut pos = 0;
        while pos < stream.len() {
            let n = rng.gen_range(1..=stream.len() - pos);
            lines.push((is_board, stream[pos..pos + n].to_vec()));
            pos += n;
        }
    }
    let c = c_decode(exe, &lines);
    let r = rust_decode(&lines);
    assert_same_output(&c, &r);
    assert!(r.lines().count() > 3000);
    for kind in ["!crc", "!cobs", "!oversize"] {
        assert!(
            r.contains(kind),
            "the damaged streams never produced {kind}"
        );
    }
}
