//! The serving loop on real ptys: raw mode, reopen, non-exclusive opens, symlinks, and external
//! clients (the `serialport` crate and Python's pyserial) opening the slave path.
#![allow(clippy::unwrap_used)] // tests may unwrap

#[path = "../../tests/external_tool/mod.rs"]
mod external_tool;
mod serve_support;

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::fd::AsFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::time::{Duration, Instant};

use landing_gear_hil::serve::{start_pty, PtyLinks, ServeConfig, SimExit};
use landing_gear_protocol::link::{Arrangement, Pacing};
use nix::poll::{PollFd, PollFlags, PollTimeout};
use serve_support::{ScriptBoard, HEARTBEAT, PERIOD_US, REQUEST_LEN};

/// Opens a pty slave as a plain client would, without touching its termios.
fn open_client(path: &Path) -> File {
    OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc_flags())
        .open(path)
        .unwrap()
}

fn libc_flags() -> i32 {
    (nix::fcntl::OFlag::O_NOCTTY | nix::fcntl::OFlag::O_NONBLOCK).bits()
}

/// Reads until `n` bytes came or `timeout` passed (a bound on a hang, not a timing assertion).
fn read_n(f: &mut File, n: usize, timeout: Duration) -> Vec<u8> {
    let deadline = Instant::now() + timeout;
    let mut out = Vec::new();
    let mut buf = [0u8; 256];
    while out.len() < n {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        let mut fds = [PollFd::new(f.as_fd(), PollFlags::POLLIN)];
        let ms = PollTimeout::try_from(left.as_millis().min(1000) as i32).unwrap();
        nix::poll::poll(&mut fds, ms).unwrap();
        match f.read(&mut buf) {
            Ok(k) => out.extend_from_slice(&buf[..k]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => panic!("read: {e}"),
        }
    }
    out
}

/// Reads whatever arrives within `window` (used to show that nothing more comes).
fn read_for(f: &mut File, window: Duration) -> Vec<u8> {
    read_n(f, usize::MAX, window)
}

const WAIT: Duration = Duration::from_secs(5);

fn lockstep() -> ServeConfig {
    ServeConfig {
        pacing: Pacing::Lockstep,
        ..ServeConfig::default()
    }
}

#[test]
fn slave_is_raw_binary_passes_unchanged_and_nothing_echoes() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Single),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let path = sim.ports().single.as_ref().unwrap().path.clone();
    let mut client = open_client(&path);
    // Every byte value, including LF/CR (ONLCR/ICRNL), ^C/^Z/^S (ISIG/IXON), ^D/DEL (ICANON):
    // the script echoes non-heartbeat bytes back, so a raw line returns exactly what was sent.
    let all: Vec<u8> = (0u8..=255).filter(|&b| b != HEARTBEAT).collect();
    client.write_all(&all).unwrap();
    let back = read_n(&mut client, all.len(), WAIT);
    assert_eq!(back, all, "bytes altered by the line discipline");
    // A cooked slave with ECHO would have reflected our bytes a second time.
    assert!(read_for(&mut client, Duration::from_millis(100)).is_empty());
    // Board -> host: a bare LF must not become CR LF (ONLCR) on the way out.
    sim.with_board(|b| b.inject_host.extend_from_slice(b"\n\n"));
    client.write_all(b"x").unwrap(); // wakes the lockstep loop
    assert_eq!(read_n(&mut client, 3, WAIT), b"\n\nx");
}

#[test]
fn client_can_close_and_reopen() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Single),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let path = sim.ports().single.as_ref().unwrap().path.clone();
    for round in 0..3u8 {
        let mut c = open_client(&path);
        c.write_all(&[round, HEARTBEAT]).unwrap();
        let got = read_n(&mut c, 10, WAIT);
        assert_eq!(got[0], round);
        assert_eq!(got[1], b'F');
        let t = u64::from_le_bytes(got[2..10].try_into().unwrap());
        assert_eq!(
            t,
            PERIOD_US * (u64::from(round) + 1),
            "lockstep time advanced by heartbeats only"
        );
        drop(c);
    }
    assert!(
        !sim.is_finished(),
        "closing a client must not end the simulator"
    );
}

