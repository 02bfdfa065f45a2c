//! `landing-gear replay`: re-run a recording against the simulated servos, or against today's
//! controller.
//!
//! * `--against sim`: the recorded `/goals` stream is played to the simulated prototype (a
//!   [`VirtualBoard`] on ptys, in lockstep) at its recorded times (a lockstep recording's
//!   virtual host time is the simulator's clock; any other recording's board time is mapped
//!   onto the simulator's first period): the start-up holds the legs where they are as the
//!   daemon's does, then for each recorded cycle the simulator is advanced to that time (a
//!   heartbeat, waiting at most [`LOCKSTEP_FRAME_WAIT`] for its sensor frame),
//!   any Moving Speed change recorded on `/bus` in that cycle is written, the goals go out as
//!   one SYNC_WRITE of [`ClampedGoals`](crate::safety::ClampedGoals) (the configured
//!   [`JointLimits::clamp`](crate::safety::JointLimits::clamp)), and the Present Positions are
//!   read back through the wire, as the daemon did. It decides nothing itself: holds are in the
//!   recorded goals. The report gives, per joint, the max and mean |recorded - simulated|
//!   present ticks.
//! * `--controller`: the recording is fed to a fresh [`CycleCore`] (the daemon's one copy of
//!   the cycle policy) built from the recorded configuration, in virtual time (the recorded
//!   cycle times): each cycle's sensor sample goes to [`CycleCore::handle_sample`], what each
//!   servo answered (`/present` and its read mask, the alarm bits and unanswered reads from
//!   `/bus`) to [`CycleCore::handle_reads`]. The planned goals, holds included, are compared
//!   with the recorded `/goals`, and the first cycle that differs is reported.
//!
//! `/bus` packets are decoded with the protocol crate's decoders and the AX-18A control table
//! ([`reg`]). A packet belongs to the last cycle that started at or before it; packets stamped
//! before the first cycle are start-up traffic (older recorders also stamped the lockstep
//! shutdown at the origin) and belong to no cycle.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{self, PtyLinks, ServeConfig};
use landing_gear_protocol::ax18::reg;
use landing_gear_protocol::dxl::{
    ErrorBits, Instruction, InstructionDecoder, StatusDecoder, SyncWriteEntry, MAX_PACKET_LEN,
};
use landing_gear_protocol::link::{Arrangement, Pacing};
use landing_gear_protocol::telemetry::{BoardFlags, LedMode, RangeStatus, SensorFrame};
use serde::Serialize;

use super::daemon_recorder::{META_HOST_ORIGIN_NS, META_PACING, META_SCENARIO_NAME, META_SEED};
use super::messages::{
    BusDir, BusPacket, Event, Goals, Present, RecordMessage, SimTruth, Stamp, TelemetryRaw,
};
use super::reader::{Catalog, Item, RecordScan};
use super::recorder::{Recorder, RecorderOptions, TestInfo, METADATA_CONFIG, METADATA_TEST};
use super::RecordError;
use crate::bus::{BusError, DxlMaster, MasterConfig};
use crate::config::{ConfigError, DaemonConfig, SERVO_COUNT};
use crate::controller::ticks_to_angle;
use crate::cycle::{CycleCore, CycleError, FaultCounts, ServoRead};
use crate::daemon::LOCKSTEP_FRAME_WAIT;
use crate::health::LinkHealth;
use crate::telemetry_client::{SensorSample, TelemetryClient, TelemetryClientError};
use crate::transport::{open_serial, TransportError};

/// Reply-timeout padding against the lockstep simulator, as the daemon's: no simulated time
/// passes while the replay waits, so this only bounds what a reply lost on the wire costs.
const LOCKSTEP_TIMEOUT_PADDING: Duration = Duration::from_millis(40);
/// How the recorder marks stale bus input the master threw away (not a reply it took).
const DISCARDED_PREFIX: &str = "discarded";

