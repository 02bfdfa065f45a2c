//! `--mavlink ADDR`: tell the flight controller what the gear does, over MAVLink 2.
//!
//! The gear is a component of the helicopter's MAVLink system: system ID `--mavlink-system-id`
//! (default 1, the autopilot's usual one), component ID [`COMPONENT_ID`] = 25
//! (`MAV_COMP_ID_USER1`: common.xml has no landing-gear component, and 25..=99 is the range it
//! leaves for private components), `MAV_TYPE_ONBOARD_CONTROLLER` with `MAV_AUTOPILOT_INVALID`
//! (what common.xml asks of a component that is not a flight controller). It sends
//!
//! * HEARTBEAT, SYSTEM_TIME and EXTENDED_SYS_STATE once a second of cycle time, and SYSTEM_TIME
//!   plus EXTENDED_SYS_STATE again in the cycle the landed state changes: `IN_AIR` from the
//!   start and after a reset, `LANDING` from the first touchdown, `ON_GROUND` at the lock.
//!   SYSTEM_TIME's `time_boot_ms` is the sensor board's clock (the time base of `land`'s summary)
//!   where a sample was seen, else the cycle's host time; `time_unix_usec` is the wall clock.
//!   HEARTBEAT's `system_status` is `MAV_STATE_CRITICAL` while the legs hold on a fault,
//!   `MAV_STATE_ACTIVE` otherwise.
//! * STATUSTEXT for every daemon event (the text of the log line, cut to the 50 bytes
//!   STATUSTEXT holds; severity INFO, WARNING or ERROR as the log level).
//!
//! It accepts COMMAND_LONG `MAV_CMD_AIRFRAME_CONFIGURATION` (2520) with param1 = 0 or -1 (gear
//! ID) and param2 = 1 ("up"), addressed to its system (or 0) and component (or 0): the gear left
//! the ground, so the landing resets (touch latches, adjustments, lock cleared, as when the range
//! finder sees a lift-off). It answers COMMAND_ACK `MAV_RESULT_ACCEPTED` in the cycle the daemon
//! takes the reset; any other command addressed to it gets `MAV_RESULT_UNSUPPORTED`.
//!
//! The control cycle never waits on the link: messages go through a bounded channel
//! ([`QUEUE`] messages) to a sender thread, and a full queue drops the message and counts it
//! ([`MavlinkStats::dropped`]). A receiver thread reads commands with a short timeout.
//! Per cycle nothing is allocated: messages are fixed-size, and the status text is formatted
//! into a 50-byte buffer.

use std::fmt::Write as _;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavLandedState, MavMessage, MavModeFlag, MavResult, MavSeverity,
    MavState, MavType, MavVtolState, COMMAND_ACK_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA,
    STATUSTEXT_DATA, SYSTEM_TIME_DATA,
};
use mavlink::{Connectable, MavConnection, MavHeader, MavlinkVersion};

use crate::controller::Event;
use crate::cycle::Severity;
use crate::daemon::{CycleReport, DaemonEvent, Observer};

/// The gear's MAVLink component ID (`MAV_COMP_ID_USER1`).
pub const COMPONENT_ID: u8 = 25;
/// Messages the sender thread may have queued before new ones are dropped.
pub const QUEUE: usize = 64;
/// HEARTBEAT / SYSTEM_TIME / EXTENDED_SYS_STATE period, cycle time.
pub const STATUS_PERIOD: Duration = Duration::from_secs(1);
/// How long the receiver thread blocks before it looks at the stop flag.
const RECV_POLL: Duration = Duration::from_millis(100);
/// Serial baud rates accepted.
const BAUD_RANGE: std::ops::RangeInclusive<u32> = 1200..=4_000_000;
/// STATUSTEXT's text length (MAVLink common.xml).
const TEXT_LEN: usize = 50;

