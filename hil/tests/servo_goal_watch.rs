//! The simulator-side goal watch: every Goal Position value a servo is sent, by WRITE,
//! REG_WRITE + ACTION or SYNC_WRITE, counted with its range, from raw Dynamixel packets.
#![allow(clippy::unwrap_used)] // tests may unwrap

use std::io::Write;
use std::time::{Duration, Instant};

use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_memory, ServeConfig};
use landing_gear_hil::servo::{GoalWatch, ServoBus, ServoParams, SERVO_COUNT};
use landing_gear_protocol::ax18::{reg, units};
use landing_gear_protocol::dxl::checksum;
use landing_gear_protocol::link::{Arrangement, Pacing};

fn landing_pose() -> [[f64; 2]; 4] {
    let t = |ticks: u16| units::ticks_to_rad(ticks);
    [
        [t(819), t(205)],
        [t(205), t(819)],
        [t(819), t(205)],
        [t(205), t(819)],
    ]
}

fn prototype_bus() -> ServoBus {
    ServoBus::prototype(&ServoParams::default(), &landing_pose())
}

/// An instruction packet from its body (ID, LEN, INSTR, params), checksum appended.
fn packet(body: &[u8]) -> Vec<u8> {
    let mut p = vec![0xFF, 0xFF];
    p.extend_from_slice(body);
    p.push(checksum(body));
    p
}

/// SYNC_WRITE of Goal Position, golden form `FF FF FE LEN 83 1E 02 (id lo hi)* CHK`.
fn sync_write_goals(goals: &[(u8, u16)]) -> Vec<u8> {
    let len = 3 * goals.len() as u8 + 4;
    let mut body = vec![0xFE, len, 0x83, 0x1E, 0x02];
    for &(id, goal) in goals {
        let [lo, hi] = goal.to_le_bytes();
        body.extend_from_slice(&[id, lo, hi]);
    }
    packet(&body)
}

fn drain(bus: &mut ServoBus) -> usize {
    let mut n = 0;
    let mut out = Vec::new();
    while bus.poll_transmit(&mut out).is_some() {
        n += 1;
    }
    n
}

fn watch(writes: u64, refused: u64, min: u16, max: u16, last: u16) -> GoalWatch {
    GoalWatch {
        writes,
        refused,
        min,
        max,
        last,
    }
}

#[test]
fn a_fresh_servo_has_seen_no_goal() {
    let bus = prototype_bus();
    for w in bus.goal_watch() {
        assert_eq!(w, GoalWatch::default());
        assert_eq!((w.writes, w.range()), (0, None));
    }
}

#[test]
fn sync_write_golden_form_records_every_servo_it_addresses() {
    let mut bus = prototype_bus();
    let first = [
        (1, 700),
        (2, 300),
        (3, 200),
        (4, 800),
        (5, 900),
        (6, 100),
        (7, 400),
        (8, 600),
    ];
    let request = sync_write_goals(&first);
    // Golden bytes of the first servo's block and the header.
    assert_eq!(
        request[..10],
        [0xFF, 0xFF, 0xFE, 0x1C, 0x83, 0x1E, 0x02, 0x01, 0xBC, 0x02]
    );
    bus.handle_bytes(&request);
    assert_eq!(drain(&mut bus), 0, "SYNC_WRITE is never answered");
    // A second one for IDs 1 and 6 only.
    bus.handle_bytes(&sync_write_goals(&[(1, 650), (6, 450)]));
    let w = bus.goal_watch();
    assert_eq!(w[0], watch(2, 0, 650, 700, 650));
    assert_eq!(w[5], watch(2, 0, 100, 450, 450));
    for (i, &(id, goal)) in first.iter().enumerate() {
        assert_eq!(usize::from(id), i + 1, "index = ID - 1");
        if i != 0 && i != 5 {
            assert_eq!(w[i], watch(1, 0, goal, goal, goal), "ID {id}");
        }
    }
    assert_eq!(bus.by_id(6).unwrap().memory().get(&reg::GOAL_POSITION), 450);
}

