//! `landing-gear sim`: the virtual prototype behind ptys, for any program that opens a serial port.
//!
//! Prints one `key: value` line per fact to its writer, then `ready`, and runs until SIGINT/SIGTERM
//! or the end of the scenario, then prints `end: interrupted` or `end: scenario-ended`:
//!
//! ```text
//! scenario: slope20
//! clock: realtime
//! time-scale: 1
//! bus: /dev/pts/5
//! bus-link: /tmp/lg-bus
//! telemetry: /dev/pts/6
//! ready
//! ```
//!
//! The single-link arrangement prints `single: PATH` (and `single-link: LINK`) instead of the
//! `bus`/`telemetry` lines. With `--live [ADDR]` it serves its ground truth to Foxglove
//! (`src/live/`), prints `live: ws://HOST:PORT` before `ready`, and `live-published: N` and
//! `live-dropped: N` (before the server) and `live-client-dropped: N` (for slow clients) before
//! `end:`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::Args;
use landing_gear_hil::board::{BoardError, VirtualBoard};
use landing_gear_hil::faults::{FaultConfig, FaultSpecError};
use landing_gear_hil::scenario::{Scenario, ScenarioError};
use landing_gear_hil::serve::{self, PtyLinks, ServeConfig, ServeError, ServedPort, SimExit};
use landing_gear_protocol::link::{Arrangement, Pacing};

/// How often the command looks at its stop flag and the simulator.
const SUPERVISE_PERIOD: Duration = Duration::from_millis(20);

/// `--arrangement split|single`: the protocol crate's [`Arrangement`] by its lowercase name.
fn arrangement_parser() -> impl TypedValueParser<Value = Arrangement> {
    PossibleValuesParser::new(Arrangement::ALL.map(Arrangement::as_str))
        .try_map(|name| name.parse::<Arrangement>())
}

/// Arguments of `landing-gear sim`.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// Built-in scenario (flat, slope20, steps12) or a scenario file.
    #[arg(long, value_name = "NAME|FILE", default_value = "slope20")]
    pub scenario: String,
    /// Make a symlink at PATH to the bus pty (removed on exit).
    #[arg(long, value_name = "PATH", conflicts_with = "single_link")]
    pub bus_link: Option<PathBuf>,
    /// Make a symlink at PATH to the telemetry pty (removed on exit).
    #[arg(long, value_name = "PATH", conflicts_with = "single_link")]
    pub telemetry_link: Option<PathBuf>,
    /// Single-link arrangement, with a symlink at PATH to its pty (removed on exit).
    #[arg(long, value_name = "PATH")]
    pub single_link: Option<PathBuf>,
    /// Link arrangement: split (two ptys, the Dynamixel bus and the telemetry link) or single
    /// (one pty carrying telemetry with the bus bytes passed through). Default: split, or single
    /// when --single-link is given.
    #[arg(long, value_parser = arrangement_parser())]
    pub arrangement: Option<Arrangement>,
    /// Lockstep clock: time advances only on the host's heartbeats (deterministic, as fast as the host).
    #[arg(long, conflicts_with = "realtime")]
    pub lockstep: bool,
    /// Real-time clock (the default): time follows the wall clock.
    #[arg(long)]
    pub realtime: bool,
    /// Seed for sensor noise and faults, 0..=2^64-1 (default: the scenario's [run] seed).
    #[arg(long, value_name = "N", allow_hyphen_values = true, value_parser = crate::bounds::parse_seed)]
    pub seed: Option<u64>,
    /// Faults on top of the scenario's [faults], e.g.
    /// "drop=0.01,corrupt=0.005,latency_us=200,echo,silent=3,overload=5@2s,telemetry_loss=0.1,board_flap=2s/1s,port_loss=bus@2s".
    #[arg(long, value_name = "SPEC")]
    pub faults: Option<String>,
    /// Simulated seconds per wall-clock second, 0.01..=100 (real-time clock only).
    #[arg(long, value_name = "X", default_value_t = 1.0, allow_hyphen_values = true,
          value_parser = crate::bounds::parse_time_scale)]
    pub time_scale: f64,
    /// Delay bus replies by their transfer time at --baud plus the servo's Return Delay Time, as
    /// on a real bus (real-time clock only; lockstep always answers at once).
    #[arg(long)]
    pub bus_timing: bool,
    /// Bus baud rate for bus timing: one an AX-18A can be set to (2 Mbps / (n + 1) within 3 %).
    #[arg(long, value_name = "BAUD", default_value_t = 1_000_000,
          value_parser = crate::bench::parse::parse_baud)]
    pub baud: u32,
    /// With --bus-timing: model the USB serial adapter's latency timer (FTDI, as in the U2D2),
    /// 1..=255 ms: a short reply waits until the timer expires. 16 is the Linux driver's default,
    /// 1 what `landing-gear latency --fix` sets; without it replies reach the host at once.
    #[arg(long, value_name = "MS", requires = "bus_timing",
          value_parser = clap::value_parser!(u32).range(1..=255))]
    pub usb_latency_ms: Option<u32>,
    /// Simulated seconds to run, 0..=86400 (default: the scenario's [run] duration_s; 0 = until
    /// interrupted).
    #[arg(long, value_name = "SECONDS", allow_hyphen_values = true,
          value_parser = crate::bounds::parse_duration_s)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

