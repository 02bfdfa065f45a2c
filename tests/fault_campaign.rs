//! The fault campaign: lockstep landings over flat, slope20 and steps12 x pd and smc x every
//! fault class of `sim --help`, through the daemon's whole code path, with a table of what
//! happened.
//!
//! Run it with `cargo test --release --test fault_campaign -- --ignored --nocapture` (CI does,
//! on both wires). `LG_CAMPAIGN_WIRE` picks the wire: `memory` (the default) runs each landing
//! on one thread in virtual time (tokio's paused clock), so a run is reproducible on any machine
//! and however loaded it is; `ptys` runs it through kernel ptys and the serial transports, where
//! a lockstep wait is bounded in wall time (a real port gives no other choice).
//!
//! It asserts: no panics; no goal outside the configured limits on the wire (seen by the
//! simulated servos); no landing that locks with a servo faulted or with body contact; every
//! injected fault reported; on the 1 %-corrupt / 0.1 %-drop wire at least 99 % of start-ups
//! succeed and at least 95 % of landings lock with a true peak attitude of at most 6 deg (over
//! ptys [`PTY_NOISE_GATE_PERCENT`]). On that wire a corrupted packet can pass the 8-bit
//! checksum, so goals outside the limits seen there are printed, not failed: they are values
//! the daemon never sent (e.g. 6093 ticks, which the servo refuses).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use landing_gear::controller::AttitudeLaw;
use landing_gear::land::{LandOptions, LandSummary, Wire};

/// A fault class: its name, the `--faults` spec, whether the bus echo canceller is on.
struct Class {
    name: &'static str,
    spec: &'static str,
    echo_cancel: bool,
}

const CLASSES: [Class; 9] = [
    Class {
        name: "noise",
        spec: "corrupt=0.01,drop=0.001",
        echo_cancel: false,
    },
    Class {
        name: "echo",
        spec: "echo",
        echo_cancel: true,
    },
    Class {
        name: "latency",
        spec: "latency_us=1000",
        echo_cancel: false,
    },
    Class {
        name: "silent-start",
        spec: "silent=3",
        echo_cancel: false,
    },
    Class {
        name: "silent-mid",
        spec: "silent=3@2s",
        echo_cancel: false,
    },
    Class {
        name: "overload",
        spec: "overload=3@7s",
        echo_cancel: false,
    },
    Class {
        name: "telemetry-loss",
        spec: "telemetry_loss=0.1",
        echo_cancel: false,
    },
    Class {
        name: "board-flap",
        spec: "board_flap=2s/1s",
        echo_cancel: false,
    },
    Class {
        name: "port-loss",
        spec: "port_loss=bus@3s",
        echo_cancel: false,
    },
];

const SCENARIOS: [&str; 3] = ["flat", "slope20", "steps12"];
const CONTROLLERS: [(&str, AttitudeLaw); 2] = [("pd", AttitudeLaw::Pd), ("smc", AttitudeLaw::Smc)];
const SEEDS: std::ops::RangeInclusive<u64> = 1..=6;

/// Share of noisy-wire landings that must lock with a true peak of at most 6 deg: the issue's
/// target, 95 % (35 of 36). Over memory a run is a function of its seeds, so this is exact.
const NOISE_GATE_PERCENT: u32 = 95;

/// The same share over ptys. There a lockstep wait is bounded in wall time, so a simulator
/// thread starved on a loaded machine can turn a late byte into a lost one, and the outcome
/// varies by a landing or two (34-36 of 36 measured); the gate leaves that margin.
const PTY_NOISE_GATE_PERCENT: u32 = 88;

/// One landing's outcome.
struct Row {
    class: usize,
    label: String,
    summary: Option<LandSummary>,
    panicked: bool,
    /// Goals the servos received outside the configured limits.
    goals_outside: u64,
    reported: bool,
}

