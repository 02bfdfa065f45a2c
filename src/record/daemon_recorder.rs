//! The daemon's recorder: a [`daemon::Observer`](crate::daemon::Observer) that records every
//! cycle of a session (`run --record`, `land --record`) to an MCAP file.
//!
//! # Threads
//!
//! Nothing slow runs on the control task. [`Observer::on_cycle`] and [`Observer::on_event`]
//! copy the cycle's numbers into a fixed-size record (no heap allocation, no formatting) and
//! `try_send` it into a bounded queue allocated up front ([`RecorderOptions::queue_capacity`]).
//! A writer thread drains the queue and does everything else: the JSON messages, the
//! kinematics of `/present`, event text, zstd, the MCAP chunks and their `fdatasync`. The bus
//! tap ([`DaemonRecorder::take_bus_tap`]) copies every packet into a ring of preallocated slots
//! ([`crate::bus::ring_tap`]) that the same thread drains.
//!
//! When the writer falls behind, a full queue or ring drops the record or packet and counts it
//! ([`RecorderOptions::queue_full`]: in real time the control task never waits; in lockstep it
//! waits for the writer by default, since no simulated time passes meanwhile and `replay` wants
//! every cycle). The counts so far are on every `/health` message
//! (`recorder_dropped_records`, `recorder_dropped_bus_packets`); the totals are in the
//! `recorder` metadata record ([`METADATA_RECORDER`]) written when the file is closed, and in
//! [`RecordSummary::dropped`].
//!
//! # Crash safety
//!
//! The writer closes and syncs its chunk every [`RecorderOptions::flush_interval_ns`] of wall
//! time (500 ms), whatever the clock of the recording: a SIGKILL loses that plus what the queue
//! still held, about a second at most.
//!
//! # Clocks
//!
//! MCAP `log_time` / `host_time_ns` is `host_origin_ns + cycle host time`, where the cycle host
//! time is the daemon's (tick × period). In lockstep that is **virtual time** and the origin is
//! 0: `host_time_ns` counts simulated nanoseconds from the start of the run. In real time the
//! origin is the wall clock when the recorder was created, so `host_time_ns` is (nominally)
//! nanoseconds since the Unix epoch. The `test` metadata says which (`host_clock`,
//! `host_origin_ns`). Board time is the sensor sample's unwrapped board clock.
//!
//! `/bus` packets are written with the cycle they belong to (the packets the tap saw before
//! that cycle's report); in lockstep they carry the cycle's (virtual) host time, because no
//! simulated time passes while the bus is busy; in real time their own tap time. Packets after
//! the last cycle (the shutdown hold) carry the last cycle's time in lockstep.
//!
//! Recording never stops the daemon: the first write error is logged, recording stops, and
//! [`DaemonRecorder::finish`] returns the error.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use landing_gear_protocol::link::Pacing;

use super::messages::{
    BusDir, BusPacket, ControllerState, Estimate, Event, EventKind, Goals, Led, LinkHealth,
    Present, SimTruth, Stamp, TelemetryRaw,
};
use super::recorder::{
    host_time_ns_now, DropCounts, QueueFull, RecordSummary, Recorder, RecorderOptions, TestInfo,
    METADATA_EEPROM, METADATA_RECORDER,
};
use super::RecordError;
use crate::bus::{ring_tap, BusRing, BusRingCounters, BusTap, Direction, RingFull};
use crate::config::{DaemonConfig, SERVO_COUNT};
use crate::controller::{self, ticks_to_angle, LedMode, Leg, LegGeometry};
use crate::cycle::ServoFault;
use crate::daemon::{CycleReport, DaemonEvent, Observer, StartupReport};
use crate::health::HealthSnapshot;
use crate::land::{LandError, LandObserver, LandPlan, LandSummary};
use crate::telemetry_client::SensorSample;

/// Longest wait of a record or bus packet for room in [`QueueFull::Wait`] mode.
const WAIT_LIMIT: Duration = Duration::from_secs(2);
/// How often a waiting record looks for room.
const WAIT_POLL: Duration = Duration::from_micros(50);
/// Shortest sleep of an idle writer between flush checks (keeps a zero interval from spinning).
const MIN_WRITER_WAIT: Duration = Duration::from_millis(1);

/// `test` metadata key: how to read `host_time_ns` (virtual or wall clock).
pub const META_HOST_CLOCK: &str = "host_clock";
/// `test` metadata key: the value added to the daemon's cycle time to make `host_time_ns`.
pub const META_HOST_ORIGIN_NS: &str = "host_origin_ns";
/// `test` metadata key: the built-in scenario name or scenario file of a simulated run.
pub const META_SCENARIO_NAME: &str = "scenario_name";
/// `test` metadata key: the simulator seed of a simulated run.
pub const META_SEED: &str = "seed";
/// `test` metadata key: `lockstep` or `realtime`.
pub const META_PACING: &str = "pacing";
/// `test` metadata key: control rate, Hz.
pub const META_RATE_HZ: &str = "rate_hz";

