//! The two-legged planar model of thesis section 3.2 and Appendix A (eq. A.1-A.8).
//!
//! Five links in the body's y-z plane: the main body (y, z, roll) and, per leg, an upper and a
//! lower link. Generalised coordinates, the flat state:
//! `q = [y_B, z_B, θ, q_Lh, q_Lk, q_Rh, q_Rk]` (the thesis orders them `[y_B, z_B, θ, q1..q4]`
//! with 1, 2 the right leg; this module keeps the leg order of the rest of the simulator, left
//! first).
//!
//! # How the equations are formed
//!
//! Appendix A writes the seven equations obtained from the fifteen Newton-Euler equations of the
//! links (eq. 3.3-3.31) once the joint reaction forces are eliminated, in the form
//! `M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + Jᵀ f` (A.1). Eliminating the internal reactions of a chain of
//! rigid links is the same as projecting each link's Newton-Euler equations on the link's
//! velocity Jacobian (d'Alembert / virtual work), so the code forms A.1 as
//!
//! * `M = Σ_links m_i J_iᵀ J_i + I_i J_ω,iᵀ J_ω,i` (plus the servos' reflected rotor inertia on
//!   the joint diagonal, `legs.armature`),
//! * `C q̇ = Σ m_i J_iᵀ (J̇_i q̇)` where `J̇_i q̇` are the centripetal terms of eq. 3.8-3.11, 3.18-3.21,
//!   3.28-3.31 (`-l β̇² u` for each link term); a planar link has no gyroscopic term,
//! * `G = Σ m_i J_iᵀ (0, g)`, and `Jᵀ f` from the foot forces, the body-box contact and the
//!   thrust at the CoM (eq. A.4's `F_th`).
//!
//! The printed A.2-A.8 carry typesetting slips (A.7 writes `s θ_4` for `s q_4` and `2 m_U l_CU²`
//! for `m_U l_CU²`, A.7/A.8 apply the *right* foot forces `F_xR, F_yR` to the left leg, A.3 has
//! `s α`), so they are not transcribed term by term; the test
//! `mass_matrix_matches_appendix_a_terms` checks the code's `M` against the terms of A.3-A.6 that
//! are printed unambiguously (body mass row, hip/knee diagonal, hip-knee coupling).
//!
//! # Frames and angles
//!
//! The code's frames, not the thesis' (docs/CONVENTIONS.md, "Planar model"): world y is the
//! body's left (FLU), z up; roll θ positive raises the left side. Joint angles are the servo
//! angles of the rest of the simulator (eq. 4.7, from the downward vertical, about body +x): a link
//! at absolute angle `φ = θ + q_h (+ q_k)` points along `u(φ) = (sin φ, -cos φ)` in the world y-z
//! plane. The thesis' `β = θ + q` measure from the body's y axis and its y axis points to the
//! right leg, so its roll is `-θ` and its absolute link angle `β = -(φ + π/2)` (App. B's landing
//! pose checks it: right upper link `β = 0` is servo `-π/2`, left `β = -π` is `+π/2`, lower links
//! `β = -π/2` are `φ = 0`). Hips sit at body `(±D_y, -D_z)`, left `+D_y` (eq. 3.6-3.7).
//!
//! Contact reuses the 3-D model's foot contact (eq. 3.57-3.62) and terrain with every point at
//! world x = 0: the plane of the model is the world x = 0 plane.

use nalgebra::{SMatrix, SVector, Vector2, Vector3};

use super::contact::{body_point_force, FootContact};
use super::params::PlantParams;
use super::rig::Rig;
use super::terrain::Terrain;
use super::{GroundTruth, InitialState, PlantError};

/// Generalised coordinates: y, z, roll and four joints.
pub const DOF: usize = 7;
/// Legs of the planar model: 0 left, 1 right.
pub const PLANAR_LEGS: usize = 2;

type Vec7 = SVector<f64, DOF>;
type Mat7 = SMatrix<f64, DOF, DOF>;
type Jac = SMatrix<f64, 2, DOF>;

/// Body-box contact points in body (y, z): four corners and the bottom centre.
const BODY_POINTS: usize = 5;

