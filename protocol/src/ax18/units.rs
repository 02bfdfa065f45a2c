//! Unit conversions for AX-18A register values.
//!
//! Angles follow thesis eq. 4.7: `angle = (ticks - 512) * 150/512 deg`, ticks 0..=1023 spanning
//! 300 degrees, 0 rad at 512 (the centred horn). Ticks grow counter-clockwise (CW Angle Limit is
//! the lower bound of Goal Position), so positive angles and positive speeds are CCW, and the
//! direction bit of Present Speed/Load (bit 10, 1 = CW) maps to a negative value.

use core::f64::consts::PI;

/// Highest position value (300 degrees).
pub const TICKS_MAX: u16 = 1023;
/// Position value of the centred horn (0 rad), per eq. 4.7.
pub const TICKS_CENTER: u16 = 512;
/// Degrees per position tick (eq. 4.7: 150 degrees per 512 ticks, about 0.29).
pub const DEG_PER_TICK: f64 = 150.0 / 512.0;
/// Radians per position tick.
pub const RAD_PER_TICK: f64 = DEG_PER_TICK * PI / 180.0;

/// Moving/Present Speed unit in joint mode, rpm per count (e-manual: about 0.111 rpm).
pub const RPM_PER_SPEED_UNIT: f64 = 0.111;
/// AX-18A no-load speed at 12 V (rpm): the real ceiling whatever Moving Speed says.
pub const NO_LOAD_RPM: f64 = 97.0;
/// Full scale of the torque-ratio registers (Max Torque, Torque Limit, Present Load magnitude):
/// 1023 = 100 % of the maximum torque.
pub const TORQUE_FULL_SCALE: u16 = 1023;

/// Bits 0-9 of Present Speed/Load: the magnitude.
pub const MAGNITUDE_MASK: u16 = 0x03FF;
/// Bit 10 of Present Speed/Load: the direction, set for clockwise.
pub const DIRECTION_CW: u16 = 0x0400;

/// Position ticks to servo angle in radians (eq. 4.7). Values above 1023 are taken as given.
pub fn ticks_to_rad(ticks: u16) -> f64 {
    (f64::from(ticks) - f64::from(TICKS_CENTER)) * RAD_PER_TICK
}

/// Servo angle in radians to position ticks (inverse of eq. 4.7), rounded to the nearest tick
/// and clamped to 0..=1023; NaN gives the centre (512).
///
/// The thesis firmware (App. C `angl2enc`) truncated with an `(int)` cast and used
/// `pi = 3.1416`; rounding is what reproduces every register value of thesis Table 4-3
/// (e.g. 29 deg -> 611, where truncation would give 610).
#[inline]
pub fn rad_to_ticks(rad: f64) -> u16 {
    ticks_from_f64(rad / RAD_PER_TICK + f64::from(TICKS_CENTER))
}

/// Position ticks to degrees from the centre (eq. 4.7).
pub fn ticks_to_deg(ticks: u16) -> f64 {
    (f64::from(ticks) - f64::from(TICKS_CENTER)) * DEG_PER_TICK
}

/// Degrees from the centre to position ticks, rounded and clamped like [`rad_to_ticks`].
pub fn deg_to_ticks(deg: f64) -> u16 {
    ticks_from_f64(deg / DEG_PER_TICK + f64::from(TICKS_CENTER))
}

#[inline]
fn ticks_from_f64(t: f64) -> u16 {
    if t.is_nan() {
        return TICKS_CENTER;
    }
    // The clamp keeps the cast exact.
    t.round().clamp(0.0, f64::from(TICKS_MAX)) as u16
}

/// Revolutions per minute to radians per second.
pub fn rpm_to_rad_s(rpm: f64) -> f64 {
    rpm * 2.0 * PI / 60.0
}

/// Radians per second to revolutions per minute.
pub fn rad_s_to_rpm(rad_s: f64) -> f64 {
    rad_s * 60.0 / (2.0 * PI)
}

/// The Moving Speed register (joint mode) in rpm; `None` for 0, which means "no speed
/// control, as fast as the motor goes" (about [`NO_LOAD_RPM`]). Bits above 9 are ignored.
pub fn moving_speed_to_rpm(raw: u16) -> Option<f64> {
    let units = raw & MAGNITUDE_MASK;
    (units != 0).then(|| f64::from(units) * RPM_PER_SPEED_UNIT)
}

/// The Moving Speed register (joint mode) in rad/s; `None` for 0 (uncontrolled).
pub fn moving_speed_to_rad_s(raw: u16) -> Option<f64> {
    moving_speed_to_rpm(raw).map(rpm_to_rad_s)
}

/// A joint-mode speed in rpm as a Moving Speed value: rounded, clamped to 1..=1023. Never 0
/// (0 means uncontrolled full speed; write 0 explicitly for that). Zero, negative or NaN
/// speeds give 1, the slowest controlled speed.
pub fn rpm_to_moving_speed(rpm: f64) -> u16 {
    let units = rpm / RPM_PER_SPEED_UNIT;
    if units.is_nan() {
        return 1;
    }
    units.round().clamp(1.0, f64::from(MAGNITUDE_MASK)) as u16
}

/// A joint-mode speed in rad/s as a Moving Speed value (see [`rpm_to_moving_speed`]).
pub fn rad_s_to_moving_speed(rad_s: f64) -> u16 {
    rpm_to_moving_speed(rad_s_to_rpm(rad_s))
}

/// Present Speed/Load layout to a signed count: bits 0-9 magnitude, bit 10 set = CW = negative.
/// Bits above 10 are ignored.
pub fn decode_signed(raw: u16) -> i16 {
    // The mask keeps the magnitude below 1024, so the cast is exact.
    let magnitude = (raw & MAGNITUDE_MASK) as i16;
    if raw & DIRECTION_CW != 0 {
        -magnitude
    } else {
        magnitude
    }
}

