//! One emulated AX-18A: control-table semantics and the motor behind them.
//!
//! # Motor model (per plant step, output side of the 254:1 gearbox)
//!
//! Position controller (the AX compliance curve, e-manual "Compliance"): with the set-point `s`
//! and the 10-bit Present Position `p` (ticks), `e = s - p`; on the CW side of the set-point
//! (`e > 0`) the CW margin `m` and slope `k` apply, on the CCW side the CCW ones:
//!
//! ```text
//! |e| <= m          : drive u = 0
//! |e| >  m          : u = sign(e) * (P + (L - P) * min(1, (|e| - m) / k))
//! ```
//!
//! with `L` = Torque Limit / 1023, `P` = min(Punch, Torque Limit) / 1023 and `k` the slope's
//! representative value (2, 4, ..., 128 ticks, e-manual table): zero torque inside the margin, a
//! step to the punch at its edge, a ramp reaching the torque limit `k` ticks further.
//!
//! Moving Speed (joint mode): the set-point travels from where it is towards Goal Position at
//! `v = Moving Speed * 0.111 rpm`; 0 puts it on the goal at once (no speed control, the motor
//! goes as fast as it can). The set-point never leads the shaft by more than the error that
//! already gives full drive, so a blocked joint does not wind up a lead it would later make up
//! at full speed.
//!
//! DC motor with back-EMF (e-manual: stall 1.8 N m at 12 V and 2.2 A, no load 97 rpm at 12 V):
//!
//! ```text
//! tau = tau_stall * (u * V / V_rated - omega / omega_no_load)
//! ```
//!
//! so the available torque falls linearly with speed and a driven motor at `u = 0` brakes (its
//! H-bridge shorts the winding). Torque Enable 0 or Torque Limit 0 opens the H-bridge: no torque.
//!
//! Heat: winding current `i = i_stall * tau / tau_stall`, loss `i^2 R` with `R = V_rated / i_stall`,
//! one thermal mass to ambient. Overload: full drive demanded while the shaft is stalled for
//! `overload_time_s`. Alarms in Alarm Shutdown set Torque Limit to 0 (AX-18A e-manual).

use landing_gear_protocol::ax18::{reg, units, ControlMemory, Register, RAM_START, TABLE};
use landing_gear_protocol::dxl::{
    ErrorBits, Instruction, InstructionPacket, ParamBuf, StatusPacket, StatusReturnLevel,
    BROADCAST_ID,
};

use super::{JointController, PidGains, ServoParams};

/// How long the alarm LED keeps blinking after a refused instruction, s (the RX-28 manual has the
/// LED go on blinking for 2 s once an error condition is over).
const REJECTION_LED_S: f64 = 2.0;
/// Overheating clears this far below the limit, K (hysteresis, so the bit does not chatter).
const OVERHEAT_HYSTERESIS_C: f64 = 2.0;

/// Set-point speed per Moving Speed unit, ticks/s: 0.111 rpm = 0.666 deg/s, over eq. 4.7's
/// 150/512 deg per tick.
const TICKS_PER_S_PER_SPEED_UNIT: f64 = units::RPM_PER_SPEED_UNIT * 6.0 / units::DEG_PER_TICK;

/// The representative value of a Compliance Slope register (e-manual table: 0-3 -> 2,
/// 4-7 -> 4, ..., 128-254 -> 128), in ticks.
pub fn slope_representative(raw: u8) -> u8 {
    match raw {
        0..=3 => 2,
        4..=7 => 4,
        8..=15 => 8,
        16..=31 => 16,
        32..=63 => 32,
        64..=127 => 64,
        _ => 128,
    }
}

/// True when a write of `len` bytes at `address` touches register `r`.
fn touches(address: u8, len: usize, r: &Register) -> bool {
    let start = usize::from(address);
    start < usize::from(r.end()) && start + len > usize::from(r.address)
}

