//! Unit conversions against thesis Table 4-3 (joint limits in degrees and AX-18 register
//! values), eq. 4.7, the project's landing-pose ticks, and the e-manual's worked examples.

#![allow(clippy::unwrap_used)] // tests may unwrap

use landing_gear_protocol::ax18::units::*;

/// Thesis Table 4-3: (servo, lower deg, lower register, higher deg, higher register).
const TABLE_4_3: [(&str, f64, u16, f64, u16); 4] = [
    ("LH", 29.0, 611, 135.0, 973),
    ("LK", -119.0, 106, 0.0, 512),
    ("RH", -135.0, 51, -29.0, 413),
    ("RK", 0.0, 512, 119.0, 918),
];

#[test]
fn table_4_3_degrees_to_registers() {
    for (servo, lo_deg, lo, hi_deg, hi) in TABLE_4_3 {
        assert_eq!(deg_to_ticks(lo_deg), lo, "{servo} lower");
        assert_eq!(deg_to_ticks(hi_deg), hi, "{servo} higher");
        assert_eq!(rad_to_ticks(lo_deg.to_radians()), lo, "{servo} lower (rad)");
        assert_eq!(
            rad_to_ticks(hi_deg.to_radians()),
            hi,
            "{servo} higher (rad)"
        );
        // And back, within half a tick.
        assert!(
            (ticks_to_deg(lo) - lo_deg).abs() <= DEG_PER_TICK / 2.0,
            "{servo}"
        );
        assert!(
            (ticks_to_rad(hi) - hi_deg.to_radians()).abs() <= RAD_PER_TICK / 2.0,
            "{servo}"
        );
    }
}

#[test]
fn firmware_truncation_misses_table_4_3_where_rounding_hits_it() {
    // App. C angl2enc: (int)(angl / 3.1416 * 180 / 150 * 512 + 512), pi written as 3.1416.
    #[allow(clippy::approx_constant)]
    let firmware = |rad: f64| (rad / 3.1416 * 180.0 / 150.0 * 512.0 + 512.0) as i32;
    assert_eq!(firmware(29f64.to_radians()), 610);
    assert_eq!(rad_to_ticks(29f64.to_radians()), 611);
}

#[test]
fn eq_4_7_endpoints_and_centre() {
    assert_eq!(ticks_to_rad(512), 0.0);
    // 0 ticks is -150 degrees = -2.618 rad (thesis: range of +-2.618 rad).
    assert!((ticks_to_rad(0) + 2.618).abs() < 1e-3);
    assert!((ticks_to_deg(0) + 150.0).abs() < 1e-12);
    assert!((ticks_to_deg(1023) - 511.0 * 150.0 / 512.0).abs() < 1e-12);
    assert!(
        (DEG_PER_TICK - 0.29).abs() < 0.003,
        "about 0.29 deg per unit"
    );
    assert_eq!(rad_to_ticks(10.0), 1023);
    assert_eq!(rad_to_ticks(-10.0), 0);
    assert_eq!(rad_to_ticks(f64::NAN), 512);
    assert_eq!(rad_to_ticks(f64::INFINITY), 1023);
    for t in 0..=TICKS_MAX {
        assert_eq!(rad_to_ticks(ticks_to_rad(t)), t);
        assert_eq!(deg_to_ticks(ticks_to_deg(t)), t);
    }
}

#[test]
fn landing_pose_ticks_of_the_conventions() {
    use core::f64::consts::FRAC_PI_2;
    // Left hip +pi/2, left knee -pi/2, right hip -pi/2, right knee +pi/2.
    assert_eq!(rad_to_ticks(FRAC_PI_2), 819);
    assert_eq!(rad_to_ticks(-FRAC_PI_2), 205);
}

#[test]
fn moving_speed() {
    // e-manual: 300 is about 33.3 rpm; 1023 about 114 rpm; 0 = no speed control.
    assert!((moving_speed_to_rpm(300).unwrap() - 33.3).abs() < 1e-9);
    assert!((moving_speed_to_rpm(1023).unwrap() - 114.0).abs() < 0.5);
    assert_eq!(moving_speed_to_rpm(0), None);
    assert_eq!(moving_speed_to_rad_s(0), None);
    assert_eq!(rpm_to_moving_speed(33.3), 300);
    assert_eq!(rpm_to_moving_speed(1000.0), 1023);
    assert_eq!(rpm_to_moving_speed(0.0), 1);
    assert_eq!(rpm_to_moving_speed(-5.0), 1);
    assert_eq!(rpm_to_moving_speed(f64::NAN), 1);
    // The AX-18A's no-load ceiling in Moving Speed units.
    assert_eq!(rpm_to_moving_speed(NO_LOAD_RPM), 874);
    let w = moving_speed_to_rad_s(300).unwrap();
    assert!((w - 33.3 * 2.0 * core::f64::consts::PI / 60.0).abs() < 1e-12);
    assert_eq!(rad_s_to_moving_speed(w), 300);
    assert!((rad_s_to_rpm(rpm_to_rad_s(42.0)) - 42.0).abs() < 1e-12);
}

