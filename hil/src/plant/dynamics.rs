//! Floating-base dynamics of the body and the four 2-link legs.
//!
//! Generalised speeds: u = [v, w, qdot] with v, w the body-origin velocity and the angular velocity
//! in body coordinates and qdot the eight joint rates. The equations are those of eq. 3.1,
//!
//! ```text
//! [ M_bb  B ] [ udot_b ]   [ Q_b ]
//! [ B^T   D ] [ qddot  ] = [ Q_q ]
//! ```
//!
//! assembled from the partial velocities of each link (Kane's method), where
//! * M_bb is the composite rigid-body inertia of the whole system at the current pose: total mass,
//!   first moment and the composite rotational inertia of eq. 3.37-3.39 (Appendix B) about the
//!   body origin. With the joints locked the top rows are exactly the centroidal equations
//!   3.32-3.33;
//! * D is block diagonal: per leg the inertia matrix of eq. 3.45 plus the reflected rotor inertia;
//! * Q_q holds, per leg, the joint torques, -C(q, qdot) qdot (eq. 3.46), -G(q) (eq. 3.47 with
//!   gravity in the body frame) and J^T f (eq. 3.49), plus the terms from the body's own motion
//!   that the thesis drops by treating the hip as fixed;
//! * B couples the two: a hip torque pushes the leg one way and the body the other.
//!
//! Keeping B and the moving-hip terms makes the model conserve energy (tested) where the
//! decoupled thesis model would not. The block structure is solved through the 6x6 Schur
//! complement of the four 2x2 leg blocks: no allocation, no 14x14 factorisation.

use nalgebra::{Cholesky, Matrix2, Matrix3, SMatrix, Vector2, Vector3, Vector6};

use super::kinematics::{self, LEGS};
use super::params::PlantParams;

/// 6 x 2 coupling block of one leg.
pub(crate) type Matrix6x2 = SMatrix<f64, 6, 2>;

/// Skew-symmetric cross-product matrix: `skew(a) * b == a.cross(&b)`.
#[inline]
fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Inertia of a point mass `m` at `c` about the origin: m (|c|^2 1 - c c^T).
#[inline]
fn parallel_axis(m: f64, c: &Vector3<f64>) -> Matrix3<f64> {
    (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * m
}

/// Inertia of a uniform box of mass `m` and sides `s` about its centre.
pub(crate) fn box_inertia(m: f64, s: &[f64; 3]) -> Matrix3<f64> {
    let (x2, y2, z2) = (s[0] * s[0], s[1] * s[1], s[2] * s[2]);
    Matrix3::from_diagonal(&Vector3::new(y2 + z2, x2 + z2, x2 + y2)) * (m / 12.0)
}

/// Quantities derived once from the parameters.
#[derive(Debug, Clone)]
pub(crate) struct Model {
    /// Total mass (kg).
    pub m_total: f64,
    /// Mass of the body (box + rotor) (kg).
    pub m_body: f64,
    /// Body CoM in the body frame.
    pub c_body: Vector3<f64>,
    /// Body inertia about its own CoM, body frame.
    pub i_body: Matrix3<f64>,
    /// Hip positions, body frame.
    pub hips: [Vector3<f64>; LEGS],
    /// Link lengths L1, L2.
    pub len: [f64; 2],
    /// Link masses.
    pub mass: [f64; 2],
    /// Link inertia about axes through the link CoM across the rod (the joint axis is one).
    pub i_perp: [f64; 2],
    /// Link inertia about the rod's own axis.
    pub i_axial: [f64; 2],
    /// Reflected rotor inertia per joint.
    pub armature: f64,
}

impl Model {
    pub fn new(p: &PlantParams) -> Model {
        let b = &p.body;
        let rotor_c = Vector3::new(0.0, 0.0, b.rotor_height);
        let m_body = b.mass + b.rotor_mass;
        let c_body = rotor_c * (b.rotor_mass / m_body);
        // App. B: the blades as a rod set about body z, Izz = m r^2 / 3, Ixx = Iyy = Izz / 2.
        let izz_rotor = b.rotor_mass * b.rotor_radius * b.rotor_radius / 3.0;
        let i_rotor =
            Matrix3::from_diagonal(&Vector3::new(0.5 * izz_rotor, 0.5 * izz_rotor, izz_rotor));
        let i_body = box_inertia(b.mass, &b.size)
            + parallel_axis(b.mass, &(-c_body))
            + i_rotor
            + parallel_axis(b.rotor_mass, &(rotor_c - c_body));
        let l = &p.legs;
        let len = [l.upper_length, l.lower_length];
        let mass = [l.upper_mass, l.lower_mass];
        let t2 = l.link_thickness * l.link_thickness;
        // App. B rods: across the rod m (t^2 + l^2) / 12, along it m (t^2 + t^2) / 12.
        let i_perp = [
            mass[0] * (t2 + len[0] * len[0]) / 12.0,
            mass[1] * (t2 + len[1] * len[1]) / 12.0,
        ];
        let i_axial = [mass[0] * 2.0 * t2 / 12.0, mass[1] * 2.0 * t2 / 12.0];
        let hips = std::array::from_fn(|leg| kinematics::hip_position(&b.hip_offset, leg));
        Model {
            m_total: p.total_mass(),
            m_body,
            c_body,
            i_body,
            hips,
            len,
            mass,
            i_perp,
            i_axial,
            armature: l.armature,
        }
    }

    /// Link inertia about its CoM in the body frame for a link along u = (0, s, -c): eq. 3.37, the
    /// principal inertia rotated about the joint (x) axis by the link angle. Written out, since
    /// i_perp (1 - u u^T) + i_axial u u^T as a general product spends flops on the zeros of u.
    fn link_inertia(&self, link: usize, s: f64, c: f64) -> Matrix3<f64> {
        let (ip, d) = (self.i_perp[link], self.i_perp[link] - self.i_axial[link]);
        let yz = d * s * c;
        Matrix3::new(
            ip,
            0.0,
            0.0,
            0.0,
            ip - d * s * s,
            yz,
            0.0,
            yz,
            ip - d * c * c,
        )
    }
}

/// Kinematics of one link in the body frame.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LinkKin {
    /// CoM position.
    pub c: Vector3<f64>,
    /// CoM velocity relative to the body.
    pub c_dot: Vector3<f64>,
    /// CoM acceleration relative to the body at zero joint acceleration.
    pub c_ddot_bias: Vector3<f64>,
    /// d c / d q (hip, knee).
    pub jv: [Vector3<f64>; 2],
    /// Absolute link rate about x (phi dot).
    pub rate: f64,
    /// Inertia about the CoM, body frame.
    pub inertia: Matrix3<f64>,
}

