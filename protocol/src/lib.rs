//! Sans-IO wire codecs for the adaptive landing gear.
//!
//! Nothing in this crate performs I/O or reads a clock: decoders take bytes and yield frames,
//! encoders take frames and yield bytes. Both ends of each protocol live here so that the host
//! daemon and the simulator share one codec:
//!
//! * [`dxl`]: Dynamixel Protocol 1.0, master side (instructions out, status in) and servo side
//!   (instructions in, status out).
//! * [`ax18`]: the AX-18A control table as data, plus unit conversions.
//! * [`telemetry`]: the board <-> host sensor telemetry protocol (see `TELEMETRY.md`).
//! * [`link`]: the settings both ends must agree on: the link [`Arrangement`](link::Arrangement)
//!   (split / single) and the [`Pacing`](link::Pacing) of time (real time / lockstep).
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod ax18;
pub mod dxl;
pub mod link;
pub mod telemetry;
