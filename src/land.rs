//! `landing-gear land`: the simulator and the daemon in one process, connected through real
//! ptys (or in-memory links, [`Wire::Memory`]), performing one landing and summarising it.
//!
//! The daemon side is exactly what `run` uses against the prototype; it sees two byte streams
//! (serial devices over ptys) and nothing else. The summary's ground-truth part (CoM height, drift, slip, body contact)
//! comes from the simulator's plant, which the daemon itself never reads.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::faults::FaultConfig;
use landing_gear_hil::plant::{GroundTruth, Integrator};
use landing_gear_hil::scenario::{PlantModel, Scenario};
use landing_gear_hil::serve::{self, PtyLinks, ServeConfig, ServeError, SimHandle};
use landing_gear_protocol::link::{Arrangement, Pacing};
use serde::Serialize;

use crate::bus::BusTap;
use crate::config::{ConfigError, DaemonConfig};
use crate::controller::{AttitudeLaw, Event, LockMode, Stage};
use crate::cycle::{CycleEvent, FaultCounts, TIPPED_RAD};
use crate::daemon::{
    CycleReport, Daemon, DaemonError, DaemonEvent, Observer, PortNames, StartupReport, StopReason,
};
use crate::health::{HealthSnapshot, LinkHealth};
use crate::transport::{open_serial, TransportError};

/// Longest `--after-lock` time: enough for the thesis' settling checks, short enough that a
/// mistyped value cannot run a landing for hours.
pub const MAX_AFTER_LOCK: Duration = Duration::from_secs(60);

/// The balanced band of the thesis' lock (0.01 rad, App. C), deg: the band the tilt after the
/// lock is judged against ([`AfterLock::within_band`]).
pub const LOCK_BAND_DEG: f64 = 0.57;

/// The daemon configuration `land` uses unless `--config` names another file.
pub const DEFAULT_SIM_CONFIG: &str = include_str!("../config/sim.toml");

/// Errors of `land`.
#[derive(Debug, thiserror::Error)]
pub enum LandError {
    /// Bad usage or configuration (exit code 2).
    #[error("{0}")]
    Usage(String),
    /// The daemon configuration is invalid (exit code 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The scenario file is invalid (exit code 2).
    #[error(transparent)]
    Scenario(#[from] landing_gear_hil::scenario::ScenarioError),
    /// The simulator could not start.
    #[error("simulator: {0}")]
    Sim(String),
    /// A pty could not be opened.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The daemon failed.
    #[error(transparent)]
    Daemon(#[from] DaemonError),
    /// The daemon did not reach a cycle in time.
    #[error("timed out: {0}")]
    Timeout(String),
}

impl LandError {
    /// True for usage and configuration errors (exit code 2).
    pub fn is_usage(&self) -> bool {
        matches!(self, Self::Usage(_) | Self::Config(_) | Self::Scenario(_))
    }

    /// The exit code of this error: 2 usage or configuration, 3 hardware, start-up or port.
    pub fn exit_code(&self) -> u8 {
        if self.is_usage() {
            2
        } else {
            3
        }
    }
}

/// What to land and how.
#[derive(Debug, Clone)]
pub struct LandOptions {
    /// Built-in scenario name or scenario file.
    pub scenario: String,
    /// Attitude law override.
    pub controller: Option<AttitudeLaw>,
    /// Lock mode override (the configuration's `[controller] lock`).
    pub lock: Option<LockMode>,
    /// Control rate override, Hz.
    pub rate_hz: Option<u32>,
    /// Wall-clock pacing instead of lockstep.
    pub realtime: bool,
    /// Seed override (sensor noise, faults).
    pub seed: Option<u64>,
    /// Daemon configuration file; `None` uses the built-in `config/sim.toml`.
    pub config: Option<PathBuf>,
    /// Single-link arrangement instead of split ports.
    pub single_link: bool,
    /// Fault specification for the simulator (`sim --faults` syntax).
    pub faults: Option<String>,
    /// Time to keep running after the lock to measure the final attitude and the drift after
    /// the lock (at most [`MAX_AFTER_LOCK`]); a lock before the scenario's end gets all of it.
    pub settle_after_lock: Duration,
    /// What connects the daemon to the simulator.
    pub wire: Wire,
    /// Plant integrator override (the scenario's `[plant] integrator`).
    pub integrator: Option<Integrator>,
    /// Write the configuration's EEPROM values (the angle limits) to the simulated servos where
    /// they differ, as `run --write-eeprom` does; without it a difference refuses to start. The
    /// simulator's servos power up with the prototype's App. C limits, so a configuration with
    /// other limits (config/sim_planar.toml: the thesis simulation's legs) needs it.
    pub write_eeprom: bool,
}

/// `--integrator` of `land` and `sweep`: the plant's integration scheme. Leapfrog keeps RK4's
/// energy bound with half its evaluations (`hil/tests/plant_integrators.rs`); its landings' true
/// peaks differ from RK4's on average less than RK4's own do when its step is halved
/// (`tests/plant_integrators.rs`, slope20 and steps12, seeds 1-5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IntegratorArg {
    /// Classical RK4 at 1 ms (the reference; the plant files' default).
    Rk4,
    /// Leapfrog with contact sub-steps (one evaluation a step in flight, two in foot contact;
    /// RK4 four): landings about 1.5x as fast (the README's Benchmarks table).
    Leapfrog,
}

impl From<IntegratorArg> for Integrator {
    fn from(a: IntegratorArg) -> Integrator {
        match a {
            IntegratorArg::Rk4 => Integrator::Rk4,
            IntegratorArg::Leapfrog => Integrator::Leapfrog,
        }
    }
}

/// What connects the daemon to the simulator in `land`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Wire {
    /// Kernel ptys served by the simulator's thread: the daemon opens serial devices, as `run` does.
    #[default]
    Ptys,
    /// In-memory duplex links, the simulator a task on the daemon's runtime (run it on a
    /// current-thread runtime so every lockstep hand-off is a task switch).
    Memory,
}

