//! The bench CLI: what a lab engineer does with Dynamixel Wizard or dynamixel-workbench, on any
//! Dynamixel Protocol 1.0 bus (a U2D2 on the prototype, or the simulator's bus pty).
//!
//! * `ports`: serial ports with their USB identity;
//! * `scan`: which servos answer, at which baud rates, with model and firmware;
//! * `ping`, `read`, `write`: one register by name from the AX-18A control table (or by
//!   address), shown raw and in units; writes are access- and range-checked before anything is
//!   sent, goal positions also against the servo's own angle limits;
//! * `torque on|off`, `monitor`: switch the motors, watch present values live;
//! * `eeprom`: compare (and with `--write --yes` fix) the servos' EEPROM against a daemon config;
//! * `latency`: the FTDI latency timer that caps the loop rate, and `--fix` for it.
//!
//! Every command goes through the async [`DxlMaster`], so a noisy bus
//! is survived by its retries, and a silent servo is named with how long it was waited for
//! ([`BenchError::Timeout`]). Reports are written to the `out` given to [`run_bench`], never to
//! stdout directly, so tests read them back.

mod eeprom;
mod error;
pub mod format;
mod latency;
mod monitor;
pub mod parse;
mod ports;
mod registers;
mod scan;

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use landing_gear_protocol::ax18::{self, reg, Register};
use landing_gear_protocol::dxl::timing::StatusReturnLevel;
use tokio_serial::SerialPort;

pub use error::BenchError;
pub use parse::{BaudList, IdList};

use crate::bus::{Ack, BusError, Corruption, DxlMaster, MasterConfig, Reply};
use crate::health::{HealthSnapshot, LinkHealth};
use crate::transport::{open_serial, LinkTuning, SerialStream};

/// The servos' Return Delay Time is unknown to a bench tool: wait for the longest one can be
/// set to (254 * 2 us) so a slow servo is never mistaken for a silent one.
const MAX_RETURN_DELAY_US: u32 = 508;

/// Padding of every reply deadline when the adapter has no latency timer we can read (ptys,
/// CDC-ACM, CP210x): USB frames and scheduling.
const DEFAULT_PADDING: Duration = Duration::from_millis(5);

/// The bench subcommands. Flattened into the top-level CLI, so users type `landing-gear scan`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum BenchCommand {
    /// List serial ports with their USB vendor, product and serial number.
    Ports(PortsArgs),
    /// Find the servos on a bus: ID, model and firmware at each baud rate.
    Scan(ScanArgs),
    /// PING one servo and identify it (model, firmware).
    Ping(PingArgs),
    /// Read one register (by name or address, or `all`), shown raw and in units.
    Read(ReadArgs),
    /// Write one register; the value is checked against the control table and the servo's
    /// angle limits before anything is sent.
    Write(WriteArgs),
    /// Switch the motors of some servos on or off.
    Torque(TorqueArgs),
    /// A live table of present position, speed, load, voltage, temperature and error bits.
    Monitor(MonitorArgs),
    /// Compare the servos' EEPROM with a daemon config (and write the config's values).
    Eeprom(EepromArgs),
    /// Show (and fix) the FTDI adapter latency timer that caps the loop rate.
    Latency(LatencyArgs),
}

/// How to reach the bus: options shared by every command that talks to servos.
#[derive(Debug, Clone, clap::Args)]
pub struct BusArgs {
    /// Serial device of the Dynamixel bus: a U2D2 (/dev/ttyUSB0, /dev/serial/by-id/...) or the
    /// simulator's bus pty.
    #[arg(long, value_name = "PATH")]
    pub port: PathBuf,
    /// Wait this much for a reply beyond its wire time and the longest return delay, ms
    /// [default: 2 x the FTDI latency timer + 2, or 5 for other adapters].
    #[arg(long, value_name = "MS")]
    pub timeout_ms: Option<f64>,
    /// Extra attempts after a lost or corrupt exchange (0..=10).
    #[arg(long, value_name = "N", default_value_t = 3,
          value_parser = clap::value_parser!(u8).range(0..=10))]
    pub retries: u8,
    /// The adapter echoes what it sends (a half-duplex adapter without echo suppression):
    /// drop our own request bytes from what comes back. Without it an echo is detected and
    /// named, never taken for a reply.
    #[arg(long)]
    pub echo_cancel: bool,
}

