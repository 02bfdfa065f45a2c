//! The live 3D scene in Foxglove's schemas: frames (`/tf`) and entities (`/scene`), from the
//! encoders (`run`, `land`) or from the simulator's ground truth (`sim`).
//!
//! Body FLU, hips at `(±D_x, ±D_y, -D_z)`, every joint about body +x, a link at absolute servo
//! angle φ along `(0, sin φ, -cos φ)` (docs/CONVENTIONS.md, sections 1-2). From the encoders yaw
//! and drift are not estimated: `world -> body` carries the estimated roll and pitch (ZYX) at the
//! scenario's start x/y, lowered until the first foot touches the terrain (or, with no terrain
//! known, until the lowest foot is at z = 0), so the scene shows the leg shape and the tilt the
//! controller sees. From ground truth the body is where the plant has it.

use foxglove::schemas::{
    ArrowPrimitive, Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3,
    Pose as FgPose, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};

use crate::controller::kinematics::{ticks_to_angle, LegGeometry};
use crate::record::LEG_NAMES;

use super::TruthFrame;

/// The body's shape for drawing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyShape {
    /// Hip offsets `(D_x, D_y, D_z)` from the body centre, m.
    pub hip_offset: [f64; 3],
    /// Body box size (x, y, z), m.
    pub size: [f64; 3],
}

/// The prototype's (and the thesis model's) body: hips at (±0.1, ±0.05, -0.1) m, a
/// 0.2 x 0.1 x 0.2 m box (App. B; `config/plant/prototype.toml`, `[body]`).
pub const PROTOTYPE_BODY: BodyShape = BodyShape {
    hip_offset: [0.1, 0.05, 0.1],
    size: [0.2, 0.1, 0.2],
};

/// One flat patch of stepped ground (world frame, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepPatch {
    /// `[x_min, x_max]`, m.
    pub x: [f64; 2],
    /// `[y_min, y_max]`, m.
    pub y: [f64; 2],
    /// Surface height, m.
    pub height: f64,
}

/// The terrain as the scene draws it: what the scenario says (the simulator's terrain). A
/// plain type so that the live view needs nothing from the simulator crate.
#[derive(Debug, Clone, PartialEq)]
pub enum TerrainView {
    /// Horizontal ground at `height`, m.
    Flat {
        /// m.
        height: f64,
    },
    /// A plane through `(0, 0, height)` inclined by `angle_rad`, steepest ascent along
    /// `azimuth_rad` (from world +x towards +y).
    Slope {
        /// rad.
        angle_rad: f64,
        /// rad.
        azimuth_rad: f64,
        /// m.
        height: f64,
    },
    /// Flat patches over a base plane at `base`, m.
    Steps {
        /// m.
        base: f64,
        /// The patches.
        patches: Vec<StepPatch>,
    },
}

/// Half the side of the drawn ground plane, m (the grid of the shipped layout is 2 m).
const GROUND_HALF_M: f64 = 1.0;
/// Thickness of the drawn ground, m.
const GROUND_THICKNESS_M: f64 = 0.01;

impl TerrainView {
    fn normal(&self) -> [f64; 3] {
        match self {
            Self::Slope {
                angle_rad,
                azimuth_rad,
                ..
            } => {
                let (s, c) = angle_rad.sin_cos();
                [-s * azimuth_rad.cos(), -s * azimuth_rad.sin(), c]
            }
            Self::Flat { .. } | Self::Steps { .. } => [0.0, 0.0, 1.0],
        }
    }

