//! Scripted servos and a scripted board for `tests/daemon_io.rs`, written with the protocol
//! crate only (no simulator): a Dynamixel bus task that answers as eight AX-18As with tiny
//! register images, a board task that streams (or, in lockstep, answers with) sensor frames,
//! and an [`Observer`] that records the daemon's events and cycles.
//!
//! One ordered log: the bus task logs exactly one [`Rec`] per instruction packet it receives;
//! the observer stamps each of its records with the daemon's `BusSent` counter (instruction
//! packets written so far). [`merge`] puts every observer record right after the packets the
//! daemon had written before it, whatever the tasks' scheduling (a SYNC_WRITE nobody answers
//! may still sit unread in the duplex when the observer is called).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use landing_gear::config::{DaemonConfig, SERVO_COUNT};
use landing_gear::daemon::{CycleReport, DaemonEvent, Observer, Pacing};
use landing_gear::health::{Counter, LinkHealth};
use landing_gear_protocol::ax18::{reg, TABLE_LEN};
use landing_gear_protocol::dxl::{ErrorBits, Instruction, InstructionDecoder, StatusPacket};
use landing_gear_protocol::telemetry::{
    encode_board_to_vec, BoardFlags, BoardMessage, HostDecoder, HostMessage, LedMode, RangeStatus,
    SensorFrame,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio::time::Instant;

/// Firmware version the scripted servos report.
pub const SERVO_FIRMWARE: u8 = 41;

/// A span of script time (since the test's base instant), `until` exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Start, inclusive.
    pub from: Duration,
    /// End, exclusive.
    pub until: Duration,
}

impl Window {
    /// `[from_ms, until_ms)`.
    pub fn ms(from_ms: u64, until_ms: u64) -> Self {
        Self {
            from: Duration::from_millis(from_ms),
            until: Duration::from_millis(until_ms),
        }
    }

    /// True when `t` lies inside.
    pub fn contains(&self, t: Duration) -> bool {
        t >= self.from && t < self.until
    }
}

/// What a scripted servo reports as its Present Position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Present {
    /// The last goal written (the servo reaches its goal instantly).
    FollowGoal,
    /// Always this value, whatever the goal.
    Fixed(u16),
}

/// One scripted servo.
#[derive(Debug, Clone)]
pub struct ServoScript {
    /// Dynamixel ID.
    pub id: u8,
    /// Present (and Goal) Position at power-on.
    pub start: u16,
    /// Present Position behaviour.
    pub present: Present,
    /// Neither answers nor applies anything inside these windows (a cable pulled).
    pub silent: Vec<Window>,
    /// Answers only its first N unicast requests, then nothing for ever.
    pub silent_after_requests: Option<u32>,
    /// Sets the overload alarm bit (0x20) in every status packet inside these windows.
    pub overload: Vec<Window>,
    /// Waits this long (paused clock) before each reply inside the window.
    pub slow: Option<(Window, Duration)>,
    /// From this time on, the Present Position reads this value whatever the goal (the leg
    /// was pushed and stays there).
    pub pushed: Option<(Duration, u16)>,
}

impl ServoScript {
    /// A healthy servo following its goals from `start`.
    pub fn new(id: u8, start: u16) -> Self {
        Self {
            id,
            start,
            present: Present::FollowGoal,
            silent: Vec::new(),
            silent_after_requests: None,
            overload: Vec::new(),
            slow: None,
            pushed: None,
        }
    }
}

/// Eight healthy servos with the configured IDs, each starting at `starts[i]`.
pub fn servos(config: &DaemonConfig, starts: [u16; SERVO_COUNT]) -> Vec<ServoScript> {
    (0..SERVO_COUNT)
        .map(|i| ServoScript::new(config.servos.ids[i], starts[i]))
        .collect()
}

/// Mid-range positions, distinct per servo.
pub fn mid_positions(config: &DaemonConfig) -> [u16; SERVO_COUNT] {
    std::array::from_fn(|i| {
        let (cw, ccw) = (config.servos.cw_limit[i], config.servos.ccw_limit[i]);
        cw + (ccw - cw) / 2 + i as u16
    })
}