#[test]
fn write_reg_write_action_and_refusals_are_recorded() {
    let mut bus = prototype_bus();
    // WRITE goal 900 (0x384) to ID 1: FF FF 01 05 03 1E 84 03 CHK.
    bus.handle_bytes(&packet(&[0x01, 0x05, 0x03, 0x1E, 0x84, 0x03]));
    assert_eq!(drain(&mut bus), 1);
    assert_eq!(bus.goal_watch()[0], watch(1, 0, 900, 900, 900));

    // REG_WRITE goal 700: not a goal write until the ACTION executes it.
    bus.handle_bytes(&packet(&[0x01, 0x05, 0x04, 0x1E, 0xBC, 0x02]));
    assert_eq!(bus.goal_watch()[0].writes, 1);
    bus.handle_bytes(&packet(&[0xFE, 0x02, 0x05]));
    assert_eq!(bus.goal_watch()[0], watch(2, 0, 700, 900, 700));

    // A goal outside ID 1's limits (611..963): refused, the register keeps 700, but the watch
    // saw the master send 512.
    bus.handle_bytes(&packet(&[0x01, 0x05, 0x03, 0x1E, 0x00, 0x02]));
    assert_eq!(bus.by_id(1).unwrap().memory().get(&reg::GOAL_POSITION), 700);
    assert_eq!(bus.goal_watch()[0], watch(3, 1, 512, 900, 512));
    // A REG_WRITE refused outright counts as well (once).
    bus.handle_bytes(&packet(&[0x01, 0x05, 0x04, 0x1E, 0xFF, 0x03]));
    assert_eq!(bus.goal_watch()[0], watch(4, 2, 512, 1023, 1023));

    // A WRITE of Goal Position and Moving Speed together (address 30, 4 bytes) to ID 2.
    bus.handle_bytes(&packet(&[0x02, 0x07, 0x03, 0x1E, 0xF4, 0x01, 0x00, 0x02]));
    assert_eq!(bus.goal_watch()[1], watch(1, 0, 500, 500, 500));
    // Only the high byte (address 31): combined with the low byte already there (0xF4).
    bus.handle_bytes(&packet(&[0x02, 0x04, 0x03, 0x1F, 0x00]));
    assert_eq!(bus.goal_watch()[1], watch(2, 0, 0xF4, 500, 0xF4));
    assert_eq!(
        bus.by_id(2).unwrap().memory().get(&reg::GOAL_POSITION),
        0xF4
    );
    // Writes next to Goal Position (Moving Speed alone, LED) do not count.
    bus.handle_bytes(&packet(&[0x02, 0x05, 0x03, 0x20, 0x00, 0x01]));
    bus.handle_bytes(&packet(&[0x02, 0x04, 0x03, 0x19, 0x01]));
    assert_eq!(bus.goal_watch()[1].writes, 2);

    // A broadcast WRITE reaches every servo; a silent servo hears nothing.
    bus.by_id_mut(8).unwrap().set_silent(true);
    bus.handle_bytes(&packet(&[0xFE, 0x05, 0x03, 0x1E, 0x00, 0x02]));
    let w = bus.goal_watch();
    assert_eq!(w[7].writes, 0, "silent");
    assert!(w[2..7].iter().all(|w| w.writes == 1 && w.last == 512));
    drain(&mut bus);

    bus.clear_goal_watch();
    assert!(bus.goal_watch().iter().all(|w| *w == GoalWatch::default()));
}

#[test]
fn a_bad_checksum_packet_is_no_goal_write() {
    let mut bus = prototype_bus();
    let mut bad = sync_write_goals(&[(1, 700), (2, 300)]);
    *bad.last_mut().unwrap() ^= 0x01;
    bus.handle_bytes(&bad);
    assert!(bus.goal_watch().iter().all(|w| w.writes == 0));
}

#[test]
fn goal_watch_is_readable_through_the_sim_handle() {
    let scenario = Scenario::builtin("flat").unwrap();
    let board = VirtualBoard::new(&scenario, Arrangement::Split, 1).unwrap();
    let config = ServeConfig {
        pacing: Pacing::Lockstep,
        ..ServeConfig::default()
    };
    let (sim, mut host) = start_memory(board, &config).unwrap();
    let bus = host.bus.as_mut().unwrap();
    bus.write_all(&sync_write_goals(&[(3, 250), (4, 700)]))
        .unwrap();
    bus.write_all(&sync_write_goals(&[(3, 150)])).unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let w: [GoalWatch; SERVO_COUNT] = loop {
        let w = sim.with_board(|b| b.goal_watch());
        if w[2].writes == 2 || Instant::now() > deadline {
            break w;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    assert_eq!(w[2], watch(2, 0, 150, 250, 150));
    assert_eq!(w[3], watch(1, 0, 700, 700, 700));
    assert_eq!(w.iter().map(|w| w.writes).sum::<u64>(), 3);
}
