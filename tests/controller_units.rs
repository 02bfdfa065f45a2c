//! Unit tests of the controller's building blocks against hand-computed values: kinematics
//! (eq. 3.51-3.54, 4.7, docs/CONVENTIONS.md poses), the Kalman filter (TKJ library), the low-pass
//! filters (eq. 4.6), the attitude laws (eq. 5.2, 5.9, 2.35), the safety clamp and the config.
#![allow(clippy::unwrap_used)] // tests may unwrap

use landing_gear::controller::attitude::{
    leg_velocities, pd_output, sat, smc_output, AttitudeCommand, AttitudeController, GainSet,
    SuperTwistingAxis,
};
use landing_gear::controller::config::{
    AttitudeLaw, ControllerConfig, EstimatorConfig, KalmanConfig, PdAxisGains, PdConfig,
    SmcAxisConfig, SmcConfig, SuperTwistingAxisConfig, SuperTwistingConfig,
};
use landing_gear::controller::estimator::{compensated_gain, AttitudeEstimator, Kalman, LowPass};
use landing_gear::controller::kinematics::{
    angle_to_ticks, ticks_to_angle, KinematicsError, Leg, LegGeometry,
};
use landing_gear::controller::{Controller, ControllerError};
use landing_gear::safety::{JointLimits, SafetyError};
use std::f64::consts::{FRAC_PI_2, PI};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// ---------------------------------------------------------------- kinematics

#[test]
fn eq_4_7_ticks_and_angles() {
    assert_eq!(angle_to_ticks(0.0), Ok(512));
    // 90 deg = 307.2 ticks from the centre.
    assert_eq!(angle_to_ticks(FRAC_PI_2), Ok(819));
    assert_eq!(angle_to_ticks(-FRAC_PI_2), Ok(205));
    assert_eq!(angle_to_ticks(10.0), Ok(1023));
    assert_eq!(angle_to_ticks(-10.0), Ok(0));
    assert_eq!(angle_to_ticks(f64::NAN), Err(KinematicsError::NonFinite));
    assert_eq!(
        angle_to_ticks(f64::INFINITY),
        Err(KinematicsError::NonFinite)
    );
    assert!(close(ticks_to_angle(512), 0.0, 1e-15));
    assert!(close(
        ticks_to_angle(1023),
        511.0 * 150.0 / 512.0 * PI / 180.0,
        1e-12
    ));
    assert!(close(ticks_to_angle(0), -150.0 * PI / 180.0, 1e-12));
    for t in 0..=1023u16 {
        assert_eq!(angle_to_ticks(ticks_to_angle(t)), Ok(t));
    }
}

#[test]
fn landing_pose_is_upper_link_horizontal_lower_vertical_for_both_geometries() {
    for g in [LegGeometry::prototype(), LegGeometry::thesis_simulation()] {
        for leg in Leg::ALL {
            let (x, y) = g.landing_pose(leg);
            let [h, k] = g.ik(leg, x, y).unwrap();
            let (sh, sk) = if x < 0.0 {
                (FRAC_PI_2, -FRAC_PI_2)
            } else {
                (-FRAC_PI_2, FRAC_PI_2)
            };
            assert!(
                close(h, sh, 1e-12) && close(k, sk, 1e-12),
                "{leg:?}: {h} {k}"
            );
            // docs/CONVENTIONS.md: left hip 819, left knee 205, right hip 205, right knee 819.
            let want = if x < 0.0 { [819, 205] } else { [205, 819] };
            assert_eq!(g.ik_ticks(leg, x, y).unwrap(), want, "{leg:?}");
        }
    }
}

