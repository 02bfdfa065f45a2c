//! Physics invariants of the plant, checked against independent hand computations.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::f64::consts::FRAC_PI_2;

use landing_gear_hil::plant::{InitialState, Plant, PlantParams, Pulley, Rig, Terrain};
use nalgebra::{UnitQuaternion, Vector3};

const LANDING: [[f64; 2]; 4] = [
    [FRAC_PI_2, -FRAC_PI_2],
    [-FRAC_PI_2, FRAC_PI_2],
    [FRAC_PI_2, -FRAC_PI_2],
    [-FRAC_PI_2, FRAC_PI_2],
];

/// A stiff joint PD standing in for the servos.
fn pd(plant: &Plant, goal: &[[f64; 2]; 4], kp: f64, kd: f64) -> [[f64; 2]; 4] {
    let q = plant.joint_angles();
    let qd = plant.joint_rates();
    let mut tau = [[0.0; 2]; 4];
    for leg in 0..4 {
        for j in 0..2 {
            tau[leg][j] = kp * (goal[leg][j] - q[leg][j]) - kd * qd[leg][j];
        }
    }
    tau
}

fn landing_start(height: f64) -> InitialState {
    InitialState {
        position: Vector3::new(0.0, 0.0, height),
        joint_angles: LANDING,
        ..InitialState::default()
    }
}

#[test]
fn rest_on_flat_ground_shares_the_weight_and_sits_at_the_kinematic_height() {
    let p = PlantParams::thesis();
    let (l1, l2) = (p.legs.upper_length, p.legs.lower_length);
    let dz = p.body.hip_offset[2];
    let mut plant = Plant::new(
        &p,
        Terrain::flat(0.0),
        Rig::Free,
        &landing_start(dz + l2 + 0.005),
    )
    .unwrap();
    for _ in 0..5000 {
        let tau = pd(&plant, &LANDING, 200.0, 2.0);
        plant.step(&tau);
    }
    let m = 4.0 * (p.legs.upper_mass + p.legs.lower_mass) + p.body.mass;
    let w = m * p.gravity / 4.0;
    let fz = plant.foot_normal_forces();
    println!("forces {fz:?} expected {w}");
    for f in fz {
        assert!(
            (f - w).abs() < 0.02 * w,
            "normal force {f} vs m g / 4 = {w}"
        );
    }
    let t = plant.truth();
    // Hand kinematics: the foot of a left leg at hip + L1 u(th_h) + L2 u(th_h + th_k), u(phi) =
    // (0, sin phi, -cos phi); the body origin is D_z above the hip.
    let q = plant.joint_angles();
    let depth = l1 * q[0][0].cos() + l2 * (q[0][0] + q[0][1]).cos();
    let penetration = w / p.foot_contact.stiffness;
    let expected_origin = dz + depth - penetration;
    println!(
        "origin {} expected {expected_origin} (nominal {})",
        t.body_position[2],
        dz + l2 - penetration
    );
    assert!((t.body_position[2] - expected_origin).abs() < 5e-4);
    assert!((t.body_position[2] - (dz + l2 - penetration)).abs() < 2e-3);
    // CoM by hand for the landing pose: upper links horizontal at hip height, lower links
    // vertical with their centres L2/2 below the hips.
    let com_rel =
        (4.0 * p.legs.upper_mass * (-dz) + 4.0 * p.legs.lower_mass * (-dz - l2 / 2.0)) / m;
    println!(
        "com {} expected {}",
        t.com_position[2],
        dz + l2 - penetration + com_rel
    );
    assert!((t.com_position[2] - (dz + l2 - penetration + com_rel)).abs() < 2e-3);
    assert!(!t.crashed);
    // Level and still: the accelerometer reads +g along body z.
    let sf = plant.specific_force_body();
    assert!(
        (sf.z - p.gravity).abs() < 0.01 && sf.x.abs() < 0.01 && sf.y.abs() < 0.01,
        "{sf:?}"
    );
}