/// The runtime a landing over [`Wire::Memory`] runs on: one thread for the daemon and the
/// simulator's task. In lockstep its clock is paused and advances only when both wait, so every
/// timeout (a lost frame, a reply that never comes) is decided in virtual time: the outcome is
/// the same on an idle machine and a loaded one, and a lost frame costs no wall time. In real
/// time the clock is the system's.
pub fn memory_runtime(realtime: bool) -> std::io::Result<tokio::runtime::Runtime> {
    let mut builder = tokio::runtime::Builder::new_current_thread();
    builder.enable_all();
    if !realtime {
        builder.start_paused(true);
    }
    builder.build()
}

/// The runtime the daemon runs on over serial ports (`run`, `land --wire ptys`, the bench
/// tools): one thread, which both polls the ports and runs the control loop. With worker threads
/// and the loop in `block_on` on the main thread, each reply's readiness came to a worker, which
/// then woke the main thread: a thread hand-off per bus transaction (about 100 us of a 6.3 ms
/// cycle at Return Delay 500 us, `cargo bench --bench daemon_cycle -- ptys`). The recorder, the
/// live view and MAVLink run on their own threads and the simulator of `land` on its own, so
/// nothing else competes for this one.
pub fn ports_runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
}

/// The runtime `land` builds for a landing over `wire`: [`ports_runtime`] or
/// [`memory_runtime`] (paused in lockstep unless `realtime`).
pub fn landing_runtime(wire: Wire, realtime: bool) -> std::io::Result<tokio::runtime::Runtime> {
    match wire {
        Wire::Ptys => ports_runtime(),
        Wire::Memory => memory_runtime(realtime),
    }
}

impl Default for LandOptions {
    fn default() -> Self {
        Self {
            scenario: "slope20".to_owned(),
            controller: None,
            lock: None,
            rate_hz: None,
            realtime: false,
            seed: None,
            config: None,
            single_link: false,
            faults: None,
            settle_after_lock: Duration::from_secs(1),
            wire: Wire::Ptys,
            integrator: None,
            write_eeprom: false,
        }
    }
}

/// The landing summary printed by `land` (and as one JSON object with `--json`).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct LandSummary {
    /// Scenario name.
    pub scenario: String,
    /// Attitude law.
    pub controller: String,
    /// Control rate, Hz.
    pub rate_hz: u32,
    /// Seed used.
    pub seed: u64,
    /// Lockstep or realtime.
    pub clock: String,
    /// Legs the daemon's configuration declares (`[controller] legs`: 4, or 2 for the planar
    /// gear); the per-leg arrays keep four entries, of which the first `legs` are the gear's.
    pub legs: u8,
    /// Whether the landing locked.
    pub locked: bool,
    /// Per-leg touchdown times (s, board time), leg order LF, RF, LB, RB.
    pub touchdown_s: [Option<f64>; 4],
    /// Time all four legs had touched (s).
    pub all_down_s: Option<f64>,
    /// Lock time (s).
    pub lock_s: Option<f64>,
    /// First touchdown to lock (s).
    pub touchdown_to_lock_s: Option<f64>,
    /// Peak |roll| estimated by the daemon between first touchdown and lock, degrees.
    pub peak_roll_deg: f64,
    /// Peak |pitch| estimated by the daemon between first touchdown and lock, degrees.
    pub peak_pitch_deg: f64,
    /// |roll| estimated at the end, degrees.
    pub final_roll_deg: f64,
    /// |pitch| estimated at the end, degrees.
    pub final_pitch_deg: f64,
    /// Filtered FSR counts at lock, leg order.
    pub fsr_at_lock: Option<[f64; 4]>,
    /// Ground truth: peak |roll| between first touchdown and lock, degrees.
    pub true_peak_roll_deg: f64,
    /// Ground truth: peak |pitch| between first touchdown and lock, degrees.
    pub true_peak_pitch_deg: f64,
    /// Ground truth: |roll| at the end, degrees.
    pub true_final_roll_deg: f64,
    /// Ground truth: |pitch| at the end, degrees.
    pub true_final_pitch_deg: f64,
    /// Ground truth: foot normal forces at lock, N.
    pub foot_forces_at_lock_n: Option<[f64; 4]>,
    /// Ground truth: feet carrying load at the end (normal force above 1 N).
    pub feet_loaded: u8,
    /// Ground truth: CoM height above the world origin at the end, m.
    pub com_height_m: f64,
    /// Ground truth: horizontal CoM drift from first touchdown to the end, m.
    pub horizontal_drift_m: f64,
    /// Ground truth: horizontal displacement of the main body's origin from first touchdown to
    /// the end, m. For the planar model that is the lateral shift of `y_B`, the coordinate
    /// thesis 3.2 calls "the position of the CoM" (`r_cm = [y_B, z_B]`, the body's own CoM,
    /// legs excluded), which Fig. 5-9 plots as "y-CoM position" (5.4.2).
    pub body_shift_m: f64,
    /// Ground truth: largest foot slip from its touchdown point, m.
    pub max_foot_slip_m: f64,
    /// Ground truth: anything but the feet touched the ground (at any time of the run).
    pub body_contact: bool,
    /// Ground truth: simulated time the body first touched the ground, s.
    pub body_contact_s: Option<f64>,
    /// Ground truth: deepest body penetration into the ground, m (0 without body contact).
    pub body_contact_depth_m: f64,
    /// Landing resets (the gear lifted, or a flight controller's reset): the touchdown, lock
    /// and peak figures describe the landing after the last one.
    pub resets: u32,
    /// Ground truth from the lock to the end of the run (`None` when it never locked).
    pub after_lock: Option<AfterLock>,
    /// Simulated duration of the run, s.
    pub duration_s: f64,
    /// Cycles run.
    pub cycles: u32,
    /// Why the run ended.
    pub stop: String,
    /// Link health counters at the end.
    pub health: HealthSnapshot,
    /// Every fault the daemon reported, in order (time in s, text).
    pub faults: Vec<FaultNote>,
    /// Fault counts (servo faults, silences, holds, overruns, tip-overs, saturated legs).
    pub fault_counts: FaultCounts,
    /// Servos faulted when the run ended: (ID, why).
    pub servos_faulted_at_end: Vec<(u8, String)>,
    /// The gear tipped: estimated or true |roll| or |pitch| beyond 45 deg.
    pub tipped: bool,
    /// Legs that sat at their stroke limit while the body was not level.
    pub saturated_legs: Vec<String>,
    /// The daemon's error, when it stopped on one (start-up, a vanished port).
    pub error: Option<String>,
    /// The error came before the first cycle (start-up).
    pub startup_failed: bool,
    /// A link vanished during the run.
    pub port_lost: bool,
    /// Goal Positions the simulated servos received, per servo: (writes, min, max) as seen on
    /// the simulator's side of the wire.
    pub wire_goals: [(u64, u16, u16); 8],
    /// Of those writes, how many each servo refused (outside its EEPROM angle limits).
    pub wire_goals_refused: [u64; 8],
    /// `--live`: records published to and dropped before the live server, and messages dropped
    /// for slow clients, in total and per client (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<crate::live::LiveStats>,
    /// One line: what happened (locked; not locked and why).
    pub verdict: String,
    /// The exit code `land` returns for this landing (0 locked, 1 not locked, 3 a servo or a
    /// link faulted at the end, 4 tipped or body contact).
    pub exit_code: u8,
}