/// Largest viscous slope of the body-box friction, N s/m: keeps RK4 at 1 ms stable.
const BODY_FRICTION_MAX_SLOPE: f64 = 200.0;

/// A point of the chain: the body origin plus link terms `len * u(θ + offset + q_h? + q_k?)`.
#[derive(Debug, Clone, Copy)]
struct Term {
    len: f64,
    offset: f64,
    /// Which leg's joints the term's angle includes (`None`: the body's roll only).
    leg: Option<usize>,
    knee: bool,
}

/// Position, Jacobian and velocity-product acceleration `J̇ q̇` of a point.
#[derive(Debug, Clone, Copy)]
struct PointKin {
    pos: Vector2<f64>,
    jac: Jac,
    bias: Vector2<f64>,
}

fn u(phi: f64) -> Vector2<f64> {
    let (s, c) = phi.sin_cos();
    Vector2::new(s, -c)
}

fn du(phi: f64) -> Vector2<f64> {
    let (s, c) = phi.sin_cos();
    Vector2::new(c, s)
}

fn point(q: &Vec7, qd: &Vec7, terms: &[Term]) -> PointKin {
    let mut jac = Jac::zeros();
    jac[(0, 0)] = 1.0;
    jac[(1, 1)] = 1.0;
    let mut pos = Vector2::new(q[0], q[1]);
    let mut bias = Vector2::zeros();
    for t in terms {
        let mut psi = q[2] + t.offset;
        let mut psid = qd[2];
        let mut cols = [2usize, usize::MAX, usize::MAX];
        if let Some(leg) = t.leg {
            let h = 3 + 2 * leg;
            psi += q[h];
            psid += qd[h];
            cols[1] = h;
            if t.knee {
                psi += q[h + 1];
                psid += qd[h + 1];
                cols[2] = h + 1;
            }
        }
        pos += u(psi) * t.len;
        let d = du(psi) * t.len;
        for &c in cols.iter().filter(|c| **c < DOF) {
            jac[(0, c)] += d.x;
            jac[(1, c)] += d.y;
        }
        bias -= u(psi) * (t.len * psid * psid);
    }
    PointKin { pos, jac, bias }
}

/// Angular-velocity row of a link: roll plus the joints up to it.
fn omega_row(leg: usize, knee: bool) -> SVector<f64, DOF> {
    let mut r = SVector::<f64, DOF>::zeros();
    r[2] = 1.0;
    r[3 + 2 * leg] = 1.0;
    if knee {
        r[4 + 2 * leg] = 1.0;
    }
    r
}

/// Geometry and inertia of the five links.
#[derive(Debug, Clone, Copy)]
struct Model {
    m_b: f64,
    i_b: f64,
    m_rotor: f64,
    i_rotor: f64,
    rotor_height: f64,
    m_u: f64,
    m_l: f64,
    i_u: f64,
    i_l: f64,
    l_u: f64,
    l_l: f64,
    d_y: f64,
    d_z: f64,
    half_y: f64,
    half_z: f64,
    armature: f64,
    g: f64,
}

impl Model {
    fn new(p: &PlantParams) -> Model {
        let b = &p.body;
        let l = &p.legs;
        let t2 = l.link_thickness * l.link_thickness;
        Model {
            m_b: b.mass,
            // The box about its x axis (App. B Ixx_b with the box's own size).
            i_b: b.mass * (b.size[1] * b.size[1] + b.size[2] * b.size[2]) / 12.0,
            m_rotor: b.rotor_mass,
            // A disc about a diameter.
            i_rotor: b.rotor_mass * b.rotor_radius * b.rotor_radius / 4.0,
            rotor_height: b.rotor_height,
            m_u: l.upper_mass,
            m_l: l.lower_mass,
            // Square rods about an axis across them (App. B "thick").
            i_u: l.upper_mass * (l.upper_length * l.upper_length + t2) / 12.0,
            i_l: l.lower_mass * (l.lower_length * l.lower_length + t2) / 12.0,
            l_u: l.upper_length,
            l_l: l.lower_length,
            d_y: b.hip_offset[1],
            d_z: b.hip_offset[2],
            half_y: b.size[1] / 2.0,
            half_z: b.size[2] / 2.0,
            armature: l.armature,
            g: p.gravity,
        }
    }

