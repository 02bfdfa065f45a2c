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
//!
//! Every leg moves in the body's y-z plane at its hip's x (all joints turn about body x), so a
//! link's position, velocities and Jacobian columns have a constant x and are stored as y-z pairs
//! ([`Yz`]), and a leg's 6x2 block B has only three independent rows: with `lin` and `ang` the
//! linear and angular rows, `lin.x = 0`, `ang.y = -x lin.z`, `ang.z = x lin.y` for the hip's x.
//! The equations keep those three rows ([`Equations::coupling`] rebuilds B) and the Schur
//! complement works on them; `tests::structured_equations_match_the_general_form` checks the
//! result against the general 3-D assembly.

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3, Vector6};

use super::kinematics::{self, LEGS};
use super::params::PlantParams;

/// 6 x 2 coupling block of one leg.
pub(crate) type Matrix6x2 = SMatrix<f64, 6, 2>;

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

/// The y and z components of a body-frame vector whose x component is known (zero for a
/// velocity or Jacobian column of a leg, the hip's x for a position on it).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Yz {
    pub y: f64,
    pub z: f64,
}

impl Yz {
    #[inline]
    fn new(y: f64, z: f64) -> Yz {
        Yz { y, z }
    }

    #[inline]
    fn scaled(self, k: f64) -> Yz {
        Yz::new(self.y * k, self.z * k)
    }

    #[inline]
    fn plus(self, o: Yz) -> Yz {
        Yz::new(self.y + o.y, self.z + o.z)
    }

    /// Dot product with `o`.
    #[inline]
    pub fn dot(self, o: Yz) -> f64 {
        self.y * o.y + self.z * o.z
    }

    /// Dot product with a full vector (its x meets the zero x of `self`).
    #[inline]
    pub fn dot3(self, o: &Vector3<f64>) -> f64 {
        self.y * o.y + self.z * o.z
    }

    /// The full vector with x component `x`.
    #[inline]
    pub fn with_x(self, x: f64) -> Vector3<f64> {
        Vector3::new(x, self.y, self.z)
    }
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
    /// Body inertia about the body origin.
    i_body_origin: Matrix3<f64>,
    /// Hip positions, body frame.
    pub hips: [Vector3<f64>; LEGS],
    /// Link lengths L1, L2.
    pub len: [f64; 2],
    /// Link masses.
    pub mass: [f64; 2],
    /// Link inertia about axes through the link CoM across the rod (the joint axis is one).
    pub i_perp: [f64; 2],
    /// i_perp - the inertia about the rod's own axis.
    i_diff: [f64; 2],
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
            i_body_origin: i_body + parallel_axis(m_body, &c_body),
            hips,
            len,
            mass,
            i_perp,
            i_diff: [i_perp[0] - i_axial[0], i_perp[1] - i_axial[1]],
            armature: l.armature,
        }
    }
}

/// Kinematics of one link in the body frame (y-z components; the x of a point is the hip's).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LinkKin {
    /// CoM position.
    pub c: Yz,
    /// CoM velocity relative to the body.
    pub c_dot: Yz,
    /// CoM acceleration relative to the body at zero joint acceleration.
    pub c_ddot_bias: Yz,
    /// d c / d q (hip, knee).
    pub jv: [Yz; 2],
    /// Absolute link rate about x (phi dot).
    pub rate: f64,
    /// Inertia about the CoM, body frame: the yy, yz and zz entries (eq. 3.37, the principal
    /// inertia rotated about the joint axis x by the link angle); xx is the model's `i_perp`,
    /// xy and xz are zero.
    pub inertia_yz: [f64; 3],
}

impl LinkKin {
    /// The full inertia about the CoM, with `i_perp` the link's inertia across the rod.
    fn inertia(&self, i_perp: f64) -> Matrix3<f64> {
        let [yy, yz, zz] = self.inertia_yz;
        Matrix3::new(i_perp, 0.0, 0.0, 0.0, yy, yz, 0.0, yz, zz)
    }
}

