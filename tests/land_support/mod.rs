//! Shared test helper: one simulated landing through the real ptys, in lockstep.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test may panic on a broken set-up
#![allow(dead_code)]

use landing_gear::land::{land, LandOptions, LandSummary};

/// Runs one landing to completion on its own runtime, with an optional extra observer.
pub fn land_with(
    opts: LandOptions,
    observer: Option<&mut dyn landing_gear::daemon::Observer>,
) -> LandSummary {
    let plan = opts.plan().expect("plan");
    // As `land` does.
    let rt = landing_gear::land::landing_runtime(plan.options.wire, plan.options.realtime)
        .expect("runtime");
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    rt.block_on(land(&plan, observer, &stop_rx))
        .expect("landing ran")
}

/// One landing over the memory wire on a current-thread runtime (as `land --wire memory`), with
/// an optional [`landing_gear::land::LandObserver`] (it also sees the plant's truth).
pub fn land_memory(
    opts: LandOptions,
    observer: Option<&mut dyn landing_gear::land::LandObserver>,
) -> LandSummary {
    let plan = LandOptions {
        wire: landing_gear::land::Wire::Memory,
        ..opts
    }
    .plan()
    .expect("plan");
    let rt = landing_gear::land::memory_runtime(plan.options.realtime).expect("runtime");
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    rt.block_on(landing_gear::land::land_with(&plan, observer, &stop_rx))
        .expect("landing ran")
}
