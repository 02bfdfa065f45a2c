//! The `landing-gear` command line.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use landing_gear::controller::{AttitudeLaw, LockMode};
use landing_gear::land::{LandError, LandOptions, Wire};

/// Hardware-in-the-loop bridge for the adaptive robotic landing gear: the landing controller
/// off-board, the simulator behind a virtual serial device, and the lab's tools.
#[derive(Debug, Parser)]
#[command(name = "landing-gear", version, about, after_help = EXIT_CODES)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

/// Parses the command line; every subcommand's `--help` ends with [`EXIT_CODES`] (the bench
/// tools' too, which are declared in `bench`). A usage error exits 2, as clap does.
fn parse_cli() -> Cli {
    use clap::{CommandFactory, FromArgMatches};
    let command = Cli::command().mut_subcommands(|c| c.after_help(EXIT_CODES));
    let matches = command.get_matches();
    Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

/// The exit-code contract of every subcommand, shown by every `--help` (README, "Exit codes").
const EXIT_CODES: &str = "Exit codes (every subcommand): 0 success (land, run: locked; a \
damaged recording whose readable part was used says so on stderr); 1 the job ran and the answer \
is no (not locked, a servo not found, a difference found); 2 usage, configuration, or an input \
or output file that cannot be used (unreadable recording, unknown channel or scenario); \
3 hardware, port or system (a servo missing or faulted, EEPROM mismatch, a vanished port); \
4 tipped or body contact (land, run).";

#[derive(Debug, Subcommand)]
enum Command {
    /// Land once in the simulator (through real ptys, or `--wire memory`) and print a summary
    /// (the default command).
    Land(LandArgs),
    /// Drive the real prototype (or any pty pair) with the landing controller.
    Run(landing_gear::run::RunArgs),
    /// Serve the simulated prototype on ptys until interrupted or the scenario ends.
    Sim(landing_gear::sim::SimArgs),
    /// Plot a recording as the thesis' four panels (PNG or SVG by extension).
    Plot(landing_gear::record::PlotArgs),
    /// Export a recording to CSV, one tidy file per channel.
    Export(landing_gear::record::ExportArgs),
    /// Summarise a recording: test name, duration, channels, events, link health.
    Info(landing_gear::record::InfoArgs),
    /// Rewrite a truncated recording (killed process) into a valid file.
    Recover(landing_gear::record::RecoverArgs),
    #[command(flatten)]
    Bench(landing_gear::bench::BenchCommand),
    /// Replay a recording against the simulated servos (--against sim) or today's controller
    /// (--controller).
    Replay(landing_gear::record::ReplayArgs),
    /// Land over a grid of scenario parameters x controllers x seeds, in parallel, over the
    /// in-memory wire; results.csv and the envelope figure (`sweep merge` joins shards).
    Sweep(landing_gear::sweep::SweepArgs),
    /// Land every case of the thesis' chapters 5 and 6 (each controller, terrain and rig) over
    /// the real wire and write REPORT.md with one row per check and a figure per case; exits 0
    /// only when every row is inside its band (1 when one is outside).
    Reproduce(landing_gear::reproduce::ReproduceArgs),
}

/// Arguments of `landing-gear land`.
#[derive(Debug, Clone, clap::Args)]
struct LandArgs {
    /// Built-in scenario (flat, slope20, steps12) or a scenario file.
    #[arg(long, value_name = "NAME|FILE", default_value = "slope20")]
    scenario: String,
    /// Attitude controller.
    #[arg(long, value_enum)]
    controller: Option<ControllerArg>,
    /// What the legs hold after the lock: the present positions (the firmware's) or the last
    /// goals (default: the configuration's `[controller] lock`).
    #[arg(long, value_enum)]
    lock: Option<LockArg>,
    /// Control rate, Hz (the thesis firmware ran at 20).
    #[arg(long, value_name = "HZ")]
    rate: Option<u32>,
    /// Pace in wall-clock time (with bus timing) instead of lockstep.
    #[arg(long)]
    realtime: bool,
    /// Seed of sensor noise and faults, 0..=2^64-1.
    #[arg(long, value_name = "N", allow_hyphen_values = true,
          value_parser = landing_gear::bounds::parse_seed)]
    seed: Option<u64>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
    /// Keep landing this long after the lock (0..=60 s) to measure the drift after it.
    #[arg(long, value_name = "SECONDS", default_value = "1",
          value_parser = landing_gear::bounds::parse_after_lock)]
    after_lock: std::time::Duration,
    /// Daemon configuration (default: the scenario's `daemon_config`, else the built-in
    /// config/sim.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Use the single-link arrangement (servo bus inside the telemetry link).
    #[arg(long)]
    single_link: bool,
    /// Faults to inject on the simulated wire (see `sim --help`).
    #[arg(long, value_name = "SPEC")]
    faults: Option<String>,
    /// Record the landing to this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Operator note stored in the recording (needs --record: nothing else keeps it).
    #[arg(long, value_name = "TEXT", requires = "record")]
    note: Option<String>,
    /// After the landing, draw the four-panel figure (as `landing-gear plot`) to OUT.png|svg.
    #[arg(long, value_name = "OUT.png|svg")]
    plot: Option<PathBuf>,
    /// What connects daemon and simulator: kernel ptys, or in-memory links with the simulator
    /// a task on the daemon's one thread (same daemon, same bytes; no kernel, no thread switch).
    #[arg(long, value_enum, default_value = "ptys")]
    wire: WireArg,
    /// Plant integrator (default: the scenario's plant file, RK4 for the built-in sets).
    #[arg(long, value_enum)]
    integrator: Option<landing_gear::land::IntegratorArg>,
    /// Write the configuration's EEPROM values (angle limits) to the simulated servos where they
    /// differ, as `run --write-eeprom`; the simulator's servos start with the prototype's App. C
    /// limits, and the planar scenarios' config/sim_planar.toml has the thesis simulation's.
    #[arg(long)]
    write_eeprom: bool,
    #[command(flatten)]
    mavlink: landing_gear::mavlink_link::MavlinkArgs,
    #[command(flatten)]
    live: landing_gear::live::LiveArgs,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum WireArg {
    Ptys,
    Memory,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum LockArg {
    Present,
    Goals,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ControllerArg {
    Pd,
    Smc,
    SuperTwisting,
}

impl From<ControllerArg> for AttitudeLaw {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Pd => AttitudeLaw::Pd,
            ControllerArg::Smc => AttitudeLaw::Smc,
            ControllerArg::SuperTwisting => AttitudeLaw::SuperTwisting,
        }
    }
}