/// Kinematics of one leg in the body frame.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LegKin {
    /// The hip's x: every point of the leg has it.
    pub x: f64,
    /// Upper and lower link.
    pub links: [LinkKin; 2],
    /// Foot position.
    pub foot: Vector3<f64>,
    /// Foot velocity relative to the body.
    pub foot_dot: Vector3<f64>,
    /// Foot Jacobian columns (eq. 3.49).
    pub jfoot: [Yz; 2],
}

impl LegKin {
    /// CoM of link `k` as a full vector.
    pub fn link_centre(&self, k: usize) -> Vector3<f64> {
        self.links[k].c.with_x(self.x)
    }
}

/// Forward kinematics (positions, velocities, Jacobians) of leg `leg`.
#[inline]
pub(crate) fn leg_kinematics(m: &Model, leg: usize, q: [f64; 2], qd: [f64; 2]) -> LegKin {
    let hip = m.hips[leg];
    let (l1, l2) = (m.len[0], m.len[1]);
    let (w0, w1) = (qd[0], qd[0] + qd[1]);
    // One sin/cos pair per link: the direction u = (0, s, -c) and its derivative (0, c, s).
    let (s0, c0) = q[0].sin_cos();
    let (s1, c1) = (q[0] + q[1]).sin_cos();
    let (u0, u1) = (Yz::new(s0, -c0), Yz::new(s1, -c1));
    let (d0, d1) = (Yz::new(c0, s0), Yz::new(c1, s1));
    let h = Yz::new(hip.y, hip.z);
    let jv_up = [d0.scaled(0.5 * l1), Yz::default()];
    let jv_lo = [d0.scaled(l1).plus(d1.scaled(0.5 * l2)), d1.scaled(0.5 * l2)];
    let jfoot = [d0.scaled(l1).plus(d1.scaled(l2)), d1.scaled(l2)];
    let inertia = |link: usize, s: f64, c: f64| {
        // i_perp (1 - u u^T) + i_axial u u^T on the y-z entries.
        let (ip, d) = (m.i_perp[link], m.i_diff[link]);
        [ip - d * s * s, d * s * c, ip - d * c * c]
    };
    let upper = LinkKin {
        c: h.plus(u0.scaled(0.5 * l1)),
        c_dot: jv_up[0].scaled(qd[0]),
        c_ddot_bias: u0.scaled(-0.5 * l1 * w0 * w0),
        jv: jv_up,
        rate: w0,
        inertia_yz: inertia(0, s0, c0),
    };
    let lower = LinkKin {
        c: h.plus(u0.scaled(l1)).plus(u1.scaled(0.5 * l2)),
        c_dot: jv_lo[0].scaled(qd[0]).plus(jv_lo[1].scaled(qd[1])),
        c_ddot_bias: u0
            .scaled(-l1 * w0 * w0)
            .plus(u1.scaled(-0.5 * l2 * w1 * w1)),
        jv: jv_lo,
        rate: w1,
        inertia_yz: inertia(1, s1, c1),
    };
    let foot = h.plus(u0.scaled(l1)).plus(u1.scaled(l2));
    let foot_dot = jfoot[0].scaled(qd[0]).plus(jfoot[1].scaled(qd[1]));
    LegKin {
        x: hip.x,
        links: [upper, lower],
        foot: foot.with_x(hip.x),
        foot_dot: foot_dot.with_x(0.0),
        jfoot,
    }
}

/// Mass centre of the whole system in the body frame and its velocity relative to the body.
pub(crate) fn centre_of_mass(m: &Model, legs: &[LegKin; LEGS]) -> (Vector3<f64>, Vector3<f64>) {
    let mut first = m.c_body * m.m_body;
    let mut rate = Vector3::zeros();
    for leg in legs {
        for (k, link) in leg.links.iter().enumerate() {
            first += leg.link_centre(k) * m.mass[k];
            rate += link.c_dot.with_x(0.0) * m.mass[k];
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
            i += link.inertia(m.i_perp[k]) + parallel_axis(m.mass[k], &(leg.link_centre(k) - com));
        }
    }
    i
}