/// Ground truth from the lock to the end of the run: how far the locked gear drifted.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct AfterLock {
    /// Simulated time from the lock to the end of the run, s.
    pub duration_s: f64,
    /// Peak true |roll| after the lock, deg.
    pub true_peak_roll_deg: f64,
    /// Peak true |pitch| after the lock, deg.
    pub true_peak_pitch_deg: f64,
    /// True roll at the end minus at the lock, deg.
    pub roll_drift_deg: f64,
    /// True pitch at the end minus at the lock, deg.
    pub pitch_drift_deg: f64,
    /// Horizontal CoM displacement from the lock to the end, m.
    pub com_horizontal_m: f64,
    /// Vertical CoM displacement from the lock to the end, m (negative = sank).
    pub com_vertical_m: f64,
}

impl AfterLock {
    /// True when the run went on at least `for_s` after the lock and the true |roll| and
    /// |pitch| stayed within `band_deg` all that time.
    pub fn within_band(&self, band_deg: f64, for_s: f64) -> bool {
        self.duration_s + 1e-9 >= for_s
            && self.true_peak_roll_deg <= band_deg
            && self.true_peak_pitch_deg <= band_deg
    }
}

/// A fault as the summary lists it.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FaultNote {
    /// Host time, s.
    pub t_s: f64,
    /// What the daemon said.
    pub text: String,
}

