//! The landing-gear plant: a floating body with four 2-link legs on compliant ground.
//!
//! * Whole body (eq. 3.32-3.40) and legs (eq. 3.41-3.49) as one floating-base system (the module
//!   notes of `dynamics.rs` give the block structure): the composite inertia is recomputed from
//!   the links at the current pose every evaluation (eq. 3.37-3.39, Appendix B), the legs'
//!   inertia, Coriolis and gravity terms are eq. 3.45-3.47 plus the moving-hip terms the thesis
//!   drops, and the hip torques react on the body. Each joint carries the servo's reflected rotor
//!   inertia (`legs.armature`).
//! * Joint angles are servo angles (eq. 4.7 convention, docs/CONVENTIONS.md), see [`kinematics`].
//! * Contact per foot (eq. 3.57-3.62) with a stick/slip tangential spring; body-ground contact is
//!   a crash, reported in [`GroundTruth::body_contact`] / [`GroundTruth::crashed`].
//! * Terrains: [`Terrain`]; rigs (pulley, thrust eq. 3.55): [`Rig`].
//!
//! Integrator ([`Integrator`], `params.integrator`): classical RK4 at `params.dt` (1 ms) by
//! default, the joint torques held over the step, the quaternion integrated as a 4-vector and
//! re-normalised; 4th order where the forces are smooth (tested), energy drift about 0.11 %
//! through a violent undamped drop at 1 ms (tested). Contact anchors and flags are updated once
//! per step, at the new state. Leapfrog (`"leapfrog"`) is the fast option: second order (tested),
//! one evaluation per step in flight, two sub-steps while a foot touches and four while a joint
//! is at its end stop or the body box touches or may touch within the step (the stiff penalty
//! forces); its first sub-step reuses the leg kinematics and foot forces of the last commit.
//! Through the same drop it gains less energy than RK4 (0.032 % against 0.108 %, tested,
//! `tests/plant_integrators.rs`). Semi-implicit Euler (1 evaluation per step, 1st order) is the
//! cheapest and least accurate.

mod contact;
mod dynamics;
pub mod kinematics;
mod params;
pub mod planar;
mod rig;
mod terrain;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector6};
use serde::Serialize;

use contact::FootContact;
use dynamics::{Equations, LegKin, Model};
use kinematics::LEGS;

pub(crate) use params::parse_toml;
pub use params::{
    BodyContactParams, BodyParams, ConfigError, FootContactParams, Integrator, LegParams,
    PlantParams,
};
pub use planar::PlanarPlant;
pub use rig::{AttitudeHold, Pulley, Rig, Thrust};
pub use terrain::{Patch, Penetration, Terrain};

/// The plant a board drives: the 4-legged model (the default) or the 2-legged planar model of
/// Appendix A ([`PlanarPlant`], scenario `[plant] model = "planar"`). Both present the same
/// four-leg layout to the servos and sensors; the planar one fills legs 0 (left) and 1 (right).
#[derive(Debug, Clone)]
pub enum AnyPlant {
    /// The 3-D, 4-legged plant.
    Full(Box<Plant>),
    /// The planar, 2-legged plant.
    Planar(Box<PlanarPlant>),
}

impl AnyPlant {
    /// Plant parameters.
    pub fn params(&self) -> &PlantParams {
        match self {
            AnyPlant::Full(p) => p.params(),
            AnyPlant::Planar(p) => p.params(),
        }
    }

    /// Integration step (s).
    pub fn dt(&self) -> f64 {
        match self {
            AnyPlant::Full(p) => p.dt(),
            AnyPlant::Planar(p) => p.dt(),
        }
    }

    /// Legs the model has (4 or 2).
    pub fn legs(&self) -> usize {
        match self {
            AnyPlant::Full(_) => LEGS,
            AnyPlant::Planar(_) => planar::PLANAR_LEGS,
        }
    }

    /// Joint angles, four-leg layout.
    pub fn joint_angles(&self) -> [[f64; 2]; 4] {
        match self {
            AnyPlant::Full(p) => p.joint_angles(),
            AnyPlant::Planar(p) => p.joint_angles(),
        }
    }

    /// Joint rates, four-leg layout.
    pub fn joint_rates(&self) -> [[f64; 2]; 4] {
        match self {
            AnyPlant::Full(p) => p.joint_rates(),
            AnyPlant::Planar(p) => p.joint_rates(),
        }
    }

    /// One integration step under the joint torques.
    pub fn step(&mut self, joint_torque: &[[f64; 2]; 4]) {
        match self {
            AnyPlant::Full(p) => p.step(joint_torque),
            AnyPlant::Planar(p) => p.step(joint_torque),
        }
    }

    /// Normal force per foot (N), four-leg layout.
    pub fn foot_normal_forces(&self) -> [f64; 4] {
        match self {
            AnyPlant::Full(p) => p.foot_normal_forces(),
            AnyPlant::Planar(p) => p.foot_normal_forces(),
        }
    }

    /// Specific force in body axes (m/s^2).
    pub fn specific_force_body(&self) -> Vector3<f64> {
        match self {
            AnyPlant::Full(p) => p.specific_force_body(),
            AnyPlant::Planar(p) => p.specific_force_body(),
        }
    }

    /// Angular velocity in body axes (rad/s).
    pub fn angular_velocity_body(&self) -> Vector3<f64> {
        match self {
            AnyPlant::Full(p) => p.angular_velocity_body(),
            AnyPlant::Planar(p) => p.angular_velocity_body(),
        }
    }

