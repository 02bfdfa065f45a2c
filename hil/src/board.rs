//! The virtual board: the prototype's OpenCM9.04 with its sensors, the eight servos on its
//! Dynamixel bus and the plant they move, as one sans-IO state machine.
//!
//! No threads, no I/O, no clock reads: bytes go in through [`VirtualBoard::handle_host_bytes`] and
//! [`VirtualBoard::handle_bus_bytes`], come out of [`VirtualBoard::poll_host_transmit`] and
//! [`VirtualBoard::poll_bus_transmit`], and simulated time moves only through
//! [`VirtualBoard::advance_to`] ([`Pacing::Realtime`], driven by the I/O layer) or, in
//! [`Pacing::Lockstep`], through the host's heartbeats.
//!
//! # Time
//!
//! The plant steps at its `dt` (1 ms by default). Servos are updated at every plant step, before
//! the plant integrates the torques they produce. Sensor frames fall due at the multiples of the
//! stream period (`k * 1e6 / rate` us of simulated time) and carry the state of the last plant step
//! at or before that instant, stamped with the instant itself; status frames fall due every second.
//! The board clock is the simulated time plus the configured offset, as a wrapping u32.
//!
//! # Lockstep
//!
//! A `Heartbeat { until_us }` advances the board to `until_us` (board time, unwrapped to the
//! nearest instant) and so emits the frames due in (previous time, until_us]; with the stream rate
//! equal to the host's control rate that is exactly one frame, stamped `until_us`. Bus requests are
//! answered at once, at the current simulated time.
//!
//! # Arrangements
//!
//! [`Arrangement::Split`]: Dynamixel bytes on their own link ([`VirtualBoard::handle_bus_bytes`] /
//! [`VirtualBoard::poll_bus_transmit`]). [`Arrangement::Single`]: they travel inside
//! `ToBus` / `FromBus` telemetry frames, one `FromBus` frame per status packet.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use landing_gear_protocol::link::{Arrangement, Pacing};
use landing_gear_protocol::telemetry::{
    self, board as board_consts, BoardFlags, BoardMessage, BoardStatus, BusChunk, HostDecoder,
    HostMessage, LedMode, SensorFrame, MAX_WIRE_FRAME_LEN,
};

use crate::plant::{AnyPlant, GroundTruth, Plant};
use crate::scenario::{Scenario, ScenarioError};
use crate::sensors::{SensorError, SensorSuite};
use crate::servo::{GoalWatch, ServoBus, ServoParams, SERVO_COUNT};

/// Bytes the board holds for the host before it starts losing them (counted in `tx_overruns`):
/// about a second of sensor frames at 1 kHz.
const HOST_TX_CAPACITY: usize = 64 * 1024;
/// A partial Dynamixel packet is dropped after this long without a byte (AX firmware). Measured in
/// board time, so in lockstep only the host's heartbeats make such a gap.
const BUS_INTER_BYTE_TIMEOUT_US: u64 = 100_000;
/// Random stream of the telemetry-loss hook (the sensors use streams 1..=6).
const STREAM_TELEMETRY_LOSS: u64 = 100;

/// Errors building a virtual board.
#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    /// The scenario's plant could not be built.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The scenario's sensor settings are invalid.
    #[error("scenario {scenario}: {source}")]
    Sensors {
        /// Scenario name.
        scenario: String,
        /// What is wrong.
        #[source]
        source: SensorError,
    },
    /// The plant's step is not a positive whole number of microseconds.
    #[error("plant step {dt} s is not a positive whole number of microseconds")]
    PlantStep {
        /// The step, s.
        dt: f64,
    },
}

/// Counters a [`BoardStatus`] reports, plus the simulator's own.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BoardCounters {
    /// Sensor frames generated (lost ones included).
    pub sensor_frames: u64,
    /// Sensor frames dropped by the telemetry-loss hooks.
    pub sensor_frames_dropped: u64,
    /// Status frames sent.
    pub status_frames: u64,
    /// Host messages rejected by the decoder.
    pub host_frames_rejected: u64,
    /// Bytes lost because the host did not read the board's output.
    pub tx_overruns: u64,
    /// Dynamixel bytes lost on the pass-through.
    pub bus_overruns: u64,
    /// Heartbeats received.
    pub heartbeats: u64,
}