/// The `test` metadata of a session with `config` (shared by `run` and `land`).
fn base_info(test_name: String, note: &str, config: &DaemonConfig, pacing: Pacing) -> TestInfo {
    let mut info = TestInfo::new(test_name);
    info.operator_note = note.to_owned();
    info.controller = format!("{:?}", config.controller.attitude);
    info.gains = toml::to_string(&config.controller).unwrap_or_default();
    // The effective configuration (after command-line overrides), so that a replay runs exactly
    // what was run.
    info.config_toml = toml::to_string(config).unwrap_or_default();
    let clock = match pacing {
        Pacing::Lockstep => {
            "virtual: lockstep cycle time in ns since the start of the run (not wall-clock)"
        }
        Pacing::Realtime => {
            "wall: host_origin_ns (Unix epoch ns at start) + the daemon's cycle time"
        }
    };
    info.extra
        .insert(META_HOST_CLOCK.to_owned(), clock.to_owned());
    info.extra
        .insert(META_PACING.to_owned(), pacing.as_str().to_owned());
    info.extra
        .insert(META_RATE_HZ.to_owned(), config.cycle.rate_hz.to_string());
    // The plot draws these as horizontal lines on the FSR panel.
    info.extra.insert(
        "fsr_threshold".to_owned(),
        config.controller.contact_threshold.to_string(),
    );
    info.extra.insert(
        "fsr_setpoint".to_owned(),
        config.controller.force_setpoint.to_string(),
    );
    info
}

/// The `test` metadata of a simulated landing (`land --record`).
pub fn land_test_info(plan: &LandPlan, note: &str) -> TestInfo {
    let pacing = if plan.options.realtime {
        Pacing::Realtime
    } else {
        Pacing::Lockstep
    };
    let name = format!("land {}", plan.scenario.name);
    let mut info = base_info(name, note, &plan.config, pacing);
    info.scenario = scenario_description(plan);
    info.extra
        .insert(META_SCENARIO_NAME.to_owned(), plan.options.scenario.clone());
    info.extra
        .insert(META_SEED.to_owned(), plan.seed.to_string());
    info
}

fn scenario_description(plan: &LandPlan) -> String {
    let s = &plan.scenario;
    if s.description.is_empty() {
        format!("{} (simulated)", s.name)
    } else {
        format!("{}: {} (simulated)", s.name, s.description)
    }
}

/// The `test` metadata of a session on the prototype (`run --record`); `config_path` names the
/// configuration file.
pub fn run_test_info(
    config: &DaemonConfig,
    config_path: &Path,
    note: &str,
    pacing: Pacing,
) -> TestInfo {
    let mut info = base_info("run".to_owned(), note, config, pacing);
    info.scenario = format!("prototype session ({})", config_path.display());
    info
}

fn led(l: LedMode) -> Led {
    match l {
        LedMode::Off => Led::Off,
        LedMode::On => Led::On,
        LedMode::Blink => Led::Blink,
    }
}

/// The simulated plant's ground truth of one cycle, as the recorder writes it on `/sim/truth`.
///
/// The recorder's own type, so that production code does not depend on the simulator crate:
/// `land` fills it from the plant's state and hands it over with
/// [`DaemonRecorder::set_truth`] (or [`LandObserver::on_truth`]) before the cycle's report.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// Plant time, s (recorded as the board time of the `/sim/truth` message).
    pub time_s: f64,
    /// Centre of mass in the world frame, m (z up).
    pub com_m: [f64; 3],
    /// Centre-of-mass velocity in the world frame, m/s.
    pub vel_m_s: [f64; 3],
    /// Body roll, pitch, yaw (ZYX), rad.
    pub rpy_rad: [f64; 3],
    /// Feet in the world frame, m, legs LF, RF, LB, RB.
    pub feet_m: [[f64; 3]; 4],
    /// Whether each foot touches the ground (the recorder derives foot slip from consecutive
    /// truths while it does).
    pub foot_in_contact: [bool; 4],
    /// Normal ground force per foot, N.
    pub normal_force_n: [f64; 4],
    /// The body (not a foot) touches the ground.
    pub body_contact: bool,
    /// Tension of the pulley rope, N (0 without a pulley).
    pub rope_tension_n: f64,
}

