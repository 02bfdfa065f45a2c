//! The recorded message types: one serde struct per channel, each with its JSON Schema.
//!
//! Every message carries a [`Stamp`] (flattened into the top level of its JSON object):
//! `host_time_ns`, the host's receive (or decision) time in nanoseconds, which becomes the MCAP
//! `log_time`; and `board_time_us`, the board's clock in microseconds unwrapped to 64 bits
//! (see [`BoardClockUnwrapper`]), `null` when no board sample is behind the message. MCAP's
//! `publish_time` is `board_time_us * 1000` where known, otherwise the host time.
//!
//! Index conventions (project-wide): legs 0 LF, 1 RF, 2 LB, 3 RB; servos in ID order, index
//! `i` = servo ID `i + 1` = `2 * leg + joint` with joint 0 hip, 1 knee.
//!
//! JSON has no NaN: a non-finite float is written as `null`, which every number schema admits.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::bus;
use super::schema::{array, boolean, int, nullable, number, object, one_of, string, uint};

/// The two clocks every message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Stamp {
    /// Host receive time in nanoseconds since the Unix epoch (the MCAP `log_time`).
    pub host_time_ns: u64,
    /// Board clock in microseconds, unwrapped to 64 bits; `None` where no board sample applies.
    pub board_time_us: Option<u64>,
}

impl Stamp {
    /// A stamp with both clocks.
    pub fn new(host_time_ns: u64, board_time_us: u64) -> Self {
        Self {
            host_time_ns,
            board_time_us: Some(board_time_us),
        }
    }

    /// A stamp for a host-only message (no board time applies).
    pub fn host(host_time_ns: u64) -> Self {
        Self {
            host_time_ns,
            board_time_us: None,
        }
    }

    /// The MCAP `publish_time`: the board time in nanoseconds where known, else the host time.
    pub fn publish_time_ns(&self) -> u64 {
        self.board_time_us
            .map_or(self.host_time_ns, |us| us.saturating_mul(1000))
    }
}

/// The schema properties of the flattened [`Stamp`].
fn stamp_properties() -> [(&'static str, Value); 2] {
    [
        (
            "host_time_ns",
            uint(
                u64::MAX,
                "Host receive time, ns since the Unix epoch (= MCAP log_time)",
            ),
        ),
        (
            "board_time_us",
            nullable(uint(
                u64::MAX,
                "Board clock, µs, unwrapped to 64 bits; null when not applicable",
            )),
        ),
    ]
}

/// Builds a closed object schema from the stamp properties followed by `fields`.
fn message_schema(title: &str, description: &str, fields: &[(&str, Value)]) -> Value {
    let mut all: Vec<(&str, Value)> = stamp_properties().into_iter().collect();
    all.extend(fields.iter().cloned());
    object(title, description, &all)
}

/// A message type recorded on one fixed channel.
pub trait RecordMessage: Serialize {
    /// The MCAP channel (topic) name.
    const TOPIC: &'static str;
    /// The MCAP schema name.
    const SCHEMA_NAME: &'static str;
    /// The JSON Schema (draft 2020-12) of the message's JSON encoding.
    fn schema() -> Value;
    /// The message's clocks.
    fn stamp(&self) -> Stamp;
}

macro_rules! record_message {
    ($ty:ty, $topic:expr, $name:expr) => {
        impl RecordMessage for $ty {
            const TOPIC: &'static str = $topic;
            const SCHEMA_NAME: &'static str = $name;
            fn schema() -> Value {
                <$ty>::json_schema()
            }
            fn stamp(&self) -> Stamp {
                self.stamp
            }
        }
    };
}

/// Unwraps the board's 32-bit microsecond clock (it wraps every ~71.6 min) into 64 bits.
///
/// Assumes consecutive samples are less than half a wrap (~35.8 min) apart; a sample that
/// appears to go backwards by less than that is treated as a (reordered) earlier sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BoardClockUnwrapper {
    last: Option<u64>,
}

impl BoardClockUnwrapper {
    /// A fresh unwrapper: the first sample is taken as is.
    pub fn new() -> Self {
        Self::default()
    }

    /// The 64-bit time of a raw 32-bit board timestamp.
    pub fn unwrap(&mut self, raw: u32) -> u64 {
        let t = match self.last {
            None => u64::from(raw),
            Some(last) => {
                let delta = raw.wrapping_sub(last as u32) as i32;
                last.wrapping_add_signed(i64::from(delta))
            }
        };
        match self.last {
            Some(last) if t <= last => {}
            _ => self.last = Some(t),
        }
        t
    }
}

