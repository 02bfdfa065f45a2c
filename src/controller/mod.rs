//! The landing controller: a pure step function of (measurements, internal state), a port of the
//! prototype firmware's `loop()` (thesis App. C) with the control laws of chapter 5 and the
//! digital implementation of section 6.3.
//!
//! No I/O, no clock reads, no allocation in [`Controller::step`]; time comes from the board
//! timestamps in [`Measurements`]. The plant is never imported here.
//!
//! # Stages (App. C `loop()`, thesis Figures 6-4 and 6-5)
//! * filtered range > 500 mm: [`Stage::Flight`], flight pose, landing state reset;
//! * 300..=500 mm: [`Stage::Approach`], landing pose;
//! * < 300 mm: landing armed (Moving Speed 300), landing pose held until a foot touches;
//!   [`Stage::Landing1`] from the first touchdown (force PD per leg, eq. 5.1, plus attitude
//!   control with stage-1 gains; legs that have not touched extend at a fixed rate);
//!   [`Stage::Landing2`] once all four have touched (attitude only, stage-2 gains, legs out of
//!   contact extend slowly); [`Stage::Locked`] once all four feet are in contact and roll and
//!   pitch have stayed within the balanced band for `lock_after_s` (goals := present
//!   positions or the last goals, as `lock` says; LED on, Moving Speed 150).
//! * Lifted above 250 mm while locked (or before any touchdown), or above 500 mm at any time:
//!   back to the initial state (App. C `resetvalues`).
//!
//! # Deviations from the firmware (each also commented where it is implemented)
//! * Per-cycle increments are rates per second and derivatives/integrals use the measured dt;
//!   the filters' per-sample gains and the Kalman `R_measure` are converted for the actual dt
//!   so their time constants stay those of the 50 ms firmware (20 Hz reproduces it exactly).
//! * The stage-1 force law ([`force_law`]) differentiates the filtered FSR only between two
//!   samples in contact, bounds its proportional step to that of a first-order loop and adds a
//!   bounded integral, so that a faster loop lands as the 20 Hz one (`ForceConfig::firmware` is
//!   the firmware's law).
//! * The "touched" latch of thesis 5.3: a touched leg in stage 1 may retract or stop, never
//!   extend (the firmware let the force PD extend it while 300 < FSR < 400).
//! * The lock timer starts when all legs are down and counts only while all four feet are in
//!   contact (thesis 6.3); the firmware counted from 300 mm and only checked "touched".
//! * Leg adjustments are bounded to the kinematic range (no wind-up; the firmware clamped the
//!   adjustment against `Y_max`, a position, and capped retraction at 0.065 m).
//! * Filters are seeded by their first sample; the Kalman angle starts at the accelerometer's;
//!   the filtered FSR is kept in f64 (the firmware stored it in an `int`, truncating).
//! * Exactly 300 / 500 mm belong to the landing-pose band (the firmware's strict comparisons
//!   left them undefined); a locked gear lifted past 250 mm resets even if the range jumps.
//! * The LED is switched off on every reset; Moving Speed is 300 whenever landing is armed.
//! * `e1_pitch` and the force PD memory are cleared on reset; super-twisting uses sgn(0) = 0
//!   (the firmware's `s/abs(s)` was NaN at 0).

pub mod attitude;
pub mod config;
pub mod estimator;
pub mod kinematics;

use std::time::Duration;

pub use attitude::{AttitudeCommand, AttitudeController, GainSet};
pub use config::{AttitudeLaw, ControllerConfig, ForceDerivative, LockMode};
pub use estimator::{AttitudeEstimator, Kalman, LowPass};
pub use kinematics::{angle_to_ticks, ticks_to_angle, KinematicsError, Leg, LegGeometry};
pub use landing_gear_protocol::telemetry::LedMode;

/// One control-cycle sample of every sensor, as the daemon assembled it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Measurements {
    /// Host time of the sample (virtual in tests); stamps touchdown and lock times only.
    pub now: Duration,
    /// Board clock of the sensor frame, µs, unwrapped; every dt is taken from it.
    pub board_time_us: u64,
    /// MPU-6050 accelerometer X, Y, Z in IMU axes, raw.
    pub accel: [i16; 3],
    /// MPU-6050 gyroscope X, Y, Z in IMU axes, raw (131 LSB per deg/s).
    pub gyro: [i16; 3],
    /// FSR ADC counts, leg order LF, RF, LB, RB.
    pub fsr: [u16; 4],
    /// Range in mm when a fresh, valid measurement arrived; `None` holds the filter.
    pub range_mm: Option<u16>,
    /// Present Position per servo (index = id - 1), `None` when not read this cycle.
    pub present_ticks: [Option<u16>; 8],
}