    /// Range along body -z from a body point (m).
    pub fn range_along_body_axis(&self, sensor_offset_body: Vector3<f64>) -> Option<f64> {
        match self {
            AnyPlant::Full(p) => p.range_along_body_axis(sensor_offset_body),
            AnyPlant::Planar(p) => p.range_along_body_axis(sensor_offset_body),
        }
    }

    /// Ground truth.
    pub fn truth(&self) -> GroundTruth {
        match self {
            AnyPlant::Full(p) => p.truth(),
            AnyPlant::Planar(p) => p.truth(),
        }
    }

    /// The 4-legged plant, if this is one.
    pub fn as_full(&self) -> Option<&Plant> {
        match self {
            AnyPlant::Full(p) => Some(p),
            AnyPlant::Planar(_) => None,
        }
    }

    /// The planar plant, if this is one.
    pub fn as_planar(&self) -> Option<&PlanarPlant> {
        match self {
            AnyPlant::Full(_) => None,
            AnyPlant::Planar(p) => Some(p),
        }
    }
}

/// Contact points of the body box (body frame): a 3 x 3 grid on the bottom face and the four top
/// corners; enough to catch the box landing on any face of the terrain or a step edge.
const BODY_POINTS: usize = 13;

/// Leapfrog sub-steps per step while a stiff penalty force acts (end stop, body contact).
const STIFF_SUBSTEPS: usize = 4;
/// Leapfrog sub-steps per step while a foot touches or may touch down (the soft foot contact
/// needs them to keep the undamped energy drift of RK4).
const CONTACT_SUBSTEPS: usize = 2;

/// Errors building a plant.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// The parameters are invalid.
    #[error(transparent)]
    Params(#[from] ConfigError),
    /// The initial state is invalid.
    #[error("invalid initial state: {0}")]
    InvalidInitial(String),
    /// The terrain is invalid.
    #[error("invalid terrain: {0}")]
    InvalidTerrain(String),
    /// The rig is invalid.
    #[error("invalid rig: {0}")]
    InvalidRig(String),
}

/// Initial state of the plant.
#[derive(Debug, Clone, PartialEq)]
pub struct InitialState {
    /// Body origin (centre of the box) in the world (m).
    pub position: Vector3<f64>,
    /// Body orientation (body to world).
    pub orientation: UnitQuaternion<f64>,
    /// Velocity of the body origin in the world (m/s).
    pub velocity: Vector3<f64>,
    /// Angular velocity in the body frame (rad/s).
    pub angular_velocity: Vector3<f64>,
    /// Joint angles, servo convention, [leg][hip, knee] (rad).
    pub joint_angles: [[f64; 2]; 4],
    /// Joint rates (rad/s).
    pub joint_rates: [[f64; 2]; 4],
}

impl Default for InitialState {
    /// At rest, level, body origin 0.85 m above the world origin, legs in the landing pose.
    fn default() -> Self {
        InitialState {
            position: Vector3::new(0.0, 0.0, 0.85),
            orientation: UnitQuaternion::identity(),
            velocity: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
            joint_angles: kinematics::landing_pose(),
            joint_rates: [[0.0; 2]; 4],
        }
    }
}

/// Everything the simulator knows, for logging and test assertions (not visible to the host).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GroundTruth {
    /// Simulated time (s).
    pub time: f64,
    /// System CoM in the world (m).
    pub com_position: [f64; 3],
    /// System CoM velocity in the world (m/s).
    pub com_velocity: [f64; 3],
    /// Body origin in the world (m).
    pub body_position: [f64; 3],
    /// ZYX roll (rad).
    pub roll: f64,
    /// ZYX pitch (rad).
    pub pitch: f64,
    /// ZYX yaw (rad).
    pub yaw: f64,
    /// Angle between the body z axis and the world vertical (rad).
    pub tilt: f64,
    /// Angular velocity in the body frame (rad/s).
    pub angular_velocity_body: [f64; 3],
    /// Joint angles, servo convention (rad).
    pub joint_angles: [[f64; 2]; 4],
    /// Joint rates (rad/s).
    pub joint_rates: [[f64; 2]; 4],
    /// Feet in the world (m), eq. 3.56.
    pub feet_world: [[f64; 3]; 4],
    /// Normal ground force per foot (N).
    pub foot_normal_force: [f64; 4],
    /// Whether each foot is in contact.
    pub foot_in_contact: [bool; 4],
    /// Tangential distance of each foot from its touchdown point (m), 0 in the air.
    pub slip_distance: [f64; 4],
    /// Largest slip distance of each foot so far (m).
    pub max_slip: [f64; 4],
    /// The body box touches the terrain now (a crash).
    pub body_contact: bool,
    /// The body box has touched the terrain at some time since the start.
    pub crashed: bool,
    /// Deepest body penetration so far (m).
    pub max_body_penetration: f64,
    /// Rope tension (N), 0 without a pulley.
    pub rope_tension: f64,
    /// Thrust magnitude along body z (N), 0 without the thrust rig.
    pub thrust: f64,
    /// The equations could not be solved at some step (non-finite state); the state is frozen.
    pub diverged: bool,
}

/// Mutable rig state.
#[derive(Debug, Clone, Copy, Default)]
struct RigState {
    /// Unstretched rope length at time 0 (m).
    rope_length0: f64,
    /// World position of the rope's fixed point.
    rope_anchor: Vector3<f64>,
    /// Time of the first foot touchdown, for the thrust release.
    touchdown_time: Option<f64>,
    tension: f64,
    thrust: f64,
}

/// The integrated state.
#[derive(Debug, Clone, Copy)]
struct State {
    time: f64,
    /// Body origin, world.
    position: Vector3<f64>,
    /// Body to world.
    orientation: UnitQuaternion<f64>,
    /// Body-origin velocity in body coordinates.
    v: Vector3<f64>,
    /// Angular velocity in body coordinates.
    w: Vector3<f64>,
    q: [[f64; 2]; LEGS],
    qd: [[f64; 2]; LEGS],
}

