//! The control cycle's policy as a sans-IO state machine (in the manner of quinn-proto).
//!
//! [`CycleCore`] owns the controller, the joint limits, the hold / lock / alarm / silence state
//! and each servo's freshness. It never touches a link and never reads a clock: the caller
//! hands it the time and what arrived, and takes back a [`Plan`] of what to put on the wire and
//! [`CycleEvent`]s to report. The async [`Daemon`](crate::daemon::Daemon), `replay --controller`,
//! `replay --against sim`, the benches and the tests all drive this one copy of the policy.
//!
//! One cycle:
//!
//! 1. [`CycleCore::handle_sample`] with the cycle's time and the sensor sample (if one arrived):
//!    the core decides whether to hold or to step the controller and returns the [`Plan`]
//!    (Moving Speed, LED, [`ClampedGoals`], which servos to read);
//! 2. the caller executes the plan on the wire;
//! 3. [`CycleCore::handle_reads`] with what each servo answered;
//! 4. [`CycleCore::poll_event`] until `None`.
//!
//! # Fault policy (README "Fault policy")
//! * A servo that misses `missed_reads` consecutive reads, reports a hardware alarm, or sits
//!   beyond its configured limits by more than `limit_margin_ticks`: every leg holds at its last
//!   known position (clamped), the controller is not stepped (no integration), the gear never
//!   locks; control resumes when every servo is fresh, in its limits and without alarm again.
//! * Telemetry silent for `telemetry_silence_ms` (after `startup_grace_ms` before the first
//!   frame): the same hold.
//! * No goal is planned while any servo's position has never been read.
//! * |roll| or |pitch| beyond 45 deg: the gear is tipped; the legs hold.
//!
//! When a real-time cycle runs is [`FramePacer`]'s decision, also sans-IO: on the arrival of its
//! sensor frame, with the reads placed after the goals or just before the next frame.
//!
//! No allocation: events go through a fixed-size queue; an overflowing queue counts what it
//! dropped ([`CycleCore::events_dropped`]).

use std::time::Duration;

use landing_gear_protocol::ax18::units;
use landing_gear_protocol::dxl::ErrorBits;
use landing_gear_protocol::telemetry::LedMode;

use crate::config::{DaemonConfig, SERVO_COUNT};
use crate::controller::{Controller, ControllerError, Event, Leg, Measurements, Output, Stage};
use crate::safety::{ClampedGoals, JointLimits, SafetyError};
use crate::telemetry_client::SensorSample;

/// Attitude beyond which the gear counts as tipped, rad (45 deg).
pub const TIPPED_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Attitude beyond which a leg at its stroke limit counts as saturated, rad (1 deg).
const SATURATION_TILT_RAD: f64 = 0.017_453_292_519_943_295;
/// How long a leg must stay saturated while not level before it is reported.
const SATURATION_REPORT_AFTER: Duration = Duration::from_secs(1);
/// Distance from the stroke limit within which a leg counts as at the limit, m.
const SATURATION_EPS_M: f64 = 1e-4;
/// Capacity of the event queue (events of one cycle: at most a few per servo).
const EVENT_CAPACITY: usize = 64;

/// Errors of the cycle core.
#[derive(Debug, thiserror::Error)]
pub enum CycleError {
    /// The controller could not be built from the configuration.
    #[error("controller: {0}")]
    Controller(#[from] ControllerError),
    /// The configured joint limits are inconsistent.
    #[error("joint limits: {0}")]
    Limits(#[from] SafetyError),
}

/// The fault policy's thresholds (`[loop]` of the daemon configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultPolicy {
    /// Consecutive missed reads after which a servo counts as missing.
    pub missed_reads: u8,
    /// How far (ticks) a present position may sit beyond the configured limits.
    pub limit_margin_ticks: u16,
    /// Telemetry silence after which the legs hold.
    pub telemetry_silence: Duration,
    /// Allowed wait for the first sensor frame after start.
    pub startup_grace: Duration,
}

impl FaultPolicy {
    /// The policy of a daemon configuration.
    pub fn from_config(config: &DaemonConfig) -> Self {
        Self {
            missed_reads: config.cycle.missed_reads.max(1),
            limit_margin_ticks: config.cycle.limit_margin_ticks,
            telemetry_silence: config.telemetry_silence(),
            startup_grace: Duration::from_millis(u64::from(config.cycle.startup_grace_ms)),
        }
    }
}

/// What one servo answered to this cycle's read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ServoRead {
    /// Not asked this cycle (the read budget covered other servos).
    #[default]
    NotAttempted,
    /// Read: Present Position and the alarm bits of the status packet.
    Position {
        /// Present Position, ticks.
        ticks: u16,
        /// Hardware alarm bits of the reply.
        alarms: ErrorBits,
    },
    /// Asked, no usable reply (timeout, corrupt, wrong ID, rejected).
    Missed,
}

/// Why a servo is faulted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ServoFault {
    /// Missed this many consecutive reads.
    Missing {
        /// Consecutive missed reads.
        misses: u32,
    },
    /// The servo reported a hardware alarm.
    Alarm {
        /// The alarm bits, raw.
        bits: u8,
    },
    /// The present position is beyond the configured limits.
    OutOfLimits {
        /// Present Position, ticks.
        ticks: u16,
        /// Configured CW (lower) limit.
        cw: u16,
        /// Configured CCW (upper) limit.
        ccw: u16,
    },
}

