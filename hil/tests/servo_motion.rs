//! The emulated AX-18A's motor side against the e-manual's figures, driving a single rigid joint
//! (a test double for the plant: one inertia, semi-implicit Euler at 1 ms, as the plant steps).
#![allow(clippy::unwrap_used)] // tests may unwrap

use landing_gear_hil::servo::{EmulatedServo, JointController, PidGains, ServoParams};
use landing_gear_protocol::ax18::{reg, units};
use landing_gear_protocol::dxl::{ErrorBits, InstructionPacket};

const DT: f64 = 0.001;

/// One joint: inertia J (kg m^2) and an external torque, driven by the servo.
struct Joint {
    angle: f64,
    rate: f64,
    inertia: f64,
    external: f64,
}

impl Joint {
    fn at(angle: f64) -> Self {
        Self {
            angle,
            rate: 0.0,
            inertia: 0.002,
            external: 0.0,
        }
    }

    fn step(&mut self, servo: &mut EmulatedServo) {
        let tau = servo.motor_torque(self.angle, self.rate, DT) + self.external;
        self.rate += tau / self.inertia * DT;
        self.angle += self.rate * DT;
    }
}

fn write(servo: &mut EmulatedServo, address: u8, data: &[u8]) -> ErrorBits {
    let p = InstructionPacket::write(servo.id(), address, data).unwrap();
    servo.handle_instruction(&p).unwrap().error
}

fn write_u16(
    servo: &mut EmulatedServo,
    r: &landing_gear_protocol::ax18::Register,
    v: u16,
) -> ErrorBits {
    write(servo, r.address, &v.to_le_bytes()[..usize::from(r.width)])
}

fn enabled_servo_at(ticks: u16) -> (EmulatedServo, Joint) {
    let angle = units::ticks_to_rad(ticks);
    let mut s = EmulatedServo::new(1, ServoParams::default(), angle);
    assert!(write(&mut s, reg::TORQUE_ENABLE.address, &[1]).is_empty());
    (s, Joint::at(angle))
}

/// A move from `from` to `to` at Moving Speed `speed`.
struct Travel {
    /// From the goal write until Present Position is within 2 ticks of the goal, s.
    total_s: f64,
    /// Between the 25 % and 75 % crossings of the travel, s (the cruise, free of start and end).
    middle_half_s: f64,
    /// Highest Present Speed magnitude seen.
    peak_speed: u16,
}

fn travel(speed: u16, from: u16, to: u16) -> Travel {
    let (mut s, mut j) = enabled_servo_at(from);
    assert!(write_u16(&mut s, &reg::MOVING_SPEED, speed).is_empty());
    assert!(write_u16(&mut s, &reg::GOAL_POSITION, to).is_empty());
    let span = f64::from(from.abs_diff(to));
    let progress = |p: u16| f64::from(p.abs_diff(from)) / span;
    let (mut t, mut t25, mut t75) = (0.0, None, None);
    let mut peak_speed = 0;
    while t < 10.0 {
        j.step(&mut s);
        t += DT;
        let m = s.memory();
        peak_speed = peak_speed.max(m.get(&reg::PRESENT_SPEED) & units::MAGNITUDE_MASK);
        let p = m.get(&reg::PRESENT_POSITION);
        if t25.is_none() && progress(p) >= 0.25 {
            t25 = Some(t);
        }
        if t75.is_none() && progress(p) >= 0.75 {
            t75 = Some(t);
        }
        if p.abs_diff(to) <= 2 {
            return Travel {
                total_s: t,
                middle_half_s: t75.unwrap() - t25.unwrap(),
                peak_speed,
            };
        }
    }
    panic!("goal {to} not reached from {from} at speed {speed}");
}