/// What the controller's step said, as recorded on `/estimate` and `/controller/state`.
#[derive(Debug, Clone, Copy)]
struct StepRecord {
    roll_rad: f64,
    pitch_rad: f64,
    fsr_filtered: [f64; 4],
    range_filtered_mm: Option<f64>,
    stage: controller::Stage,
    touched: [bool; 4],
    contact: [bool; 4],
    leg_adjust_m: [f64; 4],
    /// Change of `leg_adjust_m` since the previous step (computed on the control side, so a
    /// dropped record does not fold two steps into one).
    force_output_m: [f64; 4],
    roll_output_m: f64,
    pitch_output_m: f64,
    led: LedMode,
}

/// One cycle, as numbers: everything the writer needs for that cycle's messages.
#[derive(Debug, Clone, Copy)]
struct CycleRecord {
    tick: u32,
    host_ns: u64,
    sample: Option<SensorSample>,
    step: Option<StepRecord>,
    /// Goals written this cycle, else the last ones written.
    goals: [u16; SERVO_COUNT],
    /// Last known present positions.
    present: [u16; SERVO_COUNT],
    read_mask: u8,
    health: HealthSnapshot,
    overruns: u32,
    dropped_records: u64,
    dropped_bus_packets: u64,
    /// `--live`: (dropped before the server, dropped for slow clients) so far.
    live_dropped: Option<(u64, u64)>,
    /// The truth and the foot slip derived from the previous one.
    truth: Option<(Truth, [f64; 4])>,
    /// Bus packets numbered below this belong to this cycle or an earlier one.
    bus_mark: u64,
}

/// One daemon event with its clocks; the text is made on the writer side.
#[derive(Debug, Clone, Copy)]
struct EventRecord {
    host_ns: u64,
    board_time_us: Option<u64>,
    event: DaemonEvent,
}

/// What the control task hands the writer each cycle: fixed size, no heap.
// Inline by design: the queue's slots are allocated up front, and boxing the large variant
// would allocate on the control task every cycle.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
enum Record {
    Cycle(CycleRecord),
    Event(EventRecord),
}

/// An item of the writer's queue.
#[allow(clippy::large_enum_variant)] // as for `Record`
#[derive(Debug)]
enum Job {
    Record(Record),
    /// The `eeprom` metadata and the start-up bus traffic (bus packets below the mark).
    Startup(BTreeMap<String, String>, u64),
}

/// Records the control side dropped, shared with the writer so that its final count is right
/// however the queue ends.
#[derive(Debug, Default)]
struct RecordDrops {
    cycles: AtomicU64,
    events: AtomicU64,
}

impl RecordDrops {
    fn counts(&self) -> DropCounts {
        DropCounts {
            cycles: self.cycles.load(Ordering::Relaxed),
            events: self.events.load(Ordering::Relaxed),
            ..DropCounts::default()
        }
    }
}

/// Whether a job reached the queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sent {
    Queued,
    /// The queue was full: the job was dropped.
    Dropped,
    /// The writer is gone (it stopped on an error, or finished).
    Stopped,
}

/// Records a daemon session to MCAP: see the [module documentation](self).
pub struct DaemonRecorder {
    path: PathBuf,
    pacing: Pacing,
    host_origin_ns: u64,
    wait: bool,
    tx: Option<SyncSender<Job>>,
    writer: Option<JoinHandle<Result<RecordSummary, RecordError>>>,
    tap: Option<BusTap>,
    bus: BusRingCounters,
    dropped: Arc<RecordDrops>,
    truth: Option<Truth>,
    prev_truth: Option<Truth>,
    present: [u16; SERVO_COUNT],
    last_goal_ticks: [u16; SERVO_COUNT],
    prev_adjust: [f64; 4],
    live: Option<crate::live::LiveCounters>,
}

impl std::fmt::Debug for DaemonRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DaemonRecorder")
            .field("path", &self.path)
            .field("pacing", &self.pacing)
            .field("host_origin_ns", &self.host_origin_ns)
            .field("dropped", &self.dropped())
            .finish_non_exhaustive()
    }
}

