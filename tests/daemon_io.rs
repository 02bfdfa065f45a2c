//! `Daemon` over in-memory duplex links in paused virtual time, against scripted servos and a
//! scripted board written here with the protocol crate only (no simulator). Every test checks
//! the goals the scripted servos actually received on the wire.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod daemon_io_support;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use landing_gear::config::{DaemonConfig, SERVO_COUNT};
use landing_gear::cycle::ServoFault;
use landing_gear::daemon::{
    Daemon, DaemonError, DaemonEvent, LinkKind, Pacing, PortNames, StartupReport, StopReason,
};
use landing_gear::health::LinkHealth;
use landing_gear::land::DEFAULT_SIM_CONFIG;
use landing_gear_protocol::ax18::reg;
use landing_gear_protocol::dxl::ErrorBits;
use landing_gear_protocol::telemetry::LedMode;
use tokio::io::DuplexStream;
use tokio::sync::watch;
use tokio::time::Instant;

use daemon_io_support::{
    cycles, expected_hold, find_from, flight, goal_syncs, goal_syncs_by_cycle, last_present_before,
    merge, mid_positions, missed_cycles, random_ish, servos, spawn_board, spawn_servos, touching,
    Board, BoardLog, BoardScript, DaemonLog, Log, Present, Rec, Recorder, ServoBus, ServoScript,
    Window, SERVO_FIRMWARE,
};

const BUS_PORT: &str = "/dev/ttyUSB-lg-test-bus";
const TELEMETRY_PORT: &str = "/dev/ttyACM-lg-test-board";

fn sim_config() -> DaemonConfig {
    DaemonConfig::from_toml_str(DEFAULT_SIM_CONFIG, "config/sim.toml").unwrap()
}

/// The daemon wired to the scripted servos and board.
struct Rig {
    daemon: Daemon<DuplexStream, DuplexStream>,
    bus: ServoBus,
    board: Board,
    log: Log,
    daemon_log: DaemonLog,
    health: Arc<LinkHealth>,
    config: DaemonConfig,
    base: Instant,
}

/// Everything the scripted peers saw, after the daemon is gone.
struct Done {
    log: Vec<Rec>,
    board: BoardLog,
    applied: BTreeMap<u8, Vec<u16>>,
    config: DaemonConfig,
    base: Instant,
}

fn rig(
    config: DaemonConfig,
    pacing: Pacing,
    servo_scripts: Vec<ServoScript>,
    board: BoardScript,
    drop_bus_at: Option<Duration>,
) -> Rig {
    let base = Instant::now();
    let (bus_host, bus_dev) = tokio::io::duplex(4096);
    let (tel_host, tel_dev) = tokio::io::duplex(64 * 1024);
    let log: Log = Arc::default();
    let bus = spawn_servos(
        bus_dev,
        &config,
        servo_scripts,
        base,
        drop_bus_at,
        log.clone(),
    );
    let board = spawn_board(tel_dev, board, base);
    let health = Arc::new(LinkHealth::new());
    let mut daemon =
        Daemon::new(bus_host, tel_host, config.clone(), pacing, health.clone()).unwrap();
    daemon.set_port_names(PortNames {
        bus: BUS_PORT.into(),
        telemetry: TELEMETRY_PORT.into(),
    });
    Rig {
        daemon,
        bus,
        board,
        log,
        daemon_log: DaemonLog::default(),
        health,
        config,
        base,
    }
}

impl Rig {
    /// What `land` does before the loop: telemetry first, then the start-up checks.
    async fn start(&mut self) -> StartupReport {
        self.daemon.start_telemetry().await.unwrap();
        self.daemon.startup(false).await.unwrap()
    }

    async fn run(
        &mut self,
        recorder: &mut Recorder,
        stop: &watch::Receiver<bool>,
        max_cycles: u32,
    ) -> Result<StopReason, DaemonError> {
        self.daemon
            .run(recorder, stop, None, Some(max_cycles))
            .await
    }

    fn recorder(&self) -> Recorder {
        Recorder::new(self.daemon_log.clone(), self.health.clone())
    }

    /// Drops the daemon (both links close) and waits for the peers to finish reading.
    async fn finish(self) -> Done {
        drop(self.daemon);
        self.bus.task.await.unwrap();
        self.board.task.await.unwrap();
        let bus_log = std::mem::take(&mut *self.log.lock().unwrap());
        let daemon_log = std::mem::take(&mut *self.daemon_log.lock().unwrap());
        let log = merge(bus_log, daemon_log);
        let board = std::mem::take(&mut *self.board.log.lock().unwrap());
        let applied = std::mem::take(&mut *self.bus.applied_goals.lock().unwrap());
        Done {
            log,
            board,
            applied,
            config: self.config,
            base: self.base,
        }
    }
}

