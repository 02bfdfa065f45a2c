//! Physics invariants of the planar model (thesis Appendix A), each against an independent truth:
//! energy, free fall of the CoM, static equilibrium, symmetry, and the terms of A.3-A.6 that are
//! printed unambiguously; and the planar board: only servos 1-4 answer, no pulley rig.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use landing_gear_hil::plant::planar::PlanarPlant;
use landing_gear_hil::plant::{kinematics, InitialState, PlantParams, Rig, Terrain};
use nalgebra::{UnitQuaternion, Vector3};

fn params() -> PlantParams {
    PlantParams::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/plant/planar.toml"
    ))
    .unwrap()
}

fn initial(z: f64, roll: f64) -> InitialState {
    InitialState {
        position: Vector3::new(0.0, 0.0, z),
        orientation: UnitQuaternion::from_euler_angles(roll, 0.0, 0.0),
        ..InitialState::default()
    }
}

/// PD torques holding `pose` (a stiff servo stand-in, independent of the emulated AX-18A).
fn hold(plant: &PlanarPlant, pose: [[f64; 2]; 4]) -> [[f64; 2]; 4] {
    let (q, qd) = (plant.joint_angles(), plant.joint_rates());
    let mut t = [[0.0; 2]; 4];
    for leg in 0..2 {
        for j in 0..2 {
            t[leg][j] = 20.0 * (pose[leg][j] - q[leg][j]) - 0.5 * qd[leg][j];
        }
    }
    t
}

#[test]
fn undamped_flight_conserves_energy() {
    let mut p = params();
    p.legs.joint_damping = 0.0;
    p.legs.stop_damping = 0.0;
    let mut init = initial(5.0, 0.2);
    init.velocity = Vector3::new(0.0, 0.3, 1.0);
    init.angular_velocity = Vector3::new(2.0, 0.0, 0.0);
    // Rates that keep every joint inside its end stops (their penalty is not smooth).
    init.joint_rates = [[1.0, -1.5], [-0.8, 1.2], [0.0; 2], [0.0; 2]];
    let mut plant = PlanarPlant::new(&p, Terrain::flat(0.0), Rig::Free, &init).unwrap();
    let e0 = plant.mechanical_energy();
    let mut worst: f64 = 0.0;
    for _ in 0..500 {
        plant.step(&[[0.0; 2]; 4]);
        worst = worst.max((plant.mechanical_energy() - e0).abs());
    }
    assert!(!plant.truth().foot_in_contact.iter().any(|c| *c));
    // Kinetic energy is far from zero (links spinning), so 1e-6 relative is a real check.
    assert!(plant.kinetic_energy() > 1.0);
    assert!(worst / e0.abs() < 1e-6, "energy drift {worst} J of {e0} J");
}

#[test]
fn com_falls_at_g_and_keeps_horizontal_momentum() {
    let p = params();
    let mut init = initial(5.0, 0.1);
    init.velocity = Vector3::new(0.0, 0.4, 0.0);
    init.joint_rates = [[1.0, -1.0], [0.5, 1.5], [0.0; 2], [0.0; 2]];
    let mut plant = PlanarPlant::new(&p, Terrain::flat(0.0), Rig::Free, &init).unwrap();
    let c0 = plant.com_position();
    let v0 = plant.com_velocity();
    let n = 400;
    for _ in 0..n {
        plant.step(&[[0.03, -0.02], [0.01, 0.025], [0.0; 2], [0.0; 2]]);
    }
    let t = n as f64 * p.dt;
    let c = plant.com_position();
    let v = plant.com_velocity();
    // Internal torques cannot move the CoM: y uniform, z a parabola at g.
    assert!((c[0] - (c0[0] + v0[0] * t)).abs() < 1e-9, "y {}", c[0]);
    assert!((c[1] - (c0[1] + v0[1] * t - 0.5 * p.gravity * t * t)).abs() < 1e-9);
    assert!((v[0] - v0[0]).abs() < 1e-9);
    assert!((v[1] - (v0[1] - p.gravity * t)).abs() < 1e-9);
}

#[test]
fn standing_on_flat_ground_feet_carry_the_weight_equally() {
    let p = params();
    let pose = kinematics::landing_pose();
    let stand = p.body.hip_offset[2] + p.legs.lower_length;
    let mut plant = PlanarPlant::new(
        &p,
        Terrain::flat(0.0),
        Rig::Free,
        &initial(stand + 0.005, 0.0),
    )
    .unwrap();
    for _ in 0..4000 {
        let t = hold(&plant, pose);
        plant.step(&t);
    }
    let f = plant.foot_forces();
    let weight = plant.total_mass() * p.gravity;
    let sum = f[0][1] + f[1][1];
    assert!(
        (sum - weight).abs() < 1e-3 * weight,
        "{sum} N vs {weight} N"
    );
    assert!((f[0][1] - f[1][1]).abs() < 1e-6 * weight);
    // The compressed legs splay; friction holds the feet with equal and opposite forces.
    assert!(
        (f[0][0] + f[1][0]).abs() < 1e-6 * weight,
        "tangential {f:?}"
    );
    assert!(plant.truth().roll.abs() < 1e-9);
    assert!(!plant.truth().crashed);
}

