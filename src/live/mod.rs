//! `--live [ADDR]`: watch a test as it runs, in Foxglove (or any client of the Foxglove WebSocket
//! protocol), through the `foxglove` SDK's WebSocket server.
//!
//! Channels (JSON, with the recording's JSON Schemas, `src/record/messages.rs`): `/estimate`,
//! `/goals`, `/present` every cycle with a controller output (estimate) or goals, `/events` per
//! daemon event. The 3D scene (Foxglove's protobuf schemas): `/tf` (`foxglove.FrameTransforms`:
//! `world -> body` from the estimated roll and pitch and the lowest foot at z = 0, then per leg
//! `body -> thigh_XX -> shin_XX -> foot_XX` from the encoders, `src/controller/kinematics.rs`)
//! and `/scene` (`foxglove.SceneUpdate`: the body box, a line per leg hip-knee-foot, the ground
//! under the feet, and the filtered FSR reading of each foot as an upward arrow).
//!
//! The cycle never waits on the server: the observer copies what it needs into a fixed-size
//! record and offers it to a bounded queue ([`QUEUE`]); a full queue drops the record and
//! counts it ([`LiveStats::dropped`]). A publisher thread encodes and logs; the SDK's server runs
//! on its own runtime, and a client that falls behind loses its oldest queued messages (the
//! SDK's per-client backlog, [`CLIENT_BACKLOG`] messages) rather than slowing anyone.

mod scene;

use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use foxglove::{Channel, Context, RawChannel, Schema};

use crate::controller::kinematics::LegGeometry;
use crate::daemon::{CycleReport, DaemonEvent, Observer};
use crate::record::{Estimate, Event, EventKind, Goals, Present, RecordMessage, Stamp};

pub use scene::{BodyShape, PROTOTYPE_BODY};

/// The default `--live` address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Records the publisher may have queued before new ones are dropped.
pub const QUEUE: usize = 256;
/// Messages the SDK queues per client before it drops that client's oldest.
pub const CLIENT_BACKLOG: usize = 1024;

/// The `--live` flags of `run`, `land` and `sim`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LiveArgs {
    /// Serve a live view (Foxglove WebSocket protocol) at ADDR (default 127.0.0.1:8765; port 0
    /// picks a free one). Loopback only unless --live-allow-remote.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Allow a --live address that is not loopback.
    #[arg(long, requires = "live")]
    pub live_allow_remote: bool,
}

/// Errors of `--live`.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Not HOST:PORT, or it does not resolve.
    #[error("--live {address}: not a HOST:PORT address ({reason})")]
    BadAddress {
        /// As given.
        address: String,
        /// What is wrong.
        reason: String,
    },
    /// Not loopback without `--live-allow-remote`.
    #[error(
        "--live {address}: {ip} is not a loopback address; add --live-allow-remote to serve there"
    )]
    Remote {
        /// As given.
        address: String,
        /// What it resolved to.
        ip: std::net::IpAddr,
    },
    /// The SDK refused (channel or server start).
    #[error("--live: {0}")]
    Sdk(#[from] foxglove::FoxgloveError),
    /// A thread could not be started.
    #[error("--live: cannot start a thread: {0}")]
    Thread(#[source] std::io::Error),
}

impl LiveError {
    /// 2 for a bad address, 3 when the server could not start (port in use).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::BadAddress { .. } | Self::Remote { .. } => 2,
            Self::Sdk(_) | Self::Thread(_) => 3,
        }
    }
}

/// Parses and checks `--live ADDR`.
pub fn parse_addr(address: &str, allow_remote: bool) -> Result<SocketAddr, LiveError> {
    let addr = address
        .to_socket_addrs()
        .map_err(|e| LiveError::BadAddress {
            address: address.to_owned(),
            reason: e.to_string(),
        })?
        .next()
        .ok_or_else(|| LiveError::BadAddress {
            address: address.to_owned(),
            reason: "resolved to no address".to_owned(),
        })?;
    if !allow_remote && !addr.ip().is_loopback() {
        return Err(LiveError::Remote {
            address: address.to_owned(),
            ip: addr.ip(),
        });
    }
    Ok(addr)
}

