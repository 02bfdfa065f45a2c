//! Fault `port_loss`: at its simulated time the serving loop closes one link for good, as a
//! vanished USB adapter would, and goes on serving the other one. Driven in lockstep, so the
//! moment of the loss is exact: the heartbeat that takes the board to it.
#![allow(clippy::unwrap_used)] // tests may unwrap

mod serve_support;

use std::fs::{File, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::time::{Duration, Instant};

use landing_gear_hil::faults::FaultConfig;
use landing_gear_hil::serve::{start_memory, start_pty, MemoryLink, PtyLinks, ServeConfig};
use landing_gear_protocol::link::{Arrangement, Pacing};
use nix::poll::{PollFd, PollFlags, PollTimeout};
use serve_support::{ScriptBoard, HEARTBEAT, PERIOD_US, REQUEST_LEN};

const WAIT: Duration = Duration::from_secs(5);

fn config(spec: &str) -> ServeConfig {
    ServeConfig {
        pacing: Pacing::Lockstep,
        faults: FaultConfig::from_spec(spec).unwrap(),
        ..ServeConfig::default()
    }
}

fn open_client(path: &Path) -> File {
    OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags((nix::fcntl::OFlag::O_NOCTTY | nix::fcntl::OFlag::O_NONBLOCK).bits())
        .open(path)
        .unwrap()
}

/// What one read of a pty client gave once the fd was ready (or the wait ran out).
#[derive(Debug, PartialEq)]
enum Got {
    Bytes(Vec<u8>),
    Eof,
    Error(Option<i32>),
    Nothing,
}

fn read_once(f: &mut File, timeout: Duration) -> Got {
    let mut fds = [PollFd::new(f.as_fd(), PollFlags::POLLIN)];
    let ms = PollTimeout::try_from(timeout.as_millis() as i32).unwrap();
    nix::poll::poll(&mut fds, ms).unwrap();
    let mut buf = [0u8; 256];
    match f.read(&mut buf) {
        Ok(0) => Got::Eof,
        Ok(n) => Got::Bytes(buf[..n].to_vec()),
        Err(e) if e.kind() == ErrorKind::WouldBlock => Got::Nothing,
        Err(e) => Got::Error(e.raw_os_error()),
    }
}

/// Reads until `n` bytes came (bounded by [`WAIT`]).
fn read_n(f: &mut File, n: usize) -> Vec<u8> {
    let deadline = Instant::now() + WAIT;
    let mut out = Vec::new();
    while out.len() < n && Instant::now() < deadline {
        match read_once(f, Duration::from_millis(100)) {
            Got::Bytes(b) => out.extend(b),
            Got::Nothing => {}
            other => panic!("read: {other:?} after {out:02X?}"),
        }
    }
    out
}

fn frame_time(frame: &[u8]) -> u64 {
    assert_eq!(frame.len(), 9, "{frame:02X?}");
    assert_eq!(frame[0], b'F');
    u64::from_le_bytes(frame[1..9].try_into().unwrap())
}

/// The script answers a 4-byte request with its bytes inverted.
fn inverted(req: &[u8]) -> Vec<u8> {
    req.iter().map(|b| b ^ 0xFF).collect()
}

#[test]
fn pty_bus_link_closes_at_the_simulated_time_and_telemetry_goes_on() {
    // Lost at 4 heartbeats (20 ms of simulated time).
    let links = PtyLinks {
        bus: Some(std::env::temp_dir().join(format!("lg-port-loss-bus-{}", std::process::id()))),
        ..PtyLinks::default()
    };
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Split),
        &config("port_loss=bus@20ms"),
        &links,
    )
    .unwrap();
    let ports = sim.ports().clone();
    let bus_port = ports.bus.unwrap();
    let bus_link = bus_port.link.clone().unwrap();
    let mut bus = open_client(bus_port.open_path());
    let mut tel = open_client(&ports.telemetry.unwrap().path);

    let req = [0xFF, 0xFF, 0x01, 0x02];
    assert_eq!(req.len(), REQUEST_LEN);
    for k in 1..=3u64 {
        tel.write_all(&[HEARTBEAT]).unwrap();
        assert_eq!(frame_time(&read_n(&mut tel, 9)), k * PERIOD_US);
        bus.write_all(&req).unwrap();
        assert_eq!(
            read_n(&mut bus, REQUEST_LEN),
            inverted(&req),
            "bus served before the loss (t = {} us)",
            k * PERIOD_US
        );
    }
    assert_eq!(sim.now_us(), 15_000);

    // The heartbeat that takes the board to 20 ms: the bus link is gone by the time its frame comes.
    tel.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(frame_time(&read_n(&mut tel, 9)), 4 * PERIOD_US);
    assert_eq!(
        read_once(&mut bus, WAIT),
        Got::Eof,
        "the open slave reads end of file"
    );
    let err = bus.write_all(&req).unwrap_err();
    assert_eq!(err.raw_os_error(), Some(nix::libc::EIO), "{err}");
    // The device is gone, and so is its symlink: a reopen fails as for an unplugged adapter.
    let reopen = OpenOptions::new()
        .read(true)
        .write(true)
        .open(&bus_port.path)
        .unwrap_err();
    assert_eq!(reopen.kind(), ErrorKind::NotFound, "{reopen}");
    assert!(std::fs::symlink_metadata(&bus_link).is_err());

    // Telemetry goes on, lockstep time with it.
    for k in 5..=8u64 {
        tel.write_all(&[HEARTBEAT]).unwrap();
        assert_eq!(frame_time(&read_n(&mut tel, 9)), k * PERIOD_US);
    }
    assert!(!sim.is_finished(), "losing a port does not end the run");
    let bus_rx = sim.with_board(|b| b.bus_rx.len());
    assert_eq!(
        bus_rx,
        3 * REQUEST_LEN,
        "nothing reached the board after the loss"
    );
    sim.shutdown().unwrap();
}