fn is_event(r: &Rec, pred: impl Fn(&DaemonEvent) -> bool) -> bool {
    matches!(r, Rec::Event(e) if pred(e))
}

/// True when `r` puts a Goal Position for servo `id` on the wire (WRITE or SYNC_WRITE).
fn writes_goal(r: &Rec, id: u8) -> bool {
    let goal = reg::GOAL_POSITION.address;
    let covers = |address: u8, len: usize| {
        let end = usize::from(address) + len;
        usize::from(address) <= usize::from(goal) + 1 && end > usize::from(goal)
    };
    match r {
        Rec::Write {
            id: wid,
            address,
            data,
            ..
        } => *wid == id && covers(*address, data.len()),
        Rec::Sync { address, blocks } => blocks
            .iter()
            .any(|(bid, data)| *bid == id && covers(*address, data.len())),
        _ => false,
    }
}

/// An answered WRITE of Torque Enable = 1 to servo `id`.
fn torque_on(r: &Rec, id: u8) -> bool {
    matches!(r, Rec::Write { id: wid, address, data, answered: true }
        if *wid == id && *address == reg::TORQUE_ENABLE.address && data == &[1])
}

fn is_present_read(r: &Rec, id: u8, answered: bool) -> bool {
    matches!(r, Rec::Read { id: rid, address, reply, .. }
        if *rid == id && *address == reg::PRESENT_POSITION.address && reply.is_some() == answered)
}

/// Checks the hold between `from` (the log index of the fault's event) and `until` (the
/// resume): every Goal Position SYNC_WRITE in between carries the same goals, the last known
/// positions clamped, and they equal the hold the daemon announced. Returns the hold.
fn assert_hold(done: &Done, from: usize, until: usize, what: &str) -> [u16; SERVO_COUNT] {
    let log = &done.log;
    let expected = expected_hold(log, &done.config, from);
    let started = find_from(log, from, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::HoldStarted { .. }))
    })
    .unwrap_or_else(|| panic!("{what}: no HoldStarted after the fault"));
    assert!(
        started < until,
        "{what}: the hold started before the resume"
    );
    let Rec::Event(DaemonEvent::HoldStarted { goals }) = log[started] else {
        unreachable!()
    };
    assert_eq!(
        goals, expected,
        "{what}: the hold is the last known positions, clamped"
    );
    let held: Vec<_> = goal_syncs(log, &done.config)
        .into_iter()
        .filter(|(k, _)| *k > from && *k < until)
        .collect();
    assert!(
        held.len() >= 3,
        "{what}: the hold lasted several cycles ({} goal writes)",
        held.len()
    );
    for (k, g) in &held {
        assert_eq!(
            *g, expected,
            "{what}: goal SYNC_WRITE at log index {k} during the hold"
        );
    }
    // The hold is no accident of goals that never move: they did before the fault.
    let before: Vec<[u16; SERVO_COUNT]> = goal_syncs(log, &done.config)
        .into_iter()
        .filter(|(k, _)| *k < from)
        .map(|(_, g)| g)
        .collect();
    let distinct = before.windows(2).filter(|w| w[0] != w[1]).count();
    assert!(
        distinct >= 2,
        "{what}: the goals changed before the fault ({distinct} changes)"
    );
    expected
}

/// After `from`, the controller writes goals again that differ from `hold`.
fn assert_goals_move_after(done: &Done, from: usize, hold: &[u16; SERVO_COUNT], what: &str) {
    let after: Vec<_> = goal_syncs(&done.log, &done.config)
        .into_iter()
        .filter(|(k, _)| *k > from)
        .collect();
    assert!(
        after.iter().any(|(_, g)| g != hold),
        "{what}: control resumed, goals move again after the hold"
    );
}

/// Every cycle wrote its goals (one set, however many copies), each cycle as many copies.
fn assert_one_goal_set_per_cycle(groups: &[Vec<[u16; SERVO_COUNT]>]) {
    for (c, g) in groups.iter().enumerate() {
        assert!(!g.is_empty(), "cycle {c} wrote no goals");
        assert!(
            g.iter().all(|x| x == &g[0]),
            "cycle {c}: copies of one cycle's goals are identical: {g:?}"
        );
        assert_eq!(g.len(), groups[0].len(), "cycle {c}: copies per cycle");
    }
}

fn leds(board: &BoardLog) -> Vec<LedMode> {
    board.leds.iter().map(|(_, m)| *m).collect()
}

