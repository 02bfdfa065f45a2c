//! Leg kinematics in the firmware's 2-D leg plane (thesis 3.4, App. C `goalAngles`), and the
//! servo angle <-> ticks conversion of eq. 4.7.
//!
//! Per-leg coordinates (docs/CONVENTIONS.md): `y` is vertical (negative = below the hip), `x` is
//! lateral with +x pointing to the body's right, so left feet have `x < 0`. Joint angles are
//! the servo angles (0 rad = servo centred), measured from the downward vertical.

use landing_gear_protocol::ax18::units;
use serde::{Deserialize, Serialize};

/// One of the four legs, in the project's leg order (index 0..4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Leg {
    /// Left front (index 0, servo IDs 1 hip, 2 knee).
    LF,
    /// Right front (index 1, servo IDs 3, 4).
    RF,
    /// Left back (index 2, servo IDs 5, 6).
    LB,
    /// Right back (index 3, servo IDs 7, 8).
    RB,
}

/// Which side of the body a leg is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// Body +y side (feet at per-leg x < 0).
    Left,
    /// Body -y side (feet at per-leg x > 0).
    Right,
}

/// Which end of the body a leg is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum End {
    /// Body +x end.
    Front,
    /// Body -x end.
    Back,
}

impl Leg {
    /// All legs in leg order LF, RF, LB, RB.
    pub const ALL: [Leg; 4] = [Leg::LF, Leg::RF, Leg::LB, Leg::RB];

    /// Index in leg order (LF 0, RF 1, LB 2, RB 3).
    pub const fn index(self) -> usize {
        match self {
            Leg::LF => 0,
            Leg::RF => 1,
            Leg::LB => 2,
            Leg::RB => 3,
        }
    }

    /// The leg at `index` in leg order, if `index < 4`.
    pub const fn from_index(index: usize) -> Option<Leg> {
        match index {
            0 => Some(Leg::LF),
            1 => Some(Leg::RF),
            2 => Some(Leg::LB),
            3 => Some(Leg::RB),
            _ => None,
        }
    }

    /// Body side of the leg.
    pub const fn side(self) -> Side {
        match self {
            Leg::LF | Leg::LB => Side::Left,
            Leg::RF | Leg::RB => Side::Right,
        }
    }

    /// Body end of the leg.
    pub const fn end(self) -> End {
        match self {
            Leg::LF | Leg::RF => End::Front,
            Leg::LB | Leg::RB => End::Back,
        }
    }

    /// Index into an 8-servo array (`servo id - 1`) of this leg's hip (`joint` 0) or knee (1).
    pub const fn servo_index(self, joint: usize) -> usize {
        2 * self.index() + joint
    }
}

/// Errors of the kinematics layer.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// An input coordinate or angle was NaN or infinite.
    #[error("non-finite kinematic input")]
    NonFinite,
    /// The foot target is at or above the hip (`y >= 0`), outside the firmware IK's branch.
    #[error("foot target y = {y} m is not below the hip")]
    NotBelowHip {
        /// The offending vertical coordinate (m).
        y: f64,
    },
    /// The foot target is farther than `l1 + l2` or closer than `|l1 - l2|` to the hip.
    #[error("foot target at {r} m from the hip is outside the reachable annulus [{min}, {max}] m")]
    OutOfReach {
        /// Hip-foot distance of the target (m).
        r: f64,
        /// Smallest reachable distance (m).
        min: f64,
        /// Largest reachable distance (m).
        max: f64,
    },
    /// A geometry parameter is invalid (message names it).
    #[error("invalid leg geometry: {0}")]
    InvalidGeometry(&'static str),
}

