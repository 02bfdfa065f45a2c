//! Leg kinematics in the servo angle convention (docs/CONVENTIONS.md, thesis eq. 3.48 and App. C).
//!
//! Every joint turns about the body +x axis; a joint angle is the servo's eq. 4.7 angle, measured
//! from the downward vertical. A link at absolute angle phi points along (0, sin phi, -cos phi) in
//! the body frame, so the foot relative to the hip is
//! `L1 u(th_h) + L2 u(th_h + th_k)`, which in the firmware's leg plane (x to the body's right,
//! y up) reads `x = -(L1 sin th_h + L2 sin(th_h + th_k))`, `y = -(L1 cos th_h + L2 cos(th_h + th_k))`.
//! The thesis' own leg angles (eq. 3.41-3.49, measured from body +y) are q_h = th_h - pi/2 and
//! q_k = th_k.

use std::f64::consts::FRAC_PI_2;

use nalgebra::Vector3;

/// Number of legs.
pub const LEGS: usize = 4;

/// Whether leg `leg` (0 LF, 1 RF, 2 LB, 3 RB) is on the left side.
pub fn is_left(leg: usize) -> bool {
    leg.is_multiple_of(2)
}

/// Whether leg `leg` is at the front.
pub fn is_front(leg: usize) -> bool {
    leg < 2
}

/// Hip position in the body frame for hip offsets (D_x, D_y, D_z): (+-D_x, +-D_y, -D_z).
pub fn hip_position(hip_offset: &[f64; 3], leg: usize) -> Vector3<f64> {
    let sx = if is_front(leg) { 1.0 } else { -1.0 };
    let sy = if is_left(leg) { 1.0 } else { -1.0 };
    Vector3::new(sx * hip_offset[0], sy * hip_offset[1], -hip_offset[2])
}

/// Unit vector along a link at absolute angle `phi` (body frame).
pub fn link_direction(phi: f64) -> Vector3<f64> {
    let (s, c) = phi.sin_cos();
    Vector3::new(0.0, s, -c)
}

/// Derivative of [`link_direction`] with respect to `phi`: x-hat cross u(phi).
pub fn link_direction_derivative(phi: f64) -> Vector3<f64> {
    let (s, c) = phi.sin_cos();
    Vector3::new(0.0, c, s)
}

/// Foot position relative to the hip in the body frame for joint angles `q` = [hip, knee].
pub fn foot_from_hip(l1: f64, l2: f64, q: [f64; 2]) -> Vector3<f64> {
    link_direction(q[0]) * l1 + link_direction(q[0] + q[1]) * l2
}

/// Foot in the firmware's leg plane (x to the body's right, y up) for joint angles `q`.
pub fn foot_in_leg_plane(l1: f64, l2: f64, q: [f64; 2]) -> (f64, f64) {
    let f = foot_from_hip(l1, l2, q);
    (-f.y, f.z)
}

/// Foot Jacobian d(foot from hip)/d(q) in the body frame: columns for hip and knee (eq. 3.49).
pub fn foot_jacobian(l1: f64, l2: f64, q: [f64; 2]) -> [Vector3<f64>; 2] {
    let d2 = link_direction_derivative(q[0] + q[1]) * l2;
    [link_direction_derivative(q[0]) * l1 + d2, d2]
}

/// Firmware inverse kinematics (App. C goalAngles) for a foot at (x, y) in the leg plane.
/// `None` when the point is out of reach.
pub fn leg_ik(leg: usize, l1: f64, l2: f64, x: f64, y: f64) -> Option<[f64; 2]> {
    let r2 = x * x + y * y;
    let r = r2.sqrt();
    if r.is_nan() || r <= 0.0 || y == 0.0 {
        return None;
    }
    let a = (l1 * l1 - l2 * l2 + r2) / (2.0 * l1 * r);
    let b = (l1 * l1 + l2 * l2 - r2) / (2.0 * l1 * l2);
    if a.abs() > 1.0 || b.abs() > 1.0 {
        return None;
    }
    let base = (x / y).atan();
    if is_left(leg) {
        Some([a.acos() + base, b.acos() - std::f64::consts::PI])
    } else {
        Some([-a.acos() + base, std::f64::consts::PI - b.acos()])
    }
}

/// The landing pose: upper links horizontal and outward, lower links vertical
/// (left hip +pi/2, knee -pi/2; right hip -pi/2, knee +pi/2).
pub fn landing_pose() -> [[f64; 2]; LEGS] {
    let left = [FRAC_PI_2, -FRAC_PI_2];
    let right = [-FRAC_PI_2, FRAC_PI_2];
    [left, right, left, right]
}

/// The firmware's flight pose: feet at x = -+0.067 m, y = Y_min = -0.035 m (App. C), or the
/// landing pose if the links cannot reach it.
pub fn flight_pose(l1: f64, l2: f64) -> [[f64; 2]; LEGS] {
    let mut pose = landing_pose();
    for (leg, q) in pose.iter_mut().enumerate() {
        let x = if is_left(leg) { -0.067 } else { 0.067 };
        if let Some(sol) = leg_ik(leg, l1, l2, x, -0.035) {
            *q = sol;
        }
    }
    pose
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn landing_pose_matches_conventions() {
        let pose = landing_pose();
        let (x, y) = foot_in_leg_plane(0.0935, 0.1045, pose[0]);
        assert!((x + 0.0935).abs() < 1e-12 && (y + 0.1045).abs() < 1e-12);
        let (x, y) = foot_in_leg_plane(0.0935, 0.1045, pose[1]);
        assert!((x - 0.0935).abs() < 1e-12 && (y + 0.1045).abs() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_difference() {
        let q = [0.7, -1.1];
        let j = foot_jacobian(0.1, 0.12, q);
        let h = 1e-6;
        for k in 0..2 {
            let mut qp = q;
            let mut qm = q;
            qp[k] += h;
            qm[k] -= h;
            let fd = (foot_from_hip(0.1, 0.12, qp) - foot_from_hip(0.1, 0.12, qm)) / (2.0 * h);
            assert!((fd - j[k]).norm() < 1e-8);
        }
    }
}