/// Environment variables that set the log filter, the first one set (and not empty) wins:
/// ours, then the Rust convention.
const LOG_FILTER_VARS: [&str; 2] = ["LANDING_GEAR_LOG", "RUST_LOG"];

/// The log filter from [`LOG_FILTER_VARS`], else `warn` (where every fault is said). A filter
/// that does not parse is said on stderr and `warn` is used: a typo must not silence the faults.
fn init_tracing() {
    let set = LOG_FILTER_VARS.iter().find_map(|var| {
        std::env::var(var)
            .ok()
            .filter(|v| !v.is_empty())
            .map(|v| (*var, v))
    });
    let filter = match set {
        None => tracing_subscriber::EnvFilter::new("warn"),
        Some((var, value)) => match tracing_subscriber::EnvFilter::try_new(&value) {
            Ok(filter) => filter,
            Err(e) => {
                let _ = writeln!(
                    std::io::stderr(),
                    "landing-gear: {var}={value:?} is not a log filter ({e}); logging at \"warn\""
                );
                tracing_subscriber::EnvFilter::new("warn")
            }
        },
    };
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

fn runtime() -> Result<tokio::runtime::Runtime, std::io::Error> {
    landing_gear::land::ports_runtime()
}

/// Exit code when the async runtime cannot be built (threads or file descriptors exhausted).
const SYSTEM_FAILURE: u8 = 3;

fn fail(msg: impl std::fmt::Display, code: u8) -> ExitCode {
    let _ = writeln!(std::io::stderr(), "landing-gear: {msg}");
    ExitCode::from(code)
}

fn land(args: LandArgs) -> ExitCode {
    let opts = LandOptions {
        scenario: args.scenario,
        controller: args.controller.map(Into::into),
        lock: args.lock.map(|l| match l {
            LockArg::Present => LockMode::Present,
            LockArg::Goals => LockMode::Goals,
        }),
        rate_hz: args.rate,
        realtime: args.realtime,
        seed: args.seed,
        config: args.config,
        single_link: args.single_link,
        faults: args.faults,
        settle_after_lock: args.after_lock,
        wire: match args.wire {
            WireArg::Ptys => Wire::Ptys,
            WireArg::Memory => Wire::Memory,
        },
        integrator: args.integrator.map(Into::into),
        write_eeprom: args.write_eeprom,
    };
    let plan = match opts.plan() {
        Ok(p) => p,
        Err(e) => return fail(e, 2),
    };
    // A bad --plot name is a usage error before the landing, not after it.
    if let Some(out) = &args.plot {
        if let Err(e) = landing_gear::record::plot::check_output(out) {
            let code = e.exit_code();
            return fail(e, code);
        }
    }
    // Over memory the simulator is a task: one thread runs it and the daemon, so a lockstep
    // hand-off is a task switch, not a wake-up of another thread.
    let rt = landing_gear::land::landing_runtime(plan.options.wire, plan.options.realtime);
    let rt = match rt {
        Ok(rt) => rt,
        Err(e) => {
            return fail(
                format_args!("starting the async runtime: {e}"),
                SYSTEM_FAILURE,
            )
        }
    };
    // --plot alone records to a temporary file and plots from it.
    let record_path = args.record.clone().or_else(|| {
        args.plot.as_ref().map(|_| {
            std::env::temp_dir().join(format!("landing-gear-land-{}.mcap", std::process::id()))
        })
    });
    let note = args.note.clone().unwrap_or_default();
    let mut mavlink = match landing_gear::mavlink_link::MavlinkLink::from_args(&args.mavlink) {
        Ok(m) => m,
        Err(e) => return fail(&e, e.exit_code()),
    };
    let mavlink_or_live = args.mavlink.mavlink.is_some() || args.live.live.is_some();
    let mut live = match landing_gear::live::LiveServer::from_args(
        &args.live,
        landing_gear::live::Feed::Daemon,
        landing_gear::land::live_setup(&plan.scenario, plan.config.kinematics),
    ) {
        Ok(l) => l,
        Err(e) => return fail(&e, e.exit_code()),
    };
    if let Some(l) = &live {
        // Always said: a lab (or a test) needs the port, also when it asked for port 0.
        let _ = writeln!(
            std::io::stderr(),
            "landing-gear: live view at ws://{}",
            l.addr()
        );
    }
    let result: Result<_, LandOrRecord> = rt.block_on(async {
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            landing_gear::signals::wait_for_stop().await;
            let _ = stop_tx.send(true);
        });
        let mut none = landing_gear::daemon::NoObserver;
        let mut none2 = landing_gear::daemon::NoObserver;
        let mut tee = landing_gear::observe::Tee {
            first: match mavlink.as_mut() {
                Some(m) => m as &mut dyn landing_gear::daemon::Observer,
                None => &mut none,
            },
            second: match live.as_mut() {
                Some(l) => l as &mut dyn landing_gear::daemon::Observer,
                None => &mut none2,
            },
        };
        let extra: Option<&mut dyn landing_gear::daemon::Observer> = if mavlink_or_live {
            Some(&mut tee)
        } else {
            None
        };
        match &record_path {
            Some(path) => {
                landing_gear::record::record_landing_with(&plan, path, &note, &stop_rx, extra)
                    .await
                    .map(|(summary, _)| summary)
                    .map_err(LandOrRecord::from)
            }
            None => landing_gear::land::land(&plan, extra, &stop_rx)
                .await
                .map_err(LandOrRecord::Land),
        }
    });
    // The daemon has stopped: the link's last messages go out before the summary.
    if let Some(m) = mavlink {
        m.finish();
    }
    let live_stats = live.map(landing_gear::live::LiveServer::finish);
    let result = result.map(|mut summary| {
        summary.live = live_stats;
        summary
    });
    if let (Some(out), Some(path), Ok(_)) = (&args.plot, &record_path, &result) {
        let plotted = landing_gear::record::run_plot_to(
            &landing_gear::record::PlotArgs {
                input: path.clone(),
                output: out.clone(),
                width: 1200,
                height: 1500,
                fsr_threshold: None,
                fsr_setpoint: None,
            },
            &mut std::io::stderr(),
        );
        if args.record.is_none() {
            let _ = std::fs::remove_file(path);
        }
        if let Err(e) = plotted {
            let code = e.exit_code();
            return fail(e, code);
        }
    }
    match result {
        Ok(summary) => {
            let text = if args.json {
                serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n"
            } else {
                summary.to_text()
            };
            let _ = std::io::stdout().write_all(text.as_bytes());
            if summary.exit_code != 0 {
                let _ = writeln!(std::io::stderr(), "landing-gear: {}", summary.verdict);
            }
            ExitCode::from(summary.exit_code)
        }
        Err(LandOrRecord::Land(e)) => {
            let code = e.exit_code();
            fail(e, code)
        }
        Err(LandOrRecord::Record(e)) => {
            let code = e.exit_code();
            fail(e, code)
        }
    }
}

