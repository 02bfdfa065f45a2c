//! The emulated servo bus on the wire: golden bytes from the ROBOTIS e-manual (Protocol 1.0
//! examples) and the AX-18A control-table rules.
#![allow(clippy::unwrap_used)] // tests may unwrap

use landing_gear_hil::servo::{ServoBus, ServoParams, PROTOTYPE_ANGLE_LIMITS};
use landing_gear_protocol::ax18::{reg, units};
use landing_gear_protocol::dxl::checksum;

fn landing_pose() -> [[f64; 2]; 4] {
    // Ticks at the landing pose (docs/CONVENTIONS.md): left hip 819, left knee 205, right hip
    // 205, right knee 819.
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

/// Sends raw bytes and returns every reply's bytes (in order) with its return delay.
fn exchange(bus: &mut ServoBus, request: &[u8]) -> Vec<(Vec<u8>, u32)> {
    bus.handle_bytes(request);
    let mut replies = Vec::new();
    loop {
        let mut out = Vec::new();
        match bus.poll_transmit(&mut out) {
            Some(delay) => replies.push((out, delay)),
            None => return replies,
        }
    }
}

/// An instruction packet from its body (ID, LEN, INSTR, params), checksum appended.
fn packet(body: &[u8]) -> Vec<u8> {
    let mut p = vec![0xFF, 0xFF];
    p.extend_from_slice(body);
    p.push(checksum(body));
    p
}

fn only_reply(bus: &mut ServoBus, request: &[u8]) -> Vec<u8> {
    let r = exchange(bus, request);
    assert_eq!(
        r.len(),
        1,
        "expected one reply to {request:02X?}, got {r:02X?}"
    );
    r[0].0.clone()
}

#[test]
fn ping_golden_bytes() {
    // e-manual Protocol 1.0, PING example: FF FF 01 02 01 FB -> FF FF 01 02 00 FC.
    let mut bus = prototype_bus();
    assert_eq!(
        only_reply(&mut bus, &[0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]),
        [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC]
    );
}

#[test]
fn read_golden_bytes() {
    // e-manual Protocol 1.0, READ example: Present Temperature of ID 1 at 32 C:
    // FF FF 01 04 02 2B 01 CC -> FF FF 01 03 00 20 DB.
    let params = ServoParams {
        ambient_temperature_c: 32.0,
        ..ServoParams::default()
    };
    let mut bus = ServoBus::prototype(&params, &landing_pose());
    let reply = only_reply(&mut bus, &[0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC]);
    assert_eq!(reply, [0xFF, 0xFF, 0x01, 0x03, 0x00, 0x20, 0xDB]);
}

#[test]
fn write_golden_bytes() {
    // Facts/e-manual: FF FF 01 05 03 0C 64 AA DC writes 100, 170 at address 12 of ID 1 (voltage limits
    // 10.0 V and 17.0 V) and is answered FF FF 01 02 00 FC.
    let mut bus = prototype_bus();
    let reply = only_reply(
        &mut bus,
        &[0xFF, 0xFF, 0x01, 0x05, 0x03, 0x0C, 0x64, 0xAA, 0xDC],
    );
    assert_eq!(reply, [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC]);
    let m = bus.by_id(1).unwrap().memory();
    assert_eq!(m.get_u8(&reg::MIN_VOLTAGE_LIMIT), 100);
    assert_eq!(m.get_u8(&reg::MAX_VOLTAGE_LIMIT), 170);
}

#[test]
fn model_number_is_18() {
    let mut bus = prototype_bus();
    for id in 1..=8u8 {
        let reply = only_reply(&mut bus, &packet(&[id, 0x04, 0x02, 0x00, 0x02]));
        assert_eq!(reply, packet(&[id, 0x04, 0x00, 18, 0]));
    }
}

#[test]
fn goal_outside_the_angle_limits_gets_the_angle_limit_error_and_is_refused() {
    // e-manual Goal Position: out of CW..CCW -> Angle Limit Error bit (bit 1). ID 1 (LF hip) is limited
    // to 611..963 by the prototype's firmware.
    let mut bus = prototype_bus();
    assert_eq!(PROTOTYPE_ANGLE_LIMITS[0][0], (611, 963));
    let goal_before = bus.by_id(1).unwrap().memory().get(&reg::GOAL_POSITION);
    let reply = only_reply(&mut bus, &packet(&[0x01, 0x05, 0x03, 0x1E, 0x00, 0x02])); // goal 512
    assert_eq!(reply, [0xFF, 0xFF, 0x01, 0x02, 0x02, 0xFA]);
    assert_eq!(
        bus.by_id(1).unwrap().memory().get(&reg::GOAL_POSITION),
        goal_before
    );
    // Inside the limits: accepted.
    let reply = only_reply(&mut bus, &packet(&[0x01, 0x05, 0x03, 0x1E, 0xC3, 0x03])); // 963
    assert_eq!(reply, [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC]);
    assert_eq!(bus.by_id(1).unwrap().memory().get(&reg::GOAL_POSITION), 963);
}

#[test]
fn out_of_range_and_read_only_writes_get_the_range_error() {
    let mut bus = prototype_bus();
    // Torque Limit 1024 (> 1023): FF FF 01 02 08 F4.
    let range = [0xFF, 0xFF, 0x01, 0x02, 0x08, 0xF4];
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x01, 0x05, 0x03, 0x22, 0x00, 0x04])),
        range
    );
    assert_eq!(bus.by_id(1).unwrap().memory().get(&reg::TORQUE_LIMIT), 983);
    // Status Return Level 3.
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x01, 0x04, 0x03, 0x10, 0x03])),
        range
    );
    // Present Position is read-only.
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x01, 0x05, 0x03, 0x24, 0x00, 0x02])),
        range
    );
    // A READ past the end of the table (address 49 + 2 bytes).
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x01, 0x04, 0x02, 0x31, 0x02])),
        range
    );
}