/// Time derivative of a [`State`].
#[derive(Debug, Clone, Copy)]
struct Rates {
    /// World velocity of the body origin.
    position: Vector3<f64>,
    /// Quaternion rate 1/2 q (0, w).
    orientation: Quaternion<f64>,
    v: Vector3<f64>,
    w: Vector3<f64>,
    q: [[f64; 2]; LEGS],
    qd: [[f64; 2]; LEGS],
}

impl Rates {
    /// Weighted sum of four rates (the RK4 average).
    fn weighted(r: [&Rates; 4], c: [f64; 4]) -> Rates {
        let mut out = Rates {
            position: Vector3::zeros(),
            orientation: Quaternion::new(0.0, 0.0, 0.0, 0.0),
            v: Vector3::zeros(),
            w: Vector3::zeros(),
            q: [[0.0; 2]; LEGS],
            qd: [[0.0; 2]; LEGS],
        };
        for (ri, ci) in r.iter().zip(c) {
            out.position += ri.position * ci;
            out.orientation += ri.orientation * ci;
            out.v += ri.v * ci;
            out.w += ri.w * ci;
            for leg in 0..LEGS {
                for j in 0..2 {
                    out.q[leg][j] += ri.q[leg][j] * ci;
                    out.qd[leg][j] += ri.qd[leg][j] * ci;
                }
            }
        }
        out
    }
}

/// The last leapfrog half kick (h / 2 times the acceleration) and its step `h`: the velocity
/// at the last half step is the reported velocity minus the kick.
#[derive(Debug, Clone, Copy, Default)]
struct Kick {
    h: f64,
    v: Vector3<f64>,
    w: Vector3<f64>,
    qd: [[f64; 2]; LEGS],
}

impl Kick {
    fn of(r: &Rates, h: f64) -> Kick {
        Kick {
            h,
            v: r.v * (0.5 * h),
            w: r.w * (0.5 * h),
            qd: r.qd.map(|a| a.map(|x| x * 0.5 * h)),
        }
    }
}

/// One evaluation of the equations of motion.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    rates: Rates,
    /// Accelerometer reading at the body origin (body frame).
    specific_force: Vector3<f64>,
    /// Thrust magnitude used.
    thrust: f64,
}

impl State {
    /// Explicit update `self + h * r` (orientation re-normalised).
    fn advanced(&self, r: &Rates, h: f64) -> State {
        let mut s = *self;
        s.time += h;
        s.position += r.position * h;
        s.orientation =
            UnitQuaternion::new_normalize(self.orientation.into_inner() + r.orientation * h);
        s.v += r.v * h;
        s.w += r.w * h;
        for leg in 0..LEGS {
            for j in 0..2 {
                s.q[leg][j] += r.q[leg][j] * h;
                s.qd[leg][j] += r.qd[leg][j] * h;
            }
        }
        s
    }

    /// Semi-implicit Euler: velocities first, then positions with the new velocities.
    fn semi_implicit(&self, r: &Rates, h: f64) -> State {
        let mut s = *self;
        s.time += h;
        s.v += r.v * h;
        s.w += r.w * h;
        for leg in 0..LEGS {
            for j in 0..2 {
                s.qd[leg][j] += r.qd[leg][j] * h;
                s.q[leg][j] += s.qd[leg][j] * h;
            }
        }
        s.position += self.orientation * s.v * h;
        s.orientation = self.orientation * UnitQuaternion::from_scaled_axis(s.w * h);
        s
    }

    /// Leapfrog step `h`: the half-step velocity `u_half = u - prev.kick + (prev.h + h) / 2 a`
    /// (the last half-step velocity kicked by `a` over the mean of the two steps, so `h` may
    /// change from step to step), positions with it (the body pose through the midpoint
    /// rotation), then the velocity at the end extrapolated by half a step with `a`.
    fn leapfrog(&self, r: &Rates, prev: &Kick, h: f64) -> State {
        let mut s = *self;
        s.time += h;
        let c = 0.5 * (prev.h + h);
        let v_half = self.v - prev.v + r.v * c;
        let w_half = self.w - prev.w + r.w * c;
        for leg in 0..LEGS {
            for j in 0..2 {
                let qd_half = self.qd[leg][j] - prev.qd[leg][j] + r.qd[leg][j] * c;
                s.q[leg][j] += qd_half * h;
                s.qd[leg][j] = qd_half + 0.5 * h * r.qd[leg][j];
            }
        }
        let mid = self.orientation * UnitQuaternion::from_scaled_axis(w_half * (0.5 * h));
        s.position += mid * v_half * h;
        s.orientation = self.orientation * UnitQuaternion::from_scaled_axis(w_half * h);
        s.v = v_half + r.v * (0.5 * h);
        s.w = w_half + r.w * (0.5 * h);
        s
    }

    /// Every component is finite. `x * 0` is 0 for a finite `x` and NaN for an infinite or NaN
    /// one, so one sum of them tells (it cannot overflow); the chained iterators it replaces
    /// cost 2.7 % of a step (callgrind).
    fn is_finite(&self) -> bool {
        let zeros = |v: &[f64]| v.iter().map(|x| x * 0.0).sum::<f64>();
        let joints = |a: &[[f64; 2]; LEGS]| a.iter().map(|j| j[0] * 0.0 + j[1] * 0.0).sum::<f64>();
        let total = zeros(self.position.as_slice())
            + zeros(self.v.as_slice())
            + zeros(self.w.as_slice())
            + zeros(self.orientation.coords.as_slice())
            + joints(&self.q)
            + joints(&self.qd);
        total == 0.0
    }
}

