//! Shared helpers of the telemetry tests: the text form of messages used by the golden vector
//! file and the C driver, independent reference CRC/COBS, proptest strategies.
#![allow(
    dead_code,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::large_enum_variant
)]

use landing_gear_protocol::telemetry::{
    BoardDecoder, BoardFlags, BoardMessage, BoardStatus, BusChunk, HostDecoder, HostMessage,
    LedMode, RangeStatus, SensorFrame, TelemetryError, MAX_BUS_CHUNK,
};
use proptest::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A message of either direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnyMessage {
    Board(BoardMessage),
    Host(HostMessage),
}

/// What a vector line expects.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Expect {
    Message(AnyMessage),
    /// `direction` is "board" (the BoardDecoder) or "host" (the HostDecoder).
    Error {
        direction: String,
        kind: String,
    },
}

/// One line of `tests/vectors/telemetry.txt`.
#[derive(Debug, Clone)]
pub struct Vector {
    pub name: String,
    pub text: String,
    pub expect: Expect,
    pub wire: Vec<u8>,
}

pub const VECTORS: &str = include_str!("../vectors/telemetry.txt");

pub fn vectors() -> Vec<Vector> {
    VECTORS
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let mut parts = l.split('|');
            let name = parts.next().unwrap().to_string();
            let text = parts.next().unwrap().to_string();
            let wire = unhex(parts.next().unwrap());
            assert!(parts.next().is_none(), "{l}");
            let expect = match text.strip_prefix('!') {
                Some(err) => {
                    let (d, k) = err.split_once(' ').unwrap();
                    Expect::Error {
                        direction: d.to_string(),
                        kind: k.to_string(),
                    }
                }
                None => Expect::Message(parse_message(&text)),
            };
            Vector {
                name,
                text,
                expect,
                wire,
            }
        })
        .collect()
}

pub fn hex(bytes: &[u8]) -> String {
    if bytes.is_empty() {
        return "-".into();
    }
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

pub fn unhex(s: &str) -> Vec<u8> {
    if s == "-" {
        return Vec::new();
    }
    assert!(s.len().is_multiple_of(2), "odd hex {s}");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn led_name(m: LedMode) -> &'static str {
    match m {
        LedMode::Off => "off",
        LedMode::On => "on",
        LedMode::Blink => "blink",
    }
}

pub fn format_board(m: &BoardMessage) -> String {
    match m {
        BoardMessage::Sensor(s) => {
            let v: Vec<String> = [i64::from(s.board_time_us), i64::from(s.seq)]
                .into_iter()
                .chain(s.accel.iter().map(|&v| i64::from(v)))
                .chain(s.gyro.iter().map(|&v| i64::from(v)))
                .chain([i64::from(s.imu_temp)])
                .chain(s.fsr.iter().map(|&v| i64::from(v)))
                .chain([
                    i64::from(s.range_mm),
                    i64::from(s.range_status.0),
                    i64::from(s.flags.0),
                ])
                .map(|v| v.to_string())
                .collect();
            format!("sensor {}", v.join(" "))
        }
        BoardMessage::Status(s) => format!(
            "status {} {} {} {} {} {} {} {} {}",
            s.board_time_us,
            s.firmware[0],
            s.firmware[1],
            s.firmware[2],
            s.rx_dropped_bytes,
            s.rx_crc_failures,
            s.tx_overruns,
            s.bus_overruns,
            s.stream_rate_hz
        ),
        BoardMessage::FromBus(c) => format!("from_bus {}", hex(c.as_slice())),
    }
}

pub fn format_host(m: &HostMessage) -> String {
    match m {
        HostMessage::SetLed(mode) => format!("set_led {}", led_name(*mode)),
        HostMessage::SetStreamRate(hz) => format!("set_stream_rate {hz}"),
        HostMessage::Heartbeat { tick, until_us } => format!("heartbeat {tick} {until_us}"),
        HostMessage::RequestStatus => "request_status".into(),
        HostMessage::ToBus(c) => format!("to_bus {}", hex(c.as_slice())),
    }
}

pub fn format_any(m: &AnyMessage) -> String {
    match m {
        AnyMessage::Board(b) => format_board(b),
        AnyMessage::Host(h) => format_host(h),
    }
}

fn num<T: std::str::FromStr>(tok: Option<&str>) -> T
where
    T::Err: std::fmt::Debug,
{
    tok.expect("missing field").parse().expect("bad number")
}

pub fn parse_message(text: &str) -> AnyMessage {
    let mut t = text.split(' ');
    let kind = t.next().unwrap();
    let m = match kind {
        "sensor" => AnyMessage::Board(BoardMessage::Sensor(SensorFrame {
            board_time_us: num(t.next()),
            seq: num(t.next()),
            accel: [num(t.next()), num(t.next()), num(t.next())],
            gyro: [num(t.next()), num(t.next()), num(t.next())],
            imu_temp: num(t.next()),
            fsr: [num(t.next()), num(t.next()), num(t.next()), num(t.next())],
            range_mm: num(t.next()),
            range_status: RangeStatus(num(t.next())),
            flags: BoardFlags(num(t.next())),
        })),
        "status" => AnyMessage::Board(BoardMessage::Status(BoardStatus {
            board_time_us: num(t.next()),
            firmware: [num(t.next()), num(t.next()), num(t.next())],
            rx_dropped_bytes: num(t.next()),
            rx_crc_failures: num(t.next()),
            tx_overruns: num(t.next()),
            bus_overruns: num(t.next()),
            stream_rate_hz: num(t.next()),
        })),
        "from_bus" => AnyMessage::Board(BoardMessage::FromBus(chunk(&unhex(t.next().unwrap())))),
        "to_bus" => AnyMessage::Host(HostMessage::ToBus(chunk(&unhex(t.next().unwrap())))),
        "set_led" => AnyMessage::Host(HostMessage::SetLed(match t.next().unwrap() {
            "off" => LedMode::Off,
            "on" => LedMode::On,
            "blink" => LedMode::Blink,
            other => panic!("led mode {other}"),
        })),
        "set_stream_rate" => AnyMessage::Host(HostMessage::SetStreamRate(num(t.next()))),
        "heartbeat" => AnyMessage::Host(HostMessage::Heartbeat {
            tick: num(t.next()),
            until_us: num(t.next()),
        }),
        "request_status" => AnyMessage::Host(HostMessage::RequestStatus),
        other => panic!("unknown kind {other}"),
    };
    assert!(t.next().is_none(), "trailing fields in {text}");
    m
}

pub fn chunk(bytes: &[u8]) -> BusChunk {
    let (c, n) = BusChunk::from_slice(bytes);
    assert_eq!(n, bytes.len());
    c
}

/// The vector file's name for an error.
pub fn error_kind(e: &TelemetryError) -> &'static str {
    match e {
        TelemetryError::Crc { .. } => "crc",
        TelemetryError::VersionMismatch { .. } => "version",
        TelemetryError::UnknownType { .. } => "unknown_type",
        TelemetryError::BadLength { .. } => "bad_length",
        TelemetryError::BadField { .. } => "bad_field",
        TelemetryError::TooShort { .. } => "too_short",
        TelemetryError::Cobs => "cobs",
        TelemetryError::Oversize { .. } => "oversize",
        TelemetryError::InputOverflow { .. } => "input_overflow",
        TelemetryError::BufferTooSmall { .. } => "buffer_too_small",
    }
}

