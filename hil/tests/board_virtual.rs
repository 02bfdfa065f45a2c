//! The virtual board as a host sees it: telemetry frames, lockstep heartbeats, the Dynamixel bus in
//! both arrangements, LED and fault hooks.
#![allow(clippy::unwrap_used)] // tests may unwrap

use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::scenario::Scenario;
use landing_gear_protocol::dxl::{InstructionPacket, StatusDecoder};
use landing_gear_protocol::link::{Arrangement, Pacing};
use landing_gear_protocol::telemetry::{
    encode_host_to_vec, BoardDecoder, BoardFlags, BoardMessage, BusChunk, HostMessage, LedMode,
    SensorFrame,
};

fn board(arrangement: Arrangement) -> VirtualBoard {
    let mut scenario = Scenario::builtin("flat").unwrap();
    scenario.sensors.tof.noise_std_mm = 0.0;
    scenario.sensors.tof.noise_fraction = 0.0;
    VirtualBoard::new(&scenario, arrangement, 1).unwrap()
}

fn send(board: &mut VirtualBoard, msg: HostMessage) {
    board.handle_host_bytes(&encode_host_to_vec(&msg));
}

/// Everything the board has sent to the host since the last call, decoded.
fn received(board: &mut VirtualBoard) -> Vec<BoardMessage> {
    let mut bytes = Vec::new();
    board.poll_host_transmit(&mut bytes);
    let mut dec = BoardDecoder::new();
    dec.handle_bytes(&bytes);
    let mut out = Vec::new();
    while let Some(m) = dec.poll() {
        out.push(m.unwrap());
    }
    out
}

fn sensor_frames(msgs: &[BoardMessage]) -> Vec<SensorFrame> {
    msgs.iter()
        .filter_map(|m| match m {
            BoardMessage::Sensor(f) => Some(*f),
            _ => None,
        })
        .collect()
}

fn heartbeat(tick: u32, until_us: u32) -> HostMessage {
    HostMessage::Heartbeat { tick, until_us }
}

#[test]
fn a_lockstep_heartbeat_yields_exactly_one_frame_stamped_until_us() {
    let mut b = board(Arrangement::Split);
    b.set_pacing(Pacing::Lockstep);
    assert_eq!(b.pacing(), Pacing::Lockstep);
    send(&mut b, HostMessage::SetStreamRate(100));
    assert!(received(&mut b).is_empty(), "time does not move by itself");
    let mut last_seq = None;
    for tick in 1..=150u32 {
        let until = tick * 10_000;
        send(&mut b, heartbeat(tick, until));
        assert!(b.lockstep_pending());
        let frames = sensor_frames(&received(&mut b));
        assert!(!b.lockstep_pending());
        assert_eq!(frames.len(), 1, "tick {tick}");
        assert_eq!(frames[0].board_time_us, until);
        if let Some(prev) = last_seq {
            assert_eq!(frames[0].seq, u16::wrapping_add(prev, 1));
        }
        last_seq = Some(frames[0].seq);
        assert!(!frames[0].flags.contains(BoardFlags::WATCHDOG_EXPIRED));
        assert_eq!(b.now_us(), u64::from(until));
    }
    // A repeated (stale) heartbeat moves nothing.
    send(&mut b, heartbeat(150, 1_500_000));
    assert!(sensor_frames(&received(&mut b)).is_empty());
}

#[test]
fn status_frames_come_every_second_and_on_request() {
    let mut b = board(Arrangement::Split);
    b.advance_to(2_500_000);
    let msgs = received(&mut b);
    let status: Vec<_> = msgs
        .iter()
        .filter_map(|m| match m {
            BoardMessage::Status(s) => Some(*s),
            _ => None,
        })
        .collect();
    assert_eq!(
        status.iter().map(|s| s.board_time_us).collect::<Vec<_>>(),
        [1_000_000, 2_000_000]
    );
    assert_eq!(sensor_frames(&msgs).len(), 125, "50 Hz default rate");
    send(&mut b, HostMessage::RequestStatus);
    match received(&mut b).as_slice() {
        [BoardMessage::Status(s)] => assert_eq!(s.stream_rate_hz, 50),
        other => panic!("expected one status frame, got {other:?}"),
    }
}

