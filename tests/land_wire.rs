//! `land --wire memory` against `land` over ptys: the same daemon, the same simulator, the same
//! bytes. In lockstep a landing is a function of its seed, so the two wires must give the same
//! summary, field for field (touchdowns, lock, peaks, link counters, what the servos saw).
//!
//! Except where the ptys themselves are not reproducible: the daemon's lockstep waits are bounded
//! in wall time, so on a loaded machine a pty landing may count a telemetry timeout and take a
//! different frame (such a pty run is repeated, up to three times) or resend a heartbeat (only
//! the count of heartbeats sent differs); and over the single link the
//! demultiplexer's chunking depends on how the kernel delivers bytes, so two pty runs of one seed
//! differ. The memory wire has neither: its lockstep runs on a paused clock (virtual time), so it
//! is reproducible run to run, on a faulty wire too and however loaded the machine is.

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
    faulty_landing(scenario, law, seed, single_link, wire, None)
}

fn faulty_landing(
    scenario: &str,
    law: AttitudeLaw,
    seed: u64,
    single_link: bool,
    wire: Wire,
    faults: Option<&str>,
) -> LandSummary {
    let plan = LandOptions {
        scenario: scenario.to_owned(),
        controller: Some(law),
        seed: Some(seed),
        single_link,
        wire,
        faults: faults.map(str::to_owned),
        ..LandOptions::default()
    }
    .plan()
    .expect("plan");
    // As `land` does.
    let rt = landing_gear::land::landing_runtime(wire, false).expect("runtime");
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
    // Over ptys a heartbeat that got no byte back within three 2 ms slices is sent again (the
    // board ignores the copy): on a loaded machine that adds to `sent` and changes nothing else.
    assert!(
        ptys.health.telemetry.sent >= memory.health.telemetry.sent,
        "ptys:\n{}\nmemory:\n{}",
        ptys.to_text(),
        memory.to_text()
    );
    let resent = ptys.health.telemetry.sent - memory.health.telemetry.sent;
    ptys.health.telemetry.sent = memory.health.telemetry.sent;
    assert_eq!(
        ptys,
        memory,
        "({resent} heartbeats resent over ptys)\nptys:\n{}\nmemory:\n{}",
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

/// Threads that keep every core busy until dropped: a loaded machine.
struct Hogs {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hogs {
    fn start(n: usize) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let threads = (0..n)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                        std::hint::black_box(x);
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Lockstep is virtual time: a lost frame or reply is judged by the paused clock, never by how
/// long the machine took, so a faulty landing repeats exactly, with the machine idle or loaded.
#[test]
fn faulty_lockstep_over_memory_is_decided_by_virtual_time_alone() {
    for faults in ["corrupt=0.01,drop=0.001", "telemetry_loss=0.1"] {
        let run = || {
            faulty_landing(
                "slope20",
                AttitudeLaw::Pd,
                4,
                false,
                Wire::Memory,
                Some(faults),
            )
        };
        let quiet = run();
        // The faults did happen and were judged: frames were lost or damaged.
        let t = &quiet.health.telemetry;
        assert!(
            t.timeouts + t.crc_failures + t.lost_frames > 0,
            "{faults}: nothing injected\n{}",
            quiet.to_text()
        );
        let again = run();
        assert_eq!(
            quiet,
            again,
            "{faults}\n{}\n{}",
            quiet.to_text(),
            again.to_text()
        );
        let loaded = {
            let _hogs = Hogs::start(4);
            run()
        };
        assert_eq!(
            quiet,
            loaded,
            "{faults}\n{}\n{}",
            quiet.to_text(),
            loaded.to_text()
        );
    }
}

/// The serial ports' runtime polls the ports on the thread that runs the control loop: with
/// worker threads each reply's readiness would first wake a worker, which then woke the loop.
#[test]
fn the_ports_runtime_runs_the_loop_on_the_thread_that_polls_the_ports() {
    let rt = landing_gear::land::ports_runtime().expect("runtime");
    assert_eq!(
        rt.handle().runtime_flavor(),
        tokio::runtime::RuntimeFlavor::CurrentThread
    );
}