/// The `--mavlink` flags of `run` and `land`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct MavlinkArgs {
    /// Send the gear's state to a flight controller over MAVLink 2: `udpout:HOST:PORT`,
    /// `udpin:HOST:PORT` or `serial:PATH:BAUD` (e.g. `udpout:127.0.0.1:14550`). Loopback only
    /// unless --mavlink-allow-remote.
    #[arg(long, value_name = "ADDR")]
    pub mavlink: Option<String>,
    /// Allow a --mavlink UDP address that is not loopback.
    #[arg(long, requires = "mavlink")]
    pub mavlink_allow_remote: bool,
    /// MAVLink system ID of the helicopter the gear belongs to (1..=255).
    #[arg(long, value_name = "ID", default_value_t = 1, requires = "mavlink")]
    pub mavlink_system_id: u16,
}

/// Errors of `--mavlink`.
#[derive(Debug, thiserror::Error)]
pub enum MavlinkError {
    /// The address is not of a supported form.
    #[error("--mavlink {address}: {reason} (expected udpout:HOST:PORT, udpin:HOST:PORT or serial:PATH:BAUD)")]
    BadAddress {
        /// As given.
        address: String,
        /// What is wrong.
        reason: String,
    },
    /// A UDP address that is not loopback without `--mavlink-allow-remote`.
    #[error("--mavlink {address}: {ip} is not a loopback address; add --mavlink-allow-remote to send there")]
    Remote {
        /// As given.
        address: String,
        /// What it resolved to.
        ip: IpAddr,
    },
    /// `--mavlink-system-id` out of range.
    #[error("--mavlink-system-id {0}: must be 1..=255")]
    SystemId(u16),
    /// The host name did not resolve.
    #[error("--mavlink {address}: cannot resolve: {source}")]
    Resolve {
        /// As given.
        address: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The socket or serial port could not be opened.
    #[error("--mavlink {address}: cannot open: {source}")]
    Open {
        /// As given.
        address: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

impl MavlinkError {
    /// 2 for a bad address or flag, 3 for a socket or port that would not open.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Open { .. } => 3,
            _ => 2,
        }
    }
}

/// Where the link goes, after parsing and the loopback check.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// Send to this address (replies come back to the bound port).
    UdpOut(SocketAddr),
    /// Listen here and answer whoever sent last.
    UdpIn(SocketAddr),
    /// A serial port.
    Serial {
        /// Device path.
        path: String,
        /// Baud rate.
        baud: u32,
    },
}

impl Endpoint {
    /// Parses `udpout:HOST:PORT`, `udpin:HOST:PORT` or `serial:PATH:BAUD`; a UDP address must be
    /// loopback unless `allow_remote`.
    pub fn parse(address: &str, allow_remote: bool) -> Result<Self, MavlinkError> {
        let bad = |reason: &str| MavlinkError::BadAddress {
            address: address.to_owned(),
            reason: reason.to_owned(),
        };
        let (scheme, rest) = address.split_once(':').ok_or_else(|| bad("no scheme"))?;
        match scheme {
            "udpout" | "udpin" => {
                let (host, port) = rest.rsplit_once(':').ok_or_else(|| bad("no port"))?;
                let port: u16 = port
                    .parse()
                    .map_err(|_| bad("the port must be a number 1..=65535"))?;
                if port == 0 {
                    return Err(bad("the port must be a number 1..=65535"));
                }
                let host = host.trim_start_matches('[').trim_end_matches(']');
                if host.is_empty() {
                    return Err(bad("no host"));
                }
                let addr = (host, port)
                    .to_socket_addrs()
                    .map_err(|source| MavlinkError::Resolve {
                        address: address.to_owned(),
                        source,
                    })?
                    .next()
                    .ok_or_else(|| bad("the host resolved to no address"))?;
                if !allow_remote && !addr.ip().is_loopback() {
                    return Err(MavlinkError::Remote {
                        address: address.to_owned(),
                        ip: addr.ip(),
                    });
                }
                Ok(if scheme == "udpout" {
                    Self::UdpOut(addr)
                } else {
                    Self::UdpIn(addr)
                })
            }
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| bad("no baud rate"))?;
                let baud: u32 = baud
                    .parse()
                    .map_err(|_| bad("the baud rate must be a number"))?;
                if !BAUD_RANGE.contains(&baud) {
                    return Err(bad(&format!(
                        "baud {baud} outside {}..={}",
                        BAUD_RANGE.start(),
                        BAUD_RANGE.end()
                    )));
                }
                if path.is_empty() {
                    return Err(bad("no serial port path"));
                }
                Ok(Self::Serial {
                    path: path.to_owned(),
                    baud,
                })
            }
            other => Err(bad(&format!("unknown scheme {other:?}"))),
        }
    }
}

