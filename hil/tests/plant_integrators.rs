//! The leapfrog integrator against the RK4 reference at the plant's 1 ms step: energy through a
//! violent undamped drop (legs flopping into their end stops, feet bouncing) and the state of the
//! gear standing on the 20 degree slope. The landings with the controllers are compared in
//! `tests/plant_integrators.rs` at the workspace root.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use landing_gear_hil::plant::kinematics::landing_pose;
use landing_gear_hil::plant::{InitialState, Integrator, Plant, PlantParams, Pulley, Rig, Terrain};
use nalgebra::{UnitQuaternion, Vector3};

/// The thesis parameters with every dissipative term removed.
fn lossless(integrator: Integrator) -> PlantParams {
    let mut p = PlantParams::thesis();
    p.integrator = integrator;
    p.foot_contact.damping = 0.0;
    p.foot_contact.tangential_damping = 0.0;
    p.body_contact.damping = 0.0;
    p.body_contact.mu = 0.0;
    p.legs.joint_damping = 0.0;
    p.legs.stop_damping = 0.0;
    p
}

/// Largest relative energy gain over 3 s of an unactuated drop from 0.4 m, tumbling.
fn energy_gain(p: &PlantParams) -> f64 {
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 0.4),
        orientation: UnitQuaternion::from_euler_angles(0.05, -0.03, 0.0),
        angular_velocity: Vector3::new(0.3, -0.2, 0.1),
        joint_angles: landing_pose(),
        ..InitialState::default()
    };
    let mut plant = Plant::new(p, Terrain::flat(0.0), Rig::Free, &start).unwrap();
    let e0 = plant.mechanical_energy();
    let mut e_max = e0;
    let (mut touched, mut at_stop) = (false, false);
    for _ in 0..3000 {
        plant.step(&[[0.0; 2]; 4]);
        e_max = e_max.max(plant.mechanical_energy());
        touched |= plant.foot_in_contact().iter().any(|c| *c);
        at_stop |= plant
            .joint_angles()
            .iter()
            .flatten()
            .any(|q| q.abs() > p.legs.stop_angle);
    }
    assert!(
        touched && at_stop,
        "the drop must exercise contact and end stops"
    );
    (e_max - e0) / e0
}

#[test]
fn undamped_energy_gain_is_within_the_rk4_reference_bound() {
    // 0.11 %: what RK4 at 1 ms gains here (0.108 %), the accuracy the fast integrator must keep.
    for integrator in [Integrator::Rk4, Integrator::Leapfrog] {
        let mut p = lossless(integrator);
        p.foot_contact.mu_static = 0.0;
        p.foot_contact.mu_dynamic = 0.0;
        let frictionless = energy_gain(&p);
        let with_friction = energy_gain(&lossless(integrator));
        println!(
            "{integrator:?}: energy gain {:.4} % frictionless, {:.4} % with stick/slip",
            100.0 * frictionless,
            100.0 * with_friction
        );
        assert!(frictionless < 1.1e-3, "{integrator:?}: {frictionless}");
        assert!(with_friction < 1.1e-3, "{integrator:?}: {with_friction}");
    }
    // Leapfrog sub-steps the step in which the box is about to touch, not only those after it:
    // 0.032 % here, 0.107 % when the step it entered in had only the foot-contact sub-steps.
    let mut p = lossless(Integrator::Leapfrog);
    p.foot_contact.mu_static = 0.0;
    p.foot_contact.mu_dynamic = 0.0;
    let gain = energy_gain(&p);
    assert!(gain < 5e-4, "leapfrog, frictionless: {gain}");
    // The first-order scheme does not keep it (about 5 %): the bound can fail.
    let mut p = lossless(Integrator::SemiImplicitEuler);
    p.foot_contact.mu_static = 0.0;
    p.foot_contact.mu_dynamic = 0.0;
    assert!(energy_gain(&p) > 1.1e-3);
}

/// Lowered by the pulley onto the 20 degree slope with the joints held, then 3 s standing.
fn standing(integrator: Integrator) -> Plant {
    let mut params = PlantParams::thesis();
    params.integrator = integrator;
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 0.3),
        velocity: Vector3::new(0.0, 0.0, -0.1),
        joint_angles: landing_pose(),
        ..InitialState::default()
    };
    let terrain = Terrain::slope(20f64.to_radians(), 100f64.to_radians(), 0.0);
    let rig = Rig::Pulley(Pulley::new(2.5, -0.1, params.body.size[2]));
    let mut plant = Plant::new(&params, terrain, rig, &start).unwrap();
    for _ in 0..7000 {
        let (q, qd) = (plant.joint_angles(), plant.joint_rates());
        let tau: [[f64; 2]; 4] = std::array::from_fn(|leg| {
            std::array::from_fn(|j| 50.0 * (landing_pose()[leg][j] - q[leg][j]) - 0.5 * qd[leg][j])
        });
        plant.step(&tau);
    }
    plant
}

#[test]
fn standing_on_the_slope_matches_rk4() {
    let (r, l) = (
        standing(Integrator::Rk4).truth(),
        standing(Integrator::Leapfrog).truth(),
    );
    println!(
        "rk4 roll {:.4} pitch {:.4} deg, forces {:?}; leapfrog roll {:.4} pitch {:.4} deg, forces {:?}",
        r.roll.to_degrees(),
        r.pitch.to_degrees(),
        r.foot_normal_force,
        l.roll.to_degrees(),
        l.pitch.to_degrees(),
        l.foot_normal_force
    );
    assert!(r.foot_in_contact.iter().all(|c| *c) && l.foot_in_contact.iter().all(|c| *c));
    assert!((r.roll - l.roll).abs().to_degrees() < 0.05);
    assert!((r.pitch - l.pitch).abs().to_degrees() < 0.05);
    for (a, b) in r.foot_normal_force.iter().zip(&l.foot_normal_force) {
        assert!((a - b).abs() < 0.01 * a.abs().max(1.0), "{a} vs {b}");
    }
    for (a, b) in r.max_slip.iter().zip(&l.max_slip) {
        assert!((a - b).abs() < 1e-3, "slip {a} vs {b}");
    }
}