#[test]
fn pty_telemetry_link_loss_keeps_the_bus_serving() {
    // Lost with the first heartbeat (5 ms): its frame never comes, and the bus link stays.
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Split),
        &config("port_loss=telemetry@5ms"),
        &PtyLinks::default(),
    )
    .unwrap();
    let ports = sim.ports().clone();
    let mut tel = open_client(&ports.telemetry.unwrap().path);
    let mut bus = open_client(&ports.bus.unwrap().path);
    tel.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(read_once(&mut tel, WAIT), Got::Eof);
    assert!(tel.write_all(&[HEARTBEAT]).is_err());
    for round in 0..3u8 {
        let req = [round, 1, 2, 3];
        bus.write_all(&req).unwrap();
        assert_eq!(read_n(&mut bus, REQUEST_LEN), inverted(&req));
    }
    assert_eq!(
        sim.now_us(),
        PERIOD_US,
        "no later heartbeat reached the board"
    );
}

fn read_exact(link: &mut MemoryLink, n: usize) -> Vec<u8> {
    link.set_read_timeout(Some(WAIT));
    let mut buf = vec![0; n];
    link.read_exact(&mut buf).unwrap();
    buf
}

#[test]
fn memory_bus_link_loss_reads_end_of_file_and_fails_writes() {
    let (sim, mut host) = start_memory(
        ScriptBoard::new(Arrangement::Split),
        &config("port_loss=bus@10ms"),
    )
    .unwrap();
    let mut bus = host.bus.take().unwrap();
    let mut tel = host.telemetry.take().unwrap();
    let req = [9, 8, 7, 6];
    tel.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(frame_time(&read_exact(&mut tel, 9)), PERIOD_US);
    bus.write_all(&req).unwrap();
    assert_eq!(read_exact(&mut bus, REQUEST_LEN), inverted(&req));

    tel.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(frame_time(&read_exact(&mut tel, 9)), 2 * PERIOD_US);
    bus.set_read_timeout(Some(WAIT));
    let mut buf = [0u8; 16];
    assert_eq!(bus.read(&mut buf).unwrap(), 0, "end of file");
    assert!(bus.is_closed());
    let err = bus.write_all(&req).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::BrokenPipe);

    for k in 3..=6u64 {
        tel.write_all(&[HEARTBEAT]).unwrap();
        assert_eq!(frame_time(&read_exact(&mut tel, 9)), k * PERIOD_US);
    }
    assert_eq!(sim.with_board(|b| b.bus_rx.len()), REQUEST_LEN);
}

#[test]
fn memory_single_link_loss_discards_what_the_host_has_not_read() {
    let (sim, mut host) = start_memory(
        ScriptBoard::new(Arrangement::Single),
        &config("port_loss=single@15ms"),
    )
    .unwrap();
    let mut link = host.single.take().unwrap();
    for k in 1..=2u64 {
        link.write_all(&[HEARTBEAT]).unwrap();
        assert_eq!(frame_time(&read_exact(&mut link, 9)), k * PERIOD_US);
    }
    // The third heartbeat takes the board to 15 ms: its frame is never delivered.
    link.write_all(&[HEARTBEAT]).unwrap();
    link.set_read_timeout(Some(WAIT));
    let mut buf = [0u8; 16];
    assert_eq!(link.read(&mut buf).unwrap(), 0, "end of file, no frame");
    assert!(link.write_all(&[HEARTBEAT]).is_err());
    assert_eq!(sim.now_us(), 3 * PERIOD_US);
    assert!(!sim.is_finished());
}

#[test]
fn a_port_loss_for_a_link_the_arrangement_lacks_is_ignored() {
    let (_sim, mut host) = start_memory(
        ScriptBoard::new(Arrangement::Single),
        &config("port_loss=bus@0s"),
    )
    .unwrap();
    let link = host.single.as_mut().unwrap();
    for k in 1..=3u64 {
        link.write_all(&[HEARTBEAT]).unwrap();
        assert_eq!(frame_time(&read_exact(link, 9)), k * PERIOD_US);
    }
}