    fn total_mass(&self) -> f64 {
        self.m_b + self.m_rotor + 2.0 * (self.m_u + self.m_l)
    }

    /// Side sign: the left hip is at body +D_y.
    fn side(leg: usize) -> f64 {
        if leg == 0 {
            1.0
        } else {
            -1.0
        }
    }

    /// Hip terms: `±D_y` along body +y (`u(θ + π/2)`), `D_z` along body -z (`u(θ)`).
    fn hip_terms(&self, leg: usize) -> [Term; 2] {
        [
            Term {
                len: Self::side(leg) * self.d_y,
                offset: std::f64::consts::FRAC_PI_2,
                leg: None,
                knee: false,
            },
            Term {
                len: self.d_z,
                offset: 0.0,
                leg: None,
                knee: false,
            },
        ]
    }

    /// Terms of a point `a` along the upper link and `b` along the lower link of `leg`.
    fn leg_terms(&self, leg: usize, a: f64, b: f64) -> [Term; 4] {
        let [h0, h1] = self.hip_terms(leg);
        [
            h0,
            h1,
            Term {
                len: a,
                offset: 0.0,
                leg: Some(leg),
                knee: false,
            },
            Term {
                len: b,
                offset: 0.0,
                leg: Some(leg),
                knee: true,
            },
        ]
    }

    fn upper_com(&self, q: &Vec7, qd: &Vec7, leg: usize) -> PointKin {
        point(q, qd, &self.leg_terms(leg, self.l_u / 2.0, 0.0))
    }

    fn lower_com(&self, q: &Vec7, qd: &Vec7, leg: usize) -> PointKin {
        point(q, qd, &self.leg_terms(leg, self.l_u, self.l_l / 2.0))
    }

    fn foot(&self, q: &Vec7, qd: &Vec7, leg: usize) -> PointKin {
        point(q, qd, &self.leg_terms(leg, self.l_u, self.l_l))
    }

    fn rotor(&self, q: &Vec7, qd: &Vec7) -> PointKin {
        point(
            q,
            qd,
            &[Term {
                len: -self.rotor_height,
                offset: 0.0,
                leg: None,
                knee: false,
            }],
        )
    }

    /// A body point at body (y, z).
    fn body_point(&self, q: &Vec7, qd: &Vec7, y: f64, z: f64) -> PointKin {
        point(
            q,
            qd,
            &[
                Term {
                    len: y,
                    offset: std::f64::consts::FRAC_PI_2,
                    leg: None,
                    knee: false,
                },
                Term {
                    len: -z,
                    offset: 0.0,
                    leg: None,
                    knee: false,
                },
            ],
        )
    }

    fn body_points(&self) -> [(f64, f64); BODY_POINTS] {
        let (y, z) = (self.half_y, self.half_z);
        [(y, -z), (-y, -z), (0.0, -z), (y, z), (-y, z)]
    }

    /// The point masses of the chain with their Jacobians: (mass, kinematics, angular row and
    /// inertia), body first.
    fn links(&self, q: &Vec7, qd: &Vec7) -> [(f64, PointKin, SVector<f64, DOF>, f64); 6] {
        let mut roll = SVector::<f64, DOF>::zeros();
        roll[2] = 1.0;
        let body = point(q, qd, &[]);
        [
            (self.m_b, body, roll, self.i_b),
            (self.m_rotor, self.rotor(q, qd), roll, self.i_rotor),
            (
                self.m_u,
                self.upper_com(q, qd, 0),
                omega_row(0, false),
                self.i_u,
            ),
            (
                self.m_l,
                self.lower_com(q, qd, 0),
                omega_row(0, true),
                self.i_l,
            ),
            (
                self.m_u,
                self.upper_com(q, qd, 1),
                omega_row(1, false),
                self.i_u,
            ),
            (
                self.m_l,
                self.lower_com(q, qd, 1),
                omega_row(1, true),
                self.i_l,
            ),
        ]
    }

