//! Controller configuration: the daemon config's `[controller]` table.
//!
//! Defaults are the prototype firmware's values (thesis App. C) and the lab gains of
//! sections 6.4.1 and 6.5, with every per-cycle quantity of the firmware (Ts = 0.05 s)
//! expressed per second so that the loop period is a free setting:
//!
//! | firmware (per 50 ms cycle)       | here (per second)                     |
//! |----------------------------------|---------------------------------------|
//! | `incr = 0.002` m                 | `extend_rate_m_s = 0.04`              |
//! | `incr2 = 0.0002` m               | `stage2_extend_rate_m_s = 0.004`      |
//! | `i = 20` balanced cycles         | `lock_after_s = 1.0`                  |
//! | `(e - e1)/Ts`, `u*Ts`            | `(e - e_prev)/dt`, `u*dt` (same gains) |
//! | filter gains 0.5 / 0.75 / 0.25   | same gains at `reference_period_s = 0.05`, converted for other periods |
//!
//! Every table has `#[serde(default)]` (omitted keys keep these defaults) and
//! `deny_unknown_fields` (a misspelt key is an error naming it).
//!
//! ```toml
//! [controller]
//! attitude = "smc"                 # "pd" | "smc" | "super-twisting"
//! [controller.setpoints]
//! pitch_rad = 0.0
//! [controller.estimator]
//! imu_to_body = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
//! roll_offset_rad = 0.0
//! ```

use serde::{Deserialize, Serialize};

/// Selects the attitude law (thesis 5.3, 5.7, 5.8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AttitudeLaw {
    /// PD (eq. 5.2) with the stage gains of section 6.4.1.
    #[default]
    Pd,
    /// Boundary-layer sliding mode (eq. 5.9).
    Smc,
    /// Super-twisting second-order sliding mode (eq. 2.35).
    SuperTwisting,
}

/// What the legs hold once the landing locks (thesis 6.3, App. C `fixPosition`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LockMode {
    /// The firmware's: goals := present positions at the lock (the previous goal for a servo
    /// not read then). A loaded servo sits short of its goal, so this lowers every goal by the
    /// servo's own compliance and the body sags after the lock.
    #[default]
    Present,
    /// Keep the last commanded goals: the servos keep the load they carried at the lock.
    Goals,
}

/// Controller settings (daemon config `[controller]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Legs the gear has: 4 (LF, RF, LB, RB, the default) or 2, the planar two-legged gear of
    /// thesis 3.2 / 5.4.2 (LF is its left leg, RF its right; LB and RB are not fitted). With 2 the
    /// controller levels roll only and holds the pitch error at zero ("the level controller acts
    /// only in the roll angle while the pitch angle is constrained to be zero", 5.4.2), and the
    /// daemon neither reads nor writes servos 4-7. Omitted from a serialised config when 4.
    #[serde(skip_serializing_if = "is_four")]
    pub legs: u8,
    /// Attitude law: `"pd"`, `"smc"` or `"super-twisting"`.
    pub attitude: AttitudeLaw,
    /// Filtered range above which the legs take the flight pose and the landing state resets
    /// (App. C `filter > 500`), mm.
    pub flight_above_mm: f64,
    /// Filtered range below which landing is armed (App. C `filter < 300`), mm; between this
    /// and `flight_above_mm` the legs take the landing pose.
    pub landing_below_mm: f64,
    /// A gear lifted above this filtered range while locked or before any touchdown returns to
    /// the initial state (App. C `filter > 250` branch), mm.
    pub lift_reset_above_mm: f64,
    /// Filtered FSR count above which a foot is touching (App. C 300).
    pub contact_threshold: f64,
    /// Force set-point of the stage-1 force controller, FSR counts (App. C `PD_FS(.., 400, ..)`).
    pub force_setpoint: f64,
    /// Extension rate of legs that have not touched yet, stage 1, m/s (App. C `incr` 0.002 m
    /// per 50 ms cycle).
    pub extend_rate_m_s: f64,
    /// Extension rate of legs not in contact during stage 2, m/s (App. C `incr2` 0.0002 m per
    /// cycle).
    pub stage2_extend_rate_m_s: f64,
    /// Time roll and pitch must stay balanced with all feet in contact before the legs lock, s
    /// (App. C `i = 20` cycles of 50 ms; thesis 6.3 "during one second").
    pub lock_after_s: f64,
    /// What the legs hold after the lock: `"present"` (the firmware's) or `"goals"`.
    pub lock: LockMode,
    /// Longest sample interval integrated in one step, s: a longer gap (lost frames, a stalled
    /// host) is integrated as this much so the legs cannot jump.
    pub max_dt_s: f64,
    /// Moving Speed register value outside landing and after lock (App. C `GOAL_SPEED1`).
    pub speed_positioning: u16,
    /// Moving Speed register value while landing below `landing_below_mm` (App. C `GOAL_SPEED2`).
    pub speed_landing: u16,
    /// Force controller gains (eq. 5.1).
    pub force: ForceConfig,
    /// Attitude set-points and the balanced band.
    pub setpoints: SetpointConfig,
    /// PD attitude gains (eq. 5.2).
    pub pd: PdConfig,
    /// Boundary-layer SMC parameters (eq. 5.9).
    pub smc: SmcConfig,
    /// Super-twisting parameters (eq. 2.35).
    pub super_twisting: SuperTwistingConfig,
    /// Estimator settings (IMU mounting, filters).
    pub estimator: EstimatorConfig,
}