pub fn drain_board(d: &mut BoardDecoder) -> Vec<Result<BoardMessage, TelemetryError>> {
    std::iter::from_fn(|| d.poll()).collect()
}

pub fn drain_host(d: &mut HostDecoder) -> Vec<Result<HostMessage, TelemetryError>> {
    std::iter::from_fn(|| d.poll()).collect()
}

/// Reference CRC-16/CCITT-FALSE, bit by bit from its definition (independent of the crate).
pub fn ref_crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Reference COBS encoder (no delimiter), written from Cheshire & Baker's description.
pub fn ref_cobs(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut block: Vec<u8> = Vec::new();
    for (i, &b) in data.iter().enumerate() {
        if b == 0 {
            out.push(block.len() as u8 + 1);
            out.append(&mut block);
        } else {
            block.push(b);
            if block.len() == 254 {
                out.push(0xFF);
                out.append(&mut block);
                if i == data.len() - 1 {
                    return out;
                }
            }
        }
    }
    out.push(block.len() as u8 + 1);
    out.extend_from_slice(&block);
    out
}

/// A wire frame built from raw envelope parts with the reference CRC and COBS (lets tests
/// forge frames the encoders refuse to make: other versions, bad CRCs, odd lengths).
pub fn forge(version: u8, msg_type: u8, payload: &[u8], crc_xor: u16) -> Vec<u8> {
    let mut raw = vec![version, msg_type];
    raw.extend_from_slice(payload);
    let crc = ref_crc16(&raw) ^ crc_xor;
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut wire = ref_cobs(&raw);
    wire.push(0);
    wire
}

// ---- proptest strategies -------------------------------------------------------------

pub fn arb_chunk() -> impl Strategy<Value = BusChunk> {
    prop::collection::vec(any::<u8>(), 0..=MAX_BUS_CHUNK).prop_map(|v| chunk(&v))
}