/// `/telemetry/raw`: one sensor frame from the board, as decoded (raw chip units).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TelemetryRaw {
    /// Clocks: board time of the sample and host receive time.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Frame sequence number (wraps at 65536); gaps count lost frames.
    pub seq: u16,
    /// MPU-6050 accelerometer X, Y, Z (±2 g range: 16384 LSB/g).
    pub accel: [i16; 3],
    /// MPU-6050 gyroscope X, Y, Z (±250 °/s range: 131 LSB per °/s).
    pub gyro: [i16; 3],
    /// MPU-6050 TEMP_OUT (°C = raw / 340 + 36.53).
    pub imu_temp: i16,
    /// FSR ADC counts, leg order LF, RF, LB, RB.
    pub fsr: [u16; 4],
    /// VL53L0X range in millimetres.
    pub range_mm: u16,
    /// Range status bits (1 fresh, 2 valid, 4 timeout, 8 out of range).
    pub range_status: u8,
    /// Board flags (1 IMU ok, 2 ToF ok, 4 LED lit, 8 watchdog expired, 16 bus pass-through).
    pub flags: u16,
}

impl TelemetryRaw {
    /// Builds the record of a decoded sensor frame; `board_time_us` is the frame's unwrapped time.
    pub fn from_frame(
        frame: &landing_gear_protocol::telemetry::SensorFrame,
        board_time_us: u64,
        host_time_ns: u64,
    ) -> Self {
        Self {
            stamp: Stamp::new(host_time_ns, board_time_us),
            seq: frame.seq,
            accel: frame.accel,
            gyro: frame.gyro,
            imu_temp: frame.imu_temp,
            fsr: frame.fsr,
            range_mm: frame.range_mm,
            range_status: frame.range_status.0,
            flags: frame.flags.0,
        }
    }

    /// True when the range reading is flagged valid.
    pub fn range_valid(&self) -> bool {
        self.range_status & landing_gear_protocol::telemetry::RangeStatus::VALID != 0
    }

    fn json_schema() -> Value {
        let i16s = |d| int(i16::MIN.into(), i16::MAX.into(), d);
        message_schema(
            "TelemetryRaw",
            "One decoded board sensor frame in raw chip units",
            &[
                (
                    "seq",
                    uint(u16::MAX.into(), "Frame sequence number (wraps)"),
                ),
                (
                    "accel",
                    array(i16s("LSB, 16384 per g"), 3, "Accelerometer X, Y, Z"),
                ),
                (
                    "gyro",
                    array(i16s("LSB, 131 per °/s"), 3, "Gyroscope X, Y, Z"),
                ),
                ("imu_temp", i16s("MPU-6050 TEMP_OUT: °C = raw/340 + 36.53")),
                (
                    "fsr",
                    array(
                        uint(u16::MAX.into(), "ADC counts"),
                        4,
                        "FSR readings LF, RF, LB, RB",
                    ),
                ),
                (
                    "range_mm",
                    uint(u16::MAX.into(), "Time-of-flight range, mm"),
                ),
                (
                    "range_status",
                    uint(
                        u8::MAX.into(),
                        "Bits: 1 fresh, 2 valid, 4 timeout, 8 out of range",
                    ),
                ),
                (
                    "flags",
                    uint(
                        u16::MAX.into(),
                        "Bits: 1 IMU ok, 2 ToF ok, 4 LED lit, 8 watchdog expired, 16 pass-through",
                    ),
                ),
            ],
        )
    }
}
record_message!(TelemetryRaw, "/telemetry/raw", "landing_gear.TelemetryRaw");

/// `/estimate`: attitude and filtered sensors, as the controller sees them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Estimate {
    /// Clocks: board time of the sample the estimate is based on, host time of the estimate.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Roll, rad (positive raises the left side).
    pub roll_rad: f64,
    /// Pitch, rad (positive lowers the nose).
    pub pitch_rad: f64,
    /// Low-pass filtered FSR readings (ADC counts), LF, RF, LB, RB.
    pub fsr_filtered: [f64; 4],
    /// Filtered range, mm; `None` while no valid reading has been seen.
    pub range_filtered_mm: Option<f64>,
}