/// What an evaluation of the committed state takes from the last commit instead of computing it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reuse {
    /// Nothing: the state is not the committed one.
    Nothing,
    /// The leg kinematics (the same numbers); the foot forces are evaluated afresh, on copies of
    /// the committed contact states.
    Kinematics,
    /// The leg kinematics and the committed foot forces (leapfrog's first sub-step).
    KinematicsAndForces,
}

/// Leg kinematics of state `s`.
fn leg_kinematics_of(model: &Model, s: &State) -> [LegKin; LEGS] {
    let mut legs = [LegKin::default(); LEGS];
    fill_leg_kinematics(model, s, &mut legs);
    legs
}

/// Leg kinematics of state `s` into `legs`: in place, since building each leg aside (as
/// `std::array::from_fn` did) copied it four times (callgrind: 16 memcpy calls an evaluation).
fn fill_leg_kinematics(model: &Model, s: &State, legs: &mut [LegKin; LEGS]) {
    for (leg, lk) in legs.iter_mut().enumerate() {
        *lk = dynamics::leg_kinematics(model, leg, s.q[leg], s.qd[leg]);
    }
}

/// The simulated landing gear.
#[derive(Debug, Clone)]
pub struct Plant {
    params: PlantParams,
    model: Model,
    terrain: Terrain,
    rig: Rig,
    rig_state: RigState,
    body_points: [Vector3<f64>; BODY_POINTS],
    /// Viscous slope cap for body friction (N s/m per point).
    body_friction_cap: f64,
    /// Radius of the sphere around the body origin that holds the box (m).
    body_radius: f64,
    s: State,
    feet: [FootContact; LEGS],
    /// Specific force at the body origin, body frame, from the last step.
    specific_force: Vector3<f64>,
    body_contact: bool,
    crashed: bool,
    max_body_penetration: f64,
    diverged: bool,
    /// A foot may touch down or lift off in the next step (its contact state differs at the
    /// position one step ahead).
    contact_change_ahead: bool,
    /// The body box, clear of the terrain now, may touch it in the next step.
    body_contact_ahead: bool,
    /// The last leapfrog half kick, `None` before the first step.
    kick: Option<Kick>,
    /// Leg kinematics at the committed state (from [`Self::commit_contacts`]).
    legs: [LegKin; LEGS],
}

impl Plant {
    /// Build a plant from parameters, a terrain, a rig and an initial state.
    pub fn new(
        params: &PlantParams,
        terrain: Terrain,
        rig: Rig,
        initial: &InitialState,
    ) -> Result<Plant, PlantError> {
        params.validate(&params.name)?;
        rig.validate().map_err(PlantError::InvalidRig)?;
        let finite = initial
            .position
            .iter()
            .chain(initial.velocity.iter())
            .chain(initial.angular_velocity.iter())
            .chain(initial.orientation.coords.iter())
            .chain(initial.joint_angles.iter().flatten())
            .chain(initial.joint_rates.iter().flatten())
            .all(|v| v.is_finite());
        if !finite {
            return Err(PlantError::InvalidInitial("non-finite value".to_string()));
        }
        let model = Model::new(params);
        let [sx, sy, sz] = params.body.size.map(|s| 0.5 * s);
        let mut body_points = [Vector3::zeros(); BODY_POINTS];
        let mut k = 0;
        for ix in [-1.0, 0.0, 1.0] {
            for iy in [-1.0, 0.0, 1.0] {
                body_points[k] = Vector3::new(ix * sx, iy * sy, -sz);
                k += 1;
            }
        }
        for (ix, iy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
            body_points[k] = Vector3::new(ix * sx, iy * sy, sz);
            k += 1;
        }
        let orientation = initial.orientation;
        let mut plant = Plant {
            params: params.clone(),
            body_friction_cap: model.m_total / (BODY_POINTS as f64 * params.dt),
            body_radius: (sx * sx + sy * sy + sz * sz).sqrt(),
            model,
            terrain,
            rig,
            rig_state: RigState::default(),
            body_points,
            s: State {
                time: 0.0,
                position: initial.position,
                orientation,
                v: orientation.inverse_transform_vector(&initial.velocity),
                w: initial.angular_velocity,
                q: initial.joint_angles,
                qd: initial.joint_rates,
            },
            feet: [FootContact::default(); LEGS],
            specific_force: orientation.inverse_transform_vector(&Vector3::new(
                0.0,
                0.0,
                params.gravity,
            )),
            body_contact: false,
            crashed: false,
            max_body_penetration: 0.0,
            diverged: false,
            kick: None,
            legs: [LegKin::default(); LEGS],
            contact_change_ahead: false,
            body_contact_ahead: false,
        };
        if let Rig::Pulley(p) = &plant.rig {
            // Fixed point straight above the attachment; rope length such that it carries the
            // weight at the start (static stretch m g / k).
            let a = plant.s.position + plant.s.orientation * p.attachment;
            if p.anchor_height <= a.z {
                return Err(PlantError::InvalidRig(format!(
                    "pulley anchor height {} m is not above the attachment point ({:.3} m)",
                    p.anchor_height, a.z
                )));
            }
            let anchor = Vector3::new(a.x, a.y, p.anchor_height);
            let stretch = plant.model.m_total * params.gravity / p.stiffness;
            plant.rig_state.rope_anchor = anchor;
            plant.rig_state.rope_length0 = ((anchor - a).norm() - stretch).max(0.0);
        }
        // Contact state and reported forces for the initial pose.
        plant.commit_contacts();
        Ok(plant)
    }

