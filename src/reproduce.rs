//! `landing-gear reproduce`: every case of the thesis' chapters 5 (simulations, thrust rig) and
//! 6 (lab, pulley rig) landed through the real wire, each compared with the thesis' number.
//!
//! The cases are one table, [`CASES`]: scenario, daemon configuration, controller, rig, the
//! thesis' figure and number, where that number comes from (the text or only a figure) and
//! the band ours must fall in. Each landing is the library's [`crate::land::land_with`] (the
//! daemon's code and bytes), recorded, over the in-memory wire in virtual-time lockstep unless
//! `--wire ptys`; each case's figure is drawn from its recording by the `plot` code, in the
//! thesis' four-panel layout. A new set-up (the planar model's steps, say) is one more entry.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use landing_gear_hil::scenario::Scenario;
use rayon::prelude::*;

use crate::config::DaemonConfig;
use crate::controller::AttitudeLaw;
use crate::land::{LandError, LandOptions, LandPlan, LandSummary, Wire};
use crate::record::RecordError;

/// Default output directory: not `docs/`, which holds the committed report.
pub const DEFAULT_OUT: &str = "reproduce-out";

/// Seeds of the full run (the "seeds 1-5").
pub const FULL_SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

/// Seed of `--quick`: one landing per case.
pub const QUICK_SEED: u64 = 1;

/// Most worker threads `--jobs` accepts (each holds one landing's runtime).
pub const MAX_JOBS: usize = 64;

/// Figure size, pixels: the thesis' four panels, small enough to commit.
const FIGURE_SIZE: (u32, u32) = (720, 900);

/// Errors of `reproduce`.
#[derive(Debug, thiserror::Error)]
pub enum ReproduceError {
    /// Bad usage (exit code 2).
    #[error("{0}")]
    Usage(String),
    /// The output directory or a file in it cannot be written (exit code 2).
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A landing could not run (its own exit code).
    #[error("case {case}, seed {seed}: {source}")]
    Land {
        /// Case id.
        case: String,
        /// Seed.
        seed: u64,
        /// Why (boxed: a landing error is large and this error travels through every
        /// worker's result).
        source: Box<LandError>,
    },
    /// A recording or figure failed (its own exit code).
    #[error("case {case}: {source}")]
    Record {
        /// Case id.
        case: String,
        /// Why (boxed, as `Land`).
        source: Box<RecordError>,
    },
    /// The worker pool or a runtime could not start (exit code 3).
    #[error("workers: {0}")]
    System(String),
}

impl ReproduceError {
    /// The exit code: 2 usage or an unwritable output, else the failing layer's code.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_) | Self::Io { .. } => 2,
            Self::Land { source, .. } => source.exit_code(),
            Self::Record { source, .. } => source.exit_code(),
            Self::System(_) => 3,
        }
    }
}

/// Arguments of `landing-gear reproduce`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReproduceArgs {
    /// Directory for REPORT.md and its figures (report/<case>.png); `--out docs` regenerates
    /// the committed report.
    #[arg(long, value_name = "DIR", default_value = DEFAULT_OUT)]
    pub out: PathBuf,
    /// One seed per case (seed 1) instead of seeds 1-5.
    #[arg(long)]
    pub quick: bool,
    /// What connects daemon and simulator: in-memory links in virtual-time lockstep (fast), or
    /// kernel ptys (as `land` by default; slower, one landing at a time).
    #[arg(long, value_enum, default_value = "memory")]
    pub wire: ReproduceWire,
    /// Worker threads for memory landings (1..=64; default: the machine's cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
}

/// `--wire` of `reproduce`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReproduceWire {
    /// In-memory duplex links (`land --wire memory`).
    Memory,
    /// Kernel ptys (`land --wire ptys`).
    Ptys,
}

/// Which chapter, and so which rig and which attitude (ground truth or the IMU), a case is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chapter {
    /// Chapter 5: simulations with the thrust rig (eq. 3.55), judged on the plant's truth.
    Simulation,
    /// Chapter 6: lab tests on the pulley, judged on what the IMU measured.
    Lab,
}

/// What a check measures on one landing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Ground-truth peak |roll| from first touchdown to lock, deg.
    TruePeakRoll,
    /// Ground-truth peak |pitch| from first touchdown to lock, deg.
    TruePeakPitch,
    /// Ground-truth horizontal CoM drift from first touchdown to the end, m.
    Drift,
    /// Ground-truth lateral shift of the main body from first touchdown to the end, m: the
    /// planar model's `y_B`, which thesis 3.2 calls the position of the CoM (`r_cm = [y_B, z_B]`)
    /// and Fig. 5-9 plots as "y-CoM position" (5.4.2's "final lateral CoM displacement").
    BodyShift,
    /// Peak |roll| the daemon estimated from the IMU, deg.
    ImuPeakRoll,
    /// Lock time minus the last touchdown, s (none when it never locked).
    LockAfterLastTouchdown,
    /// Last touchdown minus the first, s.
    TouchdownSpread,
    /// The landing locked (1) or not (0).
    Locked,
    /// Nothing but the feet touched the ground (1) or the body did (0).
    NoBodyContact,
}

