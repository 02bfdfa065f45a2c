//! The daemon's full control cycle against the simulated prototype with bus timing on: heartbeat,
//! newest sensor frame, controller step, one 8-goal SYNC_WRITE and eight Present Position reads,
//! each reply delayed by its wire time at 1 Mbps plus the servo's Return Delay Time.
//!
//! Reported as time per cycle; cycles per second = 1 / that. The physical ceiling for 8 goals and
//! 8 reads at 1 Mbps with Return Delay Time 0 is about 625 Hz (1.6 ms of wire time per cycle).
//!
//! The ptys cases run the same cycle through the simulator's kernel ptys, opened by the daemon as
//! serial ports (as `run` opens the prototype's). The last two cases put the USB adapter's latency timer between the bus and the daemon (the
//! simulator's `--usb-latency-ms`, FTDI as in the U2D2) at the factory Return Delay Time: 16 ms
//! (the Linux default) and 1 ms (after `landing-gear latency --fix`), the loop rate a laptop gets.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a bench stops on a broken set-up
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use landing_gear::config::DaemonConfig;
use landing_gear::daemon::{Daemon, NoObserver};
use landing_gear::health::LinkHealth;
use landing_gear::land::DEFAULT_SIM_CONFIG;
use landing_gear::transport::open_serial;
use landing_gear_hil::board::VirtualBoard;
use landing_gear_hil::scenario::Scenario;
use landing_gear_hil::serve::{start_memory, start_pty, Lateness, PtyLinks, ServeConfig};
use landing_gear_protocol::link::{Arrangement, Pacing};

/// Which wire the daemon and the simulator meet on.
#[derive(Clone, Copy, PartialEq)]
enum BenchWire {
    /// In-memory links, the simulator on its own thread.
    Memory,
    /// The simulator's kernel ptys, opened by the daemon as serial ports (as `run` does).
    Ptys,
}

fn bench_cycle(
    c: &mut Criterion,
    wire: BenchWire,
    return_delay_us: u32,
    usb_latency_ms: Option<u32>,
) {
    // As `run` does.
    let rt = landing_gear::land::ports_runtime().expect("runtime");
    let scenario = Scenario::builtin("flat").expect("scenario");
    let board = VirtualBoard::new(&scenario, Arrangement::Split, 1).expect("board");
    let serve = ServeConfig {
        pacing: Pacing::Realtime,
        time_scale: 1.0,
        bus_timing: true,
        bus_baud: 1_000_000,
        usb_latency_ms,
        ..ServeConfig::default()
    };
    let mut config =
        DaemonConfig::from_toml_str(DEFAULT_SIM_CONFIG, "config/sim.toml").expect("config");
    config.bus.read_budget_us = 20_000;
    if let Some(ms) = usb_latency_ms {
        // Every reply may wait a whole timer period: time-outs and the read budget must allow it
        // (config/prototype.toml says the same for a port whose latency cannot be lowered).
        config.bus.timeout_padding_us = 2 * ms * 1_000 + 3_000;
        config.bus.read_budget_us = 8 * (ms * 1_000 + 1_000) + 20_000;
    }
    // The same wire work per cycle as the firmware's loop: one goal SYNC_WRITE, eight reads.
    config.bus.repeat_goals = false;
    let usb = usb_latency_ms.map_or(String::new(), |ms| format!(", USB latency timer {ms} ms"));
    let over = if wire == BenchWire::Ptys {
        ", ptys"
    } else {
        ""
    };
    let name = format!("daemon cycle, bus timing, return delay {return_delay_us} us{usb}{over}");
    match wire {
        BenchWire::Memory => {
            let (sim, host) = start_memory(board, &serve).expect("simulator");
            let (Some(bus), Some(tel)) = (host.bus, host.telemetry) else {
                panic!("split links expected");
            };
            let late = || sim.counters().bus_reply_lateness;
            measure(c, &rt, &name, bus, tel, &config, return_delay_us, &late);
            drop(sim);
        }
        BenchWire::Ptys => {
            let sim = start_pty(board, &serve, &PtyLinks::default()).expect("simulator");
            let ports = sim.ports().clone();
            let (bus, tel) = rt.block_on(async {
                let open = |p: &Option<landing_gear_hil::serve::ServedPort>| {
                    let path = p.as_ref().expect("split ptys").open_path().to_owned();
                    open_serial(path, config.link.baud, false)
                        .expect("open pty")
                        .stream
                };
                (open(&ports.bus), open(&ports.telemetry))
            });
            let late = || sim.counters().bus_reply_lateness;
            measure(c, &rt, &name, bus, tel, &config, return_delay_us, &late);
            drop(sim);
        }
    }
}

