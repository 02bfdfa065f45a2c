//! `--live [ADDR]`: watch a test as it runs, in Foxglove (or any client of the Foxglove WebSocket
//! protocol), through the `foxglove` SDK's WebSocket server.
//!
//! From the daemon (`run`, `land`; [`Feed::Daemon`]), JSON channels with the recording's JSON
//! Schemas (`src/record/messages.rs`): `/estimate`, `/goals`, `/present` every cycle with a
//! controller output (estimate) or goals, `/events` per daemon event, and the live-only
//! `/panel` ([`Panel`]: the stage and the goals as hip-foot distances, for the layout's plots).
//! From the simulator (`sim`; [`Feed::Truth`]): `/sim/truth` (the recording's `SimTruth`).
//!
//! The 3D scene (Foxglove's protobuf schemas), both feeds: `/tf` (`foxglove.FrameTransforms`:
//! `world -> body`, then per leg `body -> thigh_XX -> shin_XX -> foot_XX` from the joint angles)
//! and `/scene` (`foxglove.SceneUpdate`: the body box, a line per leg hip-knee-foot, the
//! terrain when it is known, and a contact-force arrow per foot). From the daemon the joint
//! angles are the encoders' and the arrows the filtered FSR readings; from the simulator both
//! are ground truth (the arrows: normal force). See `scene.rs` for how the body is placed.
//!
//! The cycle never waits on the server: the observer copies what it needs into a fixed-size
//! record and offers it to a bounded queue ([`QUEUE`]); a full queue drops the record and
//! counts it ([`LiveStats::dropped`]). A publisher thread encodes and logs to the SDK's server;
//! the server and a relay in front of it ([`relay`]) run on a runtime of their own, on their own
//! threads. The relay gives each client a queue of [`CLIENT_BACKLOG`] data messages: a client
//! that falls behind has new messages dropped, counted per client and in total
//! ([`LiveStats::client_dropped`], [`LiveStats::clients`]), and reported at the default log
//! level (at most once a second per client, with the count) rather than slowing anyone. The
//! SDK itself counts nothing it drops (see [`relay`]), which is why the relay exists.

pub mod relay;
mod scene;

use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use foxglove::{Channel, Context, RawChannel, Schema};

use crate::daemon::{CycleReport, DaemonEvent, Observer};
use crate::record::schema::{array, nullable, number, object, one_of, uint};
use crate::record::{
    Estimate, Event, EventKind, Goals, Present, RecordMessage, SimTruth, Stage, Stamp,
};

pub use scene::{BodyShape, SceneSetup, StepPatch, TerrainView, PROTOTYPE_BODY};

/// The default `--live` address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Records the publisher may have queued before new ones are dropped.
pub const QUEUE: usize = 256;
pub use relay::{ClientStats, CLIENT_BACKLOG};
/// Messages the SDK queues for the relay's connection: the relay reads it as fast as it comes,
/// so this only has to absorb a burst while the relay's thread is not scheduled.
pub const SDK_BACKLOG: usize = 4096;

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
    /// The address could not be listened on (in use, not ours).
    #[error("--live {addr}: cannot listen: {source}")]
    Listen {
        /// Where.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

impl LiveError {
    /// 2 for a bad address, 3 when the server could not start (port in use).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::BadAddress { .. } | Self::Remote { .. } => 2,
            Self::Sdk(_) | Self::Thread(_) | Self::Listen { .. } => 3,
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

/// What the live view did, for the summary and the end-of-run log line.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct LiveStats {
    /// Records (cycles, events, ground-truth samples) published.
    pub published: u64,
    /// Records dropped because the publisher's queue was full (the cycle never waits).
    pub dropped: u64,
    /// Messages dropped for clients that fell behind, all clients together (each client's
    /// queue of [`CLIENT_BACKLOG`] data messages was full).
    pub client_dropped: u64,
    /// Per client (the first [`relay::CLIENT_HISTORY`] to connect): frames sent, messages
    /// dropped.
    pub clients: Vec<ClientStats>,
}

/// The live view's drop counts as the recorder reads them every cycle (two atomic loads).
#[derive(Debug, Clone)]
pub struct LiveCounters {
    counters: Arc<Counters>,
    relay: Arc<relay::RelayCounters>,
}

impl LiveCounters {
    /// Records dropped before the server (publisher queue full) so far.
    pub fn dropped(&self) -> u64 {
        self.counters.dropped.load(Ordering::Relaxed)
    }

    /// Messages dropped for slow clients so far, all clients together.
    pub fn client_dropped(&self) -> u64 {
        self.relay.dropped.load(Ordering::Relaxed)
    }
}

/// What feeds the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feed {
    /// The daemon's cycles and events (`run`, `land`): the recording's channels and `/panel`.
    Daemon,
    /// The simulator's ground truth (`sim`): `/sim/truth`.
    Truth,
}