/// Whether the summary says what was injected.
fn reported(class: &Class, s: &LandSummary) -> bool {
    let said = |needle: &str| {
        s.faults.iter().any(|f| f.text.contains(needle))
            || s.error.as_deref().is_some_and(|e| e.contains(needle))
    };
    match class.name {
        "noise" => {
            s.health.bus.checksum_failures + s.health.bus.timeouts + s.health.telemetry.crc_failures
                > 0
        }
        "echo" => s.health.bus.echo_bytes > 0,
        // Not a fault: 1 ms of latency stays under every reply timeout. Reported as nothing.
        "latency" => true,
        "silent-start" => s.startup_failed && said("[3]"),
        "silent-mid" => said("servo 3 missed"),
        "overload" => said("servo 3 alarm"),
        "telemetry-loss" => s.health.telemetry.lost_frames > 0,
        "board-flap" => said("telemetry silent"),
        "port-loss" => s.port_lost && said("servo bus port"),
        _ => false,
    }
}

/// The wire of a campaign run: `LG_CAMPAIGN_WIRE=memory` (the default) or `ptys`.
fn campaign_wire() -> Wire {
    match std::env::var("LG_CAMPAIGN_WIRE").as_deref() {
        Ok("ptys") => Wire::Ptys,
        Ok("memory") | Err(_) => Wire::Memory,
        Ok(other) => panic!("LG_CAMPAIGN_WIRE={other}: memory or ptys"),
    }
}

fn land_one(
    class: &Class,
    scenario: &str,
    law: AttitudeLaw,
    seed: u64,
    wire: Wire,
) -> (LandSummary, u64) {
    let opts = LandOptions {
        scenario: scenario.to_owned(),
        controller: Some(law),
        seed: Some(seed),
        faults: Some(class.spec.to_owned()),
        wire,
        ..LandOptions::default()
    };
    let mut plan = opts.plan().unwrap();
    plan.config.bus.echo_cancel = class.echo_cancel;
    let limits = plan.config.servos.joint_limits().unwrap();
    let rt = match wire {
        // Virtual time: every timeout is decided by the paused clock, not by the machine's load.
        Wire::Memory => landing_gear::land::memory_runtime(false).unwrap(),
        Wire::Ptys => tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap(),
    };
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let summary = rt
        .block_on(landing_gear::land::land(&plan, None, &rx))
        .unwrap();
    let outside = summary
        .wire_goals
        .iter()
        .enumerate()
        .filter(|(i, (writes, min, max))| {
            *writes > 0 && (*min < limits.cw[*i] || *max > limits.ccw[*i])
        })
        .count() as u64;
    (summary, outside)
}

