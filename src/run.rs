//! `landing-gear run`: drive a real prototype (or any pair of ptys) with the daemon.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use landing_gear_protocol::link::{Arrangement, Pacing};

use crate::config::{ConfigError, DaemonConfig};
use crate::daemon::{
    Daemon, DaemonError, NoObserver, Observer, PortNames, StartupReport, StopReason,
};
use crate::health::LinkHealth;
use crate::telemetry_client::SingleLink;
use crate::transport::{open_serial, TransportError};

/// Arguments of `landing-gear run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Daemon configuration file.
    #[arg(long, value_name = "FILE", default_value = "config/prototype.toml")]
    pub config: PathBuf,
    /// Servo bus port (overrides `[link] bus_path`).
    #[arg(long, value_name = "PATH")]
    pub bus: Option<PathBuf>,
    /// Board telemetry port (overrides `[link] telemetry_path`).
    #[arg(long, value_name = "PATH", conflicts_with = "single_link")]
    pub telemetry: Option<PathBuf>,
    /// One port carrying telemetry and the servo bus (single-link arrangement).
    #[arg(long, value_name = "PATH")]
    pub single_link: Option<PathBuf>,
    /// Write EEPROM values (angle limits, return delay, status return level) that differ from
    /// the configuration. Without it a mismatch is only reported.
    #[arg(long)]
    pub write_eeprom: bool,
    /// Control rate override, Hz.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<u32>,
    /// Drive a simulator in lockstep (virtual time) instead of wall-clock pacing.
    #[arg(long)]
    pub lockstep: bool,
    /// Record the session to this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Operator note stored in the recording (needs --record: nothing else keeps it).
    #[arg(long, value_name = "TEXT", requires = "record")]
    pub note: Option<String>,
    #[command(flatten)]
    pub mavlink: crate::mavlink_link::MavlinkArgs,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

/// Errors of `run`.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad configuration (exit code 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad usage (exit code 2).
    #[error("{0}")]
    Usage(String),
    /// A port could not be opened.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The daemon failed.
    #[error(transparent)]
    Daemon(#[from] DaemonError),
    /// Recording failed.
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    /// `--mavlink` failed to open (exit code 2 for a bad address, 3 for the socket or port).
    #[error(transparent)]
    Mavlink(#[from] crate::mavlink_link::MavlinkError),
    /// `--live` failed to start (exit code 2 for a bad address, 3 for the server).
    #[error(transparent)]
    Live(#[from] crate::live::LiveError),
}

impl RunError {
    /// The exit code: 2 usage or configuration, 3 hardware, start-up or port.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) | Self::Usage(_) => 2,
            Self::Transport(_) | Self::Daemon(_) | Self::Record(_) => 3,
            Self::Mavlink(e) => e.exit_code(),
            Self::Live(e) => e.exit_code(),
        }
    }
}

/// How a `run` session ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunOutcome {
    /// Why the loop stopped.
    pub reason: StopReason,
    /// Locked at the end, every servo answering.
    pub locked: bool,
    /// Servos faulted at the end: (ID, why).
    pub faulted: Vec<(u8, String)>,
}

impl RunOutcome {
    /// 0 locked; 1 not locked; 3 a servo faulted at the end; 4 tipped.
    pub fn exit_code(&self) -> u8 {
        if self.reason == StopReason::Tipped {
            4
        } else if !self.faulted.is_empty() {
            3
        } else if self.locked {
            0
        } else {
            1
        }
    }
}

impl std::fmt::Display for RunOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stopped: {:?}; ", self.reason)?;
        if self.locked {
            f.write_str("locked")?;
        } else {
            f.write_str("not locked")?;
        }
        for (id, why) in &self.faulted {
            write!(f, "; servo {id} {why}")?;
        }
        Ok(())
    }
}