/// One leg's share of the equations while its links are added.
#[derive(Debug, Default)]
struct LegSums {
    /// B's rows lin.y, lin.z, ang.x per joint.
    p: [[f64; 3]; 2],
    /// D as d00, d01, d11.
    d: [f64; 3],
    /// Generalised forces of the two joints.
    q: [f64; 2],
    /// Bias force on the body and its moment about the body origin.
    f: Vector3<f64>,
    t: Vector3<f64>,
    /// Mass moments: sum m c.y, m c.z, m c.y^2, m c.y c.z, m c.z^2.
    my: f64,
    mz: f64,
    myy: f64,
    myz: f64,
    mzz: f64,
    /// The links' own inertia yy, yz, zz.
    i_links: [f64; 3],
}

/// Symmetric 3x3 as its upper triangle: 00, 01, 02, 11, 12, 22.
type Sym3 = [f64; 6];

/// The assembled equations of motion for one state.
#[derive(Debug, Clone)]
pub(crate) struct Equations {
    /// Per leg the three independent rows of B (lin.y, lin.z, ang.x), one column per joint
    /// (see the module notes).
    p: [[[f64; 3]; 2]; LEGS],
    /// Per leg the hip's x, which gives B's other rows.
    hip_x: [f64; LEGS],
    /// Per leg D as d00, d01, d11.
    d: [[f64; 3]; LEGS],
    pub q_b: Vector6<f64>,
    pub q_q: [Vector2<f64>; LEGS],
    /// First moment of mass about the body origin, accumulated while assembling.
    first: Vector3<f64>,
    /// Rotational inertia about the body origin (upper triangle), accumulated while assembling.
    i_o: Sym3,
    m_total: f64,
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
        eq
    }

    /// Start with the body's own contribution; add the legs with [`Self::add_leg`] (every leg
    /// before solving).
    #[inline]
    pub fn begin(m: &Model, v: &Vector3<f64>, w: &Vector3<f64>, g_b: &Vector3<f64>) -> Equations {
        let w_cross_v = w.cross(v);
        // The body translates and rotates with the body frame.
        let a = w_cross_v + w.cross(&w.cross(&m.c_body));
        let f = (g_b - a) * m.m_body;
        let t = m.c_body.cross(&f) - w.cross(&(m.i_body * w));
        let i = &m.i_body_origin;
        Equations {
            p: [[[0.0; 3]; 2]; LEGS],
            hip_x: [0.0; LEGS],
            d: [[0.0; 3]; LEGS],
            q_b: Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z),
            q_q: [Vector2::zeros(); LEGS],
            first: m.c_body * m.m_body,
            i_o: [
                i[(0, 0)],
                i[(0, 1)],
                i[(0, 2)],
                i[(1, 1)],
                i[(1, 2)],
                i[(2, 2)],
            ],
            m_total: m.m_total,
            w: *w,
            w_cross_v,
            g_b: *g_b,
        }
    }

    /// Add leg `leg` with kinematics `lk`: its links' inertia, the coupling block and the bias
    /// forces. Written out on the nonzero entries: every vector of the leg has x = 0 (velocities,
    /// Jacobian columns) or x = the hip's x (positions), and the link inertia has zero xy, xz.
    #[inline]
    pub fn add_leg(&mut self, m: &Model, leg: usize, lk: &LegKin) {
        let mut acc = LegSums {
            d: [m.armature, 0.0, m.armature],
            ..LegSums::default()
        };
        // Written once per link with the link index a constant, so both are unrolled.
        self.add_link::<0>(m, lk.x, &lk.links[0], &mut acc);
        self.add_link::<1>(m, lk.x, &lk.links[1], &mut acc);
        let x = lk.x;
        // The leg's mass moments about the body origin, with c.x = x for every link.
        let m_leg = m.mass[0] + m.mass[1];
        self.first += Vector3::new(m_leg * x, acc.my, acc.mz);
        let mxx = m_leg * x * x;
        let io = &mut self.i_o;
        // sum I_link + m (|c|^2 1 - c c^T)
        io[0] += m.i_perp[0] + m.i_perp[1] + acc.myy + acc.mzz;
        io[1] -= x * acc.my;
        io[2] -= x * acc.mz;
        io[3] += acc.i_links[0] + mxx + acc.mzz;
        io[4] += acc.i_links[1] - acc.myz;
        io[5] += acc.i_links[2] + mxx + acc.myy;
        let (f, t) = (acc.f, acc.t);
        self.q_b += Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z);
        self.p[leg] = acc.p;
        self.hip_x[leg] = x;
        self.d[leg] = acc.d;
        self.q_q[leg] += Vector2::new(acc.q[0], acc.q[1]);
    }

    /// Link `K` (0 upper, 1 lower) of a leg at hip x `x` into the leg's sums.
    #[inline(always)]
    fn add_link<const K: usize>(&self, m: &Model, x: f64, link: &LinkKin, acc: &mut LegSums) {
        let (w, wxv, g) = (self.w, self.w_cross_v, self.g_b);
        let ww = w.norm_squared();
        let (ml, ip) = (m.mass[K], m.i_perp[K]);
        let (cy, cz) = (link.c.y, link.c.z);
        let (vy, vz) = (link.c_dot.y, link.c_dot.z);
        let (mcy, mcz) = (ml * cy, ml * cz);
        acc.my += mcy;
        acc.mz += mcz;
        acc.myy += mcy * cy;
        acc.myz += mcy * cz;
        acc.mzz += mcz * cz;
        let [iyy, iyz, izz] = link.inertia_yz;
        acc.i_links[0] += iyy;
        acc.i_links[1] += iyz;
        acc.i_links[2] += izz;
        // Inertial acceleration of the link CoM at zero generalised acceleration:
        // w x v + w x (w x c) + 2 w x c_dot + c_ddot_bias, with w x (w x c) = w (w.c) - c |w|^2.
        let wc = w.x * x + w.y * cy + w.z * cz;
        let ax = wxv.x + w.x * wc - x * ww + 2.0 * (w.y * vz - w.z * vy);
        let ay = wxv.y + w.y * wc - cy * ww - 2.0 * w.x * vz + link.c_ddot_bias.y;
        let az = wxv.z + w.z * wc - cz * ww + 2.0 * w.x * vy + link.c_ddot_bias.z;
        let f = Vector3::new(ml * (g.x - ax), ml * (g.y - ay), ml * (g.z - az));
        // The link turns about x relative to the body: w_link = w + rate x, and the link's
        // angular acceleration at zero joint acceleration alpha = w x (rate x) =
        // (0, w.z rate, -w.y rate). Moment n = -(I alpha + w_link x (I w_link)).
        let r = link.rate;
        let wlx = w.x + r;
        let (hx, hy, hz) = (ip * wlx, iyy * w.y + iyz * w.z, iyz * w.y + izz * w.z);
        let (al_y, al_z) = (w.z * r, -w.y * r);
        let n = Vector3::new(
            -(w.y * hz - w.z * hy),
            -(iyy * al_y + iyz * al_z + w.z * hx - wlx * hz),
            -(iyz * al_y + izz * al_z + wlx * hy - w.y * hx),
        );
        acc.f += f;
        acc.t += Vector3::new(cy * f.z - cz * f.y, cz * f.x - x * f.z, x * f.y - cy * f.x) + n;
        // Joints moving this link: the hip moves both, the knee only the lower one.
        for j in 0..=K {
            let jv = link.jv[j];
            let (ly, lz) = (ml * jv.y, ml * jv.z);
            acc.p[j][0] += ly;
            acc.p[j][1] += lz;
            acc.p[j][2] += cy * lz - cz * ly + ip;
            acc.q[j] += jv.dot3(&f) + n.x;
        }
        let j0 = link.jv[0];
        acc.d[0] += ml * j0.dot(j0) + ip;
        if K == 1 {
            let j1 = link.jv[1];
            acc.d[1] += ml * j0.dot(j1) + ip;
            acc.d[2] += ml * j1.dot(j1) + ip;
        }
    }

    /// The body block M_bb of the mass matrix, row-major: [m 1, -[c]x; [c]x, I_o] with c the
    /// first moment and I_o the rotational inertia about the body origin.
    #[inline]
    fn body_block(&self) -> [[f64; 6]; 6] {
        let (c, i) = (self.first, self.i_o);
        let mt = self.m_total;
        [
            [mt, 0.0, 0.0, 0.0, c.z, -c.y],
            [0.0, mt, 0.0, -c.z, 0.0, c.x],
            [0.0, 0.0, mt, c.y, -c.x, 0.0],
            [0.0, -c.z, c.y, i[0], i[1], i[2]],
            [c.z, 0.0, -c.x, i[1], i[3], i[4]],
            [-c.y, c.x, 0.0, i[2], i[4], i[5]],
        ]
    }

    /// The body block M_bb of the mass matrix.
    pub fn m_bb(&self) -> SMatrix<f64, 6, 6> {
        let b = self.body_block();
        SMatrix::<f64, 6, 6>::from_fn(|r, c| b[r][c])
    }

    /// The 6x2 coupling block B of leg `leg` (body rows, joint columns).
    pub fn coupling(&self, leg: usize) -> Matrix6x2 {
        let (p, x) = (&self.p[leg], self.hip_x[leg]);
        Matrix6x2::from_fn(|r, j| {
            let c = &p[j];
            match r {
                1 => c[0],
                2 => c[1],
                3 => c[2],
                4 => -x * c[1],
                5 => x * c[0],
                _ => 0.0,
            }
        })
    }

    /// The 2x2 block D of leg `leg`.
    pub fn leg_inertia(&self, leg: usize) -> Matrix2<f64> {
        let [d00, d01, d11] = self.d[leg];
        Matrix2::new(d00, d01, d01, d11)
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
        self.q_q[leg] += Vector2::new(lk.jfoot[0].dot3(f), lk.jfoot[1].dot3(f));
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
                    self.q_q[leg][j] += share * link.jv[j].dot3(f);
                }
            }
        }
    }

    /// Solve for (udot_b, qddot) by eliminating the leg blocks (Schur complement
    /// S = M_bb - sum B D^-1 B^T). With B's rows as in the module notes, B D^-1 B^T of a leg is
    /// K = P D^-1 P^T (3x3, P the three independent rows) spread over the 6x6 with factors
    /// 1, x and x^2 of the hip's x, so the legs' K, x K and x^2 K are summed and spread once.
    #[inline]
    pub fn solve(&self) -> Option<(Vector6<f64>, [Vector2<f64>; LEGS])> {
        let mut k0: Sym3 = [0.0; 6];
        let mut k1: Sym3 = [0.0; 6];
        let mut k2: Sym3 = [0.0; 6];
        let (mut r0, mut r1) = ([0.0; 3], [0.0; 3]);
        let mut d_inv = [[0.0; 3]; LEGS];
        for (leg, inv) in d_inv.iter_mut().enumerate() {
            let [d00, d01, d11] = self.d[leg];
            let det = d00 * d11 - d01 * d01;
            if det == 0.0 {
                return None;
            }
            let inv_det = 1.0 / det;
            let (e00, e01, e11) = (d11 * inv_det, -d01 * inv_det, d00 * inv_det);
            *inv = [e00, e01, e11];
            let [a, b] = &self.p[leg];
            let q = &self.q_q[leg];
            // P D^-1, row by row.
            let pd: [[f64; 2]; 3] =
                std::array::from_fn(|i| [a[i] * e00 + b[i] * e01, a[i] * e01 + b[i] * e11]);
            let kk: Sym3 = [
                pd[0][0] * a[0] + pd[0][1] * b[0],
                pd[0][0] * a[1] + pd[0][1] * b[1],
                pd[0][0] * a[2] + pd[0][1] * b[2],
                pd[1][0] * a[1] + pd[1][1] * b[1],
                pd[1][0] * a[2] + pd[1][1] * b[2],
                pd[2][0] * a[2] + pd[2][1] * b[2],
            ];
            let x = self.hip_x[leg];
            let x2 = x * x;
            for e in 0..6 {
                k0[e] += kk[e];
                k1[e] += x * kk[e];
                k2[e] += x2 * kk[e];
            }
            for i in 0..3 {
                let r = pd[i][0] * q[0] + pd[i][1] * q[1];
                r0[i] += r;
                r1[i] += x * r;
            }
        }
        // Rows of B: 1 = P0, 2 = P1, 3 = P2, 4 = -x P1, 5 = x P0 (row 0 is zero); only the
        // lower triangle of S is formed, which is all the factorisation reads.
        let mut s = self.body_block();
        s[1][1] -= k0[0];
        s[2][1] -= k0[1];
        s[3][1] -= k0[2];
        s[4][1] += k1[1];
        s[5][1] -= k1[0];
        s[2][2] -= k0[3];
        s[3][2] -= k0[4];
        s[4][2] += k1[3];
        s[5][2] -= k1[1];
        s[3][3] -= k0[5];
        s[4][3] += k1[4];
        s[5][3] -= k1[2];
        s[4][4] -= k2[3];
        s[5][4] += k2[1];
        s[5][5] -= k2[0];
        let mut rhs = [
            self.q_b[0],
            self.q_b[1] - r0[0],
            self.q_b[2] - r0[1],
            self.q_b[3] - r0[2],
            self.q_b[4] + r1[1],
            self.q_b[5] - r1[0],
        ];
        cholesky_solve(&mut s, &mut rhs)?;
        let ub = Vector6::from_column_slice(&rhs);
        let qdd = std::array::from_fn(|leg| {
            let x = self.hip_x[leg];
            // T^T ub: the body speeds seen by the three independent rows.
            let y = [ub[1] + x * ub[5], ub[2] - x * ub[4], ub[3]];
            let [a, b] = &self.p[leg];
            let z0 = self.q_q[leg][0] - (a[0] * y[0] + a[1] * y[1] + a[2] * y[2]);
            let z1 = self.q_q[leg][1] - (b[0] * y[0] + b[1] * y[1] + b[2] * y[2]);
            let [e00, e01, e11] = d_inv[leg];
            Vector2::new(e00 * z0 + e01 * z1, e01 * z0 + e11 * z1)
        });
        Some((ub, qdd))
    }

    /// Kinetic energy 1/2 u^T M u for body speeds `ub` and joint rates `qd`.
    pub fn kinetic_energy(&self, ub: &Vector6<f64>, qd: &[[f64; 2]; LEGS]) -> f64 {
        let mut e = 0.5 * ub.dot(&(self.m_bb() * ub));
        for (leg, rates) in qd.iter().enumerate() {
            let q = Vector2::new(rates[0], rates[1]);
            e += ub.dot(&(self.coupling(leg) * q)) + 0.5 * q.dot(&(self.leg_inertia(leg) * q));
        }
        e
    }
}