impl DaemonRecorder {
    /// Creates `path` with the test's metadata and starts the writer thread. `config` supplies
    /// the leg geometry for the hip-foot heights; `pacing` decides the host clock (virtual in
    /// lockstep) and, with [`RecorderOptions::queue_full`], whether a full queue drops or waits.
    pub fn create(
        path: impl AsRef<Path>,
        info: &TestInfo,
        config: &DaemonConfig,
        pacing: Pacing,
        options: RecorderOptions,
    ) -> Result<Self, RecordError> {
        let path = path.as_ref().to_path_buf();
        let host_origin_ns = match pacing {
            Pacing::Lockstep => 0,
            Pacing::Realtime => host_time_ns_now(),
        };
        let mut info = info.clone();
        info.extra
            .insert(META_HOST_ORIGIN_NS.to_owned(), host_origin_ns.to_string());
        // The writer keeps its own wall-clock flush schedule instead of the log-time one.
        let recorder = Recorder::create(
            &path,
            &info,
            RecorderOptions {
                flush_interval_ns: u64::MAX,
                ..options
            },
        )?;
        let wait = match options.queue_full {
            QueueFull::ByPacing => pacing == Pacing::Lockstep,
            QueueFull::Drop => false,
            QueueFull::Wait => true,
        };
        let full = if wait {
            RingFull::Wait(WAIT_LIMIT)
        } else {
            RingFull::Drop
        };
        let (tap, ring) = ring_tap(options.bus_capacity, full);
        let bus = ring.counters();
        let (tx, rx) = mpsc::sync_channel(options.queue_capacity.max(1));
        let dropped = Arc::new(RecordDrops::default());
        let writer = Writer {
            dropped: Arc::clone(&dropped),
            recorder,
            ring,
            pacing,
            host_origin_ns,
            started: tokio::time::Instant::now(),
            geometry: config.kinematics,
            flush_interval: Duration::from_nanos(options.flush_interval_ns),
            stall: options.writer_stall,
            queue_capacity: options.queue_capacity.max(1),
            bus_capacity: options.bus_capacity.max(1),
            alarmed: BTreeSet::new(),
            last_cycle_ns: host_origin_ns,
            dirty: false,
            error: None,
        };
        let handle = std::thread::Builder::new()
            .name("lg-recorder".to_owned())
            .spawn(move || writer.run(rx))
            .map_err(|e| RecordError::io(&path, e))?;
        Ok(Self {
            path,
            pacing,
            host_origin_ns,
            wait,
            tx: Some(tx),
            writer: Some(handle),
            tap: Some(tap),
            bus,
            dropped,
            truth: None,
            prev_truth: None,
            present: [0; SERVO_COUNT],
            last_goal_ticks: [0; SERVO_COUNT],
            prev_adjust: [0.0; 4],
            live: None,
        })
    }

    /// `--live`: puts the live view's drop counts on every `/health` message.
    pub fn watch_live(&mut self, live: Option<crate::live::LiveCounters>) {
        self.live = live;
    }

    /// The tap to install with `daemon.bus_mut().set_tap(...)` before start-up, so `/bus` has
    /// every packet. Only the first call returns one. It copies into preallocated slots and
    /// never allocates.
    pub fn take_bus_tap(&mut self) -> Option<BusTap> {
        self.tap.take()
    }

    /// Sets the plant's ground truth to record with the next cycle (`/sim/truth`).
    pub fn set_truth(&mut self, truth: &Truth) {
        self.truth = Some(*truth);
    }

    /// What was dropped so far on the control side (records) and by the bus ring.
    pub fn dropped(&self) -> DropCounts {
        DropCounts {
            bus_packets: self.bus.dropped(),
            bus_truncated: self.bus.truncated(),
            ..self.dropped.counts()
        }
    }

    /// Records the start-up checks: the `eeprom` metadata (one key per servo: model, firmware
    /// and every EEPROM value read) and the start-up bus traffic. Waits for room in the queue
    /// if need be: it runs once, before the cycles.
    pub fn record_startup(&mut self, report: &StartupReport) {
        let mut entries = BTreeMap::new();
        for (id, model, firmware) in &report.servos {
            let mut text = format!("model={model} firmware={firmware}");
            for (_, name, value) in report.eeprom.iter().filter(|(i, _, _)| i == id) {
                text.push_str(&format!(" {name}={value}"));
            }
            entries.insert(format!("id{id}"), text);
        }
        entries.insert("written".to_owned(), report.eeprom_written.to_string());
        let mark = self.bus.written();
        let _ = self.send(Job::Startup(entries, mark), true);
    }

