//! Simulated seconds of the plant bench's state (the gear standing on the 20 degree slope, four
//! feet in contact, the joints held by a PD), for instruction counts under
//! `valgrind --tool=callgrind` (benches/run_plant.sh): `plant_seconds [leapfrog|rk4|semi_implicit_euler] [SECONDS]`.
//! Prints the integrator, the simulated seconds and the final body height.
#![allow(clippy::print_stdout)]

use std::process::ExitCode;

use landing_gear_hil::plant::kinematics::landing_pose;
use landing_gear_hil::plant::{InitialState, Integrator, Plant, PlantParams, Pulley, Rig, Terrain};
use nalgebra::Vector3;

fn hold(plant: &Plant) -> [[f64; 2]; 4] {
    let (q, qd) = (plant.joint_angles(), plant.joint_rates());
    std::array::from_fn(|leg| {
        std::array::from_fn(|j| 50.0 * (landing_pose()[leg][j] - q[leg][j]) - 0.5 * qd[leg][j])
    })
}

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    // Parsed as in a plant file (`integrator = "..."`), so the same source builds on older
    // trees that lack a variant (benches/run_plant.sh BASE=rev).
    let name = args.next().unwrap_or_else(|| "leapfrog".to_string());
    let integrator: Integrator = match toml::Value::String(name.clone()).try_into() {
        Ok(i) => i,
        Err(e) => {
            eprintln!("unknown integrator {name:?}: {e}");
            return ExitCode::from(2);
        }
    };
    let seconds: u32 = match args.next().map(|s| s.parse()) {
        None => 1,
        Some(Ok(n)) if (1..=3600).contains(&n) => n,
        Some(_) => {
            eprintln!("SECONDS must be an integer in 1..=3600");
            return ExitCode::from(2);
        }
    };
    let mut params = PlantParams::thesis();
    params.integrator = integrator;
    let terrain = Terrain::slope(20f64.to_radians(), 100f64.to_radians(), 0.0);
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 0.3),
        velocity: Vector3::new(0.0, 0.0, -0.1),
        joint_angles: landing_pose(),
        ..InitialState::default()
    };
    let rig = Rig::Pulley(Pulley::new(2.5, -0.1, params.body.size[2]));
    let mut plant = match Plant::new(&params, terrain, rig, &start) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    // Settle (4 s, as the criterion bench), then the measured seconds.
    for _ in 0..4000 + 1000 * seconds {
        let tau = hold(&plant);
        plant.step(&tau);
    }
    if !plant.foot_in_contact().iter().all(|c| *c) {
        eprintln!("not standing on the slope");
        return ExitCode::from(1);
    }
    println!(
        "{integrator:?}: {seconds} s after 4 s of settling, body z {:.6} m",
        plant.body_position().z
    );
    ExitCode::SUCCESS
}