    /// `M(q)` of eq. A.1 and the bias `C q̇ + G`.
    fn mass_and_bias(&self, q: &Vec7, qd: &Vec7) -> (Mat7, Vec7) {
        let mut m = Mat7::zeros();
        let mut h = Vec7::zeros();
        let gravity = Vector2::new(0.0, self.g);
        for (mass, k, w, inertia) in self.links(q, qd) {
            m += k.jac.transpose() * k.jac * mass + w * w.transpose() * inertia;
            h += k.jac.transpose() * ((k.bias + gravity) * mass);
        }
        for j in 3..DOF {
            m[(j, j)] += self.armature;
        }
        (m, h)
    }

    /// System CoM with its Jacobian and velocity-product acceleration.
    fn com(&self, q: &Vec7, qd: &Vec7) -> PointKin {
        let total = self.total_mass();
        let mut out = PointKin {
            pos: Vector2::zeros(),
            jac: Jac::zeros(),
            bias: Vector2::zeros(),
        };
        for (mass, k, _, _) in self.links(q, qd) {
            let f = mass / total;
            out.pos += k.pos * f;
            out.jac += k.jac * f;
            out.bias += k.bias * f;
        }
        out
    }
}

/// The planar plant: flat state, one RK4 step function.
#[derive(Debug, Clone)]
pub struct PlanarPlant {
    params: PlantParams,
    model: Model,
    terrain: Terrain,
    rig: Rig,
    time: f64,
    q: Vec7,
    qd: Vec7,
    /// Accelerations of the last committed evaluation (for the IMU).
    qdd: Vec7,
    feet: [FootContact; PLANAR_LEGS],
    body_contact: bool,
    crashed: bool,
    max_body_penetration: f64,
    touchdown_time: Option<f64>,
    thrust: f64,
    diverged: bool,
}

/// One evaluation of the equations of motion.
struct Eval {
    qdd: Vec7,
    thrust: f64,
    body_depth: Option<f64>,
}

impl PlanarPlant {
    /// A planar plant with `params` on `terrain` under `rig`, from the legs 0 (left) and 1
    /// (right) and the y, z, roll part of `initial` (x, pitch, yaw and legs 2, 3 are ignored).
    pub fn new(
        params: &PlantParams,
        terrain: Terrain,
        rig: Rig,
        initial: &InitialState,
    ) -> Result<PlanarPlant, PlantError> {
        params.validate("planar")?;
        rig.validate().map_err(PlantError::InvalidRig)?;
        if matches!(rig, Rig::Pulley(_)) {
            return Err(PlantError::InvalidRig(
                "the planar model has the free and thrust rigs only (thesis 5.4 uses thrust)"
                    .to_string(),
            ));
        }
        let (roll, _, _) = initial.orientation.euler_angles();
        let w = initial.angular_velocity.x;
        let ja = initial.joint_angles;
        let jr = initial.joint_rates;
        let q = Vec7::from_column_slice(&[
            initial.position.y,
            initial.position.z,
            roll,
            ja[0][0],
            ja[0][1],
            ja[1][0],
            ja[1][1],
        ]);
        let qd = Vec7::from_column_slice(&[
            initial.velocity.y,
            initial.velocity.z,
            w,
            jr[0][0],
            jr[0][1],
            jr[1][0],
            jr[1][1],
        ]);
        if q.iter().chain(qd.iter()).any(|v| !v.is_finite()) {
            return Err(PlantError::InvalidInitial(
                "planar state must be finite".to_string(),
            ));
        }
        let mut plant = PlanarPlant {
            params: params.clone(),
            model: Model::new(params),
            terrain,
            rig,
            time: 0.0,
            q,
            qd,
            qdd: Vec7::zeros(),
            feet: [FootContact::default(); PLANAR_LEGS],
            body_contact: false,
            crashed: false,
            max_body_penetration: 0.0,
            touchdown_time: None,
            thrust: 0.0,
            diverged: false,
        };
        plant.commit([[0.0; 2]; PLANAR_LEGS]);
        Ok(plant)
    }