/// A simulator-side record of the Goal Position values a servo was sent (ground truth about what
/// the master commanded, independent of what it logs).
///
/// Every checksum-valid, addressed write that touches Goal Position (30-31) counts once: WRITE,
/// REG_WRITE (at the ACTION that executes it, or at once if the REG_WRITE itself is refused) and
/// SYNC_WRITE, broadcast or not. The value recorded
/// is what the register would hold after the write (a write of only one of its two bytes combines
/// with the other); writes the servo refuses (angle limit, range) are recorded too and also
/// counted in `refused`, since the master did send them. A silent servo records nothing. RESET and
/// power cycles do not clear the watch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GoalWatch {
    /// Goal Position writes received (refused ones included).
    pub writes: u64,
    /// Of those, how many the servo refused (the goal kept its previous value).
    pub refused: u64,
    /// Smallest value written, ticks (`u16::MAX` while `writes == 0`).
    pub min: u16,
    /// Largest value written, ticks (0 while `writes == 0`).
    pub max: u16,
    /// The last value written, ticks (0 while `writes == 0`).
    pub last: u16,
}

impl Default for GoalWatch {
    fn default() -> Self {
        Self {
            writes: 0,
            refused: 0,
            min: u16::MAX,
            max: 0,
            last: 0,
        }
    }
}

impl GoalWatch {
    /// `(min, max)` of the values written, or `None` before the first write.
    pub fn range(&self) -> Option<(u16, u16)> {
        (self.writes > 0).then_some((self.min, self.max))
    }

    fn record(&mut self, value: u16, refused: bool) {
        self.writes += 1;
        self.refused += u64::from(refused);
        self.min = self.min.min(value);
        self.max = self.max.max(value);
        self.last = value;
    }
}

/// One emulated AX-18A.
#[derive(Debug, Clone)]
pub struct EmulatedServo {
    mem: ControlMemory,
    params: ServoParams,
    /// A REG_WRITE waiting for ACTION: start address and data.
    registered: Option<(u8, ParamBuf)>,
    /// Profile set-point, ticks.
    setpoint: f64,
    /// Signed drive of the last step, -1..=1 (CCW positive).
    drive: f64,
    /// Output torque of the last step, N m (CCW positive).
    torque: f64,
    temperature_c: f64,
    /// Time the controller has been saturated with the shaft stalled, s.
    stall_time_s: f64,
    overload: bool,
    overheating: bool,
    /// An alarm shutdown zeroed Torque Limit; cleared by writing Torque Limit.
    shut_down: bool,
    /// Rejection bits of the last refused instruction and how long they keep the alarm LED lit.
    rejection_bits: u8,
    rejection_led_s: f64,
    silent: bool,
    forced_overload: bool,
    goal_watch: GoalWatch,
    /// Joint rate of the last step, rad/s (what Present Speed reports).
    rate: f64,
    /// Present Voltage's raw value: the supply is a constant of the parameters.
    voltage_raw: u8,
    /// Present Speed, Load, Voltage and Temperature in `mem` are older than the model state.
    /// They are written only when something reads the table (an instruction, [`Self::memory`]):
    /// converting them every plant step cost about 5 % of a landing's CPU and nothing reads
    /// them between two bus reads.
    present_stale: bool,
    /// [`JointController::Pid`]: the integral of the angle error, rad s.
    pid_integral: f64,
}

impl EmulatedServo {
    /// A servo fresh from the factory (EEPROM defaults) with bus ID `id`, powered on with its
    /// shaft at `angle` (rad, eq. 4.7).
    pub fn new(id: u8, params: ServoParams, angle: f64) -> Self {
        Self::power_on(ControlMemory::ax18a(id), params, angle)
    }