#[test]
fn two_clients_may_open_the_same_port() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Split),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let bus = sim.ports().bus.as_ref().unwrap().path.clone();
    let _first = open_client(&bus);
    let _second = open_client(&bus); // no TIOCEXCL: a second open succeeds
}

#[test]
fn split_wiring_serves_bus_and_telemetry_separately() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Split),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let ports = sim.ports().clone();
    let mut bus = open_client(&ports.bus.unwrap().path);
    let mut tel = open_client(&ports.telemetry.unwrap().path);
    bus.write_all(&[1, 2, 3, 4]).unwrap();
    assert_eq!(read_n(&mut bus, REQUEST_LEN, WAIT), [!1u8, !2, !3, !4]);
    tel.write_all(&[HEARTBEAT]).unwrap();
    assert_eq!(read_n(&mut tel, 9, WAIT)[0], b'F');
    assert!(
        read_for(&mut bus, Duration::from_millis(50)).is_empty(),
        "telemetry leaked onto the bus"
    );
}

#[test]
fn symlinks_are_made_and_removed_on_stop() {
    let dir = std::env::temp_dir().join(format!("lg-serve-links-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let links = PtyLinks {
        bus: Some(dir.join("bus")),
        telemetry: Some(dir.join("telemetry")),
        single: None,
    };
    // A stale link from a killed run is replaced.
    std::os::unix::fs::symlink("/nonexistent", dir.join("bus")).unwrap();
    let sim = start_pty(ScriptBoard::new(Arrangement::Split), &lockstep(), &links).unwrap();
    let bus = sim.ports().bus.clone().unwrap();
    assert_eq!(bus.link.as_deref(), Some(dir.join("bus").as_path()));
    assert_eq!(std::fs::read_link(dir.join("bus")).unwrap(), bus.path);
    let mut c = open_client(&dir.join("bus"));
    c.write_all(&[9, 9, 9, 9]).unwrap();
    assert_eq!(read_n(&mut c, 4, WAIT), [!9u8; 4]);
    assert_eq!(sim.shutdown().unwrap(), SimExit::Stopped);
    assert!(std::fs::symlink_metadata(dir.join("bus")).is_err());
    assert!(std::fs::symlink_metadata(dir.join("telemetry")).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_regular_file_in_the_way_of_a_link_is_an_error() {
    let file = std::env::temp_dir().join(format!("lg-serve-notalink-{}", std::process::id()));
    std::fs::write(&file, b"keep me").unwrap();
    let links = PtyLinks {
        single: Some(file.clone()),
        ..PtyLinks::default()
    };
    let err = start_pty(ScriptBoard::new(Arrangement::Single), &lockstep(), &links).unwrap_err();
    assert!(
        err.to_string().contains(&file.display().to_string()),
        "{err}"
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me");
    std::fs::remove_file(&file).unwrap();
}

#[test]
fn serialport_client_non_exclusive_works_and_reopens() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Split),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let bus = sim
        .ports()
        .bus
        .as_ref()
        .unwrap()
        .path
        .to_string_lossy()
        .into_owned();
    for round in 0..2u8 {
        let mut port = serialport::new(&bus, 1_000_000)
            .timeout(Duration::from_secs(2))
            .exclusive(false)
            .open_native()
            .unwrap();
        // A second handle while the first is open: possible only without TIOCEXCL.
        let second = serialport::new(&bus, 1_000_000)
            .exclusive(false)
            .open_native();
        assert!(second.is_ok(), "second open failed: {:?}", second.err());
        drop(second);
        port.write_all(&[round, 0x0A, 0x0D, 0xFF]).unwrap();
        let mut reply = [0u8; 4];
        port.read_exact(&mut reply).unwrap();
        assert_eq!(reply, [!round, !0x0A, !0x0D, 0x00]);
    }
    assert_eq!(sim.now_us(), 0, "lockstep: no heartbeat, no time");
}

#[test]
fn pyserial_client_works_and_reopens() {
    if !external_tool::python_modules(
        "pyserial_client_works_and_reopens",
        &["serial"],
        "python3 -m pip install pyserial",
    ) {
        return;
    }
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Split),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let bus = sim.ports().bus.as_ref().unwrap().path.clone();
    let script = r#"
import sys, serial
for round in range(3):
    s = serial.Serial(sys.argv[1], 1000000, timeout=2)
    s.reset_input_buffer()
    s.write(bytes([round, 0x0A, 0x0D, 0x11]))
    got = s.read(4)
    want = bytes([round ^ 0xFF, 0xF5, 0xF2, 0xEE])
    assert got == want, (got, want)
    s.close()
print("ok")
"#;
    let out = std::process::Command::new("python3")
        .args(["-c", script])
        .arg(&bus)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pyserial client failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn serialport_default_exclusive_client_releases_on_close() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Split),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let bus = sim
        .ports()
        .bus
        .as_ref()
        .unwrap()
        .path
        .to_string_lossy()
        .into_owned();
    for _ in 0..2 {
        // Default serialport: TIOCEXCL + exclusive flock while open, both released on drop.
        let mut port = serialport::new(&bus, 1_000_000)
            .timeout(Duration::from_secs(2))
            .open_native()
            .unwrap();
        port.write_all(&[1, 2, 3, 4]).unwrap();
        let mut reply = [0u8; 4];
        port.read_exact(&mut reply).unwrap();
        assert_eq!(reply, [!1u8, !2, !3, !4]);
    }
}