/// One entry of the shared log.
#[derive(Debug, Clone, PartialEq)]
pub enum Rec {
    /// A PING to `id`.
    Ping {
        /// Addressed servo.
        id: u8,
        /// Whether it answered.
        answered: bool,
    },
    /// A READ to `id`; `reply` is `(error byte, data)` when it answered.
    Read {
        /// Addressed servo.
        id: u8,
        /// Start address.
        address: u8,
        /// Bytes asked for.
        length: u8,
        /// The answer, when one was sent.
        reply: Option<(u8, Vec<u8>)>,
    },
    /// A WRITE to `id`.
    Write {
        /// Addressed servo.
        id: u8,
        /// Start address.
        address: u8,
        /// Bytes written.
        data: Vec<u8>,
        /// Whether the servo took it (and answered).
        answered: bool,
    },
    /// A SYNC_WRITE as it was on the wire: `(id, data)` blocks.
    Sync {
        /// Start address.
        address: u8,
        /// The per-servo blocks.
        blocks: Vec<(u8, Vec<u8>)>,
    },
    /// Some other instruction packet, or a malformed one.
    OtherPacket(String),
    /// The bus task closed its end (the adapter vanished).
    BusDropped(Instant),
    /// An event the observer received.
    Event(DaemonEvent),
    /// A cycle the observer received.
    Cycle(CycleRec),
}

/// What the observer keeps of a [`CycleReport`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleRec {
    /// Cycle counter (skipped ticks included).
    pub tick: u32,
    /// Paused-clock instant at the end of the cycle.
    pub at: Instant,
    /// Goals planned this cycle.
    pub goals: Option<[u16; SERVO_COUNT]>,
    /// Whether they were a hold.
    pub holding: bool,
    /// Whether a fresh sample was used.
    pub sampled: bool,
    /// Overrun ticks so far.
    pub overruns: u32,
}

/// A log shared with a task.
pub type Log = Arc<Mutex<Vec<Rec>>>;

/// The observer's log: each record with the daemon's `BusSent` count when it was made.
pub type DaemonLog = Arc<Mutex<Vec<(u64, Rec)>>>;

/// The bus log (one record per packet, in arrival order) with the observer's records inserted
/// after the packets written before them.
pub fn merge(bus: Vec<Rec>, daemon: Vec<(u64, Rec)>) -> Vec<Rec> {
    let mut out = Vec::with_capacity(bus.len() + daemon.len());
    let mut packets = 0u64;
    let mut bus = bus.into_iter().peekable();
    for (sent, rec) in daemon {
        while packets < sent {
            let Some(r) = bus.next() else { break };
            if !matches!(r, Rec::BusDropped(_)) {
                packets += 1;
            }
            out.push(r);
        }
        out.push(rec);
    }
    out.extend(bus);
    out
}

/// The scripted bus: its task and what each servo applied.
pub struct ServoBus {
    /// The task (ends when the daemon's end closes, or at the scripted drop).
    pub task: JoinHandle<()>,
    /// Goal Positions each servo applied, in order, by ID.
    pub applied_goals: Arc<Mutex<BTreeMap<u8, Vec<u16>>>>,
}

struct Servo {
    script: ServoScript,
    regs: [u8; TABLE_LEN],
    requests: u32,
}

impl Servo {
    fn new(script: ServoScript, cw: u16, ccw: u16, return_delay_us: u32) -> Self {
        let mut regs = [0u8; TABLE_LEN];
        let put16 = |regs: &mut [u8; TABLE_LEN], a: u8, v: u16| {
            regs[usize::from(a)..usize::from(a) + 2].copy_from_slice(&v.to_le_bytes());
        };
        put16(&mut regs, reg::MODEL_NUMBER.address, 18);
        regs[usize::from(reg::FIRMWARE_VERSION.address)] = SERVO_FIRMWARE;
        regs[usize::from(reg::ID.address)] = script.id;
        regs[usize::from(reg::BAUD_RATE.address)] = 1;
        regs[usize::from(reg::RETURN_DELAY_TIME.address)] = (return_delay_us / 2) as u8;
        put16(&mut regs, reg::CW_ANGLE_LIMIT.address, cw);
        put16(&mut regs, reg::CCW_ANGLE_LIMIT.address, ccw);
        regs[usize::from(reg::STATUS_RETURN_LEVEL.address)] = 2;
        regs[usize::from(reg::TORQUE_ENABLE.address)] = 0;
        put16(&mut regs, reg::GOAL_POSITION.address, script.start);
        put16(&mut regs, reg::MOVING_SPEED.address, 0);
        put16(&mut regs, reg::PRESENT_POSITION.address, script.start);
        Self {
            script,
            regs,
            requests: 0,
        }
    }