impl LandSummary {
    /// Human-readable multi-line summary.
    pub fn to_text(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let opt = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |t| format!("{t:.2} s"));
        let _ = writeln!(
            s,
            "landing {} with {} at {} Hz ({}, seed {}): {}",
            self.scenario,
            self.controller,
            self.rate_hz,
            self.clock,
            self.seed,
            if self.locked { "LOCKED" } else { "NOT LOCKED" }
        );
        // Only the gear's own legs: a two-legged gear has no LB/RB to report (0 = unknown: all).
        let n = match usize::from(self.legs) {
            0 => 4,
            n => n.min(4),
        };
        let legs = &["LF", "RF", "LB", "RB"][..n];
        let per_leg = |f: &[f64; 4], digits: usize| -> String {
            legs.iter()
                .zip(f)
                .map(|(l, v)| format!("{l} {v:.digits$}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let td: Vec<String> = legs
            .iter()
            .zip(self.touchdown_s.iter())
            .map(|(l, t)| format!("{l} {}", opt(*t)))
            .collect();
        let _ = writeln!(s, "  touchdown      {}", td.join(", "));
        let _ = writeln!(
            s,
            "  all legs down  {}   lock {}   first touchdown -> lock {}",
            opt(self.all_down_s),
            opt(self.lock_s),
            opt(self.touchdown_to_lock_s)
        );
        let _ = writeln!(
            s,
            "  attitude (IMU) peak |roll| {:.2} deg, |pitch| {:.2} deg; final {:.2} / {:.2} deg",
            self.peak_roll_deg, self.peak_pitch_deg, self.final_roll_deg, self.final_pitch_deg
        );
        let _ = writeln!(
            s,
            "  attitude (true) peak |roll| {:.2} deg, |pitch| {:.2} deg; final {:.2} / {:.2} deg",
            self.true_peak_roll_deg,
            self.true_peak_pitch_deg,
            self.true_final_roll_deg,
            self.true_final_pitch_deg
        );
        if let Some(f) = self.fsr_at_lock {
            let _ = writeln!(s, "  FSR at lock    {} counts", per_leg(&f, 0));
        }
        if let Some(f) = self.foot_forces_at_lock_n {
            let _ = writeln!(s, "  forces at lock {} N (true)", per_leg(&f, 2));
        }
        let _ = writeln!(
            s,
            "  truth          CoM height {:.3} m, drift {:.3} m (body {:.3} m), max foot slip {:.4} m, feet loaded {}/{n}, body contact {}",
            self.com_height_m,
            self.horizontal_drift_m,
            self.body_shift_m,
            self.max_foot_slip_m,
            self.feet_loaded,
            if self.body_contact { "YES" } else { "no" }
        );
        if let Some(t) = self.body_contact_s {
            let _ = writeln!(
                s,
                "  body contact   first at {t:.2} s, deepest {:.4} m",
                self.body_contact_depth_m
            );
        }
        if let Some(a) = &self.after_lock {
            let _ = writeln!(
                s,
                "  after lock     {:.2} s: true peak |roll| {:.2} deg, |pitch| {:.2} deg; drift roll {:+.2} deg, pitch {:+.2} deg, CoM {:.3} m horizontal, {:+.3} m vertical",
                a.duration_s,
                a.true_peak_roll_deg,
                a.true_peak_pitch_deg,
                a.roll_drift_deg,
                a.pitch_drift_deg,
                a.com_horizontal_m,
                a.com_vertical_m
            );
        }
        if self.resets > 0 {
            let _ = writeln!(
                s,
                "  resets         {} (figures above are of the landing after the last)",
                self.resets
            );
        }
        let b = &self.health.bus;
        let t = &self.health.telemetry;
        let _ = writeln!(
            s,
            "  bus            sent {} received {} timeouts {} checksum failures {} dropped bytes {} wrong id {} retries {}",
            b.sent, b.received, b.timeouts, b.checksum_failures, b.dropped_bytes, b.wrong_id, b.retries
        );
        let _ = writeln!(
            s,
            "  telemetry      sent {} received {} lost frames {} crc failures {} dropped bytes {} timeouts {}",
            t.sent, t.received, t.lost_frames, t.crc_failures, t.dropped_bytes, t.timeouts
        );
        let _ = writeln!(
            s,
            "  run            {} cycles, {:.2} s simulated, stopped: {}",
            self.cycles, self.duration_s, self.stop
        );
        let c = &self.fault_counts;
        let _ = writeln!(
            s,
            "  faults         {} servo, {} telemetry silences, {} holds ({} cycles), {} overruns, {} tipped, {} saturated legs, {} suspect reads set aside",
            c.servo_faults, c.telemetry_silences, c.holds, c.hold_cycles, c.overruns, c.tipped, c.saturated_legs, c.suspect_reads
        );
        for f in &self.faults {
            let _ = writeln!(s, "    {:7.2} s  {}", f.t_s, f.text);
        }
        if let Some(l) = &self.live {
            let _ = writeln!(
                s,
                "  live view      {} records published, {} dropped (publisher queue full), {} messages dropped for slow clients",
                l.published, l.dropped, l.client_dropped
            );
            for c in &l.clients {
                let _ = writeln!(
                    s,
                    "    client {}  {} frames sent, {} messages dropped{}",
                    c.addr,
                    c.sent,
                    c.dropped,
                    if c.disconnected_slow {
                        " (disconnected: control backlog full)"
                    } else {
                        ""
                    }
                );
            }
        }
        let _ = writeln!(
            s,
            "  verdict        {} (exit {})",
            self.verdict, self.exit_code
        );
        s
    }

    /// Fills `verdict` and `exit_code` from the other fields.
    pub fn conclude(&mut self) {
        let (code, verdict) = if let Some(e) = self.error.as_ref().filter(|_| !self.tipped) {
            (3, format!("NOT LOCKED: {e}"))
        } else if self.tipped || self.body_contact {
            (
                4,
                format!(
                    "NOT LOCKED: {}",
                    if self.tipped {
                        "the gear tipped"
                    } else {
                        "body contact"
                    }
                ),
            )
        } else if !self.servos_faulted_at_end.is_empty() {
            let list: Vec<String> = self
                .servos_faulted_at_end
                .iter()
                .map(|(id, why)| format!("servo {id} {why}"))
                .collect();
            (3, format!("NOT LOCKED: {}", list.join("; ")))
        } else if self.locked {
            (0, "LOCKED".to_owned())
        } else if !self.saturated_legs.is_empty() {
            (
                1,
                format!(
                    "NOT LOCKED: legs {} saturated (at the stroke limit, body not level)",
                    self.saturated_legs.join(", ")
                ),
            )
        } else if self.fault_counts.telemetry_silences > 0 && self.lock_s.is_none() {
            (
                1,
                format!("NOT LOCKED: telemetry silent, stopped: {}", self.stop),
            )
        } else {
            (1, format!("NOT LOCKED, stopped: {}", self.stop))
        };
        self.exit_code = code;
        self.verdict = verdict;
    }
}

/// An observer of a simulated landing: the daemon's cycles and events, plus what only `land`
/// can give (the recorder uses all of it).
pub trait LandObserver: Observer {
    /// A tap to install on the daemon's bus before start-up, to see every packet.
    fn bus_tap(&mut self) -> Option<BusTap> {
        None
    }
    /// The start-up checks' report (servo identities, EEPROM values read).
    fn on_startup(&mut self, _report: &StartupReport) {}
    /// The plant's ground truth of this cycle, called just before [`Observer::on_cycle`].
    fn on_truth(&mut self, _truth: &crate::record::Truth) {}
}

/// A plain [`Observer`] as a [`LandObserver`] without the extra hooks.
struct PlainObserver<'a>(&'a mut dyn Observer);

impl Observer for PlainObserver<'_> {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        self.0.on_cycle(report);
    }
    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        self.0.on_event(host_time, board_time_us, event);
    }
    fn take_landing_reset(&mut self) -> bool {
        self.0.take_landing_reset()
    }
}

impl LandObserver for PlainObserver<'_> {}

/// Builds the summary from the daemon's cycles and the simulator's ground truth.
struct SummaryObserver<'s, 'e> {
    sim: &'s SimHandle<VirtualBoard>,
    summary: LandSummary,
    first_touchdown: Option<f64>,
    lock_time: Option<f64>,
    drift_origin: Option<[f64; 2]>,
    /// The body origin (world x, y) at the first touchdown: the origin of `body_shift_m`.
    body_origin: Option<[f64; 2]>,
    /// The plant's truth at the lock: the origin of [`LandSummary::after_lock`].
    lock_truth: Option<GroundTruth>,
    last_truth: Option<GroundTruth>,
    extra: Option<&'e mut dyn LandObserver>,
}

impl SummaryObserver<'_, '_> {
    fn window_open(&self) -> bool {
        self.first_touchdown.is_some() && self.lock_time.is_none()
    }