    /// A servo powered on with the EEPROM area (addresses 0..24) of `image` and the RAM area at its
    /// initial values, shaft at `angle` (rad). This is what a power cycle does.
    pub fn power_on(image: ControlMemory, params: ServoParams, angle: f64) -> Self {
        let voltage_raw = units::volts_to_voltage(params.supply_voltage_v);
        let mut s = Self {
            mem: image,
            temperature_c: params.ambient_temperature_c,
            params,
            registered: None,
            setpoint: 0.0,
            drive: 0.0,
            torque: 0.0,
            stall_time_s: 0.0,
            overload: false,
            overheating: false,
            shut_down: false,
            rejection_bits: 0,
            rejection_led_s: 0.0,
            silent: false,
            forced_overload: false,
            goal_watch: GoalWatch::default(),
            rate: 0.0,
            voltage_raw,
            present_stale: false,
            pid_integral: 0.0,
        };
        s.restart_ram(angle);
        s
    }

    /// RAM to its initial values, and the power-on rules: Torque Limit from Max Torque, Goal
    /// Position = Present Position.
    fn restart_ram(&mut self, angle: f64) {
        for r in TABLE.iter().filter(|r| r.address >= RAM_START) {
            if let Some(v) = r.initial {
                self.mem.set(r, v);
            }
        }
        self.mem
            .set_u8(&reg::FIRMWARE_VERSION, self.params.firmware_version);
        let max_torque = self.mem.get(&reg::MAX_TORQUE);
        self.mem.set(&reg::TORQUE_LIMIT, max_torque);
        let ticks = units::rad_to_ticks(angle);
        self.mem.set(&reg::PRESENT_POSITION, ticks);
        self.mem.set(&reg::GOAL_POSITION, ticks);
        self.setpoint = f64::from(ticks);
        self.registered = None;
        self.drive = 0.0;
        self.torque = 0.0;
        self.stall_time_s = 0.0;
        self.overload = false;
        self.shut_down = false;
        self.rejection_bits = 0;
        self.rejection_led_s = 0.0;
        self.rate = 0.0;
        self.present_stale = true;
        self.sync_present();
        self.restart_pid();
    }

    /// The PID starts afresh: no integral.
    fn restart_pid(&mut self) {
        self.pid_integral = 0.0;
    }

    /// Power cycle with the shaft at `angle`: EEPROM kept, RAM re-initialised (this also clears Lock).
    pub fn power_cycle(&mut self, angle: f64) {
        let mut image = ControlMemory::factory();
        // EEPROM survives; the copy cannot fail (both images are TABLE_LEN bytes).
        let eeprom = &self.mem.as_bytes()[..usize::from(RAM_START)];
        let _ = image.write_raw(0, eeprom);
        self.mem = image;
        self.restart_ram(angle);
    }

    /// Current bus ID (register 3).
    pub fn id(&self) -> u8 {
        self.mem.get_u8(&reg::ID)
    }

    /// A copy of the control table as a master would read it now (present values included).
    pub fn memory(&self) -> ControlMemory {
        let mut mem = self.mem.clone();
        if self.present_stale {
            self.write_present(&mut mem);
        }
        mem
    }

    /// The control table for direct (unchecked) changes, e.g. a test setting up EEPROM. The next
    /// [`update`](Self::update) overwrites the present values.
    pub fn memory_mut(&mut self) -> &mut ControlMemory {
        self.sync_present();
        &mut self.mem
    }

    /// Physical parameters.
    pub fn params(&self) -> &ServoParams {
        &self.params
    }

    /// Status Return Level (register 16); out-of-range values act as 2.
    pub fn status_return_level(&self) -> StatusReturnLevel {
        StatusReturnLevel::from_u8(self.mem.get_u8(&reg::STATUS_RETURN_LEVEL)).unwrap_or_default()
    }

    /// The delay before this servo's replies, us (Return Delay Time, 2 us per unit).
    pub fn reply_delay_us(&self) -> u32 {
        units::return_delay_to_us(self.mem.get_u8(&reg::RETURN_DELAY_TIME))
    }

    /// Output torque of the last step, N m (positive drives the angle up, CCW).
    pub fn torque(&self) -> f64 {
        self.torque
    }