impl std::fmt::Display for ServoFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Missing { misses } => write!(f, "missed {misses} consecutive reads"),
            Self::Alarm { bits } => write!(f, "alarm {}", ErrorBits(*bits)),
            Self::OutOfLimits { ticks, cw, ccw } => write!(
                f,
                "present position {ticks} ticks outside the configured limits {cw}..{ccw}"
            ),
        }
    }
}

/// Why the legs hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HoldCauses {
    /// Bit `i`: servo index `i` is faulted.
    pub servos: u8,
    /// Telemetry is silent.
    pub telemetry: bool,
    /// The gear tipped.
    pub tipped: bool,
}

impl HoldCauses {
    /// True when nothing asks for a hold.
    pub fn is_empty(&self) -> bool {
        self.servos == 0 && !self.telemetry && !self.tipped
    }
}

/// Something the cycle noticed, for the log, the recorder and the summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CycleEvent {
    /// A controller event (touchdown, all legs down, lock, reset).
    Controller(Event),
    /// The controller entered a new stage.
    Stage(Stage),
    /// Telemetry silent beyond the configured time (or no first frame within the start-up
    /// grace): legs held, integration stopped.
    TelemetrySilent {
        /// Time since the last frame (or since start).
        silent_for: Duration,
    },
    /// Telemetry is back.
    TelemetryBack,
    /// A servo is faulted: legs held.
    ServoFault {
        /// Servo ID.
        id: u8,
        /// Why.
        fault: ServoFault,
    },
    /// A faulted servo answers again, in its limits, without alarm.
    ServoBack {
        /// Servo ID.
        id: u8,
    },
    /// The legs began to hold at these goals (last known positions, clamped).
    HoldStarted {
        /// The hold goals, ticks.
        goals: [u16; SERVO_COUNT],
    },
    /// Every cause cleared: control resumes.
    Resumed {
        /// How long the hold lasted.
        held_for: Duration,
    },
    /// The estimated attitude passed 45 deg.
    Tipped {
        /// Estimated roll, deg.
        roll_deg: f64,
        /// Estimated pitch, deg.
        pitch_deg: f64,
    },
    /// A leg sat at its stroke limit for a second while the body was not level.
    LegSaturated {
        /// The leg.
        leg: Leg,
    },
    /// Real-time ticks were missed (the cycle took longer than its period); they were skipped.
    Overrun {
        /// Ticks skipped.
        skipped: u32,
    },
}

/// How the daemon reports a [`CycleEvent`] at the default log level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// Normal progress (info).
    Info,
    /// A fault or its recovery (warn).
    Warn,
    /// Harm to the gear is possible (error).
    Error,
}

impl CycleEvent {
    /// The log level the event deserves.
    pub fn severity(&self) -> Severity {
        match self {
            // A leg at its stroke limit is how a landing ends when the terrain exceeds the
            // stroke: the summary says it; it is not a fault of the gear.
            Self::Controller(_) | Self::Stage(_) | Self::LegSaturated { .. } => Severity::Info,
            Self::TelemetryBack | Self::ServoBack { .. } | Self::Resumed { .. } => Severity::Warn,
            Self::HoldStarted { .. } | Self::Overrun { .. } => Severity::Warn,
            Self::TelemetrySilent { .. } | Self::ServoFault { .. } | Self::Tipped { .. } => {
                Severity::Error
            }
        }
    }

    /// True for faults and their recoveries (what the summary lists).
    pub fn is_fault(&self) -> bool {
        !matches!(
            self,
            Self::Controller(_) | Self::Stage(_) | Self::LegSaturated { .. }
        )
    }
}

impl std::fmt::Display for CycleEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Controller(Event::Touchdown(leg)) => write!(f, "touchdown {leg:?}"),
            Self::Controller(Event::AllDown) => f.write_str("all legs down"),
            Self::Controller(Event::Locked) => f.write_str("locked"),
            Self::Controller(Event::Reset) => f.write_str("reset (gear lifted)"),
            Self::Stage(s) => write!(f, "stage {s:?}"),
            Self::TelemetrySilent { silent_for } => write!(
                f,
                "telemetry silent for {} ms: holding legs",
                silent_for.as_millis()
            ),
            Self::TelemetryBack => f.write_str("telemetry back"),
            Self::ServoFault { id, fault } => write!(f, "servo {id} {fault}: holding legs"),
            Self::ServoBack { id } => write!(f, "servo {id} answers again"),
            Self::HoldStarted { goals } => write!(f, "legs held at {goals:?}"),
            Self::Resumed { held_for } => {
                write!(f, "control resumed after {} ms", held_for.as_millis())
            }
            Self::Tipped {
                roll_deg,
                pitch_deg,
            } => write!(
                f,
                "gear tipped: roll {roll_deg:.1} deg, pitch {pitch_deg:.1} deg: holding legs"
            ),
            Self::LegSaturated { leg } => {
                write!(
                    f,
                    "leg {leg:?} at its stroke limit while the body is not level"
                )
            }
            Self::Overrun { skipped } => {
                write!(f, "cycle overran its period: {skipped} tick(s) skipped")
            }
        }
    }
}