#[test]
fn single_link_carries_a_ping_through_to_bus_and_from_bus() {
    let mut b = board(Arrangement::Single);
    let ping = InstructionPacket::ping(3).unwrap().to_vec().unwrap();
    let (chunk, _) = BusChunk::from_slice(&ping);
    send(&mut b, HostMessage::ToBus(chunk));
    let msgs = received(&mut b);
    let from_bus: Vec<_> = msgs
        .iter()
        .filter_map(|m| match m {
            BoardMessage::FromBus(c) => Some(c.as_slice().to_vec()),
            _ => None,
        })
        .collect();
    // e-manual PING reply shape: FF FF ID 02 ERR CHK.
    assert_eq!(from_bus, [vec![0xFF, 0xFF, 0x03, 0x02, 0x00, 0xFA]]);
    let mut out = Vec::new();
    assert_eq!(b.poll_bus_transmit(&mut out), None, "no separate bus link");
    b.advance_to(20_000);
    let frames = sensor_frames(&received(&mut b));
    assert!(frames[0].flags.contains(BoardFlags::BUS_PASSTHROUGH));
}

#[test]
fn split_bus_answers_with_the_return_delay() {
    let mut b = board(Arrangement::Split);
    b.handle_bus_bytes(&InstructionPacket::read(7, 0, 2).unwrap().to_vec().unwrap());
    let mut out = Vec::new();
    assert_eq!(b.poll_bus_transmit(&mut out), Some(500));
    let mut dec = StatusDecoder::new();
    dec.handle_bytes(&out);
    let status = dec.poll().unwrap();
    assert_eq!(
        (status.id, status.u16_at(0)),
        (7, Some(18)),
        "model number 18"
    );
    assert_eq!(b.poll_bus_transmit(&mut out), None);
    assert!(
        received(&mut b).is_empty(),
        "bus replies never go to the telemetry link"
    );
}

#[test]
fn set_led_is_reflected_in_the_flags() {
    let mut b = board(Arrangement::Split);
    let lit = |b: &mut VirtualBoard, until: u64| {
        b.advance_to(until);
        sensor_frames(&received(b))
            .iter()
            .map(|f| f.flags.contains(BoardFlags::LED_LIT))
            .collect::<Vec<_>>()
    };
    assert_eq!(lit(&mut b, 100_000), [false; 5]);
    send(&mut b, HostMessage::SetLed(LedMode::On));
    assert_eq!(b.led(), LedMode::On);
    assert_eq!(lit(&mut b, 200_000), [true; 5]);
    // Blink toggles every 150 ms from the command (thesis App. C led_blink).
    send(&mut b, HostMessage::SetLed(LedMode::Blink));
    let blink = lit(&mut b, 500_000); // frames at 220 .. 500 ms
    let expected: Vec<bool> = (0..15).map(|i| i < 7 || i == 14).collect();
    assert_eq!(blink, expected);
    send(&mut b, HostMessage::SetLed(LedMode::Off));
    assert_eq!(lit(&mut b, 540_000), [false, false]);
}

#[test]
fn the_fresh_range_is_the_height_of_the_body_bottom() {
    let mut b = board(Arrangement::Split);
    b.advance_to(100_000);
    let frames = sensor_frames(&received(&mut b));
    let fresh: Vec<_> = frames.iter().filter_map(|f| f.fresh_range_mm()).collect();
    // Measurements complete at 33, 66 and 99 ms; the frames at 40, 80 and 100 ms carry them.
    assert_eq!(fresh.len(), 3);
    let truth = b.truth();
    let bottom = truth.body_position[2] - b.plant().params().body.size[2] / 2.0;
    // The last one was measured 1 ms before the frame; the body is lowered at 0.1 m/s.
    let last = f64::from(*fresh.last().unwrap());
    assert!(
        (last - bottom * 1000.0).abs() < 1.0,
        "{last} mm vs {:.1} mm",
        bottom * 1000.0
    );
}

