//! Whole landings per second: `land` on slope20 with PD (lockstep, default seed), over the
//! in-memory wire on one current-thread runtime with the paused clock (simulator and daemon as
//! tasks on one core) and, for comparison, over ptys (the simulator on its own thread, the daemon
//! on one current-thread runtime); both runtimes are `land`'s own (`land::landing_runtime`).
//!
//! Reported as time per landing; landings per second = 1 / that. The memory wire is also
//! reported in CPU time of the one thread that runs it (`cpu`): on a machine shared with other
//! work, wall time includes the time the scheduler gave to others, CPU time does not. The CPU
//! time is also taken with the leapfrog integrator (`land --integrator leapfrog`).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a bench stops on a broken set-up

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{land, LandOptions, Wire};
use landing_gear_hil::plant::Integrator;

fn landing(c: &mut Criterion, wire: Wire) {
    // As `land` does: over memory in lockstep on the paused clock.
    let rt = landing_gear::land::landing_runtime(wire, false).expect("runtime");
    let plan = LandOptions {
        scenario: "slope20".to_owned(),
        controller: Some(AttitudeLaw::Pd),
        wire,
        ..LandOptions::default()
    }
    .plan()
    .expect("plan");
    let (_stop_tx, stop) = tokio::sync::watch::channel(false);
    // The benchmark is only meaningful for the landing the README reports: check it once.
    let first = rt.block_on(land(&plan, None, &stop)).expect("landing");
    assert!(first.locked, "slope20 PD must lock: {}", first.verdict);
    c.bench_function(&format!("land slope20 pd, wire {wire:?}"), |b| {
        b.iter(|| rt.block_on(land(&plan, None, &stop)).expect("landing"))
    });
    if wire == Wire::Memory {
        // Simulator and daemon both run on this thread (current-thread runtime, block_on here).
        let leapfrog = LandOptions {
            integrator: Some(Integrator::Leapfrog),
            ..plan.options.clone()
        }
        .plan()
        .expect("plan");
        for (name, plan) in [("", &plan), (", leapfrog", &leapfrog)] {
            c.bench_function(&format!("land slope20 pd, wire Memory{name}, cpu"), |b| {
                b.iter_custom(|iters| {
                    let start = thread_cpu_time();
                    for _ in 0..iters {
                        rt.block_on(land(plan, None, &stop)).expect("landing");
                    }
                    thread_cpu_time().saturating_sub(start)
                })
            });
        }
    }
}

/// CPU time consumed by the calling thread so far.
fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID needs nothing else.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn landings(c: &mut Criterion) {
    landing(c, Wire::Memory);
    landing(c, Wire::Ptys);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(Duration::from_secs(8));
    targets = landings
}
criterion_main!(benches);