/// The virtual board.
#[derive(Debug)]
pub struct VirtualBoard {
    plant: AnyPlant,
    bus: ServoBus,
    sensors: SensorSuite,
    tof_offset_body: Vector3<f64>,
    arrangement: Arrangement,
    pacing: Pacing,
    host_decoder: HostDecoder,
    host_tx: Vec<u8>,
    /// Simulated time, us.
    now_us: u64,
    /// Time of the plant's state, us (a whole number of steps).
    plant_us: u64,
    dt_us: u64,
    stream_rate_hz: u16,
    /// Index k of the next sensor frame, due at k * 1e6 / rate us.
    next_frame: u64,
    next_status_us: u64,
    seq: u16,
    led: LedMode,
    led_since_us: u64,
    last_heartbeat_us: Option<u64>,
    present: bool,
    drop_sensor_frames: u32,
    loss_probability: f64,
    loss_rng: ChaCha8Rng,
    lockstep_output: bool,
    last_bus_byte_us: u64,
    counters: BoardCounters,
    frame_buf: [u8; MAX_WIRE_FRAME_LEN],
}

impl VirtualBoard {
    /// A board for `scenario` (plant, terrain, rig, initial state, sensor settings), powered up at
    /// time 0 with the prototype's servo EEPROM (IDs 1..=8, App. C angle limits), torque off,
    /// streaming at the default rate, paced in real time ([`Pacing::Realtime`]). `seed` drives
    /// every random source.
    pub fn new(
        scenario: &Scenario,
        arrangement: Arrangement,
        seed: u64,
    ) -> Result<Self, BoardError> {
        let plant = scenario.build_any_plant()?;
        let sensors =
            SensorSuite::new(&scenario.sensors, seed).map_err(|source| BoardError::Sensors {
                scenario: scenario.name.clone(),
                source,
            })?;
        Self::with_any_plant(plant, sensors, scenario.servo_params(), arrangement, seed)
    }

    /// A board around an already built plant and sensor suite.
    pub fn with_plant(
        plant: Plant,
        sensors: SensorSuite,
        servo_params: ServoParams,
        arrangement: Arrangement,
        seed: u64,
    ) -> Result<Self, BoardError> {
        Self::with_any_plant(
            AnyPlant::Full(Box::new(plant)),
            sensors,
            servo_params,
            arrangement,
            seed,
        )
    }

    /// A board around either plant. With the planar model only the servos of legs 0 and 1
    /// (IDs 1-4: left hip, left knee, right hip, right knee) are on the bus; IDs 5-8 are not
    /// fitted and never answer (docs/CONVENTIONS.md, "Planar model").
    pub fn with_any_plant(
        plant: AnyPlant,
        sensors: SensorSuite,
        servo_params: ServoParams,
        arrangement: Arrangement,
        seed: u64,
    ) -> Result<Self, BoardError> {
        let dt = plant.dt();
        let dt_us_f = dt * 1e6;
        if !(dt_us_f.is_finite() && dt_us_f >= 1.0 && (dt_us_f - dt_us_f.round()).abs() < 1e-6) {
            return Err(BoardError::PlantStep { dt });
        }
        let dt_us = dt_us_f.round() as u64;
        let mut bus = ServoBus::prototype(&servo_params, &plant.joint_angles());
        for leg in plant.legs()..4 {
            for joint in 0..2 {
                bus.servo_mut(leg, joint).set_silent(true);
            }
        }
        let size = plant.params().body.size;
        let tof_offset_body = match sensors.tof.offset_body_m() {
            Some([x, y, z]) => Vector3::new(x, y, z),
            None => Vector3::new(0.0, 0.0, -size[2] / 2.0),
        };
        let mut loss_rng = ChaCha8Rng::seed_from_u64(seed);
        loss_rng.set_stream(STREAM_TELEMETRY_LOSS);
        let stream_rate_hz = board_consts::DEFAULT_STREAM_RATE_HZ;
        let mut board = Self {
            plant,
            bus,
            sensors,
            tof_offset_body,
            arrangement,
            pacing: Pacing::Realtime,
            host_decoder: HostDecoder::new(),
            host_tx: Vec::with_capacity(HOST_TX_CAPACITY),
            now_us: 0,
            plant_us: 0,
            dt_us,
            stream_rate_hz,
            next_frame: 1,
            next_status_us: u64::from(board_consts::STATUS_PERIOD_US),
            seq: 0,
            led: LedMode::Off,
            led_since_us: 0,
            last_heartbeat_us: None,
            present: true,
            drop_sensor_frames: 0,
            loss_probability: 0.0,
            loss_rng,
            lockstep_output: false,
            last_bus_byte_us: 0,
            counters: BoardCounters::default(),
            frame_buf: [0; MAX_WIRE_FRAME_LEN],
        };
        // Fill the servos' present values and the sensors' state for time 0.
        board
            .bus
            .step(&board.plant.joint_angles(), &board.plant.joint_rates(), 0.0);
        Ok(board)
    }

