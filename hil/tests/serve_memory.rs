//! The serving loop over the in-memory duplex: clocks (lockstep, real time, time scale), bus
//! timing, shutdown and scenario end, wiring, and the tokio transport seam.
#![allow(clippy::unwrap_used)] // tests may unwrap

mod serve_support;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use landing_gear_hil::serve::{start_memory, MemoryLink, ServeConfig, SimExit};
use landing_gear_protocol::link::{Arrangement, Pacing};
use serve_support::{ScriptBoard, HEARTBEAT, PERIOD_US, REQUEST_LEN, RETURN_DELAY_US};

const WAIT: Duration = Duration::from_secs(5);

fn lockstep() -> ServeConfig {
    ServeConfig {
        pacing: Pacing::Lockstep,
        ..ServeConfig::default()
    }
}

fn read_exact(link: &mut MemoryLink, n: usize) -> Vec<u8> {
    link.set_read_timeout(Some(WAIT));
    let mut buf = vec![0; n];
    link.read_exact(&mut buf).unwrap();
    buf
}

fn frame_time(frame: &[u8]) -> u64 {
    assert_eq!(frame[0], b'F');
    u64::from_le_bytes(frame[1..9].try_into().unwrap())
}

#[test]
fn lockstep_time_moves_only_on_heartbeats() {
    let (sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Single), &lockstep()).unwrap();
    let link = host.single.as_mut().unwrap();
    // Idle: whatever the wall clock does, simulated time stays put.
    link.write_all(b"?").unwrap();
    assert_eq!(read_exact(link, 1), b"?");
    assert_eq!(sim.now_us(), 0);
    for k in 1..=50u64 {
        link.write_all(&[HEARTBEAT]).unwrap();
        assert_eq!(frame_time(&read_exact(link, 9)), k * PERIOD_US);
    }
    assert_eq!(sim.now_us(), 50 * PERIOD_US);
    assert!(sim.with_board(|b| b.lockstep));
}

#[test]
fn lockstep_run_ends_at_the_scenario_end() {
    let config = ServeConfig {
        end_us: Some(10 * PERIOD_US),
        ..lockstep()
    };
    let (mut sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Single), &config).unwrap();
    let link = host.single.as_mut().unwrap();
    for _ in 0..10 {
        link.write_all(&[HEARTBEAT]).unwrap();
        read_exact(link, 9);
    }
    assert_eq!(sim.wait_timeout(WAIT).unwrap(), SimExit::ScenarioEnded);
    assert_eq!(sim.now_us(), 10 * PERIOD_US, "board readable after the end");
    // The simulator's ends are gone: the host reads end of file.
    let mut rest = Vec::new();
    link.read_to_end(&mut rest).unwrap();
    assert!(rest.is_empty());
}

#[test]
fn stop_ends_an_idle_lockstep_run_promptly() {
    let (sim, _host) = start_memory(ScriptBoard::new(Arrangement::Split), &lockstep()).unwrap();
    assert!(!sim.is_finished());
    assert_eq!(sim.shutdown().unwrap(), SimExit::Stopped);
}

