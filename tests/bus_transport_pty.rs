//! The serial transport on real ptys (Linux): opening by path, non-exclusive access, optional
//! low-latency tuning, raw mode, errors naming the path, and the bus master over a pty.

#![cfg(target_os = "linux")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // tests may unwrap

use std::sync::Arc;
use std::time::Duration;

use landing_gear::bus::{DxlMaster, MasterConfig};
use landing_gear::health::LinkHealth;
use landing_gear::transport::{open_serial, LowLatency, TransportError};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPort, SerialStream};

/// A pty pair: the far side (master fd) and the slave's path. The slave stream from `pair()`
/// is kept open so the master never reads EIO.
fn pty() -> (SerialStream, SerialStream, String) {
    let (far, slave) = SerialStream::pair().unwrap();
    let path = slave.name().unwrap();
    (far, slave, path)
}

async fn read_exact_timeout(s: &mut SerialStream, n: usize) -> Vec<u8> {
    let mut buf = vec![0u8; n];
    tokio::time::timeout(Duration::from_secs(5), s.read_exact(&mut buf))
        .await
        .expect("pty read timed out")
        .unwrap();
    buf
}

#[tokio::test]
async fn pty_opens_by_path_non_exclusively_and_raw() {
    let (mut far, _slave, path) = pty();
    let mut a = open_serial(&path, 1_000_000, true).unwrap();
    // A second opener is not locked out (serialport's default TIOCEXCL would refuse it).
    let b = open_serial(&path, 1_000_000, true).unwrap();
    // ptys refuse the low-latency ioctl and have no FTDI latency timer: optional, not an error.
    assert_eq!(a.tuning.low_latency, LowLatency::Unsupported);
    assert_eq!(a.tuning.latency_timer_ms, None);
    assert_eq!(b.baud, 1_000_000);
    // Raw mode: 0x0A is not turned into 0D 0A and nothing is echoed.
    let bytes = [0xFF, 0xFF, 0x01, 0x0A, 0x00, 0x0D, 0x7F];
    a.stream.write_all(&bytes).await.unwrap();
    assert_eq!(read_exact_timeout(&mut far, bytes.len()).await, bytes);
}

#[tokio::test]
async fn missing_device_error_names_the_path() {
    let err = open_serial("/dev/ttyUSB-landing-gear-missing", 1_000_000, true).unwrap_err();
    assert!(matches!(err, TransportError::NotFound { .. }), "{err:?}");
    let shown = err.to_string();
    assert!(
        shown.starts_with("/dev/ttyUSB-landing-gear-missing: no such serial device"),
        "{shown}"
    );
}

#[tokio::test]
async fn regular_file_is_not_a_serial_port() {
    let path = std::env::temp_dir().join(format!("landing-gear-not-a-tty-{}", std::process::id()));
    std::fs::write(&path, b"x").unwrap();
    let err = open_serial(&path, 1_000_000, false).unwrap_err();
    std::fs::remove_file(&path).unwrap();
    assert!(
        err.to_string()
            .starts_with(&format!("{}: ", path.display())),
        "{err}"
    );
}

#[tokio::test]
async fn bus_master_pings_over_a_pty() {
    let (mut far, _slave, path) = pty();
    let port = open_serial(&path, 1_000_000, true).unwrap();
    let health = Arc::new(LinkHealth::new());
    let cfg = MasterConfig {
        // Real time on a possibly loaded machine.
        timeout_padding: Duration::from_millis(200),
        ..MasterConfig::default()
    };
    let mut m = DxlMaster::new(port.stream, cfg, health.clone());
    let servo = tokio::spawn(async move {
        let req = read_exact_timeout(&mut far, 6).await;
        assert_eq!(req, [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]);
        far.write_all(&[0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC])
            .await
            .unwrap();
        far
    });
    m.ping(1).await.unwrap();
    servo.await.unwrap();
    assert_eq!(health.snapshot().bus.received, 1);
}

#[tokio::test]
async fn an_exclusive_opener_locks_us_out_with_a_clear_error() {
    // serialport's default (TIOCEXCL + flock) is what `open_serial` avoids; here someone else
    // used it, and our open must say the device is busy, naming it.
    let (_far, _slave, path) = pty();
    let _holder =
        tokio_serial::SerialPortBuilderExt::open_native_async(tokio_serial::new(&path, 1_000_000))
            .unwrap();
    let err = open_serial(&path, 1_000_000, true).unwrap_err();
    let shown = err.to_string();
    assert!(shown.starts_with(&format!("{path}: ")), "{shown}");
    assert!(
        matches!(err, TransportError::Busy { .. }),
        "{err:?}: {shown}"
    );
}