/// What the live view did, for the end-of-run log line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveStats {
    /// Records published.
    pub published: u64,
    /// Records dropped because the publisher's queue was full.
    pub dropped: u64,
}

/// One cycle, as the publisher needs it (fixed size: nothing allocated in the cycle).
#[derive(Debug, Clone, Copy)]
struct CycleRec {
    host_time: Duration,
    board_time_us: Option<u64>,
    estimate: Option<(f64, f64, [f64; 4], Option<f64>)>,
    goals: Option<[u16; 8]>,
    present: [u16; 8],
    read_mask: u8,
}

#[derive(Debug, Clone, Copy)]
enum Rec {
    Cycle(CycleRec),
    Event(Duration, Option<u64>, DaemonEvent),
}

#[derive(Debug, Default)]
struct Counters {
    published: AtomicU64,
    dropped: AtomicU64,
}

/// The running live view: an [`Observer`] for the daemon, a publisher thread and the server.
pub struct LiveServer {
    tx: Option<SyncSender<Rec>>,
    counters: Arc<Counters>,
    publisher: Option<JoinHandle<()>>,
    server: Option<foxglove::WebSocketServerHandle>,
    server_thread: Option<JoinHandle<()>>,
    stop_server: Option<std::sync::mpsc::Sender<()>>,
    present: [u16; 8],
    addr: SocketAddr,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

/// The channels the publisher logs to.
struct Channels {
    estimate: Arc<RawChannel>,
    goals: Arc<RawChannel>,
    present: Arc<RawChannel>,
    events: Arc<RawChannel>,
    tf: Channel<foxglove::schemas::FrameTransforms>,
    scene: Channel<foxglove::schemas::SceneUpdate>,
}

fn json_channel<M: RecordMessage>(ctx: &Arc<Context>) -> Result<Arc<RawChannel>, LiveError> {
    let schema = serde_json::to_vec(&M::schema()).unwrap_or_default();
    Ok(ctx
        .channel_builder(M::TOPIC)
        .message_encoding("json")
        .schema(Schema::new(M::SCHEMA_NAME, "jsonschema", schema))
        .build_raw()?)
}

impl LiveServer {
    /// Starts the server `args` asks for (`Ok(None)` without `--live`), with the leg geometry
    /// and body shape the 3D scene is drawn with.
    pub fn from_args(
        args: &LiveArgs,
        geometry: LegGeometry,
        body: BodyShape,
    ) -> Result<Option<Self>, LiveError> {
        let Some(address) = &args.live else {
            return Ok(None);
        };
        let addr = parse_addr(address, args.live_allow_remote)?;
        Self::start(addr, geometry, body).map(Some)
    }