    fn silent(&self, t: Duration) -> bool {
        self.script.silent.iter().any(|w| w.contains(t))
            || self
                .script
                .silent_after_requests
                .is_some_and(|n| self.requests > n)
    }

    fn error(&self, t: Duration) -> u8 {
        if self.script.overload.iter().any(|w| w.contains(t)) {
            ErrorBits::OVERLOAD
        } else {
            0
        }
    }

    fn delay(&self, t: Duration) -> Duration {
        match self.script.slow {
            Some((w, d)) if w.contains(t) => d,
            _ => Duration::ZERO,
        }
    }

    fn u16_at(&self, a: u8) -> u16 {
        let a = usize::from(a);
        u16::from_le_bytes([self.regs[a], self.regs[a + 1]])
    }

    /// Applies a write; returns the Goal Position when the write covered it.
    fn write(&mut self, address: u8, data: &[u8]) -> Option<u16> {
        for (k, &b) in data.iter().enumerate() {
            if let Some(r) = self.regs.get_mut(usize::from(address) + k) {
                *r = b;
            }
        }
        let goal = reg::GOAL_POSITION.address;
        let end = usize::from(address) + data.len();
        if address <= goal && end >= usize::from(goal) + 2 {
            let g = self.u16_at(goal);
            if self.script.present == Present::FollowGoal {
                let p = usize::from(reg::PRESENT_POSITION.address);
                self.regs[p..p + 2].copy_from_slice(&g.to_le_bytes());
            }
            return Some(g);
        }
        None
    }

    fn read(&mut self, address: u8, length: u8, t: Duration) -> Vec<u8> {
        let fixed = match (self.script.pushed, self.script.present) {
            (Some((from, v)), _) if t >= from => Some(v),
            (_, Present::Fixed(v)) => Some(v),
            _ => None,
        };
        if let Some(v) = fixed {
            let p = usize::from(reg::PRESENT_POSITION.address);
            self.regs[p..p + 2].copy_from_slice(&v.to_le_bytes());
        }
        (0..usize::from(length))
            .map(|k| {
                self.regs
                    .get(usize::from(address) + k)
                    .copied()
                    .unwrap_or(0)
            })
            .collect()
    }
}

