//! The daemon's recorder: a [`daemon::Observer`](crate::daemon::Observer) that writes every
//! cycle of a session (`run --record`, `land --record`) to an MCAP file.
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
//! `/bus` packets are taken from the bus master's tap and written at the end of the cycle they
//! belong to; in lockstep they carry the cycle's (virtual) host time, because no simulated time
//! passes while the bus is busy; in real time their own tap time.
//!
//! Recording never stops the daemon: the first write error is logged, recording stops, and
//! [`DaemonRecorder::finish`] returns the error.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use landing_gear_hil::plant::GroundTruth;
use tokio::sync::mpsc;

use super::messages::{
    BusDir, BusPacket, ControllerState, Estimate, Event, EventKind, Goals, Led, LinkHealth,
    Present, SimTruth, Stage, Stamp, TelemetryRaw,
};
use super::recorder::{
    host_time_ns_now, RecordSummary, Recorder, RecorderOptions, TestInfo, METADATA_EEPROM,
};
use super::RecordError;
use crate::bus::{channel_tap, BusTap, Direction, OwnedBusEvent};
use crate::config::{DaemonConfig, SERVO_COUNT};
use crate::controller::{self, ticks_to_angle, LedMode, Leg, LegGeometry};
use crate::cycle::ServoFault;
use crate::daemon::{CycleReport, DaemonEvent, Observer, Pacing, StartupReport};
use crate::health::HealthSnapshot;
use crate::land::{LandError, LandObserver, LandPlan, LandSummary};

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
    let (clock, pacing_name) = match pacing {
        Pacing::Lockstep => (
            "virtual: lockstep cycle time in ns since the start of the run (not wall-clock)",
            "lockstep",
        ),
        Pacing::Realtime => (
            "wall: host_origin_ns (Unix epoch ns at start) + the daemon's cycle time",
            "realtime",
        ),
    };
    info.extra
        .insert(META_HOST_CLOCK.to_owned(), clock.to_owned());
    info.extra
        .insert(META_PACING.to_owned(), pacing_name.to_owned());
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

fn stage(s: controller::Stage) -> Stage {
    match s {
        controller::Stage::Flight => Stage::Flight,
        controller::Stage::Approach => Stage::Armed,
        controller::Stage::Landing1 => Stage::Touchdown,
        controller::Stage::Landing2 => Stage::Leveling,
        controller::Stage::Locked => Stage::Locked,
    }
}

fn led(l: LedMode) -> Led {
    match l {
        LedMode::Off => Led::Off,
        LedMode::On => Led::On,
        LedMode::Blink => Led::Blink,
    }
}

fn health(h: &HealthSnapshot, tick: u32, stamp: Stamp) -> LinkHealth {
    LinkHealth {
        stamp,
        telemetry_frames: h.telemetry.received,
        telemetry_lost_frames: h.telemetry.lost_frames,
        telemetry_bad_frames: h.telemetry.crc_failures,
        telemetry_dropped_bytes: h.telemetry.dropped_bytes,
        bus_requests: h.bus.sent,
        bus_replies: h.bus.received,
        bus_timeouts: h.bus.timeouts,
        bus_bad_replies: h.bus.checksum_failures + h.bus.wrong_id,
        bus_retries: h.bus.retries,
        cycles: u64::from(tick),
        // The daemon does not count overruns; lockstep cannot overrun.
        cycle_overruns: 0,
        board_rx_dropped_bytes: None,
        board_rx_crc_failures: None,
        board_tx_overruns: None,
        board_bus_overruns: None,
    }
}

/// Records a daemon session to MCAP: see the [module documentation](self).
pub struct DaemonRecorder {
    recorder: Option<Recorder>,
    error: Option<RecordError>,
    pacing: Pacing,
    host_origin_ns: u64,
    started: tokio::time::Instant,
    geometry: LegGeometry,
    bus_tx: Option<mpsc::UnboundedSender<OwnedBusEvent>>,
    bus_rx: mpsc::UnboundedReceiver<OwnedBusEvent>,
    present: [u16; SERVO_COUNT],
    last_goal_ticks: [u16; SERVO_COUNT],
    prev_adjust: [f64; 4],
    truth: Option<GroundTruth>,
    prev_truth: Option<GroundTruth>,
}

impl std::fmt::Debug for DaemonRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DaemonRecorder")
            .field("recorder", &self.recorder)
            .field("pacing", &self.pacing)
            .field("host_origin_ns", &self.host_origin_ns)
            .finish_non_exhaustive()
    }
}