#[test]
fn goal_is_reached_at_the_set_moving_speed() {
    // e-manual: Moving Speed unit about 0.111 rpm (0.666 deg/s); eq. 4.7: 150/512 deg per tick.
    for (speed, from, to) in [(100u16, 512u16, 812u16), (300, 300, 700), (50, 600, 500)] {
        let deg_per_s = f64::from(speed) * 0.111 * 6.0;
        let deg = f64::from(from.abs_diff(to)) * 150.0 / 512.0;
        let tr = travel(speed, from, to);
        // Cruise: half the travel takes half the travel at the set speed, within 2 %.
        let cruise = deg / 2.0 / deg_per_s;
        assert!(
            (tr.middle_half_s - cruise).abs() / cruise < 0.02,
            "speed {speed}: middle half in {:.4} s, expected {cruise:.4} s",
            tr.middle_half_s
        );
        // Whole move: the set speed's travel time plus the tracking lag, within 5 %.
        let expected = deg / deg_per_s;
        assert!(
            (tr.total_s - expected).abs() / expected < 0.05,
            "speed {speed}: {:.3} s, expected {expected:.3} s",
            tr.total_s
        );
        // Present Speed reads the set speed while cruising (same unit); the catch-up after the start
        // overshoots it a little.
        assert!(
            tr.peak_speed >= speed && tr.peak_speed <= speed + speed / 5 + 3,
            "speed {speed}: peak Present Speed {}",
            tr.peak_speed
        );
    }
}

#[test]
fn moving_speed_zero_and_above_the_motor_ceiling_run_at_no_load_speed() {
    // 0 = no speed control; 1023 = 114 rpm exceeds the AX-18A's 97 rpm no-load speed: either way the
    // motor's own ceiling (97 rpm times the 983/1023 torque limit as drive) sets the pace.
    for speed in [0u16, 1023] {
        let rpm = f64::from(travel(speed, 100, 900).peak_speed) * 0.111;
        assert!(
            (85.0..=97.0).contains(&rpm),
            "Moving Speed {speed}: peak {rpm:.1} rpm"
        );
    }
}

#[test]
fn available_torque_falls_linearly_with_speed() {
    // e-manual: stall 1.8 N m, no load 97 rpm at 12 V. Full drive with Torque Limit 1023.
    let (mut s, _) = enabled_servo_at(200);
    assert!(write_u16(&mut s, &reg::TORQUE_LIMIT, 1023).is_empty());
    assert!(write_u16(&mut s, &reg::GOAL_POSITION, 1000).is_empty());
    let w_nl = units::rpm_to_rad_s(97.0);
    let angle = units::ticks_to_rad(200);
    let stall = s.motor_torque(angle, 0.0, DT);
    let half = s.motor_torque(angle, w_nl / 2.0, DT);
    let free = s.motor_torque(angle, w_nl, DT);
    assert!((stall - 1.8).abs() < 1e-9, "stall torque {stall}");
    assert!((half - 0.9).abs() < 1e-9, "half-speed torque {half}");
    assert!(free.abs() < 1e-9, "no-load torque {free}");
}

#[test]
fn positive_torque_drives_the_angle_up() {
    let (mut s, _) = enabled_servo_at(512);
    write_u16(&mut s, &reg::GOAL_POSITION, 600);
    assert!(s.motor_torque(units::ticks_to_rad(512), 0.0, DT) > 0.0);
    write_u16(&mut s, &reg::GOAL_POSITION, 400);
    assert!(s.motor_torque(units::ticks_to_rad(512), 0.0, DT) < 0.0);
}

/// Mean deflection (ticks) holding goal 512 against a constant external torque, slope `slope` both sides.
fn deflection(slope: u8, external: f64) -> f64 {
    let (mut s, mut j) = enabled_servo_at(512);
    write(&mut s, reg::CW_COMPLIANCE_SLOPE.address, &[slope, slope]);
    j.external = external;
    let mut sum = 0.0;
    let mut n = 0.0;
    for i in 0..4000 {
        j.step(&mut s);
        if i >= 3000 {
            sum += f64::from(s.memory().get(&reg::PRESENT_POSITION)) - 512.0;
            n += 1.0;
        }
    }
    sum / n
}

#[test]
fn compliance_slope_sets_the_stiffness() {
    // e-manual compliance curve: no torque inside the margin (1), then from the punch (32) up to the
    // torque limit (983) over `slope` ticks. Holding tau_ext needs drive d = tau_ext / 1.8 N m, reached
    // at |e| = margin + slope * (d - punch) / (limit - punch).
    let tau = 0.3;
    let (p, l) = (32.0 / 1023.0, 983.0 / 1023.0);
    let mut last = 0.0;
    for slope in [16u8, 32, 64, 128] {
        let expected = 1.0 + f64::from(slope) * (tau / 1.8 - p) / (l - p);
        let d = -deflection(slope, -tau);
        assert!(
            (d - expected).abs() < 1.5,
            "slope {slope}: deflection {d:.2} ticks, expected {expected:.2}"
        );
        assert!(d > last, "deflection must grow with the slope");
        last = d;
    }
}