/// Starts the scripted servos on `end`. Script times count from `base`; with `drop_at` the task
/// closes its end at that time (a vanished adapter).
pub fn spawn_servos(
    mut end: DuplexStream,
    config: &DaemonConfig,
    scripts: Vec<ServoScript>,
    base: Instant,
    drop_at: Option<Duration>,
    log: Log,
) -> ServoBus {
    let mut servos: BTreeMap<u8, Servo> = scripts
        .into_iter()
        .map(|s| {
            let i = config
                .servos
                .ids
                .iter()
                .position(|&id| id == s.id)
                .expect("scripted servo has a configured ID");
            let servo = Servo::new(
                s,
                config.servos.cw_limit[i],
                config.servos.ccw_limit[i],
                config.bus.return_delay_us,
            );
            (servo.script.id, servo)
        })
        .collect();
    let applied: Arc<Mutex<BTreeMap<u8, Vec<u16>>>> = Arc::default();
    let applied_goals = applied.clone();
    let task = tokio::spawn(async move {
        let mut dec = InstructionDecoder::new();
        let mut buf = [0u8; 1024];
        let drop_deadline = drop_at.map(|d| base + d);
        loop {
            let read = match drop_deadline {
                Some(deadline) => tokio::select! {
                    r = end.read(&mut buf) => r,
                    () = tokio::time::sleep_until(deadline) => {
                        log.lock().unwrap().push(Rec::BusDropped(Instant::now()));
                        return;
                    }
                },
                None => end.read(&mut buf).await,
            };
            let n = match read {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            dec.handle_bytes(&buf[..n]);
            while let Some(packet) = dec.poll() {
                let t = Instant::now().saturating_duration_since(base);
                let packet = match packet {
                    Ok(p) => p,
                    Err((id, e)) => {
                        log.lock()
                            .unwrap()
                            .push(Rec::OtherPacket(format!("malformed for {id}: {e}")));
                        continue;
                    }
                };
                if let Instruction::SyncWrite { address, .. } = packet.instruction {
                    let blocks: Vec<(u8, Vec<u8>)> = packet
                        .sync_write_blocks()
                        .map(|e| (e.id, e.data.to_vec()))
                        .collect();
                    for (id, data) in &blocks {
                        if let Some(s) = servos.get_mut(id) {
                            if !s.silent(t) {
                                if let Some(g) = s.write(address, data) {
                                    applied.lock().unwrap().entry(*id).or_default().push(g);
                                }
                            }
                        }
                    }
                    log.lock().unwrap().push(Rec::Sync { address, blocks });
                    continue;
                }
                let id = packet.id;
                let Some(s) = servos.get_mut(&id) else {
                    log.lock()
                        .unwrap()
                        .push(Rec::OtherPacket(format!("{packet:?}")));
                    continue;
                };
                s.requests += 1;
                let silent = s.silent(t);
                let error = s.error(t);
                let delay = s.delay(t);
                let (rec, data) = match packet.instruction {
                    Instruction::Ping => (
                        Rec::Ping {
                            id,
                            answered: !silent,
                        },
                        Vec::new(),
                    ),
                    Instruction::Read { address, length } => {
                        let data = if silent {
                            Vec::new()
                        } else {
                            s.read(address, length, t)
                        };
                        (
                            Rec::Read {
                                id,
                                address,
                                length,
                                reply: (!silent).then(|| (error, data.clone())),
                            },
                            data,
                        )
                    }
                    Instruction::Write { address, data } => {
                        if !silent {
                            if let Some(g) = s.write(address, data.as_slice()) {
                                applied.lock().unwrap().entry(id).or_default().push(g);
                            }
                        }
                        (
                            Rec::Write {
                                id,
                                address,
                                data: data.as_slice().to_vec(),
                                answered: !silent,
                            },
                            Vec::new(),
                        )
                    }
                    other => (Rec::OtherPacket(format!("{other:?}")), Vec::new()),
                };
                log.lock().unwrap().push(rec);
                if silent {
                    continue;
                }
                let reply = StatusPacket::new(id, ErrorBits(error), &data)
                    .unwrap()
                    .to_vec()
                    .unwrap();
                if !delay.is_zero() {
                    tokio::time::sleep(delay).await;
                }
                if end.write_all(&reply).await.is_err() {
                    return;
                }
            }
        }
    });
    ServoBus {
        task,
        applied_goals,
    }
}

/// Sensor content of a frame at board time `t`; the board fills in time, sequence and flags.
pub type SensorFn = Box<dyn FnMut(Duration) -> SensorFrame + Send>;

/// A level IMU (accel `[0, 0, 16384]`), these FSR counts and a fresh, valid range.
pub fn level(range_mm: u16, fsr: [u16; 4]) -> SensorFrame {
    SensorFrame {
        accel: [0, 0, 16384],
        fsr,
        range_mm,
        range_status: RangeStatus(RangeStatus::FRESH | RangeStatus::VALID),
        ..SensorFrame::default()
    }
}

/// In flight: level, 700 mm, no contact.
pub fn flight() -> SensorFn {
    Box::new(|_| level(700, [0; 4]))
}

/// Landing: 200 mm, level, the left front foot pressing at the force set-point (400), the
/// other legs in the air, so stage 1 extends three legs every cycle until their stroke ends.
pub fn touching() -> SensorFn {
    Box::new(|_| level(200, [400, 0, 0, 0]))
}

/// Random-ish input from a fixed seed: a noisy descent from 900 mm to the ground and up again,
/// tilts of up to about 10 degrees, gyro noise, FSR counts anywhere in 0..1200.
pub fn random_ish(seed: u64) -> SensorFn {
    let mut state = seed;
    let mut next = move || {
        // Knuth's MMIX LCG; the high bits are random enough here.
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 33) as u32
    };
    Box::new(move |t| {
        let ms = t.as_millis() as i64;
        // 900 mm down to 0 in 6 s, then back up: every band is visited.
        let phase = ms % 12_000;
        let base = if phase < 6_000 {
            900 - phase * 900 / 6_000
        } else {
            (phase - 6_000) * 900 / 6_000
        };
        let noise = |n: u32, amp: i64| i64::from(n % (2 * amp as u32 + 1)) - amp;
        let range = (base + noise(next(), 60)).clamp(0, 2000) as u16;
        let ax = noise(next(), 2_800) as i16;
        let ay = noise(next(), 2_800) as i16;
        let az = (16_384 + noise(next(), 1_500)) as i16;
        let gyro = [
            noise(next(), 400) as i16,
            noise(next(), 400) as i16,
            noise(next(), 100) as i16,
        ];
        let fsr = std::array::from_fn(|_| (next() % 1_200) as u16);
        let status = if next() % 10 == 0 {
            // Now and then a stale range.
            RangeStatus(RangeStatus::VALID)
        } else {
            RangeStatus(RangeStatus::FRESH | RangeStatus::VALID)
        };
        SensorFrame {
            accel: [ax, ay, az],
            gyro,
            fsr,
            range_mm: range,
            range_status: status,
            ..SensorFrame::default()
        }
    })
}