impl Metric {
    /// The metric's value on one landing; `None` when the landing has none (never locked).
    pub fn value(self, s: &LandSummary) -> Option<f64> {
        let first = s
            .touchdown_s
            .iter()
            .flatten()
            .copied()
            .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.min(t))));
        match self {
            Self::TruePeakRoll => Some(s.true_peak_roll_deg),
            Self::TruePeakPitch => Some(s.true_peak_pitch_deg),
            Self::Drift => Some(s.horizontal_drift_m),
            Self::BodyShift => Some(s.body_shift_m),
            Self::ImuPeakRoll => Some(s.peak_roll_deg),
            Self::LockAfterLastTouchdown => match (s.locked, s.lock_s, s.all_down_s) {
                (true, Some(lock), Some(down)) => Some(lock - down),
                _ => None,
            },
            Self::TouchdownSpread => match (first, s.all_down_s) {
                (Some(first), Some(down)) => Some(down - first),
                _ => None,
            },
            Self::Locked => Some(if s.locked { 1.0 } else { 0.0 }),
            Self::NoBodyContact => Some(if s.body_contact { 0.0 } else { 1.0 }),
        }
    }

    /// Column text.
    pub fn label(self) -> &'static str {
        match self {
            Self::TruePeakRoll => "peak roll (truth)",
            Self::TruePeakPitch => "peak pitch (truth)",
            Self::Drift => "CoM drift",
            Self::BodyShift => "CoM shift (y_B)",
            Self::ImuPeakRoll => "peak roll (IMU)",
            Self::LockAfterLastTouchdown => "lock after last touchdown",
            Self::TouchdownSpread => "first to last touchdown",
            Self::Locked => "locked",
            Self::NoBodyContact => "no body contact",
        }
    }

    fn is_flag(self) -> bool {
        matches!(self, Self::Locked | Self::NoBodyContact)
    }

    fn format(self, v: f64) -> String {
        match self {
            Self::Locked | Self::NoBodyContact => {
                if v > 0.5 {
                    "yes".to_owned()
                } else {
                    "no".to_owned()
                }
            }
            Self::Drift | Self::BodyShift => format!("{:.1} cm", v * 100.0),
            Self::LockAfterLastTouchdown | Self::TouchdownSpread => format!("{v:.2} s"),
            _ => format!("{v:.2} deg"),
        }
    }
}

/// The band a check's value must fall in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Band {
    /// `value <= max`.
    AtMost(f64),
    /// `lo <= value <= hi`.
    Between(f64, f64),
    /// A flag that must be set (locked, no body contact).
    Yes,
    /// Above the same metric of another case on the same seed (super-twisting above SMC).
    AboveCase(&'static str),
}

impl Band {
    /// How far inside the band `v` is (negative outside), against `other` for
    /// [`Band::AboveCase`].
    fn margin(self, v: f64, other: Option<f64>) -> f64 {
        match self {
            Self::AtMost(max) => max - v,
            Self::Between(lo, hi) => (v - lo).min(hi - v),
            Self::Yes => v - 0.5,
            Self::AboveCase(_) => other.map_or(f64::NEG_INFINITY, |o| v - o),
        }
    }

    fn text(self, metric: Metric) -> String {
        match self {
            Self::AtMost(max) => format!("<= {}", metric.format(max)),
            Self::Between(lo, hi) => format!("{} .. {}", metric.format(lo), metric.format(hi)),
            Self::Yes => "yes".to_owned(),
            Self::AboveCase(case) => format!("> {case} (same seed)"),
        }
    }
}

/// Where the thesis' number comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Stated in the text (the section is given).
    Text(&'static str),
    /// Shown only in a figure: the text gives no number, the band is the issue's.
    Figure(&'static str),
}

impl Source {
    fn text(self) -> String {
        match self {
            Self::Text(s) => format!("text, {s}"),
            Self::Figure(s) => format!("figure only, {s}"),
        }
    }
}

/// One thing a case is judged on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Check {
    /// What is measured.
    pub metric: Metric,
    /// The thesis' number as it states it.
    pub thesis: &'static str,
    /// Where that number is.
    pub source: Source,
    /// The band ours must fall in (issue 10).
    pub band: Band,
}

/// One set-up of the thesis: a scenario landed with one controller on one rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Case {
    /// Short id: the figure's file name and the report's first column.
    pub id: &'static str,
    /// Simulation (chapter 5) or lab (chapter 6).
    pub chapter: Chapter,
    /// The thesis' section and figure.
    pub figure: &'static str,
    /// The scenario file's name (under config/scenarios/) and its text, built in so the
    /// command runs from any directory.
    pub scenario: (&'static str, &'static str),
    /// The daemon configuration (name and text); `None` is the built-in config/sim.toml.
    pub config: Option<(&'static str, &'static str)>,
    /// Attitude law.
    pub controller: AttitudeLaw,
    /// Rig, as the report names it.
    pub rig: &'static str,
    /// What is checked.
    pub checks: &'static [Check],
    /// Why ours falls outside, when that is known (shown only when a check fails).
    pub known_cause: Option<&'static str>,
}

/// The two-legged daemon configuration the planar scenarios name as their `daemon_config`.
const PLANAR_CONFIG: Option<(&str, &str)> = Some((
    "config/sim_planar.toml",
    include_str!("../config/sim_planar.toml"),
));

macro_rules! scenario {
    ($name:literal) => {
        (
            concat!("config/scenarios/", $name, ".toml"),
            include_str!(concat!("../config/scenarios/", $name, ".toml")),
        )
    };
}

const SIM_ROLL_PITCH_DRIFT_PD: &[Check] = &[
    Check {
        metric: Metric::TruePeakRoll,
        thesis: "2 deg",
        source: Source::Text("5.5.1"),
        band: Band::AtMost(3.0),
    },
    Check {
        metric: Metric::TruePeakPitch,
        thesis: "< 1 deg",
        source: Source::Text("5.5.1"),
        band: Band::AtMost(1.5),
    },
    Check {
        metric: Metric::Drift,
        thesis: "5 cm",
        source: Source::Text("5.5.1"),
        band: Band::AtMost(0.05),
    },
];

const SIM_SMC: &[Check] = &[
    Check {
        metric: Metric::TruePeakRoll,
        thesis: "3.5 deg",
        source: Source::Text("5.7"),
        band: Band::AtMost(4.5),
    },
    Check {
        metric: Metric::TruePeakPitch,
        thesis: "< 1 deg",
        source: Source::Text("5.7"),
        band: Band::AtMost(1.5),
    },
    Check {
        metric: Metric::Drift,
        thesis: "as 5.5.1 (5 cm)",
        source: Source::Text("5.7: same parameters as 5.5.1"),
        band: Band::AtMost(0.05),
    },
];

