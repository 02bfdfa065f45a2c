//! The real `VirtualBoard` behind the serving loop: lockstep heartbeats yield exactly one sensor
//! frame stamped with the heartbeat's time, the bus answers with the e-manual's bytes in both
//! arrangements, a lockstep run is byte-for-byte reproducible, and servo faults reach the servos.
#![allow(clippy::unwrap_used)] // tests may unwrap

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::faults::FaultConfig;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_memory, MemoryLink, ServeConfig, SimHandle};
use landing_gear_protocol::link::{Arrangement, Pacing};
use landing_gear_protocol::telemetry::{
    encode_host_to_vec, BoardDecoder, BoardMessage, BusChunk, HostMessage,
};

const WAIT: Duration = Duration::from_secs(10);
/// e-manual, Protocol 1.0: PING ID 1 and its error-free status packet.
const PING_1: [u8; 6] = [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB];
const STATUS_1: [u8; 6] = [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC];

fn ping(id: u8) -> [u8; 6] {
    [0xFF, 0xFF, id, 0x02, 0x01, !(id.wrapping_add(3))]
}

fn board(arrangement: Arrangement) -> (VirtualBoard, ServeConfig) {
    let scenario = Scenario::builtin("flat").unwrap();
    let board = VirtualBoard::new(&scenario, arrangement, 7).unwrap();
    let mut config = ServeConfig::for_scenario(&scenario, Pacing::Lockstep, 7);
    config.end_us = None;
    (board, config)
}

/// Reads board messages from `link` until `want` says stop (bounded by WAIT).
fn read_messages(
    link: &mut MemoryLink,
    dec: &mut BoardDecoder,
    mut want: impl FnMut(&BoardMessage) -> bool,
) -> Vec<BoardMessage> {
    link.set_read_timeout(Some(WAIT));
    let deadline = Instant::now() + WAIT;
    let mut got = Vec::new();
    let mut buf = [0u8; 512];
    loop {
        while let Some(m) = dec.poll() {
            let m = m.unwrap();
            let done = want(&m);
            got.push(m);
            if done {
                return got;
            }
        }
        assert!(Instant::now() < deadline, "timed out; got {got:?}");
        let n = link.read(&mut buf).unwrap();
        assert!(n > 0, "link closed");
        dec.handle_bytes(&buf[..n]);
    }
}

fn send(link: &mut MemoryLink, msg: HostMessage) {
    link.write_all(&encode_host_to_vec(&msg)).unwrap();
}

/// A lockstep session at 100 Hz: heartbeats and the sensor frames they release.
fn lockstep_session(sim: &SimHandle<VirtualBoard>, tel: &mut MemoryLink, cycles: u32) -> Vec<u8> {
    let mut dec = BoardDecoder::new();
    let t0 = sim.with_board(|b| b.board_time_us());
    send(tel, HostMessage::SetStreamRate(100));
    let mut stamps = Vec::new();
    for tick in 1..=cycles {
        let until = t0.wrapping_add(tick * 10_000);
        send(
            tel,
            HostMessage::Heartbeat {
                tick,
                until_us: until,
            },
        );
        let msgs = read_messages(tel, &mut dec, |m| matches!(m, BoardMessage::Sensor(_)));
        let sensors: Vec<_> = msgs
            .iter()
            .filter_map(|m| match m {
                BoardMessage::Sensor(f) => Some(*f),
                _ => None,
            })
            .collect();
        assert_eq!(sensors.len(), 1);
        assert_eq!(
            sensors[0].board_time_us, until,
            "the frame is stamped with the heartbeat's time"
        );
        stamps.extend_from_slice(
            &sensors[0]
                .accel
                .map(|a| a as u16)
                .map(u16::to_le_bytes)
                .concat(),
        );
        stamps.extend_from_slice(&sensors[0].fsr.map(u16::to_le_bytes).concat());
    }
    assert_eq!(sim.now_us(), u64::from(cycles) * 10_000);
    stamps
}

#[test]
fn lockstep_heartbeat_releases_exactly_one_frame_stamped_with_its_time() {
    let (b, config) = board(Arrangement::Split);
    let (sim, mut host) = start_memory(b, &config).unwrap();
    let tel = host.telemetry.as_mut().unwrap();
    lockstep_session(&sim, tel, 30);
    // Nothing arrives between heartbeats: time stands still.
    std::thread::sleep(Duration::from_millis(30));
    assert_eq!(sim.now_us(), 300_000);
}