    /// Surface height under `(x, y)`, m.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        match self {
            Self::Flat { height } => *height,
            Self::Slope { height, .. } => {
                let n = self.normal();
                height - (n[0] * x + n[1] * y) / n[2]
            }
            Self::Steps { base, patches } => patches
                .iter()
                .find(|p| x >= p.x[0] && x <= p.x[1] && y >= p.y[0] && y <= p.y[1])
                .map_or(*base, |p| p.height),
        }
    }

    fn cubes(&self, origin: [f64; 2]) -> Vec<CubePrimitive> {
        let grey = color(0.45, 0.45, 0.42, 0.6);
        let slab = |centre: [f64; 3], q: Quaternion, size: [f64; 3]| CubePrimitive {
            pose: Some(FgPose {
                position: Some(v3(centre)),
                orientation: Some(q),
            }),
            size: Some(v3(size)),
            color: grey,
        };
        let plane = [2.0 * GROUND_HALF_M, 2.0 * GROUND_HALF_M, GROUND_THICKNESS_M];
        match self {
            Self::Flat { height } => vec![slab(
                [origin[0], origin[1], height - GROUND_THICKNESS_M / 2.0],
                quat_x(0.0),
                plane,
            )],
            Self::Slope {
                angle_rad,
                azimuth_rad,
                ..
            } => {
                let n = self.normal();
                let top = self.height(origin[0], origin[1]);
                let h = GROUND_THICKNESS_M / 2.0;
                // z turned onto the normal: pitch by -angle, then yaw by the azimuth.
                let q = mul(quat_z(*azimuth_rad), quat_y(-angle_rad));
                vec![slab(
                    [origin[0] - h * n[0], origin[1] - h * n[1], top - h * n[2]],
                    q,
                    plane,
                )]
            }
            Self::Steps { base, patches } => {
                let mut cubes = vec![slab(
                    [origin[0], origin[1], base - GROUND_THICKNESS_M / 2.0],
                    quat_x(0.0),
                    plane,
                )];
                for p in patches {
                    let (lo, hi) = (base.min(p.height), base.max(p.height));
                    let tall = (hi - lo).max(GROUND_THICKNESS_M);
                    cubes.push(slab(
                        [
                            (p.x[0] + p.x[1]) / 2.0,
                            (p.y[0] + p.y[1]) / 2.0,
                            p.height - tall / 2.0,
                        ],
                        quat_x(0.0),
                        [p.x[1] - p.x[0], p.y[1] - p.y[0], tall],
                    ));
                }
                cubes
            }
        }
    }
}

/// What is fixed for a run: how to draw the gear and the ground.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSetup {
    /// Link lengths.
    pub geometry: LegGeometry,
    /// Body box and hips.
    pub body: BodyShape,
    /// The terrain, when known (`land`, `sim`: the scenario's); `None` on hardware (`run`).
    pub terrain: Option<TerrainView>,
    /// World x/y of the body when the pose comes from the encoders (the scenario's start), m.
    pub origin_xy: [f64; 2],
}

impl SceneSetup {
    /// The prototype's geometry and body, no terrain (hardware: the ground is not known).
    pub fn hardware(geometry: LegGeometry) -> Self {
        Self {
            geometry,
            body: PROTOTYPE_BODY,
            terrain: None,
            origin_xy: [0.0; 2],
        }
    }
}

/// Length of the FSR arrow at full scale (4095 counts), m.
const ARROW_FULL_SCALE_M: f64 = 0.2;
const FSR_FULL_SCALE: f64 = 4095.0;
/// Length of a ground-truth force arrow per newton, m.
const ARROW_M_PER_N: f64 = 0.01;
/// Longest arrow drawn, m (an impact spike would hide the scene).
const ARROW_MAX_M: f64 = 0.4;

/// One contact-force arrow: where it starts (the foot, world), its unit direction, its length.
#[derive(Debug, Clone, Copy)]
pub(super) struct Arrow {
    pub start: [f64; 3],
    pub dir: [f64; 3],
    pub length: f64,
}

/// One cycle's pose: body placement, joint angles, body-frame points, force arrows.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pose {
    /// Hip, knee and foot per leg, body frame, m.
    pub points: [[[f64; 3]; 3]; 4],
    /// Servo angles `[hip, knee]` per leg, rad.
    pub angles: [[f64; 2]; 4],
    pub l1: f64,
    pub l2: f64,
    /// Body origin in the world, m.
    pub body_pos: [f64; 3],
    /// Roll, pitch, yaw (ZYX), rad.
    pub rpy: [f64; 3],
    pub hips: [[f64; 3]; 4],
    pub arrows: [Arrow; 4],
}

fn hip(body: &BodyShape, leg: usize) -> [f64; 3] {
    let [dx, dy, dz] = body.hip_offset;
    let front = leg < 2;
    let left = leg.is_multiple_of(2);
    [
        if front { dx } else { -dx },
        if left { dy } else { -dy },
        -dz,
    ]
}

/// Rotation body -> world, ZYX: `Rz(yaw) Ry(pitch) Rx(roll)`.
fn rotate(rpy: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    let y = cr * v[1] - sr * v[2];
    let z = sr * v[1] + cr * v[2];
    let x = cp * v[0] + sp * z;
    let z = -sp * v[0] + cp * z;
    [cy * x - sy * y, sy * x + cy * y, z]
}