const SIM_ST: &[Check] = &[
    Check {
        metric: Metric::TruePeakRoll,
        thesis: "above SMC",
        source: Source::Figure("5.8, Fig. 5-21"),
        band: Band::AboveCase("c5-slope-smc"),
    },
    Check {
        metric: Metric::Locked,
        thesis: "settles",
        source: Source::Figure("5.8, Fig. 5-21"),
        band: Band::Yes,
    },
    Check {
        metric: Metric::TruePeakPitch,
        thesis: "-",
        source: Source::Figure("5.8, Fig. 5-21"),
        band: Band::AtMost(1.5),
    },
    Check {
        metric: Metric::Drift,
        thesis: "-",
        source: Source::Figure("5.8, Fig. 5-21"),
        band: Band::AtMost(0.05),
    },
];

const SIM_STEPS_SLOW: &[Check] = &[
    Check {
        metric: Metric::TruePeakRoll,
        thesis: "as 5.5.1 (2 deg)",
        source: Source::Text("5.5.2: \"similar levels\""),
        band: Band::AtMost(3.0),
    },
    Check {
        metric: Metric::TruePeakPitch,
        thesis: "-",
        source: Source::Figure("5.5.2, Fig. 5-15"),
        band: Band::AtMost(1.5),
    },
    Check {
        metric: Metric::Drift,
        thesis: "-",
        source: Source::Figure("5.5.2, Fig. 5-15"),
        band: Band::AtMost(0.05),
    },
];

const SIM_STEPS_FAST: &[Check] = &[
    Check {
        metric: Metric::TruePeakRoll,
        thesis: "as 5.5.1 (2 deg)",
        source: Source::Text("5.5.2: \"similar levels\""),
        band: Band::AtMost(4.0),
    },
    Check {
        metric: Metric::NoBodyContact,
        thesis: "lands on its feet",
        source: Source::Figure("5.5.2, Fig. 5-15"),
        band: Band::Yes,
    },
];

const LAB_FLAT: &[Check] = &[
    Check {
        metric: Metric::Locked,
        thesis: "locks",
        source: Source::Text("6.4.2"),
        band: Band::Yes,
    },
    Check {
        metric: Metric::ImuPeakRoll,
        thesis: "- (\"quickly driven to their setpoints\"; band: ours)",
        source: Source::Figure("6.4.2, Fig. 6-7"),
        band: Band::AtMost(1.0),
    },
];

const LAB_SLOPE_PD: &[Check] = &[
    Check {
        metric: Metric::ImuPeakRoll,
        thesis: "about 3 deg",
        source: Source::Text("6.4.3"),
        band: Band::Between(2.0, 4.0),
    },
    Check {
        metric: Metric::LockAfterLastTouchdown,
        thesis: "around 3 s",
        source: Source::Text("6.4.3"),
        band: Band::Between(2.0, 4.0),
    },
];

const LAB_SLOPE_SMC: &[Check] = &[
    Check {
        metric: Metric::ImuPeakRoll,
        thesis: "3 deg",
        source: Source::Text("6.5.1"),
        band: Band::Between(2.0, 4.0),
    },
    Check {
        metric: Metric::LockAfterLastTouchdown,
        thesis: "3 s",
        source: Source::Text("6.5.1"),
        band: Band::Between(2.0, 4.0),
    },
];

const LAB_SLOPE_ST: &[Check] = &[
    Check {
        metric: Metric::ImuPeakRoll,
        thesis: "4 deg",
        source: Source::Text("6.5.2"),
        band: Band::Between(3.0, 5.0),
    },
    Check {
        metric: Metric::LockAfterLastTouchdown,
        thesis: "- (\"more oscillations\" before the lock)",
        source: Source::Figure("6.5.2, Fig. 6-13"),
        band: Band::Between(2.0, 4.0),
    },
];

const LAB_STEPS: &[Check] = &[
    Check {
        metric: Metric::ImuPeakRoll,
        thesis: "< 3 deg",
        source: Source::Text("6.4.4"),
        band: Band::AtMost(4.0),
    },
    Check {
        metric: Metric::TouchdownSpread,
        thesis: "around 1 s (band +-0.5 s: ours)",
        source: Source::Text("6.4.4"),
        band: Band::Between(0.5, 1.5),
    },
];

const PLANAR_STEPS: &[Check] = &[
    Check {
        metric: Metric::TruePeakRoll,
        thesis: "1.5-2 deg",
        source: Source::Text("5.4.2"),
        band: Band::Between(1.0, 2.5),
    },
    Check {
        metric: Metric::BodyShift,
        thesis: "at most 2 cm",
        source: Source::Text("5.4.2"),
        band: Band::AtMost(0.02),
    },
    Check {
        metric: Metric::Locked,
        thesis: "levels and locks",
        source: Source::Figure("5.4.2, Fig. 5-10"),
        band: Band::Yes,
    },
];

const PLANAR_SLOPE: &[Check] = &[
    Check {
        metric: Metric::TruePeakRoll,
        thesis: "better than the 4-legged model (3.5 deg)",
        source: Source::Text("5.9; 5.7 for the 4-legged SMC"),
        band: Band::AtMost(3.5),
    },
    Check {
        metric: Metric::Locked,
        thesis: "settles",
        source: Source::Figure("5.9, Fig. 5-22"),
        band: Band::Yes,
    },
];

