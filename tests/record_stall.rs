//! The daemon recorder off the control task: a writer stalled for a second costs the loop no
//! overrun, only counted drops; once warm, a cycle allocates nothing on the calling thread; and
//! every daemon event lands on `/events` typed, with its text.
//!
//! The [`DaemonRecorder`] is driven as the daemon drives its observer (a [`CycleReport`] per
//! cycle, bus packets through its tap in between), at a 1 kHz virtual rate, as fast as the
//! machine goes. A counting global allocator counts allocations per thread, so the writer
//! thread's work does not count against the control thread.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // tests may unwrap

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use landing_gear::bus::{BusEvent, BusTap, Direction, PositionReadout, Reply};
use landing_gear::config::{DaemonConfig, SERVO_COUNT};
use landing_gear::controller::{Controller, Event as ControllerEvent, Leg, Measurements, Output};
use landing_gear::cycle::{FaultCounts, HoldCauses, ServoFault};
use landing_gear::daemon::{CycleReport, DaemonEvent, Observer};
use landing_gear::health::HealthSnapshot;
use landing_gear::record::{
    schema, DaemonRecorder, Event, EventKind, LinkHealth, RecordMessage, RecorderOptions, TestInfo,
    Truth, METADATA_RECORDER,
};
use landing_gear::safety::ClampedGoals;
use landing_gear::telemetry_client::SensorSample;
use landing_gear_protocol::dxl::ErrorBits;
use landing_gear_protocol::link::Pacing;
use landing_gear_protocol::telemetry::SensorFrame;

// ---------------------------------------------------------------- per-thread allocation count

struct Counting;

thread_local! {
    // Const-initialised and without a destructor: reading it never allocates.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note_allocation() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations_here() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator with the same layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: as for `alloc`/`dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

// ---------------------------------------------------------------- a plausible cycle

const PERIOD: Duration = Duration::from_millis(1);

/// One test at a time: the timing test must not share the two cores with another test's
/// writer thread.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lg-record-stall-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn config() -> DaemonConfig {
    DaemonConfig::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml")).unwrap()
}

/// What one cycle reports, prepared before the measured loop.
struct Fixture {
    sample: SensorSample,
    output: Output,
    goals: ClampedGoals,
    readout: PositionReadout,
}

impl Fixture {
    fn new(config: &DaemonConfig) -> Self {
        let frame = SensorFrame {
            board_time_us: 1_000,
            seq: 1,
            accel: [0, 0, 16384],
            fsr: [3, 4, 5, 6],
            range_mm: 850,
            ..SensorFrame::default()
        };
        let sample = SensorSample {
            frame,
            time_us: 1_000,
            lost_before: 0,
        };
        let mut controller = Controller::new(&config.controller, &config.kinematics).unwrap();
        let output = *controller.step(&Measurements {
            now: PERIOD,
            board_time_us: 1_000,
            accel: frame.accel,
            fsr: frame.fsr,
            range_mm: Some(850),
            ..Measurements::default()
        });
        let goals = config
            .servos
            .joint_limits()
            .unwrap()
            .clamp(&output.goals_ticks);
        let mut readout = PositionReadout::default();
        for (i, p) in readout.positions.iter_mut().enumerate() {
            *p = Some(Reply {
                value: 500 + i as u16,
                alarms: ErrorBits::default(),
            });
        }
        readout.attempted = SERVO_COUNT;
        Self {
            sample,
            output,
            goals,
            readout,
        }
    }

    fn report(&self, tick: u32) -> CycleReport<'_> {
        CycleReport {
            tick,
            host_time: PERIOD * tick,
            sample: Some(&self.sample),
            measurements: None,
            output: Some(&self.output),
            goals: Some(&self.goals),
            holding: false,
            hold_causes: HoldCauses::default(),
            readout: &self.readout,
            health: HealthSnapshot::default(),
            faults: FaultCounts {
                // Distinct per cycle, so the recording shows it is carried through.
                overruns: tick,
                ..FaultCounts::default()
            },
        }
    }
}

/// A SYNC_WRITE of goals and a Present Position reply, as the bus master reports them.
fn bus_traffic(tap: &mut BusTap) {
    const SYNC_WRITE: [u8; 8] = [0xFF, 0xFF, 0xFE, 0x04, 0x83, 0x1E, 0x02, 0x5A];
    const STATUS: [u8; 8] = [0xFF, 0xFF, 0x01, 0x04, 0x00, 0x00, 0x02, 0xF8];
    let t = tokio::time::Instant::now();
    tap(&BusEvent {
        t,
        dir: Direction::ToBus,
        bytes: &SYNC_WRITE,
    });
    tap(&BusEvent {
        t,
        dir: Direction::FromBus,
        bytes: &STATUS,
    });
}

