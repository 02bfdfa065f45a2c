//! The async daemon: the I/O around the sans-IO [`CycleCore`].
//!
//! The daemon owns a [`DxlMaster`] and a [`TelemetryClient`] over any byte streams, so it cannot
//! tell the simulator from the prototype: only the paths it opened differ. Every decision (hold,
//! lock, which goals, which servos are missing) is the core's; the daemon only moves bytes and
//! supplies the time. One cycle:
//!
//! 1. the cycle's sensor frame. In lockstep a Heartbeat first: the simulator advances its clock
//!    to `until_us` and answers with the frame for that instant, waited for at most
//!    [`LOCKSTEP_FRAME_WAIT`] of wall time (silence itself is judged in simulated time). In real
//!    time [`run`](Daemon::run) waits for the frame's arrival: the [`FramePacer`] knows which
//!    frame of the board's stream is the cycle's and when the cycle runs without it;
//! 2. [`CycleCore::handle_sample`] gives the plan: Moving Speed, LED, one SYNC_WRITE of
//!    [`ClampedGoals`], put on the wire at once (in real time the heartbeat, a watchdog kick,
//!    follows the goals);
//! 3. Present Position reads within the cycle's bus budget, handed to
//!    [`CycleCore::handle_reads`] for the next cycle's controller. In real time they are put
//!    just before the next frame is due ([`FramePacer::poll_reads`]), so they are fresh when it
//!    comes and never hold it up.
//!
//! Real time skips missed ticks (never bursts) and counts them. [`Daemon::shutdown`] runs on
//! every way out of [`Daemon::run`]: lock, signal, cycle limit and error.

use std::sync::Arc;
use std::time::Duration;

use landing_gear_protocol::ax18::{reg, Register};
use landing_gear_protocol::dxl::SyncWriteEntry;
use landing_gear_protocol::telemetry::LedMode;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::time::Instant;

use crate::bus::{BusError, DxlMaster, MasterConfig, PositionReadout};
use crate::config::{DaemonConfig, SERVO_COUNT};
use crate::controller::{Controller, Measurements, Output};
use crate::cycle::{
    CycleCore, CycleError, FaultCounts, FramePacer, HoldCauses, Plan, ServoRead, Severity,
};
use crate::health::{HealthSnapshot, LinkHealth};
use crate::safety::ClampedGoals;
use crate::telemetry_client::{BoardEvent, SensorSample, TelemetryClient, TelemetryClientError};

pub use crate::cycle::CycleEvent as DaemonEvent;
/// How the daemon paces its cycles: the protocol crate's [`Pacing`] (the simulator's too),
/// re-exported so `daemon::Pacing` names the one type.
pub use landing_gear_protocol::link::Pacing;

/// Reply-timeout padding in lockstep: a lost reply costs at most this much wall time beyond
/// its wire time.
pub const LOCKSTEP_TIMEOUT_PADDING: Duration = Duration::from_millis(15);

/// Slice of the lockstep frame wait after which the daemon checks whether the frame it waits
/// for arrived damaged (then it stops waiting: that frame is lost).
const LOCKSTEP_POLL: Duration = Duration::from_millis(2);

/// Longest wall-clock wait for a lockstep cycle's sensor frame. The simulator answers a
/// heartbeat within microseconds, so only a frame lost on the wire waits this long; whether the
/// legs hold is decided by simulated time (the core's silence rule), not by this wait.
pub const LOCKSTEP_FRAME_WAIT: Duration = Duration::from_millis(50);

/// Start-up: writes of one register before it is given up when it does not read back.
pub const WRITE_VERIFY_ATTEMPTS: u8 = 3;

/// Lockstep: quiet [`LOCKSTEP_POLL`] slices after a heartbeat before it is sent again.
const HEARTBEAT_RESEND_SLICES: u32 = 3;
/// Lockstep: copies of a heartbeat that got no answer at all.
const HEARTBEAT_RESENDS: u32 = 3;

/// Bus silence that lets a servo's parser drop a packet swallowed by a corrupted LEN byte: an
/// AX-18A (and the emulated one) discards a partial packet after 100 ms without a byte.
pub const PARSER_RESYNC_GAP: Duration = Duration::from_millis(120);

/// Attempts per start-up transaction: the first retry is immediate (a corrupt reply), every
/// later one waits [`PARSER_RESYNC_GAP`] first.
pub const STARTUP_ATTEMPTS: u8 = 8;

/// Longest time start-up waits for servos that start beyond their limits to reach them.
pub const INTO_LIMITS_TIMEOUT: Duration = Duration::from_secs(3);

/// Poll period while servos move into their limits at start-up.
const INTO_LIMITS_POLL: Duration = Duration::from_millis(50);

/// Which link of the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkKind {
    /// The Dynamixel bus.
    Bus,
    /// The board's telemetry link.
    Telemetry,
}

impl std::fmt::Display for LinkKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Bus => "servo bus",
            Self::Telemetry => "telemetry",
        })
    }
}

/// One EEPROM value that differs from the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EepromMismatch {
    /// Servo ID.
    pub id: u8,
    /// Register name (control table).
    pub register: &'static str,
    /// Value on the servo.
    pub found: u16,
    /// Value the configuration asks for.
    pub expected: u16,
}

impl std::fmt::Display for EepromMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "servo {} {}: {} on the servo, {} in the configuration",
            self.id, self.register, self.found, self.expected
        )
    }
}