#[test]
fn status_return_level_decides_who_gets_an_answer() {
    let ping = packet(&[0x02, 0x02, 0x01]);
    let read = packet(&[0x02, 0x04, 0x02, 0x24, 0x02]);
    let led_on = packet(&[0x02, 0x04, 0x03, 0x19, 0x01]);
    for (level, ping_ok, read_ok, write_ok) in [
        (0u8, true, false, false),
        (1, true, true, false),
        (2, true, true, true),
    ] {
        let mut bus = prototype_bus();
        let set = exchange(&mut bus, &packet(&[0x02, 0x04, 0x03, 0x10, level]));
        // The write of the level itself is answered under the old level (2).
        assert_eq!(set.len(), 1);
        assert_eq!(
            exchange(&mut bus, &ping).len() == 1,
            ping_ok,
            "level {level} PING"
        );
        assert_eq!(
            exchange(&mut bus, &read).len() == 1,
            read_ok,
            "level {level} READ"
        );
        assert_eq!(
            exchange(&mut bus, &led_on).len() == 1,
            write_ok,
            "level {level} WRITE"
        );
        // Executed even when not answered.
        assert_eq!(bus.by_id(2).unwrap().memory().get_u8(&reg::LED), 1);
    }
}

#[test]
fn broadcast_is_executed_and_never_answered() {
    let mut bus = prototype_bus();
    assert!(
        exchange(&mut bus, &packet(&[0xFE, 0x02, 0x01])).is_empty(),
        "broadcast PING"
    );
    assert!(
        exchange(&mut bus, &packet(&[0xFE, 0x04, 0x03, 0x19, 0x01])).is_empty(),
        "broadcast WRITE"
    );
    assert!(bus.iter().all(|s| s.memory().get_u8(&reg::LED) == 1));
    assert!(
        exchange(&mut bus, &packet(&[0xFE, 0x02, 0x05])).is_empty(),
        "broadcast ACTION"
    );
}