/// What the caller puts on the wire this cycle, in this order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    /// Cycle counter.
    pub tick: u32,
    /// Time of the cycle.
    pub now: Duration,
    /// Write this Moving Speed to all servos first (on a change, and on the
    /// [`SPEED_REPEATS`] cycles after it).
    pub moving_speed: Option<u16>,
    /// Set the board LED (only on a change).
    pub led: Option<LedMode>,
    /// Goals for one SYNC_WRITE; `None` writes nothing (a position still unknown).
    pub goals: Option<ClampedGoals>,
    /// Whether the goals are a hold.
    pub holding: bool,
    /// Read Present Position of every servo (`false`: the caller's read budget decides, in
    /// round-robin order).
    pub read_all: bool,
    /// Servos not to read this cycle (bit `i` = servo index `i`): a missing servo is probed
    /// every [`MISSING_PROBE_EVERY`] cycles only, so its timeouts do not eat every cycle.
    pub skip_reads: u8,
}

/// Cycles on which a new Moving Speed is written (SYNC_WRITE has no reply to confirm it).
pub const SPEED_REPEATS: u8 = 5;

/// A missing servo is read once every this many cycles.
pub const MISSING_PROBE_EVERY: u32 = 4;

/// The fastest an AX-18A turns, ticks per second: its no-load speed (e-manual: about 97 rpm
/// at 12 V), whatever Moving Speed asks.
const MAX_TICKS_PER_S: f64 = units::NO_LOAD_RPM * 6.0 / units::DEG_PER_TICK;
/// Margin on that speed (a higher supply voltage, an external push).
const REACH_MARGIN: f64 = 1.5;
/// Ticks always within reach: encoder noise and the read's own timing.
const REACH_SLACK_TICKS: u16 = 20;

/// Fixed-capacity event queue (no allocation after construction).
#[derive(Debug, Clone)]
struct EventQueue {
    slots: [Option<CycleEvent>; EVENT_CAPACITY],
    head: usize,
    len: usize,
    dropped: u64,
}

impl EventQueue {
    fn new() -> Self {
        Self {
            slots: [None; EVENT_CAPACITY],
            head: 0,
            len: 0,
            dropped: 0,
        }
    }

    fn push(&mut self, e: CycleEvent) {
        if self.len == EVENT_CAPACITY {
            self.dropped += 1;
            return;
        }
        self.slots[(self.head + self.len) % EVENT_CAPACITY] = Some(e);
        self.len += 1;
    }

    fn pop(&mut self) -> Option<CycleEvent> {
        if self.len == 0 {
            return None;
        }
        let e = self.slots[self.head].take();
        self.head = (self.head + 1) % EVENT_CAPACITY;
        self.len -= 1;
        e
    }
}

/// Running fault counts of a session, for the summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct FaultCounts {
    /// Servo fault events.
    pub servo_faults: u32,
    /// Telemetry silences.
    pub telemetry_silences: u32,
    /// Holds started.
    pub holds: u32,
    /// Cycles spent holding.
    pub hold_cycles: u32,
    /// Real-time ticks skipped because a cycle overran.
    pub overruns: u32,
    /// Tip-overs seen.
    pub tipped: u32,
    /// Legs reported saturated.
    pub saturated_legs: u32,
    /// Present Position answers set aside as implausible until a second read confirmed them
    /// (a jump faster than the servo can turn, an alarm or a position beyond the limits seen
    /// once: on a noisy wire a damaged reply can pass the 8-bit checksum).
    pub suspect_reads: u32,
}

/// The control cycle's policy. See the module documentation.
#[derive(Debug, Clone)]
pub struct CycleCore {
    controller: Controller,
    limits: JointLimits,
    ids: [u8; SERVO_COUNT],
    /// Servos not fitted (bit `i` = servo index `i`; `DaemonConfig::absent_servos`): never
    /// read, never waited for.
    absent: u8,
    policy: FaultPolicy,
    tick: u32,
    started_at: Option<Duration>,
    /// Last known Present Position per servo (start-up reads fill it).
    present: [Option<u16>; SERVO_COUNT],
    /// Positions read in the last [`handle_reads`](Self::handle_reads), for the controller.
    fresh: [Option<u16>; SERVO_COUNT],
    misses: [u32; SERVO_COUNT],
    /// When `present` was last read (start-up reads have no time).
    present_at: [Option<Duration>; SERVO_COUNT],
    /// A suspect answer awaiting confirmation by the next read.
    suspect: [Option<(u16, ErrorBits, Duration)>; SERVO_COUNT],
    faults: [Option<ServoFault>; SERVO_COUNT],
    silent: bool,
    last_sample_at: Option<Duration>,
    tipped: bool,
    hold: Option<(Duration, ClampedGoals)>,
    last_goals: Option<ClampedGoals>,
    last_led: Option<LedMode>,
    last_speed: Option<u16>,
    speed_repeats: u8,
    last_stage: Stage,
    output: Option<Output>,
    measurements: Option<Measurements>,
    saturated_since: [Option<Duration>; 4],
    saturated_reported: [bool; 4],
    counts: FaultCounts,
    events: EventQueue,
}

impl CycleCore {
    /// Builds the core from a daemon configuration.
    pub fn new(config: &DaemonConfig) -> Result<Self, CycleError> {
        let limits = config.servos.joint_limits()?;
        let controller = Controller::new(&config.controller, &config.kinematics)?;
        let mut core = Self::with_parts(
            controller,
            limits,
            config.servos.ids,
            FaultPolicy::from_config(config),
        );
        core.absent = config.absent_servos();
        Ok(core)
    }