/// Errors of `replay`.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading the recording (or writing `-o`) failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The recording lacks what the replay needs.
    #[error("{path}: {reason}")]
    Recording {
        /// The recording.
        path: PathBuf,
        /// What is missing or wrong.
        reason: String,
    },
    /// Bad usage.
    #[error("{0}")]
    Usage(String),
    /// The recorded configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The cycle core could not be built from the recorded configuration.
    #[error(transparent)]
    Core(#[from] CycleError),
    /// The scenario could not be loaded.
    #[error(transparent)]
    Scenario(#[from] landing_gear_hil::scenario::ScenarioError),
    /// The simulator could not start.
    #[error("simulator: {0}")]
    Sim(String),
    /// A simulator pty could not be opened.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The simulated servo bus failed.
    #[error("servo bus: {0}")]
    Bus(#[from] BusError),
    /// The simulated telemetry link failed.
    #[error("telemetry: {0}")]
    Telemetry(#[from] TelemetryClientError),
    /// Writing the report failed.
    #[error("writing the report: {0}")]
    Output(#[source] std::io::Error),
}

impl ReplayError {
    /// The process exit code (the CLI contract): 2 for a bad argument, recording, configuration
    /// or scenario; 3 when the simulator, its ptys or the links over them fail.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Record(e) => e.exit_code(),
            Self::Recording { .. }
            | Self::Usage(_)
            | Self::Config(_)
            | Self::Core(_)
            | Self::Scenario(_)
            | Self::Output(_) => 2,
            Self::Sim(_) | Self::Transport(_) | Self::Bus(_) | Self::Telemetry(_) => 3,
        }
    }
}

/// What to replay against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReplayTarget {
    /// The simulated servos (and plant) of the simulator.
    Sim,
}

/// Arguments of `landing-gear replay`.
#[derive(Debug, Clone, clap::Args)]
#[command(group(clap::ArgGroup::new("mode").required(true).args(["against", "controller"])))]
pub struct ReplayArgs {
    /// The recording.
    pub input: PathBuf,
    /// Play the recorded goals to the simulated servos and compare their encoder readings.
    #[arg(long, value_enum)]
    pub against: Option<ReplayTarget>,
    /// Feed the recorded telemetry to today's controller and compare its goals.
    #[arg(long)]
    pub controller: bool,
    /// Scenario for `--against sim` (default: the recording's own, else flat).
    #[arg(long, value_name = "NAME|FILE", requires = "against")]
    pub scenario: Option<String>,
    /// Record the replay to this MCAP file (`--against sim`).
    #[arg(
        short = 'o',
        long = "output",
        value_name = "OUT.mcap",
        requires = "against"
    )]
    pub output: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// One recorded control cycle, gathered by host time.
#[derive(Debug, Clone, Default)]
pub struct RecordedCycle {
    /// Host time of the cycle, ns (as recorded).
    pub host_time_ns: u64,
    /// The sensor frame the cycle used.
    pub telemetry: Option<TelemetryRaw>,
    /// The goals sent.
    pub goals: Option<Goals>,
    /// The present positions read.
    pub present: Option<Present>,
    /// Moving Speed SYNC_WRITEs of the cycle (from `/bus`): (servo ID, speed) per entry.
    pub speed_writes: Vec<Vec<(u8, u16)>>,
    /// Servo IDs sent a Present Position READ in the cycle (from `/bus`), retries included.
    pub position_reads: Vec<u8>,
    /// Alarm bits of each Present Position reply in the cycle (from `/bus`): (servo ID, bits),
    /// in wire order.
    pub reply_alarms: Vec<(u8, ErrorBits)>,
}

impl RecordedCycle {
    /// What each servo answered in this cycle, in servo index order, as the daemon handed it to
    /// its core: `Position` where the read mask says it answered (with the alarm bits of its
    /// last reply), `Missed` where a READ went out but no answer was taken, `NotAttempted`
    /// otherwise. Without `/bus` (`bus_recorded` false) an unanswered servo counts as not asked.
    pub fn servo_reads(
        &self,
        ids: &[u8; SERVO_COUNT],
        bus_recorded: bool,
    ) -> [ServoRead; SERVO_COUNT] {
        let Some(present) = &self.present else {
            return [ServoRead::NotAttempted; SERVO_COUNT];
        };
        std::array::from_fn(|i| {
            let id = ids[i];
            if present.read_mask & (1 << i) != 0 {
                let alarms = self
                    .reply_alarms
                    .iter()
                    .rev()
                    .find(|(r, _)| *r == id)
                    .map_or(ErrorBits::NONE, |(_, bits)| *bits);
                ServoRead::Position {
                    ticks: present.ticks[i],
                    alarms,
                }
            } else if bus_recorded && self.position_reads.contains(&id) {
                ServoRead::Missed
            } else {
                ServoRead::NotAttempted
            }
        })
    }
}

/// A recording loaded for replay.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// The `test` metadata.
    pub test: BTreeMap<String, String>,
    /// The recorded daemon configuration (TOML), if any.
    pub config_toml: Option<String>,
    /// Cycles in time order.
    pub cycles: Vec<RecordedCycle>,
    /// Events in file order.
    pub events: Vec<Event>,
    /// Whether the file has `/bus` traffic (unanswered reads and alarm bits come from it).
    pub bus_recorded: bool,
}