#[test]
fn present_speed_and_load_direction_bit() {
    // Bit 10 set = CW = negative; 0 and 1024 both mean zero.
    assert_eq!(decode_signed(300), 300);
    assert_eq!(decode_signed(1024 + 300), -300);
    assert_eq!(decode_signed(1024), 0);
    assert_eq!(decode_signed(0), 0);
    assert_eq!(decode_signed(2047), -1023);
    assert_eq!(decode_signed(0xF800 | 5), 5, "bits above 10 ignored");
    for v in -1023..=1023i16 {
        assert_eq!(decode_signed(encode_signed(v)), v);
    }
    assert_eq!(encode_signed(-300), 1324);
    assert_eq!(encode_signed(2000), 1023);
    assert_eq!(encode_signed(i16::MIN), 2047);
    assert!((present_speed_to_rpm(1324) + 33.3).abs() < 1e-9);
    let w = present_speed_to_rad_s(1324);
    assert_eq!(rad_s_to_present_speed(w), 1324);
    assert_eq!(rad_s_to_present_speed(f64::NAN), 0);
    // e-manual: load 512 is about 50 % CCW.
    assert!((load_to_fraction(512) - 0.5).abs() < 1e-3);
    assert!((load_to_fraction(1024 + 512) + 0.5).abs() < 1e-3);
    assert_eq!(fraction_to_load(-0.5), 1024 + 512);
    assert_eq!(fraction_to_load(3.0), 1023);
    assert!((torque_ratio(983) - 0.961).abs() < 1e-3);
}

#[test]
fn voltage_temperature_delay_baud() {
    // e-manual: 10 V reads 100; temperature reads in degrees C (READ example: 0x20 = 32 C).
    assert_eq!(voltage_to_volts(100), 10.0);
    assert_eq!(volts_to_voltage(11.1), 111);
    assert_eq!(volts_to_voltage(-1.0), 0);
    assert_eq!(volts_to_voltage(99.0), 255);
    assert_eq!(temperature_to_celsius(0x20), 32.0);
    assert_eq!(celsius_to_temperature(75.4), 75);
    assert_eq!(return_delay_to_us(250), 500);
    // e-manual Baud Rate table.
    for (code, bps) in [
        (1u8, 1_000_000u32),
        (3, 500_000),
        (4, 400_000),
        (7, 250_000),
        (9, 200_000),
    ] {
        assert_eq!(baud_code_to_bps(code), bps);
        assert_eq!(bps_to_baud_code(bps), Some(code));
    }
    for (code, bps) in [(16u8, 115_200u32), (34, 57_600), (103, 19_200), (207, 9600)] {
        assert_eq!(bps_to_baud_code(bps), Some(code), "{bps}");
        let err = (f64::from(baud_code_to_bps(code)) - f64::from(bps)) / f64::from(bps);
        assert!(err.abs() < 0.03);
    }
    assert_eq!(bps_to_baud_code(0), None);
    assert_eq!(bps_to_baud_code(3_000_000), None);
}

#[test]
fn only_the_ax18a_baud_table_is_accepted() {
    // AX-18A e-manual, Baud Rate (address 4): values 1, 3, 4, 7, 9, 16, 34, 103, 207 with
    // target rates 1M, 500k, 400k, 250k, 200k, 115200, 57600, 19200, 9600.
    let table = [
        (1u8, 1_000_000u32),
        (3, 500_000),
        (4, 400_000),
        (7, 250_000),
        (9, 200_000),
        (16, 115_200),
        (34, 57_600),
        (103, 19_200),
        (207, 9_600),
    ];
    for (code, bps) in table {
        assert_eq!(ax18_baud_code(bps), Some(code), "{bps}");
        // The rate the value really gives is the same setting.
        assert_eq!(ax18_baud_code(baud_code_to_bps(code)), Some(code));
    }
    // Rates a Dynamixel register value can give, but that the table does not list.
    for bps in [666_666u32, 2_000_000, 12_345, 300_000, 0, 115_000] {
        assert_eq!(ax18_baud_code(bps), None, "{bps}");
    }
    assert_eq!(
        ax18_baud_list(),
        "1000000, 500000, 400000, 250000, 200000, 115200, 57600, 19200, 9600"
    );
}