/// Leg link lengths and the firmware's kinematic limits (App. C).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LegGeometry {
    /// Upper link (hip-knee) length, m. Prototype 0.093 (App. C), thesis simulation 0.0935.
    pub l1: f64,
    /// Lower link (knee-foot) length, m. Prototype 0.096 (App. C), thesis simulation 0.1045.
    pub l2: f64,
    /// Lowest foot position (full extension), m: App. C `Y_max = -0.16`.
    pub y_max: f64,
    /// Highest foot position (full retraction), m: App. C `Y_min = -0.035`.
    pub y_min: f64,
    /// Lateral foot offset magnitude in the flight pose, m: App. C `flightPose()` x = -+0.067.
    pub flight_x: f64,
}

impl Default for LegGeometry {
    fn default() -> Self {
        Self::prototype()
    }
}

/// Relative slack on the reach test so a target exactly at full stretch is not rejected for
/// rounding.
const REACH_EPS: f64 = 1e-9;

impl LegGeometry {
    /// The prototype's geometry (App. C: L1 = 0.093, L2 = 0.096).
    pub const fn prototype() -> Self {
        Self {
            l1: 0.093,
            l2: 0.096,
            y_max: -0.16,
            y_min: -0.035,
            flight_x: 0.067,
        }
    }

    /// The thesis simulation's geometry (Table 5-1: 0.0935 / 0.1045), same limits and poses.
    pub const fn thesis_simulation() -> Self {
        Self {
            l1: 0.0935,
            l2: 0.1045,
            ..Self::prototype()
        }
    }