fn decode<M: serde::de::DeserializeOwned + RecordMessage>(
    path: &Path,
    data: &[u8],
) -> Result<M, RecordError> {
    serde_json::from_slice(data).map_err(|source| RecordError::Json {
        path: path.to_path_buf(),
        channel: M::TOPIC.to_owned(),
        source,
    })
}

/// The bytes of a `/bus` record's `hex` field; `None` if any pair is not hex.
fn hex_bytes(hex: &str) -> Option<Vec<u8>> {
    hex.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).ok())
        .collect()
}

/// What one `/bus` packet tells a replay.
#[derive(Debug, Clone, PartialEq, Eq)]
enum BusFact {
    /// A Moving Speed SYNC_WRITE: (servo ID, speed) per entry.
    SpeedWrite(Vec<(u8, u16)>),
    /// A Present Position READ sent to this servo ID.
    PositionRead(u8),
    /// A reply carrying Present Position data, with its alarm bits.
    PositionReply(u8, ErrorBits),
}

/// Decodes `/bus` records with the protocol crate's decoders.
struct BusDecoders {
    tx: InstructionDecoder,
    rx: StatusDecoder,
}

impl BusDecoders {
    fn new() -> Self {
        // A record holds one packet: room for two is all a decoder needs.
        Self {
            tx: InstructionDecoder::with_capacity(2 * MAX_PACKET_LEN),
            rx: StatusDecoder::with_capacity(2 * MAX_PACKET_LEN),
        }
    }

    fn fact(&mut self, packet: &BusPacket) -> Option<BusFact> {
        let bytes = hex_bytes(&packet.hex)?;
        let position = &reg::PRESENT_POSITION;
        match packet.dir {
            BusDir::Tx => {
                self.tx.reset();
                self.tx.handle_bytes(&bytes);
                let p = self.tx.poll()?.ok()?;
                match p.instruction {
                    Instruction::SyncWrite {
                        address, data_len, ..
                    } if address == reg::MOVING_SPEED.address
                        && data_len == reg::MOVING_SPEED.width =>
                    {
                        let entries = p
                            .sync_write_blocks()
                            .filter_map(|e| match *e.data {
                                [lo, hi] => Some((e.id, u16::from_le_bytes([lo, hi]))),
                                _ => None,
                            })
                            .collect();
                        Some(BusFact::SpeedWrite(entries))
                    }
                    Instruction::Read { address, length }
                        if address == position.address && length == position.width =>
                    {
                        Some(BusFact::PositionRead(p.id))
                    }
                    _ => None,
                }
            }
            // Stale bytes thrown away before a request were no answer the daemon took.
            BusDir::Rx if packet.summary.starts_with(DISCARDED_PREFIX) => None,
            BusDir::Rx => {
                self.rx.reset();
                self.rx.handle_bytes(&bytes);
                let s = self.rx.poll()?;
                (s.params.len() == usize::from(position.width))
                    .then(|| BusFact::PositionReply(s.id, s.error.alarms()))
            }
        }
    }
}