    /// Signed drive of the last step as a fraction of full output (what Present Load reports).
    pub fn drive(&self) -> f64 {
        self.drive
    }

    /// Profile set-point the position controller tracks now, ticks.
    pub fn setpoint_ticks(&self) -> f64 {
        self.setpoint
    }

    /// Internal temperature, deg C.
    pub fn temperature_c(&self) -> f64 {
        self.temperature_c
    }

    /// The hardware-alarm bits in force (overload, overheating, input voltage).
    pub fn alarm_bits(&self) -> ErrorBits {
        let v = f64::from(self.voltage_raw);
        let low = f64::from(self.mem.get_u8(&reg::MIN_VOLTAGE_LIMIT));
        let high = f64::from(self.mem.get_u8(&reg::MAX_VOLTAGE_LIMIT));
        let mut bits = 0;
        if v < low || v > high {
            bits |= ErrorBits::INPUT_VOLTAGE;
        }
        if self.overheating {
            bits |= ErrorBits::OVERHEATING;
        }
        if self.overload {
            bits |= ErrorBits::OVERLOAD;
        }
        ErrorBits(bits)
    }

    /// True while the red LED is lit: LED register (25) on, or an error in Alarm LED (17) present
    /// (a refused instruction keeps it lit for 2 s).
    pub fn led_on(&self) -> bool {
        let mask = self.mem.get_u8(&reg::ALARM_LED);
        let mut errors = self.alarm_bits().0;
        if self.rejection_led_s > 0.0 {
            errors |= self.rejection_bits;
        }
        self.mem.get_u8(&reg::LED) != 0 || errors & mask != 0
    }

    /// True when an alarm shutdown has zeroed Torque Limit and no Torque Limit write re-armed it.
    pub fn is_shut_down(&self) -> bool {
        self.shut_down
    }

    /// Fault hook: a silent servo neither executes nor answers anything, as if unplugged from the bus.
    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    /// True while silenced by [`set_silent`](Self::set_silent).
    pub fn is_silent(&self) -> bool {
        self.silent
    }

    /// The Goal Position writes this servo received so far (see [`GoalWatch`]).
    pub fn goal_watch(&self) -> GoalWatch {
        self.goal_watch
    }

    /// Starts the goal watch afresh.
    pub fn clear_goal_watch(&mut self) {
        self.goal_watch = GoalWatch::default();
    }

    /// Fault hook: while forced, the servo detects an overload at every step (with the factory
    /// Alarm Shutdown this cuts its torque, as a real overload alarm does).
    pub fn force_overload(&mut self, forced: bool) {
        self.forced_overload = forced;
    }