/// The scripted board.
pub struct BoardScript {
    /// Realtime: stream every `period` of the paused clock; lockstep: one frame per heartbeat.
    pub pacing: Pacing,
    /// Stream period until the host sets a stream rate (realtime).
    pub period: Duration,
    /// No sensor frames while the board time is in one of these windows.
    pub silent: Vec<Window>,
    /// Frame content.
    pub sensors: SensorFn,
}

impl BoardScript {
    /// A board streaming `sensors` at the control rate until the host sets its stream rate.
    pub fn new(config: &DaemonConfig, pacing: Pacing, sensors: SensorFn) -> Self {
        Self {
            pacing,
            period: config.period(),
            silent: Vec::new(),
            sensors,
        }
    }
}

/// A stream of `period` whose ticks sit half a period off the multiples of `period` from
/// `base` (so a frame never shares an instant with a daemon cycle when the cycle period is a
/// multiple of it), starting at the first such tick after now.
fn stream(base: Instant, period: Duration) -> tokio::time::Interval {
    let phase = period / 2;
    let since = Instant::now().saturating_duration_since(base + phase);
    let k = since.as_nanos().div_ceil(period.as_nanos().max(1));
    let start = base + phase + period * u32::try_from(k).unwrap();
    tokio::time::interval_at(start, period)
}

/// One sensor frame on the wire, stamped with board time `t`.
fn sensor_frame(script: &mut BoardScript, t: Duration, seq: &mut u16) -> Vec<u8> {
    let mut f = (script.sensors)(t);
    f.board_time_us = t.as_micros() as u32;
    f.seq = *seq;
    f.flags = BoardFlags(BoardFlags::IMU_OK | BoardFlags::TOF_OK);
    *seq = seq.wrapping_add(1);
    encode_board_to_vec(&BoardMessage::Sensor(f))
}

/// What the board received and sent.
#[derive(Debug, Default)]
pub struct BoardLog {
    /// SetLed commands with their arrival instant.
    pub leds: Vec<(Instant, LedMode)>,
    /// SetStreamRate commands.
    pub stream_rates: Vec<u16>,
    /// Heartbeats `(instant, tick, until_us)`.
    pub heartbeats: Vec<(Instant, u32, u32)>,
    /// Sensor frames sent.
    pub frames: u32,
}