/// Landing stage (thesis Figure 6-5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize)]
pub enum Stage {
    /// Above the flight threshold (or no range yet): flight pose.
    #[default]
    Flight,
    /// Landing pose: between the thresholds, or armed below 300 mm before the first touchdown.
    Approach,
    /// From the first touchdown: force PD + attitude control (stage-1 gains).
    Landing1,
    /// All legs have touched: attitude control alone (stage-2 gains).
    Landing2,
    /// Landing finished: legs hold the goals latched at lock ([`LockMode`]).
    Locked,
}

/// Something that happened during one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Event {
    /// This leg's FSR crossed the contact threshold for the first time this landing.
    Touchdown(Leg),
    /// The fourth leg touched down: stage 2 begins.
    AllDown,
    /// The legs were locked.
    Locked,
    /// A landing in progress or finished was abandoned (gear lifted away).
    Reset,
}

/// The set of [`Event`]s of one step (a bitset, no allocation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Events(u8);

impl Events {
    // Reset first: within one step a reset always comes before the touchdowns, all-down or
    // lock that follow it (a reset requested on the ground re-touches in the same step).
    const ORDER: [Event; 7] = [
        Event::Reset,
        Event::Touchdown(Leg::LF),
        Event::Touchdown(Leg::RF),
        Event::Touchdown(Leg::LB),
        Event::Touchdown(Leg::RB),
        Event::AllDown,
        Event::Locked,
    ];

    const fn bit(event: Event) -> u8 {
        match event {
            Event::Touchdown(leg) => 1 << leg.index(),
            Event::AllDown => 1 << 4,
            Event::Locked => 1 << 5,
            Event::Reset => 1 << 6,
        }
    }

    /// True when `event` happened.
    pub fn contains(self, event: Event) -> bool {
        self.0 & Self::bit(event) != 0
    }

    /// True when nothing happened.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The events in the order they happened: Reset, touchdowns in leg order, AllDown, Locked.
    pub fn iter(self) -> impl Iterator<Item = Event> {
        Self::ORDER.into_iter().filter(move |e| self.contains(*e))
    }

    fn insert(&mut self, event: Event) {
        self.0 |= Self::bit(event);
    }
}

/// Per-leg part of [`Output`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegOutput {
    /// The leg has touched since the last reset (latched).
    pub touched: bool,
    /// The foot is in contact now.
    pub contact: bool,
    /// Low-passed FSR counts.
    pub fsr_filtered: f64,
    /// Adjustment of the foot height from the landing pose, m (App. C `incr`): positive =
    /// foot toward the hip (retracted), negative = extended.
    pub adjust_m: f64,
    /// Foot target (x, y) in the leg plane, m.
    pub foot_target: (f64, f64),
    /// Attitude controller's vertical foot velocity for this leg, m/s (positive = retract).
    pub vz_m_s: f64,
    /// Foot position (x, y) from this cycle's present positions, when both joints were read.
    pub measured_foot: Option<(f64, f64)>,
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// Goal servo angles, rad (index = id - 1).
    pub goals_rad: [f64; 8],
    /// Goal positions, ticks (eq. 4.7), NOT yet clamped: the writer applies
    /// [`crate::safety::JointLimits::clamp`] right before encoding.
    pub goals_ticks: [u16; 8],
    /// True while locked: the goals are the ones latched at lock ([`LockMode`]); re-sending
    /// them or writing nothing are both correct.
    pub hold: bool,
    /// `Some(v)` when the Moving Speed register should change to `v` (reported once per change).
    pub moving_speed: Option<u16>,
    /// Landing LED.
    pub led: LedMode,
    /// Stage after this step.
    pub stage: Stage,
    /// What happened during this step.
    pub events: Events,
    /// Per-leg detail, leg order.
    pub legs: [LegOutput; 4],
    /// Attitude command of this step (zero outside the landing stages).
    pub attitude: AttitudeCommand,
    /// Estimated roll, rad (FLU: positive raises the left side).
    pub roll_rad: f64,
    /// Estimated pitch, rad (FLU: positive lowers the nose).
    pub pitch_rad: f64,
    /// Filtered range, mm (`None` until the first valid measurement).
    pub range_mm_filtered: Option<f64>,
    /// Sample interval used by this step, s (after the `max_dt_s` bound; 0 on the first step).
    pub dt_s: f64,
}

/// Per-leg landing state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegState {
    /// Touched since the last reset (App. C `touchedXX`).
    pub touched: bool,
    /// In contact now (App. C `contactXX`).
    pub contact: bool,
    /// Low-passed FSR counts.
    pub fsr_filtered: f64,
    /// Foot height adjustment from the landing pose, m (App. C `incrXX`; positive = retracted).
    pub adjust_m: f64,
    /// Previous force error of the force law (App. C `e1_xx`; 0 after contact is lost).
    pub force_e_prev: f64,
    /// Filtered FSR of the previous sample while in contact (derivative on the measurement).
    pub force_fsr_prev: Option<f64>,
    /// Integral term of the force law, m/s (<= 0: it only ever asks to retract); kept while
    /// the foot is out of contact, cleared on reset.
    pub force_integral: f64,
    /// Host time of this leg's touchdown.
    pub touchdown_at: Option<Duration>,
}