/// A copy of the thesis parameters with every dissipative term removed.
fn lossless() -> PlantParams {
    let mut p = PlantParams::thesis();
    p.foot_contact.damping = 0.0;
    p.foot_contact.tangential_damping = 0.0;
    p.body_contact.damping = 0.0;
    p.body_contact.mu = 0.0;
    p.legs.joint_damping = 0.0;
    p.legs.stop_damping = 0.0;
    p
}

fn energy_drift(p: &PlantParams, steps: usize) -> (f64, f64, f64) {
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 0.4),
        orientation: UnitQuaternion::from_euler_angles(0.05, -0.03, 0.0),
        angular_velocity: Vector3::new(0.3, -0.2, 0.1),
        joint_angles: LANDING,
        ..InitialState::default()
    };
    let mut plant = Plant::new(p, Terrain::flat(0.0), Rig::Free, &start).unwrap();
    let e0 = plant.mechanical_energy();
    let (mut e_max, mut e_min) = (e0, e0);
    let mut touched = false;
    for _ in 0..steps {
        plant.step(&[[0.0; 2]; 4]);
        let e = plant.mechanical_energy();
        e_max = e_max.max(e);
        e_min = e_min.min(e);
        touched |= plant.foot_in_contact().iter().any(|c| *c);
    }
    assert!(touched);
    (e0, e_max, e_min)
}

#[test]
fn without_actuation_or_damping_energy_does_not_grow() {
    // Frictionless: every force is conservative, so only integration error may change the energy.
    let mut p = lossless();
    p.foot_contact.mu_static = 0.0;
    p.foot_contact.mu_dynamic = 0.0;
    let (e0, e_max, e_min) = energy_drift(&p, 3000);
    println!("frictionless: E0 {e0:.5} max {e_max:.5} min {e_min:.5}");
    assert!(e_max - e0 < 2.5e-3 * e0, "energy grew from {e0} to {e_max}");
    // With stick/slip friction (no tangential damping): slipping can only take energy out.
    let (e0, e_max, e_min) = energy_drift(&lossless(), 3000);
    println!("friction: E0 {e0:.5} max {e_max:.5} min {e_min:.5}");
    assert!(e_max - e0 < 2.5e-3 * e0, "energy grew from {e0} to {e_max}");
}

/// Lower the gear with the pulley onto `terrain` while the joints hold the landing pose.
fn lower_onto(p: &PlantParams, terrain: Terrain, start_height: f64, seconds: f64) -> Plant {
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, terrain.height(0.0, 0.0) + start_height),
        velocity: Vector3::new(0.0, 0.0, -0.1),
        joint_angles: LANDING,
        ..InitialState::default()
    };
    let rig = Rig::Pulley(Pulley::new(2.5, -0.1, p.body.size[2]));
    let mut plant = Plant::new(p, terrain, rig, &start).unwrap();
    let steps = (seconds / plant.dt()) as usize;
    for _ in 0..steps {
        let tau = pd(&plant, &LANDING, 200.0, 2.0);
        plant.step(&tau);
    }
    plant
}

fn slope20() -> Terrain {
    // 20 degrees, steepest ascent 10 degrees off the body's lateral (+y) axis.
    Terrain::slope(20f64.to_radians(), 100f64.to_radians(), 0.0)
}

/// Tilt beyond the slope explained by the contact compliance alone: the downhill feet sink
/// deeper (f / k) than the uphill ones across the lateral foot spacing.
fn compliance_tilt(p: &PlantParams, f: &[f64; 4]) -> f64 {
    let spacing = 2.0 * (p.body.hip_offset[1] + p.legs.upper_length);
    let (uphill, downhill) = ((f[0] + f[2]) / 2.0, (f[1] + f[3]) / 2.0);
    ((downhill - uphill) / p.foot_contact.stiffness / spacing).atan()
}