// ---------------------------------------------------------------- reading the file back

struct Read {
    counts: BTreeMap<String, u64>,
    health: Vec<LinkHealth>,
    events: Vec<Event>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Reads a finished recording with the `mcap` crate alone, validating every message against
/// its channel's schema.
fn read_back(path: &Path) -> Read {
    let bytes = std::fs::read(path).unwrap();
    let mut read = Read {
        counts: BTreeMap::new(),
        health: Vec::new(),
        events: Vec::new(),
        metadata: BTreeMap::new(),
    };
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        let value: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let schema_doc: serde_json::Value =
            serde_json::from_slice(&m.channel.schema.as_ref().unwrap().data).unwrap();
        schema::validate(&schema_doc, &value).unwrap_or_else(|e| panic!("{topic}: {e}"));
        assert_eq!(value["host_time_ns"], m.log_time, "{topic}");
        match topic.as_str() {
            LinkHealth::TOPIC => read.health.push(serde_json::from_value(value).unwrap()),
            Event::TOPIC => read.events.push(serde_json::from_value(value).unwrap()),
            _ => {}
        }
        *read.counts.entry(topic).or_default() += 1;
    }
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("finished file has a summary");
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, index).unwrap();
        read.metadata.insert(m.name, m.metadata);
    }
    read
}

// ---------------------------------------------------------------- the tests