/// Every case of chapters 5 and 6 this tree can land.
pub const CASES: &[Case] = &[
    Case {
        id: "c5-slope-pd",
        chapter: Chapter::Simulation,
        figure: "5.5.1, Fig. 5-13",
        scenario: scenario!("slope20_thrust"),
        config: None,
        controller: AttitudeLaw::Pd,
        rig: "thrust",
        checks: SIM_ROLL_PITCH_DRIFT_PD,
        known_cause: None,
    },
    Case {
        id: "c5-slope-smc",
        chapter: Chapter::Simulation,
        figure: "5.7, Fig. 5-18",
        scenario: scenario!("slope20_thrust"),
        config: None,
        controller: AttitudeLaw::Smc,
        rig: "thrust",
        checks: SIM_SMC,
        known_cause: None,
    },
    Case {
        id: "c5-slope-st",
        chapter: Chapter::Simulation,
        figure: "5.8, Fig. 5-21",
        scenario: scenario!("slope20_thrust"),
        config: None,
        controller: AttitudeLaw::SuperTwisting,
        rig: "thrust",
        checks: SIM_ST,
        known_cause: None,
    },
    Case {
        id: "c5-steps-slow",
        chapter: Chapter::Simulation,
        figure: "5.5.2 terrain at the 5.5.1 rate",
        scenario: scenario!("steps12_thrust"),
        config: None,
        controller: AttitudeLaw::Pd,
        rig: "thrust",
        checks: SIM_STEPS_SLOW,
        known_cause: Some(
            "the pitch peak is not at touchdown (under 0.5 deg until all feet are down) but when \
             the lift's fade ends (config/plant/thesis.toml `release_s` = 4 s from the first \
             contact; seed 3: -1.52 deg at 10.55 s, all down at 7.65 s): the weight moves onto \
             the legs, the loaded servos give, and the lab's stage-2 pitch gains (6.4.1) level \
             it again before the lock at 13.35 s. The fade's duration is not in the thesis. \
             The servos that give are the AX-18A's (a proportional compliance controller); the \
             thesis' simulations closed the joints with a PID (Table 5-4: KP 10, KI 14, KD 0.4). \
             With that PID in the three thrust scenarios (`[servos] joint_controller = \"pid\"`, \
             derivative on the joint rate) this row passes (1.32 deg worst) but c5-slope-st's roll \
             falls below SMC's (1.80 against 2.04 deg) and c5-slope-pd's pitch rises to 1.23 deg \
             (the thesis' text: under 1 deg), 27 of 38 either way (26 with the derivative on the \
             error: c5-slope-pd pitch 1.55 deg), so the scenarios keep the AX-18A model",
        ),
    },
    Case {
        id: "c5-steps-fast",
        chapter: Chapter::Simulation,
        figure: "5.5.2, Fig. 5-15",
        scenario: scenario!("steps12_thrust_fast"),
        config: None,
        controller: AttitudeLaw::Pd,
        rig: "thrust",
        checks: SIM_STEPS_FAST,
        known_cause: Some(
            "the daemon runs the lab's force law (App. C / 6.4.1: FSR counts, the untouched legs \
             extending at 0.04 m/s, the integral bounded at 0.08 m/s for the 0.1 m/s pulley); at \
             -0.5 m/s the touched leg cannot retract as fast as the body descends over the \
             0.12 m steps, so it pivots on it until the last foot is down. The rig adds to it: \
             eq. 3.55 keeps demanding -0.5 m/s on the ground, so the lift drops by C |zdot_d| \
             (10 N, 29 % of the weight) as the first foot stops the body; ending the demand at \
             the first contact lands it at 1.75 deg (seeds 1-5) but makes the planar 20 deg \
             slope (SMC, 5.9 gains) limit-cycle at its stroke limit and walk 0.29 m downhill, \
             so the rig keeps eq. 3.55 as written. The thesis' simulation ran Table 5-4's gains \
             on forces in newtons and eq. 5.2 on degrees; converted (attitude 1.72 (m/s)/rad, \
             force about 0.001 (m/s)/count) they tip the gear here at 20, 100 and 200 Hz",
        ),
    },
    Case {
        id: "c5-planar-step8",
        chapter: Chapter::Simulation,
        figure: "5.4.2, Fig. 5-9 set-up, 8 cm step",
        scenario: scenario!("planar_step8"),
        config: PLANAR_CONFIG,
        controller: AttitudeLaw::Pd,
        rig: "thrust (planar)",
        checks: PLANAR_STEPS,
        known_cause: Some(
            "too level, not too tilted: the right leg, down first at 2.55 s, retracts 60 mm and \
             the left extends 24 mm before the left foot touches at 3.15 s (seed 1, `land \
             --scenario config/scenarios/planar_step8.toml --wire memory`, debug log), 84 mm \
             for the 80 mm step, so the body tilts 0.72-1.06 deg (seeds 1-5). The daemon runs the lab's \
             gains (App. C / 6.4.1, force law on FSR counts); the thesis' 1.5-2 deg came from \
             Table 5-3's gains on forces in newtons with the controller at 1 kHz (6.2). Table \
             5-3's roll gains per eq. 5.2 (0.05 (m/s)/deg = 2.86 (m/s)/rad, KD 0.0057 \
             (m/s)/(rad/s), both stages in config/sim_planar.toml's [controller.pd]) with the \
             lab's force law tip this landing (seed 1: peak 91.0, 88.7, 80.2 deg at 20, 100, 200 \
             Hz); Table 5-3's force gains need newtons the daemon never sees. \
             5.4.2's words \"maintained within 1.5-2 deg\" also read as a bound, which this \
             landing meets",
        ),
    },
    Case {
        id: "c5-planar-step11",
        chapter: Chapter::Simulation,
        figure: "5.4.2, Fig. 5-9 set-up, 11 cm step",
        scenario: scenario!("planar_step11"),
        config: PLANAR_CONFIG,
        controller: AttitudeLaw::Pd,
        rig: "thrust (planar)",
        checks: PLANAR_STEPS,
        known_cause: Some(
            "the force law's 20 Hz steps: the right foot, down first, is retracted in 50 ms \
             steps that unload it every other cycle (seed 2: normal force 3.7, 4.2, 0.5, 2.8, \
             0.0, 4.7, 1.9, 5.5, 0.0 N from 2.25 s), and the body ends 1.9-2.1 cm to the side \
             (seeds 1-5). The same landing at 200 Hz (`land --scenario \
             config/scenarios/planar_step11.toml --wire memory --rate 200`) shifts the body \
             0.18-0.22 cm with peak roll 1.48 deg (seeds 1-5); thesis 6.2 says the simulations \
             ran the controller at 1 kHz, the cases here run the firmware's 20 Hz",
        ),
    },
    Case {
        id: "c5-planar-step14",
        chapter: Chapter::Simulation,
        figure: "5.4.2, Fig. 5-9 set-up, 14 cm step",
        scenario: scenario!("planar_step14"),
        config: PLANAR_CONFIG,
        controller: AttitudeLaw::Pd,
        rig: "thrust (planar)",
        checks: PLANAR_STEPS,
        known_cause: Some(
            "the stroke: the firmware's foot limits (App. C, y -0.16 .. -0.035 m) with App. C's \
             hip limit (963 ticks on LH, 61 on RH), which stops the longer Table 5-1 leg's foot \
             39 mm below the hip, leave 121 mm with the feet 0.287 m apart: the 14 cm step ends \
             at 4.7 deg (seed 1) and never locks. Thesis 4.4's limits for the Table 5-1 links \
             (foot 30 mm .. leg straight at 174.5 mm: 144.5 mm) level it (seed 1: locked, final \
             0.23 deg, CoM 1.9 cm) but it peaks at 4.76 deg: the left leg extends at App. C's \
             0.04 m/s and has about 35 of its 70 mm when it touches 0.85 s after the right. \
             Those limits are not in config/sim_planar.toml: with them the 5.9 SMC slope \
             (c5-planar-slope-smc) rolls over (54.8 deg, seed 1), where App. C's hip limit \
             holds the uphill leg at 39 mm (`cargo test --release --test planar_landing -- \
             --nocapture` prints both landings)",
        ),
    },
    Case {
        id: "c5-planar-slope-smc",
        chapter: Chapter::Simulation,
        figure: "5.9, Fig. 5-22",
        scenario: scenario!("planar_slope20"),
        config: PLANAR_CONFIG,
        controller: AttitudeLaw::Smc,
        rig: "thrust (planar)",
        checks: PLANAR_SLOPE,
        known_cause: None,
    },
    Case {
        id: "c5-planar-slope-st",
        chapter: Chapter::Simulation,
        figure: "5.9, Fig. 5-22",
        scenario: scenario!("planar_slope20"),
        config: PLANAR_CONFIG,
        controller: AttitudeLaw::SuperTwisting,
        rig: "thrust (planar)",
        checks: PLANAR_SLOPE,
        known_cause: Some(
            "with the 5.9 gains (lambda 0.5, W 0.1) super-twisting keeps oscillating about level \
             (the chattering 5.8 and 5.10 describe) and never stays inside the balanced band for \
             the lock time: on seed 1 the true roll swings +-2.0-2.9 deg with a period of about \
             0.45 s from 7 s to the end, the legs at +-45 mm/s, growing as the lift fades and the \
             servos take the weight (`land --scenario config/scenarios/planar_slope20.toml \
             --controller super-twisting --wire memory`, debug log). Not the loop rate: at 200 \
             Hz none of seeds 1-5 locks either (peak 2.77-2.91 deg). Not the exponent: eq. 2.35's \
             rho = 0.5 (5.8 tuned \"the simplified version\") instead of the firmware's 0.75 \
             swings wider (peak 3.7-4.1 deg, the gear slides 0.19-0.22 m, no lock; seeds 1-5). \
             With the lab's gains of 6.5 it locks (README, planar model)",
        ),
    },
    Case {
        id: "c6-flat-pd",
        chapter: Chapter::Lab,
        figure: "6.4.2, Fig. 6-7",
        scenario: scenario!("flat"),
        config: None,
        controller: AttitudeLaw::Pd,
        rig: "pulley",
        checks: LAB_FLAT,
        known_cause: None,
    },
    Case {
        id: "c6-slope-pd",
        chapter: Chapter::Lab,
        figure: "6.4.3, Fig. 6-8",
        scenario: scenario!("slope20"),
        config: None,
        controller: AttitudeLaw::Pd,
        rig: "pulley",
        checks: LAB_SLOPE_PD,
        known_cause: Some(
            "the lock waits for the pitch, not the roll: on seed 4 the roll is inside the \
             +-0.01 rad band from 6.75 s on (last touchdown 6.70 s), but the pitch rises to \
             +0.042 rad as the weight comes onto the legs and the lab's stage-2 pitch gain \
             (0.075 (m/s)/rad, 6.4.1) takes it below 0.01 rad only at 9.85 s; the lock follows \
             1 s later, as the firmware's 20-cycle counter (App. C) would lock it too",
        ),
    },
    Case {
        id: "c6-slope-smc",
        chapter: Chapter::Lab,
        figure: "6.5.1, Fig. 6-12",
        scenario: scenario!("slope20"),
        config: None,
        controller: AttitudeLaw::Smc,
        rig: "pulley",
        checks: LAB_SLOPE_SMC,
        known_cause: Some(
            "nothing holds the lock back: inside the boundary layer SMC is a proportional law, \
             0.1 / 0.2 = 0.5 (m/s)/rad on roll (PD's stage-2 roll gain) and 0.035 / 0.2 = 0.175 \
             on pitch (2.3 times PD's 0.075, the pitch that delays c6-slope-pd's lock), so both \
             angles settle within half a second of the last touchdown and the 1 s counter locks \
             (seed 2: all down 6.70 s, pitch inside +-0.01 rad from 7.05 s, roll from 7.15 s, \
             lock 8.10 s). The lab's 3 s means its roll took about 2 s to settle; no cause of \
             that was found in the model",
        ),
    },
    Case {
        id: "c6-slope-st",
        chapter: Chapter::Lab,
        figure: "6.5.2, Fig. 6-13",
        scenario: scenario!("slope20"),
        config: None,
        controller: AttitudeLaw::SuperTwisting,
        rig: "pulley",
        checks: LAB_SLOPE_ST,
        known_cause: Some(
            "the peak is set by the stage-1 leg motions, not by the attitude law: on every seed it \
             is 0.3-0.5 s after the first touchdown (LB 5.90 s, peak 6.20-6.40 s, all down \
             6.70-6.75 s), while App. C's `landing()` extends the untouched downhill legs at its \
             fixed 0.002 m per cycle and the force law retracts the uphill ones (seed 1: LF 40 mm \
             from 6.20 to 6.65 s); the law only adds to the touched legs, at most 13 mm/s (PD \
             17). With lambda = W = 0 on both axes (no levelling at all) the stage-1 peak is \
             2.38-3.17 deg (seeds 1-5), so no gain, sign or unit of eq. 2.35 reaches 4 deg. The \
             law matches App. C `STSMC` (6.5's lambda 0.1 and W 0.005 roll, 0.025 and 0.0003 \
             pitch; |e|^0.75; the integral W sgn(e) per second; no bound or boundary layer; \
             cleared by `resetvalues`; from the first touchdown, one gain set for both stages). \
             Tried, none in the band: App. C's listed c1 0.2, c2 0 (2.54-2.90 deg), eq. 2.35's \
             rho 0.5 (2.55-2.62), 5.8's Method-2 W 0.011 / 0.0006 (2.25-3.02), the firmware's \
             force law (`ForceConfig::firmware`: 1.82-1.95), touched legs allowed to extend as \
             the firmware let them (2.88-3.04; PD 2.74-3.10, SMC 2.78-2.97). The IMU reads \
             0.9-1.1 deg under the plant's truth (3.26-3.79 deg, inside the band): the body rocks \
             at the force law's 20 Hz steps (seed 1: roll rate +16, -2, -30, +20 deg/s on the \
             samples from 6.15 s), which App. C's 0.5 pre-filters and 50 ms samples smooth \
             (without the pre-filters, a diagnostic: 2.75-3.49 deg). Ours is above PD on four \
             seeds (+0.05 to +0.52 deg), not by the lab's 1 deg: here the three laws barely \
             differ before the peak (`land --scenario slope20 --controller super-twisting --wire \
             memory --seed N --json`, stage by stage with LANDING_GEAR_LOG=debug)",
        ),
    },
    Case {
        id: "c6-steps-pd",
        chapter: Chapter::Lab,
        figure: "6.4.4, Fig. 6-11",
        scenario: scenario!("steps12"),
        config: None,
        controller: AttitudeLaw::Pd,
        rig: "pulley",
        checks: LAB_STEPS,
        known_cause: None,
    },
];