    /// Builds the core from its parts.
    pub fn with_parts(
        controller: Controller,
        limits: JointLimits,
        ids: [u8; SERVO_COUNT],
        policy: FaultPolicy,
    ) -> Self {
        Self {
            controller,
            limits,
            ids,
            absent: 0,
            policy,
            tick: 0,
            started_at: None,
            present: [None; SERVO_COUNT],
            fresh: [None; SERVO_COUNT],
            misses: [0; SERVO_COUNT],
            present_at: [None; SERVO_COUNT],
            suspect: [None; SERVO_COUNT],
            faults: [None; SERVO_COUNT],
            silent: false,
            last_sample_at: None,
            tipped: false,
            hold: None,
            last_goals: None,
            last_led: None,
            last_speed: None,
            speed_repeats: 0,
            last_stage: Stage::Flight,
            output: None,
            measurements: None,
            saturated_since: [None; 4],
            saturated_reported: [false; 4],
            counts: FaultCounts::default(),
            events: EventQueue::new(),
        }
    }

    /// The controller (read-only).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Asks the controller for a landing reset at its next step (the gear lifted, as a flight
    /// controller says): see [`Controller::request_landing_reset`].
    pub fn request_landing_reset(&mut self) {
        self.controller.request_landing_reset();
    }

    /// The joint limits every goal is clamped to.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// The fault policy in force.
    pub fn policy(&self) -> &FaultPolicy {
        &self.policy
    }

    /// Cycles planned so far.
    pub fn tick(&self) -> u32 {
        self.tick
    }

    /// Last known Present Position per servo.
    pub fn present(&self) -> &[Option<u16>; SERVO_COUNT] {
        &self.present
    }

    /// The current fault of each servo.
    pub fn servo_faults(&self) -> &[Option<ServoFault>; SERVO_COUNT] {
        &self.faults
    }

    /// The servos faulted now, as (ID, why), for the end-of-run report.
    pub fn faulted_servos(&self) -> Vec<(u8, String)> {
        self.faults
            .iter()
            .zip(self.ids)
            .filter_map(|(f, id)| f.map(|f| (id, f.to_string())))
            .collect()
    }

    /// Why the legs hold now (empty when they do not).
    pub fn hold_causes(&self) -> HoldCauses {
        let servos = self
            .faults
            .iter()
            .enumerate()
            .filter(|(_, f)| f.is_some())
            .fold(0u8, |m, (i, _)| m | (1 << i));
        HoldCauses {
            servos,
            telemetry: self.silent,
            tipped: self.tipped,
        }
    }

    /// True while the legs hold.
    pub fn is_holding(&self) -> bool {
        self.hold.is_some()
    }

    /// True when the controller is locked and no servo is faulted.
    pub fn is_locked(&self) -> bool {
        self.last_stage == Stage::Locked && self.faults.iter().all(Option::is_none)
    }

    /// The controller's output of the last cycle that stepped it.
    pub fn output(&self) -> Option<&Output> {
        self.output.as_ref()
    }

    /// The measurements of the last cycle that stepped the controller.
    pub fn measurements(&self) -> Option<&Measurements> {
        self.measurements.as_ref()
    }

    /// The goals of the last plan that wrote any.
    pub fn last_goals(&self) -> Option<&ClampedGoals> {
        self.last_goals.as_ref()
    }

    /// Fault counts so far.
    pub fn counts(&self) -> &FaultCounts {
        &self.counts
    }

    /// Events lost to a full queue (the caller did not poll).
    pub fn events_dropped(&self) -> u64 {
        self.events.dropped
    }

    /// Moving Speed and LED the caller has already set (start-up), so the plans only report
    /// changes.
    pub fn note_applied(&mut self, moving_speed: Option<u16>, led: Option<LedMode>) {
        if moving_speed.is_some() {
            self.last_speed = moving_speed;
        }
        if led.is_some() {
            self.last_led = led;
        }
    }

    /// Present positions read at start-up, before torque-on: the first hold holds here.
    pub fn handle_startup_positions(&mut self, positions: &[Option<u16>; SERVO_COUNT]) {
        for (p, n) in self.present.iter_mut().zip(positions) {
            if n.is_some() {
                *p = *n;
            }
        }
    }

    /// Real-time ticks that were skipped because the last cycle overran its period.
    pub fn handle_overrun(&mut self, skipped: u32) {
        if skipped == 0 {
            return;
        }
        self.tick = self.tick.wrapping_add(skipped);
        self.counts.overruns = self.counts.overruns.saturating_add(skipped);
        self.events.push(CycleEvent::Overrun { skipped });
    }

    /// The next event, oldest first.
    pub fn poll_event(&mut self) -> Option<CycleEvent> {
        self.events.pop()
    }