/// What the link did, for the end-of-run log line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MavlinkStats {
    /// Messages written to the socket or port.
    pub sent: u64,
    /// Messages dropped because the sender's queue was full (or the sender had stopped).
    pub dropped: u64,
    /// Writes the socket or port refused.
    pub send_errors: u64,
    /// Landing resets accepted.
    pub resets: u64,
    /// Commands answered UNSUPPORTED.
    pub refused: u64,
}

#[derive(Debug, Default)]
struct Counters {
    sent: AtomicU64,
    dropped: AtomicU64,
    send_errors: AtomicU64,
    resets: AtomicU64,
    refused: AtomicU64,
}

impl Counters {
    fn snapshot(&self) -> MavlinkStats {
        MavlinkStats {
            sent: self.sent.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            send_errors: self.send_errors.load(Ordering::Relaxed),
            resets: self.resets.load(Ordering::Relaxed),
            refused: self.refused.load(Ordering::Relaxed),
        }
    }
}

/// Queues without waiting; a full queue drops and counts.
fn offer(tx: &SyncSender<MavMessage>, counters: &Counters, msg: MavMessage) {
    crate::observe::offer_or_count(tx, &counters.dropped, msg);
}

type Conn = mavlink::Connection<MavMessage>;

/// The open link: an [`Observer`] for the daemon plus two threads.
pub struct MavlinkLink {
    tx: Option<SyncSender<MavMessage>>,
    counters: Arc<Counters>,
    reset: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    landed: MavLandedState,
    holding: bool,
    next_status: Duration,
    board_time_us: Option<u64>,
    endpoint: Endpoint,
}

impl std::fmt::Debug for MavlinkLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MavlinkLink")
            .field("endpoint", &self.endpoint)
            .field("landed", &self.landed)
            .finish_non_exhaustive()
    }
}

impl MavlinkLink {
    /// Opens the link `args` asks for; `Ok(None)` without `--mavlink`.
    pub fn from_args(args: &MavlinkArgs) -> Result<Option<Self>, MavlinkError> {
        let Some(address) = &args.mavlink else {
            return Ok(None);
        };
        let system_id = match u8::try_from(args.mavlink_system_id) {
            Ok(id) if id >= 1 => id,
            _ => return Err(MavlinkError::SystemId(args.mavlink_system_id)),
        };
        let endpoint = Endpoint::parse(address, args.mavlink_allow_remote)?;
        Self::open(address, endpoint, system_id).map(Some)
    }