impl Estimate {
    fn json_schema() -> Value {
        message_schema(
            "Estimate",
            "Estimated attitude and filtered sensor readings",
            &[
                (
                    "roll_rad",
                    number("Roll, rad; positive raises the left side"),
                ),
                ("pitch_rad", number("Pitch, rad; positive lowers the nose")),
                (
                    "fsr_filtered",
                    array(number("ADC counts"), 4, "Filtered FSR LF, RF, LB, RB"),
                ),
                (
                    "range_filtered_mm",
                    nullable(number("Filtered range, mm; null before a valid reading")),
                ),
            ],
        )
    }
}
record_message!(Estimate, "/estimate", "landing_gear.Estimate");

/// The landing controller's stage, recorded as the controller names it: the recording's stage
/// type is [`crate::controller::Stage`] itself, written as the snake_case of its variant names
/// ([`Stage::NAMES`]).
pub use crate::controller::Stage;

impl Stage {
    /// The JSON names of all stages, in the controller's order (Flight, Approach, Landing1,
    /// Landing2, Locked).
    pub const NAMES: [&'static str; 5] = ["flight", "approach", "landing1", "landing2", "locked"];

    /// All stages, in the order of [`NAMES`](Self::NAMES).
    pub const ALL: [Stage; 5] = [
        Stage::Flight,
        Stage::Approach,
        Stage::Landing1,
        Stage::Landing2,
        Stage::Locked,
    ];

    /// The JSON name of the stage (one of [`NAMES`](Self::NAMES)).
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Flight => "flight",
            Stage::Approach => "approach",
            Stage::Landing1 => "landing1",
            Stage::Landing2 => "landing2",
            Stage::Locked => "locked",
        }
    }

    /// The stage with JSON name `name`.
    pub fn from_name(name: &str) -> Option<Stage> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Serde for a [`Stage`] field by its JSON name ([`Stage::name`]). The controller's own serde
/// derive is not used for recordings, so the recorded names are fixed here, next to the schema.
mod stage_name {
    use serde::de::Error as _;
    use serde::{Deserialize, Deserializer, Serializer};

    use super::Stage;

    pub fn serialize<S: Serializer>(stage: &Stage, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(stage.name())
    }

    /// Also reads the names recordings used before the recorder wrote the controller's own
    /// (`armed`, `touchdown`, `leveling`), so `plot` and `replay` still open older files.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Stage, D::Error> {
        let name = String::deserialize(d)?;
        let legacy = match name.as_str() {
            "armed" => Some(Stage::Approach),
            "touchdown" => Some(Stage::Landing1),
            "leveling" => Some(Stage::Landing2),
            _ => None,
        };
        Stage::from_name(&name)
            .or(legacy)
            .ok_or_else(|| D::Error::unknown_variant(&name, &Stage::NAMES))
    }
}

/// Landing LED state as commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Led {
    /// Off.
    #[default]
    Off,
    /// Lit (landing finished).
    On,
    /// Blinking (landing in progress).
    Blink,
}

/// `/controller/state`: the controller's state and outputs after one step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ControllerState {
    /// Clocks: board time of the measurement the step used, host time of the step.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Current stage.
    #[serde(with = "stage_name")]
    pub stage: Stage,
    /// Per leg: has touched down in this landing (latched).
    pub touched: [bool; 4],
    /// Per leg: FSR currently above the contact threshold.
    pub contact: [bool; 4],
    /// Per leg: accumulated hip-foot adjustment Δz_hf, m (thesis eq. 7.2).
    pub leg_adjust_m: [f64; 4],
    /// Per leg: this step's force-controller increment, m.
    pub force_output_m: [f64; 4],
    /// This step's roll-controller increment, m.
    pub roll_output_m: f64,
    /// This step's pitch-controller increment, m.
    pub pitch_output_m: f64,
    /// Landing LED command.
    pub led: Led,
}