pub fn arb_sensor() -> impl Strategy<Value = SensorFrame> {
    (
        any::<u32>(),
        any::<u16>(),
        any::<[i16; 3]>(),
        any::<[i16; 3]>(),
        any::<i16>(),
        any::<[u16; 4]>(),
        any::<u16>(),
        any::<u8>(),
        any::<u16>(),
    )
        .prop_map(
            |(board_time_us, seq, accel, gyro, imu_temp, fsr, range_mm, rs, flags)| SensorFrame {
                board_time_us,
                seq,
                accel,
                gyro,
                imu_temp,
                fsr,
                range_mm,
                range_status: RangeStatus(rs),
                flags: BoardFlags(flags),
            },
        )
}

pub fn arb_status() -> impl Strategy<Value = BoardStatus> {
    (
        any::<u32>(),
        any::<[u8; 3]>(),
        any::<[u32; 4]>(),
        any::<u16>(),
    )
        .prop_map(|(board_time_us, firmware, c, stream_rate_hz)| BoardStatus {
            board_time_us,
            firmware,
            rx_dropped_bytes: c[0],
            rx_crc_failures: c[1],
            tx_overruns: c[2],
            bus_overruns: c[3],
            stream_rate_hz,
        })
}

pub fn arb_board() -> impl Strategy<Value = BoardMessage> {
    prop_oneof![
        arb_sensor().prop_map(BoardMessage::Sensor),
        arb_status().prop_map(BoardMessage::Status),
        arb_chunk().prop_map(BoardMessage::FromBus),
    ]
}

pub fn arb_led() -> impl Strategy<Value = LedMode> {
    prop_oneof![Just(LedMode::Off), Just(LedMode::On), Just(LedMode::Blink)]
}

pub fn arb_host() -> impl Strategy<Value = HostMessage> {
    prop_oneof![
        arb_led().prop_map(HostMessage::SetLed),
        any::<u16>().prop_map(HostMessage::SetStreamRate),
        (any::<u32>(), any::<u32>())
            .prop_map(|(tick, until_us)| HostMessage::Heartbeat { tick, until_us }),
        Just(HostMessage::RequestStatus),
        arb_chunk().prop_map(HostMessage::ToBus),
    ]
}

/// A small fixed set of realistic messages for stream tests.
pub fn sample_board_messages() -> Vec<BoardMessage> {
    vectors()
        .into_iter()
        .filter_map(|v| match v.expect {
            Expect::Message(AnyMessage::Board(b)) => Some(b),
            _ => None,
        })
        .collect()
}

pub fn sample_host_messages() -> Vec<HostMessage> {
    vectors()
        .into_iter()
        .filter_map(|v| match v.expect {
            Expect::Message(AnyMessage::Host(h)) => Some(h),
            _ => None,
        })
        .collect()
}

// ---- seeded generators (rand) for the long runs ------------------------------------------

pub fn random_chunk(rng: &mut ChaCha8Rng) -> BusChunk {
    let n = if rng.gen_bool(0.2) {
        255
    } else {
        rng.gen_range(0..40)
    };
    let bytes: Vec<u8> = (0..n).map(|_| rng.gen()).collect();
    BusChunk::from_slice(&bytes).0
}

pub fn random_board(rng: &mut ChaCha8Rng) -> BoardMessage {
    match rng.gen_range(0..3) {
        0 => BoardMessage::Sensor(SensorFrame {
            board_time_us: rng.gen(),
            seq: rng.gen(),
            accel: rng.gen(),
            gyro: rng.gen(),
            imu_temp: rng.gen(),
            fsr: rng.gen(),
            range_mm: rng.gen(),
            range_status: RangeStatus(rng.gen()),
            flags: BoardFlags(rng.gen()),
        }),
        1 => BoardMessage::Status(BoardStatus {
            board_time_us: rng.gen(),
            firmware: rng.gen(),
            rx_dropped_bytes: rng.gen(),
            rx_crc_failures: rng.gen(),
            tx_overruns: rng.gen(),
            bus_overruns: rng.gen(),
            stream_rate_hz: rng.gen(),
        }),
        _ => BoardMessage::FromBus(random_chunk(rng)),
    }
}

pub fn random_host(rng: &mut ChaCha8Rng) -> HostMessage {
    match rng.gen_range(0..5) {
        0 => HostMessage::SetLed([LedMode::Off, LedMode::On, LedMode::Blink][rng.gen_range(0..3)]),
        1 => HostMessage::SetStreamRate(rng.gen()),
        2 => HostMessage::Heartbeat {
            tick: rng.gen(),
            until_us: rng.gen(),
        },
        3 => HostMessage::RequestStatus,
        _ => HostMessage::ToBus(random_chunk(rng)),
    }
}