/// Serde helper: the default leg count is not written out.
fn is_four(legs: &u8) -> bool {
    *legs == 4
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self::prototype()
    }
}

impl ControllerConfig {
    /// The prototype preset: App. C firmware values (IMU mounting and offsets of the
    /// prototype, pitch set-point 0.02 rad for the tail), the default.
    pub fn prototype() -> Self {
        Self {
            legs: 4,
            attitude: AttitudeLaw::Pd,
            flight_above_mm: 500.0,
            landing_below_mm: 300.0,
            lift_reset_above_mm: 250.0,
            contact_threshold: 300.0,
            force_setpoint: 400.0,
            // 0.002 m per 50 ms cycle.
            extend_rate_m_s: 0.04,
            // 0.0002 m per cycle.
            stage2_extend_rate_m_s: 0.004,
            // 20 cycles of 50 ms.
            lock_after_s: 1.0,
            // The firmware's fixPosition.
            lock: LockMode::Present,
            max_dt_s: 0.25,
            speed_positioning: 150,
            speed_landing: 300,
            force: ForceConfig::default(),
            setpoints: SetpointConfig::default(),
            pd: PdConfig::default(),
            smc: SmcConfig::default(),
            super_twisting: SuperTwistingConfig::default(),
            estimator: EstimatorConfig::prototype(),
        }
    }

    /// The simulator preset: the simulator's IMU is mounted with its axes on the body FLU axes
    /// (identity, no offsets), and the body is levelled to zero pitch as in the thesis
    /// simulations (5.5.1: "keep both angles at zero"), and the lock keeps the last goals
    /// (the thesis' simulated gear does not sag after the lock); everything else as the
    /// prototype.
    pub fn simulator() -> Self {
        Self {
            lock: LockMode::Goals,
            setpoints: SetpointConfig {
                pitch_rad: 0.0,
                ..SetpointConfig::default()
            },
            estimator: EstimatorConfig::simulator(),
            ..Self::prototype()
        }
    }
}

/// The firmware's fixed loop period `Ts` (App. C), s.
pub const FIRMWARE_PERIOD_S: f64 = 0.05;

/// Where the force law takes its derivative from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ForceDerivative {
    /// The firmware's `(e - e1)/Ts`, with `e1` cleared to 0 whenever contact is lost, so every
    /// re-touch differentiates a jump from 0 to the new error.
    Error,
    /// The derivative of the filtered FSR itself, and only between two samples in contact: no
    /// kick when a foot re-touches.
    #[default]
    Measurement,
}

/// Force law gains (eq. 5.1, App. C `kp_lf = 0.00025, kd_lf = 0.000025`; thesis 6.4.1) and
/// the three additions that make the law independent of the loop rate
/// (`controller::force_law`).
///
/// `ki`, `integral_max_m_s` and `tau_s` are this project's, chosen by sweeping slope20 and
/// steps12 (PD, seeds 1-2) at 20, 50, 100 and 200 Hz; `derivative = "error"`, `ki = 0`,
/// `tau_s = 0` is the firmware's law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForceConfig {
    /// Proportional gain, (m/s) per FSR count.
    pub kp: f64,
    /// Derivative gain, (m/s) per (FSR count / s).
    pub kd: f64,
    /// Integral gain, (m/s) per (FSR count s); 0 switches the integral off.
    pub ki: f64,
    /// Bound of the integral's retraction rate, m/s (a little below the 0.1 m/s descent of the
    /// thesis' pulley, so the integral alone never outruns the body).
    pub integral_max_m_s: f64,
    /// Time constant of the proportional step, s: the step over one sample is that of a
    /// first-order loop with this time constant; 0 = the plain `kp e dt`.
    pub tau_s: f64,
    /// Where the derivative comes from: `"measurement"` or `"error"` (the firmware's).
    pub derivative: ForceDerivative,
}