#[test]
fn flight_pose_ticks_prototype_within_firmware_limits() {
    // Hand-computed from App. C goalAngles at x = -+0.067, y = -0.035, L1 0.093, L2 0.096:
    // left hip 2.2854 rad (958.96), knee -2.3192 rad (58.43); right mirrored.
    let g = LegGeometry::prototype();
    assert_eq!(g.ik_ticks(Leg::LF, -0.067, -0.035).unwrap(), [959, 58]);
    assert_eq!(g.ik_ticks(Leg::RF, 0.067, -0.035).unwrap(), [65, 966]);
    let limits = JointLimits::default();
    let mut goals = [0u16; 8];
    for leg in Leg::ALL {
        let (x, y) = g.flight_pose(leg);
        let t = g.ik_ticks(leg, x, y).unwrap();
        goals[leg.servo_index(0)] = t[0];
        goals[leg.servo_index(1)] = t[1];
    }
    assert!(limits.contains_all(&goals), "{goals:?}");
    // With the thesis simulation links (0.0935/0.1045) the same pose falls outside the
    // firmware limits (left hip 983 > 963): the final clamp has to act there.
    let s = LegGeometry::thesis_simulation();
    assert_eq!(s.ik_ticks(Leg::LF, -0.067, -0.035).unwrap(), [983, 49]);
}

#[test]
fn ik_then_fk_round_trip_over_the_workspace() {
    for g in [LegGeometry::prototype(), LegGeometry::thesis_simulation()] {
        for leg in Leg::ALL {
            let sign = if leg.index() % 2 == 0 { -1.0 } else { 1.0 };
            for xi in 0..=40 {
                for yi in 0..=50 {
                    let x = sign * (0.005 + 0.12 * f64::from(xi) / 40.0);
                    let y = g.y_max + (g.y_min - g.y_max) * f64::from(yi) / 50.0;
                    let r = x.hypot(y);
                    if r > g.l1 + g.l2 || r < (g.l1 - g.l2).abs() {
                        continue;
                    }
                    let angles = g.ik(leg, x, y).unwrap();
                    let (fx, fy) = g.fk(leg, angles);
                    assert!(
                        close(fx, x, 1e-9) && close(fy, y, 1e-9),
                        "{leg:?} ({x},{y}) -> ({fx},{fy})"
                    );
                }
            }
        }
    }
}

#[test]
fn fk_then_ik_round_trip_over_the_joint_limits() {
    let g = LegGeometry::prototype();
    let lim = JointLimits::default();
    for leg in Leg::ALL {
        let (ih, ik) = (leg.servo_index(0), leg.servo_index(1));
        for th in (lim.cw[ih]..=lim.ccw[ih]).step_by(7) {
            for tk in (lim.cw[ik]..=lim.ccw[ik]).step_by(7) {
                let angles = [ticks_to_angle(th), ticks_to_angle(tk)];
                // The firmware's branch: knee bent (not straight), foot below the hip.
                if angles[1].abs() < 1e-3 {
                    continue;
                }
                let (x, y) = g.fk(leg, angles);
                if y >= -1e-3 {
                    continue;
                }
                let back = g.ik(leg, x, y).unwrap();
                assert!(
                    close(back[0], angles[0], 1e-7) && close(back[1], angles[1], 1e-7),
                    "{leg:?} ticks ({th},{tk}): {angles:?} -> ({x},{y}) -> {back:?}"
                );
            }
        }
    }
}

#[test]
fn hip_foot_height_from_present_ticks() {
    let g = LegGeometry::prototype();
    // Landing pose ticks: one tick is 5.1 mrad, so the foot is within ~1 mm of (-L1, -L2).
    let (x, y) = g.hip_foot_from_ticks(Leg::LF, [819, 205]);
    assert!(
        close(x, -0.093, 1e-3) && close(y, -0.096, 1e-3),
        "({x},{y})"
    );
    let (x, y) = g.hip_foot_from_ticks(Leg::RB, [205, 819]);
    assert!(close(x, 0.093, 1e-3) && close(y, -0.096, 1e-3), "({x},{y})");
}

