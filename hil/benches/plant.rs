//! Plant step cost: one step, and one simulated second (1000 steps) standing on the 20 degree slope,
//! with the RK4 reference integrator and with leapfrog (benches/run_plant.sh prints both beside
//! MuJoCo).

use std::f64::consts::FRAC_PI_2;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use landing_gear_hil::plant::{InitialState, Integrator, Plant, PlantParams, Pulley, Rig, Terrain};
use nalgebra::Vector3;

const LANDING: [[f64; 2]; 4] = [
    [FRAC_PI_2, -FRAC_PI_2],
    [-FRAC_PI_2, FRAC_PI_2],
    [FRAC_PI_2, -FRAC_PI_2],
    [-FRAC_PI_2, FRAC_PI_2],
];

fn hold(plant: &Plant) -> [[f64; 2]; 4] {
    let (q, qd) = (plant.joint_angles(), plant.joint_rates());
    std::array::from_fn(|leg| {
        std::array::from_fn(|j| 50.0 * (LANDING[leg][j] - q[leg][j]) - 0.5 * qd[leg][j])
    })
}

/// The gear lowered by the pulley onto the slope, standing with all four feet in contact.
fn standing_on_slope(integrator: Integrator) -> Plant {
    let mut params = PlantParams::thesis();
    params.integrator = integrator;
    let terrain = Terrain::slope(20f64.to_radians(), 100f64.to_radians(), 0.0);
    let start = InitialState {
        position: Vector3::new(0.0, 0.0, 0.3),
        velocity: Vector3::new(0.0, 0.0, -0.1),
        joint_angles: LANDING,
        ..InitialState::default()
    };
    let rig = Rig::Pulley(Pulley::new(2.5, -0.1, params.body.size[2]));
    let mut plant = Plant::new(&params, terrain, rig, &start).unwrap_or_else(|e| panic!("{e}"));
    for _ in 0..4000 {
        let tau = hold(&plant);
        plant.step(&tau);
    }
    assert!(
        plant.foot_in_contact().iter().all(|c| *c),
        "not standing on the slope"
    );
    plant
}

fn bench(c: &mut Criterion) {
    for (integrator, name) in [(Integrator::Rk4, "rk4"), (Integrator::Leapfrog, "leapfrog")] {
        let mut plant = standing_on_slope(integrator);
        c.bench_function(&format!("plant step {name} (slope, 4 contacts)"), |b| {
            b.iter(|| {
                let tau = hold(&plant);
                plant.step(black_box(&tau));
            })
        });
        let start = standing_on_slope(integrator);
        c.bench_function(
            &format!("plant 1 simulated second {name} (1000 steps, slope)"),
            |b| {
                b.iter_batched_ref(
                    || start.clone(),
                    |p| {
                        for _ in 0..1000 {
                            let tau = hold(p);
                            p.step(&tau);
                        }
                    },
                    criterion::BatchSize::SmallInput,
                )
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