#[test]
fn lowered_onto_a_20_degree_slope_the_gear_tilts_as_the_slope() {
    // A contact ten times stiffer than Table 5-4 (same damping ratio): the rigid-ground case the
    // +-1 degree criterion and the MuJoCo figure (0.4 degrees) refer to.
    let mut stiff = PlantParams::thesis();
    stiff.foot_contact.stiffness *= 10.0;
    stiff.foot_contact.damping *= 10f64.sqrt();
    stiff.foot_contact.tangential_stiffness *= 10.0;
    stiff.foot_contact.tangential_damping *= 10f64.sqrt();
    let t = lower_onto(&stiff, slope20(), 0.45, 8.0).truth();
    println!("stiff contact: tilt {:.3} deg (roll {:.3}, pitch {:.3}), normal forces {:?}, max slip {:?}",
        t.tilt.to_degrees(), t.roll.to_degrees(), t.pitch.to_degrees(), t.foot_normal_force, t.max_slip);
    assert_eq!(t.rope_tension, 0.0, "rope still carrying");
    assert!(t.foot_in_contact.iter().all(|c| *c));
    assert!(!t.crashed);
    assert!(
        (t.tilt.to_degrees() - 20.0).abs() < 1.0,
        "tilt {} deg",
        t.tilt.to_degrees()
    );

    // Table 5-4 contact (k = 900 N/m): the downhill feet sink deeper; the tilt beyond 20 degrees
    // is what that differential penetration predicts.
    let p = PlantParams::thesis();
    let t = lower_onto(&p, slope20(), 0.45, 8.0).truth();
    let extra = compliance_tilt(&p, &t.foot_normal_force).to_degrees();
    println!(
        "thesis contact: tilt {:.3} deg, predicted 20 + {extra:.3}, normal forces {:?}",
        t.tilt.to_degrees(),
        t.foot_normal_force
    );
    assert_eq!(t.rope_tension, 0.0);
    assert!(t.foot_in_contact.iter().all(|c| *c) && !t.crashed);
    assert!(
        (t.tilt.to_degrees() - 20.0 - extra).abs() < 0.3,
        "tilt {} deg",
        t.tilt.to_degrees()
    );
    // Friction holds on 20 degrees (mu_s = 0.8 > tan 20): the feet barely creep.
    assert!(
        t.max_slip.iter().all(|s| *s < 0.03),
        "slip {:?}",
        t.max_slip
    );
}

fn flying(p: &PlantParams, rates: [[f64; 2]; 4]) -> Plant {
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 50.0),
        orientation: UnitQuaternion::from_euler_angles(0.1, -0.05, 0.3),
        velocity: Vector3::new(0.2, -0.1, 0.5),
        angular_velocity: Vector3::new(0.5, -0.3, 0.2),
        joint_angles: LANDING,
        joint_rates: rates,
    };
    Plant::new(p, Terrain::flat(0.0), Rig::Free, &start).unwrap()
}

#[test]
fn hip_torques_react_on_the_body_and_the_com_falls_freely() {
    // In flight only gravity acts: the CoM follows the free-fall parabola (eq. 3.32) and the
    // angular momentum about the CoM is conserved whatever the joints do, so the body must turn
    // against a driven leg.
    let p = PlantParams::thesis();
    let mut plant = flying(&p, [[0.0; 2]; 4]);
    let (c0, v0, h0) = (
        plant.com_position(),
        plant.com_velocity(),
        plant.angular_momentum(),
    );
    let w0 = plant.angular_velocity_body();
    // Small enough that no joint reaches its end stop within the run.
    let tau = [[0.06, -0.03], [0.02, 0.04], [0.05, 0.0], [-0.04, 0.03]];
    let steps = 300;
    for _ in 0..steps {
        plant.step(&tau);
    }
    let t = steps as f64 * plant.dt();
    let expected = c0 + v0 * t + Vector3::new(0.0, 0.0, -0.5 * p.gravity * t * t);
    let h = plant.angular_momentum();
    println!(
        "com error {:.2e} m, angular momentum {h:?} vs {h0:?}, body rate {:?} -> {:?}",
        (plant.com_position() - expected).norm(),
        w0,
        plant.angular_velocity_body()
    );
    let stop = p.legs.stop_angle;
    assert!(plant
        .joint_angles()
        .iter()
        .flatten()
        .all(|q| q.abs() < stop));
    assert!((plant.com_position() - expected).norm() < 1e-9);
    assert!((h - h0).norm() < 1e-9 * h0.norm().max(1.0));
    // The net hip torque about body +x is +0.09 N m on the legs: the body turns the other way.
    assert!(plant.angular_velocity_body().x < w0.x - 0.1);
}

