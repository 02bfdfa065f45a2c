//! Latency of the daemon's real-time loop on the simulator's ptys, measured from outside the
//! daemon: the simulated board notes when it hands each sensor frame to its pty and when the
//! first bytes of each goal SYNC_WRITE and each heartbeat come off the bus and telemetry ptys.
//!
//! * frame to goals: from the newest sensor frame written to the telemetry pty to the first
//!   SYNC_WRITE byte read from the bus pty after it (the time a measurement waits before it acts);
//! * cycle-start jitter: how far each heartbeat (the first thing a cycle sends) arrives from its
//!   slot on the ideal grid of the control period (the median offset taken as the grid's phase).
//!
//! * position age: at each SYNC_WRITE, how long ago the oldest and the newest of the Present
//!   Position requests before it (the previous cycle's reads, which the controller just used)
//!   reached the bus.
//!
//! Plain `main` (harness = false), run with `cargo bench --bench cycle_latency`; the real clock
//! decides everything here, so it is a benchmark, never a test. `LG_LATENCY_CYCLES` (default
//! 10 000) and `LG_LATENCY_RATE_HZ` (default 200) set the run, `LG_LATENCY_READS_BEFORE_FRAME=1`
//! turns on `[bus] reads_before_frame`; bus timing at 1 Mbps, Return Delay
//! Time 0, the flat scenario, standing after the landing.
//!
//! Both times include the simulator's own share (its loop wakes on the pty and stamps the bytes
//! when it reads them); the figures are an upper bound on the daemon's.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)] // a bench stops on a broken set-up

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use landing_gear::config::DaemonConfig;
use landing_gear::daemon::{CycleReport, Daemon, DaemonEvent, Observer};
use landing_gear::health::LinkHealth;
use landing_gear::land::DEFAULT_SIM_CONFIG;
use landing_gear::transport::open_serial;
use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::faults::BoardFaultAction;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_pty, PtyLinks, ServeConfig, ServedBoard};
use landing_gear_protocol::ax18::reg;
use landing_gear_protocol::link::{Arrangement, Pacing};

/// What the board saw, stamped on the simulator's thread.
#[derive(Default)]
struct Stamps {
    frames: Vec<Instant>,
    sync_writes: Vec<Instant>,
    /// Present Position READ_DATA requests (`FF FF id 04 02 24 02`).
    reads: Vec<Instant>,
    heartbeats: Vec<Instant>,
}

/// The simulated board with the stamps of [`Stamps`].
struct Stamped {
    board: VirtualBoard,
    stamps: Arc<Mutex<Stamps>>,
    /// Bytes of the bus's current run (a SYNC_WRITE is `FF FF FE len 83`).
    bus_tail: Vec<u8>,
}

impl ServedBoard for Stamped {
    fn arrangement(&self) -> Arrangement {
        self.board.arrangement()
    }
    fn handle_host_bytes(&mut self, bytes: &[u8]) {
        // A heartbeat is the first thing the host writes each cycle: its first byte stamps the
        // cycle's start (telemetry frames are COBS-framed; heartbeats are 0x83, and nothing
        // else is written each cycle in this set-up).
        if !bytes.is_empty() {
            let now = Instant::now();
            let mut s = self.stamps.lock().unwrap();
            // One heartbeat read in two pieces is one cycle start.
            if s.heartbeats
                .last()
                .is_none_or(|t| now - *t > Duration::from_micros(300))
            {
                s.heartbeats.push(now);
            }
        }
        self.board.handle_host_bytes(bytes);
    }
    fn handle_bus_bytes(&mut self, bytes: &[u8]) {
        let now = Instant::now();
        self.bus_tail.extend_from_slice(bytes);
        let n = self.bus_tail.len();
        let tail = &self.bus_tail;
        if tail
            .windows(5)
            .any(|w| w[..3] == [0xFF, 0xFF, 0xFE] && w[4] == 0x83)
        {
            self.stamps.lock().unwrap().sync_writes.push(now);
            self.bus_tail.clear();
        } else if tail
            .windows(7)
            .any(|w| w[..2] == [0xFF, 0xFF] && w[3..] == [0x04, 0x02, 0x24, 0x02])
        {
            self.stamps.lock().unwrap().reads.push(now);
            self.bus_tail.clear();
        } else if n > 8 {
            self.bus_tail.drain(..n - 6);
        }
        self.board.handle_bus_bytes(bytes);
    }
    fn poll_host_transmit(&mut self, out: &mut Vec<u8>) {
        let before = out.len();
        self.board.poll_host_transmit(out);
        if out.len() > before {
            self.stamps.lock().unwrap().frames.push(Instant::now());
        }
    }
    fn poll_bus_transmit(&mut self, out: &mut Vec<u8>) -> Option<u32> {
        self.board.poll_bus_transmit(out)
    }
    fn advance_to(&mut self, t_us: u64) {
        self.board.advance_to(t_us);
    }
    fn now_us(&self) -> u64 {
        self.board.now_us()
    }
    fn set_pacing(&mut self, pacing: Pacing) {
        self.board.set_pacing(pacing);
    }
    fn apply_fault(&mut self, action: BoardFaultAction) {
        self.board.apply_fault(action);
    }
}