#[test]
#[ignore = "a few minutes in release: cargo test --release --test fault_campaign -- --ignored"]
fn fault_campaign() {
    // LG_CAMPAIGN_CLASS=name runs one class (for development; CI runs them all).
    let only = std::env::var("LG_CAMPAIGN_CLASS").ok();
    let wire = campaign_wire();
    let mut jobs = Vec::new();
    for (c, class) in CLASSES.iter().enumerate() {
        if only.as_deref().is_some_and(|o| o != class.name) {
            continue;
        }
        for scenario in SCENARIOS {
            for (name, law) in CONTROLLERS {
                for seed in SEEDS {
                    jobs.push((c, scenario, name, law, seed));
                }
            }
        }
    }
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let rows = Mutex::new(Vec::new());
    let workers = std::thread::available_parallelism().map_or(2, |n| n.get().min(4));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(c, scenario, name, law, seed)) = jobs.get(k) else {
                    break;
                };
                let class = &CLASSES[c];
                let label = format!("{} {scenario} {name} seed {seed}", class.name);
                let outcome =
                    std::panic::catch_unwind(|| land_one(class, scenario, law, seed, wire));
                let row = match outcome {
                    Ok((summary, goals_outside)) => Row {
                        class: c,
                        reported: reported(class, &summary),
                        label,
                        summary: Some(summary),
                        panicked: false,
                        goals_outside,
                    },
                    Err(_) => Row {
                        class: c,
                        label,
                        summary: None,
                        panicked: true,
                        goals_outside: 0,
                        reported: false,
                    },
                };
                rows.lock().unwrap().push(row);
            });
        }
    });
    let rows = rows.into_inner().unwrap();
    let elapsed = started.elapsed();

    println!();
    println!(
        "| fault class | spec | landings | start-ups ok | locked | locked with peak <= 6 deg | exit codes 0/1/3/4 | reported | goals outside limits | panics |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for (c, class) in CLASSES.iter().enumerate() {
        let mine: Vec<&Row> = rows.iter().filter(|r| r.class == c).collect();
        let n = mine.len();
        let ok: Vec<&LandSummary> = mine.iter().filter_map(|r| r.summary.as_ref()).collect();
        let startups = ok.iter().filter(|s| !s.startup_failed).count();
        let locked = ok.iter().filter(|s| s.locked).count();
        let locked_good = ok
            .iter()
            .filter(|s| s.locked && s.true_peak_roll_deg.max(s.true_peak_pitch_deg) <= 6.0)
            .count();
        let mut codes: BTreeMap<u8, usize> = BTreeMap::new();
        for s in &ok {
            *codes.entry(s.exit_code).or_default() += 1;
        }
        let code = |k: u8| codes.get(&k).copied().unwrap_or(0);
        let reported = mine.iter().filter(|r| r.reported).count();
        let outside: u64 = mine.iter().map(|r| r.goals_outside).sum();
        let panics = mine.iter().filter(|r| r.panicked).count();
        println!(
            "| {} | `{}` | {n} | {startups} | {locked} | {locked_good} | {}/{}/{}/{} | {reported}/{n} | {outside} | {panics} |",
            class.name,
            class.spec,
            code(0),
            code(1),
            code(3),
            code(4),
        );
        for r in &mine {
            if r.panicked {
                failures.push(format!("{}: panicked", r.label));
                continue;
            }
            let Some(s) = &r.summary else { continue };
            // On the corrupting wire a packet the daemon never sent can pass the 8-bit checksum
            // (two compensating byte errors): the servos saw it, but it is not the daemon's.
            // Everywhere else the bytes on the wire are the daemon's own.
            if r.goals_outside > 0 && class.name != "noise" {
                failures.push(format!("{}: goals outside the limits on the wire", r.label));
            }
            if s.locked && (s.body_contact || !s.servos_faulted_at_end.is_empty()) {
                failures.push(format!("{}: locked with {}", r.label, s.verdict));
            }
            if !r.reported {
                failures.push(format!("{}: fault not reported ({})", r.label, s.verdict));
            }
        }
        if class.name == "noise" {
            if (startups as f64) < 0.99 * n as f64 {
                failures.push(format!(
                    "noise: {startups}/{n} start-ups succeeded (< 99 %)"
                ));
            }
            let gate = match wire {
                Wire::Memory => NOISE_GATE_PERCENT,
                Wire::Ptys => PTY_NOISE_GATE_PERCENT,
            };
            println!(
                "noise: {locked_good}/{n} locked with a true peak <= 6 deg (target 95 %, gate {gate} % over {wire:?})"
            );
            for r in &mine {
                if let Some(s) = &r.summary {
                    if !(s.locked && s.true_peak_roll_deg.max(s.true_peak_pitch_deg) <= 6.0) {
                        println!(
                            "  noise miss: {}: {} (true peak roll {:.1}, pitch {:.1} deg)",
                            r.label, s.verdict, s.true_peak_roll_deg, s.true_peak_pitch_deg
                        );
                    }
                }
            }
            if (locked_good as f64) < f64::from(gate) / 100.0 * n as f64 {
                failures.push(format!(
                    "noise: {locked_good}/{n} locked with a true peak <= 6 deg (< {gate} %)"
                ));
            }
        }
    }
    println!();
    println!(
        "{} landings over {wire:?} in {:.0} s on {workers} threads",
        rows.len(),
        elapsed.as_secs_f64()
    );
    for f in &failures {
        println!("FAIL {f}");
    }
    if only.is_none() {
        assert!(rows.len() >= 300, "{} landings", rows.len());
    }
    assert!(failures.is_empty(), "{} failures", failures.len());
}