fn final_joint_angle(p: &PlantParams, dt: f64) -> f64 {
    let mut p = p.clone();
    p.dt = dt;
    // Rates small enough that no joint reaches its end stop (a kink in the force).
    let mut plant = flying(&p, [[1.0, -0.5], [0.5, 1.0], [-0.5, 0.5], [0.3, -0.8]]);
    let steps = (0.4 / dt).round() as usize;
    for _ in 0..steps {
        plant.step(&[[0.02, -0.01], [0.0, 0.01], [0.01, 0.01], [-0.02, 0.0]]);
    }
    assert!(plant
        .joint_angles()
        .iter()
        .flatten()
        .all(|q| q.abs() < p.legs.stop_angle));
    plant.joint_angles()[0][1] + plant.roll_pitch_yaw().0
}

#[test]
fn integrators_converge_at_their_order() {
    // Richardson ratio (x(h) - x(h/2)) / (x(h/2) - x(h/4)) is 2^order for a smooth problem
    // (legs swinging and body tumbling in flight, fully coupled).
    let mut p = PlantParams::thesis();
    for (integrator, order) in [
        (landing_gear_hil::plant::Integrator::Rk4, 4.0),
        (landing_gear_hil::plant::Integrator::SemiImplicitEuler, 1.0),
        (landing_gear_hil::plant::Integrator::Leapfrog, 2.0),
    ] {
        p.integrator = integrator;
        let h = if order > 2.0 { 0.004 } else { 0.001 };
        let (a, b, c) = (
            final_joint_angle(&p, h),
            final_joint_angle(&p, h / 2.0),
            final_joint_angle(&p, h / 4.0),
        );
        let ratio = (a - b) / (b - c);
        println!(
            "{integrator:?}: {a} {b} {c} ratio {ratio:.2} (expected {})",
            2f64.powf(order)
        );
        assert!(
            (ratio.log2() - order).abs() < 0.35,
            "{integrator:?} ratio {ratio}"
        );
    }
}

#[test]
fn composite_inertia_matches_a_hand_computation() {
    // Landing pose, Appendix B style: body box, upper links horizontal (rods along y) at hip
    // height, lower links vertical (rods along z) below the knees; parallel axes about the CoM.
    let p = PlantParams::thesis();
    let (l1, l2, t) = (
        p.legs.upper_length,
        p.legs.lower_length,
        p.legs.link_thickness,
    );
    let (mu, ml, mb) = (p.legs.upper_mass, p.legs.lower_mass, p.body.mass);
    let [dx, dy, dz] = p.body.hip_offset;
    let m = mb + 4.0 * (mu + ml);
    let mut bodies: Vec<(f64, [f64; 3], [f64; 3])> = vec![(
        mb,
        [0.0; 3],
        [
            mb * (0.1f64.powi(2) + 0.2f64.powi(2)) / 12.0,
            mb * (0.2f64.powi(2) + 0.2f64.powi(2)) / 12.0,
            mb * (0.2f64.powi(2) + 0.1f64.powi(2)) / 12.0,
        ],
    )];
    for sx in [1.0, -1.0] {
        for sy in [1.0, -1.0] {
            let rod = |m: f64, l: f64| m * (t * t + l * l) / 12.0;
            let axial = |m: f64| m * 2.0 * t * t / 12.0;
            bodies.push((
                mu,
                [sx * dx, sy * (dy + l1 / 2.0), -dz],
                [rod(mu, l1), axial(mu), rod(mu, l1)],
            ));
            bodies.push((
                ml,
                [sx * dx, sy * (dy + l1), -dz - l2 / 2.0],
                [rod(ml, l2), rod(ml, l2), axial(ml)],
            ));
        }
    }
    let zc: f64 = bodies.iter().map(|(m, c, _)| m * c[2]).sum::<f64>() / m;
    let mut hand = [[0.0; 3]; 3];
    for (mi, c, i) in &bodies {
        let d = [c[0], c[1], c[2] - zc];
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        for r in 0..3 {
            for col in 0..3 {
                let own = if r == col { i[r] } else { 0.0 };
                let delta = if r == col { 1.0 } else { 0.0 };
                hand[r][col] += own + mi * (d2 * delta - d[r] * d[col]);
            }
        }
    }
    let computed = Plant::composite_inertia_at(&p, &LANDING);
    println!("hand {hand:?}\ncomputed {computed}");
    for r in 0..3 {
        for c in 0..3 {
            assert!((computed[(r, c)] - hand[r][c]).abs() < 1e-12, "I[{r}][{c}]");
        }
    }
    // And the plant uses the inertia of the pose it is in.
    let plant = Plant::new(&p, Terrain::flat(0.0), Rig::Free, &landing_start(1.0)).unwrap();
    assert!((plant.composite_inertia() - computed).norm() < 1e-15);
}

