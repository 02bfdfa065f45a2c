//! The bus master against the simulator's eight emulated AX-18As (hil `ServoBus`), joined by an
//! in-memory duplex. Replies are sent after each servo's Return Delay Time in paused virtual
//! time, as on a real bus.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::sync::Arc;
use std::time::Duration;

use landing_gear::bus::{Ack, BusError, DxlMaster, MasterConfig};
use landing_gear::config::{servo_index, DaemonConfig};
use landing_gear::health::LinkHealth;
use landing_gear::safety::JointLimits;
use landing_gear_hil::servo::{ServoBus, ServoParams};
use landing_gear_protocol::ax18::reg;
use landing_gear_protocol::dxl::timing::StatusReturnLevel;
use landing_gear_protocol::dxl::ErrorBits;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

/// Landing pose: left hip +pi/2, left knee -pi/2, right legs mirrored.
const LANDING_POSE: [[f64; 2]; 4] = {
    let h = std::f64::consts::FRAC_PI_2;
    [[h, -h], [-h, h], [h, -h], [-h, h]]
};

fn spawn_bus(mut end: DuplexStream) {
    tokio::spawn(async move {
        let mut bus = ServoBus::prototype(&ServoParams::default(), &LANDING_POSE);
        let mut buf = [0u8; 512];
        loop {
            let n = match end.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            bus.handle_bytes(&buf[..n]);
            while let Some(reply) = bus.poll_reply() {
                tokio::time::sleep(Duration::from_micros(u64::from(reply.delay_us))).await;
                if end.write_all(reply.bytes()).await.is_err() {
                    return;
                }
            }
        }
    });
}

fn master() -> (DxlMaster<DuplexStream>, Arc<LinkHealth>) {
    let (host, dev) = tokio::io::duplex(4096);
    spawn_bus(dev);
    let cfg = DaemonConfig::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml")).unwrap();
    let health = Arc::new(LinkHealth::new());
    (
        DxlMaster::new(host, MasterConfig::from_daemon(&cfg), health.clone()),
        health,
    )
}

#[tokio::test(start_paused = true)]
async fn start_up_checks_pass_against_the_emulated_servos() {
    let (mut m, health) = master();
    let cfg = DaemonConfig::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml")).unwrap();
    for (i, &id) in cfg.servos.ids.iter().enumerate() {
        m.ping(id).await.unwrap();
        let info = m.identify(id).await.unwrap();
        assert_eq!(info.value.model_number, 18);
        assert!(info.alarms.is_empty());
        let cw = m
            .read_u16(id, reg::CW_ANGLE_LIMIT.address)
            .await
            .unwrap()
            .value;
        let ccw = m
            .read_u16(id, reg::CCW_ANGLE_LIMIT.address)
            .await
            .unwrap()
            .value;
        assert_eq!(
            (cw, ccw),
            (cfg.servos.cw_limit[i], cfg.servos.ccw_limit[i]),
            "servo {id}"
        );
        let rdt = m
            .read_u8(id, reg::RETURN_DELAY_TIME.address)
            .await
            .unwrap()
            .value;
        assert_eq!(u32::from(rdt) * 2, cfg.bus.return_delay_us);
        let srl = m
            .read_u8(id, reg::STATUS_RETURN_LEVEL.address)
            .await
            .unwrap()
            .value;
        assert_eq!(srl, cfg.bus.status_return_level);
    }
    let h = health.snapshot().bus;
    assert_eq!(
        (h.timeouts, h.retries, h.wrong_id, h.checksum_failures),
        (0, 0, 0, 0)
    );
}