    /// Starts a cycle at `now` with the sensor sample that arrived for it (if any) and returns
    /// what to put on the wire.
    pub fn handle_sample(&mut self, now: Duration, sample: Option<&SensorSample>) -> Plan {
        self.tick = self.tick.wrapping_add(1);
        let started_at = *self.started_at.get_or_insert(now);
        self.update_silence(now, started_at, sample.is_some());

        let mut stepped = None;
        if let Some(s) = sample {
            if self.hold_causes().is_empty() {
                let out = self.step_controller(now, s);
                self.check_tipped(out.roll_rad, out.pitch_rad);
                self.check_saturation(now, &out);
                stepped = Some(out);
            } else {
                // Holding: estimate only (no integration), so a tip-over is still seen.
                let m = self.measurements_of(now, s);
                let (roll, pitch) = self.controller.observe(&m);
                self.check_tipped(roll, pitch);
            }
        }
        self.update_hold(now);

        let mut led = None;
        let mut moving_speed = None;
        let holding = self.hold.is_some();
        let goals = if let Some((_, hold)) = &self.hold {
            Some(*hold)
        } else if let Some(out) = &stepped {
            if let Some(v) = out.moving_speed {
                if self.last_speed != Some(v) {
                    self.last_speed = Some(v);
                    self.speed_repeats = SPEED_REPEATS;
                }
            }
            // Nobody answers a SYNC_WRITE: a change of Moving Speed is sent on several cycles
            // so one packet lost on a noisy bus does not leave the legs at the old speed.
            if self.speed_repeats > 0 {
                self.speed_repeats -= 1;
                moving_speed = self.last_speed;
            }
            self.all_known()
                .then(|| self.limits.clamp(&out.goals_ticks))
        } else {
            // A frame merely late: keep the last goals so a jittery link does not stall the legs.
            self.last_goals
        };
        let want_led = if holding {
            LedMode::Off
        } else {
            stepped
                .as_ref()
                .map(|o| o.led)
                .or(self.last_led)
                .unwrap_or(LedMode::Off)
        };
        if self.last_led != Some(want_led) {
            led = Some(want_led);
            self.last_led = Some(want_led);
        }
        if goals.is_some() {
            self.last_goals = goals;
        }
        if holding {
            self.counts.hold_cycles = self.counts.hold_cycles.saturating_add(1);
        }
        Plan {
            tick: self.tick,
            now,
            moving_speed,
            led,
            goals,
            holding,
            read_all: holding || self.faults.iter().any(Option::is_some),
            skip_reads: self.skip_mask(),
        }
    }

    /// What each servo answered this cycle (index = servo index).
    pub fn handle_reads(&mut self, now: Duration, reads: &[ServoRead; SERVO_COUNT]) {
        for (i, read) in reads.iter().enumerate() {
            self.fresh[i] = None;
            let fault = match *read {
                ServoRead::NotAttempted => continue,
                ServoRead::Missed => self.missed(i),
                ServoRead::Position { ticks, alarms } => {
                    if self.is_suspect(i, now, ticks, alarms)
                        && !self.confirms(i, now, ticks, alarms)
                    {
                        // Set aside, not believed: it would move a hold or a lock. A servo
                        // that keeps answering nonsense ends up missing.
                        self.suspect[i] = Some((ticks, alarms, now));
                        self.counts.suspect_reads = self.counts.suspect_reads.saturating_add(1);
                        self.missed(i)
                    } else {
                        self.suspect[i] = None;
                        self.misses[i] = 0;
                        self.present[i] = Some(ticks);
                        self.present_at[i] = Some(now);
                        self.fresh[i] = Some(ticks);
                        let (cw, ccw) = (self.limits.cw[i], self.limits.ccw[i]);
                        if !alarms.is_empty() {
                            Some(ServoFault::Alarm { bits: alarms.0 })
                        } else if self.beyond_limits(i, ticks) {
                            Some(ServoFault::OutOfLimits { ticks, cw, ccw })
                        } else {
                            None
                        }
                    }
                }
            };
            self.set_fault(i, fault);
        }
        // A new fault holds from the next plan on; note it now so the event order is cause,
        // then hold.
        self.update_hold(now);
    }

    /// One more read of servo `i` without a usable answer: its fault once there are enough.
    fn missed(&mut self, i: usize) -> Option<ServoFault> {
        self.misses[i] = self.misses[i].saturating_add(1);
        if self.misses[i] >= u32::from(self.policy.missed_reads) {
            Some(ServoFault::Missing {
                misses: self.misses[i],
            })
        } else {
            self.faults[i]
        }
    }

    fn beyond_limits(&self, i: usize, ticks: u16) -> bool {
        let m = self.policy.limit_margin_ticks;
        ticks.saturating_add(m) < self.limits.cw[i] || ticks > self.limits.ccw[i].saturating_add(m)
    }

    /// Whether `ticks` is farther from `from` (read at `from_at`) than the servo can turn by
    /// `now`. Without a time (a start-up read) any distance is possible.
    fn out_of_reach(from: u16, from_at: Option<Duration>, now: Duration, ticks: u16) -> bool {
        let Some(at) = from_at else {
            return false;
        };
        let dt = now.saturating_sub(at).as_secs_f64();
        let reach = MAX_TICKS_PER_S * dt * REACH_MARGIN + f64::from(REACH_SLACK_TICKS);
        f64::from(ticks.abs_diff(from)) > reach
    }

    /// An answer that would start a fault, or that jumped beyond what the motor can do since
    /// the last believed one: believed only once a second answer agrees.
    fn is_suspect(&self, i: usize, now: Duration, ticks: u16, alarms: ErrorBits) -> bool {
        if self.faults[i].is_some() {
            // Already faulted: an answer confirms or clears the fault as it is.
            return false;
        }
        !alarms.is_empty()
            || self.beyond_limits(i, ticks)
            || self.present[i]
                .is_some_and(|p| Self::out_of_reach(p, self.present_at[i], now, ticks))
    }