#[test]
fn sync_write_golden_bytes() {
    // e-manual Protocol 1.0, SYNC_WRITE example: goal and speed of IDs 0..=3 (no ID 0 on this bus).
    let mut bus = ServoBus::factory(&ServoParams::default(), &landing_pose());
    let request = [
        0xFF, 0xFF, 0xFE, 0x18, 0x83, 0x1E, 0x04, 0x00, 0x10, 0x00, 0x50, 0x01, 0x01, 0x20, 0x02,
        0x60, 0x03, 0x02, 0x30, 0x00, 0x70, 0x01, 0x03, 0x20, 0x02, 0x80, 0x03, 0x12,
    ];
    assert!(exchange(&mut bus, &request).is_empty());
    let goal_speed = |id: u8| {
        let m = bus.by_id(id).unwrap().memory();
        (m.get(&reg::GOAL_POSITION), m.get(&reg::MOVING_SPEED))
    };
    assert_eq!(goal_speed(1), (0x220, 0x360));
    assert_eq!(goal_speed(2), (0x030, 0x170));
    assert_eq!(goal_speed(3), (0x220, 0x380));
    assert_eq!(bus.stats().packets, 1);
}

#[test]
fn reg_write_waits_for_action() {
    let mut bus = prototype_bus();
    let before = bus.by_id(1).unwrap().memory().get(&reg::GOAL_POSITION);
    // REG_WRITE goal 700 to ID 1: answered, not executed, Registered (44) = 1.
    let ok = [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC];
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x01, 0x05, 0x04, 0x1E, 0xBC, 0x02])),
        ok
    );
    assert_eq!(
        bus.by_id(1).unwrap().memory().get(&reg::GOAL_POSITION),
        before
    );
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x01, 0x04, 0x02, 0x2C, 0x01])),
        packet(&[0x01, 0x03, 0x00, 0x01])
    );
    // Broadcast ACTION: executed, silent, Registered back to 0.
    assert!(exchange(&mut bus, &packet(&[0xFE, 0x02, 0x05])).is_empty());
    assert_eq!(bus.by_id(1).unwrap().memory().get(&reg::GOAL_POSITION), 700);
    assert_eq!(bus.by_id(1).unwrap().memory().get_u8(&reg::REGISTERED), 0);
    // ACTION with nothing registered: instruction error, FF FF 01 02 40 BC.
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x01, 0x02, 0x05])),
        [0xFF, 0xFF, 0x01, 0x02, 0x40, 0xBC]
    );
}

#[test]
fn reset_restores_factory_values_with_id_1() {
    let mut bus = prototype_bus();
    // ID 3 (RF hip): shorten its return delay, then RESET it.
    assert_eq!(
        exchange(&mut bus, &packet(&[0x03, 0x04, 0x03, 0x05, 0x00])).len(),
        1
    );
    let reply = only_reply(&mut bus, &packet(&[0x03, 0x02, 0x06]));
    assert_eq!(
        reply,
        [0xFF, 0xFF, 0x03, 0x02, 0x00, 0xFA],
        "answered under the old ID"
    );
    let s = bus.servo(1, 0);
    let m = s.memory();
    assert_eq!(m.get_u8(&reg::ID), 1);
    assert_eq!(m.get_u8(&reg::RETURN_DELAY_TIME), 250);
    assert_eq!(m.get(&reg::CW_ANGLE_LIMIT), 0);
    assert_eq!(m.get(&reg::CCW_ANGLE_LIMIT), 1023);
    assert_eq!(m.get(&reg::MAX_TORQUE), 983);
    assert_eq!(m.get_u8(&reg::ALARM_SHUTDOWN), 36);
    assert!(bus.by_id(3).is_none());
    // Two servos now answer to ID 1: both replies reach the master.
    assert_eq!(exchange(&mut bus, &packet(&[0x01, 0x02, 0x01])).len(), 2);
}

