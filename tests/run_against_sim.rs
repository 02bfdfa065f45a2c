//! `landing-gear run` against the simulator on ptys, as against the prototype: wall-clock pacing,
//! bus timing on. The start-up checks pass, the gear lands, and SIGTERM ends the run cleanly with
//! the legs held and torque still on.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_pty, PtyLinks, ServeConfig};
use landing_gear_protocol::ax18::reg;
use landing_gear_protocol::link::{Arrangement, Pacing};

#[test]
fn run_lands_on_the_simulator_and_stops_cleanly_on_sigterm() {
    let scenario = Scenario::builtin("flat").unwrap();
    let board = VirtualBoard::new(&scenario, Arrangement::Split, 1).unwrap();
    let cfg = ServeConfig {
        pacing: Pacing::Realtime,
        time_scale: 1.0,
        bus_timing: true,
        ..ServeConfig::default()
    };
    let sim = start_pty(board, &cfg, &PtyLinks::default()).unwrap();
    let bus = sim.ports().bus.as_ref().unwrap().open_path().to_owned();
    let tel = sim
        .ports()
        .telemetry
        .as_ref()
        .unwrap()
        .open_path()
        .to_owned();
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_landing-gear"))
        .args(["run", "--config", config, "--bus"])
        .arg(&bus)
        .arg("--telemetry")
        .arg(&tel)
        .env("LANDING_GEAR_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    // The flat scenario touches down after about 6.5 s of simulated time and locks 1 s later.
    let start = Instant::now();
    let mut locked = false;
    while start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(200));
        assert!(child.try_wait().unwrap().is_none(), "run exited early");
        let truth = sim.truth();
        if truth.foot_normal_force.iter().all(|f| *f > 1.0) && truth.rope_tension == 0.0 {
            // Give the controller its second of level contact to lock.
            std::thread::sleep(Duration::from_millis(2500));
            locked = true;
            break;
        }
    }
    assert!(locked, "the gear did not come down on all four feet");

    // SAFETY: kill(2) on our own child's pid has no memory-safety preconditions.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let out = child.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}\n{log}", out.status);
    assert!(log.contains("Locked"), "no lock event in the log\n{log}");

    // Held where they are: every goal is the position read at shutdown, so it stays within the
    // servo's compliance band (margin 1 + slope 32 ticks at factory settings) of where the joint
    // sits under load; torque still on, and the body level on its feet.
    sim.with_board(|b| {
        for servo in b.servos().iter() {
            let m = servo.memory();
            let goal = m.get_u16(&reg::GOAL_POSITION);
            let present = m.get_u16(&reg::PRESENT_POSITION);
            assert!(
                goal.abs_diff(present) <= 16,
                "servo {}: goal {goal} present {present}",
                servo.id()
            );
            assert_eq!(m.get_u8(&reg::TORQUE_ENABLE), 1, "servo {}", servo.id());
        }
    });
    let truth = sim.truth();
    assert!(truth.roll.abs().to_degrees() < 2.0 && truth.pitch.abs().to_degrees() < 2.0);
}