    /// Whether this answer agrees with the suspect one before it: both alarmed, or within the
    /// motor's reach of each other (a servo in wheel mode stays within reach of itself).
    fn confirms(&self, i: usize, now: Duration, ticks: u16, alarms: ErrorBits) -> bool {
        let Some((prev, prev_alarms, prev_at)) = self.suspect[i] else {
            return false;
        };
        (!alarms.is_empty() && !prev_alarms.is_empty())
            || !Self::out_of_reach(prev, Some(prev_at), now, ticks)
    }

    fn set_fault(&mut self, i: usize, fault: Option<ServoFault>) {
        let id = self.ids[i];
        match (self.faults[i], fault) {
            (None, Some(f)) => {
                self.counts.servo_faults = self.counts.servo_faults.saturating_add(1);
                self.events.push(CycleEvent::ServoFault { id, fault: f });
            }
            (Some(old), Some(f)) if std::mem::discriminant(&old) != std::mem::discriminant(&f) => {
                self.counts.servo_faults = self.counts.servo_faults.saturating_add(1);
                self.events.push(CycleEvent::ServoFault { id, fault: f });
            }
            (Some(_), None) => self.events.push(CycleEvent::ServoBack { id }),
            _ => {}
        }
        self.faults[i] = fault;
    }

    fn skip_mask(&self) -> u8 {
        if self.tick.is_multiple_of(MISSING_PROBE_EVERY) {
            return self.absent;
        }
        self.faults
            .iter()
            .enumerate()
            .filter(|(_, f)| matches!(f, Some(ServoFault::Missing { .. })))
            .fold(self.absent, |m, (i, _)| m | (1 << i))
    }

    fn all_known(&self) -> bool {
        self.present
            .iter()
            .enumerate()
            .all(|(i, p)| p.is_some() || self.absent & (1 << i) != 0)
    }

    fn update_silence(&mut self, now: Duration, started_at: Duration, fresh: bool) {
        if fresh {
            self.last_sample_at = Some(now);
            if self.silent {
                self.silent = false;
                self.events.push(CycleEvent::TelemetryBack);
            }
            return;
        }
        if self.silent {
            return;
        }
        let (since, limit) = match self.last_sample_at {
            Some(t) => (t, self.policy.telemetry_silence),
            None => (started_at, self.policy.startup_grace),
        };
        let silent_for = now.saturating_sub(since);
        if silent_for > limit {
            self.silent = true;
            self.counts.telemetry_silences = self.counts.telemetry_silences.saturating_add(1);
            self.events.push(CycleEvent::TelemetrySilent { silent_for });
        }
    }

    fn measurements_of(&self, now: Duration, s: &SensorSample) -> Measurements {
        Measurements {
            now,
            board_time_us: s.time_us,
            accel: s.frame.accel,
            gyro: s.frame.gyro,
            fsr: s.frame.fsr,
            range_mm: s.frame.fresh_range_mm(),
            present_ticks: self.fresh,
        }
    }

    fn step_controller(&mut self, now: Duration, s: &SensorSample) -> Output {
        let m = self.measurements_of(now, s);
        let out = *self.controller.step(&m);
        self.measurements = Some(m);
        self.output = Some(out);
        for e in out.events.iter() {
            self.events.push(CycleEvent::Controller(e));
        }
        if out.stage != self.last_stage {
            self.last_stage = out.stage;
            self.events.push(CycleEvent::Stage(out.stage));
        }
        out
    }

    fn check_tipped(&mut self, roll: f64, pitch: f64) {
        let tipped = roll.abs() > TIPPED_RAD || pitch.abs() > TIPPED_RAD;
        if tipped && !self.tipped {
            self.tipped = true;
            self.counts.tipped = self.counts.tipped.saturating_add(1);
            self.events.push(CycleEvent::Tipped {
                roll_deg: roll.to_degrees(),
                pitch_deg: pitch.to_degrees(),
            });
        }
    }

    fn check_saturation(&mut self, now: Duration, out: &Output) {
        let landing = matches!(out.stage, Stage::Landing1 | Stage::Landing2);
        let tilted =
            out.roll_rad.abs() > SATURATION_TILT_RAD || out.pitch_rad.abs() > SATURATION_TILT_RAD;
        let geom = self.controller.geometry();
        for leg in Leg::ALL {
            let i = leg.index();
            let y = out.legs[i].foot_target.1;
            let at_limit = (y - geom.y_max).abs() < SATURATION_EPS_M
                || (y - geom.y_min).abs() < SATURATION_EPS_M;
            if landing && tilted && at_limit {
                let since = *self.saturated_since[i].get_or_insert(now);
                if !self.saturated_reported[i]
                    && now.saturating_sub(since) >= SATURATION_REPORT_AFTER
                {
                    self.saturated_reported[i] = true;
                    self.counts.saturated_legs = self.counts.saturated_legs.saturating_add(1);
                    self.events.push(CycleEvent::LegSaturated { leg });
                }
            } else {
                self.saturated_since[i] = None;
            }
            if out.events.contains(Event::Reset) {
                self.saturated_reported[i] = false;
            }
        }
    }

    /// Enters or leaves the hold as the causes say.
    fn update_hold(&mut self, now: Duration) {
        let hold_wanted = !self.hold_causes().is_empty();
        match (&self.hold, hold_wanted) {
            (None, true) => {
                // Last known positions, else the last goal; clamped. A servo never read keeps
                // no goal: the plan writes nothing until every position is known.
                if !self.all_known() {
                    if let Some(last) = self.last_goals {
                        self.start_hold(now, last);
                    }
                    return;
                }
                let held: [u16; SERVO_COUNT] =
                    std::array::from_fn(|i| self.present[i].unwrap_or(0));
                let goals = self.limits.clamp(&held);
                self.start_hold(now, goals);
            }
            (Some((since, _)), false) => {
                let held_for = now.saturating_sub(*since);
                self.hold = None;
                self.events.push(CycleEvent::Resumed { held_for });
            }
            _ => {}
        }
    }