#[test]
fn watchdog_flag_until_the_first_heartbeat() {
    let mut b = board(Arrangement::Split);
    b.advance_to(20_000);
    assert!(sensor_frames(&received(&mut b))[0]
        .flags
        .contains(BoardFlags::WATCHDOG_EXPIRED));
    send(&mut b, heartbeat(1, 20_000));
    b.advance_to(40_000);
    let f = sensor_frames(&received(&mut b));
    assert!(!f[0].flags.contains(BoardFlags::WATCHDOG_EXPIRED));
    assert!(f[0].flags.contains(BoardFlags::IMU_OK) && f[0].flags.contains(BoardFlags::TOF_OK));
    b.advance_to(600_000);
    let f = sensor_frames(&received(&mut b));
    assert!(
        f.last()
            .unwrap()
            .flags
            .contains(BoardFlags::WATCHDOG_EXPIRED),
        "500 ms without a heartbeat"
    );
}

#[test]
fn lost_frames_show_as_sequence_gaps() {
    let mut b = board(Arrangement::Split);
    b.advance_to(40_000);
    let first = sensor_frames(&received(&mut b));
    b.drop_next_sensor_frames(2);
    b.advance_to(100_000);
    let after = sensor_frames(&received(&mut b));
    assert_eq!(first.iter().map(|f| f.seq).collect::<Vec<_>>(), [0, 1]);
    assert_eq!(after.iter().map(|f| f.seq).collect::<Vec<_>>(), [4]);
    assert_eq!(b.counters().sensor_frames_dropped, 2);
}

#[test]
fn an_absent_board_neither_sends_nor_hears() {
    let mut b = board(Arrangement::Split);
    b.set_board_present(false);
    send(&mut b, HostMessage::SetLed(LedMode::On));
    b.advance_to(100_000);
    assert!(received(&mut b).is_empty());
    assert_eq!(b.led(), LedMode::Off, "the command never arrived");
    b.set_board_present(true);
    b.advance_to(140_000);
    let f = sensor_frames(&received(&mut b));
    assert_eq!(
        f.iter().map(|f| f.seq).collect::<Vec<_>>(),
        [5, 6],
        "it kept running"
    );
}

#[test]
fn stream_rate_zero_stops_streaming() {
    let mut b = board(Arrangement::Split);
    send(&mut b, HostMessage::SetStreamRate(0));
    b.advance_to(900_000);
    assert!(sensor_frames(&received(&mut b)).is_empty());
    send(&mut b, HostMessage::SetStreamRate(200));
    assert_eq!(b.stream_rate_hz(), 200);
    b.advance_to(950_000);
    let f = sensor_frames(&received(&mut b));
    assert_eq!(f.len(), 10);
    assert_eq!(f[0].board_time_us, 905_000);
}

#[test]
fn servos_hold_the_gear_once_torque_is_enabled() {
    // Enable torque on all eight servos by broadcast; the legs then hold the flight pose in the air.
    let mut b = board(Arrangement::Split);
    let before = b.truth().joint_angles;
    b.handle_bus_bytes(
        &InstructionPacket::write(0xFE, 24, &[1])
            .unwrap()
            .to_vec()
            .unwrap(),
    );
    let mut out = Vec::new();
    assert_eq!(
        b.poll_bus_transmit(&mut out),
        None,
        "broadcast is not answered"
    );
    b.advance_to(500_000);
    let after = b.truth().joint_angles;
    for leg in 0..4 {
        for j in 0..2 {
            assert!(
                (after[leg][j] - before[leg][j]).abs() < 0.05,
                "leg {leg} joint {j} drifted"
            );
        }
    }
}