#[tokio::test(start_paused = true)]
async fn startup_reads_every_present_position_before_any_goal_and_torque_on() {
    let config = sim_config();
    let starts = mid_positions(&config);
    let board = BoardScript::new(&config, Pacing::Realtime, flight());
    let mut rig = rig(
        config.clone(),
        Pacing::Realtime,
        servos(&config, starts),
        board,
        None,
    );
    let report = rig.start().await;
    assert_eq!(report.positions, starts.map(Some));
    assert!(report.eeprom_mismatches.is_empty(), "{report:?}");
    assert_eq!(report.retries, 0);
    for (k, &(id, model, fw)) in report.servos.iter().enumerate() {
        assert_eq!((id, model, fw), (config.servos.ids[k], 18, SERVO_FIRMWARE));
    }
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let reason = rig.run(&mut rec, &stop, 5).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let log = &done.log;

    let first_torque_on = log
        .iter()
        .position(|r| config.servos.ids.iter().any(|&id| torque_on(r, id)))
        .expect("torque was switched on");
    for (i, &id) in config.servos.ids.iter().enumerate() {
        let read = log
            .iter()
            .position(|r| is_present_read(r, id, true))
            .unwrap_or_else(|| panic!("servo {id}: Present Position read"));
        assert!(
            read < first_torque_on,
            "servo {id}: Present Position read (log {read}) before any torque-on (log {first_torque_on})"
        );
        let goal = log
            .iter()
            .position(|r| writes_goal(r, id))
            .unwrap_or_else(|| panic!("servo {id}: a goal was written"));
        assert!(
            read < goal,
            "servo {id}: no Goal Position (log {goal}) before its Present Position was read (log {read})"
        );
        // The first goal is an answered WRITE of its start-up position, read back.
        assert!(
            matches!(&log[goal], Rec::Write { address, data, .. }
                if *address == reg::GOAL_POSITION.address && data[..] == starts[i].to_le_bytes()),
            "servo {id}: goal := present before torque-on by a WRITE: {:?}",
            log[goal]
        );
        assert!(
            log[goal..first_torque_on].iter().any(|r| matches!(r,
                Rec::Read { id: rid, address, reply: Some(_), .. }
                    if *rid == id && *address == reg::GOAL_POSITION.address)),
            "servo {id}: the start-up goal is read back before torque-on"
        );
        assert_eq!(done.applied[&id][0], starts[i], "servo {id} applied goal");
        let on: Vec<usize> = log
            .iter()
            .enumerate()
            .filter(|(_, r)| torque_on(r, id))
            .map(|(k, _)| k)
            .collect();
        assert_eq!(on.len(), 1, "servo {id}: torque switched on once");
        assert!(
            on[0] > goal,
            "servo {id}: torque-on (log {}) after goal := present (log {goal})",
            on[0]
        );
    }
    // Moving Speed (positioning) to all eight before torque-on too.
    for &id in &config.servos.ids {
        let speed = log
            .iter()
            .position(|r| {
                matches!(r, Rec::Write { id: wid, address, data, .. }
                if *wid == id && *address == reg::MOVING_SPEED.address
                    && data[..] == config.controller.speed_positioning.to_le_bytes())
            })
            .unwrap_or_else(|| panic!("servo {id}: positioning speed written"));
        assert!(
            speed < first_torque_on,
            "servo {id}: speed before torque-on"
        );
    }
    // The run wrote one set of goals per cycle, and the way out one more.
    let groups = goal_syncs_by_cycle(log, &config, first_torque_on);
    assert_eq!(groups.len(), 5);
    assert_one_goal_set_per_cycle(&groups);
    let last_cycle = log
        .iter()
        .rposition(|r| matches!(r, Rec::Cycle(_)))
        .unwrap();
    assert_eq!(
        goal_syncs(log, &config)
            .iter()
            .filter(|(k, _)| *k > last_cycle)
            .count(),
        1,
        "one hold on the way out"
    );
    // One stream rate, at least one frame per cycle (the board streams at it).
    assert_eq!(done.board.stream_rates.len(), 1);
    assert!(u32::from(done.board.stream_rates[0]) >= config.cycle.rate_hz);
}

