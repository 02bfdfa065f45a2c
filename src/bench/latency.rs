//! `latency`: the FTDI latency timer.
//!
//! An FTDI USB serial chip (U2D2, USB2Dynamixel) holds received bytes until 62 have arrived or
//! its latency timer runs out, 16 ms by default. A status packet is far shorter than 62 bytes,
//! so every reply waits out the timer: reading eight servos one by one then takes up to
//! 8 x 16 ms = 128 ms, capping the control loop near 8 Hz. The ftdi_sio driver exposes the timer
//! as `/sys/bus/usb-serial/devices/ttyUSBn/latency_timer`; writing 1 there is the usual fix. It
//! resets when the adapter is replugged, unless a udev rule sets it.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{BenchError, LatencyArgs};
use crate::transport::TransportError;

/// Where the kernel lists USB serial devices.
const USB_SERIAL_SYSFS: &str = "/sys/bus/usb-serial/devices";

/// Reads of eight servos per control cycle, for the loop-rate estimate.
const READS_PER_CYCLE: u32 = 8;

/// The udev rule that makes the fix permanent.
const UDEV_RULE: &str = "ACTION==\"add\", SUBSYSTEM==\"usb-serial\", DRIVER==\"ftdi_sio\", \
                         ATTR{latency_timer}=\"1\"";

/// What the port turned out to be.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Adapter {
    /// An FTDI adapter with its latency timer attribute and value (ms).
    Ftdi {
        tty: String,
        timer: PathBuf,
        ms: u32,
    },
    /// A USB serial adapter of another driver (CP210x, CH341, ...): no latency timer.
    OtherUsbSerial { tty: String, driver: Option<String> },
    /// Not a USB serial device at all (a pty, a CDC-ACM port, a built-in UART).
    NotUsbSerial { real: PathBuf },
}

pub(super) fn run(args: &LatencyArgs, out: &mut (dyn Write + Send)) -> Result<(), BenchError> {
    run_with_sysfs(args, Path::new(USB_SERIAL_SYSFS), out)
}

fn run_with_sysfs(
    args: &LatencyArgs,
    sysfs: &Path,
    out: &mut (dyn Write + Send),
) -> Result<(), BenchError> {
    let shown = args.port.display();
    match inspect(&args.port, sysfs)? {
        Adapter::NotUsbSerial { real } => {
            let what = if real.starts_with("/dev/pts") {
                "a pseudo-terminal (e.g. the simulator's bus)"
            } else if real
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("ttyACM"))
            {
                "a USB CDC-ACM port"
            } else {
                "not a USB serial adapter"
            };
            let resolved = if real == args.port {
                String::new()
            } else {
                format!(" ({})", real.display())
            };
            writeln!(
                out,
                "{shown}{resolved} is not an FTDI adapter: {what}, with no latency timer; \
                 nothing to {}",
                if args.fix { "fix" } else { "tune" }
            )?;
        }
        Adapter::OtherUsbSerial { tty, driver } => {
            writeln!(
                out,
                "{shown} ({tty}) is not an FTDI adapter (driver {}): it has no latency timer; \
                 nothing to {}",
                driver.as_deref().unwrap_or("unknown"),
                if args.fix { "fix" } else { "tune" }
            )?;
        }
        Adapter::Ftdi { tty, timer, ms } => {
            writeln!(
                out,
                "{shown} ({tty}) is an FTDI adapter: latency timer {ms} ms ({})",
                timer.display()
            )?;
            writeln!(
                out,
                "each reply can wait {ms} ms in the adapter: {READS_PER_CYCLE} servo reads take up \
                 to {} ms per control cycle (at most {:.0} Hz)",
                READS_PER_CYCLE * ms,
                1000.0 / f64::from((READS_PER_CYCLE * ms).max(1))
            )?;
            if args.fix && ms != 1 {
                std::fs::write(&timer, "1").map_err(|source| BenchError::Sysfs {
                    hint: if source.kind() == std::io::ErrorKind::PermissionDenied {
                        " (run as root, or install the udev rule that `latency` prints)"
                    } else {
                        ""
                    },
                    path: timer.clone(),
                    source,
                })?;
                let now = read_ms(&timer)?;
                if now != 1 {
                    return Err(BenchError::Check(format!(
                        "{}: wrote 1 but it reads back {now}",
                        timer.display()
                    )));
                }
                writeln!(
                    out,
                    "latency timer set to 1 ms (until the adapter is replugged)"
                )?;
            } else if args.fix {
                writeln!(out, "already 1 ms: nothing to fix")?;
            } else if ms > 1 {
                writeln!(out, "run with --fix to set it to 1 ms")?;
            }
            if ms > 1 || args.fix {
                writeln!(
                    out,
                    "to keep 1 ms across replugs, add this udev rule \
                     (/etc/udev/rules.d/99-ftdi-latency.rules):\n  {UDEV_RULE}"
                )?;
            }
        }
    }
    Ok(())
}