/// The rotation by `angle` about the unit `axis`.
fn quat_about(axis: [f64; 3], angle: f64) -> Quaternion {
    let (s, c) = (angle / 2.0).sin_cos();
    Quaternion {
        x: s * axis[0],
        y: s * axis[1],
        z: s * axis[2],
        w: c,
    }
}

fn quat_x(angle: f64) -> Quaternion {
    quat_about([1.0, 0.0, 0.0], angle)
}

fn quat_y(angle: f64) -> Quaternion {
    quat_about([0.0, 1.0, 0.0], angle)
}

fn quat_z(angle: f64) -> Quaternion {
    quat_about([0.0, 0.0, 1.0], angle)
}

/// Hamilton product `a * b` (apply `b`, then `a`).
fn mul(a: Quaternion, b: Quaternion) -> Quaternion {
    Quaternion {
        w: a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
        x: a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        y: a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        z: a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
    }
}

/// The rotation taking +x (an arrow's axis) onto the unit vector `d`.
fn x_onto(d: [f64; 3]) -> Quaternion {
    // Half-way quaternion: axis x × d, angle acos(x · d).
    let (w, x, y, z) = (1.0 + d[0], 0.0, -d[2], d[1]);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    if n < 1e-9 {
        // d = -x: half a turn about z.
        return quat_z(std::f64::consts::PI);
    }
    Quaternion {
        x: x / n,
        y: y / n,
        z: z / n,
        w: w / n,
    }
}