    /// A landing reset: the landing starts over, so does everything the summary says about
    /// it. Tipping, body contact and faults are of the whole run and stay.
    fn restart_landing(&mut self) {
        let s = &mut self.summary;
        s.resets = s.resets.saturating_add(1);
        s.touchdown_s = [None; 4];
        s.all_down_s = None;
        s.lock_s = None;
        s.locked = false;
        s.fsr_at_lock = None;
        s.foot_forces_at_lock_n = None;
        s.peak_roll_deg = 0.0;
        s.peak_pitch_deg = 0.0;
        s.true_peak_roll_deg = 0.0;
        s.true_peak_pitch_deg = 0.0;
        s.after_lock = None;
        self.first_touchdown = None;
        self.lock_time = None;
        self.drift_origin = None;
        self.body_origin = None;
        self.lock_truth = None;
    }
}

/// The drift from the lock (`at`) to `now`, with the peaks of `prev` carried on.
fn after_lock(at: &GroundTruth, now: &GroundTruth, prev: Option<AfterLock>) -> AfterLock {
    let prev = prev.unwrap_or_default();
    let (dx, dy) = (
        now.com_position[0] - at.com_position[0],
        now.com_position[1] - at.com_position[1],
    );
    AfterLock {
        duration_s: (now.time - at.time).max(0.0),
        true_peak_roll_deg: prev.true_peak_roll_deg.max(now.roll.to_degrees().abs()),
        true_peak_pitch_deg: prev.true_peak_pitch_deg.max(now.pitch.to_degrees().abs()),
        roll_drift_deg: (now.roll - at.roll).to_degrees(),
        pitch_drift_deg: (now.pitch - at.pitch).to_degrees(),
        com_horizontal_m: dx.hypot(dy),
        com_vertical_m: now.com_position[2] - at.com_position[2],
    }
}

impl Observer for SummaryObserver<'_, '_> {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        let truth = self.sim.truth();
        let t = report.host_time.as_secs_f64();
        self.summary.cycles = report.tick;
        self.summary.duration_s = t;
        if let Some(out) = report.output {
            tracing::debug!(
                t,
                stage = ?out.stage,
                roll_deg = out.roll_rad.to_degrees(),
                pitch_deg = out.pitch_rad.to_degrees(),
                true_roll_deg = truth.roll.to_degrees(),
                true_pitch_deg = truth.pitch.to_degrees(),
                fsr = ?out.legs.map(|l| l.fsr_filtered.round()),
                adjust_mm = ?out.legs.map(|l| (l.adjust_m * 1000.0).round()),
                vz_mm_s = ?out.legs.map(|l| (l.vz_m_s * 1000.0).round()),
                forces_n = ?truth.foot_normal_force.map(|f| (f * 10.0).round() / 10.0),
                rope_n = truth.rope_tension,
                thrust_n = truth.thrust,
                gyro = ?report.sample.map(|s| s.frame.gyro),
                true_w = ?truth.angular_velocity_body.map(|w| (w.to_degrees() * 10.0).round() / 10.0),
                yaw = truth.yaw.to_degrees(),
                "cycle"
            );
            let roll = out.roll_rad.to_degrees().abs();
            let pitch = out.pitch_rad.to_degrees().abs();
            if self.window_open() {
                self.summary.peak_roll_deg = self.summary.peak_roll_deg.max(roll);
                self.summary.peak_pitch_deg = self.summary.peak_pitch_deg.max(pitch);
            }
            self.summary.final_roll_deg = roll;
            self.summary.final_pitch_deg = pitch;
            if out.stage == Stage::Locked && self.summary.fsr_at_lock.is_none() {
                self.summary.fsr_at_lock = Some(std::array::from_fn(|i| out.legs[i].fsr_filtered));
                self.summary.foot_forces_at_lock_n = Some(truth.foot_normal_force);
            }
        }
        if self.window_open() {
            self.summary.true_peak_roll_deg = self
                .summary
                .true_peak_roll_deg
                .max(truth.roll.to_degrees().abs());
            self.summary.true_peak_pitch_deg = self
                .summary
                .true_peak_pitch_deg
                .max(truth.pitch.to_degrees().abs());
        }
        self.summary.health = report.health;
        self.summary.fault_counts = report.faults;
        if truth.roll.abs() > TIPPED_RAD || truth.pitch.abs() > TIPPED_RAD {
            self.summary.tipped = true;
        }
        if let Some(at) = &self.lock_truth {
            self.summary.after_lock = Some(after_lock(at, &truth, self.summary.after_lock));
        }
        // `crashed` latches a touch between two cycles too; it is stamped at the cycle that saw it.
        if (truth.body_contact || truth.crashed) && self.summary.body_contact_s.is_none() {
            self.summary.body_contact_s = Some(truth.time);
        }
        self.summary.body_contact_depth_m = truth.max_body_penetration;
        if let Some(extra) = self.extra.as_deref_mut() {
            extra.on_truth(&recorder_truth(&truth));
            extra.on_cycle(report);
        }
        self.last_truth = Some(truth);
    }

    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        let t = board_time_us.map_or(host_time.as_secs_f64(), |us| us as f64 * 1e-6);
        match event {
            DaemonEvent::Controller(Event::Touchdown(leg)) => {
                let i = leg.index();
                if self.summary.touchdown_s[i].is_none() {
                    self.summary.touchdown_s[i] = Some(t);
                }
                if self.first_touchdown.is_none() {
                    self.first_touchdown = Some(t);
                    let truth = self.sim.truth();
                    self.drift_origin = Some([truth.com_position[0], truth.com_position[1]]);
                    self.body_origin = Some([truth.body_position[0], truth.body_position[1]]);
                }
            }
            DaemonEvent::Controller(Event::AllDown) if self.summary.all_down_s.is_none() => {
                self.summary.all_down_s = Some(t);
            }
            DaemonEvent::Controller(Event::Locked) if self.lock_time.is_none() => {
                self.lock_time = Some(t);
                self.summary.lock_s = Some(t);
                self.summary.locked = true;
                let truth = self.sim.truth();
                self.summary.after_lock = Some(after_lock(&truth, &truth, None));
                self.lock_truth = Some(truth);
            }
            // A reset (the gear lifted) starts the landing over.
            DaemonEvent::Controller(Event::Reset) => self.restart_landing(),
            CycleEvent::Tipped { .. } => self.summary.tipped = true,
            CycleEvent::LegSaturated { leg } => {
                self.summary.saturated_legs.push(format!("{leg:?}"));
            }
            _ => {}
        }
        if event.is_fault() {
            self.summary.faults.push(FaultNote {
                t_s: host_time.as_secs_f64(),
                text: event.to_string(),
            });
        }
        if let Some(extra) = self.extra.as_deref_mut() {
            extra.on_event(host_time, board_time_us, event);
        }
    }

    fn take_landing_reset(&mut self) -> bool {
        self.extra
            .as_deref_mut()
            .is_some_and(|e| e.take_landing_reset())
    }
}