#[test]
fn split_wiring_keeps_bus_and_telemetry_apart() {
    let (sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Split), &lockstep()).unwrap();
    assert!(host.single.is_none());
    let mut bus = host.bus.take().unwrap();
    let mut tel = host.telemetry.take().unwrap();
    bus.write_all(&[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    assert_eq!(read_exact(&mut bus, 8), [!1u8, !2, !3, !4, !5, !6, !7, !8]);
    tel.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(frame_time(&read_exact(&mut tel, 9)), PERIOD_US);
    assert_eq!(tel.available(), 0);
    assert_eq!(bus.available(), 0);
    sim.with_board(|b| {
        assert_eq!(b.bus_rx, [1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(b.host_rx, [HEARTBEAT]);
    });
    // The counters are published right after the bytes go out: allow the loop that moment.
    let deadline = Instant::now() + WAIT;
    loop {
        let c = sim.counters();
        let got = (c.bus.received, c.bus.sent, c.host.received, c.host.sent);
        if got == (8, 8, 1, 9) {
            break;
        }
        assert!(Instant::now() < deadline, "counters {got:?}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn host_end_going_away_does_not_stop_the_simulator() {
    let (sim, host) = start_memory(ScriptBoard::new(Arrangement::Split), &lockstep()).unwrap();
    drop(host);
    std::thread::sleep(Duration::from_millis(20));
    assert!(!sim.is_finished());
    assert_eq!(sim.shutdown().unwrap(), SimExit::Stopped);
}

#[test]
fn realtime_clock_advances_by_itself_and_ignores_heartbeats() {
    let config = ServeConfig::default();
    let (sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Single), &config).unwrap();
    assert!(!sim.with_board(|b| b.lockstep));
    let deadline = Instant::now() + WAIT;
    while sim.now_us() < 20_000 {
        assert!(Instant::now() < deadline, "realtime clock does not advance");
        std::thread::sleep(Duration::from_millis(2));
    }
    // In real time the script treats a heartbeat as an ordinary byte.
    let link = host.single.as_mut().unwrap();
    link.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(read_exact(link, 1), [HEARTBEAT]);
}

#[test]
fn time_scale_runs_simulated_time_faster_than_the_wall() {
    // 10 s of simulated time at 100x (the largest scale): far less than 10 s of wall time
    // (one-sided bound).
    let config = ServeConfig {
        pacing: Pacing::Realtime,
        time_scale: landing_gear_hil::serve::MAX_TIME_SCALE,
        end_us: Some(10_000_000),
        ..ServeConfig::default()
    };
    let t0 = Instant::now();
    let (mut sim, _host) = start_memory(ScriptBoard::new(Arrangement::Single), &config).unwrap();
    assert_eq!(sim.wait_timeout(WAIT).unwrap(), SimExit::ScenarioEnded);
    assert!(
        t0.elapsed() < Duration::from_millis(1500),
        "{:?}",
        t0.elapsed()
    );
    assert!(sim.now_us() >= 10_000_000);
}

#[test]
fn invalid_time_scale_is_rejected() {
    // 1e8: beyond what the plant can follow (it used to be accepted and spin).
    for scale in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e8, 0.001] {
        let config = ServeConfig {
            pacing: Pacing::Realtime,
            time_scale: scale,
            ..ServeConfig::default()
        };
        assert!(start_memory(ScriptBoard::new(Arrangement::Single), &config).is_err());
    }
}

/// Time from writing a 4-byte request to the complete reply.
fn round_trip(config: &ServeConfig) -> Duration {
    let (_sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Split), config).unwrap();
    let bus = host.bus.as_mut().unwrap();
    let t0 = Instant::now();
    bus.write_all(&[0xFF, 0xFF, 0x01, 0x02]).unwrap();
    read_exact(bus, REQUEST_LEN);
    t0.elapsed()
}

#[test]
fn bus_timing_delays_replies_by_transfer_time_and_return_delay() {
    // At 1200 baud a 4-byte request and its 4-byte reply each take 4 * 10 / 1200 s = 33.3 ms;
    // the servo adds its return delay: the reply cannot be complete before 67.2 ms.
    let baud = 1200;
    let min = Duration::from_micros(2 * 4 * 10 * 1_000_000 / baud + u64::from(RETURN_DELAY_US));
    let timed = round_trip(&ServeConfig {
        bus_timing: true,
        bus_baud: baud as u32,
        ..ServeConfig::default()
    });
    assert!(
        timed >= min,
        "reply after {timed:?}, bus needs at least {min:?}"
    );
    // The same request without bus timing is answered well within that (one-sided, generous).
    let untimed = round_trip(&ServeConfig {
        bus_timing: false,
        bus_baud: baud as u32,
        ..ServeConfig::default()
    });
    assert!(untimed < min, "untimed reply took {untimed:?}");
}

/// Time for `n` requests, each written once the reply to the one before is in.
fn sequential_round_trips(config: &ServeConfig, n: usize) -> Duration {
    let (_sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Split), config).unwrap();
    let bus = host.bus.as_mut().unwrap();
    let t0 = Instant::now();
    for _ in 0..n {
        bus.write_all(&[0xFF, 0xFF, 0x01, 0x02]).unwrap();
        read_exact(bus, REQUEST_LEN);
    }
    t0.elapsed()
}

#[test]
fn a_usb_latency_timer_holds_each_short_reply_until_it_expires() {
    // FTDI latency timer: a short reply waits for the next expiry, and the timer restarts at
    // each flush, so a master that waits for every reply pays a whole period per request after
    // the first: 5 requests take at least 4 periods (one-sided: load only adds time).
    for ms in [16u32, 2] {
        let took = sequential_round_trips(
            &ServeConfig {
                bus_timing: true,
                usb_latency_ms: Some(ms),
                ..ServeConfig::default()
            },
            5,
        );
        let min = Duration::from_millis(4 * u64::from(ms));
        assert!(
            took >= min,
            "{ms} ms timer: 5 round trips in {took:?} < {min:?}"
        );
    }
    // Bus timing alone at 1 Mbps: 5 round trips of 8 bytes each way need well under 16 ms.
    let plain = sequential_round_trips(
        &ServeConfig {
            bus_timing: true,
            ..ServeConfig::default()
        },
        5,
    );
    assert!(plain >= Duration::from_micros(5 * 80), "{plain:?}");
}

#[test]
fn a_usb_latency_timer_outside_what_the_chip_accepts_is_refused() {
    for ms in [0u32, 256, 10_000] {
        let config = ServeConfig {
            bus_timing: true,
            usb_latency_ms: Some(ms),
            ..ServeConfig::default()
        };
        assert!(
            start_memory(ScriptBoard::new(Arrangement::Split), &config).is_err(),
            "{ms} ms accepted"
        );
    }
}

#[test]
fn bus_timing_is_off_in_lockstep() {
    let untimed = round_trip(&ServeConfig {
        pacing: Pacing::Lockstep,
        bus_timing: true,
        bus_baud: 1200,
        ..ServeConfig::default()
    });
    assert!(
        untimed < Duration::from_millis(67),
        "lockstep reply took {untimed:?}"
    );
}

#[test]
fn plain_memory_pair_is_a_duplex_pipe() {
    let (mut a, mut b) = MemoryLink::pair();
    a.write_all(b"ping").unwrap();
    assert_eq!(read_exact(&mut b, 4), b"ping");
    b.write_all(b"pong").unwrap();
    assert_eq!(read_exact(&mut a, 4), b"pong");
    a.set_read_timeout(Some(Duration::from_millis(10)));
    let mut buf = [0u8; 1];
    assert_eq!(
        a.read(&mut buf).unwrap_err().kind(),
        std::io::ErrorKind::TimedOut
    );
    drop(b);
    assert_eq!(
        a.read(&mut buf).unwrap(),
        0,
        "end of file once the peer is gone"
    );
    assert_eq!(
        a.write(b"x").unwrap_err().kind(),
        std::io::ErrorKind::BrokenPipe
    );
}

#[cfg(feature = "tokio")]
#[test]
fn memory_links_serve_the_async_transport_seam() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Split), &lockstep()).unwrap();
    let mut bus = host.bus.take().unwrap();
    let mut tel = host.telemetry.take().unwrap();
    rt.block_on(async {
        for k in 1..=20u64 {
            AsyncWriteExt::write_all(&mut bus, &[k as u8, 0, 0, 0])
                .await
                .unwrap();
            let mut reply = [0u8; 4];
            tokio::time::timeout(WAIT, AsyncReadExt::read_exact(&mut bus, &mut reply))
                .await
                .unwrap()
                .unwrap();
            assert_eq!(reply, [!(k as u8), 0xFF, 0xFF, 0xFF]);
            AsyncWriteExt::write_all(&mut tel, &[HEARTBEAT])
                .await
                .unwrap();
            let mut frame = [0u8; 9];
            tokio::time::timeout(WAIT, AsyncReadExt::read_exact(&mut tel, &mut frame))
                .await
                .unwrap()
                .unwrap();
            assert_eq!(frame_time(&frame), k * PERIOD_US);
        }
    });
    assert_eq!(sim.shutdown().unwrap(), SimExit::Stopped);
}