    /// Opens `endpoint` (named `address` in errors) as system `system_id`.
    pub fn open(address: &str, endpoint: Endpoint, system_id: u8) -> Result<Self, MavlinkError> {
        let open_err = |source| MavlinkError::Open {
            address: address.to_owned(),
            source,
        };
        let mut conn: Conn = match &endpoint {
            Endpoint::UdpOut(dest) => {
                // Bind on the loopback interface when sending to it, so nothing off the machine
                // can reach the command receiver (the crate's own udpout binds 0.0.0.0).
                let local: SocketAddr = match (dest.ip().is_loopback(), dest) {
                    (true, SocketAddr::V4(_)) => (Ipv4Addr::LOCALHOST, 0).into(),
                    (true, SocketAddr::V6(_)) => (Ipv6Addr::LOCALHOST, 0).into(),
                    (false, SocketAddr::V4(_)) => (Ipv4Addr::UNSPECIFIED, 0).into(),
                    (false, SocketAddr::V6(_)) => (Ipv6Addr::UNSPECIFIED, 0).into(),
                };
                let socket = UdpSocket::bind(local).map_err(open_err)?;
                socket.connect(dest).map_err(open_err)?;
                mavlink::UdpConfig::from_socket(socket, mavlink::UdpMode::Udpout)
                    .map_err(open_err)?
                    .read_timeout(RECV_POLL)
                    .connect::<MavMessage>()
                    .map_err(open_err)?
            }
            Endpoint::UdpIn(at) => mavlink::UdpConfig::new(at.to_string(), mavlink::UdpMode::Udpin)
                .read_timeout(RECV_POLL)
                .connect::<MavMessage>()
                .map_err(open_err)?,
            Endpoint::Serial { path, baud } => mavlink::SerialConfig::new(path.clone(), *baud)
                .timeout(RECV_POLL)
                .connect::<MavMessage>()
                .map_err(open_err)?,
        };
        conn.set_protocol_version(MavlinkVersion::V2);
        let conn = Arc::new(conn);
        let counters = Arc::new(Counters::default());
        let reset = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = sync_channel::<MavMessage>(QUEUE);
        let sender = {
            let conn = conn.clone();
            let counters = counters.clone();
            std::thread::Builder::new()
                .name("mavlink-tx".into())
                .spawn(move || send_loop(&conn, &rx, &counters, system_id))
                .map_err(open_err)?
        };
        let receiver = {
            let tx = tx.clone();
            let counters = counters.clone();
            let reset = reset.clone();
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("mavlink-rx".into())
                .spawn(move || recv_loop(&conn, &tx, &counters, &reset, &stop, system_id))
                .map_err(open_err)?
        };
        tracing::info!(
            ?endpoint,
            system_id,
            component_id = COMPONENT_ID,
            "MAVLink link open"
        );
        Ok(Self {
            tx: Some(tx),
            counters,
            reset,
            stop,
            threads: vec![receiver, sender],
            landed: MavLandedState::MAV_LANDED_STATE_IN_AIR,
            holding: false,
            next_status: Duration::ZERO,
            board_time_us: None,
            endpoint,
        })
    }

    /// The counters so far.
    pub fn stats(&self) -> MavlinkStats {
        self.counters.snapshot()
    }

    /// The landed state last sent.
    pub fn landed_state(&self) -> MavLandedState {
        self.landed
    }

    /// Stops both threads after the queue is written out, and returns the counters (logged as
    /// a warning when messages were lost). Blocks up to [`RECV_POLL`] for the receiver: call it
    /// after the daemon stopped, never from the cycle.
    pub fn finish(mut self) -> MavlinkStats {
        self.stop.store(true, Ordering::Relaxed);
        self.tx = None;
        for t in self.threads.drain(..) {
            // The receiver holds a queue sender: it ends first, then the sender drains.
            let _ = t.join();
        }
        let stats = self.counters.snapshot();
        if stats.dropped > 0 || stats.send_errors > 0 {
            tracing::warn!(
                sent = stats.sent,
                dropped = stats.dropped,
                send_errors = stats.send_errors,
                "MAVLink: messages lost"
            );
        } else {
            tracing::info!(
                sent = stats.sent,
                resets = stats.resets,
                "MAVLink link closed"
            );
        }
        stats
    }

    fn offer(&self, msg: MavMessage) {
        if let Some(tx) = &self.tx {
            offer(tx, &self.counters, msg);
        }
    }

    fn time_boot_ms(&self, host_time: Duration) -> u32 {
        let ms = self
            .board_time_us
            .map_or(host_time.as_millis() as u64, |us| us / 1000);
        ms as u32
    }

