//! How the emulated servos frame the master's bytes, as an AX-18A does: once `FF FF ID LEN` is
//! seen the servo waits for all LEN bytes; a packet whose checksum then fails is dropped whole
//! (a retry swallowed inside it included, no rescan for an embedded header); a partial packet is
//! given up only after 100 ms of board time without a byte, and in lockstep board time moves only
//! on the host's heartbeats.
#![allow(clippy::unwrap_used)] // tests may unwrap

use std::io::{ErrorKind, Read, Write};
use std::time::{Duration, Instant};

use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_memory, ServeConfig};
use landing_gear_hil::servo::{ServoBus, ServoParams};
use landing_gear_protocol::ax18::units;
use landing_gear_protocol::dxl::checksum;
use landing_gear_protocol::link::{Arrangement, Pacing};
use landing_gear_protocol::telemetry::{encode_host_to_vec, HostMessage};

/// PING to ID 1 and its answer (e-manual Protocol 1.0 example).
const PING: [u8; 6] = [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB];
const PONG: [u8; 6] = [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC];

/// The PING with its LEN corrupted to `len`: the servo now waits for `len` bytes after it.
fn ping_with_len(len: u8) -> [u8; 6] {
    let mut p = PING;
    p[3] = len;
    p
}

fn bus() -> ServoBus {
    let t = units::ticks_to_rad;
    let pose = [
        [t(819), t(205)],
        [t(205), t(819)],
        [t(819), t(205)],
        [t(205), t(819)],
    ];
    ServoBus::prototype(&ServoParams::default(), &pose)
}

fn replies(bus: &mut ServoBus, bytes: &[u8]) -> Vec<Vec<u8>> {
    bus.handle_bytes(bytes);
    let mut out = Vec::new();
    loop {
        let mut r = Vec::new();
        if bus.poll_transmit(&mut r).is_none() {
            return out;
        }
        out.push(r);
    }
}

fn assert_bytes_accounted(bus: &ServoBus) {
    let s = bus.decoder_stats();
    assert_eq!(
        s.bytes_in,
        s.packet_bytes + s.dropped_bytes + bus.decoder_buffered() as u64,
        "{s:?}"
    );
}

#[test]
fn a_bad_checksum_drops_the_whole_packet_and_the_retry_swallowed_inside_it() {
    let mut bus = bus();
    // LEN 0x0A: the servo takes the 8 bytes after the corrupted PING as its body, i.e. the whole
    // retry and the first two bytes of the one after.
    let mut stream = ping_with_len(0x0A).to_vec();
    stream.extend_from_slice(&PING);
    stream.extend_from_slice(&PING);
    // Precondition: those 14 bytes do not happen to have a valid checksum.
    assert_ne!(checksum(&stream[2..13]), stream[13]);
    assert!(
        replies(&mut bus, &stream).is_empty(),
        "neither the retry inside the bogus packet nor the one it cut is answered"
    );
    let s = bus.decoder_stats();
    assert_eq!(s.checksum_failures, 1, "{s:?}");
    assert_eq!(
        s.dropped_bytes, 18,
        "the 14-byte packet and the rest of the cut PING"
    );
    assert_eq!(bus.decoder_buffered(), 0);
    assert_eq!(bus.stats().packets, 0);
    assert_bytes_accounted(&bus);
    // No gap needed: the bogus packet is over, the next request is heard.
    assert_eq!(replies(&mut bus, &PING), [PONG.to_vec()]);
    assert_bytes_accounted(&bus);
}

#[test]
fn header_rules_shift_over_ff_runs_and_reject_impossible_headers() {
    let mut bus = bus();
    // A run of FF: the header is the last two.
    let mut s = vec![0xFF, 0xFF, 0xFF, 0xFF];
    s.extend_from_slice(&PING[2..]);
    assert_eq!(replies(&mut bus, &s), [PONG.to_vec()]);
    // A LEN below 2 is rejected before the servo commits: the PING right after it is found.
    let stream = [&[0xFF, 0xFF, 0x01, 0x01][..], &PING[..]].concat();
    assert_eq!(replies(&mut bus, &stream), [PONG.to_vec()]);
    // Garbage between packets is skipped.
    let stream = [
        &[0x00, 0x12, 0xFF, 0x34][..],
        &PING[..],
        &[0xAA][..],
        &PING[..],
    ]
    .concat();
    assert_eq!(replies(&mut bus, &stream).len(), 2);
    assert_eq!(bus.decoder_stats().checksum_failures, 0);
    assert_bytes_accounted(&bus);
}