    /// Executes one instruction packet and returns the status packet to send, if any.
    ///
    /// Pure control-table semantics: PING, READ, WRITE, REG_WRITE, ACTION, RESET and SYNC_WRITE
    /// as the AX-18A e-manual and Protocol 1.0 describe them; BULK_READ is not implemented by AX
    /// servos and is ignored. Broadcast packets are executed and never answered; Status Return
    /// Level decides which unicast instructions get a reply (PING always).
    pub fn handle_instruction(&mut self, packet: &InstructionPacket) -> Option<StatusPacket> {
        if self.silent {
            return None;
        }
        self.sync_present();
        let id = self.id();
        match &packet.instruction {
            Instruction::SyncWrite { address, .. } => {
                if let Some(data) = packet.instruction.sync_write_data_for(id) {
                    let error = self.apply_write(*address, data);
                    self.note_rejection(error);
                }
                return None;
            }
            Instruction::BulkRead { .. } => return None,
            _ => {}
        }
        let broadcast = packet.id == BROADCAST_ID;
        if !broadcast && packet.id != id {
            return None;
        }
        let answers = !broadcast && self.status_return_level().answers(&packet.instruction);
        let mut read = None;
        let error = match &packet.instruction {
            Instruction::Ping => 0,
            Instruction::Read { address, length } => match self.mem.read(*address, *length) {
                Ok(_) => {
                    read = Some((*address, *length));
                    0
                }
                Err(e) => e.error_bits().0,
            },
            Instruction::Write { address, data } => self.apply_write(*address, data.as_slice()),
            Instruction::RegWrite { address, data } => {
                match self
                    .mem
                    .check_write(*address, data.as_slice(), self.mem.is_locked())
                {
                    Ok(()) => {
                        self.registered = Some((*address, *data));
                        self.mem.set_u8(&reg::REGISTERED, 1);
                        0
                    }
                    Err(e) => {
                        // Refused at once: a goal in it was commanded and refused.
                        let (address, data) = (*address, data.as_slice());
                        if touches(address, data.len(), &reg::GOAL_POSITION) {
                            if let Some(goal) = self.goal_after(address, data) {
                                self.goal_watch.record(goal, true);
                            }
                        }
                        e.error_bits().0
                    }
                }
            }
            Instruction::Action => match self.registered.take() {
                Some((address, data)) => {
                    self.mem.set_u8(&reg::REGISTERED, 0);
                    self.apply_write(address, data.as_slice())
                }
                None => ErrorBits::INSTRUCTION,
            },
            Instruction::Reset => {
                self.factory_reset();
                0
            }
            Instruction::SyncWrite { .. } | Instruction::BulkRead { .. } => 0,
        };
        self.note_rejection(error);
        if !answers {
            return None;
        }
        let data = match read {
            Some((address, length)) => self.mem.read(address, length).unwrap_or_default(),
            None => &[],
        };
        // The reply carries the ID the packet was addressed to (RESET answers under the old ID).
        StatusPacket::new(id, ErrorBits(error | self.alarm_bits().0), data).ok()
    }

    /// Answers a checksum-valid packet the decoder could not accept (unknown instruction code or
    /// malformed parameters) addressed to `packet_id`: the instruction error bit, at Status Return
    /// Level 2, never to broadcast.
    pub fn handle_invalid(&mut self, packet_id: u8) -> Option<StatusPacket> {
        if self.silent || packet_id != self.id() && packet_id != BROADCAST_ID {
            return None;
        }
        self.note_rejection(ErrorBits::INSTRUCTION);
        if packet_id == BROADCAST_ID || self.status_return_level() != StatusReturnLevel::All {
            return None;
        }
        StatusPacket::new(
            self.id(),
            ErrorBits(ErrorBits::INSTRUCTION | self.alarm_bits().0),
            &[],
        )
        .ok()
    }

    /// A WRITE from the bus: all or nothing by the protocol crate's rules, then the side effects.
    /// Returns the rejection bits (0 when written).
    fn apply_write(&mut self, address: u8, data: &[u8]) -> u8 {
        let was_enabled = self.mem.get_u8(&reg::TORQUE_ENABLE) != 0;
        let goal = touches(address, data.len(), &reg::GOAL_POSITION)
            .then(|| self.goal_after(address, data))
            .flatten();
        let result = self.mem.write_checked(address, data, self.mem.is_locked());
        if let Some(goal) = goal {
            self.goal_watch.record(goal, result.is_err());
        }
        if let Err(e) = result {
            return e.error_bits().0;
        }
        if touches(address, data.len(), &reg::TORQUE_LIMIT) {
            // Writing Torque Limit is how the e-manual re-arms a servo after an alarm shutdown.
            self.shut_down = false;
            self.overload = false;
            self.stall_time_s = 0.0;
        }
        if !was_enabled && self.mem.get_u8(&reg::TORQUE_ENABLE) != 0 {
            // The profile starts from where the shaft is, not from where it was when torque went off.
            self.setpoint = f64::from(self.mem.get(&reg::PRESENT_POSITION));
            self.restart_pid();
        }
        0
    }