impl RunArgs {
    /// The configuration with command-line overrides applied.
    pub fn resolved_config(&self) -> Result<DaemonConfig, RunError> {
        let mut cfg = DaemonConfig::load(&self.config)?;
        if let Some(p) = &self.single_link {
            cfg.link.arrangement = Arrangement::Single;
            cfg.link.single_path = Some(p.clone());
        }
        if let Some(p) = &self.bus {
            cfg.link.bus_path = Some(p.clone());
        }
        if let Some(p) = &self.telemetry {
            cfg.link.telemetry_path = Some(p.clone());
        }
        if let Some(rate) = self.rate {
            if !(1..=1000).contains(&rate) {
                return Err(RunError::Usage(format!(
                    "--rate {rate}: must be 1..=1000 Hz"
                )));
            }
            cfg.cycle.rate_hz = rate;
        }
        Ok(cfg)
    }
}

fn report_startup(r: &StartupReport) {
    for (id, model, fw) in &r.servos {
        tracing::info!("servo {id}: model {model}, firmware {fw}");
    }
    for (id, name, found, expected) in &r.eeprom_mismatches {
        if r.eeprom_written {
            tracing::warn!("servo {id} {name}: was {found}, wrote {expected}");
        } else {
            tracing::warn!(
                "servo {id} {name}: {found} on the servo, {expected} in the config (use --write-eeprom to write it)"
            );
        }
    }
}

/// Runs the daemon until Ctrl-C or SIGTERM; the legs hold where they are on the way out, on
/// every path (signal, lock, error).
pub async fn run(args: RunArgs) -> Result<RunOutcome, RunError> {
    let cfg = args.resolved_config()?;
    let pacing = if args.lockstep {
        Pacing::Lockstep
    } else {
        Pacing::Realtime
    };
    let health = Arc::new(LinkHealth::new());
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        crate::signals::wait_for_stop().await;
        let _ = stop_tx.send(true);
    });
    let mut recorder = match &args.record {
        Some(path) => {
            let info = crate::record::run_test_info(
                &cfg,
                &args.config,
                args.note.as_deref().unwrap_or(""),
                pacing,
            );
            Some(crate::record::DaemonRecorder::create(
                path,
                &info,
                &cfg,
                pacing,
                crate::record::RecorderOptions::default(),
            )?)
        }
        None => None,
    };
    let mut mavlink = crate::mavlink_link::MavlinkLink::from_args(&args.mavlink)?;
    let geometry = cfg.kinematics;
    // On hardware the terrain is not known: the scene draws no ground.
    let mut live = crate::live::LiveServer::from_args(
        &args.live,
        crate::live::Feed::Daemon,
        crate::live::SceneSetup::hardware(geometry),
    )?;
    if let Some(l) = &live {
        // Said at any log level: the lab needs the address.
        let _ = writeln!(
            std::io::stderr(),
            "landing-gear: live view at ws://{}",
            l.addr()
        );
    }
    if let (Some(r), Some(l)) = (recorder.as_mut(), live.as_ref()) {
        r.watch_live(Some(l.counters()));
    }
    let driven = drive_session(
        &args,
        cfg,
        pacing,
        health,
        &stop_rx,
        Sinks {
            recorder: recorder.as_mut(),
            mavlink: mavlink.as_mut(),
            live: live.as_mut(),
        },
    )
    .await;
    // The daemon has stopped: joining the link's threads slows no cycle.
    if let Some(m) = mavlink {
        let _ = tokio::task::spawn_blocking(move || m.finish()).await;
    }
    if let Some(l) = live {
        let _ = tokio::task::spawn_blocking(move || l.finish()).await;
    }
    // Close the recording cleanly whatever happened (Ctrl-C/SIGTERM end `run` normally).
    if let Some(r) = recorder {
        let summary = r.finish()?;
        tracing::info!(path = %summary.path.display(), messages = ?summary.messages, "recording closed");
    }
    driven
}