fn join<T: std::fmt::Display>(items: &[T]) -> String {
    items
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

/// Errors of the daemon layer.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The controller or the limits could not be built from the configuration.
    #[error(transparent)]
    Core(#[from] CycleError),
    /// A servo bus transaction failed at start-up.
    #[error("servo bus: {0}")]
    Bus(#[from] BusError),
    /// A telemetry exchange failed at start-up.
    #[error("telemetry: {0}")]
    Telemetry(#[from] TelemetryClientError),
    /// Servos stayed silent through every start-up retry.
    #[error("servos {ids:?} do not answer ({attempts} attempts each, {gap_ms} ms apart for the parser to resync)", gap_ms = PARSER_RESYNC_GAP.as_millis())]
    ServosMissing {
        /// The silent IDs.
        ids: Vec<u8>,
        /// Attempts per servo.
        attempts: u8,
    },
    /// A servo answered with another model number.
    #[error("servo {id} is model {found} (expected {expected})")]
    WrongModel {
        /// Servo ID.
        id: u8,
        /// Model number read.
        found: u16,
        /// Model number configured.
        expected: u16,
    },
    /// EEPROM values differ from the configuration; nothing was started.
    #[error("EEPROM differs from the configuration (run with --write-eeprom to write it): {}", join(.0))]
    EepromMismatch(Vec<EepromMismatch>),
    /// `--write-eeprom` wrote a value that did not read back.
    #[error("EEPROM write did not hold: {0}")]
    EepromWriteFailed(EepromMismatch),
    /// A servo that started outside its configured limits did not reach them.
    #[error("servo {id} is at {ticks} ticks and did not reach its configured limits {cw}..{ccw} within {timeout_s} s: check the leg for a block", timeout_s = INTO_LIMITS_TIMEOUT.as_secs())]
    OutOfLimitsAtStartup {
        /// Servo ID.
        id: u8,
        /// Present Position.
        ticks: u16,
        /// Configured CW limit.
        cw: u16,
        /// Configured CCW limit.
        ccw: u16,
    },
    /// A start-up write (goal or Moving Speed before torque-on) did not read back.
    #[error("servo {id} {register} did not read back as {value} after {WRITE_VERIFY_ATTEMPTS} writes: torque left off")]
    WriteNotApplied {
        /// Servo ID.
        id: u8,
        /// Register name (control table).
        register: &'static str,
        /// Value written.
        value: u16,
    },
    /// A link vanished (adapter unplugged, simulator gone).
    #[error("{link} port {port} lost: {source}")]
    PortLost {
        /// Which link.
        link: LinkKind,
        /// The port's path as opened.
        port: String,
        /// What the link said.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl DaemonError {
    /// True when a link vanished.
    pub fn is_port_lost(&self) -> bool {
        matches!(self, Self::PortLost { .. })
    }
}

/// Everything one cycle produced, handed to the [`Observer`].
#[derive(Debug)]
pub struct CycleReport<'a> {
    /// Cycle counter.
    pub tick: u32,
    /// Host time of the cycle (virtual in lockstep).
    pub host_time: Duration,
    /// The sensor sample used, if one was fresh.
    pub sample: Option<&'a SensorSample>,
    /// The measurements fed to the controller (absent while holding or without a sample).
    pub measurements: Option<&'a Measurements>,
    /// The controller's output (absent while holding or without a sample).
    pub output: Option<&'a Output>,
    /// The goals written to the bus this cycle, after the clamp (`None`: nothing written).
    pub goals: Option<&'a ClampedGoals>,
    /// Whether the goals were a hold rather than the controller's.
    pub holding: bool,
    /// Why the legs hold.
    pub hold_causes: HoldCauses,
    /// Present positions read this cycle.
    pub readout: &'a PositionReadout,
    /// Live link counters.
    pub health: HealthSnapshot,
    /// Fault counts so far (overruns, holds, servo faults).
    pub faults: FaultCounts,
}

/// Receives what the daemon does (the recorder, the `land` summary, a live display).
pub trait Observer {
    /// Called once per cycle after the bus traffic.
    fn on_cycle(&mut self, report: &CycleReport<'_>);
    /// Called for each event, with the host time and the board time when known.
    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent);
    /// Polled once per cycle before the sample is handled: true asks for a landing reset (the
    /// gear lifted, as a flight controller says; `--mavlink`). Most observers never ask.
    fn take_landing_reset(&mut self) -> bool {
        false
    }
    /// The live view's drop counters when this observer is (or holds) the live view, so the
    /// recorder beside it can put them on `/health`.
    fn live_counters(&self) -> Option<crate::live::LiveCounters> {
        None
    }
}

/// An observer that ignores everything.
#[derive(Debug, Default)]
pub struct NoObserver;

impl Observer for NoObserver {
    fn on_cycle(&mut self, _: &CycleReport<'_>) {}
    fn on_event(&mut self, _: Duration, _: Option<u64>, _: &DaemonEvent) {}
}

/// What the start-up checks found.
#[derive(Debug, Clone, Default)]
pub struct StartupReport {
    /// (ID, model number, firmware) of each servo, index order.
    pub servos: Vec<(u8, u16, u8)>,
    /// EEPROM values that differed from the configuration: (ID, register, found, expected).
    pub eeprom_mismatches: Vec<(u8, &'static str, u16, u16)>,
    /// Whether mismatches were written and read back (only with the explicit flag).
    pub eeprom_written: bool,
    /// Every EEPROM value read, as found on the servo: (ID, register, value).
    pub eeprom: Vec<(u8, &'static str, u16)>,
    /// Present Position of each servo before torque-on.
    pub positions: [Option<u16>; SERVO_COUNT],
    /// Transactions retried during start-up.
    pub retries: u32,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The stop signal fired (Ctrl-C, SIGTERM, the caller).
    Requested,
    /// The landing locked and the settle time after it passed.
    Locked,
    /// The cycle limit was reached.
    CycleLimit,
    /// The gear tipped (estimated attitude beyond 45 deg); the legs hold.
    Tipped,
}

/// Port names for messages (the daemon only sees streams).
#[derive(Debug, Clone, Default)]
pub struct PortNames {
    /// The bus port's path.
    pub bus: String,
    /// The telemetry port's path.
    pub telemetry: String,
}

/// The host side of the landing gear: bus master, telemetry client and the cycle core.
pub struct Daemon<B, T> {
    bus: DxlMaster<B>,
    telemetry: TelemetryClient<T>,
    core: CycleCore,
    config: DaemonConfig,
    health: Arc<LinkHealth>,
    pacing: Pacing,
    period: Duration,
    /// Host time at which cycle 0 would be (lockstep: start-up pauses move it on).
    origin: Duration,
    cursor: usize,
    reads: [ServoRead; SERVO_COUNT],
    ports: PortNames,
    lost: Option<LinkKind>,
    last_sample: Option<SensorSample>,
    /// Sensor frames taken since the last cycle, merged (the newest, with the last fresh range).
    sample: Option<SensorSample>,
    /// When the real-time cycles run (on the frames' arrival).
    pacer: FramePacer,
    /// Host time zero of the real-time loop.
    clock: Instant,
    /// Start-up reached torque-on (before it, shutdown writes no goals: on an AX a Goal
    /// Position write turns the torque on).
    torque_on: bool,
}

impl<B, T> std::fmt::Debug for Daemon<B, T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Daemon")
            .field("tick", &self.core.tick())
            .field("pacing", &self.pacing)
            .field("period", &self.period)
            .finish_non_exhaustive()
    }
}

/// The newer of two frames of one cycle, keeping the older one's range when only it carries a
/// fresh measurement: the range sensor updates slower than the stream, and the controller
/// must not miss a reading because a newer frame came without one.
fn newer_sample(older: &SensorSample, mut newer: SensorSample) -> SensorSample {
    if newer.frame.fresh_range_mm().is_none() && older.frame.fresh_range_mm().is_some() {
        newer.frame.range_mm = older.frame.range_mm;
        newer.frame.range_status = older.frame.range_status;
    }
    newer.lost_before = newer.lost_before.saturating_add(older.lost_before);
    newer
}

/// Retries a start-up bus call: immediately once, then after a parser-resync gap.
macro_rules! with_resync {
    ($self:ident, $report:ident, $call:expr) => {{
        let mut attempt = 1u8;
        loop {
            match $call.await {
                Ok(v) => break Ok(v),
                Err(e) if e.is_retryable() && attempt < STARTUP_ATTEMPTS => {
                    if attempt > 1 {
                        $self.pause(PARSER_RESYNC_GAP).await?;
                    }
                    attempt += 1;
                    $report.retries += 1;
                }
                Err(e) => break Err(e),
            }
        }
    }};
}

impl<B, T> Daemon<B, T>
where
    B: AsyncRead + AsyncWrite + Unpin + Send,
    T: AsyncRead + AsyncWrite + Unpin + Send,
{
    /// Builds the daemon over an opened bus stream and telemetry stream.
    pub fn new(
        bus_io: B,
        telemetry_io: T,
        config: DaemonConfig,
        pacing: Pacing,
        health: Arc<LinkHealth>,
    ) -> Result<Self, DaemonError> {
        let core = CycleCore::new(&config)?;
        let mut master_cfg = MasterConfig::from_daemon(&config);
        if pacing == Pacing::Lockstep {
            // No simulated time passes while the daemon waits in lockstep: a short wall-clock
            // timeout only bounds what a reply lost on the wire costs.
            master_cfg.timeout_padding = master_cfg.timeout_padding.max(LOCKSTEP_TIMEOUT_PADDING);
        }
        let mut bus = DxlMaster::new(bus_io, master_cfg, health.clone());
        bus.set_absent(config.absent_servos());
        let telemetry = TelemetryClient::new(telemetry_io, health.clone());
        let period = config.period();
        Ok(Self {
            bus,
            telemetry,
            core,
            period,
            config,
            health,
            pacing,
            origin: Duration::ZERO,
            cursor: 0,
            reads: [ServoRead::NotAttempted; SERVO_COUNT],
            ports: PortNames::default(),
            lost: None,
            last_sample: None,
            sample: None,
            pacer: FramePacer::new(period, period),
            clock: Instant::now(),
            torque_on: false,
        })
    }

    /// Names the ports in messages (a vanished port is named by its path).
    pub fn set_port_names(&mut self, ports: PortNames) {
        self.ports = ports;
    }

    /// The bus master (the recorder installs its tap here).
    pub fn bus_mut(&mut self) -> &mut DxlMaster<B> {
        &mut self.bus
    }

    /// The cycle core (read-only).
    pub fn core(&self) -> &CycleCore {
        &self.core
    }

    /// The controller (read-only).
    pub fn controller(&self) -> &Controller {
        self.core.controller()
    }

    /// Live link counters.
    pub fn health(&self) -> HealthSnapshot {
        self.health.snapshot()
    }

    /// Control period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Notes the vanished link (shutdown then leaves it alone) and names its port.
    fn port_lost(
        &mut self,
        link: LinkKind,
        source: Box<dyn std::error::Error + Send + Sync>,
    ) -> DaemonError {
        self.lost = Some(link);
        let port = match link {
            LinkKind::Bus => self.ports.bus.clone(),
            LinkKind::Telemetry => self.ports.telemetry.clone(),
        };
        DaemonError::PortLost { link, port, source }
    }

    fn bus_error(&mut self, e: BusError) -> DaemonError {
        match e {
            BusError::Closed | BusError::Io(_) | BusError::WriteStalled { .. } => {
                self.port_lost(LinkKind::Bus, Box::new(e))
            }
            e => DaemonError::Bus(e),
        }
    }

    fn telemetry_error(&mut self, e: TelemetryClientError) -> DaemonError {
        match e {
            TelemetryClientError::Closed | TelemetryClientError::Io(_) => {
                self.port_lost(LinkKind::Telemetry, Box::new(e))
            }
            e => DaemonError::Telemetry(e),
        }
    }

    /// Lets `gap` of bus silence pass: a sleep in real time; in lockstep a heartbeat that
    /// advances the simulator's clock by `gap` (virtual time, so no wall-clock wait decides).
    async fn pause(&mut self, gap: Duration) -> Result<(), DaemonError> {
        match self.pacing {
            Pacing::Realtime => {
                tokio::time::sleep(gap).await;
                Ok(())
            }
            Pacing::Lockstep => {
                // Whole periods keep the cycles in phase with the board's sensor stream.
                let periods = gap.as_nanos().div_ceil(self.period.as_nanos().max(1)) as u32;
                let after_us = self.origin.as_micros() as u64;
                self.origin += self.period * periods;
                let until_us = self.origin.as_micros() as u64;
                self.send_heartbeat(0, until_us).await?;
                self.lockstep_sample(0, after_us, until_us).await?;
                Ok(())
            }
        }
    }

    async fn send_heartbeat(&mut self, tick: u32, until_us: u64) -> Result<(), DaemonError> {
        match self
            .telemetry
            .heartbeat(tick, (until_us & u64::from(u32::MAX)) as u32)
            .await
        {
            Ok(()) => Ok(()),
            Err(e) => Err(self.telemetry_error(e)),
        }
    }

    async fn read_reg(&mut self, id: u8, r: &Register) -> Result<u16, BusError> {
        if r.width == 2 {
            Ok(self.bus.read_u16(id, r.address).await?.value)
        } else {
            Ok(u16::from(self.bus.read_u8(id, r.address).await?.value))
        }
    }

    async fn write_reg(&mut self, id: u8, r: &Register, value: u16) -> Result<(), BusError> {
        if r.width == 2 {
            self.bus.write_u16(id, r.address, value).await?;
        } else {
            self.bus
                .write_u8(id, r.address, u8::try_from(value).unwrap_or(u8::MAX))
                .await?;
        }
        Ok(())
    }

    /// Start-up checks, before any torque: every configured ID answers with the configured
    /// model (retries spaced so a servo's parser can resync; every silent servo is named);
    /// EEPROM angle limits, Return Delay Time and Status Return Level match the configuration
    /// (a mismatch refuses to start and lists every one; with `write_eeprom` they are written
    /// and read back); every Present Position is read and inside the configured limits; the
    /// goals are set to those positions; Moving Speed set; torque on.
    pub async fn startup(&mut self, write_eeprom: bool) -> Result<StartupReport, DaemonError> {
        let mut report = StartupReport::default();
        let ids = self.config.servos.ids;
        // The master's own retries are immediate; start-up spaces its retries itself.
        let mut cfg = self.bus.config().clone();
        let saved_retries = cfg.retries;
        cfg.retries = 0;
        self.bus.set_config(cfg.clone());
        let result = self.startup_inner(write_eeprom, &ids, &mut report).await;
        cfg.retries = saved_retries;
        self.bus.set_config(cfg);
        result.map(|()| report)
    }

    async fn startup_inner(
        &mut self,
        write_eeprom: bool,
        ids: &[u8; SERVO_COUNT],
        report: &mut StartupReport,
    ) -> Result<(), DaemonError> {
        // A two-legged gear has servos 0-3 only: the others are neither asked nor written.
        let absent = self.config.absent_servos();
        let fitted = |i: &usize| absent & (1 << *i) == 0;
        let mut missing = Vec::new();
        for (_, &id) in ids.iter().enumerate().filter(|(i, _)| fitted(i)) {
            match with_resync!(self, report, self.bus.identify(id)) {
                Ok(r) => {
                    report
                        .servos
                        .push((id, r.value.model_number, r.value.firmware));
                    if r.value.model_number != self.config.servos.model_number {
                        return Err(DaemonError::WrongModel {
                            id,
                            found: r.value.model_number,
                            expected: self.config.servos.model_number,
                        });
                    }
                }
                Err(e) if e.is_retryable() => missing.push(id),
                Err(e) => return Err(self.bus_error(e)),
            }
        }
        if !missing.is_empty() {
            return Err(DaemonError::ServosMissing {
                ids: missing,
                attempts: STARTUP_ATTEMPTS,
            });
        }

        let limits = *self.core.limits();
        let expected_delay = (self.config.bus.return_delay_us / 2).min(254) as u16;
        let expected_srl = u16::from(self.config.bus.status_return_level);
        let mut mismatches = Vec::new();
        for (i, &id) in ids.iter().enumerate().filter(|(i, _)| fitted(i)) {
            let checks: [(&'static Register, u16); 4] = [
                (&reg::CW_ANGLE_LIMIT, limits.cw[i]),
                (&reg::CCW_ANGLE_LIMIT, limits.ccw[i]),
                (&reg::RETURN_DELAY_TIME, expected_delay),
                (&reg::STATUS_RETURN_LEVEL, expected_srl),
            ];
            for (r, expected) in checks {
                let mut found = match with_resync!(self, report, self.read_reg(id, r)) {
                    Ok(v) => v,
                    Err(e) => return Err(self.bus_error(e)),
                };
                if found != expected {
                    // A damaged reply can pass the 8-bit checksum: a difference counts only
                    // when a second read says the same.
                    found = match with_resync!(self, report, self.read_reg(id, r)) {
                        Ok(v) => v,
                        Err(e) => return Err(self.bus_error(e)),
                    };
                }
                report.eeprom.push((id, r.name, found));
                if found != expected {
                    mismatches.push((
                        EepromMismatch {
                            id,
                            register: r.name,
                            found,
                            expected,
                        },
                        r,
                    ));
                }
            }
        }
        report.eeprom_mismatches = mismatches
            .iter()
            .map(|(m, _)| (m.id, m.register, m.found, m.expected))
            .collect();
        if !mismatches.is_empty() {
            if !write_eeprom {
                return Err(DaemonError::EepromMismatch(
                    mismatches.into_iter().map(|(m, _)| m).collect(),
                ));
            }
            for (m, r) in &mismatches {
                if let Err(e) = with_resync!(self, report, self.write_reg(m.id, r, m.expected)) {
                    return Err(self.bus_error(e));
                }
                let back = match with_resync!(self, report, self.read_reg(m.id, r)) {
                    Ok(v) => v,
                    Err(e) => return Err(self.bus_error(e)),
                };
                if back != m.expected {
                    return Err(DaemonError::EepromWriteFailed(EepromMismatch {
                        found: back,
                        ..*m
                    }));
                }
            }
            report.eeprom_written = true;
        }

        // Every Present Position before torque-on: the first hold holds here.
        for (i, &id) in ids.iter().enumerate().filter(|(i, _)| fitted(i)) {
            let ticks = match with_resync!(self, report, self.read_reg(id, &reg::PRESENT_POSITION))
            {
                Ok(v) => v,
                Err(e) => return Err(self.bus_error(e)),
            };
            report.positions[i] = Some(ticks);
        }
        self.core.handle_startup_positions(&report.positions);
        // Goals := present (clamped) before torque-on, so torque-on holds the legs where they
        // are. Each is written with an answered WRITE and read back: a lost or damaged
        // SYNC_WRITE here would let torque-on drive a leg to whatever goal the servo held.
        let hold = self.core.startup_goals(&report.positions);
        let speed = self.config.controller.speed_positioning;
        for (i, &id) in ids.iter().enumerate().filter(|(i, _)| fitted(i)) {
            self.write_verified(id, &reg::GOAL_POSITION, hold.ticks()[i], report)
                .await?;
            self.write_verified(id, &reg::MOVING_SPEED, speed, report)
                .await?;
        }
        self.core.note_applied(Some(speed), None);
        self.torque_on = true;
        for (_, &id) in ids.iter().enumerate().filter(|(i, _)| fitted(i)) {
            if let Err(e) = with_resync!(self, report, self.write_reg(id, &reg::TORQUE_ENABLE, 1)) {
                return Err(self.bus_error(e));
            }
        }
        self.bring_into_limits(ids, report).await
    }

    /// Writes one register with an answered WRITE and reads it back (start-up, before
    /// torque-on), retrying as every start-up call does; a value that does not read back is an
    /// error naming the servo and the register.
    async fn write_verified(
        &mut self,
        id: u8,
        r: &'static Register,
        value: u16,
        report: &mut StartupReport,
    ) -> Result<(), DaemonError> {
        for _ in 0..WRITE_VERIFY_ATTEMPTS {
            if let Err(e) = with_resync!(self, report, self.write_reg(id, r, value)) {
                return Err(self.bus_error(e));
            }
            match with_resync!(self, report, self.read_reg(id, r)) {
                Ok(v) if v == value => return Ok(()),
                Ok(_) => report.retries += 1,
                Err(e) => return Err(self.bus_error(e)),
            }
        }
        Err(DaemonError::WriteNotApplied {
            id,
            register: r.name,
            value,
        })
    }

    /// A servo that starts beyond its configured limits (a leg hanging where the firmware's
    /// clamp never let it go) is brought to the nearest limit at positioning speed before the
    /// loop starts, so the loop's limit check never sees it; one that does not arrive within
    /// [`INTO_LIMITS_TIMEOUT`] stops the start-up.
    async fn bring_into_limits(
        &mut self,
        ids: &[u8; SERVO_COUNT],
        report: &mut StartupReport,
    ) -> Result<(), DaemonError> {
        let limits = *self.core.limits();
        let absent = self.config.absent_servos();
        let fitted = |i: &usize| absent & (1 << *i) == 0;
        let margin = self.core.policy().limit_margin_ticks;
        let outside = |i: usize, t: u16| {
            t.saturating_add(margin) < limits.cw[i] || t > limits.ccw[i].saturating_add(margin)
        };
        // Read again after torque-on: a leg hanging free while start-up retries waited out a
        // noisy bus may have swung since its first read (torque-on drives it back there).
        let mut positions = report.positions;
        for (i, &id) in ids.iter().enumerate().filter(|(i, _)| fitted(i)) {
            if let Ok(t) = with_resync!(self, report, self.read_reg(id, &reg::PRESENT_POSITION)) {
                positions[i] = Some(t);
            }
        }
        for (i, p) in positions.iter().enumerate() {
            if let Some(t) = *p {
                if outside(i, t) {
                    tracing::warn!(
                        "servo {} is at {t} ticks after torque-on, outside the configured limits {}..{}: waiting for it to come inside",
                        ids[i], limits.cw[i], limits.ccw[i]
                    );
                }
            }
        }
        let mut waited = Duration::ZERO;
        loop {
            let first_outside = positions
                .iter()
                .enumerate()
                .find(|(i, p)| p.is_some_and(|t| outside(*i, t)));
            let Some((i, p)) = first_outside else {
                break;
            };
            if waited >= INTO_LIMITS_TIMEOUT {
                return Err(DaemonError::OutOfLimitsAtStartup {
                    id: ids[i],
                    ticks: p.unwrap_or(0),
                    cw: limits.cw[i],
                    ccw: limits.ccw[i],
                });
            }
            self.pause(INTO_LIMITS_POLL).await?;
            waited += INTO_LIMITS_POLL;
            for (i, &id) in ids.iter().enumerate().filter(|(i, _)| fitted(i)) {
                if let Ok(t) = with_resync!(self, report, self.read_reg(id, &reg::PRESENT_POSITION))
                {
                    positions[i] = Some(t);
                }
            }
        }
        report.positions = positions;
        self.core.handle_startup_positions(&positions);
        Ok(())
    }

    /// [`start_telemetry`](Self::start_telemetry), then [`startup`](Self::startup); on a
    /// failure the daemon shuts down (LED off; no goals before torque-on) before returning it.
    pub async fn start(&mut self, write_eeprom: bool) -> Result<StartupReport, DaemonError> {
        let started = async {
            self.start_telemetry().await?;
            self.startup(write_eeprom).await
        }
        .await;
        if started.is_err() {
            self.shutdown().await;
        }
        started
    }

    /// Writes one Moving Speed to all eight servos in one SYNC_WRITE.
    async fn set_moving_speed(&mut self, speed: u16) -> Result<(), DaemonError> {
        let bytes = speed.to_le_bytes();
        let ids = self.config.servos.ids;
        let absent = self.config.absent_servos();
        let mut entries: [SyncWriteEntry<'_>; SERVO_COUNT] =
            std::array::from_fn(|i| SyncWriteEntry {
                id: ids[i],
                data: &bytes,
            });
        let mut n = 0;
        for i in 0..SERVO_COUNT {
            if absent & (1 << i) == 0 {
                entries[n] = entries[i];
                n += 1;
            }
        }
        let r = &reg::MOVING_SPEED;
        match self.bus.sync_write(r.address, r.width, &entries[..n]).await {
            Ok(()) => Ok(()),
            Err(e) => Err(self.bus_error(e)),
        }
    }

    /// Prepares the board link: stream rate equal to the control rate, LED off.
    pub async fn start_telemetry(&mut self) -> Result<(), DaemonError> {
        let rate = self.stream_rate_hz();
        if let Err(e) = self.telemetry.set_stream_rate(rate).await {
            return Err(self.telemetry_error(e));
        }
        if let Err(e) = self.telemetry.set_led(LedMode::Off).await {
            return Err(self.telemetry_error(e));
        }
        self.core.note_applied(None, Some(LedMode::Off));
        Ok(())
    }

    /// Runs cycles until `stop` fires, the landing locks and `settle_after_lock` passes (when
    /// given), the gear tips, `max_cycles` is reached (a landing locked before it still gets its
    /// settle time) or a link fails; then, on every one of those paths, holds the legs where
    /// they are and turns the LED off.
    pub async fn run(
        &mut self,
        observer: &mut dyn Observer,
        stop: &tokio::sync::watch::Receiver<bool>,
        settle_after_lock: Option<Duration>,
        max_cycles: Option<u32>,
    ) -> Result<StopReason, DaemonError> {
        let result = self
            .run_inner(observer, stop, settle_after_lock, max_cycles)
            .await;
        self.shutdown().await;
        result
    }

    async fn run_inner(
        &mut self,
        observer: &mut dyn Observer,
        stop: &tokio::sync::watch::Receiver<bool>,
        settle_after_lock: Option<Duration>,
        max_cycles: Option<u32>,
    ) -> Result<StopReason, DaemonError> {
        self.clock = Instant::now();
        if self.pacing == Pacing::Realtime {
            // Frames that waited in the link since start-up are kept for the first cycle's
            // sample, but their (late) arrival must not set the pace.
            self.realtime_sample().await?;
        }
        self.pacer = FramePacer::new(self.period, self.stream_period());
        let mut locked_at_tick: Option<u32> = None;
        let settle_ticks =
            settle_after_lock.map(|d| (d.as_secs_f64() / self.period.as_secs_f64()).ceil() as u32);
        loop {
            if *stop.borrow() {
                return Ok(StopReason::Requested);
            }
            let tick = self.core.tick();
            // A lock before the cycle limit still gets its settle time (bounded by it).
            let settling = locked_at_tick.is_some() && settle_ticks.is_some();
            if max_cycles.is_some_and(|m| tick >= m && !settling) {
                return Ok(StopReason::CycleLimit);
            }
            if let (Some(at), Some(settle)) = (locked_at_tick, settle_ticks) {
                if tick >= at + settle {
                    return Ok(StopReason::Locked);
                }
            }
            if self.core.hold_causes().tipped {
                return Ok(StopReason::Tipped);
            }
            match self.pacing {
                Pacing::Lockstep => self.cycle(observer).await?,
                Pacing::Realtime => {
                    if !self.paced_cycle(observer, stop).await? {
                        continue;
                    }
                }
            }
            if self.core.is_locked() {
                locked_at_tick.get_or_insert(self.core.tick());
            } else {
                locked_at_tick = None;
            }
        }
    }

    /// The board's stream period (the rate [`start_telemetry`](Self::start_telemetry) asks for).
    fn stream_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / f64::from(self.stream_rate_hz().max(1)))
    }

    fn stream_rate_hz(&self) -> u16 {
        (self.config.cycle.rate_hz * u32::from(self.config.cycle.frames_per_cycle)).min(u32::from(
            landing_gear_protocol::telemetry::board::MAX_STREAM_RATE_HZ,
        )) as u16
    }

    /// Host time of the real-time loop (zero at the start of [`run`](Self::run)).
    fn host_now(&self) -> Duration {
        self.clock.elapsed()
    }

    fn drain_events(&mut self, observer: &mut dyn Observer) {
        let now = self.origin + self.period * self.core.tick();
        let board = self.last_sample.map(|s| s.time_us);
        while let Some(e) = self.core.poll_event() {
            match e.severity() {
                Severity::Info => tracing::info!("{e}"),
                Severity::Warn => tracing::warn!("{e}"),
                Severity::Error => tracing::error!("{e}"),
            }
            observer.on_event(now, board, &e);
        }
    }

    /// One control cycle at once, with whatever sensor frame has come (lockstep: the heartbeat's
    /// frame): the core's plan on the wire, then the reads back into the core. [`run`](Self::run)
    /// paces real-time cycles on the frames' arrival instead (see [`FramePacer`]).
    pub async fn cycle(&mut self, observer: &mut dyn Observer) -> Result<(), DaemonError> {
        let tick = self.core.tick().wrapping_add(1);
        let now = self.origin + self.period * tick;
        let until_us = now.as_micros() as u64;
        let sample = match self.pacing {
            Pacing::Lockstep => {
                self.send_heartbeat(tick, until_us).await?;
                let after_us = (now - self.period).as_micros() as u64;
                self.lockstep_sample(tick, after_us, until_us).await?
            }
            Pacing::Realtime => {
                self.realtime_sample().await?;
                self.sample.take()
            }
        };
        let plan = self.act(observer, now, sample.as_ref()).await?;
        let budget = if self.pacing == Pacing::Lockstep || plan.read_all {
            // Bus time does not pass in lockstep; a fault asks for every servo.
            Duration::from_secs(1)
        } else {
            Duration::from_micros(u64::from(self.config.bus.read_budget_us))
        };
        self.read_back(observer, &plan, sample.as_ref(), budget)
            .await
            .map(|_| ())
    }

    /// A real-time cycle paced by [`FramePacer`]: wait for the cycle's frame (or its timeout),
    /// act on it at once (goals first, then the heartbeat), then read the positions just before
    /// the next frame can come. False when the stop signal came while waiting.
    async fn paced_cycle(
        &mut self,
        observer: &mut dyn Observer,
        stop: &tokio::sync::watch::Receiver<bool>,
    ) -> Result<bool, DaemonError> {
        if !self.await_frames(Some(stop), None).await? {
            return Ok(false);
        }
        let passed_over = self.pacer.handle_cycle_start(self.host_now());
        self.skip_ticks(observer, passed_over);
        let now = self.origin + self.period * self.core.tick().wrapping_add(1);
        let sample = self.sample.take();
        let plan = self.act(observer, now, sample.as_ref()).await?;
        let wanted = SERVO_COUNT as u32 - (plan.skip_reads | self.bus.absent()).count_ones();
        let budget = if plan.read_all {
            // A fault asks for every servo at once.
            Duration::from_secs(1)
        } else {
            let modelled = self.bus.position_read_cost() * wanted;
            let window = self.pacer.poll_reads(self.host_now(), modelled);
            if self.config.bus.reads_before_frame && window.start > self.host_now() {
                // Frames that come meanwhile are the next cycle's. A stop cuts the wait short:
                // the cycle completes at once.
                self.await_frames(Some(stop), Some(window.start)).await?;
            }
            Duration::from_micros(u64::from(self.config.bus.read_budget_us))
        };
        let started = self.host_now();
        let attempted = self
            .read_back(observer, &plan, sample.as_ref(), budget)
            .await?;
        if attempted > 0 {
            // What all of this cycle's reads take (the budget may have cut them short).
            let took = self.host_now().saturating_sub(started);
            self.pacer
                .handle_reads_done(took * wanted.max(1) / attempted.max(1) as u32);
        }
        // What came during the reads, before the pacer judges which slots passed.
        self.realtime_sample().await?;
        let skipped = self.pacer.handle_idle(self.host_now());
        self.skip_ticks(observer, skipped);
        Ok(true)
    }

    /// Ticks passed over (real time): counted and reported as an overrun, never run.
    fn skip_ticks(&mut self, observer: &mut dyn Observer, skipped: u32) {
        if skipped > 0 {
            self.core.handle_overrun(skipped);
            self.drain_events(observer);
        }
    }

    /// Takes sensor frames into the cycle's sample until the pacer says the next cycle is due,
    /// or until host time `until` when given. False when the stop signal (if given) came.
    async fn await_frames(
        &mut self,
        stop: Option<&tokio::sync::watch::Receiver<bool>>,
        until: Option<Duration>,
    ) -> Result<bool, DaemonError> {
        let mut stop_rx = stop.cloned();
        loop {
            self.realtime_sample().await?;
            let wake = match (self.pacer.poll_timeout(), until) {
                // The cycle is due (before the reads: the next frame came early; read now).
                (None, _) => return Ok(true),
                (Some(d), None) => d,
                (Some(d), Some(u)) => d.min(u),
            };
            if self.host_now() >= wake {
                return Ok(true);
            }
            let deadline = self.clock + wake;
            let stopped = async {
                match stop_rx.as_mut() {
                    Some(rx) => {
                        // An error means the sender is gone: it can never ask to stop.
                        if rx.changed().await.is_err() {
                            std::future::pending::<()>().await;
                        }
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                got = self.telemetry.recv_until_quiet(deadline) => match got {
                    Ok(Some(event)) => self.take_event(event),
                    Ok(None) => {}
                    Err(e) => return Err(self.telemetry_error(e)),
                },
                () = stopped => return Ok(false),
            }
        }
    }

    /// A sensor frame joins the cycle's sample and tells the pacer when it came.
    fn take_event(&mut self, event: BoardEvent) {
        if let BoardEvent::Sensor(s) = event {
            let now = self.host_now();
            self.pacer.handle_frame(now, s.time_us);
            self.sample = Some(match &self.sample {
                Some(old) => newer_sample(old, s),
                None => s,
            });
        }
    }

    /// The core's plan for `now` and `sample`, put on the wire: Moving Speed, LED, the goals;
    /// in real time the heartbeat after them (in lockstep it went first: it asked for the frame).
    async fn act(
        &mut self,
        observer: &mut dyn Observer,
        now: Duration,
        sample: Option<&SensorSample>,
    ) -> Result<Plan, DaemonError> {
        if let Some(s) = sample {
            self.last_sample = Some(*s);
        }
        if observer.take_landing_reset() {
            self.core.request_landing_reset();
        }
        let plan = self.core.handle_sample(now, sample);
        self.drain_events(observer);
        self.execute(&plan).await?;
        if self.pacing == Pacing::Realtime {
            self.send_heartbeat(plan.tick, now.as_micros() as u64)
                .await?;
        }
        Ok(plan)
    }

    /// The cycle's Present Position reads within `budget`, into the core; the repeated goals;
    /// the report. Returns how many reads were attempted.
    async fn read_back(
        &mut self,
        observer: &mut dyn Observer,
        plan: &Plan,
        sample: Option<&SensorSample>,
        budget: Duration,
    ) -> Result<usize, DaemonError> {
        let now = plan.now;
        let readout = match self
            .bus
            .read_present_positions_skipping(budget, &mut self.cursor, plan.skip_reads)
            .await
        {
            Ok(r) => r,
            Err(e) => return Err(self.bus_error(e)),
        };
        for i in 0..SERVO_COUNT {
            self.reads[i] = match (&readout.positions[i], &readout.failures[i]) {
                (Some(r), _) => ServoRead::Position {
                    ticks: r.value,
                    alarms: r.alarms,
                },
                (None, Some(e)) => {
                    tracing::debug!("servo {}: {e}", self.config.servos.ids[i]);
                    ServoRead::Missed
                }
                (None, None) => ServoRead::NotAttempted,
            };
        }
        self.core.handle_reads(now, &self.reads);
        if self.config.bus.repeat_goals {
            // A second copy after the reads: a copy lost to a corrupted byte, or swallowed by a
            // servo parser waiting out a corrupted LEN, is usually delivered by this one.
            // If the reads just started a hold, the copy is the hold.
            let second = if self.core.is_holding() {
                self.core.shutdown_goals()
            } else {
                plan.goals
            };
            if let Some(goals) = &second {
                if let Err(e) = self.bus.write_goals(goals).await {
                    return Err(self.bus_error(e));
                }
            }
        }
        self.drain_events(observer);

        let stepped = sample.is_some() && !plan.holding;
        observer.on_cycle(&CycleReport {
            tick: plan.tick,
            host_time: now,
            sample,
            measurements: if stepped {
                self.core.measurements()
            } else {
                None
            },
            output: if stepped { self.core.output() } else { None },
            goals: plan.goals.as_ref(),
            holding: plan.holding,
            hold_causes: self.core.hold_causes(),
            readout: &readout,
            health: self.health.snapshot(),
            faults: *self.core.counts(),
        });
        Ok(readout.attempted)
    }

    async fn execute(&mut self, plan: &Plan) -> Result<(), DaemonError> {
        if let Some(speed) = plan.moving_speed {
            self.set_moving_speed(speed).await?;
        }
        if let Some(led) = plan.led {
            if let Err(e) = self.telemetry.set_led(led).await {
                return Err(self.telemetry_error(e));
            }
        }
        if let Some(goals) = &plan.goals {
            if let Err(e) = self.bus.write_goals(goals).await {
                return Err(self.bus_error(e));
            }
        }
        Ok(())
    }

    /// Lockstep: the newest frame the heartbeat produced (stamped in `(after_us, until_us]`).
    /// The simulator writes all of a heartbeat's frames at once and the last one is stamped
    /// `until_us`, so the wait ends when that one arrives; when it was lost, when a damaged
    /// frame was followed by a quiet link, or after [`LOCKSTEP_FRAME_WAIT`]. Every surviving
    /// frame of the window is considered, whatever order the bytes were read in, so which
    /// frame a cycle uses does not depend on the host's speed. `None` when all were lost.
    async fn lockstep_sample(
        &mut self,
        tick: u32,
        after_us: u64,
        until_us: u64,
    ) -> Result<Option<SensorSample>, DaemonError> {
        let damaged = |h: &LinkHealth| {
            h.get(crate::health::Counter::TelemetryCrcFailures)
                + h.get(crate::health::Counter::TelemetryDroppedBytes)
        };
        let before = damaged(&self.health);
        let deadline = Instant::now() + LOCKSTEP_FRAME_WAIT;
        let mut newest: Option<SensorSample> = None;
        let mut resends = 0;
        let mut quiet_slices = 0;
        loop {
            let slice = (Instant::now() + LOCKSTEP_POLL).min(deadline);
            match self.telemetry.recv_until_quiet(slice).await {
                Ok(Some(BoardEvent::Sensor(s))) if s.time_us > after_us => {
                    let last_due = s.time_us >= until_us;
                    newest = Some(match &newest {
                        Some(old) if old.time_us >= s.time_us => newer_sample(&s, *old),
                        Some(old) => newer_sample(old, s),
                        None => s,
                    });
                    if last_due {
                        return Ok(newest);
                    }
                }
                Ok(Some(_)) => continue,
                Ok(None) if newest.is_none() && damaged(&self.health) == before => {
                    // Not one byte back: the heartbeat itself was most likely lost on the way
                    // (a heartbeat for a time the board has reached is ignored, so a copy is
                    // harmless).
                    quiet_slices += 1;
                    if Instant::now() >= deadline {
                        self.health.incr(crate::health::Counter::TelemetryTimeouts);
                        return Ok(None);
                    }
                    if quiet_slices % HEARTBEAT_RESEND_SLICES == 0 && resends < HEARTBEAT_RESENDS {
                        resends += 1;
                        self.send_heartbeat(tick, until_us).await?;
                    }
                }
                Ok(None) => {
                    if Instant::now() >= deadline || damaged(&self.health) > before {
                        if newest.is_none() {
                            self.health.incr(crate::health::Counter::TelemetryTimeouts);
                        }
                        return Ok(newest);
                    }
                }
                Err(e) => return Err(self.telemetry_error(e)),
            }
        }
    }

    /// Real time: takes what the link holds now into the cycle's sample, without waiting.
    async fn realtime_sample(&mut self) -> Result<(), DaemonError> {
        loop {
            match self.telemetry.recv_ready().await {
                Ok(Some(event)) => self.take_event(event),
                Ok(None) => return Ok(()),
                Err(e) => return Err(self.telemetry_error(e)),
            }
        }
    }

    /// Stops cleanly: the legs hold where they are (fresh present positions where readable,
    /// clamped), the LED goes off. Tries each link that has not vanished; errors are logged,
    /// not returned: this runs on the way out.
    pub async fn shutdown(&mut self) {
        if !self.torque_on {
            tracing::debug!("shutdown before torque-on: no goals written");
        } else if self.lost != Some(LinkKind::Bus) {
            let mut cursor = 0;
            match self
                .bus
                .read_present_positions(Duration::from_secs(1), &mut cursor)
                .await
            {
                Ok(r) => {
                    let positions: [Option<u16>; SERVO_COUNT] = std::array::from_fn(|i| r.ticks(i));
                    if !self.core.is_holding() {
                        self.core.handle_startup_positions(&positions);
                    }
                }
                Err(e) => tracing::warn!("shutdown: could not read present positions: {e}"),
            }
            match self.core.shutdown_goals() {
                Some(hold) => {
                    if let Err(e) = self.bus.write_goals(&hold).await {
                        tracing::warn!("shutdown: could not write hold goals: {e}");
                    }
                }
                None => tracing::warn!("shutdown: positions unknown, no goals written"),
            }
        } else {
            tracing::error!("shutdown: the servo bus is gone; the servos keep their last goals");
        }
        if self.lost != Some(LinkKind::Telemetry) {
            if let Err(e) = self.telemetry.set_led(LedMode::Off).await {
                tracing::warn!("shutdown: could not turn the LED off: {e}");
            }
        } else {
            tracing::error!("shutdown: the telemetry link is gone; the LED state is unknown");
        }
    }
}