/// `land` fails in the landing or, with `--record`, in the recording.
enum LandOrRecord {
    Land(LandError),
    Record(landing_gear::record::RecordError),
}

impl From<landing_gear::record::RecordLandError> for LandOrRecord {
    fn from(e: landing_gear::record::RecordLandError) -> Self {
        match e {
            landing_gear::record::RecordLandError::Land(e) => Self::Land(e),
            landing_gear::record::RecordLandError::Record(e) => Self::Record(e),
        }
    }
}

fn replay(args: landing_gear::record::ReplayArgs) -> ExitCode {
    let rt = match runtime() {
        Ok(rt) => rt,
        Err(e) => {
            return fail(
                format_args!("starting the async runtime: {e}"),
                SYSTEM_FAILURE,
            )
        }
    };
    let mut stdout = std::io::stdout();
    match rt.block_on(landing_gear::record::run_replay_to(&args, &mut stdout)) {
        // A controller regression check that finds a difference fails.
        Ok(landing_gear::record::ReplayOutcome::Controller(r)) if r.differing > 0 => {
            ExitCode::from(1)
        }
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            let code = e.exit_code();
            fail(e, code)
        }
    }
}

fn main() -> ExitCode {
    init_tracing();
    let cli = parse_cli();
    let command = cli.command.unwrap_or_else(|| {
        Command::Land(LandArgs {
            scenario: "slope20".to_owned(),
            controller: None,
            lock: None,
            rate: None,
            realtime: false,
            seed: None,
            json: false,
            after_lock: std::time::Duration::from_secs(1),
            config: None,
            single_link: false,
            faults: None,
            record: None,
            note: None,
            plot: None,
            wire: WireArg::Ptys,
            integrator: None,
            write_eeprom: false,
            mavlink: Default::default(),
            live: Default::default(),
        })
    });
    match command {
        Command::Land(args) => land(args),
        Command::Run(args) => {
            let rt = match runtime() {
                Ok(rt) => rt,
                Err(e) => {
                    return fail(
                        format_args!("starting the async runtime: {e}"),
                        SYSTEM_FAILURE,
                    )
                }
            };
            match rt.block_on(landing_gear::run::run(args)) {
                Ok(outcome) => {
                    if outcome.exit_code() != 0 {
                        let _ = writeln!(std::io::stderr(), "landing-gear: {outcome}");
                    }
                    ExitCode::from(outcome.exit_code())
                }
                Err(e) => {
                    let code = e.exit_code();
                    fail(e, code)
                }
            }
        }
        Command::Sim(args) => match landing_gear::sim::run_sim(args) {
            Ok(code) => code,
            Err(e) => {
                let code = e.exit_code();
                let _ = writeln!(std::io::stderr(), "landing-gear: {e}");
                code
            }
        },
        Command::Plot(args) => record_result(landing_gear::record::run_plot(args)),
        Command::Export(args) => record_result(landing_gear::record::run_export(args)),
        Command::Info(args) => record_result(landing_gear::record::run_info(args)),
        Command::Recover(args) => record_result(landing_gear::record::run_recover(args)),
        Command::Bench(cmd) => {
            let rt = match runtime() {
                Ok(rt) => rt,
                Err(e) => {
                    return fail(
                        format_args!("starting the async runtime: {e}"),
                        SYSTEM_FAILURE,
                    )
                }
            };
            let mut out = std::io::stdout();
            match rt.block_on(landing_gear::bench::run_bench(cmd, &mut out)) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    let code = e.exit_code();
                    fail(e, code)
                }
            }
        }
        Command::Replay(args) => replay(args),
        Command::Sweep(args) => sweep(args),
        Command::Reproduce(args) => reproduce(&args),
    }
}