/// Errors of the `sim` command.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario could not be loaded (the message names file, line and field).
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The virtual board could not be built from the scenario.
    #[error(transparent)]
    Board(#[from] BoardError),
    /// The `--faults` spec is invalid.
    #[error("--faults: {0}")]
    Faults(#[from] FaultSpecError),
    /// Inconsistent arguments.
    #[error("{0}")]
    Usage(String),
    /// Serving failed (ptys, symlinks, I/O).
    #[error(transparent)]
    Serve(#[from] ServeError),
    /// The signal handlers could not be installed.
    #[error("installing the SIGINT/SIGTERM handlers: {0}")]
    Signal(#[source] std::io::Error),
    /// Printing the device paths failed.
    #[error("writing the device paths: {0}")]
    Output(#[source] std::io::Error),
    /// The simulator did not stop within its grace period after being told to.
    #[error("the simulator did not stop within {0:?}")]
    Timeout(Duration),
    /// `--live` failed (a bad address, or the server could not start).
    #[error(transparent)]
    Live(#[from] crate::live::LiveError),
}

impl SimError {
    /// The process exit code (the CLI contract): 2 for usage and configuration errors (and an
    /// unwritable stdout), 3 for the ptys, the signal handlers or a simulator that does not stop.
    pub fn exit_code(&self) -> ExitCode {
        match self {
            SimError::Scenario(_)
            | SimError::Board(_)
            | SimError::Faults(_)
            | SimError::Usage(_)
            | SimError::Output(_) => ExitCode::from(2),
            SimError::Serve(ServeError::Config(_)) => ExitCode::from(2),
            SimError::Serve(_) | SimError::Signal(_) | SimError::Timeout(_) => ExitCode::from(3),
            SimError::Live(e) => ExitCode::from(e.exit_code()),
        }
    }
}

/// Everything `sim` decided from its arguments and the scenario.
#[derive(Debug, Clone)]
pub struct SimPlan {
    /// The loaded scenario.
    pub scenario: Scenario,
    /// Link arrangement.
    pub arrangement: Arrangement,
    /// Seed for the board and the faults.
    pub seed: u64,
    /// Serving settings (pacing and time scale, bus timing, faults, end time).
    pub serve: ServeConfig,
    /// Symlinks to make.
    pub links: PtyLinks,
}

impl SimArgs {
    /// Loads the scenario and resolves the arguments into a plan (no ptys made yet).
    pub fn plan(&self) -> Result<SimPlan, SimError> {
        let scenario = Scenario::resolve(&self.scenario)?;
        let arrangement = match (self.arrangement, self.single_link.is_some()) {
            (Some(Arrangement::Split), true) => {
                return Err(SimError::Usage(
                    "--single-link needs the single arrangement".to_owned(),
                ))
            }
            (Some(Arrangement::Single), _) | (None, true) => Arrangement::Single,
            (Some(Arrangement::Split), false) | (None, false) => Arrangement::Split,
        };
        let seed = self.seed.unwrap_or(scenario.run.seed);
        let pacing = if self.lockstep {
            Pacing::Lockstep
        } else {
            if !(self.time_scale.is_finite() && self.time_scale > 0.0) {
                return Err(SimError::Usage(format!(
                    "--time-scale {} must be positive",
                    self.time_scale
                )));
            }
            Pacing::Realtime
        };
        let mut serve = ServeConfig::for_scenario(&scenario, pacing, seed);
        if pacing == Pacing::Realtime {
            serve.time_scale = self.time_scale;
        }
        if let Some(spec) = &self.faults {
            let mut faults: FaultConfig = serve.faults.clone();
            faults.apply_spec(spec)?;
            serve.fault_seed = faults.effective_seed(seed);
            serve.faults = faults;
        }
        serve.bus_timing = pacing == Pacing::Realtime && self.bus_timing;
        serve.bus_baud = self.baud;
        serve.usb_latency_ms = self.usb_latency_ms.filter(|_| serve.bus_timing);
        if self.baud == 0 {
            return Err(SimError::Usage("--baud must be positive".to_owned()));
        }
        if let Some(d) = self.duration {
            if !(d.is_finite() && d >= 0.0) {
                return Err(SimError::Usage(format!(
                    "--duration {d} must be a non-negative number of seconds"
                )));
            }
            serve.end_us = (d > 0.0).then(|| (d * 1e6).round() as u64);
        }
        let links = PtyLinks {
            bus: self.bus_link.clone(),
            telemetry: self.telemetry_link.clone(),
            single: self.single_link.clone(),
        };
        Ok(SimPlan {
            scenario,
            arrangement,
            seed,
            serve,
            links,
        })
    }
}

/// Runs `landing-gear sim`, printing the device paths to stdout, until SIGINT/SIGTERM or the end
/// of the scenario.
pub fn run_sim(args: SimArgs) -> Result<ExitCode, SimError> {
    let stop = Arc::new(AtomicBool::new(false));
    let mut ids = Vec::new();
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        ids.push(signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(SimError::Signal)?);
    }
    let result = run_sim_with(&args, &mut std::io::stdout().lock(), &stop);
    for id in ids {
        signal_hook::low_level::unregister(id);
    }
    result
}

/// [`run_sim`] with its output writer and stop flag supplied by the caller (for tests and for
/// embedding): setting `stop` ends the run as a signal would.
pub fn run_sim_with(
    args: &SimArgs,
    out: &mut dyn Write,
    stop: &AtomicBool,
) -> Result<ExitCode, SimError> {
    let plan = args.plan()?;
    // A bad --live address is a usage error before any pty is made.
    if let Some(address) = &args.live.live {
        crate::live::parse_addr(address, args.live.live_allow_remote)?;
    }
    let board = VirtualBoard::new(&plan.scenario, plan.arrangement, plan.seed)?;
    let live = crate::live::LiveServer::from_args(
        &args.live,
        crate::live::Feed::Truth,
        live_setup(&plan.scenario)?,
    )?;
    let mut sim = serve::start_pty(board, &plan.serve, &plan.links)?;

    let clock = plan.serve.pacing.as_str();
    let time_scale = (plan.serve.pacing == Pacing::Realtime).then_some(plan.serve.time_scale);
    let ports = sim.ports().clone();
    let print = |out: &mut dyn Write| -> std::io::Result<()> {
        writeln!(out, "scenario: {}", plan.scenario.name)?;
        writeln!(out, "clock: {clock}")?;
        if let Some(x) = time_scale {
            writeln!(out, "time-scale: {x}")?;
        }
        let mut port = |key: &str, p: &Option<ServedPort>| -> std::io::Result<()> {
            if let Some(p) = p {
                writeln!(out, "{key}: {}", p.path.display())?;
                if let Some(link) = &p.link {
                    writeln!(out, "{key}-link: {}", link.display())?;
                }
            }
            Ok(())
        };
        port("bus", &ports.bus)?;
        port("telemetry", &ports.telemetry)?;
        port("single", &ports.single)?;
        if let Some(l) = &live {
            writeln!(out, "live: ws://{}", l.addr())?;
        }
        writeln!(out, "ready")?;
        out.flush()
    };
    print(out).map_err(SimError::Output)?;
    tracing::info!(scenario = %plan.scenario.name, seed = plan.seed, ?ports, "simulator ready");

    let mut slip = SlipSpeed::default();
    while !stop.load(Ordering::Relaxed) && !sim.is_finished() {
        std::thread::sleep(SUPERVISE_PERIOD);
        if let Some(l) = &live {
            // One ground-truth sample per supervision pass (50 Hz of wall time): a copy taken
            // between two passes of the serving loop, handed to the publisher without waiting.
            l.offer_truth(slip.frame(&sim.truth()));
        }
    }
    sim.stop();
    let grace = Duration::from_secs(5);
    let exit = sim.wait_timeout(grace).map_err(|e| match e {
        ServeError::Timeout(d) => SimError::Timeout(d),
        other => SimError::Serve(other),
    })?;
    let how = match exit {
        SimExit::ScenarioEnded => "scenario-ended",
        SimExit::Stopped => "interrupted",
    };
    if plan.serve.bus_timing {
        // The simulator's own share of every bus transaction a client timed against it.
        let late = sim.counters().bus_reply_lateness;
        writeln!(out, "bus-reply-lateness: {late}").map_err(SimError::Output)?;
    }
    if let Some(l) = live {
        let stats = l.finish();
        writeln!(out, "live-published: {}", stats.published)
            .and_then(|()| writeln!(out, "live-dropped: {}", stats.dropped))
            .and_then(|()| writeln!(out, "live-client-dropped: {}", stats.client_dropped))
            .map_err(SimError::Output)?;
    }
    writeln!(out, "end: {how}")
        .and_then(|()| out.flush())
        .map_err(SimError::Output)?;
    Ok(ExitCode::SUCCESS)
}

/// What `sim --live` draws: the scenario plant's link lengths and body, the scenario's terrain.
fn live_setup(scenario: &Scenario) -> Result<crate::live::SceneSetup, SimError> {
    let params = scenario.plant_params()?;
    Ok(crate::live::SceneSetup {
        geometry: crate::controller::kinematics::LegGeometry {
            l1: params.legs.upper_length,
            l2: params.legs.lower_length,
            ..crate::controller::kinematics::LegGeometry::prototype()
        },
        body: crate::live::BodyShape {
            hip_offset: params.body.hip_offset,
            size: params.body.size,
        },
        terrain: Some(crate::land::terrain_view(scenario)),
        origin_xy: [scenario.initial.x, scenario.initial.y],
    })
}

/// Turns the plant's ground truth into the live view's plain [`crate::live::TruthFrame`], with
/// each foot's tangential speed while in contact from the previous sample (as the recorder
/// derives it).
#[derive(Debug, Default)]
struct SlipSpeed {
    last: Option<(f64, [[f64; 3]; 4])>,
}

impl SlipSpeed {
    fn frame(&mut self, t: &landing_gear_hil::plant::GroundTruth) -> crate::live::TruthFrame {
        let mut slip = [0.0; 4];
        if let Some((t0, feet0)) = self.last {
            let dt = t.time - t0;
            if dt > 0.0 {
                for leg in 0..4 {
                    if t.foot_in_contact[leg] {
                        let dx = t.feet_world[leg][0] - feet0[leg][0];
                        let dy = t.feet_world[leg][1] - feet0[leg][1];
                        slip[leg] = dx.hypot(dy) / dt;
                    }
                }
            }
        }
        self.last = Some((t.time, t.feet_world));
        crate::live::TruthFrame {
            record: crate::record::SimTruth {
                // The plant's own time is the board time of a simulated run; the publisher sets
                // the host time when it logs.
                stamp: crate::record::Stamp::new(0, (t.time * 1e6).round() as u64),
                com_m: t.com_position,
                vel_m_s: t.com_velocity,
                rpy_rad: [t.roll, t.pitch, t.yaw],
                feet_m: t.feet_world,
                normal_force_n: t.foot_normal_force,
                slip_m_s: slip,
                body_contact: t.body_contact,
                rope_tension_n: t.rope_tension,
            },
            body_m: t.body_position,
            joint_rad: t.joint_angles,
        }
    }
}