impl DaemonRecorder {
    /// Creates `path` with the test's metadata. `config` supplies the leg geometry for the
    /// hip-foot heights; `pacing` decides the host clock (virtual in lockstep).
    pub fn create(
        path: impl AsRef<Path>,
        info: &TestInfo,
        config: &DaemonConfig,
        pacing: Pacing,
        options: RecorderOptions,
    ) -> Result<Self, RecordError> {
        let host_origin_ns = match pacing {
            Pacing::Lockstep => 0,
            Pacing::Realtime => host_time_ns_now(),
        };
        let mut info = info.clone();
        info.extra
            .insert(META_HOST_ORIGIN_NS.to_owned(), host_origin_ns.to_string());
        let recorder = Recorder::create(path, &info, options)?;
        let (tx, rx) = mpsc::unbounded_channel();
        Ok(Self {
            recorder: Some(recorder),
            error: None,
            pacing,
            host_origin_ns,
            started: tokio::time::Instant::now(),
            geometry: config.kinematics,
            bus_tx: Some(tx),
            bus_rx: rx,
            present: [0; SERVO_COUNT],
            last_goal_ticks: [0; SERVO_COUNT],
            prev_adjust: [0.0; 4],
            truth: None,
            prev_truth: None,
        })
    }

    /// The tap to install with `daemon.bus_mut().set_tap(...)` before start-up, so `/bus` has
    /// every packet. Only the first call returns one.
    pub fn take_bus_tap(&mut self) -> Option<BusTap> {
        self.bus_tx.take().map(channel_tap)
    }

    /// Sets the plant's ground truth to record with the next cycle (`/sim/truth`).
    pub fn set_truth(&mut self, truth: &GroundTruth) {
        self.truth = Some(*truth);
    }

    /// Records the start-up checks: the `eeprom` metadata (one key per servo: model, firmware
    /// and every EEPROM value read) and the start-up bus traffic.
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
        let host = self.host_ns(Duration::ZERO);
        self.drain_bus(host, None);
        self.with(|r| r.write_metadata(METADATA_EEPROM, &entries));
    }

    /// Writes the summary and footer and closes the file; returns the first error met while
    /// recording, if any.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        let host = self.host_ns(Duration::ZERO);
        self.drain_bus(host, None);
        if let Some(e) = self.error.take() {
            if let Some(r) = self.recorder.take() {
                let _ = r.finish();
            }
            return Err(e);
        }
        match self.recorder.take() {
            Some(r) => r.finish(),
            None => Err(RecordError::io(
                "<recording>",
                std::io::Error::other("the recorder was already finished"),
            )),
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
        if let Some(r) = self.recorder.as_mut() {
            if let Err(e) = f(r) {
                tracing::error!("recording stopped: {e}");
                self.error = Some(e);
            }
        }
    }

    /// Writes the tapped bus packets. `cycle_host_ns` stamps them in lockstep.
    fn drain_bus(&mut self, cycle_host_ns: u64, board_time_us: Option<u64>) {
        while let Ok(ev) = self.bus_rx.try_recv() {
            let host = match self.pacing {
                Pacing::Lockstep => cycle_host_ns,
                Pacing::Realtime => self.host_ns(ev.t.saturating_duration_since(self.started)),
            };
            let dir = match ev.dir {
                Direction::ToBus => BusDir::Tx,
                Direction::FromBus | Direction::Discarded => BusDir::Rx,
            };
            let mut packet = BusPacket::new(
                Stamp {
                    host_time_ns: host,
                    board_time_us,
                },
                dir,
                &ev.bytes,
            );
            if ev.dir == Direction::Discarded {
                packet.summary = format!("discarded: {}", packet.summary);
            }
            self.with(|r| r.write(&packet));
        }
    }

    fn write_truth(&mut self, stamp: Stamp) {
        let Some(t) = self.truth.take() else { return };
        let dt = self.prev_truth.map_or(0.0, |p| t.time - p.time);
        let slip: [f64; 4] = std::array::from_fn(|i| match self.prev_truth {
            Some(p) if t.foot_in_contact[i] && dt > 0.0 => {
                let dx = t.feet_world[i][0] - p.feet_world[i][0];
                let dy = t.feet_world[i][1] - p.feet_world[i][1];
                (dx * dx + dy * dy).sqrt() / dt
            }
            _ => 0.0,
        });
        let truth = SimTruth {
            // The plant's own time is the board time of a simulated run.
            stamp: Stamp::new(stamp.host_time_ns, (t.time * 1e6).round() as u64),
            com_m: t.com_position,
            vel_m_s: t.com_velocity,
            rpy_rad: [t.roll, t.pitch, t.yaw],
            feet_m: t.feet_world,
            normal_force_n: t.foot_normal_force,
            slip_m_s: slip,
            body_contact: t.body_contact,
            rope_tension_n: t.rope_tension,
        };
        self.prev_truth = Some(t);
        self.with(|r| r.write(&truth));
    }
}