async fn goals_stay_within_limits(pacing: Pacing) {
    let config = sim_config();
    let mut starts = mid_positions(&config);
    // Two servos start beyond their limits by more than the margin: start-up brings them in.
    starts[0] = 1023;
    starts[5] = 0;
    let board = BoardScript::new(&config, pacing, random_ish(0x5EED_1A4D));
    let mut rig = rig(config.clone(), pacing, servos(&config, starts), board, None);
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let cycles_run = 400;
    let reason = rig.run(&mut rec, &stop, cycles_run).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let (cw, ccw) = (config.servos.cw_limit, config.servos.ccw_limit);

    let syncs = goal_syncs(&done.log, &config);
    assert!(
        syncs.len() > cycles_run as usize,
        "{} goal writes",
        syncs.len()
    );
    for (k, g) in &syncs {
        for i in 0..SERVO_COUNT {
            assert!(
                (cw[i]..=ccw[i]).contains(&g[i]),
                "log {k}: servo index {i} goal {} outside {}..={}",
                g[i],
                cw[i],
                ccw[i]
            );
        }
    }
    for (i, &id) in config.servos.ids.iter().enumerate() {
        let applied = &done.applied[&id];
        assert!(
            applied.iter().all(|g| (cw[i]..=ccw[i]).contains(g)),
            "servo {id} applied {applied:?}"
        );
    }
    // Start-up held the out-of-limit servos at their nearest limits.
    assert_eq!(syncs[0].1[0], ccw[0]);
    assert_eq!(syncs[0].1[5], cw[5]);
    // The input really drove the controller through many different goals.
    let mut distinct: Vec<[u16; SERVO_COUNT]> = syncs.iter().map(|(_, g)| *g).collect();
    distinct.sort_unstable();
    distinct.dedup();
    assert!(
        distinct.len() >= 50,
        "{} distinct goal sets",
        distinct.len()
    );
    let recs = cycles(&done.log);
    assert_eq!(recs.len(), cycles_run as usize);
    assert!(recs.iter().filter(|c| c.sampled).count() > 300);
}

#[tokio::test(start_paused = true)]
async fn every_goal_written_is_within_the_configured_limits_realtime() {
    goals_stay_within_limits(Pacing::Realtime).await;
}

#[tokio::test(start_paused = true)]
async fn every_goal_written_is_within_the_configured_limits_lockstep() {
    goals_stay_within_limits(Pacing::Lockstep).await;
}

#[tokio::test(start_paused = true)]
async fn missing_servo_holds_every_leg_and_control_resumes_when_it_answers() {
    let config = sim_config();
    let mut scripts = servos(&config, mid_positions(&config));
    let silent_id = scripts[2].id;
    scripts[2].silent = vec![Window::ms(400, 1600)];
    let board = BoardScript::new(&config, Pacing::Realtime, touching());
    let mut rig = rig(config.clone(), Pacing::Realtime, scripts, board, None);
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let reason = rig.run(&mut rec, &stop, 60).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let log = &done.log;

    let fault = find_from(log, 0, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::ServoFault { .. }))
    })
    .expect("a ServoFault event");
    let Rec::Event(DaemonEvent::ServoFault { id, fault: why }) = log[fault] else {
        unreachable!()
    };
    assert_eq!(id, silent_id, "the fault names the silent servo");
    assert_eq!(
        why,
        ServoFault::Missing {
            misses: u32::from(config.cycle.missed_reads)
        }
    );
    assert_eq!(
        missed_cycles(log, silent_id, fault),
        usize::from(config.cycle.missed_reads),
        "the fault comes after exactly missed_reads cycles without an answer"
    );
    let back = find_from(log, fault, |r| {
        is_event(r, |e| *e == DaemonEvent::ServoBack { id: silent_id })
    })
    .expect("ServoBack once the servo answers");
    let resumed = find_from(log, back, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::Resumed { .. }))
    })
    .expect("Resumed after ServoBack");
    let hold = assert_hold(&done, fault, resumed, "missing servo");
    assert_goals_move_after(&done, resumed, &hold, "missing servo");
    // The servo answered again only after its silence ended.
    let first_answer = find_from(log, fault, |r| is_present_read(r, silent_id, true)).unwrap();
    assert!(first_answer < back);
    assert!(
        log.iter()
            .filter(|r| is_event(r, |e| matches!(e, DaemonEvent::ServoFault { .. })))
            .count()
            == 1,
        "only the silent servo faulted"
    );
    let recs = cycles(log);
    assert!(recs.iter().any(|c| c.holding));
    assert!(!recs.last().unwrap().holding);
}

#[tokio::test(start_paused = true)]
async fn servo_silent_after_n_requests_is_held_to_the_end_lockstep() {
    let config = sim_config();
    let mut scripts = servos(&config, mid_positions(&config));
    let silent_id = scripts[5].id;
    // Start-up costs it 12 requests (identify, 4 EEPROM reads, position, goal and Moving Speed
    // each written and read back, torque, position again after torque-on); then 8 cycles.
    scripts[5].silent_after_requests = Some(12 + 8);
    let board = BoardScript::new(&config, Pacing::Lockstep, touching());
    let mut rig = rig(config.clone(), Pacing::Lockstep, scripts, board, None);
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let reason = rig.run(&mut rec, &stop, 40).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let log = &done.log;

    let fault = find_from(log, 0, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::ServoFault { .. }))
    })
    .expect("a ServoFault event");
    assert_eq!(
        log[fault],
        Rec::Event(DaemonEvent::ServoFault {
            id: silent_id,
            fault: ServoFault::Missing {
                misses: u32::from(config.cycle.missed_reads)
            }
        })
    );
    let answered_in_run = log[..fault]
        .iter()
        .filter(|r| is_present_read(r, silent_id, true))
        .count();
    assert_eq!(answered_in_run, 2 + 8, "two start-up reads and 8 cycles");
    assert_eq!(
        missed_cycles(log, silent_id, fault),
        usize::from(config.cycle.missed_reads)
    );
    assert!(
        !log.iter()
            .any(|r| is_event(r, |e| matches!(e, DaemonEvent::ServoBack { .. }))),
        "it never came back"
    );
    // Held to the very end, the way out included.
    let hold = assert_hold(&done, fault, log.len(), "silent after N requests");
    let syncs = goal_syncs(log, &config);
    let last_cycle = log
        .iter()
        .rposition(|r| matches!(r, Rec::Cycle(_)))
        .unwrap();
    let (last_sync, last_goals) = *syncs.last().unwrap();
    assert!(last_sync > last_cycle, "shutdown wrote the hold once more");
    assert_eq!(last_goals, hold);
}