    /// Plant parameters.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// Integration step (s).
    pub fn dt(&self) -> f64 {
        self.params.dt
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The flat state `[y, z, θ, q_Lh, q_Lk, q_Rh, q_Rk]` and its rates.
    pub fn state(&self) -> ([f64; DOF], [f64; DOF]) {
        (self.q.into(), self.qd.into())
    }

    /// Accelerations at (q, qd, time) under `torque`; the foot contacts are `feet` (a copy per
    /// RK4 stage, the committed one at the end of a step).
    fn evaluate(
        &self,
        q: &Vec7,
        qd: &Vec7,
        time: f64,
        torque: &[[f64; 2]; PLANAR_LEGS],
        feet: &mut [FootContact; PLANAR_LEGS],
    ) -> Option<Eval> {
        let md = &self.model;
        let (m, h) = md.mass_and_bias(q, qd);
        let mut f = -h;
        for leg in 0..PLANAR_LEGS {
            for (j, tau) in torque[leg].iter().enumerate() {
                let c = 3 + 2 * leg + j;
                f[c] += tau + self.params.legs.passive_torque(q[c], qd[c]);
            }
            let k = md.foot(q, qd, leg);
            let vel = k.jac * qd;
            let p3 = Vector3::new(0.0, k.pos.x, k.pos.y);
            let v3 = Vector3::new(0.0, vel.x, vel.y);
            let force = feet[leg].update(&self.params.foot_contact, &self.terrain, &p3, &v3);
            f += k.jac.transpose() * Vector2::new(force.y, force.z);
        }
        let mut body_depth: Option<f64> = None;
        for (y, z) in md.body_points() {
            let k = md.body_point(q, qd, y, z);
            let vel = k.jac * qd;
            if let Some((force, depth)) = body_point_force(
                &self.params.body_contact,
                &self.terrain,
                &Vector3::new(0.0, k.pos.x, k.pos.y),
                &Vector3::new(0.0, vel.x, vel.y),
                BODY_FRICTION_MAX_SLOPE,
            ) {
                f += k.jac.transpose() * Vector2::new(force.y, force.z);
                body_depth = Some(body_depth.unwrap_or(0.0).max(depth));
            }
        }
        let mut thrust = 0.0;
        if let Rig::Thrust(t) = self.rig {
            let com = md.com(q, qd);
            let zdot = (com.jac * qd).y;
            thrust = t.magnitude(
                self.touchdown_time,
                time,
                zdot,
                self.model.total_mass() * self.params.gravity,
            );
            // Along body z: u(θ + π) = (-sin θ, cos θ).
            let dir = u(q[2] + std::f64::consts::PI);
            f += com.jac.transpose() * (dir * thrust);
            if let Some(hold) = &t.hold {
                // The helicopter's own attitude hold (limited authority, `Rig`): a moment on
                // the body about x, i.e. on the roll coordinate.
                let w = Vector3::new(qd[2], 0.0, 0.0);
                f[2] += hold.moment(q[2], 0.0, &w, thrust).x;
            }
        }
        let qdd = m.cholesky()?.solve(&f);
        qdd.iter().all(|v| v.is_finite()).then_some(Eval {
            qdd,
            thrust,
            body_depth,
        })
    }

    /// Re-evaluates at the current state with the committed contacts: anchors, flags, IMU
    /// accelerations, the rig's touchdown time.
    fn commit(&mut self, torque: [[f64; 2]; PLANAR_LEGS]) {
        let mut feet = self.feet;
        let Some(e) = self.evaluate(&self.q, &self.qd, self.time, &torque, &mut feet) else {
            self.diverged = true;
            return;
        };
        self.feet = feet;
        self.qdd = e.qdd;
        self.thrust = e.thrust;
        self.body_contact = e.body_depth.is_some();
        self.crashed |= self.body_contact;
        self.max_body_penetration = self.max_body_penetration.max(e.body_depth.unwrap_or(0.0));
        if self.touchdown_time.is_none()
            && (self.body_contact || self.feet.iter().any(|f| f.in_contact))
        {
            self.touchdown_time = Some(self.time);
        }
    }

    /// One RK4 step of `dt` under the joint torques of legs 0 (left) and 1 (right) of
    /// `joint_torque`, held over the step (legs 2 and 3 do not exist in this model).
    pub fn step(&mut self, joint_torque: &[[f64; 2]; 4]) {
        if self.diverged {
            self.time += self.params.dt;
            return;
        }
        let torque = [joint_torque[0], joint_torque[1]];
        let dt = self.params.dt;
        let (q0, v0, t0) = (self.q, self.qd, self.time);
        let stage = |q: &Vec7, v: &Vec7, t: f64| -> Option<(Vec7, Vec7)> {
            let mut feet = self.feet;
            let e = self.evaluate(q, v, t, &torque, &mut feet)?;
            Some((*v, e.qdd))
        };
        let next = (|| {
            let (k1q, k1v) = stage(&q0, &v0, t0)?;
            let (k2q, k2v) = stage(
                &(q0 + k1q * (dt / 2.0)),
                &(v0 + k1v * (dt / 2.0)),
                t0 + dt / 2.0,
            )?;
            let (k3q, k3v) = stage(
                &(q0 + k2q * (dt / 2.0)),
                &(v0 + k2v * (dt / 2.0)),
                t0 + dt / 2.0,
            )?;
            let (k4q, k4v) = stage(&(q0 + k3q * dt), &(v0 + k3v * dt), t0 + dt)?;
            Some((
                q0 + (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0),
                v0 + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0),
            ))
        })();
        self.time += dt;
        match next {
            Some((q, v)) if q.iter().chain(v.iter()).all(|x| x.is_finite()) => {
                self.q = q;
                self.qd = v;
                self.commit(torque);
            }
            _ => self.diverged = true,
        }
    }

