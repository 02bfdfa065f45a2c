//! Faults injected by the serving loop: the echoing adapter, byte drop and corruption on the
//! wire, added latency, and board-level faults delivered to the board at their simulated times.
#![allow(clippy::unwrap_used)] // tests may unwrap

mod serve_support;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use landing_gear_hil::faults::{BoardFaultAction, FaultConfig};
use landing_gear_hil::serve::{start_memory, MemoryLink, ServeConfig, SimHandle};
use landing_gear_protocol::link::{Arrangement, Pacing};
use serve_support::{ScriptBoard, HEARTBEAT, PERIOD_US};

const WAIT: Duration = Duration::from_secs(5);

fn config(spec: &str) -> ServeConfig {
    ServeConfig {
        pacing: Pacing::Lockstep,
        faults: FaultConfig::from_spec(spec).unwrap(),
        fault_seed: 1,
        ..ServeConfig::default()
    }
}

fn read_exact(link: &mut MemoryLink, n: usize) -> Vec<u8> {
    link.set_read_timeout(Some(WAIT));
    let mut buf = vec![0; n];
    link.read_exact(&mut buf).unwrap();
    buf
}

fn until(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + WAIT;
    while !cond() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn echoing_adapter_returns_the_hosts_bytes_before_the_reply() {
    let (_sim, mut host) =
        start_memory(ScriptBoard::new(Arrangement::Split), &config("echo")).unwrap();
    let bus = host.bus.as_mut().unwrap();
    let request = [0xFF, 0xFF, 0x01, 0x02];
    bus.write_all(&request).unwrap();
    let got = read_exact(bus, 8);
    assert_eq!(got[..4], request, "echo first");
    assert_eq!(got[4..], [0x00, 0x00, 0xFE, 0xFD], "then the reply");
    // Echo is a bus-adapter property: telemetry is not echoed.
    let tel = host.telemetry.as_mut().unwrap();
    tel.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(read_exact(tel, 9)[0], b'F');
}

#[test]
fn drop_everything_means_the_board_hears_nothing() {
    let (sim, mut host) =
        start_memory(ScriptBoard::new(Arrangement::Split), &config("drop=1")).unwrap();
    host.bus.as_mut().unwrap().write_all(&[1; 400]).unwrap();
    host.telemetry
        .as_mut()
        .unwrap()
        .write_all(&[HEARTBEAT; 100])
        .unwrap();
    until("the loop to read the bytes", || {
        let c = sim.counters();
        c.bus.received == 400 && c.host.received == 100
    });
    sim.with_board(|b| assert!(b.bus_rx.is_empty() && b.host_rx.is_empty()));
    let c = sim.counters();
    assert_eq!((c.bus.dropped, c.host.dropped), (400, 100));
    assert_eq!(host.bus.as_ref().unwrap().available(), 0);
}

#[test]
fn corrupt_everything_alters_every_byte_the_board_receives() {
    let (sim, mut host) =
        start_memory(ScriptBoard::new(Arrangement::Split), &config("corrupt=1")).unwrap();
    let sent: Vec<u8> = (0..=255).collect();
    host.bus.as_mut().unwrap().write_all(&sent).unwrap();
    until("the board to receive", || {
        sim.with_board(|b| b.bus_rx.len() == 256)
    });
    sim.with_board(|b| assert!(b.bus_rx.iter().zip(&sent).all(|(r, s)| r != s)));
    // And the host gets every reply byte, none lost to corruption.
    read_exact(host.bus.as_mut().unwrap(), 256);
    assert_eq!(sim.counters().bus.corrupted, 512);
}

#[test]
fn seeded_wire_faults_are_reproducible() {
    let run = || {
        let (sim, mut host) = start_memory(
            ScriptBoard::new(Arrangement::Split),
            &config("drop=0.2,corrupt=0.2"),
        )
        .unwrap();
        let bus = host.bus.as_mut().unwrap();
        for chunk in (0..=255u8).collect::<Vec<_>>().chunks(16) {
            bus.write_all(chunk).unwrap();
        }
        until("the loop to read the bytes", || {
            sim.counters().bus.received == 256
        });
        sim.with_board(|b| b.bus_rx.clone())
    };
    let a = run();
    assert_eq!(a, run());
    assert!(
        a.len() < 256 && a.len() > 150,
        "about 20 % dropped: kept {}",
        a.len()
    );
}

#[test]
fn latency_delays_what_the_board_sends() {
    let (_sim, mut host) = start_memory(
        ScriptBoard::new(Arrangement::Single),
        &config("latency_us=40000"),
    )
    .unwrap();
    let link = host.single.as_mut().unwrap();
    let t0 = Instant::now();
    link.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(read_exact(link, 9)[0], b'F');
    assert!(
        t0.elapsed() >= Duration::from_millis(40),
        "{:?}",
        t0.elapsed()
    );
}

fn heartbeats(sim: &SimHandle<ScriptBoard>, link: &mut MemoryLink, n: u64) {
    for _ in 0..n {
        let next = sim.now_us() + PERIOD_US;
        link.write_all(&[HEARTBEAT]).unwrap();
        until("the heartbeat", || sim.now_us() >= next);
    }
}

#[test]
fn board_faults_reach_the_board_at_their_simulated_times() {
    let spec = "silent=3@10ms,overload=5+7@15ms,telemetry_loss=0.5,board_flap=20ms/10ms";
    let (sim, mut host) =
        start_memory(ScriptBoard::new(Arrangement::Single), &config(spec)).unwrap();
    let link = host.single.as_mut().unwrap();
    heartbeats(&sim, link, 13); // 0 .. 65 ms
    use BoardFaultAction::*;
    let log = sim.with_board(|b| b.faults.clone());
    assert_eq!(
        log,
        vec![
            (0, SetTelemetryLoss(0.5)),
            (
                0,
                SetOverload {
                    id: 5,
                    overload: true
                }
            ),
            (
                10_000,
                SetSilent {
                    id: 3,
                    silent: true
                }
            ),
            (
                15_000,
                SetOverload {
                    id: 7,
                    overload: true
                }
            ),
            (20_000, SetBoardPresent(false)),
            (30_000, SetBoardPresent(true)),
            (50_000, SetBoardPresent(false)),
            (60_000, SetBoardPresent(true)),
        ]
    );
}

#[test]
fn an_absent_board_sends_nothing_until_it_returns() {
    let (sim, mut host) = start_memory(
        ScriptBoard::new(Arrangement::Single),
        &config("board_flap=20ms/10ms"),
    )
    .unwrap();
    let link = host.single.as_mut().unwrap();
    heartbeats(&sim, link, 4); // to 20 ms: gone from here
    link.clear_input();
    heartbeats(&sim, link, 1); // 25 ms: away
    assert_eq!(link.available(), 0);
    heartbeats(&sim, link, 1); // 30 ms: back; the heartbeat that brought it back was not heard
    link.clear_input();
    link.write_all(&[HEARTBEAT]).unwrap();
    let frame = read_exact(link, 9);
    assert_eq!(u64::from_le_bytes(frame[1..9].try_into().unwrap()), 35_000);
}