#[tokio::test(start_paused = true)]
async fn overload_alarm_holds_every_leg_and_control_resumes_when_it_clears() {
    let config = sim_config();
    let mut scripts = servos(&config, mid_positions(&config));
    let alarm_id = scripts[4].id;
    scripts[4].overload = vec![Window::ms(400, 1200)];
    // Overloaded, it stalls short of its goal: the hold must keep it where it is.
    scripts[4].pushed = Some((Duration::from_millis(400), 700));
    let board = BoardScript::new(&config, Pacing::Realtime, touching());
    let mut rig = rig(config.clone(), Pacing::Realtime, scripts, board, None);
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let reason = rig.run(&mut rec, &stop, 50).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let log = &done.log;

    let fault = find_from(log, 0, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::ServoFault { .. }))
    })
    .expect("a ServoFault event");
    assert_eq!(
        log[fault],
        Rec::Event(DaemonEvent::ServoFault {
            id: alarm_id,
            fault: ServoFault::Alarm {
                bits: ErrorBits::OVERLOAD
            }
        })
    );
    // The first alarmed reply is the one that faulted it.
    let alarmed = |r: &Rec| {
        matches!(r, Rec::Read { id, reply: Some((err, _)), .. }
            if *id == alarm_id && *err & ErrorBits::OVERLOAD != 0)
    };
    let first_alarm = log.iter().position(alarmed).unwrap();
    assert!(first_alarm < fault);
    // One alarmed answer may be a damaged reply: the fault comes with the next one, a cycle on.
    assert_eq!(
        log[first_alarm + 1..fault]
            .iter()
            .filter(|r| matches!(r, Rec::Cycle(_)))
            .count(),
        1,
        "faulted in the cycle after the first alarmed reply"
    );
    assert!(log[first_alarm + 1..fault].iter().any(alarmed));
    let back = find_from(log, fault, |r| {
        is_event(r, |e| *e == DaemonEvent::ServoBack { id: alarm_id })
    })
    .expect("ServoBack once the alarm clears");
    let resumed = find_from(log, back, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::Resumed { .. }))
    })
    .expect("Resumed after ServoBack");
    let last_alarm = log.iter().rposition(alarmed).unwrap();
    assert!(last_alarm < back);
    let hold = assert_hold(&done, fault, resumed, "overload");
    assert_eq!(hold[4], 700, "held where it stalled");
    assert_goals_move_after(&done, resumed, &hold, "overload");
}

#[tokio::test(start_paused = true)]
async fn telemetry_silence_holds_and_switches_the_led_off() {
    let config = sim_config();
    let mut board = BoardScript::new(&config, Pacing::Realtime, touching());
    board.silent = vec![Window::ms(600, 1200)];
    let mut scripts = servos(&config, mid_positions(&config));
    // A blocked leg: the hold must keep it where it is, not where it was sent.
    scripts[3].present = Present::Fixed(700);
    let mut rig = rig(config.clone(), Pacing::Realtime, scripts, board, None);
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let reason = rig.run(&mut rec, &stop, 40).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let log = &done.log;

    let silent = find_from(log, 0, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::TelemetrySilent { .. }))
    })
    .expect("TelemetrySilent");
    let Rec::Event(DaemonEvent::TelemetrySilent { silent_for }) = log[silent] else {
        unreachable!()
    };
    assert!(silent_for > config.telemetry_silence(), "{silent_for:?}");
    let back = find_from(log, silent, |r| {
        is_event(r, |e| *e == DaemonEvent::TelemetryBack)
    })
    .expect("TelemetryBack when frames resume");
    let resumed = find_from(log, back, |r| {
        is_event(r, |e| matches!(e, DaemonEvent::Resumed { .. }))
    })
    .expect("Resumed after TelemetryBack");
    let hold = assert_hold(&done, silent, back, "telemetry silence");
    assert_eq!(hold[3], 700, "the blocked leg is held where it is");
    assert_goals_move_after(&done, resumed, &hold, "telemetry silence");

    // The hold starts only once the silence exceeded its limit.
    let silence_start = done.base + Duration::from_millis(600);
    let silence_end = done.base + Duration::from_millis(1200);
    let recs = cycles(log);
    for c in recs.iter().filter(|c| c.holding) {
        assert!(c.at > silence_start + config.telemetry_silence(), "{c:?}");
        assert!(c.at <= silence_end + config.period(), "{c:?}");
    }
    // LED: off at start, blinking while landing, off while silent, blinking again, off at exit.
    assert_eq!(
        leds(&done.board),
        vec![
            LedMode::Off,
            LedMode::Blink,
            LedMode::Off,
            LedMode::Blink,
            LedMode::Off
        ]
    );
    let (off_at, _) = done.board.leds[2];
    assert!(off_at > silence_start + config.telemetry_silence() && off_at < silence_end);
    let (blink_again_at, _) = done.board.leds[3];
    assert!(blink_again_at >= silence_end);
}