#[test]
fn a_writer_stalled_for_a_second_costs_the_loop_no_overrun() {
    let _serial = serial();
    const CYCLES: u32 = 2000;
    const QUEUE: usize = 256;
    const BUS: usize = 1024;
    const STALL: Duration = Duration::from_secs(1);
    let config = config();
    let fixture = Fixture::new(&config);
    let dir = scratch("stall");
    let path = dir.join("stalled.mcap");
    let options = RecorderOptions {
        queue_capacity: QUEUE,
        bus_capacity: BUS,
        writer_stall: Some(STALL),
        ..RecorderOptions::default()
    };
    // Real time: a full queue drops (the default for real-time pacing).
    let mut rec = DaemonRecorder::create(
        &path,
        &TestInfo::new("stall"),
        &config,
        Pacing::Realtime,
        options,
    )
    .unwrap();
    let mut tap = rec.take_bus_tap().unwrap();
    let observer: &mut dyn Observer = &mut rec;

    let loop_start = Instant::now();
    let mut slowest = Duration::ZERO;
    let mut over_budget = 0;
    for tick in 1..=CYCLES {
        bus_traffic(&mut tap);
        let report = fixture.report(tick);
        let t = Instant::now();
        observer.on_cycle(&report);
        let took = t.elapsed();
        slowest = slowest.max(took);
        if took >= PERIOD {
            over_budget += 1;
        }
    }
    let loop_time = loop_start.elapsed();
    eprintln!(
        "stall: {CYCLES} cycles in {loop_time:?} while the writer slept {STALL:?}; \
         slowest on_cycle {slowest:?}"
    );
    // The exact drop count below holds only if the writer slept through the whole loop.
    assert!(loop_time < STALL, "the loop took {loop_time:?}");
    assert_eq!(
        over_budget, 0,
        "{over_budget} cycles took a whole period (slowest {slowest:?})"
    );

    let dropped = rec.dropped();
    assert_eq!(dropped.cycles, u64::from(CYCLES) - QUEUE as u64);
    assert_eq!(dropped.bus_packets, 2 * u64::from(CYCLES) - BUS as u64);
    drop(tap);
    let summary = rec.finish().unwrap();
    assert_eq!(summary.dropped.cycles, u64::from(CYCLES) - QUEUE as u64);
    assert_eq!(summary.dropped.events, 0);
    assert_eq!(
        summary.dropped.bus_packets,
        2 * u64::from(CYCLES) - BUS as u64
    );
    assert_eq!(summary.dropped.bus_truncated, 0);

    // The file is complete and readable: the first QUEUE cycles, the first BUS packets, the
    // drop counts in the `recorder` metadata.
    let read = read_back(&path);
    for topic in [
        "/telemetry/raw",
        "/estimate",
        "/controller/state",
        "/goals",
        "/present",
    ] {
        assert_eq!(read.counts[topic], QUEUE as u64, "{topic}");
    }
    assert_eq!(read.counts["/health"], QUEUE as u64);
    assert_eq!(read.counts["/bus"], BUS as u64);
    for h in &read.health {
        assert_eq!(
            h.cycle_overruns, h.cycles,
            "cycle_overruns carries the fault count"
        );
        // Nothing was dropped yet when the kept cycles were reported.
        assert_eq!(h.recorder_dropped_records, 0);
    }
    let meta = &read.metadata[METADATA_RECORDER];
    assert_eq!(
        meta["dropped_cycles"],
        (u64::from(CYCLES) - QUEUE as u64).to_string()
    );
    assert_eq!(meta["dropped_events"], "0");
    assert_eq!(
        meta["dropped_bus_packets"],
        (2 * u64::from(CYCLES) - BUS as u64).to_string()
    );
    assert_eq!(meta["queue_capacity"], QUEUE.to_string());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_warm_cycle_allocates_nothing_on_the_control_thread() {
    let _serial = serial();
    const WARM: u32 = 50;
    const MEASURED: u32 = 2000;
    let config = config();
    let fixture = Fixture::new(&config);
    let dir = scratch("alloc");
    let path = dir.join("alloc.mcap");
    // Lockstep: a full queue waits for the writer, so the recording is complete.
    let mut rec = DaemonRecorder::create(
        &path,
        &TestInfo::new("alloc"),
        &config,
        Pacing::Lockstep,
        RecorderOptions {
            queue_capacity: 64,
            sync_on_flush: false,
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    let mut tap = rec.take_bus_tap().unwrap();
    let truth = Truth {
        com_m: [0.0, 0.0, 0.9],
        foot_in_contact: [true; 4],
        ..Truth::default()
    };
    let mut cycle = |rec: &mut DaemonRecorder, tick: u32| {
        bus_traffic(&mut tap);
        rec.set_truth(&Truth {
            time_s: f64::from(tick) * 1e-3,
            ..truth
        });
        rec.on_event(
            PERIOD * tick,
            Some(1_000),
            &DaemonEvent::Overrun { skipped: 1 },
        );
        rec.on_cycle(&fixture.report(tick));
    };
    for tick in 1..=WARM {
        cycle(&mut rec, tick);
    }
    // The counter sees this thread's allocations.
    let probe = allocations_here();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert_eq!(allocations_here(), probe + 1);
    let before = allocations_here();
    for tick in WARM + 1..=WARM + MEASURED {
        cycle(&mut rec, tick);
    }
    let allocated = allocations_here() - before;
    assert_eq!(
        allocated, 0,
        "{allocated} allocations in {MEASURED} warm cycles"
    );
    drop(tap);
    let summary = rec.finish().unwrap();
    assert!(summary.dropped.is_empty(), "{:?}", summary.dropped);
    let read = read_back(&path);
    let cycles = u64::from(WARM + MEASURED);
    assert_eq!(read.counts["/goals"], cycles);
    assert_eq!(read.counts["/sim/truth"], cycles);
    assert_eq!(read.counts["/events"], cycles);
    assert_eq!(read.counts["/bus"], 2 * cycles);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_daemon_event_is_recorded_typed_with_its_text() {
    let _serial = serial();
    let config = config();
    let dir = scratch("events");
    let path = dir.join("events.mcap");
    let mut rec = DaemonRecorder::create(
        &path,
        &TestInfo::new("events"),
        &config,
        Pacing::Lockstep,
        RecorderOptions::default(),
    )
    .unwrap();
    let events = [
        DaemonEvent::Controller(ControllerEvent::Touchdown(Leg::RB)),
        DaemonEvent::Controller(ControllerEvent::AllDown),
        DaemonEvent::Controller(ControllerEvent::Locked),
        DaemonEvent::Controller(ControllerEvent::Reset),
        DaemonEvent::Stage(landing_gear::controller::Stage::Landing1),
        DaemonEvent::TelemetrySilent {
            silent_for: Duration::from_millis(250),
        },
        DaemonEvent::TelemetryBack,
        DaemonEvent::ServoFault {
            id: 3,
            fault: ServoFault::Alarm { bits: 0x24 },
        },
        DaemonEvent::ServoFault {
            id: 5,
            fault: ServoFault::Missing { misses: 3 },
        },
        DaemonEvent::ServoFault {
            id: 6,
            fault: ServoFault::OutOfLimits {
                ticks: 1000,
                cw: 200,
                ccw: 800,
            },
        },
        DaemonEvent::HoldStarted {
            goals: [512; SERVO_COUNT],
        },
        DaemonEvent::ServoBack { id: 3 },
        DaemonEvent::Resumed {
            held_for: Duration::from_millis(120),
        },
        DaemonEvent::Tipped {
            roll_deg: 47.0,
            pitch_deg: 2.0,
        },
        DaemonEvent::LegSaturated { leg: Leg::LB },
        DaemonEvent::Overrun { skipped: 2 },
    ];
    for (k, e) in events.iter().enumerate() {
        rec.on_event(PERIOD * k as u32, Some(k as u64), e);
    }
    rec.finish().unwrap();
    let got = read_back(&path).events;

    use EventKind as K;
    type Typed = (K, Option<u8>, Option<u8>, Option<u8>);
    // (kind, leg, servo_id, bits) per event; the servo-3 recovery clears the last alarm, which
    // adds the "every alarm cleared" record replay reads.
    let want: [Typed; 16] = [
        (K::Touchdown, Some(3), None, None),
        (K::AllDown, None, None, None),
        (K::Lock, None, None, None),
        (K::Reset, None, None, None),
        (K::Stage, None, None, None),
        (K::TelemetrySilent, None, None, None),
        (K::TelemetryBack, None, None, None),
        (K::Alarm, None, Some(3), Some(0x24)),
        (K::Fault, None, Some(5), None),
        (K::Fault, None, Some(6), None),
        (K::Hold, None, None, None),
        (K::ServoBack, None, Some(3), None),
        (K::Resume, None, None, None),
        (K::Tipped, None, None, None),
        (K::LegSaturated, Some(2), None, None),
        (K::Overrun, None, None, None),
    ];
    assert_eq!(got.len(), want.len() + 1, "{got:#?}");
    let (cleared, typed): (Vec<&Event>, Vec<&Event>) = got
        .iter()
        .partition(|e| e.kind == K::Alarm && e.servo_id.is_none());
    assert_eq!(cleared.len(), 1);
    assert_eq!(cleared[0].bits, Some(0));
    for ((e, w), daemon) in typed.iter().zip(want).zip(events) {
        assert_eq!((e.kind, e.leg, e.servo_id, e.bits), w, "{daemon:?}");
        assert_eq!(e.text, daemon.to_string());
    }
    // Each event keeps its clocks.
    assert_eq!(typed[7].stamp.board_time_us, Some(7));
    assert_eq!(typed[7].stamp.host_time_ns, 7_000_000);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_writer_flushes_on_its_own_so_a_crash_loses_at_most_a_second() {
    let _serial = serial();
    let config = config();
    let fixture = Fixture::new(&config);
    let dir = scratch("flush");
    let path = dir.join("open.mcap");
    let mut rec = DaemonRecorder::create(
        &path,
        &TestInfo::new("flush"),
        &config,
        Pacing::Realtime,
        RecorderOptions::default(),
    )
    .unwrap();
    // 1.6 s of cycles in wall time; then the file as a SIGKILL would leave it (the recorder is
    // still open: no finish, no summary).
    let start = Instant::now();
    let mut sent_at = Vec::new();
    let mut tick = 0;
    while start.elapsed() < Duration::from_millis(1600) {
        tick += 1;
        rec.on_cycle(&fixture.report(tick));
        sent_at.push(start.elapsed());
        std::thread::sleep(Duration::from_millis(2));
    }
    let snapshot = dir.join("snapshot.mcap");
    std::fs::copy(&path, &snapshot).unwrap();
    let cut = start.elapsed();
    let fixed = dir.join("fixed.mcap");
    let report = landing_gear::record::recover::recover(&snapshot, &fixed).unwrap();
    assert!(!report.input_complete);
    let recovered = report.messages.get("/goals").copied().unwrap_or(0);
    let older_than_a_second = sent_at
        .iter()
        .filter(|t| **t + Duration::from_secs(1) <= cut)
        .count() as u64;
    eprintln!(
        "flush: {tick} cycles sent, {recovered} on disk at the cut, {older_than_a_second} older than 1 s"
    );
    assert!(
        recovered >= older_than_a_second,
        "{recovered} cycles on disk, {older_than_a_second} were sent over a second before"
    );
    rec.finish().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