/// Where the daemon's cycles and events go besides the log.
struct Sinks<'a> {
    recorder: Option<&'a mut crate::record::DaemonRecorder>,
    mavlink: Option<&'a mut crate::mavlink_link::MavlinkLink>,
    live: Option<&'a mut crate::live::LiveServer>,
}

async fn drive_session(
    args: &RunArgs,
    cfg: DaemonConfig,
    pacing: Pacing,
    health: Arc<LinkHealth>,
    stop_rx: &tokio::sync::watch::Receiver<bool>,
    sinks: Sinks<'_>,
) -> Result<RunOutcome, RunError> {
    match cfg.link.arrangement {
        Arrangement::Split => {
            let bus_path = cfg.link.bus_path.clone().ok_or_else(|| {
                RunError::Usage("no bus port: give --bus or [link] bus_path".into())
            })?;
            let tel_path = cfg.link.telemetry_path.clone().ok_or_else(|| {
                RunError::Usage(
                    "no telemetry port: give --telemetry or [link] telemetry_path".into(),
                )
            })?;
            let bus = open_serial(&bus_path, cfg.link.baud, cfg.link.low_latency)?;
            let tel = open_serial(&tel_path, cfg.link.telemetry_baud, cfg.link.low_latency)?;
            let mut d = Daemon::new(bus.stream, tel.stream, cfg, pacing, health)?;
            d.set_port_names(PortNames {
                bus: bus_path.display().to_string(),
                telemetry: tel_path.display().to_string(),
            });
            drive(&mut d, sinks, stop_rx, args.write_eeprom).await
        }
        Arrangement::Single => {
            let path = cfg.link.single_path.clone().ok_or_else(|| {
                RunError::Usage("no port: give --single-link or [link] single_path".into())
            })?;
            let port = open_serial(&path, cfg.link.telemetry_baud, cfg.link.low_latency)?;
            let link = SingleLink::spawn(port.stream, health.clone());
            let mut d = Daemon::new(link.bus, link.telemetry.into_inner(), cfg, pacing, health)?;
            let name = path.display().to_string();
            d.set_port_names(PortNames {
                bus: name.clone(),
                telemetry: name,
            });
            drive(&mut d, sinks, stop_rx, args.write_eeprom).await
        }
    }
}

async fn drive<B, T>(
    d: &mut Daemon<B, T>,
    sinks: Sinks<'_>,
    stop: &tokio::sync::watch::Receiver<bool>,
    write_eeprom: bool,
) -> Result<RunOutcome, RunError>
where
    B: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
    T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send,
{
    let Sinks {
        mut recorder,
        mavlink,
        live,
    } = sinks;
    if let Some(r) = recorder.as_deref_mut() {
        d.bus_mut().set_tap(r.take_bus_tap());
    }
    let report = d.start(write_eeprom).await?;
    report_startup(&report);
    if let Some(r) = recorder.as_deref_mut() {
        r.record_startup(&report);
    }
    let mut none = NoObserver;
    let mut none2 = NoObserver;
    let first: &mut dyn Observer = match recorder {
        Some(r) => r,
        None => &mut none,
    };
    let second: &mut dyn Observer = match mavlink {
        Some(m) => m,
        None => &mut none2,
    };
    let mut none3 = NoObserver;
    let third: &mut dyn Observer = match live {
        Some(l) => l,
        None => &mut none3,
    };
    let mut inner = crate::observe::Tee { first, second };
    let mut tee = crate::observe::Tee {
        first: &mut inner,
        second: third,
    };
    let observer: &mut dyn Observer = &mut tee;
    tracing::info!("running at {:?} per cycle; Ctrl-C to stop", d.period());
    let reason = d.run(observer, stop, None, None).await?;
    tracing::info!(?reason, health = %serde_json::to_string(&d.health()).unwrap_or_default(), "stopped; legs held");
    let core = d.core();
    Ok(RunOutcome {
        reason,
        locked: core.is_locked(),
        faulted: core.faulted_servos(),
    })
}