/// Solve `a x = b` in place for a symmetric positive definite 6x6 `a` given by its lower
/// triangle (overwritten with the Cholesky factor L, a = L L^T); `b` becomes x. `None` if `a` is
/// not positive definite (or not finite). One call per column and row with the index a
/// constant, so every loop has fixed bounds and is unrolled.
#[inline]
fn cholesky_solve(a: &mut [[f64; 6]; 6], b: &mut [f64; 6]) -> Option<()> {
    // Column J of L and row J of L y = b, which needs only L's rows up to J.
    cholesky_column::<0>(a, b)?;
    cholesky_column::<1>(a, b)?;
    cholesky_column::<2>(a, b)?;
    cholesky_column::<3>(a, b)?;
    cholesky_column::<4>(a, b)?;
    cholesky_column::<5>(a, b)?;
    // L^T x = y, last row first.
    backward_row::<5>(a, b);
    backward_row::<4>(a, b);
    backward_row::<3>(a, b);
    backward_row::<2>(a, b);
    backward_row::<1>(a, b);
    backward_row::<0>(a, b);
    Some(())
}

/// Column `J` of the Cholesky factor and row `J` of the forward substitution `L y = b`
/// (columns and rows before it done).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn cholesky_column<const J: usize>(a: &mut [[f64; 6]; 6], b: &mut [f64; 6]) -> Option<()> {
    let mut d = a[J][J];
    for k in 0..J {
        d -= a[J][k] * a[J][k];
    }
    if d.is_nan() || d <= 0.0 {
        return None;
    }
    let l = d.sqrt();
    a[J][J] = l;
    let inv = 1.0 / l;
    for i in J + 1..6 {
        let mut v = a[i][J];
        for k in 0..J {
            v -= a[i][k] * a[J][k];
        }
        a[i][J] = v * inv;
    }
    let mut v = b[J];
    for k in 0..J {
        v -= a[J][k] * b[k];
    }
    b[J] = v / l;
    Some(())
}