#[test]
fn framing_does_not_depend_on_chunking() {
    let read = {
        let body = [0x07, 0x04, 0x02, 0x24, 0x02];
        let mut p = vec![0xFF, 0xFF];
        p.extend_from_slice(&body);
        p.push(checksum(&body));
        p
    };
    let stream: Vec<u8> = [
        &[0x55, 0xFF][..],
        &PING,
        &ping_with_len(0x0A),
        &PING,
        &PING,
        &[0xFF, 0xFF, 0xFF],
        &PING[2..],
        &read,
        &[0xFF, 0xFF, 0x01, 0x01],
        &PING,
    ]
    .concat();
    let mut reference = bus();
    let expected = replies(&mut reference, &stream);
    assert_eq!(expected.len(), 4, "{expected:02X?}");
    let reference_stats = reference.decoder_stats();
    for split in 1..stream.len() {
        let mut b = bus();
        let mut got = replies(&mut b, &stream[..split]);
        got.extend(replies(&mut b, &stream[split..]));
        assert_eq!(got, expected, "split at {split}");
        assert_eq!(b.decoder_stats(), reference_stats, "split at {split}");
    }
    let mut b = bus();
    let got: Vec<_> = stream.iter().flat_map(|&x| replies(&mut b, &[x])).collect();
    assert_eq!(got, expected, "byte by byte");
}

fn board() -> VirtualBoard {
    let scenario = Scenario::builtin("flat").unwrap();
    VirtualBoard::new(&scenario, Arrangement::Split, 1).unwrap()
}

fn bus_replies(board: &mut VirtualBoard, bytes: &[u8]) -> Vec<u8> {
    board.handle_bus_bytes(bytes);
    let mut out = Vec::new();
    while board.poll_bus_transmit(&mut out).is_some() {}
    out
}

#[test]
fn a_corrupted_len_swallows_requests_until_100ms_of_board_time_without_a_byte() {
    let mut b = board();
    b.advance_to(10_000);
    // LEN 0xFF: the servo waits for 255 bytes after it.
    assert!(bus_replies(&mut b, &ping_with_len(0xFF)).is_empty());
    assert!(bus_replies(&mut b, &PING).is_empty(), "swallowed at once");
    b.advance_to(60_000);
    assert!(
        bus_replies(&mut b, &PING).is_empty(),
        "50 ms later: still swallowed"
    );
    b.advance_to(159_000);
    assert!(
        bus_replies(&mut b, &PING).is_empty(),
        "99 ms without a byte is not enough"
    );
    assert_eq!(b.servos().decoder_buffered(), 24);
    b.advance_to(260_000);
    assert_eq!(
        bus_replies(&mut b, &PING),
        PONG,
        "after 101 ms without a byte the partial packet is dropped and the request is heard"
    );
    assert_eq!(b.servos().decoder_buffered(), 0);
    assert_eq!(b.servos().decoder_stats().dropped_bytes, 24);
}

fn heartbeat(board: &mut VirtualBoard, tick: u32, until_us: u32) {
    board.handle_host_bytes(&encode_host_to_vec(&HostMessage::Heartbeat {
        tick,
        until_us,
    }));
}

#[test]
fn in_lockstep_only_heartbeats_move_the_gap_that_unsticks_a_servo() {
    let mut b = board();
    b.set_pacing(Pacing::Lockstep);
    heartbeat(&mut b, 1, 10_000);
    assert!(bus_replies(&mut b, &ping_with_len(0xFF)).is_empty());
    // Board time stands still between heartbeats, however many requests come.
    for _ in 0..10 {
        assert!(bus_replies(&mut b, &PING).is_empty());
    }
    assert_eq!(b.now_us(), 10_000);
    heartbeat(&mut b, 2, 100_000);
    assert!(bus_replies(&mut b, &PING).is_empty(), "90 ms: still stuck");
    heartbeat(&mut b, 3, 250_000);
    assert_eq!(bus_replies(&mut b, &PING), PONG, "150 ms later: heard");
}

#[test]
fn served_in_lockstep_wall_clock_time_does_not_unstick_a_servo() {
    let config = ServeConfig {
        pacing: Pacing::Lockstep,
        ..ServeConfig::default()
    };
    let (sim, mut host) = start_memory(board(), &config).unwrap();
    let mut bus = host.bus.take().unwrap();
    let mut tel = host.telemetry.take().unwrap();
    bus.write_all(&ping_with_len(0xFF)).unwrap();
    // Far more than 100 ms of wall-clock time, without a heartbeat.
    std::thread::sleep(Duration::from_millis(150));
    bus.write_all(&PING).unwrap();
    bus.set_read_timeout(Some(Duration::from_millis(200)));
    let mut buf = [0u8; 6];
    let err = bus.read_exact(&mut buf).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::TimedOut, "no reply: still swallowed");
    assert_eq!(sim.now_us(), 0);

    // A heartbeat moves board time by 150 ms; the next request is heard.
    tel.write_all(&encode_host_to_vec(&HostMessage::Heartbeat {
        tick: 1,
        until_us: 150_000,
    }))
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    while sim.now_us() < 150_000 {
        assert!(Instant::now() < deadline, "the heartbeat was not served");
        std::thread::sleep(Duration::from_millis(1));
    }
    bus.write_all(&PING).unwrap();
    bus.set_read_timeout(Some(Duration::from_secs(5)));
    bus.read_exact(&mut buf).unwrap();
    assert_eq!(buf, PONG);
}
