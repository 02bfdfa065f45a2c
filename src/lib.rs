//! landing-gear: the host daemon, the off-board landing controller and the lab tooling.
//!
//! * [`controller`]: the landing controller, a pure step function of (now, measurements).
//! * the bus master, telemetry client and daemon loop (transport seam: any AsyncRead + AsyncWrite).
//! * [`record`]: MCAP recording, plotting, export and replay.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod bench;
pub mod bounds;
pub mod bus;
pub mod config;
pub mod controller;
pub mod cycle;
pub mod daemon;
pub mod health;
pub mod land;
pub mod live;
pub mod mavlink_link;
pub mod observe;
pub mod record;
pub mod reproduce;
pub mod run;
pub mod safety;
pub mod signals;
pub mod sim;
pub mod sweep;
pub mod telemetry_client;
pub mod transport;