    /// The parameters in use.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// The terrain.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// The rig.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Integration step (s).
    pub fn dt(&self) -> f64 {
        self.params.dt
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.s.time
    }

    fn leg_kinematics(&self) -> [LegKin; LEGS] {
        leg_kinematics_of(&self.model, &self.s)
    }

    /// World velocity of a body-frame point of state `s` moving at `rel` relative to the body.
    fn point_velocity(s: &State, p: &Vector3<f64>, rel: &Vector3<f64>) -> Vector3<f64> {
        s.orientation * (s.v + s.w.cross(p) + rel)
    }

    /// Update the contact states (anchors, touchdown points, flags) for the current state.
    fn commit_contacts(&mut self) {
        let s = self.s;
        let mut change = false;
        for leg in 0..LEGS {
            let lk = dynamics::leg_kinematics(&self.model, leg, s.q[leg], s.qd[leg]);
            self.legs[leg] = lk;
            let p = s.position + s.orientation * lk.foot;
            let vel = Self::point_velocity(&s, &lk.foot, &lk.foot_dot);
            self.feet[leg].update(&self.params.foot_contact, &self.terrain, &p, &vel);
            let ahead = p + vel * (1.5 * self.params.dt);
            change |= self.terrain.penetration(&ahead).is_some() != self.feet[leg].in_contact;
        }
        self.contact_change_ahead = change;
        let mut any = false;
        let mut deepest: f64 = 0.0;
        // As in `evaluate`: no point of the box can touch while its bounding sphere is clear.
        let near = !self.terrain.clear_of(&s.position, self.body_radius);
        for bp in self.body_points.iter().filter(|_| near) {
            if let Some(pen) = self.terrain.penetration(&(s.position + s.orientation * bp)) {
                any = true;
                deepest = deepest.max(pen.depth);
            }
        }
        // The box may touch within the next step: its stiff penalty then needs the sub-steps
        // from the step it enters (entered with fewer, hil/tests/plant_integrators.rs' undamped
        // drop gains 0.107 % energy, not 0.032 %).
        let reach = self.body_radius * (1.0 + s.w.norm() * 1.5 * self.params.dt)
            + s.v.norm() * 1.5 * self.params.dt;
        self.body_contact_ahead = !any
            && !self.terrain.clear_of(&s.position, reach)
            && self.body_points.iter().any(|bp| {
                let vel = Self::point_velocity(&s, bp, &Vector3::zeros());
                let ahead = s.position + s.orientation * bp + vel * (1.5 * self.params.dt);
                self.terrain.penetration(&ahead).is_some()
            });
        self.body_contact = any;
        self.crashed |= any;
        self.max_body_penetration = self.max_body_penetration.max(deepest);
        // The pilot starts lowering the collective at the first ground contact, a foot or the body.
        if self.rig_state.touchdown_time.is_none()
            && (any || self.feet.iter().any(|f| f.in_contact))
        {
            self.rig_state.touchdown_time = Some(s.time);
        }
        if let Rig::Pulley(p) = self.rig {
            self.rig_state.tension = self.rope_force(&s, &p).1;
        }
    }

    /// Rope force on the body (body coordinates) at the attachment, and the tension.
    fn rope_force(&self, s: &State, p: &Pulley) -> (Vector3<f64>, f64) {
        let a = s.position + s.orientation * p.attachment;
        let vel = Self::point_velocity(s, &p.attachment, &Vector3::zeros());
        let to_anchor = self.rig_state.rope_anchor - a;
        let d = to_anchor.norm();
        // Paying out at -rate lengthens the rope.
        let length = self.rig_state.rope_length0 - p.rate * s.time;
        let stretch = d - length;
        if stretch <= 0.0 || d <= 0.0 {
            return (Vector3::zeros(), 0.0);
        }
        let e = to_anchor / d;
        let stretch_rate = -vel.dot(&e) + p.rate;
        let damping = p.damping * (stretch / 0.002).min(1.0);
        let tension = (p.stiffness * stretch + damping * stretch_rate).max(0.0);
        (
            s.orientation.inverse_transform_vector(&(e * tension)),
            tension,
        )
    }

    /// Time derivative of state `s` under `joint_torque`. Contact anchors are those of the last
    /// committed step (a stage may re-anchor its own copy). `None` if the equations are singular.
    fn evaluate(&self, s: &State, joint_torque: &[[f64; 2]; 4]) -> Option<Evaluation> {
        self.evaluate_with(s, joint_torque, Reuse::Nothing)
    }