    /// Starts the server at `addr`.
    pub fn start(
        addr: SocketAddr,
        geometry: LegGeometry,
        body: BodyShape,
    ) -> Result<Self, LiveError> {
        let ctx = Context::new();
        let channels = Channels {
            estimate: json_channel::<Estimate>(&ctx)?,
            goals: json_channel::<Goals>(&ctx)?,
            present: json_channel::<Present>(&ctx)?,
            events: json_channel::<Event>(&ctx)?,
            tf: ctx.channel_builder("/tf").build(),
            scene: ctx.channel_builder("/scene").build(),
        };
        // The SDK's own runtime on its own thread: the server's tasks never run on the daemon's
        // workers, and start_blocking may not be called from an async context.
        let (handle_tx, handle_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
        let server_ctx = ctx.clone();
        let server_thread = std::thread::Builder::new()
            .name("live-server".into())
            .spawn(move || {
                let started = server_ctx
                    .websocket_server()
                    .name("landing-gear")
                    .bind(addr.ip().to_string(), addr.port())
                    .message_backlog_size(CLIENT_BACKLOG)
                    .start_blocking();
                let _ = handle_tx.send(started);
                // Keep the thread (and so the runtime's owner) until told to stop.
                let _ = stop_rx.recv();
            })
            .map_err(LiveError::Thread)?;
        let server = match handle_rx.recv() {
            Ok(Ok(h)) => h,
            Ok(Err(e)) => {
                let _ = stop_tx.send(());
                let _ = server_thread.join();
                return Err(LiveError::Sdk(e));
            }
            Err(_) => {
                let _ = server_thread.join();
                return Err(LiveError::Thread(std::io::Error::other(
                    "the server thread ended before it started",
                )));
            }
        };
        let bound = SocketAddr::new(addr.ip(), server.port());
        let counters = Arc::new(Counters::default());
        let (tx, rx) = sync_channel::<Rec>(QUEUE);
        let publisher = {
            let counters = counters.clone();
            std::thread::Builder::new()
                .name("live-publish".into())
                .spawn(move || publish_loop(&rx, &channels, &counters, &geometry, &body))
                .map_err(LiveError::Thread)?
        };
        tracing::info!("live view at ws://{bound}");
        Ok(Self {
            tx: Some(tx),
            counters,
            publisher: Some(publisher),
            server: Some(server),
            server_thread: Some(server_thread),
            stop_server: Some(stop_tx),
            present: [0; 8],
            addr: bound,
        })
    }

    /// The address the server listens on (the real port when 0 was asked for).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The counters so far.
    pub fn stats(&self) -> LiveStats {
        LiveStats {
            published: self.counters.published.load(Ordering::Relaxed),
            dropped: self.counters.dropped.load(Ordering::Relaxed),
        }
    }

    /// Publishes what is queued, stops the server and returns the counters (a warning when
    /// records were dropped). Blocks until the publisher drained: call it after the daemon
    /// stopped, never from the cycle.
    pub fn finish(mut self) -> LiveStats {
        self.tx = None;
        if let Some(p) = self.publisher.take() {
            let _ = p.join();
        }
        if let Some(s) = self.server.take() {
            // The shutdown handle only waits; dropping it lets the runtime finish on its own.
            drop(s.stop());
        }
        if let Some(stop) = self.stop_server.take() {
            let _ = stop.send(());
        }
        if let Some(t) = self.server_thread.take() {
            let _ = t.join();
        }
        let stats = self.stats();
        if stats.dropped > 0 {
            tracing::warn!(
                published = stats.published,
                dropped = stats.dropped,
                "live view fell behind: records dropped"
            );
        }
        stats
    }

    fn offer(&self, rec: Rec) {
        if let Some(tx) = &self.tx {
            crate::observe::offer_or_count(tx, &self.counters.dropped, rec);
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop_server.take() {
            let _ = stop.send(());
        }
    }
}

impl Observer for LiveServer {
    fn on_cycle(&mut self, report: &CycleReport<'_>) {
        for i in 0..8 {
            if let Some(t) = report.readout.ticks(i) {
                self.present[i] = t;
            }
        }
        let estimate = report.output.map(|o| {
            (
                o.roll_rad,
                o.pitch_rad,
                o.legs.map(|l| l.fsr_filtered),
                o.range_mm_filtered,
            )
        });
        self.offer(Rec::Cycle(CycleRec {
            host_time: report.host_time,
            board_time_us: report.sample.map(|s| s.time_us),
            estimate,
            goals: report.goals.map(|g| *g.ticks()),
            present: self.present,
            read_mask: report.readout.read_mask(),
        }));
    }

    fn on_event(&mut self, host_time: Duration, board_time_us: Option<u64>, event: &DaemonEvent) {
        self.offer(Rec::Event(host_time, board_time_us, *event));
    }
}

fn log_json<M: RecordMessage>(ch: &RawChannel, msg: &M) {
    if ch.has_sinks() {
        if let Ok(bytes) = serde_json::to_vec(msg) {
            ch.log(&bytes);
        }
    }
}

fn publish_loop(
    rx: &Receiver<Rec>,
    ch: &Channels,
    counters: &Counters,
    geometry: &LegGeometry,
    body: &BodyShape,
) {
    let origin_ns = crate::record::host_time_ns_now();
    let mut last_estimate: Option<(f64, f64, [f64; 4])> = None;
    while let Ok(rec) = rx.recv() {
        match rec {
            Rec::Cycle(c) => {
                let host_ns = origin_ns + c.host_time.as_nanos() as u64;
                let stamp = Stamp {
                    host_time_ns: host_ns,
                    board_time_us: c.board_time_us,
                };
                if let Some((roll, pitch, fsr, range)) = c.estimate {
                    last_estimate = Some((roll, pitch, fsr));
                    log_json(
                        &ch.estimate,
                        &Estimate {
                            stamp,
                            roll_rad: roll,
                            pitch_rad: pitch,
                            fsr_filtered: fsr,
                            range_filtered_mm: range,
                        },
                    );
                }
                if let Some(g) = c.goals {
                    log_json(
                        &ch.goals,
                        &Goals {
                            stamp,
                            ticks: g,
                            rad: g.map(crate::controller::kinematics::ticks_to_angle),
                        },
                    );
                }
                let pose = scene::Pose::from_encoders(geometry, body, &c.present, last_estimate);
                log_json(
                    &ch.present,
                    &Present {
                        stamp,
                        ticks: c.present,
                        read_mask: c.read_mask,
                        rad: c.present.map(crate::controller::kinematics::ticks_to_angle),
                        hip_foot_m: pose.hip_foot_m(),
                    },
                );
                if ch.tf.has_sinks() {
                    ch.tf.log(&pose.transforms(host_ns));
                }
                if ch.scene.has_sinks() {
                    ch.scene.log(&pose.scene(host_ns, body));
                }
            }
            Rec::Event(host_time, board_time_us, e) => {
                let stamp = Stamp {
                    host_time_ns: origin_ns + host_time.as_nanos() as u64,
                    board_time_us,
                };
                use crate::controller::Event as C;
                let kind = match e {
                    DaemonEvent::Controller(C::Touchdown(_)) => EventKind::Touchdown,
                    DaemonEvent::Controller(C::AllDown) => EventKind::AllDown,
                    DaemonEvent::Controller(C::Locked) => EventKind::Lock,
                    DaemonEvent::Controller(C::Reset) => EventKind::Reset,
                    DaemonEvent::Stage(_) => EventKind::Stage,
                    DaemonEvent::TelemetrySilent { .. } => EventKind::TelemetrySilent,
                    DaemonEvent::TelemetryBack => EventKind::TelemetryBack,
                    DaemonEvent::ServoBack { .. } => EventKind::ServoBack,
                    DaemonEvent::HoldStarted { .. } => EventKind::Hold,
                    DaemonEvent::Resumed { .. } => EventKind::Resume,
                    DaemonEvent::Tipped { .. } => EventKind::Tipped,
                    DaemonEvent::LegSaturated { .. } => EventKind::LegSaturated,
                    DaemonEvent::Overrun { .. } => EventKind::Overrun,
                    DaemonEvent::ServoFault { .. } => EventKind::Fault,
                };
                log_json(&ch.events, &Event::new(stamp, kind, e.to_string()));
            }
        }
        counters.published.fetch_add(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_only_unless_allowed() {
        assert!(parse_addr("127.0.0.1:8765", false).is_ok());
        assert!(parse_addr("[::1]:8765", false).is_ok());
        assert!(matches!(
            parse_addr("0.0.0.0:8765", false),
            Err(LiveError::Remote { .. })
        ));
        assert!(parse_addr("0.0.0.0:8765", true).is_ok());
        assert!(matches!(
            parse_addr("nonsense", false),
            Err(LiveError::BadAddress { .. })
        ));
    }
}