/// `landing-gear ports`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PortsArgs {}

/// `landing-gear scan`.
#[derive(Debug, Clone, clap::Args)]
pub struct ScanArgs {
    /// The bus.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Baud rates to try: a list (`1000000,57600`, `1M`) or `all` (every AX rate).
    #[arg(long, value_name = "LIST", default_value = "1000000")]
    pub baud: BaudList,
    /// IDs to try: `0-253`, `1-8`, `1,3,5` [default: the config's eight IDs with --config,
    /// else 0-253]. Given, every listed ID is expected: one that does not answer exits 1.
    #[arg(long, value_name = "RANGE")]
    pub ids: Option<IdList>,
    /// Daemon config whose eight servo IDs are expected (each one missing exits 1).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// `landing-gear ping`.
#[derive(Debug, Clone, clap::Args)]
pub struct PingArgs {
    /// The bus.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Bus baud rate.
    #[arg(long, default_value_t = 1_000_000, value_parser = parse::parse_baud)]
    pub baud: u32,
    /// Servo ID.
    #[arg(value_parser = parse::servo_id)]
    pub id: u8,
}

/// `landing-gear read`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReadArgs {
    /// The bus.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Bus baud rate.
    #[arg(long, default_value_t = 1_000_000, value_parser = parse::parse_baud)]
    pub baud: u32,
    /// Servo ID.
    #[arg(value_parser = parse::servo_id)]
    pub id: u8,
    /// Register name from the control table (`present_position`), its address (`36`), or
    /// `all` for the whole table.
    pub register: String,
}

/// `landing-gear write`.
#[derive(Debug, Clone, clap::Args)]
pub struct WriteArgs {
    /// The bus.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Bus baud rate.
    #[arg(long, default_value_t = 1_000_000, value_parser = parse::parse_baud)]
    pub baud: u32,
    /// Servo ID.
    #[arg(value_parser = parse::servo_id)]
    pub id: u8,
    /// Register name from the control table (`goal_position`) or its address (`30`).
    pub register: String,
    /// Daemon config: goal positions and angle limits are also refused outside its joint
    /// limits for this servo (`[servos] cw_limit`, `ccw_limit` of the entry with this ID).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Raw value (decimal or 0x hex), `on`/`off` for switches, or degrees for positions
    /// (`90deg`).
    #[arg(allow_hyphen_values = true)]
    pub value: String,
}

/// On or off, for `torque`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    /// Motor powered, holding its goal.
    On,
    /// Motor free.
    Off,
}

/// `landing-gear torque`.
#[derive(Debug, Clone, clap::Args)]
pub struct TorqueArgs {
    /// The bus.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Bus baud rate.
    #[arg(long, default_value_t = 1_000_000, value_parser = parse::parse_baud)]
    pub baud: u32,
    /// Switch the motors on or off.
    #[arg(value_enum)]
    pub state: OnOff,
    /// Servo IDs: `1-8`, `1,3,5`.
    #[arg(default_value = "1-8")]
    pub ids: IdList,
}

/// `landing-gear monitor`.
#[derive(Debug, Clone, clap::Args)]
pub struct MonitorArgs {
    /// The bus.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Bus baud rate.
    #[arg(long, default_value_t = 1_000_000, value_parser = parse::parse_baud)]
    pub baud: u32,
    /// Servo IDs: `1-8`, `1,3,5`.
    #[arg(long, value_name = "RANGE", default_value = "1-8")]
    pub ids: IdList,
    /// Time between refreshes, ms (10..=60000).
    #[arg(long, value_name = "N", default_value_t = 200,
          value_parser = clap::value_parser!(u64).range(10..=60_000))]
    pub interval_ms: u64,
    /// Stop after this many tables (default: until Ctrl-C).
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// Print successive tables even on a terminal (no in-place refresh).
    #[arg(long)]
    pub plain: bool,
}