impl Recording {
    /// Reads the channels a replay needs from `path` (a damaged tail is tolerated).
    pub fn load(path: &Path) -> Result<Self, RecordError> {
        let mut rec = Recording {
            path: path.to_path_buf(),
            ..Self::default()
        };
        let mut catalog = Catalog::default();
        let mut by_time: BTreeMap<u64, RecordedCycle> = BTreeMap::new();
        // Bus facts with their host time, assigned to cycles once all cycles are known.
        let mut facts: Vec<(u64, BusFact)> = Vec::new();
        let mut decoders = BusDecoders::new();
        for item in RecordScan::open(path)? {
            let item = item?;
            catalog.note(&item);
            match item {
                Item::Metadata(name, entries) if name == METADATA_TEST => rec.test = entries,
                Item::Metadata(name, mut entries) if name == METADATA_CONFIG => {
                    rec.config_toml = entries.remove("toml");
                }
                Item::Message(m) => {
                    let topic = catalog.topic(m.channel_id);
                    let cycle = |t: u64, by_time: &mut BTreeMap<u64, RecordedCycle>| {
                        by_time.entry(t).or_insert_with(|| RecordedCycle {
                            host_time_ns: t,
                            ..RecordedCycle::default()
                        });
                    };
                    match topic.as_str() {
                        TelemetryRaw::TOPIC => {
                            let v: TelemetryRaw = decode(path, &m.data)?;
                            cycle(m.log_time, &mut by_time);
                            if let Some(c) = by_time.get_mut(&m.log_time) {
                                c.telemetry = Some(v);
                            }
                        }
                        Goals::TOPIC => {
                            let v: Goals = decode(path, &m.data)?;
                            cycle(m.log_time, &mut by_time);
                            if let Some(c) = by_time.get_mut(&m.log_time) {
                                c.goals = Some(v);
                            }
                        }
                        Present::TOPIC => {
                            let v: Present = decode(path, &m.data)?;
                            cycle(m.log_time, &mut by_time);
                            if let Some(c) = by_time.get_mut(&m.log_time) {
                                c.present = Some(v);
                            }
                        }
                        BusPacket::TOPIC => {
                            let v: BusPacket = decode(path, &m.data)?;
                            rec.bus_recorded = true;
                            if let Some(f) = decoders.fact(&v) {
                                facts.push((m.log_time, f));
                            }
                        }
                        Event::TOPIC => rec.events.push(decode(path, &m.data)?),
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        rec.cycles = by_time
            .into_values()
            .filter(|c| c.goals.is_some())
            .collect();
        // Packets before the first cycle are start-up traffic (the replay does its own start-up)
        // or an older recorder's lockstep shutdown: they belong to no cycle.
        for (t, fact) in facts {
            let i = rec.cycles.partition_point(|c| c.host_time_ns <= t);
            let Some(c) = i.checked_sub(1).and_then(|i| rec.cycles.get_mut(i)) else {
                continue;
            };
            match fact {
                BusFact::SpeedWrite(e) => c.speed_writes.push(e),
                BusFact::PositionRead(id) => c.position_reads.push(id),
                BusFact::PositionReply(id, bits) => c.reply_alarms.push((id, bits)),
            }
        }
        Ok(rec)
    }

    /// The recorded daemon configuration.
    pub fn config(&self) -> Result<DaemonConfig, ReplayError> {
        let toml = self
            .config_toml
            .as_deref()
            .ok_or_else(|| ReplayError::Recording {
                path: self.path.clone(),
                reason: "no `config` metadata: the configuration is unknown".to_owned(),
            })?;
        let name = format!("{} (config metadata)", self.path.display());
        Ok(DaemonConfig::from_toml_str(toml, name)?)
    }

    /// Per servo (index order), its first recorded Present Position that was read: what the
    /// daemon's start-up read before torque-on, as near as the recording says. (An unread
    /// servo's `/present` ticks repeat the previous reading, 0 before any.)
    pub fn startup_positions(&self) -> [Option<u16>; SERVO_COUNT] {
        std::array::from_fn(|i| {
            self.cycles
                .iter()
                .filter_map(|c| c.present.as_ref())
                .find(|p| p.read_mask & (1 << i) != 0)
                .map(|p| p.ticks[i])
        })
    }

    fn host_origin_ns(&self) -> u64 {
        self.test
            .get(META_HOST_ORIGIN_NS)
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    }
}

/// Per-joint statistics of |recorded - simulated| present ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct JointDiff {
    /// Servo ID.
    pub id: u8,
    /// Cycles compared (both readings present).
    pub compared: u64,
    /// Largest difference, ticks.
    pub max_ticks: u16,
    /// Mean difference, ticks.
    pub mean_ticks: f64,
}

/// The result of `replay --against sim`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SimReplayReport {
    /// The scenario replayed in.
    pub scenario: String,
    /// Cycles replayed.
    pub cycles: u64,
    /// Cycles whose sensor frame did not arrive within [`LOCKSTEP_FRAME_WAIT`] (the simulator
    /// still advanced; only the frame was lost).
    pub lost_frames: u64,
    /// Per joint, servo ID order 1..8.
    pub joints: Vec<JointDiff>,
}

impl SimReplayReport {
    /// The largest per-joint max difference, ticks.
    pub fn max_ticks(&self) -> u16 {
        self.joints.iter().map(|j| j.max_ticks).max().unwrap_or(0)
    }

    /// Human-readable table.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "replayed {} cycles against the simulator (scenario {}, {} frames lost)\n  joint  id  compared  max |Δ| ticks  mean |Δ| ticks\n",
            self.cycles, self.scenario, self.lost_frames
        );
        let names = [
            "LF hip", "LF knee", "RF hip", "RF knee", "LB hip", "LB knee", "RB hip", "RB knee",
        ];
        for (j, name) in self.joints.iter().zip(names) {
            s.push_str(&format!(
                "  {name:<7} {:>2} {:>9} {:>14} {:>15.3}\n",
                j.id, j.compared, j.max_ticks, j.mean_ticks
            ));
        }
        s
    }
}