    /// [`Self::evaluate`], taking from the last commit what `reuse` says (only for the committed
    /// state itself, `self.s`).
    fn evaluate_with(
        &self,
        s: &State,
        joint_torque: &[[f64; 2]; 4],
        reuse: Reuse,
    ) -> Option<Evaluation> {
        let rot = s.orientation.to_rotation_matrix();
        let g_b = rot.inverse_transform_vector(&Vector3::new(0.0, 0.0, -self.params.gravity));
        let mut eq = Equations::begin(&self.model, &s.v, &s.w, &g_b);
        // By reference: the committed kinematics is not copied.
        let mut computed = [LegKin::default(); LEGS];
        let legs = if reuse == Reuse::Nothing {
            fill_leg_kinematics(&self.model, s, &mut computed);
            &computed
        } else {
            &self.legs
        };
        // One leg at a time: its share of the equations, its foot contact (on a copy of the
        // contact state: anchors move only when a step is committed).
        for ((leg, torque), lk) in joint_torque.iter().enumerate().zip(legs) {
            let force = if reuse == Reuse::KinematicsAndForces {
                let c = &self.feet[leg];
                c.in_contact.then_some(c.force)
            } else {
                let mut contact = self.feet[leg];
                let p = s.position + rot * lk.foot;
                let vel = rot * (s.v + s.w.cross(&lk.foot) + lk.foot_dot);
                contact.update(&self.params.foot_contact, &self.terrain, &p, &vel);
                contact.in_contact.then_some(contact.force)
            };
            eq.add_leg(&self.model, leg, lk);
            if let Some(force) = force {
                eq.add_foot_force(leg, lk, &rot.inverse_transform_vector(&force));
            }
            for (j, &tau) in torque.iter().enumerate() {
                let tau = if tau.is_finite() { tau } else { 0.0 };
                eq.q_q[leg][j] += tau + self.params.legs.passive_torque(s.q[leg][j], s.qd[leg][j]);
            }
        }
        // The box can only touch the terrain if its bounding sphere does.
        if !self.terrain.clear_of(&s.position, self.body_radius) {
            for bp in &self.body_points {
                let p = s.position + rot * bp;
                let vel = rot * (s.v + s.w.cross(bp));
                if let Some((f, _)) = contact::body_point_force(
                    &self.params.body_contact,
                    &self.terrain,
                    &p,
                    &vel,
                    self.body_friction_cap,
                ) {
                    eq.add_body_force(bp, &rot.inverse_transform_vector(&f));
                }
            }
        }
        let mut thrust = 0.0;
        match self.rig {
            Rig::Free => {}
            Rig::Pulley(p) => {
                let (f, _) = self.rope_force(s, &p);
                eq.add_body_force(&p.attachment, &f);
            }
            Rig::Thrust(t) => {
                let (com, com_rate) = dynamics::centre_of_mass(&self.model, legs);
                let zdot = Self::point_velocity(s, &com, &com_rate).z;
                thrust = t.magnitude(
                    self.rig_state.touchdown_time,
                    s.time,
                    zdot,
                    self.model.m_total * self.params.gravity,
                );
                eq.add_com_force(&self.model, legs, &com, &(Vector3::z() * thrust));
                if let Some(hold) = &t.hold {
                    let (roll, pitch, _) = s.orientation.euler_angles();
                    let m = hold.moment(roll, pitch, &s.w, thrust);
                    eq.add_body_moment(&m);
                }
            }
        }
        let (ub, qdd) = eq.solve()?;
        let v_dot = Vector3::new(ub[0], ub[1], ub[2]);
        let w_dot = Vector3::new(ub[3], ub[4], ub[5]);
        let w_quat = Quaternion::from_parts(0.0, s.w);
        Some(Evaluation {
            rates: Rates {
                position: rot * s.v,
                orientation: s.orientation.quaternion() * w_quat * 0.5,
                v: v_dot,
                w: w_dot,
                q: s.qd,
                qd: qdd.map(|a| [a[0], a[1]]),
            },
            specific_force: v_dot + s.w.cross(&s.v) - g_b,
            thrust,
        })
    }

    /// Advance by one step `dt` with the given joint torques [leg][hip, knee] (N m), acting
    /// between each link and its parent (the hip torque reacts on the body). The torques are
    /// held constant over the step.
    pub fn step(&mut self, joint_torque: &[[f64; 2]; 4]) {
        let dt = self.params.dt;
        if self.diverged {
            self.s.time += dt;
            return;
        }
        let s0 = self.s;
        let next = match self.params.integrator {
            Integrator::Rk4 => self
                .evaluate_with(&s0, joint_torque, Reuse::Kinematics)
                .and_then(|k1| {
                    let k2 = self.evaluate(&s0.advanced(&k1.rates, 0.5 * dt), joint_torque)?;
                    let k3 = self.evaluate(&s0.advanced(&k2.rates, 0.5 * dt), joint_torque)?;
                    let k4 = self.evaluate(&s0.advanced(&k3.rates, dt), joint_torque)?;
                    let mean = Rates::weighted(
                        [&k1.rates, &k2.rates, &k3.rates, &k4.rates],
                        [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0],
                    );
                    // The accelerometer sees the step's mean acceleration.
                    let sf = (k1.specific_force
                        + (k2.specific_force + k3.specific_force) * 2.0
                        + k4.specific_force)
                        / 6.0;
                    Some((s0.advanced(&mean, dt), sf, k1.thrust))
                }),
            Integrator::SemiImplicitEuler => self
                .evaluate_with(&s0, joint_torque, Reuse::Kinematics)
                .map(|k| (s0.semi_implicit(&k.rates, dt), k.specific_force, k.thrust)),
            Integrator::Leapfrog => self.leapfrog_step(&s0, joint_torque, dt),
        };
        let Some((s1, specific_force, thrust)) = next else {
            self.diverged = true;
            self.s.time += dt;
            tracing::error!(time = self.s.time, "plant equations singular; state frozen");
            return;
        };
        if !s1.is_finite() {
            self.diverged = true;
            self.s.time += dt;
            tracing::error!(time = self.s.time, "plant state not finite; state frozen");
            return;
        }
        self.s = s1;
        self.specific_force = specific_force;
        self.rig_state.thrust = thrust;
        self.commit_contacts();
    }

    /// Number of leapfrog sub-steps for the next step from `s`: stiff penalty forces (a joint
    /// at or about to reach its end stop, the body box touching or about to) get
    /// [`STIFF_SUBSTEPS`], a foot touching or about to touch [`CONTACT_SUBSTEPS`], flight one.
    fn substeps(&self, s: &State, dt: f64) -> usize {
        let stop = self.params.legs.stop_angle;
        let at_stop =
            s.q.iter()
                .flatten()
                .zip(s.qd.iter().flatten())
                .any(|(q, qd)| q.abs() + qd.abs() * dt >= stop);
        if at_stop || self.body_contact || self.body_contact_ahead {
            STIFF_SUBSTEPS
        } else if self.contact_change_ahead || self.feet.iter().any(|f| f.in_contact) {
            CONTACT_SUBSTEPS
        } else {
            1
        }
    }