/// Kinematics of one leg in the body frame.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LegKin {
    /// Upper and lower link.
    pub links: [LinkKin; 2],
    /// Foot position.
    pub foot: Vector3<f64>,
    /// Foot velocity relative to the body.
    pub foot_dot: Vector3<f64>,
    /// Foot Jacobian columns (eq. 3.49).
    pub jfoot: [Vector3<f64>; 2],
}

/// Forward kinematics (positions, velocities, Jacobians) of leg `leg`.
#[inline]
pub(crate) fn leg_kinematics(m: &Model, leg: usize, q: [f64; 2], qd: [f64; 2]) -> LegKin {
    let hip = m.hips[leg];
    let (l1, l2) = (m.len[0], m.len[1]);
    let (phi0, phi1) = (q[0], q[0] + q[1]);
    let (w0, w1) = (qd[0], qd[0] + qd[1]);
    // One sin/cos pair per link: the direction u = (0, s, -c) and its derivative (0, c, s).
    let (s0, c0) = phi0.sin_cos();
    let (s1, c1) = phi1.sin_cos();
    let (u0, u1) = (Vector3::new(0.0, s0, -c0), Vector3::new(0.0, s1, -c1));
    let (d0, d1) = (Vector3::new(0.0, c0, s0), Vector3::new(0.0, c1, s1));
    let zero = Vector3::zeros();
    let jv_up = [d0 * (0.5 * l1), zero];
    let jv_lo = [d0 * l1 + d1 * (0.5 * l2), d1 * (0.5 * l2)];
    let jfoot = [d0 * l1 + d1 * l2, d1 * l2];
    let upper = LinkKin {
        c: hip + u0 * (0.5 * l1),
        c_dot: jv_up[0] * qd[0],
        c_ddot_bias: u0 * (-0.5 * l1 * w0 * w0),
        jv: jv_up,
        rate: w0,
        inertia: m.link_inertia(0, s0, c0),
    };
    let lower = LinkKin {
        c: hip + u0 * l1 + u1 * (0.5 * l2),
        c_dot: jv_lo[0] * qd[0] + jv_lo[1] * qd[1],
        c_ddot_bias: u0 * (-l1 * w0 * w0) + u1 * (-0.5 * l2 * w1 * w1),
        jv: jv_lo,
        rate: w1,
        inertia: m.link_inertia(1, s1, c1),
    };
    LegKin {
        links: [upper, lower],
        foot: hip + u0 * l1 + u1 * l2,
        foot_dot: jfoot[0] * qd[0] + jfoot[1] * qd[1],
        jfoot,
    }
}

