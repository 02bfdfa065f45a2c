//! The bus master's error type.
//!
//! Two kinds of failure are kept apart, as tokio-modbus separates a Modbus exception from a
//! transport error:
//!
//! * **device errors**: the servo answered, and said no ([`BusError::Rejected`]). The link is
//!   fine; repeating the same request will usually be refused again.
//! * **transport failures**: no usable answer ([`BusError::Timeout`], [`BusError::WrongId`],
//!   [`BusError::Corrupt`], [`BusError::Echo`], [`BusError::Io`], [`BusError::Closed`],
//!   [`BusError::WriteStalled`]).
//!   Whether the servo executed the instruction is unknown.
//!
//! Hardware alarms (overload, overheating, input voltage) are neither: the instruction was carried
//! out, so they come back as data in [`Reply::alarms`](super::Reply::alarms).
//!
//! [`BusError::is_device_error`] and [`BusError::is_transport_failure`] tell the kinds apart.

use std::time::Duration;

use landing_gear_protocol::dxl::{DxlError, ErrorBits, InstructionCode};

/// What was wrong with a reply that arrived from the right servo but could not be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Corruption {
    /// A status packet arrived with a checksum that did not match its bytes.
    Checksum,
    /// The reply carried a different number of data bytes than the request asked for.
    Length {
        /// Data bytes expected.
        expected: usize,
        /// Data bytes received.
        actual: usize,
    },
}

impl std::fmt::Display for Corruption {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Checksum => f.write_str("checksum mismatch"),
            Self::Length { expected, actual } => {
                write!(f, "expected {expected} data bytes, got {actual}")
            }
        }
    }
}

/// Errors of the Dynamixel bus master.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// No acceptable reply before the deadline (after all attempts).
    #[error("servo {id}: no reply within {waited:?}")]
    Timeout {
        /// Addressed servo.
        id: u8,
        /// How long the last attempt waited.
        waited: Duration,
    },
    /// Only a reply from another servo arrived (two servos share an ID, or a late reply from a
    /// previous request).
    #[error("reply from servo {actual} while waiting for servo {expected}")]
    WrongId {
        /// Addressed servo.
        expected: u8,
        /// ID in the reply.
        actual: u8,
    },
    /// The reply from the addressed servo was unusable.
    #[error("servo {id}: corrupt reply: {what}")]
    Corrupt {
        /// Addressed servo.
        id: u8,
        /// What was wrong.
        what: Corruption,
    },
    /// The servo refused the instruction (instruction, checksum, range or angle-limit bit). A
    /// device error: the link works.
    #[error("servo {id} rejected the request: {bits}")]
    Rejected {
        /// Replying servo.
        id: u8,
        /// The full error byte (rejection bits and any alarm bits).
        bits: ErrorBits,
    },
    /// The request can never be answered at the configured Status Return Level (e.g. a READ at
    /// level 0); nothing was sent.
    #[error("servo {id}: {instruction} is not answered at Status Return Level {level}")]
    Unanswerable {
        /// Addressed servo.
        id: u8,
        /// The instruction.
        instruction: InstructionCode,
        /// The configured level.
        level: u8,
    },
    /// The only "reply" was our own request, byte for byte: the adapter echoes what it sends
    /// (a half-duplex adapter without echo suppression) and echo cancelling is off. Not
    /// retried: every attempt would come back the same.
    #[error(
        "servo {id}: the reply repeats the request byte for byte: the bus adapter echoes what \
         it sends (half duplex without echo suppression); turn echo cancelling on \
         ([bus] echo_cancel = true in the daemon config, --echo-cancel for the bench tools)"
    )]
    Echo {
        /// Addressed servo.
        id: u8,
    },
    /// The request could not be encoded (bad ID, too many parameters).
    #[error("cannot encode the request: {0}")]
    Encode(#[from] DxlError),
    /// Writing the request did not complete in time (nobody reads the other end of the link).
    #[error("writing to the bus stalled for {waited:?}")]
    WriteStalled {
        /// How long the write waited.
        waited: Duration,
    },
    /// The link reached end of file (the other side of a pty or duplex went away, an adapter was
    /// unplugged).
    #[error("bus link closed")]
    Closed,
    /// Any other I/O error from the link.
    #[error("bus I/O error: {0}")]
    Io(#[from] std::io::Error),
}

impl BusError {
    /// The servo answered and refused: the link itself is healthy.
    pub fn is_device_error(&self) -> bool {
        matches!(self, Self::Rejected { .. })
    }

    /// No usable answer: timeouts, wrong IDs, corrupt replies and I/O failures.
    pub fn is_transport_failure(&self) -> bool {
        matches!(
            self,
            Self::Timeout { .. }
                | Self::WrongId { .. }
                | Self::Corrupt { .. }
                | Self::WriteStalled { .. }
                | Self::Echo { .. }
                | Self::Closed
                | Self::Io(_)
        )
    }

    /// Worth another attempt of the same request: a lost or mangled exchange, or a servo that saw
    /// a corrupted instruction (checksum bit alone). Closed links and I/O errors are not.
    pub fn is_retryable(&self) -> bool {
        match self {
            Self::Timeout { .. } | Self::WrongId { .. } | Self::Corrupt { .. } => true,
            Self::Rejected { bits, .. } => bits.rejections().0 == ErrorBits::CHECKSUM,
            _ => false,
        }
    }

    /// The addressed servo, where the error concerns one.
    pub fn servo_id(&self) -> Option<u8> {
        match self {
            Self::Timeout { id, .. }
            | Self::Corrupt { id, .. }
            | Self::Rejected { id, .. }
            | Self::Unanswerable { id, .. }
            | Self::Echo { id } => Some(*id),
            Self::WrongId { expected, .. } => Some(*expected),
            _ => None,
        }
    }
}