/// The scripted board: its task and its log.
pub struct Board {
    /// The task (ends when the daemon's end closes).
    pub task: JoinHandle<()>,
    /// What it saw.
    pub log: Arc<Mutex<BoardLog>>,
}

/// Starts the scripted board on `end`; board time counts from `base`.
pub fn spawn_board(mut end: DuplexStream, mut script: BoardScript, base: Instant) -> Board {
    let log: Arc<Mutex<BoardLog>> = Arc::default();
    let board_log = log.clone();
    let task = tokio::spawn(async move {
        let mut dec = HostDecoder::new();
        let mut buf = [0u8; 1024];
        let mut seq: u16 = 0;
        let mut interval = stream(base, script.period);
        let mut rate_hz: Option<u16> = None;
        loop {
            let streaming = script.pacing == Pacing::Realtime && rate_hz != Some(0);
            let n = tokio::select! {
                _ = interval.tick(), if streaming => {
                    let t = Instant::now().saturating_duration_since(base);
                    if script.silent.iter().any(|w| w.contains(t)) {
                        continue;
                    }
                    let bytes = sensor_frame(&mut script, t, &mut seq);
                    if end.write_all(&bytes).await.is_err() {
                        return;
                    }
                    log.lock().unwrap().frames += 1;
                    continue;
                }
                r = end.read(&mut buf) => match r {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                },
            };
            dec.handle_bytes(&buf[..n]);
            while let Some(msg) = dec.poll() {
                let Ok(msg) = msg else { continue };
                let now = Instant::now();
                match msg {
                    HostMessage::SetLed(mode) => log.lock().unwrap().leds.push((now, mode)),
                    HostMessage::SetStreamRate(hz) => {
                        log.lock().unwrap().stream_rates.push(hz);
                        rate_hz = Some(hz);
                        if hz > 0 {
                            interval = stream(base, Duration::from_secs(1) / u32::from(hz));
                        }
                    }
                    HostMessage::Heartbeat { tick, until_us } => {
                        log.lock().unwrap().heartbeats.push((now, tick, until_us));
                        if script.pacing == Pacing::Lockstep {
                            let t = Duration::from_micros(u64::from(until_us));
                            if script.silent.iter().any(|w| w.contains(t)) {
                                continue;
                            }
                            let bytes = sensor_frame(&mut script, t, &mut seq);
                            if end.write_all(&bytes).await.is_err() {
                                return;
                            }
                            log.lock().unwrap().frames += 1;
                        }
                    }
                    HostMessage::RequestStatus | HostMessage::ToBus(_) => {}
                }
            }
        }
    });
    Board {
        task,
        log: board_log,
    }
}

/// Records the daemon's events and cycles, stamped with its `BusSent` count; optionally raises
/// the stop signal once a cycle reaches a tick.
pub struct Recorder {
    /// The observer's log.
    pub log: DaemonLog,
    /// The daemon's health counters.
    pub health: Arc<LinkHealth>,
    /// `(tick, sender)`: set the stop signal from that cycle on.
    pub stop: Option<(u32, watch::Sender<bool>)>,
}

impl Recorder {
    /// A recorder into `log`, stamping with `health`'s `BusSent`.
    pub fn new(log: DaemonLog, health: Arc<LinkHealth>) -> Self {
        Self {
            log,
            health,
            stop: None,
        }
    }

    fn push(&self, rec: Rec) {
        let sent = self.health.get(Counter::BusSent);
        self.log.lock().unwrap().push((sent, rec));
    }
}

impl Observer for Recorder {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        self.push(Rec::Cycle(CycleRec {
            tick: report.tick,
            at: Instant::now(),
            goals: report.goals.map(|g| *g.ticks()),
            holding: report.holding,
            sampled: report.sample.is_some(),
            overruns: report.faults.overruns,
        }));
        if let Some((at, tx)) = &self.stop {
            if report.tick >= *at {
                tx.send_replace(true);
            }
        }
    }

    fn on_event(&mut self, _host_time: Duration, _board_time_us: Option<u64>, event: &DaemonEvent) {
        self.push(Rec::Event(*event));
    }
}