#[test]
fn compliance_margin_is_a_dead_band() {
    let (mut s, _) = enabled_servo_at(512);
    write(&mut s, reg::CW_COMPLIANCE_MARGIN.address, &[5, 5]);
    for e in [-5i32, -1, 0, 3, 5] {
        let angle = units::ticks_to_rad((512 + e) as u16);
        assert_eq!(
            s.motor_torque(angle, 0.0, DT),
            0.0,
            "error {e} inside the margin"
        );
    }
    // Just outside: at least the punch (32/1023 of stall) drives back towards the goal.
    let t = s.motor_torque(units::ticks_to_rad(506), 0.0, DT);
    assert!(
        t >= 1.8 * 32.0 / 1023.0 - 1e-12,
        "punch at the margin edge: {t}"
    );
}

#[test]
fn present_values_are_encoded_as_the_e_manual_says() {
    let (mut s, mut j) = enabled_servo_at(800);
    write_u16(&mut s, &reg::MOVING_SPEED, 200);
    write_u16(&mut s, &reg::GOAL_POSITION, 300);
    for _ in 0..500 {
        j.step(&mut s);
    }
    // Refresh the present values at the joint's current angle (a zero-length step).
    s.update(j.angle, j.rate, 0.0);
    let m = s.memory();
    // Moving CW (decreasing ticks): bit 10 set in Present Speed and in Present Load (driving CW).
    assert_ne!(m.get(&reg::PRESENT_SPEED) & 0x400, 0);
    assert_ne!(m.get(&reg::PRESENT_LOAD) & 0x400, 0);
    assert_eq!(m.get_u8(&reg::MOVING), 1);
    // 10-bit quantisation of eq. 4.7.
    assert_eq!(m.get(&reg::PRESENT_POSITION), units::rad_to_ticks(j.angle));
    assert_eq!(m.get_u8(&reg::PRESENT_VOLTAGE), 120);
    for _ in 0..5000 {
        j.step(&mut s);
    }
    assert_eq!(
        s.memory().get_u8(&reg::MOVING),
        0,
        "Moving clears at the goal"
    );
    assert!(s.memory().get(&reg::PRESENT_POSITION).abs_diff(300) <= 1);
}

#[test]
fn torque_off_gives_no_torque_and_the_profile_restarts_from_the_shaft() {
    let (mut s, _) = enabled_servo_at(512);
    write(&mut s, reg::TORQUE_ENABLE.address, &[0]);
    write_u16(&mut s, &reg::GOAL_POSITION, 900);
    assert_eq!(s.motor_torque(units::ticks_to_rad(512), 3.0, DT), 0.0);
    write_u16(&mut s, &reg::MOVING_SPEED, 10);
    s.motor_torque(units::ticks_to_rad(600), 0.0, DT);
    write(&mut s, reg::TORQUE_ENABLE.address, &[1]);
    s.motor_torque(units::ticks_to_rad(600), 0.0, DT);
    assert!(
        (s.setpoint_ticks() - 600.0).abs() < 0.1,
        "set-point {}",
        s.setpoint_ticks()
    );
}

#[test]
fn a_stalled_servo_raises_overload_and_shuts_down() {
    // Factory Alarm Shutdown 36 includes overload (bit 5): Torque Limit drops to 0 (AX-18A e-manual).
    let (mut s, mut j) = enabled_servo_at(512);
    write_u16(&mut s, &reg::MOVING_SPEED, 0);
    write_u16(&mut s, &reg::GOAL_POSITION, 700);
    j.external = -3.0; // more than the 1.8 N m stall torque
    j.inertia = 0.5;
    let mut tripped_at = None;
    for i in 0..3000 {
        j.step(&mut s);
        j.angle = units::ticks_to_rad(512); // blocked
        j.rate = 0.0;
        if tripped_at.is_none() && s.memory().get(&reg::TORQUE_LIMIT) == 0 {
            tripped_at = Some(i);
        }
    }
    let t = tripped_at.expect("overload shutdown") as f64 * DT;
    assert!((0.9..1.2).contains(&t), "shutdown after {t} s");
    assert_eq!(s.torque(), 0.0);
    assert!(s.alarm_bits().contains(ErrorBits::OVERLOAD));
    assert!(s.led_on(), "Alarm LED 36 includes overload");
    let ping = InstructionPacket::ping(1).unwrap();
    assert_eq!(
        s.handle_instruction(&ping).unwrap().error.0,
        ErrorBits::OVERLOAD
    );
    // Writing a non-zero Torque Limit re-arms it.
    write_u16(&mut s, &reg::TORQUE_LIMIT, 500);
    assert!(s.alarm_bits().is_empty());
    assert!(!s.is_shut_down());
}