/// The first cycle where the replayed controller's goals differ from the recorded ones.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GoalDifference {
    /// Index of the cycle among the recorded cycles (0-based).
    pub cycle: usize,
    /// Host time of the cycle, s (as recorded).
    pub host_time_s: f64,
    /// Board time of the cycle's sample, µs.
    pub board_time_us: Option<u64>,
    /// Recorded goals, ticks.
    pub recorded: [u16; 8],
    /// Replayed goals, ticks.
    pub replayed: [u16; 8],
    /// Whether the replayed goals were a hold.
    pub holding: bool,
}

/// The result of `replay --controller`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ControllerReplayReport {
    /// Cycles in the recording.
    pub cycles: u64,
    /// Cycles whose goals were compared: every recorded cycle, holds included (the replayed
    /// core decides those too).
    pub compared: u64,
    /// Cycles in which the replayed core held the legs.
    pub held: u64,
    /// Compared cycles whose goals differ.
    pub differing: u64,
    /// The first difference.
    pub first_difference: Option<GoalDifference>,
    /// The replayed core's fault counts (servo faults, telemetry silences, holds).
    pub faults: FaultCounts,
}

impl ControllerReplayReport {
    /// Human-readable summary.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "controller replay: {} cycles, {} compared, {} with different goals\n  replayed faults: {} servo, {} telemetry silences, {} holds ({} cycles held)\n",
            self.cycles,
            self.compared,
            self.differing,
            self.faults.servo_faults,
            self.faults.telemetry_silences,
            self.faults.holds,
            self.held
        );
        match &self.first_difference {
            None => s.push_str("  no differences: today's controller commands what was recorded\n"),
            Some(d) => s.push_str(&format!(
                "  first difference at cycle {} (t = {:.3} s, board {} µs)\n    recorded {:?}\n    replayed {:?}{}\n",
                d.cycle,
                d.host_time_s,
                d.board_time_us.map_or_else(|| "-".to_owned(), |t| t.to_string()),
                d.recorded,
                d.replayed,
                if d.holding { " (a hold)" } else { "" }
            )),
        }
        s
    }
}

fn frame_of(t: &TelemetryRaw, board_time_us: u64) -> SensorFrame {
    SensorFrame {
        board_time_us: (board_time_us & u64::from(u32::MAX)) as u32,
        seq: t.seq,
        accel: t.accel,
        gyro: t.gyro,
        imu_temp: t.imu_temp,
        fsr: t.fsr,
        range_mm: t.range_mm,
        range_status: RangeStatus(t.range_status),
        flags: BoardFlags(t.flags),
    }
}

/// The sensor sample the daemon's core got in a recorded cycle.
fn sample_of(raw: &TelemetryRaw) -> SensorSample {
    let time_us = raw.stamp.board_time_us.unwrap_or(0);
    SensorSample {
        frame: frame_of(raw, time_us),
        time_us,
        // Not recorded; the core does not use it.
        lost_before: 0,
    }
}

/// Replays `rec` through a [`CycleCore`] built from `config` (the recorded one unless the
/// caller substitutes another, e.g. to test a change) and compares its goals with the recorded
/// ones, cycle by cycle, holds included.
pub fn replay_controller(
    rec: &Recording,
    config: &DaemonConfig,
) -> Result<ControllerReplayReport, ReplayError> {
    let mut core = CycleCore::new(config)?;
    // The daemon's start-up: positions read before torque-on, Moving Speed and LED set.
    core.handle_startup_positions(&rec.startup_positions());
    core.note_applied(
        Some(config.controller.speed_positioning),
        Some(LedMode::Off),
    );
    let ids = config.servos.ids;
    let origin = rec.host_origin_ns();
    // The recorder repeats the last goals written in a cycle that writes none (zeros before).
    let mut written = [0u16; SERVO_COUNT];
    let mut report = ControllerReplayReport {
        cycles: rec.cycles.len() as u64,
        ..ControllerReplayReport::default()
    };
    for (index, cycle) in rec.cycles.iter().enumerate() {
        let Some(goals) = &cycle.goals else { continue };
        let t = cycle.host_time_ns;
        let now = Duration::from_nanos(t.saturating_sub(origin));
        let sample = cycle.telemetry.as_ref().map(sample_of);
        let plan = core.handle_sample(now, sample.as_ref());
        if let Some(g) = &plan.goals {
            written = *g.ticks();
        }
        core.handle_reads(now, &cycle.servo_reads(&ids, rec.bus_recorded));
        // The events are in the recording already; drain them so none is dropped.
        while core.poll_event().is_some() {}
        report.compared += 1;
        if plan.holding {
            report.held += 1;
        }
        if written != goals.ticks {
            report.differing += 1;
            if report.first_difference.is_none() {
                report.first_difference = Some(GoalDifference {
                    cycle: index,
                    host_time_s: t.saturating_sub(origin) as f64 * 1e-9,
                    board_time_us: cycle
                        .telemetry
                        .as_ref()
                        .and_then(|r| r.stamp.board_time_us)
                        .or(goals.stamp.board_time_us),
                    recorded: goals.ticks,
                    replayed: written,
                    holding: plan.holding,
                });
            }
        }
    }
    report.faults = *core.counts();
    Ok(report)
}