    /// Joint angles in the simulator's four-leg layout: legs 0 (left) and 1 (right) are the
    /// model's; legs 2 and 3 (absent) mirror them so the unused emulated servos see sane values.
    pub fn joint_angles(&self) -> [[f64; 2]; 4] {
        let l = [self.q[3], self.q[4]];
        let r = [self.q[5], self.q[6]];
        [l, r, l, r]
    }

    /// Joint rates in the four-leg layout (see [`joint_angles`](Self::joint_angles)).
    pub fn joint_rates(&self) -> [[f64; 2]; 4] {
        let l = [self.qd[3], self.qd[4]];
        let r = [self.qd[5], self.qd[6]];
        [l, r, l, r]
    }

    /// Roll (rad).
    pub fn roll(&self) -> f64 {
        self.q[2]
    }

    /// Specific force of the body origin in body FLU axes (what an accelerometer at the body
    /// origin reads): R(θ)ᵀ (a - g), x = 0.
    pub fn specific_force_body(&self) -> Vector3<f64> {
        let a = Vector2::new(self.qdd[0], self.qdd[1] + self.params.gravity);
        let (s, c) = self.q[2].sin_cos();
        Vector3::new(0.0, c * a.x + s * a.y, -s * a.x + c * a.y)
    }

    /// Angular velocity in body axes: roll rate about x.
    pub fn angular_velocity_body(&self) -> Vector3<f64> {
        Vector3::new(self.qd[2], 0.0, 0.0)
    }

    /// Normal ground force per foot in the four-leg layout (legs 2, 3: 0).
    pub fn foot_normal_forces(&self) -> [f64; 4] {
        [
            self.feet[0].normal_force,
            self.feet[1].normal_force,
            0.0,
            0.0,
        ]
    }

    /// Ground reaction per foot (world y, z), N.
    pub fn foot_forces(&self) -> [[f64; 2]; PLANAR_LEGS] {
        self.feet.map(|f| [f.force.y, f.force.z])
    }

    /// Feet in the world (y, z).
    pub fn feet(&self) -> [[f64; 2]; PLANAR_LEGS] {
        let f = |leg| {
            let p = self.model.foot(&self.q, &self.qd, leg).pos;
            [p.x, p.y]
        };
        [f(0), f(1)]
    }