#[test]
fn ik_rejects_instead_of_producing_nan() {
    let g = LegGeometry::prototype();
    assert_eq!(
        g.ik(Leg::LF, f64::NAN, -0.1),
        Err(KinematicsError::NonFinite)
    );
    assert_eq!(
        g.ik(Leg::LF, -0.05, 0.0),
        Err(KinematicsError::NotBelowHip { y: 0.0 })
    );
    assert!(matches!(
        g.ik(Leg::LF, -0.3, -0.3),
        Err(KinematicsError::OutOfReach { .. })
    ));
    assert!(matches!(
        g.ik(Leg::RF, 0.0, -0.001),
        Err(KinematicsError::OutOfReach { .. })
    ));
    // Exactly at full stretch: acos argument clamped, finite result, leg straight.
    let [h, k] = g.ik(Leg::LF, 0.0, -(g.l1 + g.l2)).unwrap();
    assert!(
        h.is_finite() && close(k, 0.0, 1e-6) && close(h, 0.0, 1e-6),
        "{h} {k}"
    );
    let bad = LegGeometry {
        y_max: -0.5,
        ..LegGeometry::prototype()
    };
    assert!(bad.validate().is_err());
    assert!(Controller::new(&ControllerConfig::default(), &bad).is_err());
}

// ---------------------------------------------------------------- estimation

#[test]
fn kalman_first_steps_by_hand() {
    // TKJ library, Q_angle 0.001, Q_bias 0.003, R 0.03, zero state; constant measurement 1 rad,
    // gyro 0, dt 0.05.
    let mut k = Kalman::new(&KalmanConfig::default());
    // Step 1: P00 = dt*Q_angle = 5e-5, P11 = dt*Q_bias = 1.5e-4; K0 = 5e-5/(5e-5 + 0.03).
    let a1 = k.get_angle(1.0, 0.0, 0.05);
    let k0 = 5e-5 / 0.03005;
    assert!(close(a1, k0, 1e-15), "{a1}");
    assert_eq!(k.bias(), 0.0);
    let p = k.covariance();
    assert!(close(p[0][0], 5e-5 * (1.0 - k0), 1e-18) && close(p[1][1], 1.5e-4, 1e-18));
    // Step 2: P00 = P00' + dt(dt P11 + Q_angle), P01 = P10 = -dt P11, P11 = 3e-4.
    let p00 = 5e-5 * (1.0 - k0) + 0.05 * (0.05 * 1.5e-4 + 0.001);
    let p10 = -0.05 * 1.5e-4;
    let s = p00 + 0.03;
    let a2_want = a1 + p00 / s * (1.0 - a1);
    let b2_want = p10 / s * (1.0 - a1);
    let a2 = k.get_angle(1.0, 0.0, 0.05);
    assert!(close(a2, a2_want, 1e-15) && close(k.bias(), b2_want, 1e-15));
    // Same figures from an independent run of the C library's arithmetic.
    assert!(close(a2, 0.004_990_270_912_335_407_5, 1e-15));
    assert!(close(k.bias(), -0.000_248_752_432_271_916_2, 1e-15));
    let a3 = k.get_angle(1.0, 0.0, 0.05);
    assert!(close(a3, 0.010_000_724_407_764_646, 1e-15));
}

#[test]
fn kalman_converges_to_constant_angle_and_learns_gyro_bias() {
    let mut k = Kalman::new(&KalmanConfig::default());
    for _ in 0..4000 {
        // Body still at 0.3 rad, gyro reading a constant 0.05 rad/s bias.
        k.get_angle(0.3, 0.05, 0.05);
    }
    assert!(close(k.angle(), 0.3, 1e-4), "{}", k.angle());
    assert!(close(k.bias(), 0.05, 1e-4), "{}", k.bias());
}

#[test]
fn low_pass_eq_4_6_by_hand_and_rate_compensation() {
    let mut f = LowPass::new(0.75, 0.05);
    assert_eq!(f.update(100.0, 0.0), 100.0); // seeds
    assert_eq!(f.update(500.0, 0.05), 0.75 * 500.0 + 0.25 * 100.0);
    assert_eq!(f.update(500.0, 0.0), 400.0); // no time elapsed: holds
    assert_eq!(compensated_gain(0.25, 0.05, 0.05), 0.25);
    assert_eq!(compensated_gain(0.25, 0.0, 0.05), 0.0);
    // Ten 5 ms steps equal one 50 ms step (same time constant at 200 Hz).
    let (mut a, mut b) = (LowPass::new(0.25, 0.05), LowPass::new(0.25, 0.05));
    a.update(0.0, 0.0);
    b.update(0.0, 0.0);
    for n in 1..=40 {
        let y = b.update(1000.0, 0.005);
        if n % 10 == 0 {
            let x = a.update(1000.0, 0.05);
            assert!(close(x, y, 1e-9), "{x} {y}");
        }
    }
}