/// Options of [`replay_against_sim`].
#[derive(Debug, Clone, Default)]
pub struct SimReplayOptions {
    /// Scenario (name or file); default: the recording's `scenario_name`, else `flat`.
    pub scenario: Option<String>,
    /// Record the replay here.
    pub output: Option<PathBuf>,
}

/// When, in simulator time, `replay --against sim` plays each recorded cycle.
#[derive(Debug, Clone, Copy)]
struct SimTimes {
    /// A lockstep recording's host clock is the simulator's own (the daemon's heartbeats set
    /// it): replay at the same instants.
    virtual_origin_ns: Option<u64>,
    /// Otherwise the recording starts at an arbitrary board time: its first cycle maps onto the
    /// simulator's first period.
    first_board_us: Option<u64>,
    period_us: u64,
}

impl SimTimes {
    fn of(rec: &Recording, period: Duration) -> Self {
        let period_us = u64::try_from(period.as_micros()).unwrap_or(u64::MAX);
        let lockstep = rec
            .test
            .get(META_PACING)
            .is_some_and(|p| p.parse() == Ok(Pacing::Lockstep));
        let origin = rec.host_origin_ns();
        let virtual_origin_ns = lockstep.then_some(origin);
        let first_board_us = rec
            .cycles
            .iter()
            .find_map(|c| c.goals.and_then(|g| g.stamp.board_time_us));
        Self {
            virtual_origin_ns,
            first_board_us,
            period_us,
        }
    }

    /// The simulator time of `cycle`; `prev` is the previous cycle's.
    fn cycle_us(&self, cycle: &RecordedCycle, prev: u64) -> u64 {
        if let Some(o) = self.virtual_origin_ns {
            return cycle.host_time_ns.saturating_sub(o) / 1000;
        }
        let board = cycle.goals.and_then(|g| g.stamp.board_time_us);
        match (board, self.first_board_us) {
            (Some(b), Some(f)) => (b + self.period_us).saturating_sub(f),
            _ => prev + self.period_us,
        }
    }
}

/// Advances the lockstep simulator to `until_us` (a heartbeat) and waits for its frame of that
/// instant; false when the frame was lost. The simulator answers within microseconds, so the
/// wait is the daemon's short bound: the frame only confirms the step, no time depends on it.
async fn advance<T>(
    tel: &mut TelemetryClient<T>,
    tick: u32,
    until_us: u64,
) -> Result<bool, ReplayError>
where
    T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
{
    tel.heartbeat(tick, (until_us & u64::from(u32::MAX)) as u32)
        .await?;
    let deadline = tokio::time::Instant::now() + LOCKSTEP_FRAME_WAIT;
    loop {
        match tel.next_sensor(deadline).await {
            Ok(s) if s.time_us >= until_us => return Ok(true),
            Ok(_) => continue,
            Err(TelemetryClientError::Timeout { .. }) => return Ok(false),
            Err(e) => return Err(e.into()),
        }
    }
}