impl Observer for DaemonRecorder {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        let host = self.host_ns(report.host_time);
        let board = report.sample.map(|s| s.time_us);
        let stamp = Stamp {
            host_time_ns: host,
            board_time_us: board,
        };
        self.drain_bus(host, board);
        if let Some(s) = report.sample {
            let raw = TelemetryRaw::from_frame(&s.frame, s.time_us, host);
            self.with(|r| r.write(&raw));
        }
        if let Some(out) = report.output {
            let estimate = Estimate {
                stamp,
                roll_rad: out.roll_rad,
                pitch_rad: out.pitch_rad,
                fsr_filtered: out.legs.map(|l| l.fsr_filtered),
                range_filtered_mm: out.range_mm_filtered,
            };
            let adjust = out.legs.map(|l| l.adjust_m);
            let force: [f64; 4] = std::array::from_fn(|i| adjust[i] - self.prev_adjust[i]);
            self.prev_adjust = adjust;
            let state = ControllerState {
                stamp,
                stage: stage(out.stage),
                touched: out.legs.map(|l| l.touched),
                contact: out.legs.map(|l| l.contact),
                leg_adjust_m: adjust,
                force_output_m: force,
                roll_output_m: out.attitude.roll * out.dt_s,
                pitch_output_m: out.attitude.pitch * out.dt_s,
                led: led(out.led),
            };
            self.with(|r| {
                r.write(&estimate)?;
                r.write(&state)
            });
        }
        let ticks = report.goals.map_or(self.last_goal_ticks, |g| *g.ticks());
        self.last_goal_ticks = ticks;
        let goals = Goals {
            stamp,
            ticks,
            rad: ticks.map(ticks_to_angle),
        };
        for i in 0..SERVO_COUNT {
            if let Some(t) = report.readout.ticks(i) {
                self.present[i] = t;
            }
        }
        let p = self.present;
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
            read_mask: report.readout.read_mask(),
            rad: p.map(ticks_to_angle),
            hip_foot_m: hip_foot,
        };
        let link = health(&report.health, report.tick, Stamp::host(host));
        self.with(|r| {
            r.write(&goals)?;
            r.write(&present)?;
            r.write(&link)
        });
        self.write_truth(stamp);
        self.with(|r| r.maybe_flush(host).map(|_| ()));
    }

    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        use crate::controller::Event as C;
        let stamp = Stamp {
            host_time_ns: self.host_ns(host_time),
            board_time_us,
        };
        let record = match event {
            DaemonEvent::Controller(C::Touchdown(leg)) => {
                Event::touchdown(stamp, leg.index() as u8)
            }
            DaemonEvent::Controller(C::AllDown) => {
                Event::new(stamp, EventKind::AllDown, "all legs down")
            }
            DaemonEvent::Controller(C::Locked) => Event::new(stamp, EventKind::Lock, "locked"),
            DaemonEvent::Controller(C::Reset) => {
                Event::new(stamp, EventKind::Reset, "reset (gear lifted)")
            }
            // The stage is on /controller/state every cycle.
            DaemonEvent::Stage(_) => return,
            DaemonEvent::TelemetrySilent { .. } => {
                Event::new(stamp, EventKind::TelemetrySilent, event.to_string())
            }
            DaemonEvent::TelemetryBack => {
                Event::new(stamp, EventKind::TelemetryBack, event.to_string())
            }
            DaemonEvent::ServoFault {
                id,
                fault: ServoFault::Alarm { bits },
            } => Event {
                text: event.to_string(),
                ..Event::alarm(stamp, *id, *bits)
            },
            DaemonEvent::ServoFault { id, .. } | DaemonEvent::ServoBack { id } => Event {
                servo_id: Some(*id),
                ..Event::new(stamp, EventKind::Fault, event.to_string())
            },
            DaemonEvent::HoldStarted { .. }
            | DaemonEvent::Resumed { .. }
            | DaemonEvent::Tipped { .. }
            | DaemonEvent::LegSaturated { .. }
            | DaemonEvent::Overrun { .. } => {
                Event::new(stamp, EventKind::Fault, event.to_string())
            }
        };
        self.with(|r| r.write(&record));
    }
}

impl LandObserver for DaemonRecorder {
    fn bus_tap(&mut self) -> Option<BusTap> {
        self.take_bus_tap()
    }

    fn on_startup(&mut self, report: &StartupReport) {
        self.record_startup(report);
    }

    fn on_truth(&mut self, truth: &GroundTruth) {
        self.set_truth(truth);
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
    let landed = crate::land::land_with(plan, Some(&mut recorder), stop).await;
    let finished = recorder.finish();
    let summary = landed?;
    Ok((summary, finished?))
}