/// The plant's ground truth in the recorder's own type (the recorder does not know hil/).
fn recorder_truth(t: &GroundTruth) -> crate::record::Truth {
    crate::record::Truth {
        time_s: t.time,
        com_m: t.com_position,
        vel_m_s: t.com_velocity,
        rpy_rad: [t.roll, t.pitch, t.yaw],
        feet_m: t.feet_world,
        foot_in_contact: t.foot_in_contact,
        normal_force_n: t.foot_normal_force,
        body_contact: t.body_contact,
        rope_tension_n: t.rope_tension,
    }
}

fn law_name(law: AttitudeLaw) -> &'static str {
    match law {
        AttitudeLaw::Pd => "pd",
        AttitudeLaw::Smc => "smc",
        AttitudeLaw::SuperTwisting => "super-twisting",
    }
}

/// Everything `land` resolved before starting: what the recorder stores as metadata.
#[derive(Debug, Clone)]
pub struct LandPlan {
    /// The scenario.
    pub scenario: Scenario,
    /// The daemon configuration after overrides.
    pub config: DaemonConfig,
    /// The daemon configuration's TOML source.
    pub config_source: String,
    /// Seed.
    pub seed: u64,
    /// Options as given.
    pub options: LandOptions,
}

impl LandOptions {
    /// Loads and checks the scenario and daemon configuration, applying overrides.
    pub fn plan(&self) -> Result<LandPlan, LandError> {
        let mut scenario = Scenario::resolve(&self.scenario)?;
        if let Some(integrator) = self.integrator {
            scenario.set_integrator(integrator)?;
        }
        // Without --config, a scenario's `daemon_config` (e.g. the planar scenarios name
        // config/sim_planar.toml) wins over the built-in config/sim.toml.
        let path = self
            .config
            .clone()
            .or_else(|| scenario.daemon_config_path());
        let (source, file) = match &path {
            Some(p) => (
                std::fs::read_to_string(p)
                    .map_err(|e| LandError::Usage(format!("cannot read {}: {e}", p.display())))?,
                p.clone(),
            ),
            None => (
                DEFAULT_SIM_CONFIG.to_owned(),
                PathBuf::from("config/sim.toml"),
            ),
        };
        let mut config = DaemonConfig::from_toml_str(&source, &file)?;
        // The daemon cannot tell (it would wait for servos 5-8 and stop with "servos missing");
        // the harness knows both files and says so plainly.
        let planar = scenario.plant.model == PlantModel::Planar;
        if planar != (config.controller.legs == 2) {
            return Err(LandError::Usage(format!(
                "scenario {} has {} legs but {} declares `[controller] legs = {}`{}",
                scenario.name,
                if planar { 2 } else { 4 },
                file.display(),
                config.controller.legs,
                if planar {
                    " (use config/sim_planar.toml, or omit --config to use the scenario's daemon_config)"
                } else {
                    ""
                }
            )));
        }
        if let Some(law) = self.controller {
            config.controller.attitude = law;
        }
        if let Some(lock) = self.lock {
            config.controller.lock = lock;
        }
        if let Some(rate) = self.rate_hz {
            if !(1..=1000).contains(&rate) {
                return Err(LandError::Usage(format!(
                    "--rate {rate}: must be 1..=1000 Hz"
                )));
            }
            config.cycle.rate_hz = rate;
        }
        if self.settle_after_lock > MAX_AFTER_LOCK {
            return Err(LandError::Usage(format!(
                "after-lock time {:?}: must be at most {:?}",
                self.settle_after_lock, MAX_AFTER_LOCK
            )));
        }
        config.link.arrangement = if self.single_link {
            Arrangement::Single
        } else {
            Arrangement::Split
        };
        let seed = self.seed.unwrap_or(scenario.run.seed);
        Ok(LandPlan {
            scenario,
            config,
            config_source: source,
            seed,
            options: self.clone(),
        })
    }
}

/// Starts the simulator on ptys, runs the daemon through them until the landing locks (plus the
/// settle time) or the scenario's duration ends, and returns the summary.
pub async fn land(
    plan: &LandPlan,
    extra: Option<&mut dyn Observer>,
    stop: &tokio::sync::watch::Receiver<bool>,
) -> Result<LandSummary, LandError> {
    let mut plain = extra.map(PlainObserver);
    land_with(
        plan,
        plain.as_mut().map(|p| p as &mut dyn LandObserver),
        stop,
    )
    .await
}

