//! `land --wire memory` against `land` over ptys: the same daemon, the same simulator, the same
//! bytes. In lockstep a landing is a function of its seed, so the two wires must give the same
//! summary, field for field (touchdowns, lock, peaks, link counters, what the servos saw).
//!
//! Except where the ptys themselves are not reproducible: the daemon's lockstep waits are bounded
//! in wall time, so on a loaded machine a pty landing may count a telemetry timeout and take a
//! different frame (such a pty run is repeated, up to three times); and over the single link the
//! demultiplexer's chunking depends on how the kernel delivers bytes, so two pty runs of one seed
//! differ. The memory wire has neither: it is reproducible run to run.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{land, LandOptions, LandSummary, Wire};

fn landing(
    scenario: &str,
    law: AttitudeLaw,
    seed: u64,
    single_link: bool,
    wire: Wire,
) -> LandSummary {
    let plan = LandOptions {
        scenario: scenario.to_owned(),
        controller: Some(law),
        seed: Some(seed),
        single_link,
        wire,
        ..LandOptions::default()
    }
    .plan()
    .expect("plan");
    // As `land` does: two workers for ptys, one thread for the memory wire's tasks.
    let rt = match wire {
        Wire::Ptys => tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build(),
        Wire::Memory => tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build(),
    }
    .expect("runtime");
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    rt.block_on(land(&plan, None, &stop_rx))
        .expect("landing ran")
}

fn assert_same(scenario: &str, law: AttitudeLaw, seed: u64) {
    let memory = landing(scenario, law, seed, false, Wire::Memory);
    assert!(memory.cycles > 100, "{}", memory.to_text());
    assert_eq!(memory.health.telemetry.timeouts, 0, "{}", memory.to_text());
    let mut ptys = landing(scenario, law, seed, false, Wire::Ptys);
    for _ in 0..2 {
        if ptys.health.telemetry.timeouts == 0 {
            break;
        }
        ptys = landing(scenario, law, seed, false, Wire::Ptys);
    }
    assert_eq!(
        ptys,
        memory,
        "ptys:\n{}\nmemory:\n{}",
        ptys.to_text(),
        memory.to_text()
    );
}

#[test]
fn slope20_pd_is_the_same_over_both_wires() {
    assert_same("slope20", AttitudeLaw::Pd, 2);
    assert_same("slope20", AttitudeLaw::Pd, 7);
}

#[test]
fn steps12_smc_is_the_same_over_both_wires() {
    assert_same("steps12", AttitudeLaw::Smc, 3);
}

#[test]
fn single_link_over_memory_is_reproducible_and_lands_as_over_ptys() {
    let a = landing("flat", AttitudeLaw::Pd, 1, true, Wire::Memory);
    let b = landing("flat", AttitudeLaw::Pd, 1, true, Wire::Memory);
    assert_eq!(a, b, "{}\n{}", a.to_text(), b.to_text());
    let ptys = landing("flat", AttitudeLaw::Pd, 1, true, Wire::Ptys);
    assert!(
        a.locked && ptys.locked,
        "{}\n{}",
        a.to_text(),
        ptys.to_text()
    );
    // The stage events come from whole frames: the same cycles on both wires.
    assert_eq!(a.touchdown_s, ptys.touchdown_s);
    assert_eq!(a.lock_s, ptys.lock_s);
    assert_eq!(a.cycles, ptys.cycles);
}