#[test]
fn contact_never_pulls_and_builds_up_continuously() {
    let p = PlantParams::thesis();
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 0.3),
        velocity: Vector3::new(0.0, 0.0, -0.1),
        joint_angles: LANDING,
        ..InitialState::default()
    };
    let rig = Rig::Pulley(Pulley::new(2.5, -0.1, p.body.size[2]));
    let mut plant = Plant::new(&p, Terrain::flat(0.0), rig, &start).unwrap();
    let mut previous = [0.0; 4];
    let mut touchdowns = 0;
    let mut max_jump: f64 = 0.0;
    for _ in 0..4000 {
        let tau = pd(&plant, &LANDING, 50.0, 0.5);
        let was = plant.foot_in_contact();
        plant.step(&tau);
        let f = plant.foot_normal_forces();
        let world = plant.foot_forces_world();
        for leg in 0..4 {
            assert!(f[leg] >= 0.0, "pulling normal force {}", f[leg]);
            if !plant.foot_in_contact()[leg] {
                assert_eq!(f[leg], 0.0);
                assert_eq!(world[leg], Vector3::zeros());
            } else {
                assert!(world[leg].z >= 0.0);
            }
            if plant.foot_in_contact()[leg] && !was[leg] {
                touchdowns += 1;
                // At 0.1 m/s the first step below the surface is < 0.1 mm deep.
                assert!(f[leg] < 0.2, "force jump at touchdown: {}", f[leg]);
            }
            max_jump = max_jump.max((f[leg] - previous[leg]).abs());
        }
        previous = f;
    }
    println!(
        "touchdowns {touchdowns}, largest step-to-step change {max_jump:.3} N, final {previous:?}"
    );
    assert!(touchdowns >= 4);
    assert!(
        max_jump < 0.5,
        "normal force jumped by {max_jump} N in one step"
    );
}

#[test]
fn free_fall_is_exact_and_the_accelerometer_reads_zero() {
    let p = PlantParams::thesis();
    let mut plant = Plant::new(&p, Terrain::flat(0.0), Rig::Free, &landing_start(10.0)).unwrap();
    for _ in 0..1000 {
        plant.step(&[[0.0; 2]; 4]);
    }
    let z = plant.body_position().z;
    assert!((z - (10.0 - 0.5 * p.gravity)).abs() < 1e-9, "z {z}");
    assert!(plant.specific_force_body().norm() < 1e-9);
}