impl ControllerState {
    fn json_schema() -> Value {
        message_schema(
            "ControllerState",
            "Landing controller stage, contacts and outputs after one step",
            &[
                (
                    "stage",
                    one_of(&Stage::NAMES, "Controller stage (thesis Figure 6-5)"),
                ),
                (
                    "touched",
                    array(boolean("Latched touchdown"), 4, "Per leg LF, RF, LB, RB"),
                ),
                (
                    "contact",
                    array(
                        boolean("FSR above threshold now"),
                        4,
                        "Per leg LF, RF, LB, RB",
                    ),
                ),
                (
                    "leg_adjust_m",
                    array(number("m"), 4, "Accumulated hip-foot adjustment per leg"),
                ),
                (
                    "force_output_m",
                    array(
                        number("m"),
                        4,
                        "Force-controller increment per leg this step",
                    ),
                ),
                (
                    "roll_output_m",
                    number("Roll-controller increment this step, m"),
                ),
                (
                    "pitch_output_m",
                    number("Pitch-controller increment this step, m"),
                ),
                (
                    "led",
                    one_of(&["off", "on", "blink"], "Landing LED command"),
                ),
            ],
        )
    }
}
record_message!(
    ControllerState,
    "/controller/state",
    "landing_gear.ControllerState"
);

/// `/goals`: goal positions sent to the eight servos (after the joint-limit clamp).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Goals {
    /// Clocks: host time the goals were sent; board time of the step's measurement.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Goal positions, ticks 0..1023, servo ID order 1..8.
    pub ticks: [u16; 8],
    /// The same goals as servo angles, rad (thesis eq. 4.7).
    pub rad: [f64; 8],
}

impl Goals {
    fn json_schema() -> Value {
        message_schema(
            "Goals",
            "Goal positions sent to the servos, in ID order 1..8",
            &[
                (
                    "ticks",
                    array(uint(1023, "ticks"), 8, "Goal position per servo ID 1..8"),
                ),
                (
                    "rad",
                    array(number("rad"), 8, "Goal angle per servo ID 1..8 (eq. 4.7)"),
                ),
            ],
        )
    }
}
record_message!(Goals, "/goals", "landing_gear.Goals");

/// `/present`: present positions read back from the servos and the leg heights they imply.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Present {
    /// Clocks: host time of the read; board time when a sample anchors the cycle.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Present positions, ticks, servo ID order 1..8.
    pub ticks: [u16; 8],
    /// Bit `i` set: servo ID `i + 1` answered this cycle; a clear bit means its values are the
    /// previous reading.
    pub read_mask: u8,
    /// Present joint angles, rad, servo ID order 1..8.
    pub rad: [f64; 8],
    /// Per leg: vertical hip-to-foot distance from the encoders, m, positive with the foot
    /// below the hip (the negated `y` of the firmware's leg plane).
    pub hip_foot_m: [f64; 4],
}

impl Present {
    fn json_schema() -> Value {
        message_schema(
            "Present",
            "Present positions read from the servos and hip-foot heights from the encoders",
            &[
                (
                    "ticks",
                    array(uint(1023, "ticks"), 8, "Present position per servo ID 1..8"),
                ),
                (
                    "read_mask",
                    uint(255, "Bit i: servo ID i+1 answered this cycle"),
                ),
                (
                    "rad",
                    array(number("rad"), 8, "Present angle per servo ID 1..8"),
                ),
                (
                    "hip_foot_m",
                    array(
                        number("m, foot below hip positive"),
                        4,
                        "Hip-foot z-distance per leg LF, RF, LB, RB",
                    ),
                ),
            ],
        )
    }
}
record_message!(Present, "/present", "landing_gear.Present");

/// Direction of a Dynamixel packet on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BusDir {
    /// Host to servos (instruction packet).
    Tx,
    /// Servos to host (status packet, or whatever bytes arrived).
    Rx,
}

/// `/bus`: one Dynamixel packet (or a run of unparseable bytes) in either direction.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BusPacket {
    /// Clocks: host time the bytes were written or received; board time where known.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Direction.
    pub dir: BusDir,
    /// The bytes as upper-case hex pairs separated by spaces (`FF FF 01 05 03 0C 64 AA DC`).
    pub hex: String,
    /// Servo ID in the packet, when it parsed far enough to have one.
    pub id: Option<u8>,
    /// Whether the checksum matched; `None` when the bytes are not a whole packet.
    pub checksum_ok: Option<bool>,
    /// Human-readable decoding, e.g. `WRITE id=1 @30 [00 02] (u16 512)`.
    pub summary: String,
}

impl BusPacket {
    /// Builds the record of `bytes` seen on the bus, decoding a one-line summary.
    pub fn new(stamp: Stamp, dir: BusDir, bytes: &[u8]) -> Self {
        let decoded = bus::summarize(dir, bytes);
        Self {
            stamp,
            dir,
            hex: bus::hex(bytes),
            id: decoded.id,
            checksum_ok: decoded.checksum_ok,
            summary: decoded.summary,
        }
    }