#[tokio::test(start_paused = true)]
async fn goals_written_in_one_sync_write_land_in_every_servo() {
    let (mut m, _) = master();
    // Landing-pose ticks (docs/CONVENTIONS.md): left hip 819, left knee 205, right hip 205, right
    // knee 819; one left knee asks for 40 (below its CW limit 51) and is clamped.
    let mut goals = [819, 205, 205, 819, 819, 205, 205, 819];
    goals[servo_index(2, 1)] = 40;
    let clamped = JointLimits::default().clamp(&goals);
    m.write_goals(&clamped).await.unwrap();
    for i in 0..8 {
        let id = i as u8 + 1;
        let g = m
            .read_u16(id, reg::GOAL_POSITION.address)
            .await
            .unwrap()
            .value;
        assert_eq!(g, clamped.ticks()[i], "servo {id}");
    }
    assert_eq!(clamped.ticks()[servo_index(2, 1)], 51);
}

#[tokio::test(start_paused = true)]
async fn present_positions_of_all_eight_at_the_landing_pose() {
    let (mut m, _) = master();
    let mut cursor = 0;
    // 8 x 660 us on a real bus; here each reply's 500 us return delay is a tokio sleep, which
    // the 1 ms timer resolution turns into 1 ms, so give the budget that margin.
    let out = m
        .read_present_positions(Duration::from_millis(10), &mut cursor)
        .await
        .unwrap();
    assert!(out.all_read(), "{out:?}");
    let want = [819, 205, 205, 819, 819, 205, 205, 819];
    for (i, w) in want.iter().enumerate() {
        let t = out.ticks(i).unwrap();
        assert!(t.abs_diff(*w) <= 1, "servo index {i}: {t} vs {w}");
    }
}

#[tokio::test(start_paused = true)]
async fn absent_id_times_out_and_out_of_range_goal_is_rejected() {
    let (mut m, health) = master();
    let err = m.ping(9).await.unwrap_err();
    assert!(matches!(err, BusError::Timeout { id: 9, .. }), "{err:?}");
    assert_eq!(health.snapshot().bus.timeouts, 3, "one per attempt");
    // A goal outside the EEPROM CW..CCW limits: the AX sets the angle-limit bit.
    let err = m
        .write_u16(1, reg::GOAL_POSITION.address, 100)
        .await
        .unwrap_err();
    match err {
        BusError::Rejected { id: 1, bits } => assert!(bits.contains(ErrorBits::ANGLE_LIMIT)),
        other => panic!("{other:?}"),
    }
}

#[tokio::test(start_paused = true)]
async fn registered_write_runs_on_action() {
    let (mut m, _) = master();
    // ACTION with nothing registered: the instruction bit.
    let err = m.action(2).await.unwrap_err();
    assert!(
        matches!(err, BusError::Rejected { id: 2, bits } if bits.contains(ErrorBits::INSTRUCTION)),
        "{err:?}"
    );
    assert!(matches!(
        m.reg_write(2, reg::GOAL_POSITION.address, &300u16.to_le_bytes())
            .await
            .unwrap(),
        Ack::Replied { .. }
    ));
    assert_eq!(
        m.read_u8(2, reg::REGISTERED.address).await.unwrap().value,
        1
    );
    assert_eq!(m.action(0xFE).await.unwrap(), Ack::NoReply);
    assert_eq!(
        m.read_u16(2, reg::GOAL_POSITION.address)
            .await
            .unwrap()
            .value,
        300
    );
}

#[tokio::test(start_paused = true)]
async fn lowering_the_status_return_level_silences_writes() {
    let (mut m, health) = master();
    m.write_u8(0xFE, reg::STATUS_RETURN_LEVEL.address, 1)
        .await
        .unwrap();
    let mut cfg = m.config().clone();
    cfg.status_return_level = StatusReturnLevel::PingAndRead;
    m.set_config(cfg);
    assert_eq!(
        m.write_u8(3, reg::LED.address, 1).await.unwrap(),
        Ack::NoReply
    );
    assert_eq!(m.read_u8(3, reg::LED.address).await.unwrap().value, 1);
    assert_eq!(
        health.snapshot().bus.dropped_bytes,
        0,
        "no unexpected reply arrived"
    );
}