/// Plays `rec`'s goals to the simulated servos in lockstep and compares the encoder readings.
pub async fn replay_against_sim(
    rec: &Recording,
    options: &SimReplayOptions,
) -> Result<SimReplayReport, ReplayError> {
    let config = rec.config()?;
    // Only for its start-up hold and its joint limits: the replay's goals are the recording's.
    let mut core = CycleCore::new(&config)?;
    let limits = *core.limits();
    let scenario_name = options
        .scenario
        .clone()
        .or_else(|| rec.test.get(META_SCENARIO_NAME).cloned())
        .unwrap_or_else(|| "flat".to_owned());
    let scenario = Scenario::resolve(&scenario_name)?;
    let seed = rec
        .test
        .get(META_SEED)
        .and_then(|s| s.parse().ok())
        .unwrap_or(scenario.run.seed);
    let board = VirtualBoard::new(&scenario, Arrangement::Split, seed)
        .map_err(|e| ReplayError::Sim(e.to_string()))?;
    let mut serve_cfg = ServeConfig::for_scenario(&scenario, Pacing::Lockstep, seed);
    serve_cfg.end_us = None;
    let sim = serve::start_pty(board, &serve_cfg, &PtyLinks::default())
        .map_err(|e| ReplayError::Sim(e.to_string()))?;
    let ports = sim.ports().clone();
    let (Some(bus_port), Some(tel_port)) = (&ports.bus, &ports.telemetry) else {
        return Err(ReplayError::Sim(
            "the simulator served no split ports".to_owned(),
        ));
    };
    let health = Arc::new(LinkHealth::new());
    let bus_io = open_serial(bus_port.open_path(), config.link.baud, false)?.stream;
    let tel_io = open_serial(tel_port.open_path(), config.link.telemetry_baud, false)?.stream;
    let mut master_cfg = MasterConfig::from_daemon(&config);
    // As the daemon in lockstep: a lost reply costs tens of milliseconds, not seconds.
    master_cfg.timeout_padding = master_cfg.timeout_padding.max(LOCKSTEP_TIMEOUT_PADDING);
    let mut bus = DxlMaster::new(bus_io, master_cfg, health.clone());
    let mut tel = TelemetryClient::new(tel_io, health);
    let ids = config.servos.ids;

    let mut out = match &options.output {
        Some(p) => {
            let mut info = TestInfo::new(format!("replay of {}", rec.path.display()));
            info.scenario = format!("{} (simulated replay)", scenario.name);
            info.operator_note = rec.test.get("operator_note").cloned().unwrap_or_default();
            info.config_toml = rec.config_toml.clone().unwrap_or_default();
            Some(Recorder::create(p, &info, RecorderOptions::default())?)
        }
        None => None,
    };

    let rate = config.cycle.rate_hz.min(u32::from(u16::MAX)) as u16;
    tel.set_stream_rate(rate).await?;
    let times = SimTimes::of(rec, config.period());
    // The daemon's start-up: goals := the present positions (clamped) before torque-on, so
    // torque-on holds the legs where they are instead of at the servos' power-on goals.
    let mut startup_cursor = 0usize;
    let startup = bus
        .read_present_positions(Duration::from_secs(1), &mut startup_cursor)
        .await?;
    core.handle_startup_positions(&std::array::from_fn(|i| startup.ticks(i)));
    if let Some(hold) = core.shutdown_goals() {
        bus.write_goals(&hold).await?;
    }
    let speed = config.controller.speed_positioning.to_le_bytes();
    let entries: [SyncWriteEntry<'_>; SERVO_COUNT] = std::array::from_fn(|i| SyncWriteEntry {
        id: ids[i],
        data: &speed,
    });
    let speed_reg = &reg::MOVING_SPEED;
    bus.sync_write(speed_reg.address, speed_reg.width, &entries)
        .await?;
    for &id in &ids {
        bus.write_u8(id, reg::TORQUE_ENABLE.address, 1).await?;
    }

    let mut sums = [0u64; SERVO_COUNT];
    let mut joints: Vec<JointDiff> = (0..SERVO_COUNT)
        .map(|i| JointDiff {
            id: ids[i],
            ..JointDiff::default()
        })
        .collect();
    let mut cursor = 0usize;
    let mut lost_frames = 0u64;
    let mut sim_time = 0u64;
    let mut tick = 0u32;
    for cycle in &rec.cycles {
        let Some(goals) = cycle.goals else { continue };
        sim_time = times.cycle_us(cycle, sim_time);
        tick = tick.wrapping_add(1);
        if !advance(&mut tel, tick, sim_time).await? {
            lost_frames += 1;
        }
        for write in &cycle.speed_writes {
            let data: Vec<[u8; 2]> = write.iter().map(|(_, v)| v.to_le_bytes()).collect();
            let entries: Vec<SyncWriteEntry<'_>> = write
                .iter()
                .zip(&data)
                .map(|((id, _), d)| SyncWriteEntry { id: *id, data: d })
                .collect();
            bus.sync_write(speed_reg.address, speed_reg.width, &entries)
                .await?;
        }
        // Recorded goals (holds included) re-sent through the configured clamp, nothing else.
        let clamped = limits.clamp(&goals.ticks);
        bus.write_goals(&clamped).await?;
        let readout = bus
            .read_present_positions(Duration::from_secs(1), &mut cursor)
            .await?;
        let host = cycle.host_time_ns;
        let stamp = Stamp::new(host, sim_time);
        if let Some(recorded) = &cycle.present {
            for i in 0..SERVO_COUNT {
                if let (true, Some(sim)) = (recorded.read_mask & (1 << i) != 0, readout.ticks(i)) {
                    let d = recorded.ticks[i].abs_diff(sim);
                    joints[i].compared += 1;
                    joints[i].max_ticks = joints[i].max_ticks.max(d);
                    sums[i] += u64::from(d);
                }
            }
        }
        if let Some(r) = out.as_mut() {
            let ticks: [u16; 8] = std::array::from_fn(|i| readout.ticks(i).unwrap_or(0));
            let truth = sim.truth();
            let present = Present {
                stamp,
                ticks,
                read_mask: readout.read_mask(),
                rad: ticks.map(ticks_to_angle),
                hip_foot_m: std::array::from_fn(|leg| {
                    let l = crate::controller::Leg::from_index(leg)
                        .unwrap_or(crate::controller::Leg::LF);
                    -config
                        .kinematics
                        .hip_foot_from_ticks(l, [ticks[2 * leg], ticks[2 * leg + 1]])
                        .1
                }),
            };
            let sent = Goals { stamp, ..goals };
            let truth = SimTruth {
                stamp,
                com_m: truth.com_position,
                vel_m_s: truth.com_velocity,
                rpy_rad: [truth.roll, truth.pitch, truth.yaw],
                feet_m: truth.feet_world,
                normal_force_n: truth.foot_normal_force,
                slip_m_s: [0.0; 4],
                body_contact: truth.body_contact,
                rope_tension_n: truth.rope_tension,
            };
            r.write(&sent)?;
            r.write(&present)?;
            r.write(&truth)?;
        }
    }
    for (j, s) in joints.iter_mut().zip(sums) {
        if j.compared > 0 {
            j.mean_ticks = s as f64 / j.compared as f64;
        }
    }
    if let Some(r) = out {
        r.finish()?;
    }
    drop(bus);
    drop(tel);
    if let Err(e) = sim.shutdown() {
        tracing::warn!("simulator shutdown: {e}");
    }
    Ok(SimReplayReport {
        scenario: scenario.name.clone(),
        cycles: rec.cycles.len() as u64,
        lost_frames,
        joints,
    })
}