/// One check of one case over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckResult {
    /// The case.
    pub case: &'static Case,
    /// The check.
    pub check: Check,
    /// Per seed: the value (`None`: the landing has none, e.g. never locked).
    pub values: Vec<(u64, Option<f64>)>,
    /// The value closest to (or furthest outside) the band's edge.
    pub worst: Option<f64>,
    /// Median over the seeds with a value.
    pub median: Option<f64>,
    /// Every seed inside the band.
    pub pass: bool,
}

/// What `reproduce` found.
#[derive(Debug, Clone)]
pub struct ReproduceReport {
    /// One row per check, in [`CASES`] order.
    pub rows: Vec<CheckResult>,
    /// Seeds landed per case.
    pub seeds: Vec<u64>,
    /// Landings run.
    pub landings: usize,
    /// Wall time.
    pub wall: Duration,
    /// The report file written.
    pub report_path: PathBuf,
    /// The table as REPORT.md has it.
    pub table: String,
}

impl ReproduceReport {
    /// True when every row is inside its band.
    pub fn all_pass(&self) -> bool {
        self.rows.iter().all(|r| r.pass)
    }

    /// The exit code: 0 every case inside its band, 1 some case outside.
    pub fn exit_code(&self) -> u8 {
        if self.all_pass() {
            0
        } else {
            1
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReproduceError + '_ {
    move |source| ReproduceError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The landing plan of `case` at `seed`.
fn case_plan(case: &Case, seed: u64, wire: Wire) -> Result<LandPlan, LandError> {
    let mut plan = LandOptions {
        scenario: "flat".to_owned(),
        controller: Some(case.controller),
        seed: Some(seed),
        wire,
        ..LandOptions::default()
    }
    .plan()?;
    plan.scenario = Scenario::from_toml_str(case.scenario.1, case.scenario.0)?;
    if let Some((name, source)) = case.config {
        let mut config = DaemonConfig::from_toml_str(source, Path::new(name))?;
        config.controller.attitude = case.controller;
        config.link.arrangement = plan.config.link.arrangement;
        plan.config = config;
        plan.config_source = source.to_owned();
    }
    plan.seed = seed;
    Ok(plan)
}

thread_local! {
    /// Each worker's runtime, kept across its landings.
    static RUNTIME: std::cell::RefCell<Option<tokio::runtime::Runtime>> =
        const { std::cell::RefCell::new(None) };
}

/// Lands `plan` on this worker's runtime, recording to `mcap`.
fn land_recorded(plan: &LandPlan, mcap: &Path, case: &str) -> Result<LandSummary, ReproduceError> {
    RUNTIME.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.is_none() {
            // Lockstep always: over memory on the paused clock.
            let rt = crate::land::landing_runtime(plan.options.wire, false)
                .map_err(|e| ReproduceError::System(format!("runtime: {e}")))?;
            *slot = Some(rt);
        }
        let Some(rt) = slot.as_ref() else {
            return Err(ReproduceError::System("no runtime".to_owned()));
        };
        let (_stop_tx, stop) = tokio::sync::watch::channel(false);
        rt.block_on(crate::record::record_landing(
            plan,
            mcap,
            "reproduce",
            &stop,
        ))
        .map(|(summary, _)| summary)
        .map_err(|e| match e {
            crate::record::RecordLandError::Land(source) => ReproduceError::Land {
                case: case.to_owned(),
                seed: plan.seed,
                source: Box::new(source),
            },
            crate::record::RecordLandError::Record(source) => ReproduceError::Record {
                case: case.to_owned(),
                source: Box::new(source),
            },
        })
    })
}

/// One worker's answer: (case id, seed) and its summary.
type Landed<'a> = Result<((&'a str, u64), LandSummary), ReproduceError>;

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// Judges every check of every case on the landings in `runs` (case id -> seed -> summary).
pub fn judge(
    cases: &'static [Case],
    runs: &BTreeMap<(&str, u64), LandSummary>,
    seeds: &[u64],
) -> Vec<CheckResult> {
    let mut rows = Vec::new();
    for case in cases {
        for check in case.checks {
            let mut values = Vec::new();
            let mut worst: Option<(f64, f64)> = None;
            let mut pass = true;
            for &seed in seeds {
                let value = runs
                    .get(&(case.id, seed))
                    .and_then(|s| check.metric.value(s));
                let other = match check.band {
                    Band::AboveCase(id) => {
                        runs.get(&(id, seed)).and_then(|s| check.metric.value(s))
                    }
                    _ => None,
                };
                let margin = value.map_or(f64::NEG_INFINITY, |v| check.band.margin(v, other));
                pass &= margin >= 0.0;
                if let Some(v) = value {
                    if worst.is_none_or(|(m, _)| margin < m) {
                        worst = Some((margin, v));
                    }
                }
                values.push((seed, value));
            }
            let median = median(values.iter().filter_map(|(_, v)| *v).collect());
            rows.push(CheckResult {
                case,
                check: *check,
                values,
                worst: worst.map(|(_, v)| v),
                median,
                pass,
            });
        }
    }
    rows
}