/// One sample of the simulator's ground truth, as `sim` fills it from the plant (a plain type:
/// the live view does not depend on the simulator crate).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruthFrame {
    /// What `/sim/truth` carries (the recording's message).
    pub record: SimTruth,
    /// Body origin (box centre) in the world, m.
    pub body_m: [f64; 3],
    /// Joint angles `[hip, knee]` per leg, servo convention, rad.
    pub joint_rad: [[f64; 2]; 4],
}

/// `/panel`: what the layout plots besides the recording's channels (live only, not recorded).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Panel {
    /// Clocks of the cycle.
    #[serde(flatten)]
    pub stamp: Stamp,
    /// The controller's stage as a number, 0 flight .. 4 locked ([`Stage::ALL`] order).
    pub stage: u8,
    /// The same stage by name.
    pub stage_name: &'static str,
    /// Per leg: the goals as vertical hip-to-foot distances, m (as `/present.hip_foot_m`).
    pub goal_hip_foot_m: [f64; 4],
}

impl RecordMessage for Panel {
    const TOPIC: &'static str = "/panel";
    const SCHEMA_NAME: &'static str = "landing_gear.LivePanel";
    fn schema() -> serde_json::Value {
        object(
            "LivePanel",
            "Stage and goal hip-foot distances per cycle (live view only)",
            &[
                (
                    "host_time_ns",
                    uint(u64::MAX, "Host time, ns since the Unix epoch"),
                ),
                (
                    "board_time_us",
                    nullable(uint(u64::MAX, "Board clock, µs; null when not applicable")),
                ),
                ("stage", uint(4, "Stage, 0 flight .. 4 locked")),
                ("stage_name", one_of(&Stage::NAMES, "Stage")),
                (
                    "goal_hip_foot_m",
                    array(number("m"), 4, "Goal hip-foot distance per leg"),
                ),
            ],
        )
    }
    fn stamp(&self) -> Stamp {
        self.stamp
    }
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

// Unboxed on purpose: the queue's slots (QUEUE x ~360 B) are allocated once; a box would
// allocate per record.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
enum Rec {
    Cycle(CycleRec),
    Event(Duration, Option<u64>, DaemonEvent),
    Truth(TruthFrame),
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
    relay: Arc<relay::RelayCounters>,
    publisher: Option<JoinHandle<()>>,
    server_thread: Option<JoinHandle<()>>,
    stop_server: Option<tokio::sync::oneshot::Sender<()>>,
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

/// The daemon's channels.
struct DaemonChannels {
    estimate: Arc<RawChannel>,
    goals: Arc<RawChannel>,
    present: Arc<RawChannel>,
    events: Arc<RawChannel>,
    panel: Arc<RawChannel>,
}

/// The channels the publisher logs to.
struct Channels {
    daemon: Option<DaemonChannels>,
    truth: Option<Arc<RawChannel>>,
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
    /// Starts the server `args` asks for (`Ok(None)` without `--live`), fed by `feed`, with the
    /// geometry, body and terrain the 3D scene is drawn with.
    pub fn from_args(
        args: &LiveArgs,
        feed: Feed,
        setup: SceneSetup,
    ) -> Result<Option<Self>, LiveError> {
        let Some(address) = &args.live else {
            return Ok(None);
        };
        let addr = parse_addr(address, args.live_allow_remote)?;
        Self::start(addr, feed, setup).map(Some)
    }