#[tokio::test(start_paused = true)]
async fn vanished_bus_adapter_ends_the_run_with_port_lost_and_the_led_off() {
    let config = sim_config();
    let board = BoardScript::new(&config, Pacing::Realtime, touching());
    let mut rig = rig(
        config.clone(),
        Pacing::Realtime,
        servos(&config, mid_positions(&config)),
        board,
        Some(Duration::from_millis(725)),
    );
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let err = rig.run(&mut rec, &stop, 100).await.unwrap_err();
    assert!(err.is_port_lost(), "{err}");
    match &err {
        DaemonError::PortLost { link, port, .. } => {
            assert_eq!(*link, LinkKind::Bus);
            assert_eq!(port, BUS_PORT);
        }
        other => panic!("expected PortLost, got {other:?}"),
    }
    let done = rig.finish().await;
    let log = &done.log;
    let Some(Rec::BusDropped(dropped_at)) = log.iter().find(|r| matches!(r, Rec::BusDropped(_)))
    else {
        panic!("the bus was dropped")
    };
    let dropped_at = *dropped_at;
    let last_cycle = cycles(log).last().copied().unwrap();
    assert!(last_cycle.at < dropped_at);
    // The board saw the landing LED blink, then off from the shutdown after the loss.
    let modes = leds(&done.board);
    assert_eq!(modes.last(), Some(&LedMode::Off));
    assert!(modes.contains(&LedMode::Blink));
    let (off_at, _) = *done.board.leds.last().unwrap();
    assert!(off_at >= dropped_at, "LED off sent on the error path");
    assert!(off_at <= dropped_at + 2 * config.period());
    let blink_at = done
        .board
        .leds
        .iter()
        .rfind(|(_, m)| *m == LedMode::Blink)
        .unwrap()
        .0;
    assert!(blink_at < dropped_at);
}

/// The last goal SYNC_WRITE is the way out's hold: the present positions read after the last
/// cycle, clamped, and not simply the controller's last goals again.
fn assert_shutdown_hold(done: &Done, fixed: &[(usize, u16)]) {
    let log = &done.log;
    let config = &done.config;
    let syncs = goal_syncs(log, config);
    let (last_sync, last_goals) = *syncs.last().unwrap();
    let (_, previous_goals) = syncs[syncs.len() - 2];
    let last_cycle = log
        .iter()
        .rposition(|r| matches!(r, Rec::Cycle(_)))
        .unwrap();
    assert!(
        last_sync > last_cycle,
        "the hold was written on the way out"
    );
    for (i, &id) in config.servos.ids.iter().enumerate() {
        let fresh = log[last_cycle..last_sync]
            .iter()
            .any(|r| is_present_read(r, id, true));
        assert!(fresh, "servo {id}: read again on the way out");
        let p = last_present_before(log, id, last_sync).unwrap();
        assert_eq!(
            last_goals[i],
            daemon_io_support::clamp(config, i, p),
            "servo {id}: the last goal is its present position, clamped"
        );
    }
    for &(i, v) in fixed {
        assert_eq!(last_goals[i], v);
        assert_ne!(
            previous_goals[i], v,
            "servo index {i}: the controller's goal differed from where it stood"
        );
    }
    assert_eq!(leds(&done.board).last(), Some(&LedMode::Off));
}

fn stop_scripts(config: &DaemonConfig) -> (Vec<ServoScript>, Vec<(usize, u16)>) {
    let mut scripts = servos(config, mid_positions(config));
    // Two servos that do not reach their goals (a blocked leg): the hold must use where they
    // are, not where they were sent.
    let fixed = vec![(3usize, 700u16), (6usize, 100u16)];
    for &(i, v) in &fixed {
        scripts[i].present = Present::Fixed(v);
    }
    (scripts, fixed)
}