    /// Checks that the lengths are positive, the limits ordered and below the hip, and that
    /// every foot target the controller can produce (landing x over the whole y range, and
    /// the flight pose) is reachable.
    pub fn validate(&self) -> Result<(), KinematicsError> {
        let all = [self.l1, self.l2, self.y_max, self.y_min, self.flight_x];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(KinematicsError::NonFinite);
        }
        if self.l1 <= 0.0 || self.l2 <= 0.0 {
            return Err(KinematicsError::InvalidGeometry("l1 and l2 must be > 0"));
        }
        if !(self.y_max < self.y_min && self.y_min < 0.0) {
            return Err(KinematicsError::InvalidGeometry(
                "limits must satisfy y_max < y_min < 0",
            ));
        }
        if self.flight_x < 0.0 {
            return Err(KinematicsError::InvalidGeometry("flight_x must be >= 0"));
        }
        for leg in Leg::ALL {
            let (x0, _) = self.landing_pose(leg);
            self.ik(leg, x0, self.y_max)?;
            self.ik(leg, x0, self.y_min)?;
            let (xf, yf) = self.flight_pose(leg);
            self.ik(leg, xf, yf)?;
        }
        Ok(())
    }

    /// Landing pose foot position: upper link horizontal, lower link vertical (thesis 4.4,
    /// Figure 4-14), i.e. (x, y) = (-+l1, -l2).
    ///
    /// The firmware computed it from `th_h0 = -3.14/2 + 1.571`, `th_k0 = -1.571`, i.e. pi/2
    /// with 0.8 mrad of rounding; the exact pose is used here.
    pub fn landing_pose(&self, leg: Leg) -> (f64, f64) {
        match leg.side() {
            Side::Left => (-self.l1, -self.l2),
            Side::Right => (self.l1, -self.l2),
        }
    }

    /// Flight pose foot position (App. C `flightPose()`): x = -+flight_x, y = y_min.
    pub fn flight_pose(&self, leg: Leg) -> (f64, f64) {
        match leg.side() {
            Side::Left => (-self.flight_x, self.y_min),
            Side::Right => (self.flight_x, self.y_min),
        }
    }

    /// Inverse kinematics (App. C `goalAngles`, the prototype's elbow configuration of
    /// eq. 3.51-3.54): servo angles `[hip, knee]` in rad for the foot at (x, y).
    ///
    /// Left legs: `th_h = acos((l1^2 - l2^2 + r^2)/(2 l1 r)) + atan(x/y)`,
    /// `th_k = acos((l1^2 + l2^2 - r^2)/(2 l1 l2)) - pi`; right legs mirror both signs.
    /// The acos arguments are clamped to [-1, 1] so rounding at full stretch cannot yield NaN;
    /// targets genuinely out of reach are an error, not silently projected.
    pub fn ik(&self, leg: Leg, x: f64, y: f64) -> Result<[f64; 2], KinematicsError> {
        if !x.is_finite() || !y.is_finite() {
            return Err(KinematicsError::NonFinite);
        }
        if y >= 0.0 {
            return Err(KinematicsError::NotBelowHip { y });
        }
        let (l1, l2) = (self.l1, self.l2);
        let r2 = x * x + y * y;
        let r = r2.sqrt();
        let (min, max) = ((l1 - l2).abs(), l1 + l2);
        if r > max * (1.0 + REACH_EPS) || r < min * (1.0 - REACH_EPS) {
            return Err(KinematicsError::OutOfReach { r, min, max });
        }
        let hip_in_triangle = ((l1 * l1 - l2 * l2 + r2) / (2.0 * l1 * r))
            .clamp(-1.0, 1.0)
            .acos();
        let knee_interior = ((l1 * l1 + l2 * l2 - r2) / (2.0 * l1 * l2))
            .clamp(-1.0, 1.0)
            .acos();
        // y < 0 here, so atan(x/y) is the foot direction measured from the downward vertical.
        let foot_dir = (x / y).atan();
        let pi = std::f64::consts::PI;
        Ok(match leg.side() {
            Side::Left => [hip_in_triangle + foot_dir, knee_interior - pi],
            Side::Right => [-hip_in_triangle + foot_dir, pi - knee_interior],
        })
    }

    /// Forward kinematics consistent with [`ik`](Self::ik) (angles from the downward vertical):
    /// `x = -(l1 sin th_h + l2 sin(th_h + th_k))`, `y = -(l1 cos th_h + l2 cos(th_h + th_k))`.
    pub fn fk(&self, _leg: Leg, angles: [f64; 2]) -> (f64, f64) {
        let [th_h, th_k] = angles;
        let x = -(self.l1 * th_h.sin() + self.l2 * (th_h + th_k).sin());
        let y = -(self.l1 * th_h.cos() + self.l2 * (th_h + th_k).cos());
        (x, y)
    }

    /// IK followed by [`angle_to_ticks`] for both joints: goal ticks `[hip, knee]`.
    pub fn ik_ticks(&self, leg: Leg, x: f64, y: f64) -> Result<[u16; 2], KinematicsError> {
        let [h, k] = self.ik(leg, x, y)?;
        Ok([angle_to_ticks(h)?, angle_to_ticks(k)?])
    }

    /// Hip-foot position (x, y) in m from present positions `[hip, knee]` in ticks
    /// (FK of eq. 4.7 angles); `y` is the hip-foot height plotted in thesis Figure 6-7.
    pub fn hip_foot_from_ticks(&self, leg: Leg, ticks: [u16; 2]) -> (f64, f64) {
        self.fk(leg, [ticks_to_angle(ticks[0]), ticks_to_angle(ticks[1])])
    }
}

/// Servo ticks -> servo angle in rad (eq. 4.7): `(ticks - 512) * 150/512 * pi/180`.
pub fn ticks_to_angle(ticks: u16) -> f64 {
    units::ticks_to_rad(ticks)
}

/// Servo angle in rad -> goal ticks (inverse of eq. 4.7, the protocol crate's
/// `ax18::units::rad_to_ticks`): rounded to the nearest tick, saturated to 0..=1023.
///
/// A non-finite angle is an error here rather than the centre tick, so the caller can keep
/// its previous goal. The firmware's `angl2enc` truncated toward zero (`(int) enc`), which puts
/// -pi/2 at 204 instead of 205.
pub fn angle_to_ticks(angle: f64) -> Result<u16, KinematicsError> {
    if !angle.is_finite() {
        return Err(KinematicsError::NonFinite);
    }
    Ok(units::rad_to_ticks(angle))
}