impl Default for ForceConfig {
    fn default() -> Self {
        Self {
            kp: 0.00025,
            kd: 0.000025,
            ki: 0.005,
            integral_max_m_s: 0.08,
            tau_s: 0.01,
            derivative: ForceDerivative::Measurement,
        }
    }
}

impl ForceConfig {
    /// The firmware's law exactly: derivative of the error from `e1 = 0` after each contact
    /// loss, no integral, plain proportional step.
    pub fn firmware() -> Self {
        Self {
            ki: 0.0,
            tau_s: 0.0,
            derivative: ForceDerivative::Error,
            ..Self::default()
        }
    }
}

/// Attitude set-points and the band in which the body counts as balanced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SetpointConfig {
    /// Roll set-point, rad (App. C `sp_r = 0`).
    pub roll_rad: f64,
    /// Pitch set-point, rad, positive nose down (App. C `sp_p = 0.02`: tilted slightly
    /// forward to offset the tail, thesis 6.4.2).
    pub pitch_rad: f64,
    /// Half-width of the balanced band around each set-point, rad (App. C: +-0.01, strict).
    pub balance_band_rad: f64,
}

impl Default for SetpointConfig {
    fn default() -> Self {
        Self {
            roll_rad: 0.0,
            pitch_rad: 0.02,
            balance_band_rad: 0.01,
        }
    }
}

/// PD gains of one axis: `kp` in (m/s)/rad, `kd` in (m/s)/(rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdAxisGains {
    /// Proportional gain.
    pub kp: f64,
    /// Derivative gain.
    pub kd: f64,
}

/// PD gains of both axes for one stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdStageGains {
    /// Roll axis.
    pub roll: PdAxisGains,
    /// Pitch axis.
    pub pitch: PdAxisGains,
}

/// PD attitude gains per stage (App. C `levelcontroller1/2`).
///
/// Stage-1 pitch kp is the firmware's 0.07. Section 6.4.1 prints 0.0375, which is half the
/// stage-2 value like the other three stage-1 gains; the listing of the code that ran in the
/// lab has 0.07, and that is the default (set 0.0375 to follow the text).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PdConfig {
    /// Stage 1 (first to last touchdown): roll 0.25 / 0.025, pitch 0.07 / 0.00375.
    pub stage1: PdStageGains,
    /// Stage 2 (all down): roll 0.5 / 0.05, pitch 0.075 / 0.0075.
    pub stage2: PdStageGains,
}

impl Default for PdConfig {
    fn default() -> Self {
        Self {
            stage1: PdStageGains {
                roll: PdAxisGains {
                    kp: 0.25,
                    kd: 0.025,
                },
                pitch: PdAxisGains {
                    kp: 0.07,
                    kd: 0.00375,
                },
            },
            stage2: PdStageGains {
                roll: PdAxisGains { kp: 0.5, kd: 0.05 },
                pitch: PdAxisGains {
                    kp: 0.075,
                    kd: 0.0075,
                },
            },
        }
    }
}

/// Boundary-layer SMC parameters of one axis (eq. 5.9).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmcAxisConfig {
    /// Gain `K_D`: the largest attitude velocity command, m/s.
    pub k_d: f64,
    /// Boundary layer thickness `delta` (App. C `psi`), rad.
    pub delta: f64,
}

/// Boundary-layer SMC parameters (section 6.5 lab values = App. C `Kd_r, Kd_p, psi_r, psi_p`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmcConfig {
    /// Roll: K_D = 0.1 m/s, delta = 0.2 rad.
    pub roll: SmcAxisConfig,
    /// Pitch: K_D = 0.035 m/s, delta = 0.2 rad.
    pub pitch: SmcAxisConfig,
}

impl Default for SmcConfig {
    fn default() -> Self {
        Self {
            roll: SmcAxisConfig {
                k_d: 0.1,
                delta: 0.2,
            },
            pitch: SmcAxisConfig {
                k_d: 0.035,
                delta: 0.2,
            },
        }
    }
}

/// Super-twisting parameters of one axis (eq. 2.32-2.35).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuperTwistingAxisConfig {
    /// Proportional gain `lambda` (App. C `c1`), (m/s)/rad^exponent.
    pub lambda: f64,
    /// Integral gain `W` (App. C `c2`), (m/s)/s.
    pub w: f64,
    /// Exponent rho of `|s|^rho` (App. C 0.75; eq. 2.35 uses 0.5).
    pub exponent: f64,
    /// Optional output bound `U` of eq. 2.33 (m/s): while `|u| > U` the integral decays
    /// instead of integrating. `None` = the simplified algorithm the thesis and firmware used.
    #[serde(default)]
    pub u_max: Option<f64>,
}