/// The goals of every Goal Position SYNC_WRITE on the wire, with their log index, in the
/// configured servo order.
pub fn goal_syncs(log: &[Rec], config: &DaemonConfig) -> Vec<(usize, [u16; SERVO_COUNT])> {
    log.iter()
        .enumerate()
        .filter_map(|(k, r)| match r {
            Rec::Sync { address, blocks } if *address == reg::GOAL_POSITION.address => {
                let goals = std::array::from_fn(|i| {
                    let id = config.servos.ids[i];
                    let (_, d) = blocks
                        .iter()
                        .find(|(b, _)| *b == id)
                        .expect("every servo in the goal SYNC_WRITE");
                    assert_eq!(d.len(), 2, "goal blocks are 2 bytes");
                    u16::from_le_bytes([d[0], d[1]])
                });
                Some((k, goals))
            }
            _ => None,
        })
        .collect()
}

/// The Present Position servo `id` last reported before log index `before`.
pub fn last_present_before(log: &[Rec], id: u8, before: usize) -> Option<u16> {
    log[..before].iter().rev().find_map(|r| match r {
        Rec::Read {
            id: rid,
            address,
            reply: Some((_, d)),
            ..
        } if *rid == id && *address == reg::PRESENT_POSITION.address => {
            Some(u16::from_le_bytes([d[0], d[1]]))
        }
        _ => None,
    })
}

/// The configured clamp of servo index `i`.
pub fn clamp(config: &DaemonConfig, i: usize, v: u16) -> u16 {
    v.clamp(config.servos.cw_limit[i], config.servos.ccw_limit[i])
}

/// The hold the daemon should write when it starts holding at log index `at`: the last known
/// positions, clamped.
pub fn expected_hold(log: &[Rec], config: &DaemonConfig, at: usize) -> [u16; SERVO_COUNT] {
    std::array::from_fn(|i| {
        let id = config.servos.ids[i];
        let p = last_present_before(log, id, at).expect("a position was read before the hold");
        clamp(config, i, p)
    })
}

/// Index of the first log entry at or after `from` matching `pred`.
pub fn find_from(log: &[Rec], from: usize, pred: impl Fn(&Rec) -> bool) -> Option<usize> {
    log.iter()
        .enumerate()
        .skip(from)
        .find(|(_, r)| pred(r))
        .map(|(k, _)| k)
}

/// The goal SYNC_WRITEs of each cycle (those after the previous cycle's report and up to this
/// cycle's), one group per cycle report; writes before `after` (start-up) are left out.
pub fn goal_syncs_by_cycle(
    log: &[Rec],
    config: &DaemonConfig,
    after: usize,
) -> Vec<Vec<[u16; SERVO_COUNT]>> {
    let syncs = goal_syncs(log, config);
    let mut groups = Vec::new();
    let mut prev = after;
    for (k, r) in log.iter().enumerate() {
        if matches!(r, Rec::Cycle(_)) && k > after {
            groups.push(
                syncs
                    .iter()
                    .filter(|(s, _)| *s > prev && *s < k)
                    .map(|(_, g)| *g)
                    .collect(),
            );
            prev = k;
        }
    }
    groups
}

/// How many cycles before log index `before` servo `id` was asked for its Present Position and
/// never answered (a retry within the cycle is the same miss).
pub fn missed_cycles(log: &[Rec], id: u8, before: usize) -> usize {
    let mut missed = 0;
    let (mut asked, mut answered) = (false, false);
    for r in &log[..before] {
        match r {
            Rec::Read {
                id: rid,
                address,
                reply,
                ..
            } if *rid == id && *address == reg::PRESENT_POSITION.address => {
                asked = true;
                answered |= reply.is_some();
            }
            Rec::Cycle(_) => {
                if asked && !answered {
                    missed += 1;
                }
                (asked, answered) = (false, false);
            }
            _ => {}
        }
    }
    if asked && !answered {
        missed += 1;
    }
    missed
}

/// The cycle records, in order.
pub fn cycles(log: &[Rec]) -> Vec<CycleRec> {
    log.iter()
        .filter_map(|r| match r {
            Rec::Cycle(c) => Some(*c),
            _ => None,
        })
        .collect()
}