fn reproduce(args: &landing_gear::reproduce::ReproduceArgs) -> ExitCode {
    match landing_gear::reproduce::run_reproduce(args) {
        Ok(report) => {
            let text = landing_gear::reproduce::summary_text(&report);
            let _ = std::io::stdout().write_all(text.as_bytes());
            if !report.all_pass() {
                let _ = writeln!(
                    std::io::stderr(),
                    "landing-gear: some cases are outside their bands (see {})",
                    report.report_path.display()
                );
            }
            ExitCode::from(report.exit_code())
        }
        Err(e) => {
            let code = e.exit_code();
            fail(e, code)
        }
    }
}

fn sweep(args: landing_gear::sweep::SweepArgs) -> ExitCode {
    use landing_gear::sweep::SweepCommand;
    let mut stdout = std::io::stdout();
    match &args.merge {
        Some(SweepCommand::Merge { dirs, out }) => match landing_gear::sweep::merge(dirs, out) {
            Ok(rows) => {
                let _ = writeln!(
                    stdout,
                    "merged {rows} rows into {}",
                    out.join("results.csv").display()
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                let code = e.exit_code();
                fail(e, code)
            }
        },
        None => match landing_gear::sweep::run_sweep(&args) {
            Ok(report) => {
                let out = args.out.clone().unwrap_or_default();
                let _ =
                    stdout.write_all(landing_gear::sweep::report_text(&report, &out).as_bytes());
                ExitCode::SUCCESS
            }
            Err(e) => {
                let code = e.exit_code();
                fail(e, code)
            }
        },
    }
}

fn record_result(r: Result<(), landing_gear::record::RecordError>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let code = e.exit_code();
            fail(e, code)
        }
    }
}