    /// Starts the server at `addr`.
    pub fn start(addr: SocketAddr, feed: Feed, setup: SceneSetup) -> Result<Self, LiveError> {
        let ctx = Context::new();
        let daemon = match feed {
            Feed::Daemon => Some(DaemonChannels {
                estimate: json_channel::<Estimate>(&ctx)?,
                goals: json_channel::<Goals>(&ctx)?,
                present: json_channel::<Present>(&ctx)?,
                events: json_channel::<Event>(&ctx)?,
                panel: json_channel::<Panel>(&ctx)?,
            }),
            Feed::Truth => None,
        };
        let truth = match feed {
            Feed::Truth => Some(json_channel::<SimTruth>(&ctx)?),
            Feed::Daemon => None,
        };
        let channels = Channels {
            daemon,
            truth,
            tf: ctx.channel_builder("/tf").build(),
            scene: ctx.channel_builder("/scene").build(),
        };
        // The SDK's server and the relay on a runtime of their own, owned by a thread of their
        // own: their tasks never run on the daemon's workers, and they stop with the thread.
        let relay_counters = Arc::new(relay::RelayCounters::default());
        let (handle_tx, handle_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server_ctx = ctx.clone();
        let served = relay_counters.clone();
        let server_thread = std::thread::Builder::new()
            .name("live-server".into())
            .spawn(move || serve(addr, &server_ctx, served, &handle_tx, stop_rx))
            .map_err(LiveError::Thread)?;
        let bound = match handle_rx.recv() {
            Ok(Ok(bound)) => bound,
            Ok(Err(e)) => {
                let _ = server_thread.join();
                return Err(e);
            }
            Err(_) => {
                let _ = server_thread.join();
                return Err(LiveError::Thread(std::io::Error::other(
                    "the server thread ended before it started",
                )));
            }
        };
        let counters = Arc::new(Counters::default());
        let (tx, rx) = sync_channel::<Rec>(QUEUE);
        let publisher = {
            let counters = counters.clone();
            std::thread::Builder::new()
                .name("live-publish".into())
                .spawn(move || publish_loop(&rx, &channels, &counters, &setup))
                .map_err(LiveError::Thread)?
        };
        tracing::info!("live view at ws://{bound}");
        Ok(Self {
            tx: Some(tx),
            counters,
            relay: relay_counters,
            publisher: Some(publisher),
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
            client_dropped: self.relay.dropped.load(Ordering::Relaxed),
            clients: self.relay.clients(),
        }
    }

    /// The drop counters, for the recorder's `/health`.
    pub fn counters(&self) -> LiveCounters {
        LiveCounters {
            counters: self.counters.clone(),
            relay: self.relay.clone(),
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
        if let Some(stop) = self.stop_server.take() {
            let _ = stop.send(());
        }
        if let Some(t) = self.server_thread.take() {
            let _ = t.join();
        }
        let stats = self.stats();
        if stats.dropped > 0 || stats.client_dropped > 0 {
            tracing::warn!(
                published = stats.published,
                dropped = stats.dropped,
                client_dropped = stats.client_dropped,
                clients = stats.clients.len(),
                "live view closed; records dropped before the server (dropped) or for slow clients (client_dropped)"
            );
        } else {
            tracing::info!(
                published = stats.published,
                dropped = 0,
                client_dropped = 0,
                clients = stats.clients.len(),
                "live view closed"
            );
        }
        stats
    }

    /// Offers one ground-truth sample (`sim`); never waits: a full queue drops and counts it.
    pub fn offer_truth(&self, truth: TruthFrame) {
        self.offer(Rec::Truth(truth));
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

    fn live_counters(&self) -> Option<LiveCounters> {
        Some(self.counters())
    }
}

/// The live-server thread: binds the relay at `addr` and the SDK's server on a loopback port,
/// says where (or why not) on `started`, and serves until `stop`; then lets the SDK close its
/// clients and gives the relay a moment to pass that on.
fn serve(
    addr: SocketAddr,
    ctx: &Arc<Context>,
    counters: Arc<relay::RelayCounters>,
    started: &std::sync::mpsc::Sender<Result<SocketAddr, LiveError>>,
    stop: tokio::sync::oneshot::Receiver<()>,
) {
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("live-io")
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let _ = started.send(Err(LiveError::Thread(e)));
            return;
        }
    };
    let listener = match rt.block_on(async { relay::bind(addr) }) {
        Ok(l) => l,
        Err(source) => {
            let _ = started.send(Err(LiveError::Listen { addr, source }));
            return;
        }
    };
    let bound = listener.local_addr().unwrap_or(addr);
    // The SDK's server listens on loopback only: the relay is the one door.
    let loopback: std::net::IpAddr = if addr.is_ipv4() {
        std::net::Ipv4Addr::LOCALHOST.into()
    } else {
        std::net::Ipv6Addr::LOCALHOST.into()
    };
    let server = match rt.block_on(
        ctx.websocket_server()
            .name("landing-gear")
            .bind(loopback.to_string(), 0)
            .message_backlog_size(SDK_BACKLOG)
            .tokio_runtime(rt.handle())
            .start(),
    ) {
        Ok(s) => s,
        Err(e) => {
            let _ = started.send(Err(LiveError::Sdk(e)));
            return;
        }
    };
    let upstream = SocketAddr::new(loopback, server.port());
    let relay_task = rt.spawn(relay::serve(listener, upstream, counters.clone()));
    let _ = started.send(Ok(bound));
    rt.block_on(async {
        let _ = stop.await;
        relay_task.abort();
        // The SDK sends its clients a close; the relay passes it on to those still reading.
        drop(server.stop());
        let deadline = tokio::time::Instant::now() + Duration::from_millis(500);
        while counters.connected.load(Ordering::Relaxed) > 0
            && tokio::time::Instant::now() < deadline
        {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    // Dropping the runtime ends what is left (a client that stopped reading).
    rt.shutdown_background();
}

fn log_json<M: RecordMessage>(ch: &RawChannel, msg: &M) {
    if ch.has_sinks() {
        if let Ok(bytes) = serde_json::to_vec(msg) {
            ch.log(&bytes);
        }
    }
}

fn publish_loop(rx: &Receiver<Rec>, ch: &Channels, counters: &Counters, setup: &SceneSetup) {
    let origin_ns = crate::record::host_time_ns_now();
    let mut last_estimate: Option<(f64, f64, [f64; 4])> = None;
    let mut last_goals: Option<[u16; 8]> = None;
    let mut stage = Stage::Flight;
    while let Ok(rec) = rx.recv() {
        match rec {
            Rec::Cycle(c) => {
                let host_ns = origin_ns + c.host_time.as_nanos() as u64;
                let stamp = Stamp {
                    host_time_ns: host_ns,
                    board_time_us: c.board_time_us,
                };
                if let Some((roll, pitch, fsr, _)) = c.estimate {
                    last_estimate = Some((roll, pitch, fsr));
                }
                last_goals = c.goals.or(last_goals);
                let pose = scene::Pose::from_encoders(setup, &c.present, last_estimate);
                if let Some(d) = &ch.daemon {
                    publish_cycle(d, &c, stamp, &pose, last_goals, stage, setup);
                }
                publish_scene(ch, &pose, host_ns, setup);
            }
            Rec::Event(host_time, board_time_us, e) => {
                let stamp = Stamp {
                    host_time_ns: origin_ns + host_time.as_nanos() as u64,
                    board_time_us,
                };
                if let DaemonEvent::Stage(s) = e {
                    stage = s;
                }
                if let Some(d) = &ch.daemon {
                    log_json(&d.events, &Event::new(stamp, event_kind(&e), e.to_string()));
                }
            }
            Rec::Truth(mut t) => {
                let host_ns = crate::record::host_time_ns_now();
                t.record.stamp.host_time_ns = host_ns;
                if let Some(truth) = &ch.truth {
                    log_json(truth, &t.record);
                }
                publish_scene(ch, &scene::Pose::from_truth(setup, &t), host_ns, setup);
            }
        }
        counters.published.fetch_add(1, Ordering::Relaxed);
    }
}

fn publish_scene(ch: &Channels, pose: &scene::Pose, host_ns: u64, setup: &SceneSetup) {
    if ch.tf.has_sinks() {
        ch.tf.log(&pose.transforms(host_ns));
    }
    if ch.scene.has_sinks() {
        ch.scene.log(&pose.scene(host_ns, setup));
    }
}

fn publish_cycle(
    d: &DaemonChannels,
    c: &CycleRec,
    stamp: Stamp,
    pose: &scene::Pose,
    goals: Option<[u16; 8]>,
    stage: Stage,
    setup: &SceneSetup,
) {
    use crate::controller::kinematics::ticks_to_angle;
    if let Some((roll, pitch, fsr, range)) = c.estimate {
        log_json(
            &d.estimate,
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
            &d.goals,
            &Goals {
                stamp,
                ticks: g,
                rad: g.map(ticks_to_angle),
            },
        );
    }
    log_json(
        &d.present,
        &Present {
            stamp,
            ticks: c.present,
            read_mask: c.read_mask,
            rad: c.present.map(ticks_to_angle),
            hip_foot_m: pose.hip_foot_m(),
        },
    );
    if let Some(g) = goals {
        let goal_pose = scene::Pose::from_encoders(setup, &g, None);
        let index = Stage::ALL.iter().position(|s| *s == stage).unwrap_or(0);
        log_json(
            &d.panel,
            &Panel {
                stamp,
                stage: index as u8,
                stage_name: Stage::NAMES[index],
                goal_hip_foot_m: goal_pose.hip_foot_m(),
            },
        );
    }
}

fn event_kind(e: &DaemonEvent) -> EventKind {
    use crate::controller::Event as C;
    match e {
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

    #[test]
    fn panel_validates_against_its_schema() {
        let p = Panel {
            stamp: Stamp::new(1, 2),
            stage: 3,
            stage_name: Stage::NAMES[3],
            goal_hip_foot_m: [0.1; 4],
        };
        let v = serde_json::to_value(p).unwrap();
        crate::record::schema::validate(&Panel::schema(), &v).unwrap();
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_waiting() {
        let counters = Counters::default();
        let (tx, _rx) = sync_channel::<u8>(2);
        for i in 0..5 {
            crate::observe::offer_or_count(&tx, &counters.dropped, i);
        }
        assert_eq!(counters.dropped.load(Ordering::Relaxed), 3);
    }
}