#[tokio::test(start_paused = true)]
async fn stop_signal_ends_the_run_with_a_hold_at_the_present_positions() {
    let config = sim_config();
    let (mut scripts, mut fixed) = stop_scripts(&config);
    // Pushed between the last cycle (1000 ms) and the stop (1010 ms): only a fresh read on the
    // way out knows where it is now.
    scripts[0].pushed = Some((Duration::from_millis(1005), 900));
    fixed.push((0, 900));
    let board = BoardScript::new(&config, Pacing::Realtime, touching());
    let mut rig = rig(config.clone(), Pacing::Realtime, scripts, board, None);
    rig.start().await;
    let (stop_tx, stop) = watch::channel(false);
    let stop_at = rig.base + Duration::from_millis(1010);
    tokio::spawn(async move {
        tokio::time::sleep_until(stop_at).await;
        stop_tx.send_replace(true);
    });
    let mut rec = rig.recorder();
    let reason = rig.run(&mut rec, &stop, 1000).await.unwrap();
    assert_eq!(reason, StopReason::Requested);
    assert!(
        Instant::now() < stop_at + config.period(),
        "stopped promptly"
    );
    let done = rig.finish().await;
    let recs = cycles(&done.log);
    assert!(recs.len() >= 15, "{} cycles", recs.len());
    assert!(recs.last().unwrap().at <= stop_at);
    assert_shutdown_hold(&done, &fixed);
}