    fn start_hold(&mut self, now: Duration, goals: ClampedGoals) {
        self.hold = Some((now, goals));
        self.counts.holds = self.counts.holds.saturating_add(1);
        self.events.push(CycleEvent::HoldStarted {
            goals: *goals.ticks(),
        });
    }

    /// The goals torque-on holds: every start-up position, clamped (all eight are read before
    /// this is asked, or start-up has already failed).
    pub fn startup_goals(&self, positions: &[Option<u16>; SERVO_COUNT]) -> ClampedGoals {
        let held: [u16; SERVO_COUNT] =
            std::array::from_fn(|i| positions[i].or(self.present[i]).unwrap_or(0));
        self.limits.clamp(&held)
    }

    /// Goals that keep every servo where it is (last known positions, clamped), for the way out.
    pub fn shutdown_goals(&self) -> Option<ClampedGoals> {
        if let Some((_, g)) = &self.hold {
            return Some(*g);
        }
        if self.all_known() {
            let held: [u16; SERVO_COUNT] = std::array::from_fn(|i| self.present[i].unwrap_or(0));
            return Some(self.limits.clamp(&held));
        }
        None
    }

    /// The servo IDs in index order.
    pub fn ids(&self) -> &[u8; SERVO_COUNT] {
        &self.ids
    }
}

/// Frames over which [`FramePacer`] keeps the smallest transit (host arrival minus board time):
/// the earliest a frame has come is the best estimate of when the next one can come.
const TRANSIT_WINDOW: usize = 32;
/// Board time this many periods past the next slot puts the slots on the board's clock anew.
const REANCHOR_AFTER_PERIODS: u64 = 64;
/// The reads end this long before the next cycle's frame is predicted to arrive.
pub const READ_GUARD: Duration = Duration::from_micros(300);
/// The async layer's timers fire up to this late (tokio's timer wheel has a 1 ms resolution):
/// the reads are started this much earlier than they would need to be.
pub const TIMER_SLACK: Duration = Duration::from_millis(1);

/// When this cycle's Present Position reads run, in host time (see [`FramePacer::poll_reads`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadWindow {
    /// Start the reads at (or after) this time.
    pub start: Duration,
    /// The next cycle's frame can come from this time on, less [`READ_GUARD`] (`None`: no
    /// prediction yet).
    pub end: Option<Duration>,
}

/// When the real-time cycle runs: on the arrival of the sensor frame it is for (sans-IO).
///
/// The board streams at a known rate, `frames_per_cycle` frames per control period. The cycles
/// keep slots one period apart on the board's clock, anchored at the first frame; a slot's
/// frame is the first at or past it (half a stream period early counts), so a measurement acts
/// as soon as it arrives and a lost frame is replaced by the next one:
///
/// 1. [`handle_frame`](Self::handle_frame) for every sensor frame, with its host arrival time
///    and board time. [`poll_timeout`](Self::poll_timeout) is `None` once the slot's frame is
///    in (run the cycle now), otherwise the host time at which the cycle runs without it (half a
///    period past its predicted arrival: telemetry late or silent, which the cycle core's
///    silence rule judges);
/// 2. [`handle_cycle_start`](Self::handle_cycle_start) when the cycle runs;
/// 3. after the goals, [`poll_reads`](Self::poll_reads): the reads are put just before the next
///    frame can come, so the positions the next cycle's controller sees are at most about
///    [`READ_GUARD`] + [`TIMER_SLACK`] + the reads' own duration old, and the reads are over
///    when it comes; [`handle_reads_done`](Self::handle_reads_done) with how long they took;
/// 4. [`handle_idle`](Self::handle_idle) when the cycle's work is done: slots whose frame came
///    more than a quarter period ago are skipped (the cycle overran them), never run in a burst.
///
/// A frame's arrival is predicted as its board time plus the quickest transit of the last
/// [`TRANSIT_WINDOW`] frames, so the slots follow the board's clock however it drifts from the
/// host's. Before the first frame the cycles keep the fixed grid of the period. Time is an
/// input: the pacer never reads a clock.
#[derive(Debug, Clone)]
pub struct FramePacer {
    period_us: u64,
    /// Half the board's stream period: a frame this close before the slot is the slot's.
    half_stream_us: u64,
    /// Board time of the next cycle's slot (`None` before the first frame).
    next_slot_us: Option<u64>,
    /// Board time of the newest frame.
    newest_us: u64,
    /// Host time (µs) minus board time (µs) of the last frames.
    transit: [i64; TRANSIT_WINDOW],
    transit_len: usize,
    transit_next: usize,
    /// Host time of the next cycle on the fixed grid (no frame yet).
    grid_due: Duration,
    /// How long the last reads took (the longest of recent ones, decaying).
    read_took: Option<Duration>,
}

impl FramePacer {
    /// A pacer for control period `period` over a sensor stream of period `stream_period`, the
    /// first cycle due at host time `period` unless a frame comes first.
    pub fn new(period: Duration, stream_period: Duration) -> Self {
        let period_us = (period.as_micros() as u64).max(1);
        Self {
            period_us,
            half_stream_us: (stream_period.as_micros() as u64).min(period_us) / 2,
            next_slot_us: None,
            newest_us: 0,
            transit: [0; TRANSIT_WINDOW],
            transit_len: 0,
            transit_next: 0,
            grid_due: period,
            read_took: None,
        }
    }