/// A signed count to the Present Speed/Load layout (the emulator's side): magnitude clamped to
/// 1023, bit 10 set for negative (CW).
#[inline]
pub fn encode_signed(value: i16) -> u16 {
    let magnitude = value.unsigned_abs().min(MAGNITUDE_MASK);
    if value < 0 {
        DIRECTION_CW | magnitude
    } else {
        magnitude
    }
}

/// Present Speed (joint mode) in rpm, CCW positive, CW negative.
pub fn present_speed_to_rpm(raw: u16) -> f64 {
    f64::from(decode_signed(raw)) * RPM_PER_SPEED_UNIT
}

/// Present Speed (joint mode) in rad/s, CCW positive, CW negative.
pub fn present_speed_to_rad_s(raw: u16) -> f64 {
    rpm_to_rad_s(present_speed_to_rpm(raw))
}

/// An angular velocity in rad/s as a Present Speed value (the emulator's side): rounded to the
/// nearest 0.111 rpm, magnitude clamped to 1023; NaN gives 0.
#[inline]
pub fn rad_s_to_present_speed(rad_s: f64) -> u16 {
    encode_signed(signed_units(rad_s_to_rpm(rad_s) / RPM_PER_SPEED_UNIT))
}

#[inline]
fn signed_units(units: f64) -> i16 {
    if units.is_nan() {
        return 0;
    }
    let m = f64::from(MAGNITUDE_MASK);
    units.round().clamp(-m, m) as i16
}

/// Present Load as a signed fraction of the maximum torque (-1..=1, CCW positive). The value is
/// inferred by the firmware, not measured: good for direction, not for weighing.
pub fn load_to_fraction(raw: u16) -> f64 {
    f64::from(decode_signed(raw)) / f64::from(TORQUE_FULL_SCALE)
}

/// A signed fraction of the maximum torque as a Present Load value (the emulator's side).
#[inline]
pub fn fraction_to_load(fraction: f64) -> u16 {
    encode_signed(signed_units(fraction * f64::from(TORQUE_FULL_SCALE)))
}

/// Max Torque / Torque Limit as a fraction of the maximum torque (1023 = 1.0).
pub fn torque_ratio(raw: u16) -> f64 {
    f64::from(raw) / f64::from(TORQUE_FULL_SCALE)
}

/// Present Voltage and the voltage limits (0.1 V per count) in volts.
pub fn voltage_to_volts(raw: u8) -> f64 {
    f64::from(raw) / 10.0
}

/// Volts as a voltage register value (0.1 V per count), rounded and clamped to 0..=255.
#[inline]
pub fn volts_to_voltage(volts: f64) -> u8 {
    byte_from_f64(volts * 10.0)
}

/// Present Temperature and the temperature limit (1 degree C per count) in degrees C.
pub fn temperature_to_celsius(raw: u8) -> f64 {
    f64::from(raw)
}

/// Degrees C as a temperature register value, rounded and clamped to 0..=255.
#[inline]
pub fn celsius_to_temperature(celsius: f64) -> u8 {
    byte_from_f64(celsius)
}

#[inline]
fn byte_from_f64(v: f64) -> u8 {
    if v.is_nan() {
        return 0;
    }
    v.round().clamp(0.0, 255.0) as u8
}

/// Return Delay Time (2 us per count) in microseconds.
pub fn return_delay_to_us(raw: u8) -> u32 {
    u32::from(raw) * 2
}

/// Baud Rate register value to bit/s: `2_000_000 / (value + 1)` (1 = 1 Mbps, 207 = 9600).
pub fn baud_code_to_bps(code: u8) -> u32 {
    2_000_000 / (u32::from(code) + 1)
}

/// The AX-18A e-manual's Baud Rate table: the register values it lists and the target rates it
/// gives for them (value 16 really gives 2 Mbps / 17 = 117647 bit/s, 2.1 % above 115200).
pub const AX18_BAUD_TABLE: [(u8, u32); 9] = [
    (1, 1_000_000),
    (3, 500_000),
    (4, 400_000),
    (7, 250_000),
    (9, 200_000),
    (16, 115_200),
    (34, 57_600),
    (103, 19_200),
    (207, 9_600),
];

/// The Baud Rate register value of a rate in the AX-18A table ([`AX18_BAUD_TABLE`]): the
/// listed target rate, or the rate the value really gives (`2 Mbps / (value + 1)`, e.g.
/// 117647). `None` for every other rate, even one another Dynamixel model could run.
pub fn ax18_baud_code(bps: u32) -> Option<u8> {
    AX18_BAUD_TABLE
        .iter()
        .find(|&&(code, target)| bps == target || bps == baud_code_to_bps(code))
        .map(|&(code, _)| code)
}

/// The AX-18A table's rates as a list for messages: `1000000, 500000, ..., 9600`.
pub fn ax18_baud_list() -> String {
    let mut s = String::new();
    for (i, (_, bps)) in AX18_BAUD_TABLE.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push_str(&bps.to_string());
    }
    s
}

/// Bit/s to the nearest Baud Rate register value; `None` when no value gives a rate within 3 %
/// (the e-manual's tolerance for UART timing).
pub fn bps_to_baud_code(bps: u32) -> Option<u8> {
    if bps == 0 {
        return None;
    }
    let code = (2_000_000.0 / f64::from(bps) - 1.0).round();
    if !(0.0..=254.0).contains(&code) {
        return None;
    }
    let code = code as u8;
    let actual = f64::from(baud_code_to_bps(code));
    ((actual - f64::from(bps)).abs() / f64::from(bps) <= 0.03).then_some(code)
}