    fn send_state(&self, host_time: Duration) {
        let unix_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        self.offer(MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: unix_us,
            time_boot_ms: self.time_boot_ms(host_time),
        }));
        self.offer(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: self.landed,
        }));
    }

    fn send_heartbeat(&self) {
        self.offer(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: if self.holding {
                MavState::MAV_STATE_CRITICAL
            } else {
                MavState::MAV_STATE_ACTIVE
            },
            mavlink_version: 3,
        }));
    }
}

impl Drop for MavlinkLink {
    fn drop(&mut self) {
        // Without finish(): the threads end on their own (receiver within RECV_POLL, sender
        // when the queue's last sender is gone); nobody waits for them.
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The landed state after `event`, from `now`.
pub fn next_landed_state(now: MavLandedState, event: &DaemonEvent) -> MavLandedState {
    match event {
        DaemonEvent::Controller(Event::Touchdown(_))
            if now == MavLandedState::MAV_LANDED_STATE_IN_AIR =>
        {
            MavLandedState::MAV_LANDED_STATE_LANDING
        }
        DaemonEvent::Controller(Event::Locked) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        DaemonEvent::Controller(Event::Reset) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        _ => now,
    }
}

impl Observer for MavlinkLink {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        if let Some(s) = report.sample {
            self.board_time_us = Some(s.time_us);
        }
        self.holding = report.holding;
        if report.host_time >= self.next_status {
            self.next_status = report.host_time + STATUS_PERIOD;
            self.send_heartbeat();
            self.send_state(report.host_time);
        }
    }

    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        if board_time_us.is_some() {
            self.board_time_us = board_time_us;
        }
        let mut text = StatusText::default();
        let _ = write!(text, "{event}");
        self.offer(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: match event.severity() {
                Severity::Info => MavSeverity::MAV_SEVERITY_INFO,
                Severity::Warn => MavSeverity::MAV_SEVERITY_WARNING,
                Severity::Error => MavSeverity::MAV_SEVERITY_ERROR,
            },
            text: text.buf.into(),
        }));
        let next = next_landed_state(self.landed, event);
        if next != self.landed {
            self.landed = next;
            self.send_state(host_time);
        }
    }

    fn take_landing_reset(&mut self) -> bool {
        if !self.reset.swap(false, Ordering::Relaxed) {
            return false;
        }
        self.counters.resets.fetch_add(1, Ordering::Relaxed);
        self.offer(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_AIRFRAME_CONFIGURATION,
            result: MavResult::MAV_RESULT_ACCEPTED,
        }));
        tracing::info!("MAVLink: landing reset asked for by the flight controller (gear up)");
        true
    }
}

/// A STATUSTEXT text: UTF-8 cut at a character boundary to 50 bytes, zero-padded.
struct StatusText {
    buf: [u8; TEXT_LEN],
    len: usize,
}

impl Default for StatusText {
    fn default() -> Self {
        Self {
            buf: [0; TEXT_LEN],
            len: 0,
        }
    }
}

impl std::fmt::Write for StatusText {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        for c in s.chars() {
            let n = c.len_utf8();
            if self.len + n > TEXT_LEN {
                // Full: the rest is cut, not an error.
                return Ok(());
            }
            c.encode_utf8(&mut self.buf[self.len..self.len + n]);
            self.len += n;
        }
        Ok(())
    }
}

fn send_loop(conn: &Conn, rx: &Receiver<MavMessage>, counters: &Counters, system_id: u8) {
    let mut header = MavHeader {
        system_id: u32::from(system_id),
        component_id: COMPONENT_ID,
        sequence: 0,
    };
    while let Ok(msg) = rx.recv() {
        match conn.send(&header, &msg) {
            Ok(_) => {
                counters.sent.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => {
                if counters.send_errors.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!("MAVLink: send failed: {e} (further failures only counted)");
                }
            }
        }
        header.sequence = header.sequence.wrapping_add(1);
    }
}

