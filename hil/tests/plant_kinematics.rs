//! The plant's forward kinematics against the firmware inverse kinematics of App. C, written out
//! here from docs/CONVENTIONS.md (the controller is not imported).
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::f64::consts::PI;

use landing_gear_hil::plant::{InitialState, Plant, PlantParams, Rig, Terrain};
use nalgebra::Vector3;

/// App. C goalAngles for a foot at (x, y) in the leg plane (x to the body's right, y up).
fn firmware_ik(left: bool, l1: f64, l2: f64, x: f64, y: f64) -> [f64; 2] {
    let r2 = x * x + y * y;
    let r = r2.sqrt();
    let a = ((l1 * l1 - l2 * l2 + r2) / (2.0 * l1 * r)).acos();
    let b = ((l1 * l1 + l2 * l2 - r2) / (2.0 * l1 * l2)).acos();
    if left {
        [a + (x / y).atan(), b - PI]
    } else {
        [-a + (x / y).atan(), PI - b]
    }
}

/// Thesis eq. 4.7: servo angle -> ticks.
fn ticks(angle: f64) -> i64 {
    (angle * 512.0 / 150.0 * 180.0 / PI + 512.0).round() as i64
}

fn plant_with(params: &PlantParams, q: [[f64; 2]; 4]) -> Plant {
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 5.0),
        joint_angles: q,
        ..InitialState::default()
    };
    Plant::new(params, Terrain::flat(0.0), Rig::Free, &start).unwrap()
}

#[test]
fn plant_feet_land_where_the_firmware_ik_aims() {
    for params in [PlantParams::thesis(), PlantParams::prototype()] {
        let (l1, l2) = (params.legs.upper_length, params.legs.lower_length);
        let [dx, dy, dz] = params.body.hip_offset;
        let mut checked = 0;
        // Firmware foot range: y in [-0.16, -0.035] m, lateral reach between flight and landing.
        for iy in 0..=10 {
            let y = -0.035 - 0.125 * iy as f64 / 10.0;
            for ix in 0..=10 {
                let reach = 0.03 + 0.08 * ix as f64 / 10.0;
                let r = (reach * reach + y * y).sqrt();
                if r >= l1 + l2 || r <= (l1 - l2).abs() {
                    continue;
                }
                let mut q = [[0.0; 2]; 4];
                let mut aim = [(0.0, 0.0); 4];
                for leg in 0..4 {
                    let left = leg % 2 == 0;
                    let x = if left { -reach } else { reach };
                    q[leg] = firmware_ik(left, l1, l2, x, y);
                    aim[leg] = (x, y);
                }
                let plant = plant_with(&params, q);
                // Reported joint angles are exactly the servo angles that were set.
                assert_eq!(plant.joint_angles(), q);
                let feet = plant.feet_world();
                for leg in 0..4 {
                    let hip = Vector3::new(
                        if leg < 2 { dx } else { -dx },
                        if leg % 2 == 0 { dy } else { -dy },
                        5.0 - dz,
                    );
                    // Leg plane -> body frame: body_y = -x, body_z = y.
                    let expected = hip + Vector3::new(0.0, -aim[leg].0, aim[leg].1);
                    assert!(
                        (feet[leg] - expected).norm() < 1e-12,
                        "leg {leg} at ({}, {}): {:?} vs {:?}",
                        aim[leg].0,
                        aim[leg].1,
                        feet[leg],
                        expected
                    );
                }
                checked += 1;
            }
        }
        assert!(checked > 80, "only {checked} poses");
    }
}

#[test]
fn landing_pose_ticks_and_foot_positions() {
    let p = PlantParams::thesis();
    let (l1, l2) = (p.legs.upper_length, p.legs.lower_length);
    let left = firmware_ik(true, l1, l2, -l1, -l2);
    let right = firmware_ik(false, l1, l2, l1, -l2);
    assert_eq!([ticks(left[0]), ticks(left[1])], [819, 205]);
    assert_eq!([ticks(right[0]), ticks(right[1])], [205, 819]);
    let plant = plant_with(&p, [left, right, left, right]);
    let feet = plant.feet_world();
    // Left front foot: L1 outward (+y) from the hip, L2 below it.
    let [dx, dy, dz] = p.body.hip_offset;
    assert!((feet[0] - Vector3::new(dx, dy + l1, 5.0 - dz - l2)).norm() < 1e-12);
    assert!((feet[3] - Vector3::new(-dx, -dy - l1, 5.0 - dz - l2)).norm() < 1e-12);
}