fn cell(metric: Metric, v: Option<f64>) -> String {
    v.map_or_else(|| "none".to_owned(), |v| metric.format(v))
}

/// The report's table (Markdown), one row per check.
pub fn table(rows: &[CheckResult], seeds: usize) -> String {
    let mut t = String::new();
    let ours = if seeds > 1 {
        format!("ours (worst / median, {seeds} seeds)")
    } else {
        "ours (1 seed)".to_owned()
    };
    let _ = writeln!(
        t,
        "| case | thesis | rig | controller | metric | thesis number | from | {ours} | band | result | figure |"
    );
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let m = r.check.metric;
        let ours = if seeds > 1 && !m.is_flag() {
            format!("{} / {}", cell(m, r.worst), cell(m, r.median))
        } else if seeds > 1 {
            let yes = r
                .values
                .iter()
                .filter(|(_, v)| v.is_some_and(|v| v > 0.5))
                .count();
            format!("{} ({yes}/{seeds} yes)", cell(m, r.worst))
        } else {
            cell(m, r.worst)
        };
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | [fig](report/{}.png) |",
            r.case.id,
            r.case.figure,
            r.case.rig,
            law_name(r.case.controller),
            m.label(),
            r.check.thesis,
            r.check.source.text(),
            ours,
            r.check.band.text(m),
            if r.pass { "pass" } else { "**FAIL**" },
            r.case.id,
        );
    }
    t
}

