//! MCAP recording of every test, and the tools to look at one: `info`, `export`, `plot`,
//! `recover`.
//!
//! # File format
//!
//! An MCAP file (zstd chunks) with one channel per stream. Every message is JSON
//! (`message_encoding = "json"`) described by a JSON Schema (`schema_encoding = "jsonschema"`,
//! draft 2020-12), so Foxglove, PlotJuggler and the Python `mcap` reader decode it with no
//! project code. MCAP `log_time` is the host receive time (ns since the Unix epoch);
//! `publish_time` is the board time (µs × 1000) where one applies, else the host time. Both
//! clocks are also in every payload: `host_time_ns` and `board_time_us` (`null` where none).
//!
//! | channel | struct | content |
//! |---|---|---|
//! | `/telemetry/raw` | [`TelemetryRaw`] | decoded sensor frames: seq, accel, gyro, temperature, FSR ×4, range, range status, flags |
//! | `/estimate` | [`Estimate`] | roll, pitch (rad), filtered FSR ×4, filtered range (mm) |
//! | `/controller/state` | [`ControllerState`] | stage, per-leg touched/contact, leg adjustments, force/roll/pitch outputs, LED |
//! | `/goals` | [`Goals`] | goal positions: ticks ×8 and rad ×8 (servo ID order) |
//! | `/present` | [`Present`] | present positions: ticks ×8, read mask, rad ×8, hip-foot heights ×4 from the encoders |
//! | `/bus` | [`BusPacket`] | every Dynamixel packet in both directions: dir, hex bytes, ID, checksum, summary |
//! | `/events` | [`Event`] | touchdown(leg), all_down, lock, reset, stage, fault(id), alarm(id, bits), servo_back(id), hold, resume, tipped, leg_saturated(leg), overrun, telemetry_silent, telemetry_back |
//! | `/health` | [`LinkHealth`] | cumulative link health counters (telemetry, bus, cycles, overruns, recorder drops, `--live` drops, board status) |
//! | `/sim/truth` | [`SimTruth`] | simulator only: CoM, velocity, rpy, feet, normal forces, slip, body contact, rope tension |
//!
//! Metadata records: `test` ([`TestInfo`]: test_name, operator_note, scenario, controller, gains,
//! software_version, plus extra keys such as `fsr_threshold`/`fsr_setpoint`), `config` (key
//! `toml`: the whole daemon configuration), `eeprom` (one key per servo, written with
//! [`Recorder::write_metadata`] once the servos have been read) and, from the daemon recorder,
//! `recorder` ([`METADATA_RECORDER`]: what it had to drop).
//!
//! # Crash safety
//!
//! The [`Recorder`] closes its chunk every 500 ms of log time (caller's clock) and
//! `fdatasync`s, so a SIGKILL or power loss loses at most the last half second; SIGINT/SIGTERM
//! handlers call [`Recorder::finish`]. The [`DaemonRecorder`] runs a [`Recorder`] on a writer
//! thread of its own, flushing every 500 ms of wall time, so the control task does no file
//! I/O (see [`daemon_recorder`]). [`run_recover`] rewrites an unfinished file into a complete
//! one.
//!
//! # Commands
//!
//! Each command is a clap [`Args`](clap::Args) struct and a `run_*` function: [`InfoArgs`] /
//! [`run_info`], [`ExportArgs`] / [`run_export`], [`PlotArgs`] / [`run_plot`],
//! [`RecoverArgs`] / [`run_recover`]. The `*_to` variants write their report to any
//! [`std::io::Write`].

mod bus;
pub mod daemon_recorder;
mod error;
pub mod export;
pub mod info;
pub mod messages;
pub mod plot;
pub mod reader;
mod recorder;
pub mod recover;
pub mod replay;
pub mod schema;

pub use daemon_recorder::{
    land_test_info, record_landing, record_landing_with, run_test_info, DaemonRecorder,
    RecordLandError, Truth,
};
pub use error::RecordError;
pub use export::{run_export, run_export_to, ExportArgs};
pub use info::{run_info, run_info_to, InfoArgs};
pub use messages::{
    BoardClockUnwrapper, BusDir, BusPacket, ChannelSpec, ControllerState, Estimate, Event,
    EventKind, Goals, Led, LinkHealth, Present, RecordMessage, SimTruth, Stage, Stamp,
    TelemetryRaw, LEG_NAMES,
};
pub use plot::{run_plot, run_plot_to, PlotArgs};
pub use recorder::{
    host_time_ns_now, software_version, ChunkCompression, DropCounts, QueueFull, RecordSummary,
    Recorder, RecorderOptions, TestInfo, MESSAGE_ENCODING, METADATA_CONFIG, METADATA_EEPROM,
    METADATA_RECORDER, METADATA_TEST, SCHEMA_ENCODING,
};
pub use recover::{run_recover, run_recover_to, RecoverArgs, RecoverReport};
pub use replay::{
    replay_against_sim, replay_controller, run_replay_to, ControllerReplayReport, Recording,
    ReplayArgs, ReplayError, ReplayOutcome, SimReplayOptions, SimReplayReport,
};
