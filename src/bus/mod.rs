//! Async Dynamixel Protocol 1.0 bus master.
//!
//! [`DxlMaster`] drives one half-duplex TTL bus through any `AsyncRead + AsyncWrite` link (a
//! U2D2 serial port, a pty to the simulator, the board's pass-through in the single-link
//! arrangement, an in-memory duplex in tests). The packet codec lives in the sans-IO protocol
//! crate; this module adds what needs a clock and a link:
//!
//! * per-request deadlines from the wire time of request and reply at the configured baud rate,
//!   the servos' Return Delay Time and a padding for adapter and OS latency;
//! * stale input discarded before every request (whatever is readable right now, without
//!   waiting, plus the decoder's buffer), counted as dropped bytes;
//! * bounded retries of lost or corrupt exchanges; replies from the wrong ID rejected;
//! * status error bits split into alarms (returned with the value) and rejections (errors);
//! * Status Return Level awareness (no waiting for replies that will never come);
//! * optional removal of our own request bytes echoed back by a half-duplex adapter;
//! * a transaction log tap ([`BusTap`]) and live [`LinkHealth`](crate::health::LinkHealth)
//!   counters.
//!
//! The master never flushes the link after a write: on a pty an output flush discards bytes the
//! other side has not read yet, and tokio-serial's `flush` is a blocking `tcdrain`.

mod cycle;
mod error;
mod event;
mod master;

use std::time::Duration;

use landing_gear_protocol::dxl::timing::StatusReturnLevel;
use landing_gear_protocol::dxl::ErrorBits;

pub use cycle::PositionReadout;
pub use error::{BusError, Corruption};
pub use event::{
    channel_tap, ring_tap, BusEvent, BusRing, BusRingCounters, BusSlot, BusTap, Direction,
    OwnedBusEvent, RingFull, BUS_SLOT_BYTES,
};
pub use master::DxlMaster;

use crate::config::{DaemonConfig, SERVO_COUNT};

/// AX-18A control table addresses used by the master (from the protocol crate's table).
pub mod addr {
    use landing_gear_protocol::ax18::reg;

    /// Model Number (2 bytes; AX-18A: 18).
    pub const MODEL_NUMBER: u8 = reg::MODEL_NUMBER.address;
    /// Firmware version (1 byte).
    pub const FIRMWARE_VERSION: u8 = reg::FIRMWARE_VERSION.address;
    /// ID (1 byte).
    pub const ID: u8 = reg::ID.address;
    /// Goal Position (2 bytes).
    pub const GOAL_POSITION: u8 = reg::GOAL_POSITION.address;
    /// Present Position (2 bytes).
    pub const PRESENT_POSITION: u8 = reg::PRESENT_POSITION.address;
}

/// Settings of a [`DxlMaster`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MasterConfig {
    /// Bus baud rate (bits per second, 10 bits per byte on the wire).
    pub baud: u32,
    /// The servos' Return Delay Time in µs (EEPROM 5 holds half of it).
    pub return_delay_us: u32,
    /// The servos' Status Return Level: which instructions are answered.
    pub status_return_level: StatusReturnLevel,
    /// Added to every computed deadline (adapter latency timer, OS scheduling).
    pub timeout_padding: Duration,
    /// Extra attempts after a lost or corrupt exchange.
    pub retries: u8,
    /// Remove our own request bytes when the adapter echoes them back.
    pub echo_cancel: bool,
    /// Servo IDs in servo index order (LF hip, LF knee, RF hip, ...), for the per-cycle helpers.
    pub ids: [u8; SERVO_COUNT],
}

impl MasterConfig {
    /// The master settings a daemon config implies.
    pub fn from_daemon(cfg: &DaemonConfig) -> Self {
        Self {
            baud: cfg.link.baud,
            return_delay_us: cfg.bus.return_delay_us,
            // The config validator allows 0..=2 only; fall back to the factory level regardless.
            status_return_level: StatusReturnLevel::from_u8(cfg.bus.status_return_level)
                .unwrap_or_default(),
            timeout_padding: Duration::from_micros(u64::from(cfg.bus.timeout_padding_us)),
            retries: cfg.bus.retries,
            echo_cancel: cfg.bus.echo_cancel,
            ids: cfg.servos.ids,
        }
    }
}

impl Default for MasterConfig {
    /// AX-18A factory settings at 1 Mbps, 3 ms padding, 2 retries, IDs 1..=8.
    fn default() -> Self {
        Self {
            baud: 1_000_000,
            return_delay_us: 500,
            status_return_level: StatusReturnLevel::All,
            timeout_padding: Duration::from_millis(3),
            retries: 2,
            echo_cancel: false,
            ids: [1, 2, 3, 4, 5, 6, 7, 8],
        }
    }
}

/// A successful answer: the value and any hardware alarm bits the servo reported with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reply<T> {
    /// The answer.
    pub value: T,
    /// Alarm bits (overload, overheating, input voltage) set in the status packet; empty when
    /// the servo is healthy. Rejection bits never appear here: those become
    /// [`BusError::Rejected`].
    pub alarms: ErrorBits,
}

impl<T> Reply<T> {
    /// Transforms the value, keeping the alarms.
    pub fn map<U>(self, f: impl FnOnce(T) -> U) -> Reply<U> {
        Reply {
            value: f(self.value),
            alarms: self.alarms,
        }
    }
}

/// Outcome of an instruction that may or may not be answered (writes, REG_WRITE, ACTION, RESET).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ack {
    /// The servo answered; the instruction was accepted, with these alarm bits.
    Replied {
        /// Alarm bits in the status packet.
        alarms: ErrorBits,
    },
    /// Nobody answers (broadcast, or Status Return Level below 2): sent, not confirmed.
    NoReply,
}

/// What [`DxlMaster::identify`] learns about a servo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoInfo {
    /// Model Number (AX-18A: 18, AX-12A: 12).
    pub model_number: u16,
    /// Firmware version.
    pub firmware: u8,
}