    /// Lets the writer write what is queued, then writes the `recorder` metadata, the summary
    /// and the footer and closes the file; returns the first error met while recording, if
    /// any.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.close()
    }

    fn close(&mut self) -> Result<RecordSummary, RecordError> {
        let Some(handle) = self.writer.take() else {
            return Err(RecordError::io(
                &self.path,
                std::io::Error::other("the recorder was already finished"),
            ));
        };
        // The writer takes what is still queued, then sees the queue closed and finishes.
        self.tx = None;
        match handle.join() {
            Ok(result) => result,
            Err(_) => Err(RecordError::io(
                &self.path,
                std::io::Error::other("the recorder's writer thread panicked"),
            )),
        }
    }

    fn host_ns(&self, host_time: Duration) -> u64 {
        let t = u64::try_from(host_time.as_nanos()).unwrap_or(u64::MAX);
        self.host_origin_ns.saturating_add(t)
    }

    /// Queues `job` without allocating; waits for room only when `wait` (and at most
    /// [`WAIT_LIMIT`]).
    fn send(&mut self, job: Job, wait: bool) -> Sent {
        let Some(tx) = &self.tx else {
            return Sent::Stopped;
        };
        let mut job = match tx.try_send(job) {
            Ok(()) => return Sent::Queued,
            Err(TrySendError::Full(job)) => job,
            Err(TrySendError::Disconnected(_)) => {
                self.tx = None;
                return Sent::Stopped;
            }
        };
        if !wait {
            return Sent::Dropped;
        }
        let start = std::time::Instant::now();
        while start.elapsed() < WAIT_LIMIT {
            std::thread::sleep(WAIT_POLL);
            job = match tx.try_send(job) {
                Ok(()) => return Sent::Queued,
                Err(TrySendError::Full(job)) => job,
                Err(TrySendError::Disconnected(_)) => {
                    self.tx = None;
                    return Sent::Stopped;
                }
            };
        }
        Sent::Dropped
    }

    fn submit(&mut self, record: Record) {
        if self.send(Job::Record(record), self.wait) == Sent::Dropped {
            let counter = match record {
                Record::Cycle(_) => &self.dropped.cycles,
                Record::Event(_) => &self.dropped.events,
            };
            counter.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn step_record(&mut self, out: &controller::Output) -> StepRecord {
        let adjust = out.legs.map(|l| l.adjust_m);
        let force: [f64; 4] = std::array::from_fn(|i| adjust[i] - self.prev_adjust[i]);
        self.prev_adjust = adjust;
        StepRecord {
            roll_rad: out.roll_rad,
            pitch_rad: out.pitch_rad,
            fsr_filtered: out.legs.map(|l| l.fsr_filtered),
            range_filtered_mm: out.range_mm_filtered,
            stage: out.stage,
            touched: out.legs.map(|l| l.touched),
            contact: out.legs.map(|l| l.contact),
            leg_adjust_m: adjust,
            force_output_m: force,
            roll_output_m: out.attitude.roll * out.dt_s,
            pitch_output_m: out.attitude.pitch * out.dt_s,
            led: out.led,
        }
    }

    /// The pending truth with the foot slip since the previous one.
    fn truth_record(&mut self) -> Option<(Truth, [f64; 4])> {
        let t = self.truth.take()?;
        let prev = self.prev_truth.replace(t);
        let dt = prev.map_or(0.0, |p| t.time_s - p.time_s);
        let slip: [f64; 4] = std::array::from_fn(|i| match prev {
            Some(p) if t.foot_in_contact[i] && dt > 0.0 => {
                let dx = t.feet_m[i][0] - p.feet_m[i][0];
                let dy = t.feet_m[i][1] - p.feet_m[i][1];
                (dx * dx + dy * dy).sqrt() / dt
            }
            _ => 0.0,
        });
        Some((t, slip))
    }
}

impl Drop for DaemonRecorder {
    /// A recorder dropped without [`finish`](Self::finish) still completes its file (errors are
    /// logged by the writer).
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = self.close();
        }
    }
}

impl Observer for DaemonRecorder {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        for i in 0..SERVO_COUNT {
            if let Some(t) = report.readout.ticks(i) {
                self.present[i] = t;
            }
        }
        if let Some(g) = report.goals {
            self.last_goal_ticks = *g.ticks();
        }
        let step = report.output.map(|out| self.step_record(out));
        let truth = self.truth_record();
        let record = CycleRecord {
            tick: report.tick,
            host_ns: self.host_ns(report.host_time),
            sample: report.sample.copied(),
            step,
            goals: self.last_goal_ticks,
            present: self.present,
            read_mask: report.readout.read_mask(),
            health: report.health,
            overruns: report.faults.overruns,
            dropped_records: self.dropped.counts().records(),
            dropped_bus_packets: self.bus.dropped(),
            live_dropped: self
                .live
                .as_ref()
                .map(|l| (l.dropped(), l.client_dropped())),
            truth,
            bus_mark: self.bus.written(),
        };
        self.submit(Record::Cycle(record));
    }

    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        let record = EventRecord {
            host_ns: self.host_ns(host_time),
            board_time_us,
            event: *event,
        };
        self.submit(Record::Event(record));
    }
}

impl LandObserver for DaemonRecorder {
    fn bus_tap(&mut self) -> Option<BusTap> {
        self.take_bus_tap()
    }

    fn on_startup(&mut self, report: &StartupReport) {
        self.record_startup(report);
    }