/// Starts the daemon on `bus` and `tel`, sets the servos' Return Delay Time and measures one
/// cycle; then prints the simulator's share of it, from `late` (its bus-reply lateness so far).
#[allow(clippy::too_many_arguments, clippy::print_stdout)]
fn measure<B, T>(
    c: &mut Criterion,
    rt: &tokio::runtime::Runtime,
    name: &str,
    bus: B,
    tel: T,
    config: &DaemonConfig,
    return_delay_us: u32,
    late: &dyn Fn() -> Lateness,
) where
    B: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
    T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
{
    let health = Arc::new(LinkHealth::new());
    let mut daemon = rt.block_on(async {
        Daemon::new(bus, tel, config.clone(), Pacing::Realtime, health).expect("daemon")
    });
    rt.block_on(async {
        daemon.startup(false).await.expect("startup");
        daemon.start_telemetry().await.expect("telemetry");
        if return_delay_us != config.bus.return_delay_us {
            // Return Delay Time is held in 2 us units.
            for id in 1..=8 {
                daemon
                    .bus_mut()
                    .write_u8(
                        id,
                        landing_gear_protocol::ax18::reg::RETURN_DELAY_TIME.address,
                        (return_delay_us / 2) as u8,
                    )
                    .await
                    .expect("write return delay");
            }
            let mut master = daemon.bus_mut().config().clone();
            master.return_delay_us = return_delay_us;
            daemon.bus_mut().set_config(master);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    });
    let mut observer = NoObserver;
    let before = late();
    let mut cycles = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            cycles += 1;
            rt.block_on(daemon.cycle(&mut observer)).expect("cycle")
        })
    });
    // Criterion may have skipped this bench (a filter): nothing to say then.
    let l = late().since(&before);
    if cycles > 0 && l.count > 0 {
        let edge = |q| {
            l.quantile_upper_us(q)
                .map_or("-".to_owned(), |u| format!("< {u} us"))
        };
        println!(
            "{name}: the simulator's share, bus replies begun after their due time: p50 {}, p99 {}, mean {:.1} us, {:.0} us a cycle ({} replies, {cycles} cycles)",
            edge(0.5),
            edge(0.99),
            l.mean_us(),
            l.sum_us as f64 / cycles as f64,
            l.count,
        );
    }
}

/// The anchor of the ptys cases: one round trip of 8 bytes each way through a raw kernel pty,
/// an echo thread on the master (blocking `poll`, as the simulator's loop waits) and a blocking
/// client on the slave, no protocol and no runtime on either side. Eight of these (one per
/// read) plus the wire time bound any pty client's cycle from below.
fn pty_round_trip(c: &mut Criterion) {
    use std::io::{Read, Write};
    use std::os::fd::AsRawFd;
    use std::sync::atomic::{AtomicBool, Ordering};

    let pty = landing_gear_hil::serve::Pty::open(None).expect("pty");
    let mut client = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(pty.path())
        .expect("open the pty's slave");
    let stop = Arc::new(AtomicBool::new(false));
    let echo = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 64];
            while !stop.load(Ordering::Relaxed) {
                let mut fd = libc::pollfd {
                    fd: pty.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                };
                // SAFETY: one valid pollfd, the master that `pty` keeps open.
                if unsafe { libc::poll(&mut fd, 1, 50) } <= 0 {
                    continue;
                }
                let n = pty.read(&mut buf).expect("read the master");
                pty.write(&buf[..n]).expect("write the master");
            }
        })
    };
    let request = [0xFFu8, 0xFF, 0x01, 0x04, 0x02, 0x24, 0x02, 0xD2];
    let mut reply = [0u8; 8];
    c.bench_function("pty round trip, 8 bytes each way (the ptys' floor)", |b| {
        b.iter(|| {
            client.write_all(&request).expect("write the slave");
            client.read_exact(&mut reply).expect("read the slave");
        })
    });
    stop.store(true, Ordering::Relaxed);
    echo.join().expect("echo thread");
}

fn cycles(c: &mut Criterion) {
    pty_round_trip(c);
    bench_cycle(c, BenchWire::Memory, 500, None);
    bench_cycle(c, BenchWire::Memory, 0, None);
    bench_cycle(c, BenchWire::Ptys, 500, None);
    bench_cycle(c, BenchWire::Ptys, 0, None);
    bench_cycle(c, BenchWire::Memory, 500, Some(16));
    bench_cycle(c, BenchWire::Memory, 500, Some(1));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(Duration::from_secs(5));
    targets = cycles
}
criterion_main!(benches);