#[test]
fn forced_overload_hook_cuts_the_torque_until_rearmed() {
    let (mut s, mut j) = enabled_servo_at(512);
    write_u16(&mut s, &reg::GOAL_POSITION, 600);
    s.force_overload(true);
    j.step(&mut s);
    j.step(&mut s);
    assert_eq!(s.memory().get(&reg::TORQUE_LIMIT), 0);
    assert_eq!(s.torque(), 0.0);
    s.force_overload(false);
    j.step(&mut s);
    assert!(
        s.alarm_bits().contains(ErrorBits::OVERLOAD),
        "latched until Torque Limit is written"
    );
    write_u16(&mut s, &reg::TORQUE_LIMIT, 1023);
    j.step(&mut s);
    assert!(s.alarm_bits().is_empty());
    assert!(s.torque() > 0.0);
}

#[test]
fn overheating_a_stalled_servo_sets_the_overheating_alarm() {
    // Stalled at full drive (26 W in the winding) it crosses the AX-18A's 75 C limit within minutes.
    let params = ServoParams {
        overload_time_s: f64::INFINITY,
        ..ServoParams::default()
    };
    let mut s = EmulatedServo::new(1, params, units::ticks_to_rad(512));
    write(&mut s, reg::TORQUE_ENABLE.address, &[1]);
    write_u16(&mut s, &reg::GOAL_POSITION, 900);
    let mut t = 0.0;
    while !s.alarm_bits().contains(ErrorBits::OVERHEATING) {
        s.motor_torque(units::ticks_to_rad(512), 0.0, 0.01);
        t += 0.01;
        assert!(t < 600.0, "never overheated");
    }
    assert!(s.memory().get_u8(&reg::PRESENT_TEMPERATURE) >= 75);
    assert!((20.0..300.0).contains(&t), "overheated after {t} s");
    assert_eq!(
        s.memory().get(&reg::TORQUE_LIMIT),
        0,
        "Alarm Shutdown 36 includes overheating"
    );
}

#[test]
fn max_torque_becomes_the_torque_limit_at_power_up() {
    let (mut s, _) = enabled_servo_at(512);
    assert_eq!(s.memory().get(&reg::TORQUE_LIMIT), 983);
    assert!(write_u16(&mut s, &reg::MAX_TORQUE, 400).is_empty());
    assert_eq!(s.memory().get(&reg::TORQUE_LIMIT), 983, "only at power-up");
    s.power_cycle(units::ticks_to_rad(512));
    assert_eq!(s.memory().get(&reg::TORQUE_LIMIT), 400);
    assert_eq!(s.memory().get_u8(&reg::TORQUE_ENABLE), 0);
}

#[test]
fn a_read_after_any_step_returns_that_steps_present_values() {
    // Present Speed, Load, Voltage and Temperature are written into the table only when
    // something reads it: a READ_DATA after any step must still see that step's values, encoded
    // from the joint rate the step was given and the drive and temperature it left.
    let (mut s, mut j) = enabled_servo_at(800);
    write_u16(&mut s, &reg::MOVING_SPEED, 300);
    write_u16(&mut s, &reg::GOAL_POSITION, 300);
    let read = InstructionPacket::read(1, reg::PRESENT_POSITION.address, 8).unwrap();
    let mut moving_reads = 0;
    for step in 0..400 {
        let rate = j.rate;
        j.step(&mut s);
        if step % 7 != 0 {
            continue;
        }
        let reply = s.handle_instruction(&read).unwrap();
        let b = reply.params.as_slice();
        let word = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        assert_eq!(word(2), units::rad_s_to_present_speed(rate), "step {step}");
        assert_eq!(word(4), units::fraction_to_load(s.drive()), "step {step}");
        assert_eq!(b[6], 120, "step {step}: 12 V");
        assert_eq!(
            b[7],
            units::celsius_to_temperature(s.temperature_c()),
            "step {step}"
        );
        // The snapshot a test or tool takes says the same as the wire.
        assert_eq!(
            s.memory().read(reg::PRESENT_POSITION.address, 8).unwrap(),
            b
        );
        moving_reads += usize::from(word(2) & units::MAGNITUDE_MASK > 0);
    }
    assert!(moving_reads > 20, "the joint must move while it is read");
}