/// `landing-gear eeprom`.
#[derive(Debug, Clone, clap::Args)]
pub struct EepromArgs {
    /// The bus.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Bus baud rate [default: the config's `link.baud`].
    #[arg(long, value_parser = parse::parse_baud)]
    pub baud: Option<u32>,
    /// Daemon config with the expected servo IDs, angle limits, return delay, status return
    /// level and baud rate (e.g. config/prototype.toml).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Only compare (the default).
    #[arg(long, conflicts_with = "write")]
    pub diff: bool,
    /// Write the config's values into the servos' EEPROM where they differ (needs --yes).
    #[arg(long)]
    pub write: bool,
    /// Confirm --write.
    #[arg(long)]
    pub yes: bool,
}

/// `landing-gear latency`.
#[derive(Debug, Clone, clap::Args)]
pub struct LatencyArgs {
    /// Serial device of the adapter (/dev/ttyUSB0, /dev/serial/by-id/...).
    #[arg(long, value_name = "PATH")]
    pub port: PathBuf,
    /// Set the latency timer to 1 ms (needs write access to sysfs; lasts until replug).
    #[arg(long)]
    pub fix: bool,
}

/// Runs one bench command, writing its report to `out`.
///
/// Must run inside a tokio runtime with the time and I/O drivers enabled. Errors are returned,
/// not printed; [`BenchError::exit_code`] gives the process status.
pub async fn run_bench(cmd: BenchCommand, out: &mut (dyn Write + Send)) -> Result<(), BenchError> {
    match cmd {
        BenchCommand::Ports(_) => ports::run(out),
        BenchCommand::Scan(args) => scan::run(&args, out).await,
        BenchCommand::Ping(args) => registers::ping(&args, out).await,
        BenchCommand::Read(args) => registers::read(&args, out).await,
        BenchCommand::Write(args) => registers::write(&args, out).await,
        BenchCommand::Torque(args) => registers::torque(&args, out).await,
        BenchCommand::Monitor(args) => monitor::run(&args, out).await,
        BenchCommand::Eeprom(args) => eeprom::run(&args, out).await,
        BenchCommand::Latency(args) => latency::run(&args, out),
    }
}

/// An opened bus: the master, its counters and what is known about the adapter.
struct Bus {
    master: DxlMaster<SerialStream>,
    health: Arc<LinkHealth>,
    /// The retry count the user asked for.
    retries: u8,
}

impl Bus {
    /// Opens `args.port` at `baud` with the bench's conservative timing.
    fn open(args: &BusArgs, baud: u32) -> Result<Self, BenchError> {
        let port = open_serial(&args.port, baud, true)?;
        let padding = match args.timeout_ms {
            Some(ms) if ms.is_finite() && ms >= 0.0 => Duration::from_secs_f64(ms / 1e3),
            Some(ms) => {
                return Err(BenchError::Usage(format!(
                    "--timeout-ms {ms}: expected a non-negative number of milliseconds"
                )))
            }
            None => default_padding(&port.tuning),
        };
        let health = Arc::new(LinkHealth::new());
        let cfg = MasterConfig {
            baud,
            return_delay_us: MAX_RETURN_DELAY_US,
            status_return_level: StatusReturnLevel::All,
            timeout_padding: padding,
            retries: args.retries,
            echo_cancel: args.echo_cancel,
            ..MasterConfig::default()
        };
        tracing::debug!(port = %args.port.display(), baud, ?padding, "bench bus opened");
        Ok(Self {
            master: DxlMaster::new(port.stream, cfg, health.clone()),
            health,
            retries: args.retries,
        })
    }

    /// Attempts per request with the current settings.
    fn attempts(&self) -> u32 {
        u32::from(self.master.config().retries) + 1
    }

    /// A bus error as a bench error, naming a silent servo.
    fn err(&self, e: BusError) -> BenchError {
        BenchError::from_bus(e, self.attempts())
    }