fn recv_loop(
    conn: &Conn,
    tx: &SyncSender<MavMessage>,
    counters: &Counters,
    reset: &AtomicBool,
    stop: &AtomicBool,
    system_id: u8,
) {
    while !stop.load(Ordering::Relaxed) {
        match conn.recv() {
            Ok((_, MavMessage::COMMAND_LONG(c))) => {
                let for_us = (c.target_system == 0 || c.target_system == system_id)
                    && (c.target_component == 0 || c.target_component == COMPONENT_ID);
                if !for_us {
                    continue;
                }
                let gear_up = c.command == MavCmd::MAV_CMD_AIRFRAME_CONFIGURATION
                    && (c.param1 == 0.0 || c.param1 == -1.0)
                    && c.param2 == 1.0;
                if gear_up {
                    // Acknowledged by the cycle that takes it (take_landing_reset).
                    reset.store(true, Ordering::Relaxed);
                } else {
                    counters.refused.fetch_add(1, Ordering::Relaxed);
                    offer(
                        tx,
                        counters,
                        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                            command: c.command,
                            result: MavResult::MAV_RESULT_UNSUPPORTED,
                        }),
                    );
                }
            }
            Ok(_) => {}
            Err(mavlink::error::MessageReadError::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(mavlink::error::MessageReadError::Io(_)) => {
                // A port that fails at once (unplugged) must not spin this thread.
                std::thread::sleep(RECV_POLL);
            }
            // A frame that does not parse: skip it.
            Err(_) => {}
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn loopback_only_unless_allowed() {
        assert_eq!(
            Endpoint::parse("udpout:127.0.0.1:14550", false).ok(),
            Some(Endpoint::UdpOut("127.0.0.1:14550".parse().unwrap()))
        );
        assert!(matches!(
            Endpoint::parse("udpout:192.0.2.1:14550", false),
            Err(MavlinkError::Remote { .. })
        ));
        assert!(matches!(
            Endpoint::parse("udpin:0.0.0.0:14550", false),
            Err(MavlinkError::Remote { .. })
        ));
        assert!(Endpoint::parse("udpout:192.0.2.1:14550", true).is_ok());
        for bad in [
            "udp:127.0.0.1:1",
            "udpout:127.0.0.1",
            "udpout:127.0.0.1:0",
            "udpout:127.0.0.1:70000",
            "serial:/dev/ttyUSB0:12",
            "serial::57600",
            "nothing",
        ] {
            assert!(
                matches!(
                    Endpoint::parse(bad, false),
                    Err(MavlinkError::BadAddress { .. })
                ),
                "{bad}"
            );
        }
        assert_eq!(
            Endpoint::parse("serial:/dev/ttyUSB0:57600", false).ok(),
            Some(Endpoint::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 57600
            })
        );
    }

    #[test]
    fn status_text_is_cut_at_a_char_boundary() {
        let mut t = StatusText::default();
        let _ = write!(t, "{}é", "x".repeat(49));
        assert_eq!(t.len, 49);
        assert_eq!(t.buf[49], 0);
    }

    #[test]
    fn landed_state_follows_the_landing() {
        use crate::controller::Leg;
        let mut s = MavLandedState::MAV_LANDED_STATE_IN_AIR;
        s = next_landed_state(s, &DaemonEvent::Controller(Event::Touchdown(Leg::LF)));
        assert_eq!(s, MavLandedState::MAV_LANDED_STATE_LANDING);
        s = next_landed_state(s, &DaemonEvent::Controller(Event::Touchdown(Leg::RF)));
        assert_eq!(s, MavLandedState::MAV_LANDED_STATE_LANDING);
        s = next_landed_state(s, &DaemonEvent::Controller(Event::Locked));
        assert_eq!(s, MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        s = next_landed_state(s, &DaemonEvent::Controller(Event::Reset));
        assert_eq!(s, MavLandedState::MAV_LANDED_STATE_IN_AIR);
    }
}