/// The joint PID of the thesis' 4-legged simulations (Table 5-4), bounded by Table 5-1's 1.76 N m.
fn thesis_pid_servo_at(ticks: u16) -> (EmulatedServo, Joint) {
    let params = ServoParams {
        joint_controller: JointController::Pid(PidGains {
            kp: 10.0,
            ki: 14.0,
            kd: 0.4,
            max_torque_nm: 1.76,
        }),
        ..ServoParams::default()
    };
    let angle = units::ticks_to_rad(ticks);
    let mut s = EmulatedServo::new(1, params, angle);
    assert!(write(&mut s, reg::TORQUE_ENABLE.address, &[1]).is_empty());
    (s, Joint::at(angle))
}

#[test]
fn the_thesis_pid_joint_holds_a_load_where_the_ax_compliance_controller_gives() {
    // A constant 0.5 N m load: the AX-18A's proportional controller settles off its goal by the
    // error its drive needs; the PID integrates the error away. Neither exceeds its torque.
    let settle = |(mut s, mut j): (EmulatedServo, Joint)| {
        j.external = -0.5;
        let mut peak: f64 = 0.0;
        for _ in 0..5000 {
            j.step(&mut s);
            peak = peak.max(s.torque().abs());
        }
        (units::ticks_to_rad(512) - j.angle, peak)
    };
    let (ax_error, ax_peak) = settle(enabled_servo_at(512));
    let (pid_error, pid_peak) = settle(thesis_pid_servo_at(512));
    assert!(ax_error > 0.005, "the AX gives under load: {ax_error} rad");
    assert!(pid_error.abs() < 1e-3, "the PID holds: {pid_error} rad");
    assert!(ax_peak <= 1.8 + 1e-9 && pid_peak <= 1.76 + 1e-9);
}

#[test]
fn the_thesis_pid_joint_obeys_torque_limit_and_torque_enable() {
    let (mut s, mut j) = thesis_pid_servo_at(512);
    // Half of full scale: at most half of 1.76 N m, however large the error.
    write_u16(&mut s, &reg::TORQUE_LIMIT, 512);
    j.external = -3.0;
    let mut peak: f64 = 0.0;
    for _ in 0..2000 {
        j.step(&mut s);
        peak = peak.max(s.torque().abs());
    }
    assert!(
        peak > 0.85 && peak <= 1.76 * 512.0 / 1023.0 + 1e-9,
        "{peak}"
    );
    // Torque off: no torque; on again at rest on its goal: no kick.
    assert!(write(&mut s, reg::TORQUE_ENABLE.address, &[0]).is_empty());
    j.step(&mut s);
    assert_eq!(s.torque(), 0.0);
    // Put the (far pushed) shaft back at rest inside the range, as a hand would.
    j.external = 0.0;
    j.rate = 0.0;
    j.angle = units::ticks_to_rad(400);
    j.step(&mut s);
    write_u16(&mut s, &reg::GOAL_POSITION, 400);
    assert!(write(&mut s, reg::TORQUE_ENABLE.address, &[1]).is_empty());
    j.step(&mut s);
    assert!(s.torque().abs() < 0.05, "fresh start: {}", s.torque());
    // A non-finite angle gives no torque and does not poison the integral.
    s.update(f64::NAN, 0.0, DT);
    assert_eq!(s.torque(), 0.0);
    j.external = -0.5;
    for _ in 0..3000 {
        j.step(&mut s);
    }
    let error = units::ticks_to_rad(400) - j.angle;
    assert!(
        error.abs() < 1e-3,
        "holds its load after the bad sample: {error} rad"
    );
}