fn accel_for(roll: f64, pitch: f64) -> [i16; 3] {
    // Specific force in FLU body axes for ZYX roll/pitch, 16384 LSB/g.
    let g = 16384.0;
    [
        (-pitch.sin() * g).round() as i16,
        (pitch.cos() * roll.sin() * g).round() as i16,
        (pitch.cos() * roll.cos() * g).round() as i16,
    ]
}

#[test]
fn estimator_identity_mounting_recovers_flu_roll_and_pitch() {
    let mut e = AttitudeEstimator::new(&EstimatorConfig::simulator());
    // Left side up (roll > 0) and nose down (pitch > 0).
    let (r, p) = e.update(accel_for(0.1, 0.05), [0; 3], 0.0);
    assert!(close(r, 0.1, 2e-4) && close(p, 0.05, 2e-4), "{r} {p}");
    // A gyro rate about body x integrates into roll before the accelerometer catches up.
    let one_dps = 131;
    let (r2, p2) = e.update(accel_for(0.1, 0.05), [10 * one_dps, 0, 0], 0.05);
    assert!(r2 > r && close(p2, p, 1e-9), "{r2} {p2}");
}

#[test]
fn estimator_prototype_mounting_reproduces_the_firmware_formulas() {
    let mut e = AttitudeEstimator::new(&EstimatorConfig::prototype());
    // Firmware: roll2 = atan2(accX, sqrt(accZ^2+accY^2)) + 0.17, pitch2 = atan2(accY, accZ),
    // roll rate -gy, pitch rate +gx. Its roll is the negative of the FLU roll.
    let (ax, ay, az) = (-3000i16, 0i16, 16000i16);
    e.update([ax, ay, az], [0, 262, 0], 0.0);
    let (fx, fy, fz) = (f64::from(ax), f64::from(ay), f64::from(az));
    let roll_fw = fx.atan2((fz * fz + fy * fy).sqrt()) + 0.17;
    let (roll, pitch) = e.accel_angles();
    assert!(close(roll, -roll_fw, 1e-12), "{roll} {roll_fw}");
    assert!(close(pitch, fy.atan2(fz), 1e-12));
    let (p, q) = e.gyro_rates();
    let rate_fw = -(262.0 / 131.0_f64).to_radians();
    assert!(close(p, -rate_fw, 1e-12) && close(q, 0.0, 1e-12));
    // Pitch-only tilt: exact match of the pitch formula.
    let mut e = AttitudeEstimator::new(&EstimatorConfig::prototype());
    e.update([0, 2500, 16000], [131, 0, 0], 0.0);
    let (_, pitch) = e.accel_angles();
    assert!(close(pitch, 2500f64.atan2(16000.0), 1e-12));
    assert!(close(e.gyro_rates().1, 1f64.to_radians(), 1e-12));
}

// ---------------------------------------------------------------- attitude laws

#[test]
fn pd_eq_5_2_by_hand() {
    let g = PdAxisGains {
        kp: 0.25,
        kd: 0.025,
    };
    // 0.25*0.1 + 0.025*(0.1 - 0)/0.05
    assert!(close(pd_output(g, 0.1, 0.0, 0.05), 0.075, 1e-15));
    assert!(close(pd_output(g, 0.1, 0.0, 0.0), 0.025, 1e-15)); // dt 0: no derivative

    let mut c = AttitudeController::new(
        AttitudeLaw::Pd,
        PdConfig::default(),
        SmcConfig::default(),
        SuperTwistingConfig::default(),
    );
    c.update(GainSet::Stage1, 0.1, -0.05, 0.05);
    let mut c2 = c.clone();
    // Stage 1: roll 0.25*0.08 + 0.025*(0.08-0.1)/0.05 = 0.01,
    //          pitch 0.07*(-0.04) + 0.00375*(-0.04+0.05)/0.05 = -0.00205.
    let s1 = c.update(GainSet::Stage1, 0.08, -0.04, 0.05);
    assert!(
        close(s1.roll, 0.01, 1e-15) && close(s1.pitch, -0.00205, 1e-15),
        "{s1:?}"
    );
    // Stage 2: roll 0.5*0.08 + 0.05*(-0.02)/0.05 = 0.02, pitch 0.075*(-0.04) + 0.0075*0.2 = -0.0015.
    let s2 = c2.update(GainSet::Stage2, 0.08, -0.04, 0.05);
    assert!(
        close(s2.roll, 0.02, 1e-15) && close(s2.pitch, -0.0015, 1e-15),
        "{s2:?}"
    );
    // Same continuous-time law at 5 ms: the derivative uses the real dt.
    let s3 = c2.update(GainSet::Stage2, 0.079, -0.04, 0.005);
    assert!(close(s3.roll, 0.5 * 0.079 + 0.05 * (-0.001) / 0.005, 1e-15));
}