    /// One leapfrog step of `dt` in [`Self::substeps`] equal sub-steps.
    fn leapfrog_step(
        &mut self,
        s0: &State,
        joint_torque: &[[f64; 2]; 4],
        dt: f64,
    ) -> Option<(State, Vector3<f64>, f64)> {
        let n = self.substeps(s0, dt);
        let h = dt / n as f64;
        let mut s = *s0;
        let mut sf = Vector3::zeros();
        let mut thrust = 0.0;
        for i in 0..n {
            let reuse = if i == 0 {
                Reuse::KinematicsAndForces
            } else {
                Reuse::Nothing
            };
            let k = self.evaluate_with(&s, joint_torque, reuse)?;
            let prev = self.kick.unwrap_or_else(|| Kick::of(&k.rates, h));
            s = s.leapfrog(&k.rates, &prev, h);
            self.kick = Some(Kick::of(&k.rates, h));
            sf += k.specific_force / n as f64;
            if i == 0 {
                thrust = k.thrust;
            }
        }
        Some((s, sf, thrust))
    }

    /// Joint angles [leg][hip, knee] in the servo convention (rad).
    pub fn joint_angles(&self) -> [[f64; 2]; 4] {
        self.s.q
    }

    /// Joint rates [leg][hip, knee] (rad/s).
    pub fn joint_rates(&self) -> [[f64; 2]; 4] {
        self.s.qd
    }

    /// Body origin (box centre) in the world (m).
    pub fn body_position(&self) -> Vector3<f64> {
        self.s.position
    }

    /// Body orientation (body to world).
    pub fn body_orientation(&self) -> UnitQuaternion<f64> {
        self.s.orientation
    }

    /// ZYX Euler angles (roll, pitch, yaw) of the body (rad).
    pub fn roll_pitch_yaw(&self) -> (f64, f64, f64) {
        self.s.orientation.euler_angles()
    }

    /// Velocity of the body origin in the world (m/s).
    pub fn body_velocity(&self) -> Vector3<f64> {
        self.s.orientation * self.s.v
    }

    /// What an accelerometer at the body origin reads: (a - g) in the body frame (m/s^2),
    /// +9.81 along z when level and still.
    pub fn specific_force_body(&self) -> Vector3<f64> {
        self.specific_force
    }

    /// Angular velocity in the body frame (rad/s).
    pub fn angular_velocity_body(&self) -> Vector3<f64> {
        self.s.w
    }

    /// Ground reaction force on each foot in the world (N).
    pub fn foot_forces_world(&self) -> [Vector3<f64>; 4] {
        self.feet.map(|f| f.force)
    }

    /// Ground reaction force along the terrain normal at each foot (N, >= 0).
    pub fn foot_normal_forces(&self) -> [f64; 4] {
        self.feet.map(|f| f.normal_force)
    }

    /// Whether each foot is touching the terrain.
    pub fn foot_in_contact(&self) -> [bool; 4] {
        self.feet.map(|f| f.in_contact)
    }

    /// Feet positions in the world (m), eq. 3.56.
    pub fn feet_world(&self) -> [Vector3<f64>; 4] {
        std::array::from_fn(|leg| {
            let f = self.model.hips[leg]
                + kinematics::foot_from_hip(self.model.len[0], self.model.len[1], self.s.q[leg]);
            self.s.position + self.s.orientation * f
        })
    }

    /// Distance (m) from the body point `sensor_offset_body` along the body -z axis to the
    /// terrain, `None` if the ray misses it (e.g. pointing upwards).
    pub fn range_along_body_axis(&self, sensor_offset_body: Vector3<f64>) -> Option<f64> {
        let origin = self.s.position + self.s.orientation * sensor_offset_body;
        let direction = self.s.orientation * -Vector3::z();
        self.terrain.ray_cast(&origin, &direction)
    }

    /// System CoM in the world (m).
    pub fn com_position(&self) -> Vector3<f64> {
        let (com, _) = dynamics::centre_of_mass(&self.model, &self.leg_kinematics());
        self.s.position + self.s.orientation * com
    }

    /// System CoM velocity in the world (m/s).
    pub fn com_velocity(&self) -> Vector3<f64> {
        let (com, rate) = dynamics::centre_of_mass(&self.model, &self.leg_kinematics());
        Self::point_velocity(&self.s, &com, &rate)
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.model.m_total
    }

    /// Composite inertia of the whole system about its CoM in the body frame at the current
    /// joint angles (kg m^2), eq. 3.37-3.39.
    pub fn composite_inertia(&self) -> Matrix3<f64> {
        dynamics::composite_inertia(&self.model, &self.leg_kinematics())
    }

    /// Composite inertia about the CoM (body frame) for given joint angles, eq. 3.37-3.39.
    pub fn composite_inertia_at(
        params: &PlantParams,
        joint_angles: &[[f64; 2]; 4],
    ) -> Matrix3<f64> {
        let model = Model::new(params);
        let legs = std::array::from_fn(|leg| {
            dynamics::leg_kinematics(&model, leg, joint_angles[leg], [0.0; 2])
        });
        dynamics::composite_inertia(&model, &legs)
    }