/// The controller's state, readable between steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// Current stage.
    pub stage: Stage,
    /// Per-leg state, leg order.
    pub legs: [LegState; 4],
    /// Legs touched since the last reset (App. C `tot`).
    pub touched_count: u8,
    /// Balanced time accumulated in stage 2, µs.
    pub balanced_us: u64,
    /// Estimated roll, rad.
    pub roll_rad: f64,
    /// Estimated pitch, rad.
    pub pitch_rad: f64,
    /// Filtered range, mm.
    pub range_mm_filtered: Option<f64>,
    /// Board time of the last sample, µs.
    pub board_time_us: Option<u64>,
    /// Host time of the last sample.
    pub now: Duration,
    /// Goals latched at lock, ticks.
    pub locked_goals: Option<[u16; 8]>,
    /// Host time of the first touchdown.
    pub first_touchdown_at: Option<Duration>,
    /// Host time the fourth leg touched.
    pub all_down_at: Option<Duration>,
    /// Host time of the lock.
    pub locked_at: Option<Duration>,
    /// Moving Speed last reported in [`Output::moving_speed`].
    pub moving_speed: Option<u16>,
    /// Steps taken since construction or [`Controller::reset`].
    pub steps: u64,
}

/// Errors of the controller layer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// A configuration value is out of its domain.
    #[error("invalid controller config `{field}`: {reason}")]
    InvalidConfig {
        /// Dotted path of the field in the `[controller]` table.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The leg geometry is unusable.
    #[error("leg geometry: {0}")]
    Geometry(#[from] KinematicsError),
}

/// Range band of the filtered distance (App. C `loop()` branches).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Band {
    Flight,
    Pose,
    Land,
}

/// The landing controller.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    geom: LegGeometry,
    max_dt_us: u64,
    lock_after_us: u64,
    estimator: AttitudeEstimator,
    fsr_filters: [LowPass; 4],
    range_filter: LowPass,
    last_range_us: Option<u64>,
    attitude: AttitudeController,
    landing_pose: [(f64, f64); 4],
    flight_pose: [(f64, f64); 4],
    state: State,
    output: Output,
    initial_output: Output,
    /// A landing reset asked for from outside (the flight controller says the gear lifted),
    /// applied at the next step.
    reset_requested: bool,
}