#[test]
fn boundary_layer_smc_eq_5_9_by_hand() {
    assert_eq!(sat(0.5, 0.2), 1.0);
    assert_eq!(sat(-0.3, 0.2), -1.0);
    assert!(close(sat(0.1, 0.2), 0.5, 1e-15));
    assert_eq!(sat(0.0, 0.0), 0.0);
    let roll = SmcAxisConfig {
        k_d: 0.1,
        delta: 0.2,
    };
    let pitch = SmcAxisConfig {
        k_d: 0.035,
        delta: 0.2,
    };
    assert!(close(smc_output(roll, 0.1), 0.05, 1e-15));
    assert!(close(smc_output(roll, 0.5), 0.1, 1e-15));
    assert!(close(smc_output(roll, -0.3), -0.1, 1e-15));
    assert!(close(smc_output(pitch, 0.05), 0.00875, 1e-15));
    let mut c = AttitudeController::new(
        AttitudeLaw::Smc,
        PdConfig::default(),
        SmcConfig::default(),
        SuperTwistingConfig::default(),
    );
    let out = c.update(GainSet::Stage1, 0.1, 0.05, 0.05);
    assert!(close(out.roll, 0.05, 1e-15) && close(out.pitch, 0.00875, 1e-15));
}

#[test]
fn super_twisting_eq_2_35_by_hand() {
    let cfg = SuperTwistingAxisConfig {
        lambda: 0.1,
        w: 0.005,
        exponent: 0.75,
        u_max: None,
    };
    let mut st = SuperTwistingAxis::default();
    // w = 0.005*0.05 = 0.00025; 0.16^0.75 = 0.4^1.5 = 0.252982; u = 0.0252982 + 0.00025.
    let u1 = st.update(cfg, 0.16, 0.05);
    assert!(close(u1, 0.025_298_221_281_347_03 + 0.00025, 1e-12), "{u1}");
    // e = -0.0016: 0.0016^0.75 = 0.04^1.5 = 0.008; w back to 0; u = -0.1*0.008.
    let u2 = st.update(cfg, -0.0016, 0.05);
    assert!(close(u2, -0.0008, 1e-12) && close(st.w, 0.0, 1e-15), "{u2}");
    // sgn(0) = 0: no NaN (the firmware's s/abs(s) was 0/0), the integral holds.
    st.w = 0.001;
    assert_eq!(st.update(cfg, 0.0, 0.05), 0.001);
    // Output bound of eq. 2.33: while |u| > U the integral decays by u*dt.
    let bounded = SuperTwistingAxisConfig {
        u_max: Some(0.01),
        ..cfg
    };
    let mut st = SuperTwistingAxis { w: 0.02 };
    let prop = 0.1 * 0.16f64.powf(0.75);
    let u = st.update(bounded, 0.16, 0.05);
    assert!(close(st.w, 0.02 - (prop + 0.02) * 0.05, 1e-15) && close(u, prop + st.w, 1e-15));
}