/// Mass centre of the whole system in the body frame and its velocity relative to the body.
pub(crate) fn centre_of_mass(m: &Model, legs: &[LegKin; LEGS]) -> (Vector3<f64>, Vector3<f64>) {
    let mut first = m.c_body * m.m_body;
    let mut rate = Vector3::zeros();
    for leg in legs {
        for (k, link) in leg.links.iter().enumerate() {
            first += link.c * m.mass[k];
            rate += link.c_dot * m.mass[k];
        }
    }
    (first / m.m_total, rate / m.m_total)
}

/// Composite inertia of the whole system about its CoM in the body frame, eq. 3.37-3.39.
pub(crate) fn composite_inertia(m: &Model, legs: &[LegKin; LEGS]) -> Matrix3<f64> {
    let (com, _) = centre_of_mass(m, legs);
    let mut i = m.i_body + parallel_axis(m.m_body, &(m.c_body - com));
    for leg in legs {
        for (k, link) in leg.links.iter().enumerate() {
            i += link.inertia + parallel_axis(m.mass[k], &(link.c - com));
        }
    }
    i
}

/// The assembled equations of motion for one state.
#[derive(Debug, Clone)]
pub(crate) struct Equations {
    pub m_bb: SMatrix<f64, 6, 6>,
    pub b: [Matrix6x2; LEGS],
    pub d: [Matrix2<f64>; LEGS],
    pub q_b: Vector6<f64>,
    pub q_q: [Vector2<f64>; LEGS],
    /// First moment of mass about the body origin, accumulated while assembling.
    first: Vector3<f64>,
    /// Rotational inertia about the body origin, accumulated while assembling.
    i_o: Matrix3<f64>,
    w: Vector3<f64>,
    w_cross_v: Vector3<f64>,
    g_b: Vector3<f64>,
}

impl Equations {
    /// Mass matrix and bias forces (gyroscopic, Coriolis, centrifugal and gravity) for body-frame
    /// velocities `v`, `w`, the legs' kinematics `legs` and gravity `g_b` in body coordinates.
    pub fn assemble(
        m: &Model,
        legs: &[LegKin; LEGS],
        v: &Vector3<f64>,
        w: &Vector3<f64>,
        g_b: &Vector3<f64>,
    ) -> Equations {
        let mut eq = Self::begin(m, v, w, g_b);
        for (leg, lk) in legs.iter().enumerate() {
            eq.add_leg(m, leg, lk);
        }
        eq.finish(m);
        eq
    }