nix::ioctl_none_bad!(tiocexcl, nix::libc::TIOCEXCL);
nix::ioctl_read_bad!(tiocgexcl, nix::libc::TIOCGEXCL, nix::libc::c_int);

#[test]
fn exclusive_flag_left_by_a_dead_client_is_cleared() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Single),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let path = sim.ports().single.as_ref().unwrap().path.clone();
    {
        // A client that sets TIOCEXCL and goes away without clearing it (as a killed process would):
        // the simulator's own slave fd keeps the tty open, so the kernel never resets the flag.
        let c = open_client(&path);
        unsafe { tiocexcl(std::os::fd::AsRawFd::as_raw_fd(&c)) }.unwrap();
    }
    // Root may open an exclusive tty anyway, so look at the flag itself (TIOCGEXCL).
    let probe = open_client(&path);
    let deadline = Instant::now() + WAIT;
    loop {
        let mut excl: nix::libc::c_int = 0;
        unsafe { tiocgexcl(std::os::fd::AsRawFd::as_raw_fd(&probe), &mut excl) }.unwrap();
        if excl == 0 {
            break;
        }
        assert!(Instant::now() < deadline, "TIOCEXCL was never cleared");
        std::thread::sleep(Duration::from_millis(20));
    }
}

nix::ioctl_read_bad!(fionread, nix::libc::FIONREAD, nix::libc::c_int);

fn queued(f: &File) -> i32 {
    let mut n = 0;
    unsafe { fionread(std::os::fd::AsRawFd::as_raw_fd(f), &mut n) }.unwrap();
    n
}

#[test]
fn bytes_nobody_reads_are_discarded_not_kept_for_a_later_client() {
    let sim = start_pty(
        ScriptBoard::new(Arrangement::Single),
        &lockstep(),
        &PtyLinks::default(),
    )
    .unwrap();
    let path = sim.ports().single.as_ref().unwrap().path.clone();
    let mut c = open_client(&path); // present, but reading nothing
    sim.with_board(|b| b.inject_host.extend_from_slice(&[0x55; 1000]));
    c.write_all(b"!").unwrap(); // wakes the lockstep loop, which sends the 1000 bytes and the echo
    let deadline = Instant::now() + WAIT;
    while queued(&c) != 1001 {
        assert!(
            Instant::now() < deadline,
            "bytes never queued: {}",
            queued(&c)
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // About a second without a reader: gone, as on a UART nobody listens to.
    while queued(&c) != 0 {
        assert!(Instant::now() < deadline, "stale bytes kept");
        std::thread::sleep(Duration::from_millis(20));
    }
    // A reader that does read is served normally afterwards.
    c.write_all(b"abc").unwrap();
    assert_eq!(read_n(&mut c, 3, WAIT), b"abc");
}