/// The outcome of `landing-gear replay`, for the exit code.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayOutcome {
    /// `--against sim`.
    Sim(SimReplayReport),
    /// `--controller`.
    Controller(ControllerReplayReport),
}

/// Runs `landing-gear replay`, writing the report to `out`.
pub async fn run_replay_to(
    args: &ReplayArgs,
    out: &mut dyn Write,
) -> Result<ReplayOutcome, ReplayError> {
    // Usage and the scenario first: a typo costs no reading of the recording.
    if args.controller && (args.scenario.is_some() || args.output.is_some()) {
        return Err(ReplayError::Usage(
            "--scenario and -o go with --against sim, not with --controller".to_owned(),
        ));
    }
    if let Some(name) = &args.scenario {
        landing_gear_hil::scenario::Scenario::resolve(name)?;
    }
    let rec = Recording::load(&args.input)?;
    if rec.cycles.is_empty() {
        return Err(ReplayError::Recording {
            path: args.input.clone(),
            reason: "no /goals messages to replay".to_owned(),
        });
    }
    let (text, json, outcome) = if args.controller {
        let report = replay_controller(&rec, &rec.config()?)?;
        (
            report.to_text(),
            serde_json::to_string_pretty(&report),
            ReplayOutcome::Controller(report),
        )
    } else if args.against == Some(ReplayTarget::Sim) {
        let options = SimReplayOptions {
            scenario: args.scenario.clone(),
            output: args.output.clone(),
        };
        let report = replay_against_sim(&rec, &options).await?;
        (
            report.to_text(),
            serde_json::to_string_pretty(&report),
            ReplayOutcome::Sim(report),
        )
    } else {
        return Err(ReplayError::Usage(
            "give --against sim or --controller".to_owned(),
        ));
    };
    let body = if args.json {
        json.map_err(|e| ReplayError::Output(std::io::Error::other(e)))? + "\n"
    } else {
        text
    };
    out.write_all(body.as_bytes())
        .map_err(ReplayError::Output)?;
    Ok(outcome)
}
