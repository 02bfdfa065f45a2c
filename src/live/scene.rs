//! The live 3D scene from the encoders: frames and entities in Foxglove's schemas.
//!
//! Body FLU, hips at `(±D_x, ±D_y, -D_z)`, every joint about body +x, a link at absolute servo
//! angle φ along `(0, sin φ, -cos φ)` (docs/CONVENTIONS.md, sections 1-2). Yaw is not estimated:
//! `world -> body` carries the estimated roll and pitch (ZYX) and puts the lowest foot at world
//! z = 0, so the scene shows the leg shape and the tilt the controller sees, not the drift.

use foxglove::schemas::{
    ArrowPrimitive, Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3,
    Pose as FgPose, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};

use crate::controller::kinematics::{ticks_to_angle, LegGeometry};
use crate::record::LEG_NAMES;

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

/// Length of the FSR arrow at full scale (4095 counts), m.
const ARROW_FULL_SCALE_M: f64 = 0.2;
const FSR_FULL_SCALE: f64 = 4095.0;

/// One cycle's pose: joint angles, body points, attitude.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pose {
    /// Hip, knee and foot per leg, body frame, m.
    pub points: [[[f64; 3]; 3]; 4],
    /// Servo angles `[hip, knee]` per leg, rad.
    pub angles: [[f64; 2]; 4],
    pub l1: f64,
    pub l2: f64,
    pub roll: f64,
    pub pitch: f64,
    pub fsr: [f64; 4],
    /// Height of the body origin above the lowest foot, m.
    pub height: f64,
    pub hips: [[f64; 3]; 4],
}

fn hip(body: &BodyShape, leg: usize) -> [f64; 3] {
    let [dx, dy, dz] = body.hip_offset;
    let front = leg < 2;
    let left = leg % 2 == 0;
    [
        if front { dx } else { -dx },
        if left { dy } else { -dy },
        -dz,
    ]
}

/// Rotation body -> world, ZYX with yaw 0: `Ry(pitch) Rx(roll)`.
fn rotate(roll: f64, pitch: f64, v: [f64; 3]) -> [f64; 3] {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let y = cr * v[1] - sr * v[2];
    let z = sr * v[1] + cr * v[2];
    [cp * v[0] + sp * z, y, -sp * v[0] + cp * z]
}

fn quat_x(angle: f64) -> Quaternion {
    let (s, c) = (angle / 2.0).sin_cos();
    Quaternion {
        x: s,
        y: 0.0,
        z: 0.0,
        w: c,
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

fn stamp(host_ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (host_ns / 1_000_000_000) as u32,
        (host_ns % 1_000_000_000) as u32,
    ))
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

impl Pose {
    /// From present positions (ticks, servo order) and the last estimate (roll, pitch, FSR).
    pub fn from_encoders(
        geom: &LegGeometry,
        body: &BodyShape,
        present: &[u16; 8],
        estimate: Option<(f64, f64, [f64; 4])>,
    ) -> Self {
        let (roll, pitch, fsr) = estimate.unwrap_or((0.0, 0.0, [0.0; 4]));
        let hips: [[f64; 3]; 4] = std::array::from_fn(|leg| hip(body, leg));
        let angles: [[f64; 2]; 4] = std::array::from_fn(|leg| {
            [
                ticks_to_angle(present[2 * leg]),
                ticks_to_angle(present[2 * leg + 1]),
            ]
        });
        let points = std::array::from_fn(|leg| {
            let h = hips[leg];
            let [th, tk] = angles[leg];
            let k = [h[0], h[1] + geom.l1 * th.sin(), h[2] - geom.l1 * th.cos()];
            let f = [
                k[0],
                k[1] + geom.l2 * (th + tk).sin(),
                k[2] - geom.l2 * (th + tk).cos(),
            ];
            [h, k, f]
        });
        let lowest = (0..4)
            .map(|leg: usize| rotate(roll, pitch, points[leg][2])[2])
            .fold(f64::INFINITY, f64::min);
        Self {
            points,
            angles,
            l1: geom.l1,
            l2: geom.l2,
            roll,
            pitch,
            fsr,
            height: -lowest,
            hips,
        }
    }

    /// Hip-foot heights (positive down), m, as `/present` records them.
    pub fn hip_foot_m(&self) -> [f64; 4] {
        std::array::from_fn(|leg| self.points[leg][0][2] - self.points[leg][2][2])
    }

    fn body_rotation(&self) -> Quaternion {
        let (sr, cr) = (self.roll / 2.0).sin_cos();
        let (sp, cp) = (self.pitch / 2.0).sin_cos();
        // q = q_y(pitch) * q_x(roll)
        Quaternion {
            x: cp * sr,
            y: sp * cr,
            z: -sp * sr,
            w: cp * cr,
        }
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
            [0.0, 0.0, self.height],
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

    /// `/scene`: body box, legs, ground, FSR arrows.
    pub fn scene(&self, host_ns: u64, body: &BodyShape) -> SceneUpdate {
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
            size: Some(v3(body.size)),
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
        let mut ground = entity("world", "ground");
        ground.cubes.push(CubePrimitive {
            pose: Some(FgPose {
                position: Some(v3([0.0, 0.0, -0.005])),
                orientation: Some(quat_x(0.0)),
            }),
            size: Some(v3([0.6, 0.4, 0.01])),
            color: color(0.4, 0.4, 0.4, 0.5),
        });
        let mut forces = entity("world", "fsr");
        // +x (the arrow's axis) turned to world +z: -90 deg about y.
        let up = Quaternion {
            x: 0.0,
            y: -std::f64::consts::FRAC_1_SQRT_2,
            z: 0.0,
            w: std::f64::consts::FRAC_1_SQRT_2,
        };
        for leg in 0..4 {
            let f = rotate(self.roll, self.pitch, self.points[leg][2]);
            let len = (self.fsr[leg] / FSR_FULL_SCALE).clamp(0.0, 1.0) * ARROW_FULL_SCALE_M;
            forces.arrows.push(ArrowPrimitive {
                pose: Some(FgPose {
                    position: Some(v3([f[0], f[1], f[2] + self.height])),
                    orientation: Some(up),
                }),
                shaft_length: len,
                shaft_diameter: 0.01,
                head_length: 0.02,
                head_diameter: 0.02,
                color: color(0.9, 0.1, 0.1, 1.0),
            });
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities: vec![body_e, legs, ground, forces],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn landing_pose_puts_the_feet_under_the_knees_and_level_body_at_l2_plus_dz() {
        let g = LegGeometry::prototype();
        // Landing pose ticks (CONVENTIONS.md): left hip 819, left knee 205, right 205 / 819.
        let present = [819, 205, 205, 819, 819, 205, 205, 819];
        let p = Pose::from_encoders(&g, &PROTOTYPE_BODY, &present, None);
        for leg in 0..4 {
            let [h, k, f] = p.points[leg];
            let thigh = ((k[1] - h[1]).powi(2) + (k[2] - h[2]).powi(2)).sqrt();
            assert!((thigh - g.l1).abs() < 1e-9);
            // Upper link about horizontal, lower about vertical (tick rounding: < 0.2 deg).
            assert!((k[2] - h[2]).abs() < 1e-3, "{leg}: {k:?} {h:?}");
            assert!((f[1] - k[1]).abs() < 1e-3);
        }
        assert!((p.height - (g.l2 + PROTOTYPE_BODY.hip_offset[2])).abs() < 1e-3);
        assert_eq!(p.transforms(0).transforms.len(), 13);
    }
}
