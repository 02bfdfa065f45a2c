//! The live view never slows the cycle: during `land --realtime --live` a client (a raw TCP
//! socket speaking just enough of the Foxglove WebSocket protocol, written here) subscribes to
//! every channel and then never reads again. The landing locks at the same simulated time as
//! the same landing in lockstep without `--live` (within three cycles), runs its cycles at the rate (wall time of the
//! run, overruns), the publisher drops nothing, and the messages dropped for the stalled client
//! are counted: in the log at the default level while it happens, in the summary, per client
//! and in total, and in the recording (`/health`: `live_client_dropped`, rising to the total).
//! No external tool: this test always runs.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn read_frame(s: &mut TcpStream) -> (u8, Vec<u8>) {
    let mut head = [0u8; 2];
    s.read_exact(&mut head).unwrap();
    let len = match head[1] & 0x7f {
        126 => {
            let mut b = [0u8; 2];
            s.read_exact(&mut b).unwrap();
            u64::from(u16::from_be_bytes(b))
        }
        127 => {
            let mut b = [0u8; 8];
            s.read_exact(&mut b).unwrap();
            u64::from_be_bytes(b)
        }
        n => u64::from(n),
    };
    assert!(head[1] & 0x80 == 0, "a server frame is never masked");
    let mut payload = vec![0u8; len as usize];
    s.read_exact(&mut payload).unwrap();
    (head[0] & 0x0f, payload)
}

/// A masked text frame, as a client must send it.
fn text_frame(text: &str) -> Vec<u8> {
    let payload = text.as_bytes();
    let mask = [0x5a, 0xc3, 0x11, 0x7e];
    let mut f = vec![0x81];
    match payload.len() {
        n if n < 126 => f.push(0x80 | n as u8),
        n if n <= 0xffff => {
            f.push(0x80 | 126);
            f.extend_from_slice(&(n as u16).to_be_bytes());
        }
        n => {
            f.push(0x80 | 127);
            f.extend_from_slice(&(n as u64).to_be_bytes());
        }
    }
    f.extend_from_slice(&mask);
    f.extend(payload.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
    f
}

/// Connects, upgrades, subscribes to every advertised channel, and returns the socket, which
/// the caller then never reads. Returns the number of channels subscribed.
fn stalled_client(url: &str) -> (TcpStream, usize) {
    let host = url.strip_prefix("ws://").unwrap();
    let mut s = TcpStream::connect(host).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET / HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    )
    .unwrap();
    let mut header = Vec::new();
    while !header.ends_with(b"\r\n\r\n") {
        let mut b = [0u8; 1];
        s.read_exact(&mut b).unwrap();
        header.push(b[0]);
    }
    let header = String::from_utf8_lossy(&header);
    assert!(header.starts_with("HTTP/1.1 101"), "{header}");
    // The daemon's five JSON channels, /tf and /scene.
    let mut channels: Vec<u64> = Vec::new();
    while channels.len() < 7 {
        let (op, payload) = read_frame(&mut s);
        if op != 1 {
            continue;
        }
        let msg: serde_json::Value = serde_json::from_slice(&payload).unwrap();
        if msg["op"] == "advertise" {
            for c in msg["channels"].as_array().unwrap() {
                channels.push(c["id"].as_u64().unwrap());
            }
        }
    }
    let subs: Vec<_> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| serde_json::json!({"id": i, "channelId": c}))
        .collect();
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": subs});
    s.write_all(&text_frame(&subscribe.to_string())).unwrap();
    (s, channels.len())
}

fn land(
    extra: &[&str],
) -> (
    serde_json::Value,
    Option<(TcpStream, usize)>,
    String,
    Duration,
) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["land", "--json", "--scenario", "flat"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut said = String::new();
    let mut client = None;
    if extra.contains(&"--live") {
        let url = loop {
            let mut line = String::new();
            assert!(
                stderr.read_line(&mut line).unwrap() > 0,
                "land ended without a live address: {said}"
            );
            said.push_str(&line);
            if let Some(u) = line.trim().strip_prefix("landing-gear: live view at ") {
                break u.to_owned();
            }
        };
        client = Some(stalled_client(&url));
    }
    let drain = std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = stderr.read_to_string(&mut rest);
        rest
    });
    let out = child.wait_with_output().unwrap();
    let elapsed = start.elapsed();
    said.push_str(&drain.join().unwrap());
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("land printed no JSON ({e}): {said}"));
    (summary, client, said, elapsed)
}