    /// Changes the retry count of the following requests.
    fn set_retries(&mut self, retries: u8) {
        let cfg = MasterConfig {
            retries,
            ..self.master.config().clone()
        };
        self.master.set_config(cfg);
    }

    /// Tells the master which instructions the addressed servo answers.
    fn set_level(&mut self, level: StatusReturnLevel) {
        let cfg = MasterConfig {
            status_return_level: level,
            ..self.master.config().clone()
        };
        self.master.set_config(cfg);
    }

    /// Switches the port and the timing model to another baud rate.
    fn set_baud(&mut self, baud: u32) -> Result<(), BenchError> {
        self.master
            .get_mut()
            .set_baud_rate(baud)
            .map_err(|e| BenchError::Usage(format!("cannot set the port to {baud} baud: {e}")))?;
        let cfg = MasterConfig {
            baud,
            ..self.master.config().clone()
        };
        self.master.set_config(cfg);
        Ok(())
    }

    /// Reads a whole register (one or two bytes).
    async fn read_reg(&mut self, id: u8, reg: &Register) -> Result<Reply<u16>, BenchError> {
        let r = if reg.width == 2 {
            self.master.read_u16(id, reg.address).await
        } else {
            self.master
                .read_u8(id, reg.address)
                .await
                .map(|r| r.map(u16::from))
        };
        r.map_err(|e| self.err(e))
    }

    /// CW and CCW Angle Limit (6-9) in one READ of four bytes. Two READs of two bytes would let a
    /// late reply to the first (a retry under load answered twice) pass as the second's: both
    /// come from the same ID with two data bytes. A four-byte read rejects such a straggler by
    /// its length.
    async fn read_angle_limits(&mut self, id: u8) -> Result<(u16, u16), BenchError> {
        const CW: Register = reg::CW_ANGLE_LIMIT;
        const CCW: Register = reg::CCW_ANGLE_LIMIT;
        const _: () = assert!(CCW.address == CW.address + CW.width && CW.width == 2);
        let r = self
            .master
            .read(id, CW.address, CW.width + CCW.width)
            .await
            .map_err(|e| self.err(e))?;
        let b = r.value.as_slice();
        match b {
            [a, b, c, d] => Ok((u16::from_le_bytes([*a, *b]), u16::from_le_bytes([*c, *d]))),
            // The master already refuses a reply of another length; kept typed all the same.
            _ => Err(self.err(BusError::Corrupt {
                id,
                what: Corruption::Length {
                    expected: 4,
                    actual: b.len(),
                },
            })),
        }
    }

    /// Writes a whole register (one or two bytes); `value` is already range-checked.
    async fn write_reg(&mut self, id: u8, reg: &Register, value: u16) -> Result<Ack, BenchError> {
        let r = if reg.width == 2 {
            self.master.write_u16(id, reg.address, value).await
        } else {
            // Single-byte registers have max <= 255, checked before.
            self.master
                .write_u8(id, reg.address, u8::try_from(value).unwrap_or(u8::MAX))
                .await
        };
        r.map_err(|e| self.err(e))
    }

    /// Which instructions servo `id` answers: its Status Return Level register, or PING only
    /// when it answers PING but not READ.
    async fn probe_level(&mut self, id: u8) -> Result<StatusReturnLevel, BenchError> {
        match self
            .master
            .read_u8(id, ax18::reg::STATUS_RETURN_LEVEL.address)
            .await
        {
            Ok(r) => Ok(StatusReturnLevel::from_u8(r.value).unwrap_or_default()),
            Err(BusError::Timeout { .. }) => match self.master.ping(id).await {
                Ok(_) => Ok(StatusReturnLevel::PingOnly),
                Err(e) => Err(self.err(e)),
            },
            Err(e) => Err(self.err(e)),
        }
    }

    /// The link counters so far.
    fn health(&self) -> HealthSnapshot {
        self.health.snapshot()
    }
}