/// Resolves symlinks (`/dev/serial/by-id/...`) and looks the tty up in `sysfs`.
fn inspect(port: &Path, sysfs: &Path) -> Result<Adapter, BenchError> {
    let real = std::fs::canonicalize(port).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => TransportError::NotFound {
            path: port.to_owned(),
        },
        std::io::ErrorKind::PermissionDenied => TransportError::PermissionDenied {
            path: port.to_owned(),
        },
        _ => TransportError::Open {
            path: port.to_owned(),
            message: e.to_string(),
        },
    })?;
    let Some(tty) = real.file_name().and_then(|n| n.to_str()).map(str::to_owned) else {
        return Ok(Adapter::NotUsbSerial { real });
    };
    let dev = sysfs.join(&tty);
    if !dev.exists() {
        return Ok(Adapter::NotUsbSerial { real });
    }
    let timer = dev.join("latency_timer");
    if timer.exists() {
        let ms = read_ms(&timer)?;
        return Ok(Adapter::Ftdi { tty, timer, ms });
    }
    let driver = std::fs::read_link(dev.join("driver"))
        .ok()
        .and_then(|p| p.file_name().and_then(|n| n.to_str()).map(str::to_owned));
    Ok(Adapter::OtherUsbSerial { tty, driver })
}

fn read_ms(timer: &Path) -> Result<u32, BenchError> {
    let text = std::fs::read_to_string(timer).map_err(|source| BenchError::Sysfs {
        path: timer.to_owned(),
        source,
        hint: "",
    })?;
    text.trim().parse().map_err(|_| BenchError::Sysfs {
        path: timer.to_owned(),
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("`{}` is not a number of milliseconds", text.trim()),
        ),
        hint: "",
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A fake /dev and /sys/bus/usb-serial/devices in a temporary directory.
    struct Fake {
        root: PathBuf,
    }

    impl Fake {
        fn new(tag: &str) -> Self {
            let root =
                std::env::temp_dir().join(format!("lg-bench-latency-{tag}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&root);
            std::fs::create_dir_all(root.join("dev")).unwrap();
            std::fs::create_dir_all(root.join("sys")).unwrap();
            Self { root }
        }
        fn device(&self, tty: &str, timer: Option<&str>) -> PathBuf {
            let dev = self.root.join("dev").join(tty);
            std::fs::write(&dev, b"").unwrap();
            let sys = self.root.join("sys").join(tty);
            std::fs::create_dir_all(&sys).unwrap();
            if let Some(t) = timer {
                std::fs::write(sys.join("latency_timer"), t).unwrap();
            }
            dev
        }
        fn sys(&self) -> PathBuf {
            self.root.join("sys")
        }
    }

    impl Drop for Fake {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.root);
        }
    }

    fn run_on(port: PathBuf, fix: bool, sys: &Path) -> Result<String, BenchError> {
        let mut out = Vec::new();
        run_with_sysfs(&LatencyArgs { port, fix }, sys, &mut out)?;
        Ok(String::from_utf8(out).unwrap())
    }

    #[test]
    fn an_ftdi_timer_is_reported_and_fixed() {
        let fake = Fake::new("ftdi");
        let dev = fake.device("ttyUSB0", Some("16\n"));
        let text = run_on(dev.clone(), false, &fake.sys()).unwrap();
        assert!(text.contains("FTDI adapter: latency timer 16 ms"), "{text}");
        // 8 reads x 16 ms = 128 ms per cycle, 7.8 Hz.
        assert!(
            text.contains("up to 128 ms") && text.contains("at most 8 Hz"),
            "{text}"
        );
        assert!(text.contains("--fix"), "{text}");
        let text = run_on(dev, true, &fake.sys()).unwrap();
        assert!(text.contains("set to 1 ms"), "{text}");
        let now = std::fs::read_to_string(fake.sys().join("ttyUSB0/latency_timer")).unwrap();
        assert_eq!(now.trim(), "1");
    }

    #[test]
    fn other_devices_are_not_ftdi() {
        let fake = Fake::new("other");
        let cp = fake.device("ttyUSB1", None);
        let text = run_on(cp, true, &fake.sys()).unwrap();
        assert!(
            text.contains("is not an FTDI adapter (driver unknown)"),
            "{text}"
        );
        let acm = fake.root.join("dev/ttyACM0");
        std::fs::write(&acm, b"").unwrap();
        let text = run_on(acm, false, &fake.sys()).unwrap();
        assert!(
            text.contains("not an FTDI adapter: a USB CDC-ACM port"),
            "{text}"
        );
        let e = run_on(fake.root.join("dev/ttyUSB9"), false, &fake.sys()).unwrap_err();
        assert!(e.to_string().contains("no such serial device"), "{e}");
        assert_eq!(e.exit_code(), 3, "a missing port is a port error");
    }
}