#[test]
fn leg_velocities_level_the_body_in_flu() {
    // Body rolled left side up: roll > 0 = set-point, error < 0, command < 0 for every law.
    let v = leg_velocities(AttitudeCommand {
        roll: -0.01,
        pitch: 0.0,
    });
    // [LF, RF, LB, RB]; positive = foot toward the hip (retract). Left legs retract and right
    // legs extend, which lowers the left side of a body standing on its feet.
    assert!(
        v[0] > 0.0 && v[2] > 0.0 && v[1] < 0.0 && v[3] < 0.0,
        "{v:?}"
    );
    // Nose down: pitch > 0, command < 0: front legs extend (raise the nose), back legs retract.
    let v = leg_velocities(AttitudeCommand {
        roll: 0.0,
        pitch: -0.01,
    });
    assert!(
        v[0] < 0.0 && v[1] < 0.0 && v[2] > 0.0 && v[3] > 0.0,
        "{v:?}"
    );
    // Magnitudes add per leg.
    let v = leg_velocities(AttitudeCommand {
        roll: 0.02,
        pitch: 0.01,
    });
    assert!(close(v[0], -0.01, 1e-15) && close(v[1], 0.03, 1e-15));
    assert!(close(v[2], -0.03, 1e-15) && close(v[3], 0.01, 1e-15));
}

// ---------------------------------------------------------------- safety

#[test]
fn joint_limits_default_are_the_firmware_limits_and_clamp() {
    let l = JointLimits::default();
    assert_eq!(l.cw, [611, 51, 61, 512, 611, 51, 61, 512]);
    assert_eq!(l.ccw, [963, 512, 413, 973, 963, 512, 413, 973]);
    let c = l.clamp(&[0, 1023, 500, 0, 963, 52, 61, 1000]);
    assert_eq!(c.ticks(), &[611, 512, 413, 512, 963, 52, 61, 973]);
    assert!(l.contains_all(c.ticks()));
    assert_eq!(c.get(1), Some(611));
    assert_eq!(c.get(0), None);
    assert_eq!(c.get(9), None);
    assert!(!l.contains(8, 600));
    assert!(JointLimits::new([0; 8], [1023; 8]).is_ok());
    assert_eq!(
        JointLimits::new([600; 8], [500; 8]),
        Err(SafetyError::InvalidLimits {
            id: 1,
            cw: 600,
            ccw: 500
        })
    );
    // Inverted pair built through the public fields: clamp still cannot panic.
    let inverted = JointLimits {
        cw: [600; 8],
        ccw: [500; 8],
    };
    assert!(inverted.validate().is_err());
    assert_eq!(inverted.clamp(&[0; 8]).ticks(), &[500; 8]);
}

// ---------------------------------------------------------------- config