impl Controller {
    /// Validates `cfg` and `kin` and builds a controller in its initial state (flight pose).
    pub fn new(cfg: &ControllerConfig, kin: &LegGeometry) -> Result<Self, ControllerError> {
        validate(cfg)?;
        kin.validate()?;
        let landing_pose = Leg::ALL.map(|l| kin.landing_pose(l));
        let flight_pose = Leg::ALL.map(|l| kin.flight_pose(l));
        let mut goals_rad = [0.0; 8];
        let mut goals_ticks = [0u16; 8];
        for leg in Leg::ALL {
            let (x, y) = flight_pose[leg.index()];
            let angles = kin.ik(leg, x, y)?;
            for j in 0..2 {
                goals_rad[leg.servo_index(j)] = angles[j];
                goals_ticks[leg.servo_index(j)] = angle_to_ticks(angles[j])?;
            }
        }
        let est = &cfg.estimator;
        let output = Output {
            goals_rad,
            goals_ticks,
            hold: false,
            moving_speed: None,
            led: LedMode::Off,
            stage: Stage::Flight,
            events: Events::default(),
            legs: Leg::ALL.map(|l| LegOutput {
                foot_target: flight_pose[l.index()],
                ..LegOutput::default()
            }),
            attitude: AttitudeCommand::default(),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            range_mm_filtered: None,
            dt_s: 0.0,
        };
        Ok(Self {
            cfg: cfg.clone(),
            geom: *kin,
            max_dt_us: (cfg.max_dt_s * 1e6).round() as u64,
            lock_after_us: (cfg.lock_after_s * 1e6).round() as u64,
            estimator: AttitudeEstimator::new(est),
            fsr_filters: [LowPass::new(est.fsr_alpha, est.reference_period_s); 4],
            range_filter: LowPass::new(est.range_gain, est.reference_period_s),
            last_range_us: None,
            attitude: AttitudeController::new(cfg.attitude, cfg.pd, cfg.smc, cfg.super_twisting),
            landing_pose,
            flight_pose,
            state: State::default(),
            output,
            initial_output: output,
            reset_requested: false,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The leg geometry in use.
    pub fn geometry(&self) -> &LegGeometry {
        &self.geom
    }

    /// The state after the last step.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The output of the last step (the initial flight-pose output before the first step).
    pub fn output(&self) -> &Output {
        &self.output
    }

    /// Back to the state right after [`Controller::new`]: filters, time base and landing state.
    pub fn reset(&mut self) {
        let est = &self.cfg.estimator;
        self.estimator = AttitudeEstimator::new(est);
        self.fsr_filters = [LowPass::new(est.fsr_alpha, est.reference_period_s); 4];
        self.range_filter = LowPass::new(est.range_gain, est.reference_period_s);
        self.last_range_us = None;
        self.attitude.reset();
        self.state = State::default();
        self.output = self.initial_output;
        self.reset_requested = false;
    }

    /// Asks for a landing reset at the next [`Controller::step`], as when a locked gear is
    /// lifted past `lift_reset_above_mm` (App. C `resetvalues`): touch latches, adjustments,
    /// lock and attitude-law memory cleared, an [`Event::Reset`] when a landing was under way.
    /// For a flight controller that knows the gear left the ground before the range finder does.
    pub fn request_landing_reset(&mut self) {
        self.reset_requested = true;
    }

    /// Only the estimation part of a cycle: clock, range and FSR filters, attitude. The landing
    /// state (stage, touch latches, leg adjustments, attitude-law memory) does not move, and no
    /// goal changes. The daemon calls this while the legs hold, so the attitude stays current
    /// (a tip-over is still seen) and resuming does not integrate over the whole hold.
    /// Returns the estimated (roll, pitch), rad.
    pub fn observe(&mut self, m: &Measurements) -> (f64, f64) {
        let dt_us = self.advance_clock(m);
        self.estimate(m, dt_us as f64 * 1e-6)
    }

    fn estimate(&mut self, m: &Measurements, dt: f64) -> (f64, f64) {
        self.filter_range(m);
        // App. C footSensors low-pass (alpha1 0.75 per 50 ms), kept in f64: the firmware's
        // `int` storage truncated and could never climb the last count toward the input.
        for (i, f) in self.fsr_filters.iter_mut().enumerate() {
            self.state.legs[i].fsr_filtered = f.update(f64::from(m.fsr[i]), dt);
        }
        let (roll, pitch) = self.estimator.update(m.accel, m.gyro, dt);
        self.state.roll_rad = roll;
        self.state.pitch_rad = pitch;
        (roll, pitch)
    }

    /// One control cycle.
    pub fn step(&mut self, m: &Measurements) -> &Output {
        let mut events = Events::default();
        let dt_us = self.advance_clock(m);
        let dt = dt_us as f64 * 1e-6;
        self.estimate(m, dt);

        let mut vz = [0.0; 4];
        let mut cmd = AttitudeCommand::default();
        let range = self.state.range_mm_filtered;
        let band = match range {
            // No range yet: keep the flight pose the daemon starts in.
            None => Band::Flight,
            Some(r) if r > self.cfg.flight_above_mm => Band::Flight,
            Some(r) if r >= self.cfg.landing_below_mm => Band::Pose,
            Some(_) => Band::Land,
        };
        let lifted = range.is_some_and(|r| r > self.cfg.lift_reset_above_mm);
        if std::mem::take(&mut self.reset_requested) {
            self.reset_landing(&mut events);
        }

        match band {
            Band::Flight => {
                self.reset_landing(&mut events);
                self.state.stage = Stage::Flight;
            }
            Band::Pose => {
                self.state.balanced_us = 0;
                self.update_contacts(m.now, &mut events);
                if self.state.stage == Stage::Locked {
                    // Lifted off a finished landing. The firmware only reset in the 250..300
                    // band on the way up; a range jump straight past it must reset too.
                    self.reset_landing(&mut events);
                }
                // Firmware: landing pose between the thresholds; touched legs stay latched
                // (a bounce keeps the landing's state).
                self.state.stage = Stage::Approach;
            }
            Band::Land => {
                self.update_contacts(m.now, &mut events);
                if self.state.stage == Stage::Locked && lifted {
                    // App. C: `filter > 250` with `landed` -> landingPose + resetvalues.
                    self.reset_landing(&mut events);
                }
                let tot = self.state.touched_count;
                if self.state.stage == Stage::Locked {
                    // Holding: the firmware writes no goals once landed.
                } else if tot == 0 {
                    self.state.stage = Stage::Approach;
                    self.state.balanced_us = 0;
                } else if tot < self.cfg.legs {
                    self.state.stage = Stage::Landing1;
                    self.state.balanced_us = 0;
                    cmd = self.attitude_command(GainSet::Stage1, dt);
                    vz = attitude::leg_velocities(cmd);
                    self.landing_stage1(&vz, dt);
                } else {
                    // Thesis 6.3: level within the band and all feet in contact, for one
                    // second; each settled sample counts the interval that led to it.
                    let settled = self.is_settled();
                    if settled {
                        self.state.balanced_us = self.state.balanced_us.saturating_add(dt_us);
                    } else {
                        self.state.balanced_us = 0;
                    }
                    if settled && self.state.balanced_us >= self.lock_after_us {
                        self.lock(m, &mut events);
                    } else {
                        self.state.stage = Stage::Landing2;
                        cmd = self.attitude_command(GainSet::Stage2, dt);
                        vz = attitude::leg_velocities(cmd);
                        self.landing_stage2(&vz, dt);
                    }
                }
            }
        }

        self.emit(m, band, cmd, vz, dt, events);
        &self.output
    }

    /// Takes dt from the board clock: 0 on the first sample and when the clock did not
    /// advance (a repeated or reordered frame, a board reset), bounded by `max_dt_s`.
    fn advance_clock(&mut self, m: &Measurements) -> u64 {
        let dt_us = match self.state.board_time_us {
            Some(prev) if m.board_time_us > prev => (m.board_time_us - prev).min(self.max_dt_us),
            _ => 0,
        };
        self.state.board_time_us = Some(m.board_time_us);
        self.state.now = m.now;
        self.state.steps = self.state.steps.saturating_add(1);
        dt_us
    }

    /// Distance low-pass (App. C `distanceSensor`), updated only by fresh valid samples, over
    /// the interval since the previous fresh sample.
    fn filter_range(&mut self, m: &Measurements) {
        if let Some(r) = m.range_mm {
            let dt_us = match self.last_range_us {
                Some(prev) if m.board_time_us > prev => {
                    (m.board_time_us - prev).min(self.max_dt_us)
                }
                _ => 0,
            };
            self.last_range_us = Some(m.board_time_us);
            let y = self.range_filter.update(f64::from(r), dt_us as f64 * 1e-6);
            self.state.range_mm_filtered = Some(y);
        }
    }

    /// Touch and contact flags (App. C `footSensors`): `touched` latches the first time the
    /// filtered FSR exceeds the threshold; from the next sample on, `contact` follows the
    /// threshold, and losing contact clears the force PD's previous error.
    fn update_contacts(&mut self, now: Duration, events: &mut Events) {
        let threshold = self.cfg.contact_threshold;
        let legs = self.cfg.legs;
        for leg in Leg::ALL.into_iter().take(usize::from(legs)) {
            let s = &mut self.state.legs[leg.index()];
            if !s.touched {
                if s.fsr_filtered > threshold {
                    s.touched = true;
                    s.touchdown_at = Some(now);
                    events.insert(Event::Touchdown(leg));
                    self.state.touched_count += 1;
                    if self.state.first_touchdown_at.is_none() {
                        self.state.first_touchdown_at = Some(now);
                    }
                    if self.state.touched_count == legs {
                        self.state.all_down_at = Some(now);
                        events.insert(Event::AllDown);
                    }
                }
            } else if !s.contact {
                if s.fsr_filtered > threshold {
                    s.contact = true;
                }
            } else if s.fsr_filtered < threshold {
                s.contact = false;
                s.force_e_prev = 0.0;
                s.force_fsr_prev = None;
            }
        }
    }

    /// App. C `resetvalues` (plus the lock timer, the force PD memory and `e1_pitch`, which the
    /// firmware left alone), and the LED off.
    fn reset_landing(&mut self, events: &mut Events) {
        let s = &mut self.state;
        let active = s.touched_count > 0
            || s.stage == Stage::Locked
            || s.legs.iter().any(|l| l.adjust_m != 0.0);
        if active {
            events.insert(Event::Reset);
        }
        for leg in &mut s.legs {
            let fsr = leg.fsr_filtered;
            *leg = LegState {
                fsr_filtered: fsr,
                ..LegState::default()
            };
        }
        s.touched_count = 0;
        s.balanced_us = 0;
        s.locked_goals = None;
        s.first_touchdown_at = None;
        s.all_down_at = None;
        s.locked_at = None;
        if s.stage == Stage::Locked {
            s.stage = Stage::Approach;
        }
        self.attitude.reset();
    }

    /// Attitude law on the set-point errors.
    fn attitude_command(&mut self, gains: GainSet, dt: f64) -> AttitudeCommand {
        let sp = self.cfg.setpoints;
        let e_roll = sp.roll_rad - self.state.roll_rad;
        // Two legs in one plane cannot pitch the body: thesis 5.4.2 constrains the pitch to zero
        // and levels roll alone.
        let e_pitch = if self.cfg.legs == 2 {
            0.0
        } else {
            sp.pitch_rad - self.state.pitch_rad
        };
        self.attitude.update(gains, e_roll, e_pitch, dt)
    }

    /// Level (strictly inside the band around both set-points) with all four feet in contact.
    fn is_settled(&self) -> bool {
        let sp = self.cfg.setpoints;
        let band = sp.balance_band_rad;
        let legs = usize::from(self.cfg.legs);
        (self.state.roll_rad - sp.roll_rad).abs() < band
            && (legs == 2 || (self.state.pitch_rad - sp.pitch_rad).abs() < band)
            && self.state.legs.iter().take(legs).all(|l| l.contact)
    }

    /// Stage 1 (App. C `landing()`): untouched legs extend at `extend_rate_m_s`; touched legs
    /// in contact follow the force law ([`force_law`], eq. 5.1 plus an integral) plus the attitude velocity, but only upward
    /// (the thesis' latch, 5.3); touched legs out of contact hold.
    fn landing_stage1(&mut self, vz: &[f64; 4], dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let f = self.cfg.force;
        let sp = self.cfg.force_setpoint;
        // Legs not fitted (LB, RB on the two-legged gear) keep their landing pose.
        for leg in Leg::ALL.into_iter().take(usize::from(self.cfg.legs)) {
            let i = leg.index();
            let mut s = self.state.legs[i];
            let rate = if !s.touched {
                -self.cfg.extend_rate_m_s
            } else if s.contact {
                // Firmware: incr -= PD_FS(..)*Ts + vz*Ts, i.e. FSR above the set-point retracts.
                let force_pd = force_law(&f, sp, &mut s, dt);
                // The firmware let a touched leg extend whenever this sum was negative
                // (FSR between the threshold and the set-point, or the attitude term); thesis
                // 5.3 forbids it, to keep a leg from oscillating in and out of contact.
                (-force_pd + vz[i]).max(0.0)
            } else {
                0.0
            };
            s.adjust_m = self.bounded_adjust(i, s.adjust_m + rate * dt);
            self.state.legs[i] = s;
        }
    }

    /// Stage 2 (App. C `landing2()`): attitude velocity on every leg; legs out of contact also
    /// extend at `stage2_extend_rate_m_s`.
    fn landing_stage2(&mut self, vz: &[f64; 4], dt: f64) {
        if dt <= 0.0 {
            return;
        }
        for leg in Leg::ALL.into_iter().take(usize::from(self.cfg.legs)) {
            let i = leg.index();
            let s = self.state.legs[i];
            let extend = if s.contact {
                0.0
            } else {
                self.cfg.stage2_extend_rate_m_s
            };
            let next = s.adjust_m + (vz[i] - extend) * dt;
            self.state.legs[i].adjust_m = self.bounded_adjust(i, next);
        }
    }

    /// Keeps `landing y + adjust` inside [y_max, y_min]. The firmware clamped the foot target
    /// but let the adjustment itself run on (down to -0.16 m, a position limit applied to an
    /// offset, and up to +0.065 m), so a saturated leg had to unwind before it moved again.
    /// A non-finite value keeps the previous adjustment.
    fn bounded_adjust(&self, leg: usize, adjust: f64) -> f64 {
        let y0 = self.landing_pose[leg].1;
        if !adjust.is_finite() {
            return self.state.legs[leg].adjust_m;
        }
        adjust.clamp(self.geom.y_max - y0, self.geom.y_min - y0)
    }

    /// App. C `fixPosition` with [`LockMode::Present`]: goals := present positions (the previous
    /// goal for a servo not read this cycle); with [`LockMode::Goals`] the last goals stay. LED
    /// on, Moving Speed back to 150.
    fn lock(&mut self, m: &Measurements, events: &mut Events) {
        let mut goals = self.output.goals_ticks;
        if self.cfg.lock == LockMode::Present {
            for (g, p) in goals.iter_mut().zip(m.present_ticks) {
                if let Some(p) = p {
                    *g = p;
                }
            }
        }
        self.state.locked_goals = Some(goals);
        self.state.locked_at = Some(m.now);
        self.state.stage = Stage::Locked;
        events.insert(Event::Locked);
    }

    /// Sets the goals to the flight or landing pose for all legs.
    fn set_pose_goals(&mut self, band: Band) {
        for leg in Leg::ALL {
            let (x, y) = match band {
                Band::Flight => self.flight_pose[leg.index()],
                _ => self.landing_pose[leg.index()],
            };
            self.set_leg_goal(leg, x, y);
        }
    }

    /// IK of one foot target into the goal arrays; on a kinematics error (not reachable with
    /// a validated geometry) the leg keeps its previous goals, so nothing non-finite can reach
    /// the ticks.
    fn set_leg_goal(&mut self, leg: Leg, x: f64, y: f64) {
        let Ok(angles) = self.geom.ik(leg, x, y) else {
            return;
        };
        let (Ok(h), Ok(k)) = (angle_to_ticks(angles[0]), angle_to_ticks(angles[1])) else {
            return;
        };
        let (ih, ik) = (leg.servo_index(0), leg.servo_index(1));
        self.output.goals_rad[ih] = angles[0];
        self.output.goals_rad[ik] = angles[1];
        self.output.goals_ticks[ih] = h;
        self.output.goals_ticks[ik] = k;
        self.output.legs[leg.index()].foot_target = (x, y);
    }

    /// Fills the output from the state after a step.
    fn emit(
        &mut self,
        m: &Measurements,
        band: Band,
        cmd: AttitudeCommand,
        vz: [f64; 4],
        dt: f64,
        events: Events,
    ) {
        let stage = self.state.stage;
        match stage {
            Stage::Flight => self.set_pose_goals(Band::Flight),
            Stage::Locked => {
                if let Some(goals) = self.state.locked_goals {
                    self.output.goals_ticks = goals;
                    self.output.goals_rad = goals.map(ticks_to_angle);
                }
            }
            _ if band == Band::Pose => self.set_pose_goals(Band::Pose),
            _ => {
                // App. C goalFeetXY: x stays at the landing pose, y = landing y + adjustment.
                for leg in Leg::ALL {
                    let i = leg.index();
                    let (x0, y0) = self.landing_pose[i];
                    let y =
                        (y0 + self.state.legs[i].adjust_m).clamp(self.geom.y_max, self.geom.y_min);
                    self.set_leg_goal(leg, x0, y);
                }
            }
        }

        let landing_armed = band == Band::Land && stage != Stage::Locked;
        let speed = if landing_armed {
            self.cfg.speed_landing
        } else {
            self.cfg.speed_positioning
        };
        let moving_speed = (self.state.moving_speed != Some(speed)).then_some(speed);
        self.state.moving_speed = Some(speed);

        let led = if stage == Stage::Locked {
            LedMode::On
        } else if self.state.touched_count > 0 {
            LedMode::Blink
        } else {
            LedMode::Off
        };

        for leg in Leg::ALL {
            let i = leg.index();
            let s = self.state.legs[i];
            let o = &mut self.output.legs[i];
            o.touched = s.touched;
            o.contact = s.contact;
            o.fsr_filtered = s.fsr_filtered;
            o.adjust_m = s.adjust_m;
            o.vz_m_s = vz[i];
            o.measured_foot = match (
                m.present_ticks[leg.servo_index(0)],
                m.present_ticks[leg.servo_index(1)],
            ) {
                (Some(h), Some(k)) => Some(self.geom.hip_foot_from_ticks(leg, [h, k])),
                _ => None,
            };
        }
        let out = &mut self.output;
        out.hold = stage == Stage::Locked;
        out.moving_speed = moving_speed;
        out.led = led;
        out.stage = stage;
        out.events = events;
        out.attitude = cmd;
        out.roll_rad = self.state.roll_rad;
        out.pitch_rad = self.state.pitch_rad;
        out.range_mm_filtered = self.state.range_mm_filtered;
        out.dt_s = dt;
    }
}

/// The stage-1 force law of one leg in contact (eq. 5.1, with the changes below), m/s with the
/// sign of the error `e = set-point - FSR` (negative = retract). Updates the leg's derivative
/// and integral memory.
///
/// Written so that the loop rate does not change the landing (the firmware's form, kept as
/// [`ForceDerivative::Error`] with `ki = 0`, `tau_s = 0`, made slope20 PD peak at about 3 deg
/// at 20 Hz and 5.2 deg at 50-200 Hz):
/// * the proportional step over one sample is that of a first-order loop with time constant
///   `tau_s` (`kp tau (1 - exp(-dt/tau)) / dt`): `kp` itself for `dt << tau`, and never more
///   than the step that closes the error at a slow rate, where the firmware's step overshot and
///   the foot bounced in and out of contact;
/// * the derivative is the filtered FSR's, taken only between two samples in contact (the
///   firmware differentiated from `e1 = 0` at every re-touch);
/// * an integral (`ki`, bounded to `integral_max_m_s` of retraction) removes the steady force
///   error that a proportional law needs to follow a descending body (`v / kp`, 400 counts at
///   0.1 m/s); at 20 Hz the firmware's bounce and kick had hidden that error.
pub fn force_law(f: &config::ForceConfig, setpoint: f64, s: &mut LegState, dt: f64) -> f64 {
    let e = setpoint - s.fsr_filtered;
    let kp = if f.tau_s > 0.0 && dt > 0.0 {
        f.kp * f.tau_s / dt * (1.0 - (-dt / f.tau_s).exp())
    } else {
        f.kp
    };
    let de = match (f.derivative, s.force_fsr_prev) {
        _ if dt <= 0.0 => 0.0,
        (ForceDerivative::Error, _) => (e - s.force_e_prev) / dt,
        (ForceDerivative::Measurement, Some(prev)) => -(s.fsr_filtered - prev) / dt,
        (ForceDerivative::Measurement, None) => 0.0,
    };
    s.force_e_prev = e;
    s.force_fsr_prev = Some(s.fsr_filtered);
    // Only ever a retraction: a touched leg never extends (thesis 5.3), so an integral that
    // asked to would only wind up.
    s.force_integral = (s.force_integral + f.ki * e * dt).clamp(-f.integral_max_m_s, 0.0);
    kp * e + f.kd * de + s.force_integral
}

/// Domain checks of a [`ControllerConfig`].
fn validate(cfg: &ControllerConfig) -> Result<(), ControllerError> {
    fn err(field: &'static str, reason: &'static str) -> Result<(), ControllerError> {
        Err(ControllerError::InvalidConfig { field, reason })
    }
    if cfg.legs != 2 && cfg.legs != 4 {
        return err(
            "legs",
            "must be 4 (the gear) or 2 (the planar two-legged gear)",
        );
    }
    let (est, st) = (&cfg.estimator, &cfg.super_twisting);
    let non_negative: &[(&'static str, f64)] = &[
        ("flight_above_mm", cfg.flight_above_mm),
        ("landing_below_mm", cfg.landing_below_mm),
        ("lift_reset_above_mm", cfg.lift_reset_above_mm),
        ("contact_threshold", cfg.contact_threshold),
        ("force_setpoint", cfg.force_setpoint),
        ("extend_rate_m_s", cfg.extend_rate_m_s),
        ("stage2_extend_rate_m_s", cfg.stage2_extend_rate_m_s),
        ("lock_after_s", cfg.lock_after_s),
        ("force.ki", cfg.force.ki),
        ("force.integral_max_m_s", cfg.force.integral_max_m_s),
        ("force.tau_s", cfg.force.tau_s),
        ("setpoints.balance_band_rad", cfg.setpoints.balance_band_rad),
        ("smc.roll.delta", cfg.smc.roll.delta),
        ("smc.pitch.delta", cfg.smc.pitch.delta),
        ("estimator.kalman.q_angle", est.kalman.q_angle),
        ("estimator.kalman.q_bias", est.kalman.q_bias),
    ];
    for &(field, v) in non_negative {
        if !(v.is_finite() && v >= 0.0) {
            return err(field, "must be finite and >= 0");
        }
    }
    let pd = &cfg.pd;
    let finite: &[(&'static str, f64)] = &[
        ("force.kp", cfg.force.kp),
        ("force.kd", cfg.force.kd),
        ("setpoints.roll_rad", cfg.setpoints.roll_rad),
        ("setpoints.pitch_rad", cfg.setpoints.pitch_rad),
        ("pd.stage1.roll.kp", pd.stage1.roll.kp),
        ("pd.stage1.roll.kd", pd.stage1.roll.kd),
        ("pd.stage1.pitch.kp", pd.stage1.pitch.kp),
        ("pd.stage1.pitch.kd", pd.stage1.pitch.kd),
        ("pd.stage2.roll.kp", pd.stage2.roll.kp),
        ("pd.stage2.roll.kd", pd.stage2.roll.kd),
        ("pd.stage2.pitch.kp", pd.stage2.pitch.kp),
        ("pd.stage2.pitch.kd", pd.stage2.pitch.kd),
        ("smc.roll.k_d", cfg.smc.roll.k_d),
        ("smc.pitch.k_d", cfg.smc.pitch.k_d),
        ("super_twisting.roll.lambda", st.roll.lambda),
        ("super_twisting.roll.w", st.roll.w),
        ("super_twisting.pitch.lambda", st.pitch.lambda),
        ("super_twisting.pitch.w", st.pitch.w),
        ("estimator.roll_offset_rad", est.roll_offset_rad),
        ("estimator.pitch_offset_rad", est.pitch_offset_rad),
    ];
    for &(field, v) in finite {
        if !v.is_finite() {
            return err(field, "must be finite");
        }
    }
    let positive: &[(&'static str, f64)] = &[
        ("max_dt_s", cfg.max_dt_s),
        ("estimator.reference_period_s", est.reference_period_s),
        ("estimator.gyro_lsb_per_dps", est.gyro_lsb_per_dps),
        ("estimator.kalman.r_measure", est.kalman.r_measure),
        ("super_twisting.roll.exponent", st.roll.exponent),
        ("super_twisting.pitch.exponent", st.pitch.exponent),
        ("super_twisting.roll.u_max", st.roll.u_max.unwrap_or(1.0)),
        ("super_twisting.pitch.u_max", st.pitch.u_max.unwrap_or(1.0)),
    ];
    for &(field, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return err(field, "must be finite and > 0");
        }
    }
    let gains: &[(&'static str, f64)] = &[
        ("estimator.accel_alpha", est.accel_alpha),
        ("estimator.gyro_alpha", est.gyro_alpha),
        ("estimator.fsr_alpha", est.fsr_alpha),
        ("estimator.range_gain", est.range_gain),
    ];
    for &(field, v) in gains {
        if !(v > 0.0 && v <= 1.0) {
            return err(field, "must be in (0, 1]");
        }
    }
    if cfg.landing_below_mm > cfg.flight_above_mm {
        return err("landing_below_mm", "must not exceed flight_above_mm");
    }
    let m = &est.imu_to_body;
    let orthonormal = (0..3).all(|i| {
        (0..3).all(|j| {
            let dot: f64 = (0..3).map(|k| m[i][k] * m[j][k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            (dot - want).abs() < 1e-6
        })
    });
    if !orthonormal {
        return err("estimator.imu_to_body", "must be an orthonormal matrix");
    }
    Ok(())
}
