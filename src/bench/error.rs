//! The bench tools' error type.

use std::path::PathBuf;
use std::time::Duration;

use crate::bus::BusError;
use crate::config::ConfigError;
use crate::transport::TransportError;

/// Everything a bench command can fail with. [`exit_code`](Self::exit_code) maps it to the
/// process exit status.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A malformed argument (ID list, baud list, value).
    #[error("{0}")]
    Usage(String),
    /// No register of the AX-18A control table has this name or address.
    #[error("unknown register `{given}`{hint}")]
    UnknownRegister {
        /// What the user typed.
        given: String,
        /// A suggestion (", did you mean ...?") or the list of names; may be empty.
        hint: String,
    },
    /// A write of a read-only register, refused before anything was sent.
    #[error("{register} is read-only; nothing was sent")]
    ReadOnly {
        /// Register name.
        register: &'static str,
    },
    /// A value outside what the register (or the servo's current settings) accepts, refused
    /// before anything was sent.
    #[error("{register} = {value} is out of range: {why} allows {min}..={max}; nothing was sent")]
    OutOfRange {
        /// Register name.
        register: &'static str,
        /// The refused value.
        value: i64,
        /// Lowest acceptable value.
        min: u16,
        /// Highest acceptable value.
        max: u16,
        /// Where the bounds come from ("the control table", "servo 1's angle limits").
        why: String,
    },
    /// A risky action asked for without its confirmation flag.
    #[error("{0}")]
    Refused(String),
    /// The daemon config given with `--config` could not be loaded.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The serial port could not be opened.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A servo stayed silent through every attempt.
    #[error(
        "servo {id} did not answer (timeout after {attempts} attempt{s} of {ms:.1} ms; \
         check its power, wiring, ID and baud rate)",
        s = if *.attempts == 1 { "" } else { "s" },
        ms = .waited.as_secs_f64() * 1e3
    )]
    Timeout {
        /// The silent servo.
        id: u8,
        /// Requests sent to it.
        attempts: u32,
        /// How long each attempt waited.
        waited: Duration,
    },
    /// Any other bus failure (corrupt or wrong-ID replies after all retries, a refusal by the
    /// servo, a closed link).
    #[error(transparent)]
    Bus(BusError),
    /// Servos answered but something was wrong with what they said (no servo found, EEPROM
    /// differs from the config, some servos of a group failed).
    #[error("{0}")]
    Check(String),
    /// Reading or writing a sysfs attribute (the FTDI latency timer) failed.
    #[error("{}: {source}{hint}", path.display())]
    Sysfs {
        /// The attribute file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
        /// What to do about it; may be empty.
        hint: &'static str,
    },
    /// The serial ports could not be listed.
    #[error("cannot list serial ports: {0}")]
    Ports(#[from] serialport::Error),
    /// Writing the report failed (closed stdout).
    #[error("writing output: {0}")]
    Output(#[from] std::io::Error),
}

impl BenchError {
    /// Process exit status, the CLI's contract: 2 for usage errors (bad arguments, refused
    /// writes, bad config); 1 when the command ran and the answer is no (a servo that does not
    /// answer, a difference found); 3 for the hardware or the port (the device cannot be
    /// opened, corrupt or echoed replies, a closed link, sysfs, the report's output).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_)
            | Self::UnknownRegister { .. }
            | Self::ReadOnly { .. }
            | Self::OutOfRange { .. }
            | Self::Refused(_)
            | Self::Config(_) => 2,
            Self::Timeout { .. } | Self::Check(_) => 1,
            Self::Transport(_)
            | Self::Bus(_)
            | Self::Sysfs { .. }
            | Self::Ports(_)
            | Self::Output(_) => 3,
        }
    }

    /// A bus error with the number of attempts the master made (`retries + 1`), so a silent
    /// servo is reported by name with how long it was waited for.
    pub fn from_bus(e: BusError, attempts: u32) -> Self {
        match e {
            BusError::Timeout { id, waited } => Self::Timeout {
                id,
                attempts,
                waited,
            },
            other => Self::Bus(other),
        }
    }
}