#[test]
fn lockstep_runs_are_reproducible_for_a_seed() {
    let run = || {
        let (b, config) = board(Arrangement::Split);
        let (sim, mut host) = start_memory(b, &config).unwrap();
        let out = lockstep_session(&sim, host.telemetry.as_mut().unwrap(), 50);
        (out, sim.truth().com_position)
    };
    assert_eq!(run(), run());
}

#[test]
fn bus_answers_a_ping_with_the_manuals_status_packet() {
    let (b, config) = board(Arrangement::Split);
    let (_sim, mut host) = start_memory(b, &config).unwrap();
    let bus = host.bus.as_mut().unwrap();
    bus.set_read_timeout(Some(WAIT));
    bus.write_all(&PING_1).unwrap();
    let mut reply = [0u8; 6];
    bus.read_exact(&mut reply).unwrap();
    assert_eq!(reply, STATUS_1);
}

#[test]
fn single_link_carries_the_bus_inside_telemetry_frames() {
    let (b, config) = board(Arrangement::Single);
    let (_sim, mut host) = start_memory(b, &config).unwrap();
    let link = host.single.as_mut().unwrap();
    let (chunk, _) = BusChunk::from_slice(&PING_1);
    send(link, HostMessage::ToBus(chunk));
    let mut dec = BoardDecoder::new();
    let msgs = read_messages(link, &mut dec, |m| matches!(m, BoardMessage::FromBus(_)));
    match msgs.last() {
        Some(BoardMessage::FromBus(c)) => assert_eq!(c.as_slice(), STATUS_1),
        other => panic!("{other:?}"),
    }
}

#[test]
fn realtime_board_streams_without_heartbeats() {
    let (b, mut config) = board(Arrangement::Split);
    config.pacing = Pacing::Realtime;
    let (sim, mut host) = start_memory(b, &config).unwrap();
    let mut dec = BoardDecoder::new();
    let mut frames = 0;
    read_messages(host.telemetry.as_mut().unwrap(), &mut dec, |m| {
        frames += matches!(m, BoardMessage::Sensor(_)) as u32;
        frames == 3
    });
    assert!(sim.now_us() > 0);
}

#[test]
fn silent_and_overloaded_servos_as_configured() {
    let (b, mut config) = board(Arrangement::Split);
    config.faults = FaultConfig::from_spec("silent=3,overload=5").unwrap();
    let (sim, mut host) = start_memory(b, &config).unwrap();
    // Overload is detected as the servo steps: let the plant run one heartbeat first.
    send(
        host.telemetry.as_mut().unwrap(),
        HostMessage::Heartbeat {
            tick: 1,
            until_us: sim.with_board(|b| b.board_time_us()).wrapping_add(10_000),
        },
    );
    let deadline = Instant::now() + WAIT;
    while sim.now_us() < 10_000 {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(1));
    }
    let bus = host.bus.as_mut().unwrap();
    bus.set_read_timeout(Some(WAIT));
    // ID 3 stays silent: the first (and only) reply is ID 1's.
    bus.write_all(&ping(3)).unwrap();
    bus.write_all(&ping(1)).unwrap();
    let mut reply = [0u8; 6];
    bus.read_exact(&mut reply).unwrap();
    assert_eq!(reply, STATUS_1);
    // ID 5 answers with the overload bit (0x20) set.
    bus.write_all(&ping(5)).unwrap();
    bus.read_exact(&mut reply).unwrap();
    assert_eq!(reply[2], 5);
    assert_eq!(reply[4] & 0x20, 0x20, "status {reply:02X?}");
}

#[test]
fn a_flapping_board_comes_back_in_lockstep() {
    // While the board is away the host's heartbeats still move the world on (the plant does not
    // wait for a USB cable), so the outage ends at its simulated time and frames resume.
    let (b, mut config) = board(Arrangement::Split);
    config.faults = FaultConfig::from_spec("board_flap=50ms/30ms").unwrap();
    let (sim, mut host) = start_memory(b, &config).unwrap();
    let tel = host.telemetry.as_mut().unwrap();
    let t0 = sim.with_board(|b| b.board_time_us());
    send(tel, HostMessage::SetStreamRate(100));
    for tick in 1..=12u32 {
        let until = t0.wrapping_add(tick * 10_000);
        send(
            tel,
            HostMessage::Heartbeat {
                tick,
                until_us: until,
            },
        );
        let deadline = Instant::now() + WAIT;
        while sim.now_us() < u64::from(tick) * 10_000 {
            assert!(
                Instant::now() < deadline,
                "lockstep time stuck at {} us during the outage",
                sim.now_us()
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    assert!(sim.with_board(|b| b.board_present()), "back after 80 ms");
}