    /// Bytes from the host on the telemetry link (the single link in [`Arrangement::Single`]).
    pub fn handle_host_bytes(&mut self, bytes: &[u8]) {
        if !self.present && self.pacing != Pacing::Lockstep {
            return;
        }
        // The decoder holds DECODER_BUFFER_LEN bytes between polls.
        for chunk in bytes.chunks(telemetry::DECODER_BUFFER_LEN / 2) {
            self.host_decoder.handle_bytes(chunk);
            while let Some(msg) = self.host_decoder.poll() {
                match msg {
                    // An absent board hears nothing, but in lockstep the heartbeats are the
                    // simulation's clock: time must still pass or the board never comes back.
                    Ok(HostMessage::Heartbeat { until_us, .. }) if !self.present => {
                        let target = self.sensors.clock.unwrap_near(until_us, self.now_us);
                        if target > self.now_us {
                            self.advance_to(target);
                        }
                    }
                    Ok(_) if !self.present => {}
                    Ok(msg) => self.handle_host_message(msg),
                    Err(e) => {
                        self.counters.host_frames_rejected += 1;
                        tracing::debug!(error = %e, "host frame rejected");
                    }
                }
            }
        }
    }

    fn handle_host_message(&mut self, msg: HostMessage) {
        match msg {
            HostMessage::SetLed(mode) => {
                if mode != self.led {
                    self.led = mode;
                    self.led_since_us = self.now_us;
                }
            }
            HostMessage::SetStreamRate(rate) => self.set_stream_rate(rate),
            HostMessage::Heartbeat { until_us, .. } => {
                self.counters.heartbeats += 1;
                self.last_heartbeat_us = Some(self.now_us);
                if self.pacing == Pacing::Lockstep {
                    let target = self.sensors.clock.unwrap_near(until_us, self.now_us);
                    if target > self.now_us {
                        self.advance_to(target);
                        self.lockstep_output = true;
                    }
                    self.last_heartbeat_us = Some(self.now_us);
                }
            }
            HostMessage::RequestStatus => self.send_status(),
            HostMessage::ToBus(chunk) => match self.arrangement {
                Arrangement::Single => {
                    self.feed_bus(chunk.as_slice());
                    self.forward_bus_replies();
                }
                Arrangement::Split => {
                    self.counters.bus_overruns += chunk.as_slice().len() as u64;
                    tracing::debug!("ToBus frame on a split-arrangement board ignored");
                }
            },
        }
    }

    /// Bytes from the master on the Dynamixel link ([`Arrangement::Split`]; ignored otherwise).
    pub fn handle_bus_bytes(&mut self, bytes: &[u8]) {
        if self.arrangement != Arrangement::Split {
            return;
        }
        self.feed_bus(bytes);
    }