/// Super-twisting parameters: the lab values of section 6.5 (lambda = 0.1, W = 0.005 roll;
/// lambda = 0.025, W = 0.0003 pitch) with the firmware's exponent 0.75.
///
/// The firmware listing in App. C carries `c1r = 0.2, c2r = 0, c1p = 0.05, c2p = 0`, i.e. the
/// integral switched off; section 6.5 states the values used in the reported experiments.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuperTwistingConfig {
    /// Roll axis.
    pub roll: SuperTwistingAxisConfig,
    /// Pitch axis.
    pub pitch: SuperTwistingAxisConfig,
}

impl Default for SuperTwistingConfig {
    fn default() -> Self {
        Self {
            roll: SuperTwistingAxisConfig {
                lambda: 0.1,
                w: 0.005,
                exponent: 0.75,
                u_max: None,
            },
            pitch: SuperTwistingAxisConfig {
                lambda: 0.025,
                w: 0.0003,
                exponent: 0.75,
                u_max: None,
            },
        }
    }
}

/// Kalman filter noise parameters (TKJ Electronics Kalman library defaults, used unchanged
/// by the firmware).
///
/// The firmware fed the filter radians and rad/s (the library's comments assume degrees), so
/// these values are in rad^2 (per s for the Q terms) at the firmware's 50 ms sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KalmanConfig {
    /// Process noise of the angle (`Q_angle`), per second.
    pub q_angle: f64,
    /// Process noise of the gyro bias (`Q_bias`), per second.
    pub q_bias: f64,
    /// Accelerometer angle variance per sample at `reference_period_s` (`R_measure`).
    pub r_measure: f64,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        Self {
            q_angle: 0.001,
            q_bias: 0.003,
            r_measure: 0.03,
        }
    }
}

/// Estimator settings: IMU mounting, calibration offsets, filter gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Sample period at which the per-sample gains below were tuned (the firmware's Ts), s.
    pub reference_period_s: f64,
    /// Rows = body FLU axes expressed in IMU axes: `body = imu_to_body * imu`. Must be
    /// orthonormal; a mirrored (det = -1) map is accepted and gyro rates then get its sign.
    pub imu_to_body: [[f64; 3]; 3],
    /// Added to the accelerometer roll (FLU) before the Kalman filter, rad.
    pub roll_offset_rad: f64,
    /// Added to the accelerometer pitch (FLU) before the Kalman filter, rad.
    pub pitch_offset_rad: f64,
    /// Accelerometer pre-filter gain per sample (App. C `alpha = 0.5`).
    pub accel_alpha: f64,
    /// Gyroscope pre-filter gain per sample (App. C `alpha = 0.5`).
    pub gyro_alpha: f64,
    /// Gyro sensitivity, LSB per deg/s (eq. 4.5: 131 at +-250 deg/s).
    pub gyro_lsb_per_dps: f64,
    /// Kalman filter noise parameters.
    pub kalman: KalmanConfig,
    /// FSR low-pass gain per sample (eq. 4.6, App. C `alpha1 = 0.75`).
    pub fsr_alpha: f64,
    /// Range low-pass gain per fresh sample (eq. 4.6, App. C `gain = 0.25`).
    pub range_gain: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self::prototype()
    }
}

impl EstimatorConfig {
    /// The prototype's IMU. The firmware computed `roll2 = atan2(accX, sqrt(accZ^2 + accY^2))`
    /// plus 0.17 rad, `pitch2 = atan2(accY, accZ)`, roll rate `-gy`, pitch rate `+gx`, and its
    /// controller extends the left legs for positive roll, so its roll is the negative of the
    /// FLU roll. In FLU terms: body x = -imu y, body y = -imu x, body z = imu z, roll offset
    /// -0.17 rad. That map is mirrored (det = -1): no proper rotation reproduces the
    /// firmware's signs, so either its left/right labels or its roll sign were mirrored on the
    /// prototype; this preset reproduces its closed loop (to first order in the tilt: the
    /// firmware used the swapped atan2 forms of eq. 4.3/4.4).
    pub fn prototype() -> Self {
        Self {
            reference_period_s: FIRMWARE_PERIOD_S,
            imu_to_body: [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            roll_offset_rad: -0.17,
            pitch_offset_rad: 0.0,
            accel_alpha: 0.5,
            gyro_alpha: 0.5,
            gyro_lsb_per_dps: 131.0,
            kalman: KalmanConfig::default(),
            fsr_alpha: 0.75,
            range_gain: 0.25,
        }
    }

    /// The simulator's IMU: axes on the body FLU axes, no offsets.
    pub fn simulator() -> Self {
        Self {
            imu_to_body: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            roll_offset_rad: 0.0,
            pitch_offset_rad: 0.0,
            ..Self::prototype()
        }
    }
}