#[tokio::test(start_paused = true)]
async fn stop_signal_ends_the_run_with_a_hold_at_the_present_positions_lockstep() {
    let config = sim_config();
    let (scripts, fixed) = stop_scripts(&config);
    let board = BoardScript::new(&config, Pacing::Lockstep, touching());
    let mut rig = rig(config.clone(), Pacing::Lockstep, scripts, board, None);
    rig.start().await;
    let (stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    rec.stop = Some((30, stop_tx));
    let reason = rig.run(&mut rec, &stop, 1000).await.unwrap();
    assert_eq!(reason, StopReason::Requested);
    let done = rig.finish().await;
    let recs = cycles(&done.log);
    assert_eq!(recs.last().unwrap().tick, 30);
    assert_shutdown_hold(&done, &fixed);
}

#[tokio::test(start_paused = true)]
async fn realtime_overrun_skips_ticks_and_never_bursts_to_catch_up() {
    let mut config = sim_config();
    // A slow adapter: 33 ms per reply is within a 60 ms timeout padding, and the read budget
    // lets a cycle read five servos, so one cycle takes about 165 ms: over three periods.
    config.bus.timeout_padding_us = 60_000;
    config.bus.read_budget_us = 150_000;
    let period = config.period();
    let slow = Window::ms(500, 2000);
    let mut scripts = servos(&config, mid_positions(&config));
    for s in &mut scripts {
        s.slow = Some((slow, Duration::from_millis(33)));
    }
    let board = BoardScript::new(&config, Pacing::Realtime, touching());
    let mut rig = rig(config.clone(), Pacing::Realtime, scripts, board, None);
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let max_ticks = 80;
    let reason = rig.run(&mut rec, &stop, max_ticks).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let log = &done.log;
    let recs = cycles(log);

    // Overruns were counted, each for at least two skipped ticks.
    let skipped: Vec<u32> = log
        .iter()
        .filter_map(|r| match r {
            Rec::Event(DaemonEvent::Overrun { skipped }) => Some(*skipped),
            _ => None,
        })
        .collect();
    assert!(skipped.len() >= 3, "overruns {skipped:?}");
    // Cycles run on the board's frames, so where the last slow cycle falls against the end of
    // the slowness is the stream's phase: it may be partly fast and skip a single tick.
    let (last, whole) = skipped.split_last().unwrap();
    assert!(whole.iter().all(|&s| s >= 2), "overruns {skipped:?}");
    assert!(*last >= 1, "overruns {skipped:?}");
    let overruns = recs.last().unwrap().overruns;
    assert_eq!(overruns, skipped.iter().sum::<u32>());
    assert!(recs.windows(2).all(|w| w[1].overruns >= w[0].overruns));
    // Every tick was either run or skipped, never both, never twice.
    let last_tick = recs.last().unwrap().tick;
    assert!(last_tick >= max_ticks);
    assert_eq!(last_tick, recs.len() as u32 + overruns);

    // Cycle starts (the heartbeats the board received) sit exactly on their tick's slot: no
    // cycle ran early to catch up, none ran twice in a period.
    let beats: Vec<(Instant, u32)> = done
        .board
        .heartbeats
        .iter()
        .map(|&(at, tick, _)| (at, tick))
        .collect();
    assert_eq!(beats.len(), recs.len());
    let origin = beats[0].0 - period * beats[0].1;
    for &(at, tick) in &beats {
        assert_eq!(
            at,
            origin + period * tick,
            "cycle {tick} started on its slot"
        );
    }
    for w in beats.windows(2) {
        assert!(w[1].1 > w[0].1, "ticks increase");
        assert!(w[1].0 - w[0].0 >= period, "no two cycles within one period");
    }
    let span = beats.last().unwrap().0 - beats[0].0;
    let max_cycles_in_span = (span.as_nanos() / period.as_nanos()) as usize;
    assert!(
        beats.len() - 1 <= max_cycles_in_span,
        "{} cycles in {span:?}",
        beats.len() - 1
    );
    // While slow, cycles are more than two periods apart; once fast again, one per period.
    let in_slow = |at: Instant| slow.contains(at - done.base);
    let slow_gaps: Vec<Duration> = beats
        .windows(2)
        .filter(|w| in_slow(w[0].0) && in_slow(w[1].0))
        .map(|w| w[1].0 - w[0].0)
        .collect();
    assert!(!slow_gaps.is_empty());
    assert!(
        slow_gaps.iter().all(|&g| g > 2 * period),
        "gaps while slow: {slow_gaps:?}"
    );
    let fast_after: Vec<&(Instant, u32)> = beats
        .iter()
        .filter(|(at, _)| *at > done.base + slow.until + 4 * period)
        .collect();
    assert!(fast_after.len() >= 5);
    assert!(
        fast_after.windows(2).all(|w| w[1].1 == w[0].1 + 1),
        "back to one cycle per period"
    );
    // Still one set of goals per cycle run, the same number of copies each time (never a write
    // for a skipped tick).
    let torque_on_at = log
        .iter()
        .position(|r| config.servos.ids.iter().any(|&id| torque_on(r, id)))
        .expect("torque was switched on");
    let groups = goal_syncs_by_cycle(log, &config, torque_on_at);
    assert_eq!(groups.len(), recs.len());
    assert_one_goal_set_per_cycle(&groups);
}

#[tokio::test(start_paused = true)]

async fn overrun_by_whole_periods_skips_only_the_ticks_that_passed() {
    let mut config = sim_config();
    // Six reads of exactly 25 ms: every slow cycle takes exactly three periods, so two ticks
    // have passed when it ends and the third is due that very instant.
    config.bus.timeout_padding_us = 60_000;
    config.bus.read_budget_us = 150_000;
    let period = config.period();
    let slow = Window::ms(500, 2000);
    let mut scripts = servos(&config, mid_positions(&config));
    for s in &mut scripts {
        s.slow = Some((slow, Duration::from_millis(25)));
    }
    let board = BoardScript::new(&config, Pacing::Realtime, touching());
    let mut rig = rig(config.clone(), Pacing::Realtime, scripts, board, None);
    rig.start().await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut rec = rig.recorder();
    let reason = rig.run(&mut rec, &stop, 60).await.unwrap();
    assert_eq!(reason, StopReason::CycleLimit);
    let done = rig.finish().await;
    let beats: Vec<(Instant, u32)> = done
        .board
        .heartbeats
        .iter()
        .map(|&(at, tick, _)| (at, tick))
        .collect();
    let in_slow = |at: Instant| slow.contains(at - done.base);
    // The premise: each slow cycle ran exactly three periods, heartbeat to report.
    let recs = cycles(&done.log);
    assert_eq!(recs.len(), beats.len());
    let slow_cycles: Vec<Duration> = beats
        .iter()
        .zip(&recs)
        .filter(|((at, _), _)| in_slow(*at) && in_slow(*at + 3 * period))
        .map(|((at, tick), c)| {
            assert_eq!(*tick, c.tick);
            c.at - *at
        })
        .collect();
    assert!(slow_cycles.len() >= 5);
    assert!(
        slow_cycles.iter().all(|&d| d == 3 * period),
        "{slow_cycles:?}"
    );
    let slow_gaps: Vec<(Duration, u32)> = beats
        .windows(2)
        .filter(|w| in_slow(w[0].0) && in_slow(w[1].0))
        .map(|w| (w[1].0 - w[0].0, w[1].1 - w[0].1))
        .collect();
    assert!(slow_gaps.len() >= 5);
    assert!(
        slow_gaps
            .iter()
            .all(|&(gap, ticks)| gap == 3 * period && ticks == 3),
        "a cycle of exactly three periods is followed at once by the tick due then: {slow_gaps:?}"
    );
    let skipped: Vec<u32> = done
        .log
        .iter()
        .filter_map(|r| match r {
            Rec::Event(DaemonEvent::Overrun { skipped }) => Some(*skipped),
            _ => None,
        })
        .collect();
    assert!(
        skipped.iter().all(|&s| s == 2),
        "two ticks passed per slow cycle: {skipped:?}"
    );
}