    fn json_schema() -> Value {
        message_schema(
            "BusPacket",
            "One Dynamixel Protocol 1.0 packet on the servo bus",
            &[
                (
                    "dir",
                    one_of(&["tx", "rx"], "tx: host to servos; rx: servos to host"),
                ),
                (
                    "hex",
                    string("Packet bytes as hex pairs separated by spaces"),
                ),
                ("id", nullable(uint(255, "Servo ID in the packet"))),
                (
                    "checksum_ok",
                    nullable(boolean("Checksum matched; null when not a whole packet")),
                ),
                ("summary", string("Decoded one-line summary")),
            ],
        )
    }
}
record_message!(BusPacket, "/bus", "landing_gear.BusPacket");

/// What an [`Event`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// One leg touched down (`leg` set).
    Touchdown,
    /// The last leg touched down: all four are down.
    AllDown,
    /// The landing finished and the servo positions were locked.
    Lock,
    /// The controller went back to its initial conditions.
    Reset,
    /// A servo fault other than an alarm: missed reads or out of its limits (`servo_id` set
    /// where the daemon named the servo; text says which).
    Fault,
    /// A servo reported error bits (`servo_id`, `bits` set). With `bits` 0 and no `servo_id`:
    /// every alarm has cleared.
    Alarm,
    /// Telemetry stopped arriving.
    TelemetrySilent,
    /// Telemetry resumed.
    TelemetryBack,
    /// A faulted servo answers again, in its limits, without alarm (`servo_id` set).
    ServoBack,
    /// The legs began to hold at their last known positions.
    Hold,
    /// Every hold cause cleared: control resumed.
    Resume,
    /// The estimated attitude passed 45°: the legs hold.
    Tipped,
    /// A leg sat at its stroke limit while the body was not level (`leg` set).
    LegSaturated,
    /// Real-time cycles overran their period; the missed ticks were skipped.
    Overrun,
    /// The controller entered a new stage (text says which).
    Stage,
}

impl EventKind {
    /// The JSON names of all kinds.
    pub const NAMES: [&'static str; 15] = [
        "touchdown",
        "all_down",
        "lock",
        "reset",
        "fault",
        "alarm",
        "telemetry_silent",
        "telemetry_back",
        "servo_back",
        "hold",
        "resume",
        "tipped",
        "leg_saturated",
        "overrun",
        "stage",
    ];
}

/// Leg names in index order.
pub const LEG_NAMES: [&str; 4] = ["LF", "RF", "LB", "RB"];

/// `/events`: discrete events of a test.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Event {
    /// Clocks: host time of the event; board time of the sample that caused it, if any.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// What happened.
    pub kind: EventKind,
    /// The leg concerned (touchdown, leg_saturated), index 0..3.
    pub leg: Option<u8>,
    /// The servo concerned (alarm, fault, servo_back).
    pub servo_id: Option<u8>,
    /// Servo error bits (alarm).
    pub bits: Option<u8>,
    /// Human-readable description.
    pub text: String,
}

impl Event {
    /// An event with no leg/servo fields.
    pub fn new(stamp: Stamp, kind: EventKind, text: impl Into<String>) -> Self {
        Self {
            stamp,
            kind,
            leg: None,
            servo_id: None,
            bits: None,
            text: text.into(),
        }
    }

    /// Leg `leg` (0 LF, 1 RF, 2 LB, 3 RB) touched down.
    pub fn touchdown(stamp: Stamp, leg: u8) -> Self {
        let name = LEG_NAMES.get(usize::from(leg)).copied().unwrap_or("?");
        Self {
            leg: Some(leg),
            ..Self::new(stamp, EventKind::Touchdown, format!("touchdown {name}"))
        }
    }

    /// Servo `servo_id` reported error `bits` (Protocol 1.0 status error byte).
    pub fn alarm(stamp: Stamp, servo_id: u8, bits: u8) -> Self {
        let text = format!(
            "alarm id={servo_id} bits=0x{bits:02X} ({})",
            bus::error_bits_text(bits)
        );
        Self {
            servo_id: Some(servo_id),
            bits: Some(bits),
            ..Self::new(stamp, EventKind::Alarm, text)
        }
    }