#[test]
fn default_config_is_the_firmware_in_per_second_units() {
    let c = ControllerConfig::default();
    assert_eq!(c, ControllerConfig::prototype());
    assert_eq!(c.attitude, AttitudeLaw::Pd);
    assert_eq!(
        (c.flight_above_mm, c.landing_below_mm, c.lift_reset_above_mm),
        (500.0, 300.0, 250.0)
    );
    assert_eq!((c.contact_threshold, c.force_setpoint), (300.0, 400.0));
    // incr 0.002 m and incr2 0.0002 m per 50 ms cycle; 20 balanced cycles.
    assert!(close(c.extend_rate_m_s * 0.05, 0.002, 1e-15));
    assert!(close(c.stage2_extend_rate_m_s * 0.05, 0.0002, 1e-15));
    assert!(close(c.lock_after_s / 0.05, 20.0, 1e-12));
    assert_eq!((c.speed_positioning, c.speed_landing), (150, 300));
    assert_eq!((c.force.kp, c.force.kd), (0.00025, 0.000025));
    assert_eq!(
        (
            c.setpoints.roll_rad,
            c.setpoints.pitch_rad,
            c.setpoints.balance_band_rad
        ),
        (0.0, 0.02, 0.01)
    );
    assert_eq!((c.pd.stage1.roll.kp, c.pd.stage1.roll.kd), (0.25, 0.025));
    assert_eq!(
        (c.pd.stage1.pitch.kp, c.pd.stage1.pitch.kd),
        (0.07, 0.00375)
    );
    assert_eq!((c.pd.stage2.roll.kp, c.pd.stage2.roll.kd), (0.5, 0.05));
    assert_eq!(
        (c.pd.stage2.pitch.kp, c.pd.stage2.pitch.kd),
        (0.075, 0.0075)
    );
    assert_eq!(
        (
            c.smc.roll.k_d,
            c.smc.roll.delta,
            c.smc.pitch.k_d,
            c.smc.pitch.delta
        ),
        (0.1, 0.2, 0.035, 0.2)
    );
    let st = c.super_twisting;
    assert_eq!(
        (st.roll.lambda, st.roll.w, st.pitch.lambda, st.pitch.w),
        (0.1, 0.005, 0.025, 0.0003)
    );
    assert_eq!((st.roll.exponent, st.pitch.exponent), (0.75, 0.75));
    let e = &c.estimator;
    assert_eq!(
        (e.accel_alpha, e.gyro_alpha, e.fsr_alpha, e.range_gain),
        (0.5, 0.5, 0.75, 0.25)
    );
    assert_eq!(
        (e.kalman.q_angle, e.kalman.q_bias, e.kalman.r_measure),
        (0.001, 0.003, 0.03)
    );
    assert_eq!(
        (e.reference_period_s, e.gyro_lsb_per_dps, e.roll_offset_rad),
        (0.05, 131.0, -0.17)
    );
    let sim = ControllerConfig::simulator();
    assert_eq!(
        sim.estimator.imu_to_body,
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(
        (sim.estimator.roll_offset_rad, sim.setpoints.pitch_rad),
        (0.0, 0.0)
    );
}

#[test]
fn config_toml_round_trip_partial_tables_and_unknown_keys() {
    for cfg in [ControllerConfig::prototype(), ControllerConfig::simulator()] {
        let text = toml::to_string(&cfg).unwrap();
        let back: ControllerConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
    }
    let partial: ControllerConfig = toml::from_str(
        "attitude = \"super-twisting\"\n[setpoints]\npitch_rad = 0.0\n[super_twisting.roll]\nlambda = 0.2\nw = 0.0\nexponent = 0.5\n",
    )
    .unwrap();
    assert_eq!(partial.attitude, AttitudeLaw::SuperTwisting);
    assert_eq!(partial.setpoints.pitch_rad, 0.0);
    assert_eq!(partial.setpoints.balance_band_rad, 0.01);
    assert_eq!(partial.super_twisting.roll.exponent, 0.5);
    assert_eq!(
        partial.super_twisting.pitch,
        SuperTwistingConfig::default().pitch
    );
    let smc: ControllerConfig = toml::from_str("attitude = \"smc\"").unwrap();
    assert_eq!(smc.attitude, AttitudeLaw::Smc);
    let err = toml::from_str::<ControllerConfig>("[force]\nkpp = 1.0\n").unwrap_err();
    assert!(err.to_string().contains("kpp"), "{err}");
    let err = toml::from_str::<ControllerConfig>("attitude = \"pid\"").unwrap_err();
    assert!(err.to_string().contains("pid"), "{err}");
}

#[test]
fn controller_new_rejects_out_of_domain_config() {
    let g = LegGeometry::prototype();
    let mut c = ControllerConfig::default();
    c.estimator.fsr_alpha = 1.5;
    assert!(matches!(
        Controller::new(&c, &g),
        Err(ControllerError::InvalidConfig {
            field: "estimator.fsr_alpha",
            ..
        })
    ));
    let mut c = ControllerConfig::default();
    c.estimator.imu_to_body = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    assert!(matches!(
        Controller::new(&c, &g),
        Err(ControllerError::InvalidConfig {
            field: "estimator.imu_to_body",
            ..
        })
    ));
    let mut c = ControllerConfig::default();
    c.force.kp = f64::NAN;
    assert!(Controller::new(&c, &g).is_err());
    let mut c = ControllerConfig::default();
    c.estimator.kalman.r_measure = 0.0;
    assert!(Controller::new(&c, &g).is_err());
    assert!(Controller::new(
        &ControllerConfig::simulator(),
        &LegGeometry::thesis_simulation()
    )
    .is_ok());
}
