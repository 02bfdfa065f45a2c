//! Eight emulated Dynamixel AX-18A servos on one Protocol 1.0 bus.
//!
//! Each [`EmulatedServo`] has two halves:
//!
//! * the control table ([`EmulatedServo::handle_instruction`]): a
//!   [`ControlMemory`](landing_gear_protocol::ax18::ControlMemory) built from the protocol crate's
//!   register table, with the AX-18A's access rules, factory values and error bits;
//! * the motor ([`EmulatedServo::motor_torque`], called every plant step): the AX built-in
//!   position controller shaped by compliance margin, slope and punch, a Moving Speed profile, a DC
//!   motor with back-EMF, Torque Limit, thermal and overload alarms; or, for the thesis' own
//!   simulation set-up (chapter 5), the joint PID of Tables 5-2 to 5-4 ([`JointController::Pid`])
//!   behind the same control table.
//!
//! [`ServoBus`] holds the eight servos of the prototype (ID = 2 * leg + joint + 1), decodes the
//! bytes a master sends, dispatches them and queues the replies with their return delay.
//!
//! # Behaviour the e-manual leaves open, and what the emulator does
//!
//! * **Goal outside CW..CCW Angle Limit**: the status carries the angle-limit bit (e-manual,
//!   Goal Position) and the whole WRITE is refused, so the goal keeps its previous value. The
//!   e-manual does not say whether the goal is clamped or ignored; refusing keeps a bad command from
//!   moving a joint at all.
//! * **Bad checksum**: the packet is dropped whole (every one of its LEN bytes, as a servo that has
//!   committed to `FF FF ID LEN` does; see [`ServoBus`]) and not answered (the e-manual lists
//!   the checksum bit but not whether a servo replies: with a corrupted packet the ID itself cannot be
//!   trusted, so silence is the safe reading). The checksum error bit is therefore never sent.
//! * **Write refused**: all or nothing (the protocol crate's `check_write`): out of range, read-only,
//!   reserved or (Lock set) EEPROM bytes give the range error and change nothing.
//! * **Alarm Shutdown**: as the AX-18A e-manual says, the shutdown sets Torque Limit (34) to 0;
//!   writing a non-zero Torque Limit re-arms the servo (the alarm is raised again if its cause is
//!   still there). Torque Enable is left as it was.
//! * **Present Load** is the signed drive the controller applies (ratio of full output, bit 10 set
//!   when driving CW), the "inferred value based on the internal output" the e-manual describes.
//! * **Several servos with one ID** (after a RESET sets an ID to 1) all execute and all answer:
//!   their replies follow one another on the bus, which a master sees as extra packets.
//! * **Silent servo** (fault hook): behaves as if unplugged: neither executes nor answers.

mod bus;
mod emulated;
mod receiver;

pub use bus::{BusReply, BusStats, ServoBus, SERVO_COUNT};
pub use emulated::{slope_representative, EmulatedServo, GoalWatch};
use landing_gear_protocol::ax18::units;

/// Physical parameters of an AX-18A (ROBOTIS e-manual AX-18A specifications unless noted).
#[derive(Debug, Clone, PartialEq)]
pub struct ServoParams {
    /// Stall torque at the rated voltage, N m (e-manual: 1.8 N m at 12 V, 2.2 A).
    pub stall_torque_nm: f64,
    /// No-load speed at the rated voltage, rpm (e-manual: 97 rpm at 12 V).
    pub no_load_speed_rpm: f64,
    /// Voltage the stall torque and no-load speed refer to, V (12).
    pub rated_voltage_v: f64,
    /// Stall current at the rated voltage, A (e-manual: 2.2 A); sets the winding resistance.
    pub stall_current_a: f64,
    /// Supply voltage on the bus, V (thesis 4.6.2: a 12 V adapter or the Li-Po).
    pub supply_voltage_v: f64,
    /// Ambient temperature, deg C.
    pub ambient_temperature_c: f64,
    /// Thermal resistance from the motor to ambient, K/W (estimate: a stalled AX-18A reaches its
    /// 75 C limit in about a minute, a light holding load warms it by a few K).
    pub thermal_resistance_k_per_w: f64,
    /// Thermal capacity of motor and case, J/K (estimate; with 8 K/W a 4 min time constant).
    pub thermal_capacity_j_per_k: f64,
    /// How long the controller must stay saturated and stalled before the overload error is set,
    /// s (estimate; the e-manual gives no figure).
    pub overload_time_s: f64,
    /// Below this fraction of the no-load speed a saturated servo counts as stalled.
    pub stall_speed_fraction: f64,
    /// Value of the Firmware Version register (the e-manual gives none).
    pub firmware_version: u8,
    /// What turns the goal into torque.
    pub joint_controller: JointController,
}

/// The position controller inside each servo.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum JointController {
    /// The AX-18A's own: compliance margin, slope and punch driving a DC motor with back-EMF
    /// (the prototype, chapter 6).
    #[default]
    Ax18a,
    /// The joint controllers of the thesis' Matlab/Simulink simulations (chapter 5): a PID on the
    /// joint angle error, its output an ideal torque bounded by the motor's maximum torque.
    Pid(PidGains),
}

/// Gains of [`JointController::Pid`]: `tau = kp e + ki int(e) - kd omega` with `e` the set-point
/// (Goal Position reached through the Moving Speed profile) minus the joint angle in radians and
/// `omega` the joint rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// N m/rad.
    pub kp: f64,
    /// N m/(rad s).
    pub ki: f64,
    /// N m s/rad.
    pub kd: f64,
    /// Output bound at full Torque Limit, N m (Table 5-1: 18 kgf cm, 1.76 N m).
    pub max_torque_nm: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            stall_torque_nm: 1.8,
            no_load_speed_rpm: units::NO_LOAD_RPM,
            rated_voltage_v: 12.0,
            stall_current_a: 2.2,
            supply_voltage_v: 12.0,
            ambient_temperature_c: 25.0,
            thermal_resistance_k_per_w: 8.0,
            thermal_capacity_j_per_k: 30.0,
            overload_time_s: 1.0,
            stall_speed_fraction: 0.05,
            firmware_version: 1,
            joint_controller: JointController::Ax18a,
        }
    }
}

impl ServoParams {
    /// No-load speed at the rated voltage, rad/s.
    pub fn no_load_speed_rad_s(&self) -> f64 {
        units::rpm_to_rad_s(self.no_load_speed_rpm)
    }

    /// Back-EMF damping of a driven (or braked) motor at the output, N m s/rad: the slope of the
    /// torque-speed line, stall torque over no-load speed.
    pub fn emf_damping(&self) -> f64 {
        self.stall_torque_nm / self.no_load_speed_rad_s()
    }
}

/// The joint a servo drives on the prototype: ID = 2 * leg + joint + 1 (docs/CONVENTIONS.md).
pub fn servo_id(leg: usize, joint: usize) -> u8 {
    // leg < 4 and joint < 2 in every caller; the result stays below 256 regardless.
    (2 * (leg % 4) + (joint % 2) + 1) as u8
}

/// CW..CCW angle limits (ticks) of each joint as the prototype's firmware sets them
/// (App. C `servosLimits`), [leg][hip, knee], leg order LF, RF, LB, RB.
pub const PROTOTYPE_ANGLE_LIMITS: [[(u16, u16); 2]; 4] = [
    [(611, 963), (51, 512)],
    [(61, 413), (512, 973)],
    [(611, 963), (51, 512)],
    [(61, 413), (512, 973)],
];