    /// Start with the body's own contribution; add the legs with [`Self::add_leg`], then call
    /// [`Self::finish`] before solving.
    #[inline]
    pub fn begin(m: &Model, v: &Vector3<f64>, w: &Vector3<f64>, g_b: &Vector3<f64>) -> Equations {
        let w_cross_v = w.cross(v);
        // The body translates and rotates with the body frame.
        let a = w_cross_v + w.cross(&w.cross(&m.c_body));
        let f = (g_b - a) * m.m_body;
        let t = m.c_body.cross(&f) - w.cross(&(m.i_body * w));
        Equations {
            m_bb: SMatrix::zeros(),
            b: [Matrix6x2::zeros(); LEGS],
            d: [Matrix2::zeros(); LEGS],
            q_b: Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z),
            q_q: [Vector2::zeros(); LEGS],
            first: m.c_body * m.m_body,
            i_o: m.i_body + parallel_axis(m.m_body, &m.c_body),
            w: *w,
            w_cross_v,
            g_b: *g_b,
        }
    }

    /// Add leg `leg` with kinematics `lk`: its links' inertia, the coupling block and the bias
    /// forces.
    #[inline]
    pub fn add_leg(&mut self, m: &Model, leg: usize, lk: &LegKin) {
        let w = self.w;
        let mut bl = Matrix6x2::zeros();
        let mut dl = Matrix2::identity() * m.armature;
        let mut ql = Vector2::zeros();
        for (k, link) in lk.links.iter().enumerate() {
            let ml = m.mass[k];
            self.first += link.c * ml;
            self.i_o += link.inertia + parallel_axis(ml, &link.c);
            // Inertial acceleration of the link CoM at zero generalised acceleration.
            let a = self.w_cross_v
                + w.cross(&w.cross(&link.c))
                + w.cross(&link.c_dot) * 2.0
                + link.c_ddot_bias;
            let f = (self.g_b - a) * ml;
            // The link turns about x relative to the body: w_rel = rate x, and the link inertia's
            // x column is (i_perp, 0, 0) (see `Model::link_inertia`), written out for speed.
            let w_link = Vector3::new(w.x + link.rate, w.y, w.z);
            let alpha = Vector3::new(0.0, w.z * link.rate, -w.y * link.rate);
            let n = -(link.inertia * alpha + w_link.cross(&(link.inertia * w_link)));
            let t = link.c.cross(&f) + n;
            self.q_b += Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z);
            let i_x = Vector3::new(link.inertia[(0, 0)], 0.0, 0.0);
            // Joints moving this link: the hip moves both, the knee only the lower one.
            for j in 0..=k {
                let jv = link.jv[j];
                let lin = jv * ml;
                let ang = link.c.cross(&lin) + i_x;
                for r in 0..3 {
                    bl[(r, j)] += lin[r];
                    bl[(r + 3, j)] += ang[r];
                }
                for jj in 0..=k {
                    dl[(j, jj)] += ml * jv.dot(&link.jv[jj]) + i_x.x;
                }
                ql[j] += jv.dot(&f) + n.x;
            }
        }
        self.b[leg] = bl;
        self.d[leg] = dl;
        self.q_q[leg] += ql;
    }

    /// Build the body block of the mass matrix from the accumulated mass distribution.
    #[inline]
    pub fn finish(&mut self, m: &Model) {
        let s = skew(&self.first);
        self.m_bb
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * m.m_total));
        self.m_bb.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-s));
        self.m_bb.fixed_view_mut::<3, 3>(3, 0).copy_from(&s);
        self.m_bb.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.i_o);
    }

    /// Add a force `f` (body coordinates) acting at body-fixed point `p`.
    #[inline]
    pub fn add_body_force(&mut self, p: &Vector3<f64>, f: &Vector3<f64>) {
        let t = p.cross(f);
        self.q_b += Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z);
    }

    /// Add a pure moment `m` (body coordinates) on the body.
    #[inline]
    pub fn add_body_moment(&mut self, m: &Vector3<f64>) {
        self.q_b += Vector6::new(0.0, 0.0, 0.0, m.x, m.y, m.z);
    }

    /// Add a force `f` (body coordinates) acting on the foot of `leg` at `lk.foot`.
    #[inline]
    pub fn add_foot_force(&mut self, leg: usize, lk: &LegKin, f: &Vector3<f64>) {
        self.add_body_force(&lk.foot, f);
        self.q_q[leg] += Vector2::new(lk.jfoot[0].dot(f), lk.jfoot[1].dot(f));
    }

    /// Add a force `f` (body coordinates) acting at the moving system CoM `com`, whose
    /// Jacobian with respect to the joints of each leg is the mass-weighted link Jacobian.
    pub fn add_com_force(
        &mut self,
        m: &Model,
        legs: &[LegKin; LEGS],
        com: &Vector3<f64>,
        f: &Vector3<f64>,
    ) {
        self.add_body_force(com, f);
        for (leg, lk) in legs.iter().enumerate() {
            for (k, link) in lk.links.iter().enumerate() {
                let share = m.mass[k] / m.m_total;
                for j in 0..=k {
                    self.q_q[leg][j] += share * link.jv[j].dot(f);
                }
            }
        }
    }

    /// Solve for (udot_b, qddot) by eliminating the leg blocks (Schur complement).
    #[inline]
    pub fn solve(&self) -> Option<(Vector6<f64>, [Vector2<f64>; LEGS])> {
        let mut s = self.m_bb;
        let mut rhs = self.q_b;
        let mut d_inv = [Matrix2::zeros(); LEGS];
        for (((inv, d), b), q) in d_inv.iter_mut().zip(&self.d).zip(&self.b).zip(&self.q_q) {
            *inv = d.try_inverse()?;
            let bd = b * *inv;
            s -= bd * b.transpose();
            rhs -= bd * q;
        }
        let ub = Cholesky::new(s)?.solve(&rhs);
        let qdd =
            std::array::from_fn(|leg| d_inv[leg] * (self.q_q[leg] - self.b[leg].transpose() * ub));
        Some((ub, qdd))
    }

    /// Kinetic energy 1/2 u^T M u for body speeds `ub` and joint rates `qd`.
    pub fn kinetic_energy(&self, ub: &Vector6<f64>, qd: &[[f64; 2]; LEGS]) -> f64 {
        let mut e = 0.5 * ub.dot(&(self.m_bb * ub));
        for ((b, d), rates) in self.b.iter().zip(&self.d).zip(qd) {
            let q = Vector2::new(rates[0], rates[1]);
            e += ub.dot(&(b * q)) + 0.5 * q.dot(&(d * q));
        }
        e
    }
}