/// [`land`] with a [`LandObserver`]: it also gets a bus tap, the start-up report and the plant's
/// ground truth each cycle (what `land --record` needs).
pub async fn land_with(
    plan: &LandPlan,
    extra: Option<&mut dyn LandObserver>,
    stop: &tokio::sync::watch::Receiver<bool>,
) -> Result<LandSummary, LandError> {
    let opts = &plan.options;
    let scenario = &plan.scenario;
    let config = plan.config.clone();
    let arrangement = if opts.single_link {
        Arrangement::Single
    } else {
        Arrangement::Split
    };
    let board = VirtualBoard::new(scenario, arrangement, plan.seed)
        .map_err(|e| LandError::Sim(e.to_string()))?;
    let clock = if opts.realtime {
        Pacing::Realtime
    } else {
        Pacing::Lockstep
    };
    let mut serve_cfg = ServeConfig::for_scenario(scenario, clock, plan.seed);
    // The daemon decides when the run ends; the scenario's duration bounds the cycle count.
    serve_cfg.end_us = None;
    serve_cfg.bus_timing = opts.realtime;
    serve_cfg.bus_baud = config.link.baud;
    if let Some(spec) = &opts.faults {
        let mut faults: FaultConfig = serve_cfg.faults.clone();
        faults
            .apply_spec(spec)
            .map_err(|e| LandError::Usage(format!("--faults: {e}")))?;
        serve_cfg.fault_seed = faults.effective_seed(plan.seed);
        serve_cfg.faults = faults;
    }
    let (sim, served) = match opts.wire {
        Wire::Ptys => (
            serve::start_pty(board, &serve_cfg, &PtyLinks::default())
                .map_err(|e| LandError::Sim(e.to_string()))?,
            None,
        ),
        Wire::Memory => {
            let (sim, host, task) = serve::start_memory_task(board, &serve_cfg)
                .map_err(|e| LandError::Sim(e.to_string()))?;
            (sim, Some((host, tokio::spawn(task))))
        }
    };

    let health = Arc::new(LinkHealth::new());
    let pacing = if opts.realtime {
        Pacing::Realtime
    } else {
        Pacing::Lockstep
    };
    let max_cycles = (scenario.run.duration_s * f64::from(config.cycle.rate_hz)).ceil() as u32;
    let law = config.controller.attitude;
    let rate_hz = config.cycle.rate_hz;
    let mut observer = SummaryObserver {
        sim: &sim,
        summary: LandSummary {
            scenario: scenario.name.clone(),
            controller: law_name(law).to_owned(),
            rate_hz,
            seed: plan.seed,
            legs: config.controller.legs,
            clock: if opts.realtime {
                "realtime"
            } else {
                "lockstep"
            }
            .to_owned(),
            ..LandSummary::default()
        },
        first_touchdown: None,
        lock_time: None,
        drift_origin: None,
        body_origin: None,
        lock_truth: None,
        last_truth: None,
        extra,
    };
    let run = RunLimits {
        config,
        pacing,
        health,
        settle: opts.settle_after_lock,
        max_cycles,
        write_eeprom: opts.write_eeprom,
    };

    let (driven, sim_task) = match served {
        None => {
            let ports = sim.ports().clone();
            let driven = match (&ports.bus, &ports.telemetry, &ports.single) {
                (Some(bus), Some(tel), _) => {
                    let bus_io = open_serial(bus.open_path(), run.config.link.baud, false)?.stream;
                    let tel_io =
                        open_serial(tel.open_path(), run.config.link.telemetry_baud, false)?.stream;
                    let names = PortNames {
                        bus: bus.open_path().display().to_string(),
                        telemetry: tel.open_path().display().to_string(),
                    };
                    drive_links(bus_io, tel_io, names, run, &mut observer, stop).await
                }
                (_, _, Some(single)) => {
                    let port =
                        open_serial(single.open_path(), run.config.link.telemetry_baud, false)?
                            .stream;
                    let name = single.open_path().display().to_string();
                    drive_single(port, name, run, &mut observer, stop).await
                }
                _ => return Err(LandError::Sim("the simulator served no ports".to_owned())),
            };
            (driven, None)
        }
        Some((host, task)) => {
            let driven = match (host.bus, host.telemetry, host.single) {
                (Some(bus), Some(tel), _) => {
                    let names = PortNames {
                        bus: "memory:bus".to_owned(),
                        telemetry: "memory:telemetry".to_owned(),
                    };
                    drive_links(bus, tel, names, run, &mut observer, stop).await
                }
                (_, _, Some(single)) => {
                    drive_single(single, "memory:single".to_owned(), run, &mut observer, stop).await
                }
                _ => return Err(LandError::Sim("the simulator served no links".to_owned())),
            };
            (driven, Some(task))
        }
    };

    // A daemon failure (a servo missing at start-up, EEPROM, a vanished port) still gives a
    // summary: what the wire saw and what the daemon said.
    let (reason, end, error) = match driven {
        Ok((reason, end)) => (Some(reason), end, None),
        Err(LandError::Daemon(e)) => (
            None,
            EndState {
                locked: false,
                faulted: Vec::new(),
            },
            Some(e),
        ),
        Err(e) => return Err(e),
    };
    let mut summary = observer.summary.clone();
    summary.stop = reason.map_or_else(|| "error".to_owned(), |r| format!("{r:?}").to_lowercase());
    if let Some(e) = &error {
        summary.error = Some(e.to_string());
        summary.port_lost = e.is_port_lost();
        summary.startup_failed = summary.cycles == 0;
    }
    // Locked means locked with every servo answering, in its limits, without alarm.
    summary.locked = summary.locked && end.locked;
    summary.servos_faulted_at_end = end.faulted;
    if let (Some(lock), Some(first)) = (summary.lock_s, observer.first_touchdown) {
        summary.touchdown_to_lock_s = Some(lock - first);
    }
    if let Some(truth) = &observer.last_truth {
        summary.true_final_roll_deg = truth.roll.to_degrees().abs();
        summary.true_final_pitch_deg = truth.pitch.to_degrees().abs();
        summary.com_height_m = truth.com_position[2];
        summary.feet_loaded = truth.foot_normal_force.iter().filter(|f| **f > 1.0).count() as u8;
        summary.max_foot_slip_m = truth.max_slip.iter().copied().fold(0.0, f64::max);
        summary.body_contact = truth.body_contact || truth.crashed;
        summary.body_contact_depth_m = truth.max_body_penetration;
        if let Some(o) = observer.drift_origin {
            summary.horizontal_drift_m = ((truth.com_position[0] - o[0]).powi(2)
                + (truth.com_position[1] - o[1]).powi(2))
            .sqrt();
        }
        if let Some(o) = observer.body_origin {
            summary.body_shift_m =
                (truth.body_position[0] - o[0]).hypot(truth.body_position[1] - o[1]);
        }
    }
    // The daemon's last hold goals may still be on their way to the simulator: read the
    // servos' goal watch once it has stopped changing (this only affects the report). Over
    // memory the simulator is a task on this runtime, so yielding lets it serve what is left;
    // over ptys its thread needs wall time.
    let watch = || {
        sim.with_board(|b| b.goal_watch())
            .map(|w| (w.writes, w.min, w.max))
    };
    let mut seen = watch();
    for _ in 0..20 {
        if sim_task.is_some() {
            tokio::task::yield_now().await;
        } else {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        let now = watch();
        if now == seen {
            break;
        }
        seen = now;
    }
    summary.wire_goals = seen;
    summary.wire_goals_refused = sim.with_board(|b| b.goal_watch()).map(|w| w.refused);
    summary.conclude();
    drop(observer);
    let ended = match sim_task {
        None => sim.shutdown(),
        Some(task) => {
            sim.stop();
            let outcome = task
                .await
                .unwrap_or_else(|e| Err(ServeError::Thread(e.to_string())));
            drop(sim);
            outcome
        }
    };
    if let Err(e) = ended {
        tracing::warn!("simulator shutdown: {e}");
    }
    Ok(summary)
}

/// What one daemon run needs besides its links.
struct RunLimits {
    config: DaemonConfig,
    pacing: Pacing,
    health: Arc<LinkHealth>,
    settle: Duration,
    max_cycles: u32,
    /// Write differing EEPROM values at start-up ([`LandOptions::write_eeprom`]).
    write_eeprom: bool,
}

/// Runs the daemon over a bus link and a telemetry link (split arrangement).
async fn drive_links<B, T>(
    bus: B,
    telemetry: T,
    names: PortNames,
    run: RunLimits,
    observer: &mut SummaryObserver<'_, '_>,
    stop: &tokio::sync::watch::Receiver<bool>,
) -> Result<(StopReason, EndState), LandError>
where
    B: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
    T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
{
    let mut daemon = Daemon::new(bus, telemetry, run.config, run.pacing, run.health)?;
    daemon.set_port_names(names);
    drive(
        &mut daemon,
        observer,
        stop,
        (run.settle, run.max_cycles, run.write_eeprom),
    )
    .await
}

/// Runs the daemon over one link that carries the bus inside telemetry frames.
async fn drive_single<P>(
    port: P,
    name: String,
    run: RunLimits,
    observer: &mut SummaryObserver<'_, '_>,
    stop: &tokio::sync::watch::Receiver<bool>,
) -> Result<(StopReason, EndState), LandError>
where
    P: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let link = crate::telemetry_client::SingleLink::spawn(port, run.health.clone());
    let names = PortNames {
        bus: name.clone(),
        telemetry: name,
    };
    drive_links(
        link.bus,
        link.telemetry.into_inner(),
        names,
        run,
        observer,
        stop,
    )
    .await
}