    /// Range from a body point along body -z to the terrain (m).
    pub fn range_along_body_axis(&self, sensor_offset_body: Vector3<f64>) -> Option<f64> {
        let k = self.model.body_point(
            &self.q,
            &self.qd,
            sensor_offset_body.y,
            sensor_offset_body.z,
        );
        let down = u(self.q[2]);
        self.terrain.ray_cast(
            &Vector3::new(0.0, k.pos.x, k.pos.y),
            &Vector3::new(0.0, down.x, down.y),
        )
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.model.total_mass()
    }

    /// System CoM (world y, z).
    pub fn com_position(&self) -> [f64; 2] {
        let c = self.model.com(&self.q, &self.qd).pos;
        [c.x, c.y]
    }

    /// System CoM velocity (world y, z).
    pub fn com_velocity(&self) -> [f64; 2] {
        let k = self.model.com(&self.q, &self.qd);
        let v = k.jac * self.qd;
        [v.x, v.y]
    }

    /// Kinetic energy ½ q̇ᵀ M q̇ (J), the reflected rotor inertia included.
    pub fn kinetic_energy(&self) -> f64 {
        let (m, _) = self.model.mass_and_bias(&self.q, &self.qd);
        0.5 * (self.qd.transpose() * m * self.qd)[(0, 0)]
    }

    /// Gravitational potential energy (zero at world z = 0) plus the end stops' springs (J).
    pub fn potential_energy(&self) -> f64 {
        let g = self.params.gravity;
        let mut e: f64 = self
            .model
            .links(&self.q, &self.qd)
            .iter()
            .map(|(m, k, _, _)| m * g * k.pos.y)
            .sum();
        let l = &self.params.legs;
        for j in 3..DOF {
            let over = self.q[j].abs() - l.stop_angle;
            if over > 0.0 {
                e += 0.5 * l.stop_stiffness * over * over;
            }
        }
        e
    }

    /// Mechanical energy (J).
    pub fn mechanical_energy(&self) -> f64 {
        self.kinetic_energy() + self.potential_energy()
    }

    /// The inertia matrix M(q) of eq. A.1 at the current state (row-major).
    pub fn mass_matrix(&self) -> [[f64; DOF]; DOF] {
        let (m, _) = self.model.mass_and_bias(&self.q, &self.qd);
        let mut out = [[0.0; DOF]; DOF];
        for (i, row) in out.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)];
            }
        }
        out
    }

    /// Ground truth in the simulator's four-leg layout: legs 0 (left) and 1 (right) carry the
    /// model; legs 2 and 3 are zero and out of contact. Pitch and yaw are zero by construction.
    pub fn truth(&self) -> GroundTruth {
        let com = self.com_position();
        let comv = self.com_velocity();
        let feet = self.feet();
        let ja = self.joint_angles();
        let jr = self.joint_rates();
        let roll = self.q[2];
        let foot = |leg: usize| [0.0, feet[leg][0], feet[leg][1]];
        GroundTruth {
            time: self.time,
            com_position: [0.0, com[0], com[1]],
            com_velocity: [0.0, comv[0], comv[1]],
            body_position: [0.0, self.q[0], self.q[1]],
            roll,
            pitch: 0.0,
            yaw: 0.0,
            tilt: roll.abs(),
            angular_velocity_body: [self.qd[2], 0.0, 0.0],
            joint_angles: [ja[0], ja[1], [0.0; 2], [0.0; 2]],
            joint_rates: [jr[0], jr[1], [0.0; 2], [0.0; 2]],
            feet_world: [foot(0), foot(1), [0.0; 3], [0.0; 3]],
            foot_normal_force: self.foot_normal_forces(),
            foot_in_contact: [
                self.feet[0].in_contact,
                self.feet[1].in_contact,
                false,
                false,
            ],
            slip_distance: [self.feet[0].slip, self.feet[1].slip, 0.0, 0.0],
            max_slip: [self.feet[0].max_slip, self.feet[1].max_slip, 0.0, 0.0],
            body_contact: self.body_contact,
            crashed: self.crashed,
            max_body_penetration: self.max_body_penetration,
            rope_tension: 0.0,
            thrust: self.thrust,
            diverged: self.diverged,
        }
    }
}