    /// Kinetic energy of the whole system including the rotors' reflected inertia (J).
    pub fn kinetic_energy(&self) -> f64 {
        let legs = self.leg_kinematics();
        let eq = Equations::assemble(&self.model, &legs, &self.s.v, &self.s.w, &Vector3::zeros());
        let ub = Vector6::new(
            self.s.v.x, self.s.v.y, self.s.v.z, self.s.w.x, self.s.w.y, self.s.w.z,
        );
        eq.kinetic_energy(&ub, &self.s.qd)
    }

    /// Angular momentum of the whole system about its CoM, world frame (kg m^2/s); includes
    /// the legs' motion relative to the body and the rotors' reflected inertia.
    pub fn angular_momentum(&self) -> Vector3<f64> {
        let legs = self.leg_kinematics();
        let eq = Equations::assemble(&self.model, &legs, &self.s.v, &self.s.w, &Vector3::zeros());
        let s = &self.s;
        let ub = Vector6::new(s.v.x, s.v.y, s.v.z, s.w.x, s.w.y, s.w.z);
        // Generalised momentum of the body coordinates: linear momentum and angular momentum
        // about the body origin, both in body coordinates.
        let mut h = eq.m_bb() * ub;
        for leg in 0..LEGS {
            h += eq.coupling(leg) * nalgebra::Vector2::new(s.qd[leg][0], s.qd[leg][1]);
        }
        let linear = Vector3::new(h[0], h[1], h[2]);
        let about_origin = Vector3::new(h[3], h[4], h[5]);
        let (com, _) = dynamics::centre_of_mass(&self.model, &legs);
        s.orientation * (about_origin - com.cross(&linear))
    }

    /// Gravitational plus elastic energy (contact springs, rope, end stops) (J), zero gravity
    /// potential at world z = 0.
    pub fn potential_energy(&self) -> f64 {
        let mut e = self.model.m_total * self.params.gravity * self.com_position().z;
        // Elastic energies at the current positions (the contact states hold the anchors).
        let c = &self.params.foot_contact;
        for (foot, p) in self.feet.iter().zip(self.feet_world()) {
            if let Some(pen) = self.terrain.penetration(&p) {
                e += 0.5 * c.stiffness * pen.depth * pen.depth;
                if foot.in_contact {
                    let d = p + pen.normal * pen.depth - foot.anchor;
                    let d_t = d - pen.normal * d.dot(&pen.normal);
                    e += 0.5 * c.tangential_stiffness * d_t.norm_squared();
                }
            }
        }
        for bp in &self.body_points {
            if let Some(pen) = self
                .terrain
                .penetration(&(self.s.position + self.s.orientation * bp))
            {
                e += 0.5 * self.params.body_contact.stiffness * pen.depth * pen.depth;
            }
        }
        let l = &self.params.legs;
        for q in self.s.q.iter().flatten() {
            let over = q.abs() - l.stop_angle;
            if over > 0.0 {
                e += 0.5 * l.stop_stiffness * over * over;
            }
        }
        if let Rig::Pulley(p) = &self.rig {
            let a = self.s.position + self.s.orientation * p.attachment;
            let length = self.rig_state.rope_length0 - p.rate * self.s.time;
            let stretch = (self.rig_state.rope_anchor - a).norm() - length;
            if stretch > 0.0 {
                e += 0.5 * p.stiffness * stretch * stretch;
            }
        }
        e
    }

    /// Kinetic plus potential energy (J).
    pub fn mechanical_energy(&self) -> f64 {
        self.kinetic_energy() + self.potential_energy()
    }

    /// Ground truth snapshot.
    pub fn truth(&self) -> GroundTruth {
        let (roll, pitch, yaw) = self.roll_pitch_yaw();
        let up = self.s.orientation * Vector3::z();
        let feet = self.feet_world();
        GroundTruth {
            time: self.s.time,
            com_position: self.com_position().into(),
            com_velocity: self.com_velocity().into(),
            body_position: self.s.position.into(),
            roll,
            pitch,
            yaw,
            tilt: up.z.clamp(-1.0, 1.0).acos(),
            angular_velocity_body: self.s.w.into(),
            joint_angles: self.s.q,
            joint_rates: self.s.qd,
            feet_world: feet.map(Into::into),
            foot_normal_force: self.foot_normal_forces(),
            foot_in_contact: self.foot_in_contact(),
            slip_distance: self.feet.map(|f| f.slip),
            max_slip: self.feet.map(|f| f.max_slip),
            body_contact: self.body_contact,
            crashed: self.crashed,
            max_body_penetration: self.max_body_penetration,
            rope_tension: self.rig_state.tension,
            thrust: self.rig_state.thrust,
            diverged: self.diverged,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> State {
        State {
            time: 0.0,
            position: Vector3::new(0.1, -0.2, 0.3),
            orientation: UnitQuaternion::from_euler_angles(0.1, -0.05, 0.2),
            v: Vector3::new(1.5e308, 2.0, 0.0),
            w: Vector3::new(0.0, -3.0, 1.5e308),
            q: [[1.0, -1.0]; LEGS],
            qd: [[-1e300, 5.0]; LEGS],
        }
    }

    #[test]
    fn a_state_is_finite_unless_one_component_is_infinite_or_nan() {
        // Large finite values are finite, though a plain sum of them would overflow.
        assert!(state().is_finite());
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut s = state();
            s.qd[3][1] = bad;
            assert!(!s.is_finite(), "qd {bad}");
            let mut s = state();
            s.position.y = bad;
            assert!(!s.is_finite(), "position {bad}");
            let mut s = state();
            s.w.x = bad;
            assert!(!s.is_finite(), "w {bad}");
            let mut s = state();
            s.q[0][0] = bad;
            assert!(!s.is_finite(), "q {bad}");
        }
    }
}