/// What the daemon's core says at the end of a run.
struct EndState {
    locked: bool,
    faulted: Vec<(u8, String)>,
}

async fn drive<B, T>(
    daemon: &mut Daemon<B, T>,
    observer: &mut SummaryObserver<'_, '_>,
    stop: &tokio::sync::watch::Receiver<bool>,
    (settle, max_cycles, write_eeprom): (Duration, u32, bool),
) -> Result<(StopReason, EndState), LandError>
where
    B: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
    T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
{
    if let Some(extra) = observer.extra.as_deref_mut() {
        daemon.bus_mut().set_tap(extra.bus_tap());
    }
    let report = daemon.start(write_eeprom).await?;
    if let Some(extra) = observer.extra.as_deref_mut() {
        extra.on_startup(&report);
    }
    let reason = daemon
        .run(observer, stop, Some(settle), Some(max_cycles))
        .await?;
    let core = daemon.core();
    Ok((
        reason,
        EndState {
            locked: core.is_locked(),
            faulted: core.faulted_servos(),
        },
    ))
}

/// The scenario's terrain as the live view draws it (scene primitives in the plant's world).
pub fn terrain_view(scenario: &Scenario) -> crate::live::TerrainView {
    use crate::live::{StepPatch, TerrainView};
    use landing_gear_hil::scenario::TerrainKind;
    let t = &scenario.terrain;
    match t.kind {
        TerrainKind::Flat => TerrainView::Flat { height: t.height },
        TerrainKind::Slope => TerrainView::Slope {
            angle_rad: t.angle_deg.unwrap_or(0.0).to_radians(),
            azimuth_rad: t.azimuth_deg.unwrap_or(0.0).to_radians(),
            height: t.height,
        },
        TerrainKind::MultiLevel => TerrainView::Steps {
            base: t.height,
            patches: t
                .patches
                .iter()
                .map(|p| StepPatch {
                    x: [p.x_min, p.x_max],
                    y: [p.y_min, p.y_max],
                    height: p.height,
                })
                .collect(),
        },
    }
}

/// What `land --live` draws: the daemon's leg geometry, the prototype's body, and the
/// scenario's terrain under the scenario's start x/y (the encoders say nothing about drift).
pub fn live_setup(
    scenario: &Scenario,
    geometry: crate::controller::kinematics::LegGeometry,
) -> crate::live::SceneSetup {
    crate::live::SceneSetup {
        geometry,
        body: crate::live::PROTOTYPE_BODY,
        terrain: Some(terrain_view(scenario)),
        origin_xy: [scenario.initial.x, scenario.initial.y],
    }
}