    /// The Goal Position a write of `data` at `address` would leave, or `None` if the write does
    /// not fit in the table.
    fn goal_after(&self, address: u8, data: &[u8]) -> Option<u16> {
        let mut after = self.mem.clone();
        after.write_raw(address, data).ok()?;
        Some(after.get(&reg::GOAL_POSITION))
    }

    /// Remembers a refusal for the alarm LED and applies Alarm Shutdown to it.
    fn note_rejection(&mut self, bits: u8) {
        let bits = bits & ErrorBits::REJECTIONS;
        if bits == 0 {
            return;
        }
        self.rejection_bits = bits;
        self.rejection_led_s = REJECTION_LED_S;
        if bits & self.mem.get_u8(&reg::ALARM_SHUTDOWN) != 0 {
            self.shut_down_torque();
        }
    }

    fn shut_down_torque(&mut self) {
        self.mem.set(&reg::TORQUE_LIMIT, 0);
        self.shut_down = true;
    }

    /// RESET: every register to its factory value (ID 1, 1 Mbps, limits 0..1023), then the
    /// power-on rules. The shaft stays where it is.
    fn factory_reset(&mut self) {
        let angle = units::ticks_to_rad(self.mem.get(&reg::PRESENT_POSITION));
        self.mem = ControlMemory::factory();
        self.restart_ram(angle);
    }

    /// The physics side, once per plant step: the joint is at `angle` (rad) turning at `rate`
    /// (rad/s); advances the profile, the controller, the thermal and overload models by `dt`
    /// seconds and returns the output torque (N m, positive drives the angle up). Allocation-free.
    pub fn motor_torque(&mut self, angle: f64, rate: f64, dt: f64) -> f64 {
        self.update(angle, rate, dt);
        self.torque
    }

    /// [`motor_torque`](Self::motor_torque) without the return value; the torque is then
    /// [`torque`](Self::torque).
    pub fn update(&mut self, angle: f64, rate: f64, dt: f64) {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        let rate = if rate.is_finite() { rate } else { 0.0 };
        let p = units::rad_to_ticks(angle);
        self.mem.set(&reg::PRESENT_POSITION, p);
        let p = f64::from(p);
        let enabled = self.mem.get_u8(&reg::TORQUE_ENABLE) != 0;
        let limit = self
            .mem
            .get(&reg::TORQUE_LIMIT)
            .min(units::TORQUE_FULL_SCALE);
        let wheel =
            self.mem.get(&reg::CW_ANGLE_LIMIT) == 0 && self.mem.get(&reg::CCW_ANGLE_LIMIT) == 0;
        let driven = enabled && limit > 0;

        let pid = match self.params.joint_controller {
            JointController::Pid(gains) if !wheel => Some(gains),
            _ => None,
        };
        let (drive, saturated) = if !enabled {
            self.setpoint = p;
            self.restart_pid();
            (0.0, false)
        } else if wheel {
            (self.wheel_drive(limit), false)
        } else {
            self.advance_setpoint(p, dt);
            match pid {
                Some(gains) => self.pid_drive(gains, angle, rate, dt, limit),
                None => self.compliance_drive(p, limit),
            }
        };
        let drive = if driven { drive } else { 0.0 };

        let v = self.params.supply_voltage_v;
        let vr = self.params.rated_voltage_v;
        let w_nl = self.params.no_load_speed_rad_s();
        let motor = match pid {
            _ if !driven => 0.0,
            // An ideal torque source, as the thesis' simulations modelled the joints.
            Some(gains) => drive * gains.max_torque_nm,
            None => self.params.stall_torque_nm * (drive * v / vr - rate / w_nl),
        };
        self.drive = drive;
        self.torque = if motor.is_finite() { motor } else { 0.0 };

        self.update_thermal(dt);
        let stalled = rate.abs() < self.params.stall_speed_fraction * w_nl * v / vr;
        self.stall_time_s = if saturated && stalled {
            self.stall_time_s + dt
        } else {
            0.0
        };
        let overloaded =
            self.forced_overload || (saturated && self.stall_time_s >= self.params.overload_time_s);
        if overloaded {
            self.overload = true;
        } else if !self.shut_down {
            self.overload = false;
        }
        self.rejection_led_s = (self.rejection_led_s - dt).max(0.0);
        self.rate = rate;
        self.present_stale = true;
        let moving = enabled
            && if wheel {
                drive != 0.0
            } else {
                self.is_moving(p)
            };
        self.mem.set_u8(&reg::MOVING, u8::from(moving));

        let shutdown_mask = self.mem.get_u8(&reg::ALARM_SHUTDOWN);
        if self.alarm_bits().0 & shutdown_mask != 0 && self.mem.get(&reg::TORQUE_LIMIT) != 0 {
            self.shut_down_torque();
        }
    }