#[test]
fn a_client_that_never_reads_is_dropped_from_and_counted_and_the_cycle_keeps_time() {
    let (reference, _, _, _) = land(&[]);
    let dir = std::env::temp_dir().join(format!("live-slow-client-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let record = dir.join("landing.mcap");
    let record_arg = record.to_str().unwrap();
    let (summary, client, log, elapsed) = land(&[
        "--realtime",
        "--record",
        record_arg,
        "--live",
        "127.0.0.1:0",
    ]);
    let (_socket, subscribed) = client.unwrap();
    let live = &summary["live"];
    let cycles = summary["cycles"].as_u64().unwrap();
    let rate = summary["rate_hz"].as_f64().unwrap();
    let overruns = summary["fault_counts"]["overruns"].as_u64().unwrap();
    let lock = summary["lock_s"].as_f64().unwrap();
    let lock_ref = reference["lock_s"].as_f64().unwrap();
    let duration = summary["duration_s"].as_f64().unwrap();
    eprintln!(
        "stalled client ({subscribed} channels): live {live}; lock {lock:.3} s (lockstep without \
         --live {lock_ref:.3} s); {cycles} cycles in {duration:.2} s simulated, {:.2} s wall; \
         {overruns} overruns",
        elapsed.as_secs_f64()
    );
    assert_eq!(summary["locked"], true, "{summary}");
    // Locked on time: within three cycles of the same landing in lockstep, unwatched (real
    // time alone moves the lock by up to about two cycles: when the first sample falls).
    assert!(
        (lock - lock_ref).abs() <= 3.0 / rate,
        "lock at {lock} s, {lock_ref} s without --live"
    );
    // At the rate: the cycles fill the run, and (nearly) none overran.
    assert!(
        (cycles as f64 - duration * rate).abs() <= 2.0,
        "{cycles} cycles in {duration} s"
    );
    assert!(overruns * 100 <= cycles, "{overruns} overruns in {cycles}");
    // Nothing waited before the server; the stalled client lost messages, all counted.
    assert_eq!(live["dropped"], 0, "{live}");
    assert!(live["published"].as_u64().unwrap() >= cycles, "{live}");
    let total = live["client_dropped"].as_u64().unwrap();
    assert!(
        total > 0,
        "nothing dropped for a client that never reads: {live}"
    );
    let clients = live["clients"].as_array().unwrap();
    assert_eq!(clients.len(), 1, "{live}");
    assert_eq!(clients[0]["dropped"].as_u64().unwrap(), total, "{live}");
    // In the recording: every /health carries the counts so far; they rise to the total (the
    // last cycles' drops may come after the last /health).
    let health = health_live_counts(&record);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!health.is_empty());
    assert!(health.windows(2).all(|w| w[0].1 <= w[1].1), "{health:?}");
    assert!(health.iter().all(|h| h.0 == 0), "{health:?}");
    let recorded = health.last().unwrap().1;
    assert!(recorded > 0 && recorded <= total, "{recorded} of {total}");
    eprintln!("recorded /health: live_client_dropped {recorded} at the last cycle");
    // Said at the default log level while it happened, with the count.
    for line in log.lines().filter(|l| l.contains("live view")) {
        eprintln!("log: {line}");
    }
    assert!(
        log.contains("falls behind:") && log.contains("messages dropped for it so far"),
        "{log}"
    );
}

/// (live_dropped_records, live_client_dropped) of every `/health` message in the file.
fn health_live_counts(path: &std::path::Path) -> Vec<(u64, u64)> {
    use landing_gear::record::reader::{Item, RecordScan};
    let mut health_id = None;
    let mut out = Vec::new();
    for item in RecordScan::open(path).unwrap() {
        match item.unwrap() {
            Item::Channel(c) if c.topic == "/health" => health_id = Some(c.id),
            Item::Message(m) if Some(m.channel_id) == health_id => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                out.push((
                    v["live_dropped_records"].as_u64().unwrap(),
                    v["live_client_dropped"].as_u64().unwrap(),
                ));
            }
            _ => {}
        }
    }
    out
}