/// Counts what the cycles did.
#[derive(Default)]
struct Tally {
    cycles: u32,
    without_frame: u32,
    overruns: u32,
}

impl Observer for Tally {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        self.cycles += 1;
        self.without_frame += u32::from(report.sample.is_none());
        self.overruns = report.faults.overruns;
    }
    fn on_event(&mut self, _: Duration, _: Option<u64>, _: &DaemonEvent) {}
}

fn env_u32(name: &str, default: u32, range: std::ops::RangeInclusive<u32>) -> u32 {
    let v = std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default);
    assert!(range.contains(&v), "{name}={v} outside {range:?}");
    v
}

/// The `p`-quantile (0..=1) of `v` (sorted in place), nearest rank.
fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[k]
}

fn main() {
    let cycles = env_u32("LG_LATENCY_CYCLES", 10_000, 100..=1_000_000);
    let rate = env_u32("LG_LATENCY_RATE_HZ", 200, 1..=1000);
    let scenario = Scenario::builtin("flat").expect("scenario");
    let board = VirtualBoard::new(&scenario, Arrangement::Split, 1).expect("board");
    let stamps = Arc::new(Mutex::new(Stamps::default()));
    let stamped = Stamped {
        board,
        stamps: Arc::clone(&stamps),
        bus_tail: Vec::with_capacity(64),
    };
    let serve = ServeConfig {
        pacing: Pacing::Realtime,
        bus_timing: true,
        bus_baud: 1_000_000,
        ..ServeConfig::default()
    };
    let sim = start_pty(stamped, &serve, &PtyLinks::default()).expect("simulator");
    let ports = sim.ports().clone();
    let (bus_path, tel_path) = (
        ports.bus.as_ref().expect("bus pty").open_path().to_owned(),
        ports
            .telemetry
            .as_ref()
            .expect("telemetry pty")
            .open_path()
            .to_owned(),
    );
    let mut config =
        DaemonConfig::from_toml_str(DEFAULT_SIM_CONFIG, "config/sim.toml").expect("config");
    config.cycle.rate_hz = rate;
    config.bus.repeat_goals = false;
    config.bus.reads_before_frame =
        std::env::var("LG_LATENCY_READS_BEFORE_FRAME").is_ok_and(|v| v == "1");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let period = Duration::from_secs_f64(1.0 / f64::from(rate));
    let started = rt.block_on(async {
        let bus = open_serial(&bus_path, config.link.baud, false)
            .expect("bus")
            .stream;
        let tel = open_serial(&tel_path, config.link.telemetry_baud, false)
            .expect("telemetry")
            .stream;
        let health = Arc::new(LinkHealth::new());
        let mut daemon =
            Daemon::new(bus, tel, config.clone(), Pacing::Realtime, health).expect("daemon");
        daemon.startup(false).await.expect("startup");
        for id in 1..=8 {
            daemon
                .bus_mut()
                .write_u8(id, reg::RETURN_DELAY_TIME.address, 0)
                .await
                .expect("return delay 0");
        }
        let mut master = daemon.bus_mut().config().clone();
        master.return_delay_us = 0;
        daemon.bus_mut().set_config(master);
        daemon.start_telemetry().await.expect("telemetry");
        let (_tx, stop) = tokio::sync::watch::channel(false);
        let mut observer = Tally::default();
        let started = {
            let mut s = stamps.lock().unwrap();
            *s = Stamps::default();
            Instant::now()
        };
        let reason = daemon
            .run(&mut observer, &stop, None, Some(cycles))
            .await
            .expect("run");
        println!(
            "run ended: {reason:?}; {} cycles run, {} without a new frame, {} ticks skipped (overruns)",
            observer.cycles, observer.without_frame, observer.overruns
        );
        started
    });
    let wall = started.elapsed();
    drop(sim);
    let s = stamps.lock().unwrap();

    // Frame to goals: each SYNC_WRITE against the newest frame written before it.
    let mut waits = Vec::with_capacity(s.sync_writes.len());
    let mut f = 0usize;
    for &w in &s.sync_writes {
        while f + 1 < s.frames.len() && s.frames[f + 1] <= w {
            f += 1;
        }
        if let Some(&fr) = s.frames.get(f).filter(|fr| **fr <= w) {
            waits.push((w - fr).as_secs_f64() * 1e6);
        }
    }
    // Position age at compute time: for each SYNC_WRITE, the Present Position requests since
    // the one before it (the previous cycle's reads), oldest and newest.
    let (mut oldest, mut newest) = (Vec::new(), Vec::new());
    let mut r = 0usize;
    for pair in s.sync_writes.windows(2) {
        while r < s.reads.len() && s.reads[r] <= pair[0] {
            r += 1;
        }
        let first = r;
        while r < s.reads.len() && s.reads[r] <= pair[1] {
            r += 1;
        }
        if r > first {
            oldest.push((pair[1] - s.reads[first]).as_secs_f64() * 1e6);
            newest.push((pair[1] - s.reads[r - 1]).as_secs_f64() * 1e6);
        }
    }
    // Cycle-start jitter: heartbeat times against the ideal grid (phase: the median offset).
    let p = period.as_secs_f64();
    let t0 = s.heartbeats.first().copied().unwrap_or(started);
    let mut offsets: Vec<f64> = s
        .heartbeats
        .iter()
        .map(|h| {
            let t = (*h - t0).as_secs_f64();
            t - (t / p).round() * p
        })
        .collect();
    let mut sorted = offsets.clone();
    let phase = quantile(&mut sorted, 0.5);
    for o in &mut offsets {
        *o = (*o - phase).abs() * 1e6;
    }
    println!(
        "{} cycles at {rate} Hz in {:.1} s ({:.1} cycles/s); {} frames, {} SYNC_WRITEs, {} heartbeats seen",
        cycles,
        wall.as_secs_f64(),
        f64::from(cycles) / wall.as_secs_f64(),
        s.frames.len(),
        s.sync_writes.len(),
        s.heartbeats.len()
    );
    if !waits.is_empty() {
        let (p50, p99) = (quantile(&mut waits, 0.5), quantile(&mut waits, 0.99));
        println!(
            "frame to first SYNC_WRITE byte: p50 {p50:.0} us, p99 {p99:.0} us, max {:.0} us (target p99 <= 200 us)",
            waits[waits.len() - 1]
        );
    }
    if !oldest.is_empty() {
        println!(
            "position age at the SYNC_WRITE (its Present Position request): oldest p50 {:.0} us, p99 {:.0} us; newest p50 {:.0} us ({} reads, reads_before_frame = {})",
            quantile(&mut oldest, 0.5),
            quantile(&mut oldest, 0.99),
            quantile(&mut newest, 0.5),
            s.reads.len(),
            config.bus.reads_before_frame
        );
    }
    if !offsets.is_empty() {
        let (p50, p99) = (quantile(&mut offsets, 0.5), quantile(&mut offsets, 0.99));
        println!("cycle-start jitter: p50 {p50:.0} us, p99 {p99:.0} us (target p99 <= 500 us)");
    }
}