    /// Moves the set-point towards the goal at Moving Speed (see the module docs).
    fn advance_setpoint(&mut self, p: f64, dt: f64) {
        let goal = f64::from(self.mem.get(&reg::GOAL_POSITION));
        let speed = self.mem.get(&reg::MOVING_SPEED) & units::MAGNITUDE_MASK;
        if speed == 0 {
            self.setpoint = goal;
            return;
        }
        let delta = goal - self.setpoint;
        if delta == 0.0 {
            return;
        }
        let dir = delta.signum();
        let step = f64::from(speed) * TICKS_PER_S_PER_SPEED_UNIT * dt;
        let mut next = self.setpoint + dir * delta.abs().min(step);
        // Moving up, the shaft lies on the CW side of the set-point, and vice versa.
        let (margin, slope) = self.compliance(dir > 0.0);
        let cap = p + dir * (margin + slope + 1.0);
        if dir * (next - cap) > 0.0 {
            next = if dir * (self.setpoint - cap) > 0.0 {
                self.setpoint
            } else {
                cap
            };
        }
        self.setpoint = next;
    }

    /// Margin and representative slope (ticks) of the CW side (`cw`) or the CCW side.
    fn compliance(&self, cw: bool) -> (f64, f64) {
        let (m, s) = if cw {
            (&reg::CW_COMPLIANCE_MARGIN, &reg::CW_COMPLIANCE_SLOPE)
        } else {
            (&reg::CCW_COMPLIANCE_MARGIN, &reg::CCW_COMPLIANCE_SLOPE)
        };
        (
            f64::from(self.mem.get_u8(m)),
            f64::from(slope_representative(self.mem.get_u8(s))),
        )
    }

    /// The compliance curve: signed drive for the position error, and whether it is saturated
    /// (full drive demanded).
    fn compliance_drive(&self, p: f64, limit: u16) -> (f64, bool) {
        let e = self.setpoint - p;
        let (margin, slope) = self.compliance(e > 0.0);
        let magnitude = e.abs();
        if magnitude <= margin {
            return (0.0, false);
        }
        let full = f64::from(units::TORQUE_FULL_SCALE);
        let l = f64::from(limit) / full;
        let punch = f64::from(self.mem.get(&reg::PUNCH).min(limit)) / full;
        let ramp = ((magnitude - margin) / slope).min(1.0);
        (e.signum() * (punch + (l - punch) * ramp), ramp >= 1.0)
    }