    fn on_truth(&mut self, truth: &Truth) {
        self.set_truth(truth);
    }
}

/// The writer thread's state: the MCAP file and everything derived on the way to it.
struct Writer {
    recorder: Recorder,
    ring: BusRing,
    dropped: Arc<RecordDrops>,
    pacing: Pacing,
    host_origin_ns: u64,
    started: tokio::time::Instant,
    geometry: LegGeometry,
    flush_interval: Duration,
    stall: Option<Duration>,
    queue_capacity: usize,
    bus_capacity: usize,
    /// Servo IDs whose alarm has not cleared yet.
    alarmed: BTreeSet<u8>,
    last_cycle_ns: u64,
    /// Something was written since the last flush.
    dirty: bool,
    error: Option<RecordError>,
}

impl Writer {
    fn run(mut self, rx: Receiver<Job>) -> Result<RecordSummary, RecordError> {
        if let Some(stall) = self.stall.take() {
            std::thread::sleep(stall);
        }
        let mut next_flush = std::time::Instant::now() + self.flush_interval;
        while self.error.is_none() {
            let wait = next_flush
                .saturating_duration_since(std::time::Instant::now())
                .max(MIN_WRITER_WAIT);
            match rx.recv_timeout(wait) {
                Ok(Job::Record(Record::Cycle(c))) => self.cycle(&c),
                Ok(Job::Record(Record::Event(e))) => self.event(&e),
                Ok(Job::Startup(entries, mark)) => self.startup(&entries, mark),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            let now = std::time::Instant::now();
            if now >= next_flush {
                if self.dirty {
                    self.with(Recorder::flush_timed);
                    self.dirty = false;
                }
                next_flush = now + self.flush_interval;
            }
        }
        // From here on the control side sees a closed queue and never waits for us.
        drop(rx);
        self.close()
    }

    fn close(mut self) -> Result<RecordSummary, RecordError> {
        // What the bus did after the last cycle (the shutdown hold).
        self.drain_bus(u64::MAX, self.last_cycle_ns, None);
        let counters = self.ring.counters();
        let mut drops = self.dropped.counts();
        drops.bus_packets = counters.dropped();
        drops.bus_truncated = counters.truncated();
        if !drops.is_empty() {
            tracing::warn!(
                ?drops,
                "the recorder's writer fell behind: records were dropped"
            );
        }
        let entries = BTreeMap::from([
            ("dropped_cycles".to_owned(), drops.cycles.to_string()),
            ("dropped_events".to_owned(), drops.events.to_string()),
            (
                "dropped_bus_packets".to_owned(),
                drops.bus_packets.to_string(),
            ),
            (
                "truncated_bus_packets".to_owned(),
                drops.bus_truncated.to_string(),
            ),
            ("queue_capacity".to_owned(), self.queue_capacity.to_string()),
            ("bus_capacity".to_owned(), self.bus_capacity.to_string()),
        ]);
        self.with(|r| r.write_metadata(METADATA_RECORDER, &entries));
        let Self {
            recorder, error, ..
        } = self;
        match error {
            Some(e) => {
                // Complete the file as far as it goes; the first error is what matters.
                let _ = recorder.finish();
                Err(e)
            }
            None => {
                let mut summary = recorder.finish()?;
                summary.dropped = drops;
                Ok(summary)
            }
        }
    }

    fn host_ns(&self, host_time: Duration) -> u64 {
        let t = u64::try_from(host_time.as_nanos()).unwrap_or(u64::MAX);
        self.host_origin_ns.saturating_add(t)
    }

    /// Runs `f` on the recorder unless an earlier write failed; keeps the first error.
    fn with(&mut self, f: impl FnOnce(&mut Recorder) -> Result<(), RecordError>) {
        if self.error.is_some() {
            return;
        }
        match f(&mut self.recorder) {
            Ok(()) => self.dirty = true,
            Err(e) => {
                tracing::error!("recording stopped: {e}");
                self.error = Some(e);
            }
        }
    }

    fn startup(&mut self, entries: &BTreeMap<String, String>, mark: u64) {
        let host = self.host_ns(Duration::ZERO);
        self.drain_bus(mark, host, None);
        self.with(|r| r.write_metadata(METADATA_EEPROM, entries));
    }

    /// Writes the tapped bus packets numbered below `mark`. `cycle_host_ns` stamps them in
    /// lockstep.
    fn drain_bus(&mut self, mark: u64, cycle_host_ns: u64, board_time_us: Option<u64>) {
        while self.error.is_none() {
            let Some(slot) = self.ring.pop_before(mark) else {
                return;
            };
            let host = match self.pacing {
                Pacing::Lockstep => cycle_host_ns,
                Pacing::Realtime => self.host_ns(slot.t.saturating_duration_since(self.started)),
            };
            let dir = match slot.dir {
                Direction::ToBus => BusDir::Tx,
                Direction::FromBus | Direction::Discarded => BusDir::Rx,
            };
            let stamp = Stamp {
                host_time_ns: host,
                board_time_us,
            };
            let mut packet = BusPacket::new(stamp, dir, slot.bytes());
            if slot.dir == Direction::Discarded {
                packet.summary = format!("discarded: {}", packet.summary);
            }
            if slot.is_truncated() {
                packet.summary = format!(
                    "{} (truncated: first {} of {} bytes)",
                    packet.summary,
                    slot.bytes().len(),
                    slot.original_len()
                );
            }
            self.with(|r| r.write(&packet));
        }
    }

    fn cycle(&mut self, c: &CycleRecord) {
        let host = c.host_ns;
        self.last_cycle_ns = host;
        let board = c.sample.map(|s| s.time_us);
        let stamp = Stamp {
            host_time_ns: host,
            board_time_us: board,
        };
        self.drain_bus(c.bus_mark, host, board);
        if let Some(s) = &c.sample {
            let raw = TelemetryRaw::from_frame(&s.frame, s.time_us, host);
            self.with(|r| r.write(&raw));
        }
        if let Some(step) = &c.step {
            let estimate = Estimate {
                stamp,
                roll_rad: step.roll_rad,
                pitch_rad: step.pitch_rad,
                fsr_filtered: step.fsr_filtered,
                range_filtered_mm: step.range_filtered_mm,
            };
            let state = ControllerState {
                stamp,
                stage: step.stage,
                touched: step.touched,
                contact: step.contact,
                leg_adjust_m: step.leg_adjust_m,
                force_output_m: step.force_output_m,
                roll_output_m: step.roll_output_m,
                pitch_output_m: step.pitch_output_m,
                led: led(step.led),
            };
            self.with(|r| {
                r.write(&estimate)?;
                r.write(&state)
            });
        }
        let goals = Goals {
            stamp,
            ticks: c.goals,
            rad: c.goals.map(ticks_to_angle),
        };
        let p = c.present;
        let hip_foot: [f64; 4] = std::array::from_fn(|leg| {
            let l = Leg::from_index(leg).unwrap_or(Leg::LF);
            -self
                .geometry
                .hip_foot_from_ticks(l, [p[2 * leg], p[2 * leg + 1]])
                .1
        });
        let present = Present {
            stamp,
            ticks: p,
            read_mask: c.read_mask,
            rad: p.map(ticks_to_angle),
            hip_foot_m: hip_foot,
        };
        let link = link_health(c);
        self.with(|r| {
            r.write(&goals)?;
            r.write(&present)?;
            r.write(&link)
        });
        if let Some((t, slip)) = &c.truth {
            let truth = SimTruth {
                // The plant's own time is the board time of a simulated run.
                stamp: Stamp::new(host, (t.time_s * 1e6).round() as u64),
                com_m: t.com_m,
                vel_m_s: t.vel_m_s,
                rpy_rad: t.rpy_rad,
                feet_m: t.feet_m,
                normal_force_n: t.normal_force_n,
                slip_m_s: *slip,
                body_contact: t.body_contact,
                rope_tension_n: t.rope_tension_n,
            };
            self.with(|r| r.write(&truth));
        }
    }

    /// Writes `/events` for one daemon event: its `Display` text, a kind of its own and the
    /// leg, servo and alarm bits where they apply. When the last alarmed servo recovers, an
    /// `alarm` record with bits 0 and no servo follows ("every alarm cleared", which `replay`
    /// reads).
    fn event(&mut self, e: &EventRecord) {
        use crate::controller::Event as C;
        let stamp = Stamp {
            host_time_ns: e.host_ns,
            board_time_us: e.board_time_us,
        };
        let mut record = Event::new(stamp, EventKind::Fault, e.event.to_string());
        let mut alarms_cleared = false;
        match e.event {
            DaemonEvent::Controller(C::Touchdown(leg)) => {
                record.kind = EventKind::Touchdown;
                record.leg = Some(leg.index() as u8);
            }
            DaemonEvent::Controller(C::AllDown) => record.kind = EventKind::AllDown,
            DaemonEvent::Controller(C::Locked) => record.kind = EventKind::Lock,
            DaemonEvent::Controller(C::Reset) => record.kind = EventKind::Reset,
            DaemonEvent::Stage(_) => record.kind = EventKind::Stage,
            DaemonEvent::TelemetrySilent { .. } => record.kind = EventKind::TelemetrySilent,
            DaemonEvent::TelemetryBack => record.kind = EventKind::TelemetryBack,
            DaemonEvent::ServoFault {
                id,
                fault: ServoFault::Alarm { bits },
            } => {
                record.kind = EventKind::Alarm;
                record.servo_id = Some(id);
                record.bits = Some(bits);
                self.alarmed.insert(id);
            }
            DaemonEvent::ServoFault { id, .. } => {
                record.kind = EventKind::Fault;
                record.servo_id = Some(id);
                alarms_cleared = self.alarmed.remove(&id) && self.alarmed.is_empty();
            }
            DaemonEvent::ServoBack { id } => {
                record.kind = EventKind::ServoBack;
                record.servo_id = Some(id);
                alarms_cleared = self.alarmed.remove(&id) && self.alarmed.is_empty();
            }
            DaemonEvent::HoldStarted { .. } => record.kind = EventKind::Hold,
            DaemonEvent::Resumed { .. } => record.kind = EventKind::Resume,
            DaemonEvent::Tipped { .. } => record.kind = EventKind::Tipped,
            DaemonEvent::LegSaturated { leg } => {
                record.kind = EventKind::LegSaturated;
                record.leg = Some(leg.index() as u8);
            }
            DaemonEvent::Overrun { .. } => record.kind = EventKind::Overrun,
        }
        self.with(|r| r.write(&record));
        if alarms_cleared {
            let cleared = Event {
                bits: Some(0),
                ..Event::new(stamp, EventKind::Alarm, "every servo alarm cleared")
            };
            self.with(|r| r.write(&cleared));
        }
    }
}

fn link_health(c: &CycleRecord) -> LinkHealth {
    let h = &c.health;
    LinkHealth {
        stamp: Stamp::host(c.host_ns),
        telemetry_frames: h.telemetry.received,
        telemetry_lost_frames: h.telemetry.lost_frames,
        telemetry_bad_frames: h.telemetry.crc_failures,
        telemetry_dropped_bytes: h.telemetry.dropped_bytes,
        bus_requests: h.bus.sent,
        bus_replies: h.bus.received,
        bus_timeouts: h.bus.timeouts,
        bus_bad_replies: h.bus.checksum_failures + h.bus.wrong_id,
        bus_retries: h.bus.retries,
        cycles: u64::from(c.tick),
        cycle_overruns: u64::from(c.overruns),
        recorder_dropped_records: c.dropped_records,
        recorder_dropped_bus_packets: c.dropped_bus_packets,
        live_dropped_records: c.live_dropped.map(|d| d.0),
        live_client_dropped: c.live_dropped.map(|d| d.1),
        board_rx_dropped_bytes: None,
        board_rx_crc_failures: None,
        board_tx_overruns: None,
        board_bus_overruns: None,
    }
}

/// Errors of [`record_landing`].
#[derive(Debug, thiserror::Error)]
pub enum RecordLandError {
    /// The landing failed (the recording is still closed cleanly).
    #[error(transparent)]
    Land(#[from] LandError),
    /// The recording failed.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// `land --record`: lands `plan` in the simulator, recording everything to `path`, and closes
/// the file (also when the landing fails or `stop` fires).
pub async fn record_landing(
    plan: &LandPlan,
    path: &Path,
    note: &str,
    stop: &tokio::sync::watch::Receiver<bool>,
) -> Result<(LandSummary, RecordSummary), RecordLandError> {
    record_landing_with(plan, path, note, stop, None).await
}

/// [`record_landing`] with one more observer of the daemon (`--mavlink`, `--live`) beside the
/// recorder.
pub async fn record_landing_with(
    plan: &LandPlan,
    path: &Path,
    note: &str,
    stop: &tokio::sync::watch::Receiver<bool>,
    extra: Option<&mut dyn crate::daemon::Observer>,
) -> Result<(LandSummary, RecordSummary), RecordLandError> {
    let pacing = if plan.options.realtime {
        Pacing::Realtime
    } else {
        Pacing::Lockstep
    };
    let info = land_test_info(plan, note);
    let mut recorder = DaemonRecorder::create(
        path,
        &info,
        &plan.config,
        pacing,
        RecorderOptions::default(),
    )?;
    recorder.watch_live(extra.as_ref().and_then(|e| e.live_counters()));
    let landed = match extra {
        Some(second) => {
            let mut tee = crate::observe::Tee {
                first: &mut recorder,
                second,
            };
            crate::land::land_with(plan, Some(&mut tee), stop).await
        }
        None => crate::land::land_with(plan, Some(&mut recorder), stop).await,
    };
    let finished = recorder.finish();
    let summary = landed?;
    Ok((summary, finished?))
}