    fn json_schema() -> Value {
        message_schema(
            "Event",
            "A discrete event of the test",
            &[
                ("kind", one_of(&EventKind::NAMES, "Event kind")),
                (
                    "leg",
                    nullable(uint(
                        3,
                        "Leg index 0 LF, 1 RF, 2 LB, 3 RB (touchdown, leg_saturated)",
                    )),
                ),
                (
                    "servo_id",
                    nullable(uint(253, "Servo ID (alarm, fault, servo_back)")),
                ),
                ("bits", nullable(uint(255, "Servo error bits (alarm)"))),
                ("text", string("Human-readable description")),
            ],
        )
    }
}
record_message!(Event, "/events", "landing_gear.Event");

/// `/health`: link health counters, cumulative since the start of the test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LinkHealth {
    /// Clocks: host time of the snapshot; board time of the last board status, if any.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Sensor frames received.
    pub telemetry_frames: u64,
    /// Sensor frames missing (sequence gaps).
    pub telemetry_lost_frames: u64,
    /// Telemetry frames rejected (bad CRC, framing or version).
    pub telemetry_bad_frames: u64,
    /// Telemetry bytes discarded while resynchronising.
    pub telemetry_dropped_bytes: u64,
    /// Instruction packets sent on the servo bus.
    pub bus_requests: u64,
    /// Status packets received.
    pub bus_replies: u64,
    /// Requests that timed out without a reply.
    pub bus_timeouts: u64,
    /// Replies rejected (bad checksum, wrong ID, malformed).
    pub bus_bad_replies: u64,
    /// Requests retried.
    pub bus_retries: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// Real-time ticks skipped because a cycle overran its period.
    pub cycle_overruns: u64,
    /// Records (cycles, events) the recorder dropped so far because its writer fell behind;
    /// the final count is in the `recorder` metadata. 0 in files from before the field existed.
    #[serde(default)]
    pub recorder_dropped_records: u64,
    /// Bus packets the recorder dropped so far because its writer fell behind (likewise).
    #[serde(default)]
    pub recorder_dropped_bus_packets: u64,
    /// `--live`: records dropped before the live server so far (its publisher's queue full);
    /// null without `--live` and in files from before the field existed.
    #[serde(default)]
    pub live_dropped_records: Option<u64>,
    /// `--live`: messages dropped so far for live clients that fell behind, all clients
    /// together (per client: the summary and the log); null without `--live`.
    #[serde(default)]
    pub live_client_dropped: Option<u64>,
    /// Board-reported bytes dropped from the host link (last board status).
    pub board_rx_dropped_bytes: Option<u32>,
    /// Board-reported host frames with a bad CRC (last board status).
    pub board_rx_crc_failures: Option<u32>,
    /// Board-reported transmit-buffer overruns (last board status).
    pub board_tx_overruns: Option<u32>,
    /// Board-reported pass-through bus overruns (last board status).
    pub board_bus_overruns: Option<u32>,
}

impl LinkHealth {
    fn json_schema() -> Value {
        let count = |d| uint(u64::MAX, d);
        let board = |d| nullable(uint(u32::MAX.into(), d));
        message_schema(
            "LinkHealth",
            "Cumulative link health counters",
            &[
                ("telemetry_frames", count("Sensor frames received")),
                (
                    "telemetry_lost_frames",
                    count("Sensor frames missing (sequence gaps)"),
                ),
                ("telemetry_bad_frames", count("Telemetry frames rejected")),
                (
                    "telemetry_dropped_bytes",
                    count("Telemetry bytes discarded"),
                ),
                ("bus_requests", count("Instruction packets sent")),
                ("bus_replies", count("Status packets received")),
                ("bus_timeouts", count("Requests without a reply in time")),
                ("bus_bad_replies", count("Replies rejected")),
                ("bus_retries", count("Requests retried")),
                ("cycles", count("Control cycles run")),
                (
                    "cycle_overruns",
                    count("Real-time ticks skipped because a cycle overran its period"),
                ),
                (
                    "recorder_dropped_records",
                    count("Cycle and event records the recorder dropped so far (writer behind)"),
                ),
                (
                    "recorder_dropped_bus_packets",
                    count("Bus packets the recorder dropped so far (writer behind)"),
                ),
                (
                    "live_dropped_records",
                    nullable(count(
                        "--live: records dropped before the live server so far; null without --live",
                    )),
                ),
                (
                    "live_client_dropped",
                    nullable(count(
                        "--live: messages dropped for slow live clients so far; null without --live",
                    )),
                ),
                (
                    "board_rx_dropped_bytes",
                    board("Board: bytes dropped from the host link"),
                ),
                (
                    "board_rx_crc_failures",
                    board("Board: host frames with a bad CRC"),
                ),
                (
                    "board_tx_overruns",
                    board("Board: transmit buffer overruns"),
                ),
                (
                    "board_bus_overruns",
                    board("Board: bus pass-through overruns"),
                ),
            ],
        )
    }
}
record_message!(LinkHealth, "/health", "landing_gear.LinkHealth");