/// Eq. 3.55 with C = 20 N s/m at -0.1 m/s, a 2 s fade, lift at most 1.5 m g, no attitude hold.
fn thrust_rig() -> Rig {
    Rig::Thrust(landing_gear_hil::plant::Thrust {
        gain: 20.0,
        descent_rate: -0.1,
        release_time: 2.0,
        max_lift_ratio: 1.5,
        hold: None,
    })
}

#[test]
fn thrust_holds_the_descent_rate_then_fades_after_touchdown() {
    let p = PlantParams::thesis();
    let rig = thrust_rig();
    let mut plant = Plant::new(&p, Terrain::flat(0.0), rig, &landing_start(0.5)).unwrap();
    let mut first_contact = None;
    for i in 0..8000 {
        let tau = pd(&plant, &LANDING, 50.0, 0.5);
        plant.step(&tau);
        if i == 2000 {
            // Eq. 3.55 steady state: lift = m g, CoM falling at the desired rate.
            let t = plant.truth();
            assert!(
                (t.com_velocity[2] + 0.1).abs() < 1e-3,
                "{}",
                t.com_velocity[2]
            );
            assert!((t.thrust - plant.total_mass() * p.gravity).abs() < 0.05);
        }
        if first_contact.is_none() && plant.foot_in_contact().iter().any(|c| *c) {
            first_contact = Some(plant.time());
        }
    }
    let t = plant.truth();
    println!(
        "touchdown at {first_contact:?}, final thrust {}, forces {:?}",
        t.thrust, t.foot_normal_force
    );
    assert!(first_contact.is_some());
    assert_eq!(t.thrust, 0.0);
    let total: f64 = t.foot_normal_force.iter().sum();
    assert!((total - plant.total_mass() * p.gravity).abs() < 0.05);
}

#[test]
fn thrust_lift_is_bounded_and_the_attitude_hold_has_limited_authority() {
    use landing_gear_hil::plant::AttitudeHold;
    let p = PlantParams::thesis();
    // Falling at 5 m/s the regulator asks for m g + 20 * 4.9 N: the bound keeps it at 1.5 m g.
    let rig = thrust_rig();
    let start = InitialState {
        velocity: Vector3::new(0.0, 0.0, -5.0),
        ..landing_start(5.0)
    };
    let mut plant = Plant::new(&p, Terrain::flat(0.0), rig, &start).unwrap();
    plant.step(&[[0.0; 2]; 4]);
    let weight = plant.total_mass() * p.gravity;
    assert!(
        (plant.truth().thrust - 1.5 * weight).abs() < 1e-9,
        "{}",
        plant.truth().thrust
    );
    // The hold's moment: PD inside its authority, saturated at lift x hub x sin(cyclic) beyond.
    let hold = AttitudeHold {
        kp: 30.0,
        kd: 3.0,
        hub_height: 0.3,
        max_cyclic_rad: 8f64.to_radians(),
    };
    let limit = weight * 0.3 * 8f64.to_radians().sin();
    let small = hold.moment(0.01, -0.02, &Vector3::zeros(), weight);
    assert!((small.x + 0.3).abs() < 1e-12 && (small.y - 0.6).abs() < 1e-12 && small.z == 0.0);
    let big = hold.moment(0.5, -0.5, &Vector3::new(1.0, 0.0, 0.0), weight);
    assert!((big.x + limit).abs() < 1e-12 && (big.y - limit).abs() < 1e-12);
    // No lift, no authority.
    assert_eq!(
        hold.moment(0.5, 0.5, &Vector3::zeros(), 0.0),
        Vector3::zeros()
    );
}