    /// Bytes for the servos. A servo that has seen `FF FF ID LEN` waits for all LEN bytes (see
    /// [`ServoBus`]); only a gap of more than [`BUS_INTER_BYTE_TIMEOUT_US`] of board time since the
    /// previous byte drops a partial packet, checked when the next bytes come.
    fn feed_bus(&mut self, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        if self.bus.decoder_buffered() > 0
            && self.now_us.saturating_sub(self.last_bus_byte_us) > BUS_INTER_BYTE_TIMEOUT_US
        {
            self.bus.reset_decoder();
        }
        self.last_bus_byte_us = self.now_us;
        self.bus.handle_bytes(bytes);
    }

    /// Single link: every queued status packet goes to the host in its own `FromBus` frame.
    fn forward_bus_replies(&mut self) {
        while let Some(reply) = self.bus.poll_reply() {
            let (chunk, taken) = BusChunk::from_slice(reply.bytes());
            if taken < reply.bytes().len() {
                self.counters.bus_overruns += (reply.bytes().len() - taken) as u64;
            }
            self.send(&BoardMessage::FromBus(chunk));
        }
    }

    /// Appends the bytes the board sends to the host (telemetry or single link) to `out`.
    pub fn poll_host_transmit(&mut self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.host_tx);
        self.host_tx.clear();
        self.lockstep_output = false;
    }

    /// Appends the next status packet for the Dynamixel link to `out` and returns the replying
    /// servo's Return Delay Time (us), so an I/O layer with bus timing can hold it back; `None`
    /// when no reply is pending (always in [`Arrangement::Single`]).
    pub fn poll_bus_transmit(&mut self, out: &mut Vec<u8>) -> Option<u32> {
        if self.arrangement != Arrangement::Split {
            return None;
        }
        self.bus.poll_transmit(out)
    }

    /// Advances simulated time to `t_us` (no-op if not ahead): plant steps at its `dt`, servos
    /// updated every step, sensor frames at the stream rate and a status frame every second.
    pub fn advance_to(&mut self, t_us: u64) {
        if t_us <= self.now_us {
            return;
        }
        loop {
            let next_step_us = self.plant_us + self.dt_us;
            // Frames due before the next step see the state of the current one.
            self.emit_due(t_us.min(next_step_us - 1));
            if next_step_us > t_us {
                break;
            }
            self.step_plant();
            self.plant_us = next_step_us;
        }
        self.now_us = t_us;
    }

    fn step_plant(&mut self) {
        let dt = self.plant.dt();
        let torque = self
            .bus
            .step(&self.plant.joint_angles(), &self.plant.joint_rates(), dt);
        self.plant.step(&torque);
        let t = self.plant_us + self.dt_us;
        let forces = self.plant.foot_normal_forces();
        let plant = &self.plant;
        let offset = self.tof_offset_body;
        self.sensors
            .step(t, dt, &forces, || plant.range_along_body_axis(offset));
    }

    /// Emits the sensor and status frames due at or before `until_us`, in time order.
    fn emit_due(&mut self, until_us: u64) {
        loop {
            let frame_due = self.frame_due_us();
            let status_due = self.next_status_us;
            match frame_due {
                Some(f) if f <= until_us && f <= status_due => {
                    self.next_frame += 1;
                    self.emit_sensor_frame(f);
                }
                _ if status_due <= until_us => {
                    self.next_status_us += u64::from(board_consts::STATUS_PERIOD_US);
                    self.emit_status(status_due);
                }
                _ => return,
            }
        }
    }

    fn frame_due_us(&self) -> Option<u64> {
        (self.stream_rate_hz > 0)
            .then(|| self.next_frame * 1_000_000 / u64::from(self.stream_rate_hz))
    }

    fn emit_sensor_frame(&mut self, t_us: u64) {
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        self.counters.sensor_frames += 1;
        let imu = self.sensors.read_imu(
            &self.plant.specific_force_body(),
            &self.plant.angular_velocity_body(),
        );
        let fsr = self.sensors.read_fsr();
        let tof = self.sensors.tof.read();
        let frame = SensorFrame {
            board_time_us: self.sensors.clock.read(t_us),
            seq,
            accel: imu.accel,
            gyro: imu.gyro,
            imu_temp: imu.temp,
            fsr,
            range_mm: tof.range_mm,
            range_status: tof.status,
            flags: self.flags_at(t_us),
        };
        if self.drop_sensor_frames > 0 {
            self.drop_sensor_frames -= 1;
            self.counters.sensor_frames_dropped += 1;
            return;
        }
        if self.lose_frame() {
            self.counters.sensor_frames_dropped += 1;
            return;
        }
        self.send(&BoardMessage::Sensor(frame));
    }

    fn lose_frame(&mut self) -> bool {
        self.loss_probability > 0.0 && self.loss_rng.gen::<f64>() < self.loss_probability
    }

    fn emit_status(&mut self, t_us: u64) {
        if self.lose_frame() {
            return;
        }
        let status = self.status_at(t_us);
        self.counters.status_frames += 1;
        self.send(&BoardMessage::Status(status));
    }

    fn send_status(&mut self) {
        let status = self.status_at(self.now_us);
        self.counters.status_frames += 1;
        self.send(&BoardMessage::Status(status));
    }

    /// Encodes a message into the host buffer; lost (and counted) when the board is absent or the
    /// host has not read the buffer.
    fn send(&mut self, msg: &BoardMessage) {
        if !self.present {
            return;
        }
        let Ok(n) = telemetry::encode_board(msg, &mut self.frame_buf) else {
            return;
        };
        if self.host_tx.len() + n > HOST_TX_CAPACITY {
            self.counters.tx_overruns += n as u64;
            return;
        }
        self.host_tx.extend_from_slice(&self.frame_buf[..n]);
    }

    /// Status flags at simulated time `t_us`.
    fn flags_at(&self, t_us: u64) -> BoardFlags {
        let mut f = BoardFlags::IMU_OK;
        if self.sensors.tof.is_ok() {
            f |= BoardFlags::TOF_OK;
        }
        if self.led_lit_at(t_us) {
            f |= BoardFlags::LED_LIT;
        }
        let expired = match self.last_heartbeat_us {
            None => true,
            Some(h) => t_us.saturating_sub(h) > u64::from(board_consts::WATCHDOG_TIMEOUT_US),
        };
        if expired {
            f |= BoardFlags::WATCHDOG_EXPIRED;
        }
        if self.arrangement == Arrangement::Single {
            f |= BoardFlags::BUS_PASSTHROUGH;
        }
        BoardFlags(f)
    }

    fn led_lit_at(&self, t_us: u64) -> bool {
        match self.led {
            LedMode::Off => false,
            LedMode::On => true,
            // The firmware toggles every 150 ms, starting lit.
            LedMode::Blink => {
                let half = u64::from(board_consts::LED_BLINK_HALF_PERIOD_US);
                (t_us.saturating_sub(self.led_since_us) / half).is_multiple_of(2)
            }
        }
    }

    fn status_at(&self, t_us: u64) -> BoardStatus {
        let rx = self.host_decoder.stats();
        BoardStatus {
            board_time_us: self.sensors.clock.read(t_us),
            firmware: board_consts::FIRMWARE_VERSION,
            rx_dropped_bytes: saturate_u32(rx.dropped_bytes),
            rx_crc_failures: saturate_u32(rx.crc_failures),
            tx_overruns: saturate_u32(self.counters.tx_overruns),
            bus_overruns: saturate_u32(self.counters.bus_overruns),
            stream_rate_hz: self.stream_rate_hz,
        }
    }

    /// The health report the board would send now.
    pub fn status(&self) -> BoardStatus {
        self.status_at(self.now_us)
    }

    /// Sets the sensor stream rate (Hz, clamped to the board maximum; 0 stops streaming). The next
    /// frame falls due at the first multiple of the new period after now.
    pub fn set_stream_rate(&mut self, rate_hz: u16) {
        let rate = rate_hz.min(board_consts::MAX_STREAM_RATE_HZ);
        self.stream_rate_hz = rate;
        if rate > 0 {
            self.next_frame = self.now_us * u64::from(rate) / 1_000_000 + 1;
        }
    }

    /// Current sensor stream rate, Hz.
    pub fn stream_rate_hz(&self) -> u16 {
        self.stream_rate_hz
    }

    /// Who moves time: the I/O layer ([`Pacing::Realtime`], through
    /// [`advance_to`](Self::advance_to)) or the host's heartbeats ([`Pacing::Lockstep`]).
    pub fn pacing(&self) -> Pacing {
        self.pacing
    }

    /// Switches who moves time.
    pub fn set_pacing(&mut self, pacing: Pacing) {
        self.pacing = pacing;
    }

    /// True when, in lockstep, a heartbeat advanced the board and the frames it produced have not
    /// been taken by [`poll_host_transmit`](Self::poll_host_transmit) yet.
    pub fn lockstep_pending(&self) -> bool {
        self.lockstep_output
    }

    /// The arrangement the board was built for.
    pub fn arrangement(&self) -> Arrangement {
        self.arrangement
    }

    /// Simulated time, us.
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// The board clock now (wrapping u32 us), as stamped on frames.
    pub fn board_time_us(&self) -> u32 {
        self.sensors.clock.read(self.now_us)
    }

    /// Everything the simulator knows (not visible to the host).
    pub fn truth(&self) -> GroundTruth {
        self.plant.truth()
    }

    /// The plant.
    pub fn plant(&self) -> &AnyPlant {
        &self.plant
    }

    /// The servo bus.
    pub fn servos(&self) -> &ServoBus {
        &self.bus
    }

    /// The servo bus, for fault hooks ([`crate::servo::EmulatedServo::set_silent`],
    /// [`crate::servo::EmulatedServo::force_overload`]).
    pub fn servos_mut(&mut self) -> &mut ServoBus {
        &mut self.bus
    }

    /// The Goal Position values each servo was sent (simulator-side ground truth of what the
    /// master commanded; see [`GoalWatch`]), index 2 * leg + joint = ID - 1.
    pub fn goal_watch(&self) -> [GoalWatch; SERVO_COUNT] {
        self.bus.goal_watch()
    }

    /// The sensors (e.g. [`crate::sensors::Vl53l0x::set_failed`]).
    pub fn sensors_mut(&mut self) -> &mut SensorSuite {
        &mut self.sensors
    }

    /// Fault hook: an absent board (USB unplugged) neither sends nor hears telemetry (nor, on a
    /// single link, bus bytes); it keeps running, so sequence numbers show the frames missed.
    /// Output pending when it disappears is lost.
    pub fn set_board_present(&mut self, present: bool) {
        if !present {
            self.host_tx.clear();
            self.host_decoder.reset();
        }
        self.present = present;
    }

    /// True unless [`set_board_present`](Self::set_board_present)`(false)`.
    pub fn board_present(&self) -> bool {
        self.present
    }

    /// Fault hook: the next `n` sensor frames are generated (their sequence numbers used) but lost.
    pub fn drop_next_sensor_frames(&mut self, n: u32) {
        self.drop_sensor_frames = self.drop_sensor_frames.saturating_add(n);
    }

    /// Fault hook: each sensor and status frame is lost with probability `p` (clamped to 0..=1;
    /// seeded, so reproducible). Bus pass-through frames are not affected.
    pub fn set_telemetry_loss(&mut self, p: f64) {
        self.loss_probability = if p.is_finite() {
            p.clamp(0.0, 1.0)
        } else {
            0.0
        };
    }

    /// The landing LED mode the host set.
    pub fn led(&self) -> LedMode {
        self.led
    }

    /// True when the landing LED is lit now.
    pub fn led_lit(&self) -> bool {
        self.led_lit_at(self.now_us)
    }

    /// Board and simulator counters.
    pub fn counters(&self) -> BoardCounters {
        self.counters
    }
}

fn saturate_u32(v: u64) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}