/// Row `I` of L^T x = y (rows after it done).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn backward_row<const I: usize>(a: &[[f64; 6]; 6], b: &mut [f64; 6]) {
    let mut v = b[I];
    for k in I + 1..6 {
        v -= a[k][I] * b[k];
    }
    b[I] = v / a[I][I];
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::needless_range_loop)]
mod tests {
    use super::*;

    fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
        Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
    }

    /// The general form: each link's CoM, velocities and Jacobians as 3-vectors from
    /// `kinematics` (u = (0, sin, -cos) per link), its inertia as the full rotated tensor, and
    /// the equations summed with general 3x3 / 6x2 products; the 14x14 system solved densely.
    fn general_solution(
        m: &Model,
        q: &[[f64; 2]; LEGS],
        qd: &[[f64; 2]; LEGS],
        v: &Vector3<f64>,
        w: &Vector3<f64>,
        g: &Vector3<f64>,
        tau: &[[f64; 2]; LEGS],
    ) -> (SMatrix<f64, 14, 14>, SMatrix<f64, 14, 1>) {
        let mut mm = SMatrix::<f64, 14, 14>::zeros();
        let mut rhs = SMatrix::<f64, 14, 1>::zeros();
        let wxv = w.cross(v);
        let a = wxv + w.cross(&w.cross(&m.c_body));
        let f = (g - a) * m.m_body;
        let t = m.c_body.cross(&f) - w.cross(&(m.i_body * w));
        let mut first = m.c_body * m.m_body;
        let mut i_o = m.i_body + parallel_axis(m.m_body, &m.c_body);
        for r in 0..3 {
            rhs[r] += f[r];
            rhs[r + 3] += t[r];
        }
        for leg in 0..LEGS {
            let hip = m.hips[leg];
            let (l1, l2) = (m.len[0], m.len[1]);
            let phi = [q[leg][0], q[leg][0] + q[leg][1]];
            let rate = [qd[leg][0], qd[leg][0] + qd[leg][1]];
            let u = phi.map(kinematics::link_direction);
            let du = phi.map(kinematics::link_direction_derivative);
            let jv = [
                [du[0] * (0.5 * l1), Vector3::zeros()],
                [du[0] * l1 + du[1] * (0.5 * l2), du[1] * (0.5 * l2)],
            ];
            let c = [hip + u[0] * (0.5 * l1), hip + u[0] * l1 + u[1] * (0.5 * l2)];
            let bias = [
                u[0] * (-0.5 * l1 * rate[0] * rate[0]),
                u[0] * (-l1 * rate[0] * rate[0]) + u[1] * (-0.5 * l2 * rate[1] * rate[1]),
            ];
            for k in 0..2 {
                let ml = m.mass[k];
                let c_dot = jv[k][0] * qd[leg][0] + jv[k][1] * qd[leg][1];
                let uu = u[k] * u[k].transpose();
                let ia = m.i_perp[k] - m.i_diff[k];
                let inertia = (Matrix3::identity() - uu) * m.i_perp[k] + uu * ia;
                first += c[k] * ml;
                i_o += inertia + parallel_axis(ml, &c[k]);
                let acc = wxv + w.cross(&w.cross(&c[k])) + w.cross(&c_dot) * 2.0 + bias[k];
                let f = (g - acc) * ml;
                let w_link = w + Vector3::x() * rate[k];
                let alpha = w.cross(&(Vector3::x() * rate[k]));
                let n = -(inertia * alpha + w_link.cross(&(inertia * w_link)));
                let t = c[k].cross(&f) + n;
                for r in 0..3 {
                    rhs[r] += f[r];
                    rhs[r + 3] += t[r];
                }
                for j in 0..=k {
                    let col = 6 + 2 * leg + j;
                    let lin = jv[k][j] * ml;
                    let ang = c[k].cross(&lin) + inertia * Vector3::x();
                    for r in 0..3 {
                        mm[(r, col)] += lin[r];
                        mm[(col, r)] += lin[r];
                        mm[(r + 3, col)] += ang[r];
                        mm[(col, r + 3)] += ang[r];
                    }
                    for jj in 0..=k {
                        mm[(col, 6 + 2 * leg + jj)] +=
                            ml * jv[k][j].dot(&jv[k][jj]) + (inertia * Vector3::x()).x;
                    }
                    rhs[col] += jv[k][j].dot(&f) + n.x;
                }
            }
            for j in 0..2 {
                let col = 6 + 2 * leg + j;
                mm[(col, col)] += m.armature;
                rhs[col] += tau[leg][j];
            }
        }
        let s = skew(&first);
        for r in 0..3 {
            mm[(r, r)] += m.m_total;
            for cc in 0..3 {
                mm[(r, cc + 3)] -= s[(r, cc)];
                mm[(r + 3, cc)] += s[(r, cc)];
                mm[(r + 3, cc + 3)] += i_o[(r, cc)];
            }
        }
        (mm, rhs)
    }

    #[test]
    fn structured_equations_match_the_general_form() {
        let m = Model::new(&PlantParams::thesis());
        let q = [[0.9, -1.3], [-1.2, 0.4], [0.3, -0.7], [-0.5, 1.9]];
        let qd = [[1.5, -2.0], [0.7, 3.1], [-2.2, 0.9], [0.4, -1.1]];
        let tau = [[0.3, -0.2], [0.1, 0.4], [-0.5, 0.2], [0.05, -0.3]];
        let v = Vector3::new(0.3, -0.4, -1.2);
        let w = Vector3::new(0.8, -1.7, 0.6);
        let g = Vector3::new(1.1, -2.3, -9.4);
        let legs = std::array::from_fn(|leg| leg_kinematics(&m, leg, q[leg], qd[leg]));
        let mut eq = Equations::assemble(&m, &legs, &v, &w, &g);
        for leg in 0..LEGS {
            eq.q_q[leg] += Vector2::new(tau[leg][0], tau[leg][1]);
        }
        let (mm, rhs) = general_solution(&m, &q, &qd, &v, &w, &g, &tau);
        // The mass matrix and forces, entry by entry.
        let mut built = SMatrix::<f64, 14, 14>::zeros();
        built.fixed_view_mut::<6, 6>(0, 0).copy_from(&eq.m_bb());
        for leg in 0..LEGS {
            let b = eq.coupling(leg);
            built.fixed_view_mut::<6, 2>(0, 6 + 2 * leg).copy_from(&b);
            built
                .fixed_view_mut::<2, 6>(6 + 2 * leg, 0)
                .copy_from(&b.transpose());
            built
                .fixed_view_mut::<2, 2>(6 + 2 * leg, 6 + 2 * leg)
                .copy_from(&eq.leg_inertia(leg));
        }
        assert!((built - mm).abs().max() < 1e-14 * mm.abs().max());
        for r in 0..6 {
            assert!((eq.q_b[r] - rhs[r]).abs() < 1e-12, "q_b[{r}]");
        }
        for leg in 0..LEGS {
            for j in 0..2 {
                assert!((eq.q_q[leg][j] - rhs[6 + 2 * leg + j]).abs() < 1e-12);
            }
        }
        // The Schur-complement solve against a dense LU of the whole system.
        let dense = mm.lu().solve(&rhs).unwrap();
        let (ub, qdd) = eq.solve().unwrap();
        let scale = dense.abs().max();
        for r in 0..6 {
            assert!((ub[r] - dense[r]).abs() < 1e-10 * scale, "ub[{r}]");
        }
        for leg in 0..LEGS {
            for j in 0..2 {
                assert!((qdd[leg][j] - dense[6 + 2 * leg + j]).abs() < 1e-10 * scale);
            }
        }
    }
}