fn v3(v: [f64; 3]) -> Vector3 {
    Vector3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

fn p3(v: [f64; 3]) -> Point3 {
    Point3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn stamp(host_ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (host_ns / 1_000_000_000) as u32,
        (host_ns % 1_000_000_000) as u32,
    ))
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// Hip, knee and foot of each leg in the body frame from the servo angles.
fn leg_points(
    geom: &LegGeometry,
    hips: &[[f64; 3]; 4],
    angles: &[[f64; 2]; 4],
) -> [[[f64; 3]; 3]; 4] {
    std::array::from_fn(|leg| {
        let h = hips[leg];
        let [th, tk] = angles[leg];
        let k = [h[0], h[1] + geom.l1 * th.sin(), h[2] - geom.l1 * th.cos()];
        let f = [
            k[0],
            k[1] + geom.l2 * (th + tk).sin(),
            k[2] - geom.l2 * (th + tk).cos(),
        ];
        [h, k, f]
    })
}

impl Pose {
    /// From present positions (ticks, servo order) and the last estimate (roll, pitch, FSR).
    pub fn from_encoders(
        setup: &SceneSetup,
        present: &[u16; 8],
        estimate: Option<(f64, f64, [f64; 4])>,
    ) -> Self {
        let (roll, pitch, fsr) = estimate.unwrap_or((0.0, 0.0, [0.0; 4]));
        let rpy = [roll, pitch, 0.0];
        let hips: [[f64; 3]; 4] = std::array::from_fn(|leg| hip(&setup.body, leg));
        let angles: [[f64; 2]; 4] = std::array::from_fn(|leg| {
            [
                ticks_to_angle(present[2 * leg]),
                ticks_to_angle(present[2 * leg + 1]),
            ]
        });
        let points = leg_points(&setup.geometry, &hips, &angles);
        let feet: [[f64; 3]; 4] = std::array::from_fn(|leg| rotate(rpy, points[leg][2]));
        let [ox, oy] = setup.origin_xy;
        // The body height at which the first foot touches the ground.
        let z = (0..4)
            .map(|leg| {
                let f = feet[leg];
                let ground = setup
                    .terrain
                    .as_ref()
                    .map_or(0.0, |t| t.height(ox + f[0], oy + f[1]));
                ground - f[2]
            })
            .fold(f64::NEG_INFINITY, f64::max);
        let body_pos = [ox, oy, z];
        let dir = setup
            .terrain
            .as_ref()
            .map_or([0.0, 0.0, 1.0], TerrainView::normal);
        let arrows = std::array::from_fn(|leg| Arrow {
            start: add(body_pos, feet[leg]),
            dir,
            length: (fsr[leg] / FSR_FULL_SCALE).clamp(0.0, 1.0) * ARROW_FULL_SCALE_M,
        });
        Self {
            points,
            angles,
            l1: setup.geometry.l1,
            l2: setup.geometry.l2,
            body_pos,
            rpy,
            hips,
            arrows,
        }
    }

    /// From the simulator's ground truth: the body where the plant has it, the joints at their
    /// true angles, an arrow per foot along the terrain normal, as long as the normal force.
    pub fn from_truth(setup: &SceneSetup, truth: &TruthFrame) -> Self {
        let hips: [[f64; 3]; 4] = std::array::from_fn(|leg| hip(&setup.body, leg));
        let angles = truth.joint_rad;
        let points = leg_points(&setup.geometry, &hips, &angles);
        let dir = setup
            .terrain
            .as_ref()
            .map_or([0.0, 0.0, 1.0], TerrainView::normal);
        let force = truth.record.normal_force_n;
        let arrows = std::array::from_fn(|leg| Arrow {
            start: truth.record.feet_m[leg],
            dir,
            length: (force[leg].max(0.0) * ARROW_M_PER_N).min(ARROW_MAX_M),
        });
        Self {
            points,
            angles,
            l1: setup.geometry.l1,
            l2: setup.geometry.l2,
            body_pos: truth.body_m,
            rpy: truth.record.rpy_rad,
            hips,
            arrows,
        }
    }

    /// Hip-foot heights (positive down), m, as `/present` records them.
    pub fn hip_foot_m(&self) -> [f64; 4] {
        std::array::from_fn(|leg| self.points[leg][0][2] - self.points[leg][2][2])
    }

    fn body_rotation(&self) -> Quaternion {
        let [r, p, y] = self.rpy;
        mul(quat_z(y), mul(quat_y(p), quat_x(r)))
    }

    /// `/tf`: world -> body -> thigh_XX -> shin_XX -> foot_XX.
    pub fn transforms(&self, host_ns: u64) -> FrameTransforms {
        let ts = stamp(host_ns);
        let tf = |parent: String, child: String, t: [f64; 3], q: Quaternion| FrameTransform {
            timestamp: ts,
            parent_frame_id: parent,
            child_frame_id: child,
            translation: Some(v3(t)),
            rotation: Some(q),
        };
        let mut transforms = Vec::with_capacity(13);
        transforms.push(tf(
            "world".into(),
            "body".into(),
            self.body_pos,
            self.body_rotation(),
        ));
        for (leg, name) in LEG_NAMES.iter().enumerate() {
            let [th, tk] = self.angles[leg];
            let thigh = format!("thigh_{name}");
            let shin = format!("shin_{name}");
            transforms.push(tf("body".into(), thigh.clone(), self.hips[leg], quat_x(th)));
            transforms.push(tf(thigh, shin.clone(), [0.0, 0.0, -self.l1], quat_x(tk)));
            transforms.push(tf(
                shin,
                format!("foot_{name}"),
                [0.0, 0.0, -self.l2],
                quat_x(0.0),
            ));
        }
        FrameTransforms { transforms }
    }

    /// `/scene`: body box, legs, terrain (when known), contact-force arrows.
    pub fn scene(&self, host_ns: u64, setup: &SceneSetup) -> SceneUpdate {
        let ts = stamp(host_ns);
        let identity = || {
            Some(FgPose {
                position: Some(v3([0.0; 3])),
                orientation: Some(quat_x(0.0)),
            })
        };
        let entity = |frame: &str, id: &str| SceneEntity {
            timestamp: ts,
            frame_id: frame.into(),
            id: id.into(),
            frame_locked: true,
            ..SceneEntity::default()
        };
        let mut body_e = entity("body", "body");
        body_e.cubes.push(CubePrimitive {
            pose: identity(),
            size: Some(v3(setup.body.size)),
            color: color(0.35, 0.45, 0.6, 0.8),
        });
        let mut legs = entity("body", "legs");
        for leg in 0..4 {
            legs.lines.push(LinePrimitive {
                // LINE_STRIP
                r#type: 0,
                pose: identity(),
                thickness: 0.012,
                scale_invariant: false,
                points: self.points[leg].iter().copied().map(p3).collect(),
                color: color(0.9, 0.6, 0.1, 1.0),
                ..LinePrimitive::default()
            });
        }
        let mut forces = entity("world", "forces");
        for a in &self.arrows {
            forces.arrows.push(ArrowPrimitive {
                pose: Some(FgPose {
                    position: Some(v3(a.start)),
                    orientation: Some(x_onto(a.dir)),
                }),
                shaft_length: a.length,
                shaft_diameter: 0.01,
                head_length: 0.02,
                head_diameter: 0.02,
                color: color(0.9, 0.1, 0.1, 1.0),
            });
        }
        let mut entities = vec![body_e, legs, forces];
        if let Some(t) = &setup.terrain {
            let mut terrain = entity("world", "terrain");
            terrain.cubes = t.cubes(setup.origin_xy);
            entities.push(terrain);
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
    }

    #[test]
    fn landing_pose_puts_the_feet_under_the_knees_and_level_body_at_l2_plus_dz() {
        let g = LegGeometry::prototype();
        // Landing pose ticks (CONVENTIONS.md): left hip 819, left knee 205, right 205 / 819.
        let present = [819, 205, 205, 819, 819, 205, 205, 819];
        let p = Pose::from_encoders(&SceneSetup::hardware(g), &present, None);
        for leg in 0..4 {
            let [h, k, f] = p.points[leg];
            let thigh = ((k[1] - h[1]).powi(2) + (k[2] - h[2]).powi(2)).sqrt();
            assert!((thigh - g.l1).abs() < 1e-9);
            // Upper link about horizontal, lower about vertical (tick rounding: < 0.2 deg).
            assert!((k[2] - h[2]).abs() < 1e-3, "{leg}: {k:?} {h:?}");
            assert!((f[1] - k[1]).abs() < 1e-3);
        }
        assert!((p.body_pos[2] - (g.l2 + PROTOTYPE_BODY.hip_offset[2])).abs() < 1e-3);
        assert_eq!(p.transforms(0).transforms.len(), 13);
        let ids: Vec<_> = p
            .scene(0, &SceneSetup::hardware(g))
            .entities
            .iter()
            .map(|e| e.id.clone())
            .collect();
        assert_eq!(ids, ["body", "legs", "forces"], "no terrain on hardware");
    }

    #[test]
    fn on_a_slope_the_first_foot_touches_and_the_others_are_above() {
        let terrain = TerrainView::Slope {
            angle_rad: 20f64.to_radians(),
            azimuth_rad: 100f64.to_radians(),
            height: 0.0,
        };
        let setup = SceneSetup {
            terrain: Some(terrain.clone()),
            ..SceneSetup::hardware(LegGeometry::prototype())
        };
        let p = Pose::from_encoders(&setup, &[512; 8], Some((0.05, -0.02, [4095.0; 4])));
        let clearance: Vec<f64> = p
            .arrows
            .iter()
            .map(|a| a.start[2] - terrain.height(a.start[0], a.start[1]))
            .collect();
        let lowest = clearance.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(lowest.abs() < 1e-9, "{clearance:?}");
        assert!(clearance.iter().all(|c| *c > -1e-9));
        // The arrows point along the slope's normal.
        let n = terrain.normal();
        let q = x_onto(n);
        let axis = rotate_q(q, [1.0, 0.0, 0.0]);
        assert!(close(axis, n), "{axis:?} {n:?}");
        // The slab's top face is the slope: its +z is the normal.
        let cube = &terrain.cubes([0.0, 0.0])[0];
        let top = rotate_q(cube.pose.unwrap().orientation.unwrap(), [0.0, 0.0, 1.0]);
        assert!(close(top, n), "{top:?} {n:?}");
    }

    #[test]
    fn body_rotation_matches_the_point_rotation() {
        let p = Pose::from_encoders(
            &SceneSetup::hardware(LegGeometry::prototype()),
            &[512; 8],
            Some((0.3, -0.2, [0.0; 4])),
        );
        let mut p = p;
        p.rpy[2] = 0.7;
        let v = [0.1, -0.2, 0.3];
        assert!(close(rotate_q(p.body_rotation(), v), rotate(p.rpy, v)));
    }

    fn rotate_q(q: Quaternion, v: [f64; 3]) -> [f64; 3] {
        let r = mul(
            mul(
                q,
                Quaternion {
                    x: v[0],
                    y: v[1],
                    z: v[2],
                    w: 0.0,
                },
            ),
            Quaternion {
                x: -q.x,
                y: -q.y,
                z: -q.z,
                w: q.w,
            },
        );
        [r.x, r.y, r.z]
    }
}