/// Reply deadline padding for an adapter: an FTDI chip holds a short reply for up to its
/// latency timer, twice over for safety (as the official SDK's timeout does), plus 2 ms.
fn default_padding(tuning: &LinkTuning) -> Duration {
    match tuning.latency_timer_ms {
        Some(ms) => Duration::from_millis(2 * u64::from(ms) + 2),
        None => DEFAULT_PADDING,
    }
}

/// One line of bus counters for a report: `link: 12 requests, 11 replies, 1 retry, ...`.
fn health_line(h: &HealthSnapshot) -> String {
    let b = &h.bus;
    format!(
        "link: {} requests, {} replies, {} retries, {} timeouts, {} checksum failures, \
         {} bytes dropped, {} wrong-ID replies",
        b.sent, b.received, b.retries, b.timeouts, b.checksum_failures, b.dropped_bytes, b.wrong_id
    )
}

/// Writes the counters line when anything went wrong on the link (or always, with `always`).
fn report_health(out: &mut (dyn Write + Send), bus: &Bus, always: bool) -> Result<(), BenchError> {
    let h = bus.health();
    let b = &h.bus;
    if always || b.retries + b.timeouts + b.checksum_failures + b.dropped_bytes + b.wrong_id > 0 {
        writeln!(out, "{}", health_line(&h))?;
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: BenchCommand,
    }

    fn parse(args: &[&str]) -> Result<BenchCommand, clap::Error> {
        Cli::try_parse_from(std::iter::once("landing-gear").chain(args.iter().copied()))
            .map(|c| c.cmd)
    }

    #[test]
    fn command_lines_parse_with_their_defaults() {
        let BenchCommand::Scan(s) = parse(&["scan", "--port", "/dev/ttyUSB0"]).unwrap() else {
            panic!("not scan");
        };
        assert_eq!(s.baud.rates(), &[1_000_000]);
        assert_eq!(s.ids, None);
        assert_eq!(s.bus.retries, 3);
        let BenchCommand::Write(w) =
            parse(&["write", "--port", "p", "3", "goal_position", "-5"]).unwrap()
        else {
            panic!("not write");
        };
        assert_eq!((w.id, w.baud, w.value.as_str()), (3, 1_000_000, "-5"));
        let BenchCommand::Torque(t) = parse(&["torque", "--port", "p", "off"]).unwrap() else {
            panic!("not torque");
        };
        assert_eq!((t.state, t.ids), (OnOff::Off, IdList::range(1, 8)));
        assert!(parse(&["read", "--port", "p", "254", "id"]).is_err());
        assert!(parse(&["scan", "--port", "p", "--baud", "123"]).is_err());
        assert!(parse(&["eeprom", "--port", "p", "--config", "c", "--diff", "--write"]).is_err());
    }

    #[test]
    fn flattens_into_a_top_level_cli() {
        // What src/main.rs does: `landing-gear scan ...` next to the other commands.
        #[derive(Debug, clap::Subcommand)]
        enum Top {
            Land,
            #[command(flatten)]
            Bench(BenchCommand),
        }
        #[derive(Debug, Parser)]
        struct TopCli {
            #[command(subcommand)]
            cmd: Top,
        }
        let cli =
            TopCli::try_parse_from(["landing-gear", "latency", "--port", "/dev/ttyUSB0"]).unwrap();
        assert!(matches!(cli.cmd, Top::Bench(BenchCommand::Latency(_))));
        let cli = TopCli::try_parse_from(["landing-gear", "land"]).unwrap();
        assert!(matches!(cli.cmd, Top::Land));
    }

    #[test]
    fn padding_follows_the_latency_timer() {
        let t = |ms| LinkTuning {
            low_latency: crate::transport::LowLatency::NotRequested,
            latency_timer_ms: ms,
        };
        assert_eq!(default_padding(&t(Some(16))), Duration::from_millis(34));
        assert_eq!(default_padding(&t(Some(1))), Duration::from_millis(4));
        assert_eq!(default_padding(&t(None)), DEFAULT_PADDING);
    }
}