#[test]
fn lock_makes_the_eeprom_read_only_until_power_cycle() {
    let mut bus = prototype_bus();
    let ok = [0xFF, 0xFF, 0x04, 0x02, 0x00, 0xF9];
    let range = [0xFF, 0xFF, 0x04, 0x02, 0x08, 0xF1];
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x04, 0x04, 0x03, 0x2F, 0x01])),
        ok
    );
    // EEPROM (Return Delay Time) refused; RAM (LED) still writable; Lock cannot be cleared.
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x04, 0x04, 0x03, 0x05, 0x00])),
        range
    );
    assert_eq!(
        bus.by_id(4)
            .unwrap()
            .memory()
            .get_u8(&reg::RETURN_DELAY_TIME),
        250
    );
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x04, 0x04, 0x03, 0x19, 0x01])),
        ok
    );
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x04, 0x04, 0x03, 0x2F, 0x00])),
        range
    );
    let angle = units::ticks_to_rad(819);
    bus.by_id_mut(4).unwrap().power_cycle(angle);
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x04, 0x04, 0x03, 0x05, 0x00])),
        ok
    );
}

#[test]
fn unknown_instruction_gets_the_instruction_error() {
    let mut bus = prototype_bus();
    // Instruction 0x09 does not exist in Protocol 1.0.
    assert_eq!(
        only_reply(&mut bus, &packet(&[0x05, 0x02, 0x09])),
        packet(&[0x05, 0x02, 0x40])
    );
    // BULK_READ (MX only): AX servos ignore it.
    assert!(exchange(
        &mut bus,
        &packet(&[0xFE, 0x06, 0x92, 0x00, 0x02, 0x01, 0x24])
    )
    .is_empty());
}

#[test]
fn bad_checksum_is_not_answered() {
    // Documented choice: the packet is dropped (its ID cannot be trusted), the servo stays silent.
    let mut bus = prototype_bus();
    assert!(exchange(&mut bus, &[0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFA]).is_empty());
    assert_eq!(bus.decoder_stats().checksum_failures, 1);
    // The next good packet is answered.
    assert_eq!(
        exchange(&mut bus, &[0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]).len(),
        1
    );
}

#[test]
fn replies_carry_the_return_delay_time() {
    let mut bus = prototype_bus();
    let r = exchange(&mut bus, &packet(&[0x06, 0x02, 0x01]));
    assert_eq!(r[0].1, 500, "factory 250 x 2 us");
    exchange(&mut bus, &packet(&[0x06, 0x04, 0x03, 0x05, 0x00]));
    let r = exchange(&mut bus, &packet(&[0x06, 0x02, 0x01]));
    assert_eq!(r[0].1, 0);
}

#[test]
fn bytes_in_any_chunking_give_the_same_replies() {
    let stream: Vec<u8> = [
        packet(&[0x01, 0x02, 0x01]),
        packet(&[0x07, 0x04, 0x02, 0x24, 0x02]),
    ]
    .concat();
    let mut reference = prototype_bus();
    let expected = exchange(&mut reference, &stream);
    assert_eq!(expected.len(), 2);
    for split in 1..stream.len() {
        let mut bus = prototype_bus();
        bus.handle_bytes(&stream[..split]);
        let got = exchange(&mut bus, &stream[split..]);
        assert_eq!(got, expected, "split at {split}");
    }
}

#[test]
fn silent_servo_stops_answering() {
    let mut bus = prototype_bus();
    bus.by_id_mut(8).unwrap().set_silent(true);
    assert!(exchange(&mut bus, &packet(&[0x08, 0x02, 0x01])).is_empty());
    bus.by_id_mut(8).unwrap().set_silent(false);
    assert_eq!(exchange(&mut bus, &packet(&[0x08, 0x02, 0x01])).len(), 1);
}