#[test]
fn range_along_the_body_axis_is_the_geometric_distance() {
    let p = PlantParams::thesis();
    let bottom = Vector3::new(0.0, 0.0, -0.1);
    // Flat ground, body rolled by 15 degrees at 0.6 m: the ray from the bottom centre travels
    // (height of that point) / cos(15 deg).
    let roll = 15f64.to_radians();
    let start = InitialState {
        position: Vector3::new(0.3, -0.2, 0.6),
        orientation: UnitQuaternion::from_euler_angles(roll, 0.0, 0.4),
        ..InitialState::default()
    };
    let plant = Plant::new(&p, Terrain::flat(0.05), Rig::Free, &start).unwrap();
    let origin_z = 0.6 - 0.1 * roll.cos();
    let r = plant.range_along_body_axis(bottom).unwrap();
    assert!((r - (origin_z - 0.05) / roll.cos()).abs() < 1e-12, "{r}");
    // Level body over a 20 degree slope rising along +y: vertical ray, hits at height y tan 20.
    let start = InitialState {
        position: Vector3::new(0.0, 0.5, 1.0),
        ..InitialState::default()
    };
    let slope = Terrain::slope(20f64.to_radians(), 90f64.to_radians(), 0.0);
    let plant = Plant::new(&p, slope, Rig::Free, &start).unwrap();
    let r = plant.range_along_body_axis(bottom).unwrap();
    assert!(
        (r - (0.9 - 0.5 * 20f64.to_radians().tan())).abs() < 1e-12,
        "{r}"
    );
    // Upside down over flat ground: the ray points at the sky.
    let start = InitialState {
        orientation: UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        ..InitialState::default()
    };
    let plant = Plant::new(&p, Terrain::flat(0.0), Rig::Free, &start).unwrap();
    assert_eq!(plant.range_along_body_axis(bottom), None);
}

#[test]
fn legs_set_to_the_levels_of_steps12_land_level_on_them() {
    use landing_gear_hil::plant::kinematics::leg_ik;
    use landing_gear_hil::scenario::Scenario;
    // Each leg extended (firmware IK) to reach the level below its foot: LF 0.00, RF 0.12,
    // LB 0.03, RB 0.07 m. The gear must then come to rest level, on all four feet.
    let scenario = Scenario::builtin("steps12").unwrap();
    let p = scenario.plant_params().unwrap();
    let terrain = scenario.terrain().unwrap();
    let (l1, l2, dz) = (
        p.legs.upper_length,
        p.legs.lower_length,
        p.body.hip_offset[2],
    );
    let hip_height = 0.155 + 0.0;
    let levels = [0.0, 0.12, 0.03, 0.07];
    let mut pose = [[0.0; 2]; 4];
    for leg in 0..4 {
        let x = if leg % 2 == 0 { -l1 } else { l1 };
        pose[leg] = leg_ik(leg, l1, l2, x, -(hip_height - levels[leg])).unwrap();
    }
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, hip_height + dz + 0.25),
        velocity: Vector3::new(0.0, 0.0, -0.1),
        joint_angles: pose,
        ..InitialState::default()
    };
    let rig = Rig::Pulley(Pulley::new(2.5, -0.1, p.body.size[2]));
    let mut plant = Plant::new(&p, terrain, rig, &start).unwrap();
    for _ in 0..8000 {
        let tau = pd(&plant, &pose, 200.0, 2.0);
        plant.step(&tau);
    }
    let t = plant.truth();
    println!(
        "steps: tilt {:.3} deg, forces {:?}, feet {:?}",
        t.tilt.to_degrees(),
        t.foot_normal_force,
        t.feet_world
    );
    assert!(!t.crashed, "body touched the steps");
    assert_eq!(t.rope_tension, 0.0);
    assert!(t.foot_in_contact.iter().all(|c| *c));
    assert!(t.tilt.to_degrees() < 1.0, "tilt {}", t.tilt.to_degrees());
    let total: f64 = t.foot_normal_force.iter().sum();
    assert!((total - plant.total_mass() * p.gravity).abs() < 0.01 * plant.total_mass() * p.gravity);
    for (leg, foot) in t.feet_world.iter().enumerate() {
        assert!(
            (plant.terrain().height(foot[0], foot[1]) - levels[leg]).abs() < 1e-12,
            "foot {leg} off its level"
        );
        assert!(
            (foot[2] - levels[leg]).abs() < 0.02,
            "foot {foot:?} vs level {}",
            levels[leg]
        );
    }
}