/// The simulator's own share of a bus cycle: every reply sent under bus timing in real time has
/// its lateness recorded (how long after the timing model's time the write began), none in
/// lockstep, where no reply has a due time on the wall clock.
#[test]
fn each_timed_bus_reply_has_its_lateness_recorded() {
    for (pacing, expected) in [(Pacing::Realtime, 5), (Pacing::Lockstep, 0)] {
        let config = ServeConfig {
            pacing,
            bus_timing: true,
            ..ServeConfig::default()
        };
        let (sim, mut host) = start_memory(ScriptBoard::new(Arrangement::Split), &config).unwrap();
        let bus = host.bus.as_mut().unwrap();
        for _ in 0..5 {
            bus.write_all(&[0xFF, 0xFF, 0x01, 0x02]).unwrap();
            read_exact(bus, REQUEST_LEN);
        }
        let late = sim.counters().bus_reply_lateness;
        assert_eq!(late.count, expected, "{pacing:?}");
        assert_eq!(late.bins.iter().sum::<u64>(), expected, "{pacing:?}");
        assert!(late.sum_us >= late.max_us, "{late:?}");
    }
}

#[test]
fn lateness_quantiles_are_the_upper_edges_of_their_power_of_two_bins() {
    use landing_gear_hil::serve::{Lateness, LATENESS_BINS};
    let mut l = Lateness::default();
    assert_eq!(l.quantile_upper_us(0.5), None);
    assert_eq!(l.mean_us(), 0.0);
    // 0 us, then 1, 2-3, 4-7, ... : 90 delays of 5 us, 9 of 100 us, one of 10 s.
    for _ in 0..90 {
        l.record(5);
    }
    let first = l;
    for _ in 0..9 {
        l.record(100);
    }
    l.record(10_000_000);
    assert_eq!(l.count, 100);
    assert_eq!(l.bins[3], 90); // [4, 8)
    assert_eq!(l.bins[7], 9); // [64, 128)
    assert_eq!(l.bins[LATENESS_BINS - 1], 1); // from 2^14 us on
    assert_eq!(l.quantile_upper_us(0.5), Some(8));
    assert_eq!(l.quantile_upper_us(0.9), Some(8));
    assert_eq!(l.quantile_upper_us(0.95), Some(128));
    assert_eq!(l.quantile_upper_us(1.0), Some(10_000_001));
    assert_eq!(
        l.to_string(),
        "100, p50 < 8 us, p99 < 128 us, mean 100013.5 us, max 10000000 us"
    );
    assert_eq!(Lateness::default().to_string(), "0");
    assert_eq!(l.max_us, 10_000_000);
    assert!((l.mean_us() - (450.0 + 900.0 + 1e7) / 100.0).abs() < 1e-9);
    let later = l.since(&first);
    assert_eq!(later.count, 10);
    assert_eq!(later.bins[3], 0);
    assert_eq!(later.quantile_upper_us(0.5), Some(128));
    let mut zero = Lateness::default();
    zero.record(0);
    assert_eq!(zero.bins[0], 1);
    assert_eq!(zero.quantile_upper_us(0.5), Some(1));
}