    /// The control period.
    pub fn period(&self) -> Duration {
        Duration::from_micros(self.period_us)
    }

    /// A sensor frame stamped `board_us` (board time, unwrapped) arrived at host time `now`.
    pub fn handle_frame(&mut self, now: Duration, board_us: u64) {
        // A board whose clock went back (a restart) or leapt far ahead of the slots.
        let jumped = board_us + 2 * self.period_us < self.newest_us
            || self
                .next_slot_us
                .is_some_and(|s| board_us > s + REANCHOR_AFTER_PERIODS * self.period_us);
        if self.next_slot_us.is_none() || jumped {
            // The first frame, or a clock that jumped: slots on the board's clock from here.
            self.next_slot_us = Some(board_us);
            self.newest_us = board_us;
            self.transit_len = 0;
            self.transit_next = 0;
        }
        self.newest_us = self.newest_us.max(board_us);
        self.transit[self.transit_next] = now.as_micros() as i64 - board_us as i64;
        self.transit_next = (self.transit_next + 1) % TRANSIT_WINDOW;
        self.transit_len = (self.transit_len + 1).min(TRANSIT_WINDOW);
    }

    /// Host time at which the frame of the slot at board time `slot_us` can arrive: the
    /// quickest recent transit after it.
    fn arrival(&self, slot_us: u64) -> Option<Duration> {
        let transit = self.transit[..self.transit_len].iter().min()?;
        let at = slot_us as i64 + transit;
        Some(Duration::from_micros(u64::try_from(at).unwrap_or(0)))
    }

    /// Host time at which the next cycle's frame can arrive (`None` before the first frame).
    pub fn next_frame_at(&self) -> Option<Duration> {
        self.arrival(self.next_slot_us?)
    }

    /// `None` when the next cycle's frame is in (run it now); otherwise the host time at which
    /// it runs without it.
    pub fn poll_timeout(&self) -> Option<Duration> {
        let Some(slot) = self.next_slot_us else {
            return Some(self.grid_due);
        };
        if self.newest_us + self.half_stream_us >= slot {
            return None;
        }
        Some(self.arrival(slot)? + self.period() / 2)
    }

    /// The cycle runs at host time `now` (on its frame or at its timeout). Returns the slots
    /// passed over: the frames of several slots came at once (a link that stalled), and the
    /// newest of them is the one used.
    pub fn handle_cycle_start(&mut self, now: Duration) -> u32 {
        let period = self.period();
        match self.next_slot_us.as_mut() {
            Some(slot) => {
                let ahead = (self.newest_us + self.half_stream_us).saturating_sub(*slot);
                let extra = ahead / self.period_us;
                *slot += (extra + 1) * self.period_us;
                self.grid_due = now + period;
                u32::try_from(extra).unwrap_or(u32::MAX)
            }
            None => {
                self.grid_due += period;
                0
            }
        }
    }

    /// When this cycle's reads run, asked after the goals are out at host time `now`, for reads
    /// that take `reads` by the bus timing model: late enough that the positions are fresh when
    /// the next frame comes, early enough that they are over [`READ_GUARD`] before it. With no
    /// prediction yet they run now.
    pub fn poll_reads(&self, now: Duration, reads: Duration) -> ReadWindow {
        let Some(next) = self.next_frame_at() else {
            return ReadWindow {
                start: now,
                end: None,
            };
        };
        let end = next.saturating_sub(READ_GUARD).max(now);
        let took = self.read_took.map_or(reads, |t| t.max(reads));
        ReadWindow {
            start: end.saturating_sub(took + TIMER_SLACK).max(now),
            end: Some(end),
        }
    }

    /// This cycle's reads took `took`: the estimate keeps the longest recent one, forgetting
    /// an old peak by 1/8 a cycle.
    pub fn handle_reads_done(&mut self, took: Duration) {
        self.read_took = Some(match self.read_took {
            Some(old) => took.max(old - old / 8),
            None => took,
        });
    }

    /// The cycle's work is done at host time `now` (and the frames that came meanwhile are
    /// handed in). Returns the slots skipped because their time passed while it ran, never to be
    /// run in a burst: a slot whose frame is in and could have come more than an eighth of a
    /// period before `now` (it would act on a stale frame, off its slot), or whose frame is not
    /// in and whose timeout has passed. Before the first frame: the grid times before `now`.
    pub fn handle_idle(&mut self, now: Duration) -> u32 {
        let period = self.period();
        let mut skipped = 0u32;
        let Some(mut slot) = self.next_slot_us else {
            let late = now.saturating_sub(self.grid_due);
            if !late.is_zero() {
                skipped = late.as_nanos().div_ceil(period.as_nanos().max(1)) as u32;
                self.grid_due += period * skipped;
            }
            return skipped;
        };
        while let Some(at) = self.arrival(slot) {
            let frame_in = self.newest_us + self.half_stream_us >= slot;
            let allowed = if frame_in { period / 8 } else { period / 2 };
            if at + allowed >= now {
                break;
            }
            slot += self.period_us;
            skipped = skipped.saturating_add(1);
        }
        self.next_slot_us = Some(slot);
        skipped
    }
}