fn law_name(law: AttitudeLaw) -> &'static str {
    match law {
        AttitudeLaw::Pd => "PD",
        AttitudeLaw::Smc => "SMC",
        AttitudeLaw::SuperTwisting => "super-twisting",
    }
}

/// Checks the output directory can be written before any landing runs.
fn prepare_out(out: &Path) -> Result<PathBuf, ReproduceError> {
    let figures = out.join("report");
    std::fs::create_dir_all(&figures).map_err(io_err(&figures))?;
    let probe = out.join(".reproduce-probe");
    std::fs::write(&probe, b"").map_err(io_err(&probe))?;
    std::fs::remove_file(&probe).map_err(io_err(&probe))?;
    Ok(figures)
}

/// Runs every case of [`CASES`] and writes `out/REPORT.md` and `out/report/<case>.png`.
pub fn run_reproduce(args: &ReproduceArgs) -> Result<ReproduceReport, ReproduceError> {
    run_cases(CASES, args)
}

/// [`run_reproduce`] over another case table.
pub fn run_cases(
    cases: &'static [Case],
    args: &ReproduceArgs,
) -> Result<ReproduceReport, ReproduceError> {
    let wire = match args.wire {
        ReproduceWire::Memory => Wire::Memory,
        ReproduceWire::Ptys => Wire::Ptys,
    };
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let jobs = match (args.jobs, wire) {
        (Some(j), _) if !(1..=MAX_JOBS).contains(&j) => {
            return Err(ReproduceError::Usage(format!(
                "--jobs {j}: must be 1..={MAX_JOBS}"
            )))
        }
        (Some(j), _) => j,
        // Each pty landing already runs two threads (the simulator's and the daemon's), both
        // latency-bound on the ptys.
        (None, Wire::Ptys) => 1,
        (None, Wire::Memory) => cores.min(MAX_JOBS),
    };
    let seeds: Vec<u64> = if args.quick {
        vec![QUICK_SEED]
    } else {
        FULL_SEEDS.to_vec()
    };
    let figures = prepare_out(&args.out)?;
    // Every plan is built (scenario and configuration checked) before the first landing.
    let mut work = Vec::new();
    for case in cases {
        for &seed in &seeds {
            let plan = case_plan(case, seed, wire).map_err(|source| ReproduceError::Land {
                case: case.id.to_owned(),
                seed,
                source: Box::new(source),
            })?;
            let mcap = figures.join(format!(".{}-{seed}.mcap", case.id));
            work.push((case, seed, plan, mcap));
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("lg-reproduce-{i}"))
        .build()
        .map_err(|e| ReproduceError::System(e.to_string()))?;
    let start = Instant::now();
    let landed: Vec<Landed<'_>> = pool.install(|| {
        work.par_iter()
            .map(|(case, seed, plan, mcap)| {
                land_recorded(plan, mcap, case.id).map(|s| ((case.id, *seed), s))
            })
            .collect()
    });
    let mut runs = BTreeMap::new();
    let mut first_error = None;
    for r in landed {
        match r {
            Ok((key, s)) => {
                runs.insert(key, s);
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    let rows = judge(cases, &runs, &seeds);
    // Each case's figure is its worst landing: the seed of its first check's worst value.
    let drawn = if first_error.is_none() {
        draw_figures(cases, &rows, &figures)
    } else {
        Ok(())
    };
    for (_, _, _, mcap) in &work {
        let _ = std::fs::remove_file(mcap);
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    drawn?;
    let wall = start.elapsed();
    let table = table(&rows, seeds.len());
    let report_path = args.out.join("REPORT.md");
    let text = report_text(&rows, &table, args, &seeds, work.len(), wall);
    std::fs::write(&report_path, text).map_err(io_err(&report_path))?;
    Ok(ReproduceReport {
        rows,
        seeds,
        landings: work.len(),
        wall,
        report_path,
        table,
    })
}

fn draw_figures(
    cases: &[Case],
    rows: &[CheckResult],
    figures: &Path,
) -> Result<(), ReproduceError> {
    for case in cases {
        let first = rows.iter().find(|r| r.case.id == case.id);
        let seed = first
            .and_then(|r| {
                r.values
                    .iter()
                    .find(|(_, v)| v.is_some() && *v == r.worst)
                    .or_else(|| r.values.first())
            })
            .map_or(QUICK_SEED, |(s, _)| *s);
        let input = figures.join(format!(".{}-{seed}.mcap", case.id));
        let output = figures.join(format!("{}.png", case.id));
        crate::record::run_plot_to(
            &crate::record::PlotArgs {
                input,
                output,
                width: FIGURE_SIZE.0,
                height: FIGURE_SIZE.1,
                fsr_threshold: None,
                fsr_setpoint: None,
            },
            &mut std::io::sink(),
        )
        .map_err(|source| ReproduceError::Record {
            case: case.id.to_owned(),
            source: Box::new(source),
        })?;
    }
    Ok(())
}

fn report_text(
    rows: &[CheckResult],
    table: &str,
    args: &ReproduceArgs,
    seeds: &[u64],
    landings: usize,
    wall: Duration,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Reproducing the thesis: chapters 5 and 6\n");
    let _ = writeln!(
        s,
        "Generated by `landing-gear reproduce{}{} --out {}` (landing-gear {}): {landings} \
         landings, seeds {:?}, over the {} wire, in {:.1} s of wall time.\n",
        if args.quick { " --quick" } else { "" },
        if args.wire == ReproduceWire::Ptys {
            " --wire ptys"
        } else {
            ""
        },
        args.out.display(),
        env!("CARGO_PKG_VERSION"),
        seeds,
        match args.wire {
            ReproduceWire::Memory => "in-memory (virtual-time lockstep)",
            ReproduceWire::Ptys => "pty",
        },
        wall.as_secs_f64(),
    );
    let _ = writeln!(
        s,
        "Chapter 5 cases (simulations) land on the thrust rig (eq. 3.55) and are judged on the \
         plant's ground truth; chapter 6 cases (lab) land on the pulley and are judged on what \
         the daemon estimated from the IMU, as the lab's plots show. \"figure only\": the thesis' \
         text gives no number (its figures are not read here), so the band is issue 10's for \
         that chapter unless the row says \"band: ours\"; \"within 1 deg of\" a thesis \
         number is read as at most 1 deg above it for chapter 5 and +-1 deg for chapter 6, as \
         issue 10 words them. A row passes when every seed is inside its \
         band; \"worst\" is the seed nearest to (or furthest outside) the band's edge, and the \
         case's figure shows that seed's landing (its first row's worst) in the thesis' \
         layout.\n"
    );
    let failed = rows.iter().filter(|r| !r.pass).count();
    let _ = writeln!(
        s,
        "**{} of {} rows inside their bands{}.**\n",
        rows.len() - failed,
        rows.len(),
        if failed == 0 {
            ""
        } else {
            "; the command exits 1"
        }
    );
    s.push_str(table);
    let mut causes: Vec<(&str, &str)> = Vec::new();
    for r in rows.iter().filter(|r| !r.pass) {
        if let Some(c) = r.case.known_cause {
            if !causes.iter().any(|(id, _)| *id == r.case.id) {
                causes.push((r.case.id, c));
            }
        }
    }
    if failed > 0 {
        let _ = writeln!(s, "\n## Outside the band\n");
        for r in rows.iter().filter(|r| !r.pass) {
            let per_seed: Vec<String> = r
                .values
                .iter()
                .map(|(seed, v)| format!("seed {seed}: {}", cell(r.check.metric, *v)))
                .collect();
            let _ = writeln!(
                s,
                "- {} {} ({}): {}",
                r.case.id,
                r.check.metric.label(),
                r.check.band.text(r.check.metric),
                per_seed.join(", ")
            );
        }
        for (id, cause) in causes {
            let _ = writeln!(s, "\n{id}: known cause: {cause}.");
        }
        let mut unexplained: Vec<&str> = rows
            .iter()
            .filter(|r| !r.pass && r.case.known_cause.is_none())
            .map(|r| r.case.id)
            .collect();
        unexplained.dedup();
        if !unexplained.is_empty() {
            let _ = writeln!(s, "\nNot yet investigated: {}.", unexplained.join(", "));
        }
    }
    let _ = writeln!(s, "\n## Set-ups\n");
    let mut listed: Vec<&str> = Vec::new();
    for case in rows.iter().map(|r| r.case) {
        if listed.contains(&case.id) {
            continue;
        }
        listed.push(case.id);
        let _ = writeln!(
            s,
            "- {}: `{}`, {}, {} rig, daemon configuration {}",
            case.id,
            case.scenario.0,
            law_name(case.controller),
            case.rig,
            case.config.map_or("config/sim.toml", |(name, _)| name),
        );
    }
    s
}

/// The text `reproduce` prints: the table and where the report is.
pub fn summary_text(r: &ReproduceReport) -> String {
    let failed = r.rows.iter().filter(|row| !row.pass).count();
    format!(
        "{}\n{} of {} rows inside their bands; {} landings in {:.1} s; wrote {}\n",
        r.table,
        r.rows.len() - failed,
        r.rows.len(),
        r.landings,
        r.wall.as_secs_f64(),
        r.report_path.display()
    )
}