    /// [`JointController::Pid`]: the torque as a signed fraction of `max_torque_nm` (Torque Limit
    /// scales the bound, as it scales the AX's drive), and whether the output is at its bound.
    /// The error is the profile's set-point minus the true joint angle (the thesis' simulated
    /// joints had no encoder quantisation). The thesis names the gains, not the form, so two
    /// choices are this model's: the derivative acts on the measured rate (velocity feedback,
    /// the usual form in position servos), and the integral stops while the output is saturated
    /// in the error's direction (conditional integration: without it a leg held against its stop
    /// would wind the integral up without bound).
    fn pid_drive(
        &mut self,
        gains: PidGains,
        angle: f64,
        rate: f64,
        dt: f64,
        limit: u16,
    ) -> (f64, bool) {
        // The profile's set-point is in (fractional) ticks about the centre tick.
        let centre_rad = f64::from(units::TICKS_CENTER) * units::RAD_PER_TICK;
        let e = self.setpoint * units::RAD_PER_TICK - centre_rad - angle;
        if !e.is_finite() {
            // No torque, and an integral that a bad sample cannot poison for good.
            return (0.0, false);
        }
        let bound = gains.max_torque_nm * f64::from(limit) / f64::from(units::TORQUE_FULL_SCALE);
        let u = gains.kp * e + gains.ki * self.pid_integral - gains.kd * rate;
        let saturated = u.abs() >= bound;
        if !saturated || u.signum() != e.signum() {
            self.pid_integral += e * dt;
        }
        if !(bound > 0.0 && u.is_finite()) {
            return (0.0, saturated);
        }
        (u.clamp(-bound, bound) / gains.max_torque_nm, saturated)
    }

    /// Wheel mode (both angle limits 0): Moving Speed is the drive, bit 10 set = CW.
    fn wheel_drive(&self, limit: u16) -> f64 {
        let raw = self.mem.get(&reg::MOVING_SPEED);
        let magnitude = (raw & units::MAGNITUDE_MASK).min(limit);
        let d = f64::from(magnitude) / f64::from(units::TORQUE_FULL_SCALE);
        if raw & units::DIRECTION_CW != 0 {
            -d
        } else {
            d
        }
    }

    /// Moving (46): the profile has not reached the goal, or the shaft is outside the margin.
    fn is_moving(&self, p: f64) -> bool {
        let goal = f64::from(self.mem.get(&reg::GOAL_POSITION));
        let e = goal - p;
        let (margin, _) = self.compliance(e > 0.0);
        self.setpoint != goal || e.abs() > margin
    }

    fn update_thermal(&mut self, dt: f64) {
        let p = &self.params;
        let current = p.stall_current_a * self.torque / p.stall_torque_nm;
        let resistance = p.rated_voltage_v / p.stall_current_a;
        let loss = current * current * resistance;
        let cooling = (self.temperature_c - p.ambient_temperature_c) / p.thermal_resistance_k_per_w;
        let t = self.temperature_c + dt * (loss - cooling) / p.thermal_capacity_j_per_k;
        if t.is_finite() {
            self.temperature_c = t;
        }
        let limit = f64::from(self.mem.get_u8(&reg::TEMPERATURE_LIMIT));
        if self.temperature_c > limit {
            self.overheating = true;
        } else if self.temperature_c < limit - OVERHEAT_HYSTERESIS_C {
            self.overheating = false;
        }
    }

    /// Present Speed, Load, Voltage, Temperature and Registered from the model state.
    fn present_values(&self) -> [(&'static Register, u16); 5] {
        [
            (
                &reg::PRESENT_SPEED,
                units::rad_s_to_present_speed(self.rate),
            ),
            (&reg::PRESENT_LOAD, units::fraction_to_load(self.drive)),
            (&reg::PRESENT_VOLTAGE, u16::from(self.voltage_raw)),
            (
                &reg::PRESENT_TEMPERATURE,
                u16::from(units::celsius_to_temperature(self.temperature_c)),
            ),
            (&reg::REGISTERED, u16::from(self.registered.is_some())),
        ]
    }

    /// Writes [`Self::present_values`] into `mem`.
    fn write_present(&self, mem: &mut ControlMemory) {
        set_all(mem, self.present_values());
    }

    /// Brings the present values in the table up to the model state (see `present_stale`).
    fn sync_present(&mut self) {
        if self.present_stale {
            let values = self.present_values();
            set_all(&mut self.mem, values);
            self.present_stale = false;
        }
    }
}

/// Sets each register of `values` in `mem`.
fn set_all<const N: usize>(mem: &mut ControlMemory, values: [(&'static Register, u16); N]) {
    for (r, v) in values {
        mem.set(r, v);
    }
}