/// `/sim/truth`: the simulated plant's ground truth (simulator runs only).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SimTruth {
    /// Clocks: plant time as the board time, host time of the record.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// Centre of mass in the world frame, m (z up).
    pub com_m: [f64; 3],
    /// Centre-of-mass velocity in the world frame, m/s.
    pub vel_m_s: [f64; 3],
    /// Body roll, pitch, yaw (ZYX), rad.
    pub rpy_rad: [f64; 3],
    /// Feet positions in the world frame, m, legs LF, RF, LB, RB.
    pub feet_m: [[f64; 3]; 4],
    /// Normal contact force per foot, N.
    pub normal_force_n: [f64; 4],
    /// Tangential speed of each foot while in contact (slip), m/s; 0 when not in contact.
    pub slip_m_s: [f64; 4],
    /// The body (not a foot) touches the ground.
    pub body_contact: bool,
    /// Tension of the pulley rope, N.
    pub rope_tension_n: f64,
}

impl SimTruth {
    fn json_schema() -> Value {
        let vec3 = |d| array(number(d), 3, d);
        message_schema(
            "SimTruth",
            "Simulated plant ground truth",
            &[
                ("com_m", vec3("Centre of mass, world frame, m")),
                ("vel_m_s", vec3("Centre-of-mass velocity, world frame, m/s")),
                ("rpy_rad", vec3("Roll, pitch, yaw (ZYX), rad")),
                (
                    "feet_m",
                    array(
                        vec3("Foot position, world frame, m"),
                        4,
                        "Feet LF, RF, LB, RB",
                    ),
                ),
                (
                    "normal_force_n",
                    array(number("N"), 4, "Normal force per foot"),
                ),
                (
                    "slip_m_s",
                    array(number("m/s"), 4, "Tangential foot speed in contact"),
                ),
                ("body_contact", boolean("The body touches the ground")),
                ("rope_tension_n", number("Pulley rope tension, N")),
            ],
        )
    }
}
record_message!(SimTruth, "/sim/truth", "landing_gear.SimTruth");

/// One channel's fixed description.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelSpec {
    /// Topic name.
    pub topic: &'static str,
    /// Schema name.
    pub schema_name: &'static str,
    /// JSON Schema.
    pub schema: Value,
}

fn spec<M: RecordMessage>() -> ChannelSpec {
    ChannelSpec {
        topic: M::TOPIC,
        schema_name: M::SCHEMA_NAME,
        schema: M::schema(),
    }
}

/// Every channel a recording may contain, in documentation order.
pub fn channels() -> Vec<ChannelSpec> {
    vec![
        spec::<TelemetryRaw>(),
        spec::<Estimate>(),
        spec::<ControllerState>(),
        spec::<Goals>(),
        spec::<Present>(),
        spec::<BusPacket>(),
        spec::<Event>(),
        spec::<LinkHealth>(),
        spec::<SimTruth>(),
    ]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn board_clock_unwraps_across_the_32_bit_wrap() {
        let mut u = BoardClockUnwrapper::new();
        assert_eq!(u.unwrap(u32::MAX - 10), u64::from(u32::MAX - 10));
        assert_eq!(u.unwrap(5), (1u64 << 32) + 5);
        // A slightly reordered earlier sample maps before, not a wrap later.
        assert_eq!(u.unwrap(u32::MAX - 2), u64::from(u32::MAX - 2));
        assert_eq!(u.unwrap(100), (1u64 << 32) + 100);
    }

    #[test]
    fn publish_time_is_board_time_in_ns_where_known() {
        assert_eq!(Stamp::new(7, 3).publish_time_ns(), 3000);
        assert_eq!(Stamp::host(7).publish_time_ns(), 7);
    }
}