#[test]
fn symmetric_landing_stays_at_zero_roll() {
    let p = params();
    let pose = kinematics::landing_pose();
    let mut init = initial(0.4, 0.0);
    init.velocity = Vector3::new(0.0, 0.0, -0.5);
    let mut plant = PlanarPlant::new(&p, Terrain::flat(0.0), Rig::Free, &init).unwrap();
    let mut touched = false;
    for _ in 0..2000 {
        let t = hold(&plant, pose);
        plant.step(&t);
        touched |= plant.truth().foot_in_contact.iter().any(|c| *c);
        assert!(plant.truth().roll.abs() < 1e-9);
        assert!(plant.com_position()[0].abs() < 1e-9);
    }
    assert!(touched);
}

#[test]
fn tilted_landing_on_a_step_rolls_away_from_the_high_foot() {
    // Right foot (world -y) over a 0.08 m step: it touches first and is pushed up while the
    // left side falls, so the roll (positive raises the left side) goes negative.
    let p = params();
    let pose = kinematics::landing_pose();
    let terrain = Terrain::multi_level(
        0.0,
        vec![landing_gear_hil::plant::Patch {
            x_min: -1.0,
            x_max: 1.0,
            y_min: -1.0,
            y_max: 0.0,
            height: 0.08,
        }],
    )
    .unwrap();
    let mut init = initial(0.35, 0.0);
    init.velocity = Vector3::new(0.0, 0.0, -0.3);
    let mut plant = PlanarPlant::new(&p, terrain, Rig::Free, &init).unwrap();
    let mut first = None;
    for _ in 0..600 {
        let t = hold(&plant, pose);
        plant.step(&t);
        let c = plant.truth().foot_in_contact;
        if first.is_none() && (c[0] || c[1]) {
            first = Some(c);
        }
    }
    assert_eq!(first, Some([false, true, false, false]));
    assert!(plant.truth().roll < -0.05, "roll {}", plant.truth().roll);
}

#[test]
fn mass_matrix_matches_appendix_a_terms() {
    let mut p = params();
    p.legs.armature = 0.0;
    p.body.rotor_mass = 0.0;
    let mut init = initial(1.0, 0.3);
    init.joint_angles = [[1.2, -0.7], [-0.9, 1.1], [0.0; 2], [0.0; 2]];
    let plant = PlanarPlant::new(&p, Terrain::flat(0.0), Rig::Free, &init).unwrap();
    let m = plant.mass_matrix();
    let (m_b, m_u, m_l) = (p.body.mass, p.legs.upper_mass, p.legs.lower_mass);
    let (l_u, l_l, t) = (
        p.legs.upper_length,
        p.legs.lower_length,
        p.legs.link_thickness,
    );
    let (l_cu, l_cl) = (l_u / 2.0, l_l / 2.0);
    let i_u = m_u * (l_u * l_u + t * t) / 12.0;
    let i_l = m_l * (l_l * l_l + t * t) / 12.0;
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    // A.3 / A.4: total mass on y and z, no y-z coupling.
    assert!(close(m[0][0], m_b + 2.0 * m_u + 2.0 * m_l));
    assert!(close(m[1][1], m_b + 2.0 * m_u + 2.0 * m_l));
    assert!(close(m[0][1], 0.0));
    for (leg, qk) in [(0usize, -0.7f64), (1, 1.1)] {
        let h = 3 + 2 * leg;
        // A.5: q̈1 coefficient of the hip equation, q̈2 coefficient (hip-knee coupling).
        let hip = i_u
            + i_l
            + m_l * (l_u * l_u + l_cl * l_cl + 2.0 * l_u * l_cl * qk.cos())
            + m_u * l_cu * l_cu;
        assert!(close(m[h][h], hip), "hip {} vs {hip}", m[h][h]);
        let hk = i_l + m_l * (l_cl * l_cl + l_u * l_cl * qk.cos());
        assert!(close(m[h][h + 1], hk));
        assert!(close(m[h + 1][h], hk));
        // A.6: q̈2 coefficient of the knee equation.
        assert!(close(m[h + 1][h + 1], i_l + m_l * l_cl * l_cl));
    }
    // Symmetric.
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            assert!(close(*v, m[j][i]));
        }
    }
}

#[test]
fn planar_board_answers_servos_1_to_4_only() {
    use landing_gear_hil::board::VirtualBoard;
    use landing_gear_hil::scenario::Scenario;
    use landing_gear_protocol::dxl::{InstructionPacket, StatusDecoder};
    use landing_gear_protocol::link::Arrangement;
    let scenario = Scenario::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/scenarios/planar_step8.toml"
    ))
    .unwrap();
    let mut b = VirtualBoard::new(&scenario, Arrangement::Split, 1).unwrap();
    assert!(b.plant().as_planar().is_some());
    for id in 1..=8u8 {
        b.handle_bus_bytes(&InstructionPacket::ping(id).unwrap().to_vec().unwrap());
        let mut out = Vec::new();
        while b.poll_bus_transmit(&mut out).is_some() {}
        let mut dec = StatusDecoder::new();
        dec.handle_bytes(&out);
        let answered = dec.poll().is_some_and(|s| s.id == id);
        assert_eq!(answered, id <= 4, "servo {id}");
    }
}

#[test]
fn planar_scenario_rejects_the_pulley() {
    use landing_gear_hil::scenario::Scenario;
    let src = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/scenarios/planar_step8.toml"
    ))
    .unwrap()
    .replacen("kind = \"thrust\"", "kind = \"pulley\"", 1)
    .replacen("attitude_hold = true\n", "", 1);
    let err = Scenario::from_toml_str(&src, "planar_step8.toml").unwrap_err();
    assert!(err.to_string().contains("rig.kind"), "{err}");
}
