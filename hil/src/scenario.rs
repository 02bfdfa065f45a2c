//! Scenario files (`config/scenarios/*.toml`): which plant, terrain, rig and initial state, how
//! long to run, sensor and fault settings.
//!
//! ```toml
//! name = "slope20"
//! description = "..."
//! [plant]
//! params = "thesis"            # "thesis" | "prototype" | "planar" | path relative to this file
//! [terrain]
//! kind = "slope"               # "flat" | "slope" | "multi_level"
//! angle_deg = 20.0
//! azimuth_deg = 100.0          # direction of steepest ascent, from world +x towards +y
//! [rig]
//! kind = "pulley"              # "free" | "pulley" | "thrust"
//! anchor_height = 2.5          # fixed point above the body (m)
//! rate = -0.1                  # m/s, negative lowers
//! [initial]
//! height = 0.85                # body origin above the terrain below it (m): the start height
//! pose = "flight"              # "flight" | "landing"
//! [run]
//! duration_s = 15.0
//! seed = 1
//! [sensors]
//! [faults]
//! [servos]
//! joint_controller = "ax18a"   # "ax18a" (the prototype's servos) | "pid" (kp, ki, kd, max_torque_nm)
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::faults::FaultConfig;
use crate::plant::{
    kinematics, parse_toml, AnyPlant, AttitudeHold, ConfigError, InitialState, Integrator, Patch,
    PlanarPlant, Plant, PlantError, PlantParams, Pulley, Rig, Terrain, Thrust,
};
use crate::sensors::SensorConfig;
use crate::servo::{JointController, PidGains, ServoParams};

const FLAT: &str = include_str!("../../config/scenarios/flat.toml");
const SLOPE20: &str = include_str!("../../config/scenarios/slope20.toml");
const STEPS12: &str = include_str!("../../config/scenarios/steps12.toml");

/// Longest scenario run, simulated seconds (a landing takes well under a minute).
pub const MAX_DURATION_S: f64 = 3600.0;

/// Largest added wire latency of `[faults] latency_us` (1 s: beyond every reply deadline).
pub const MAX_FAULT_LATENCY_US: u64 = 1_000_000;

/// Names of the built-in scenarios.
pub const BUILTIN: [&str; 3] = ["flat", "slope20", "steps12"];

/// Error loading a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// Path of the file.
        file: PathBuf,
        /// Underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema.
    #[error("{file}:{line}:{column}: {message}")]
    Parse {
        /// Path (or built-in name) of the file.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's message (names the field).
        message: String,
    },
    /// A field parsed but its value is unusable.
    #[error("{file}:{line}: field `{field}`: {reason}")]
    Invalid {
        /// Path (or built-in name) of the file.
        file: String,
        /// 1-based line of the field (or of its section when the field is missing).
        line: usize,
        /// Dotted field name.
        field: String,
        /// Why.
        reason: String,
    },
    /// No built-in scenario of that name.
    #[error("`{0}` is neither a built-in scenario (flat, slope20, steps12) nor a scenario file")]
    UnknownBuiltin(String),
    /// The plant parameter file named by `[plant] params` failed.
    #[error(transparent)]
    Params(#[from] ConfigError),
    /// The plant rejected the scenario's terrain, rig or initial state.
    #[error("{file}: {source}")]
    Plant {
        /// Scenario file.
        file: String,
        /// The plant's error.
        #[source]
        source: PlantError,
    },
}

/// `[plant]`: the parameter set.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// "thesis", "prototype" or a path to a parameter file (relative to the scenario file).
    pub params: String,
    /// Which model: the 4-legged 3-D plant (default) or the 2-legged planar model.
    #[serde(default)]
    pub model: PlantModel,
    /// Integrator instead of the parameter set's (`"rk4"`, `"leapfrog"`, ...; `land` and
    /// `sweep --integrator` set it).
    #[serde(default)]
    pub integrator: Option<Integrator>,
}

/// `[plant] model`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// The 4-legged 3-D plant (`hil/src/plant/mod.rs`).
    #[default]
    FourLegs,
    /// The 2-legged planar model of thesis Appendix A (`hil/src/plant/planar.rs`); servos
    /// IDs 1-4 only.
    Planar,
}

/// `[servos] joint_controller`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointControllerKind {
    /// The AX-18A's compliance controller and DC motor (the prototype).
    #[default]
    Ax18a,
    /// The joint PID of the thesis' simulations (chapter 5, Tables 5-2 to 5-4).
    Pid,
}

/// `[servos]`: the position controller inside the simulated servos; the bus and the control
/// table are the AX-18A's either way.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServosSection {
    /// `"ax18a"` (default) or `"pid"`.
    #[serde(default)]
    pub joint_controller: JointControllerKind,
    /// PID proportional gain, N m/rad (`"pid"` only, then required).
    pub kp: Option<f64>,
    /// PID integral gain, N m/(rad s) (`"pid"` only, then required).
    pub ki: Option<f64>,
    /// PID derivative gain, N m s/rad (`"pid"` only, then required).
    pub kd: Option<f64>,
    /// PID output bound, N m (`"pid"` only, then required).
    pub max_torque_nm: Option<f64>,
}

/// Terrain kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerrainKind {
    /// Horizontal plane at `height`.
    Flat,
    /// Inclined plane: `angle_deg`, `azimuth_deg`, through `height` at x = y = 0.
    Slope,
    /// Flat `patches` over a base plane at `height`.
    MultiLevel,
}

/// `[terrain]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainSection {
    /// Kind of terrain.
    pub kind: TerrainKind,
    /// Height of the plane (flat), at the origin (slope), or of the base (multi-level) (m).
    #[serde(default)]
    pub height: f64,
    /// Slope angle (degrees), slope only.
    pub angle_deg: Option<f64>,
    /// Direction of steepest ascent (degrees from world +x towards +y), slope only.
    pub azimuth_deg: Option<f64>,
    /// Patches, multi-level only (`[[terrain.patches]]`).
    #[serde(default)]
    pub patches: Vec<Patch>,
}

/// Rig kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RigKind {
    /// No rig: free fall.
    Free,
    /// The lab pulley.
    Pulley,
    /// The thesis thrust model.
    Thrust,
}

/// `[rig]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSection {
    /// Kind of rig.
    pub kind: RigKind,
    /// Pulley: height of the fixed point (m), default 2.5.
    pub anchor_height: Option<f64>,
    /// Pulley: lowering rate (m/s, negative lowers), default -0.1.
    pub rate: Option<f64>,
    /// Pulley: rope stiffness (N/m), default 5000.
    pub stiffness: Option<f64>,
    /// Pulley: rope damping (N s/m), default 100.
    pub damping: Option<f64>,
    /// Pulley: height of the rope's attachment above the body origin (m); default the top face
    /// of the body. The lab hung the helicopter by its rotor head, well above the gear.
    pub attachment_height: Option<f64>,
    /// Thrust: gain C of eq. 3.55 (N s/m); default the plant's `[thrust]`.
    pub gain: Option<f64>,
    /// Thrust: desired descent rate (m/s); default the plant's `[thrust]`.
    pub descent_rate: Option<f64>,
    /// Thrust: time for the lift to fade after the first ground contact (s); default the
    /// plant's `[thrust]`.
    pub release_s: Option<f64>,
    /// Thrust: lift bound, multiple of the weight; default the plant's `[thrust]`.
    pub max_lift_ratio: Option<f64>,
    /// Thrust: the helicopter holds its attitude (limited authority, plant `[thrust]` gains);
    /// default the plant's `[thrust]`.
    pub attitude_hold: Option<bool>,
}

/// Initial leg pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Pose {
    /// The firmware's flight pose (feet retracted).
    #[default]
    Flight,
    /// The landing pose.
    Landing,
}

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSection {
    /// Start height: body origin (box centre) above the terrain below it (m).
    pub height: f64,
    /// Body origin x in the world (m).
    #[serde(default)]
    pub x: f64,
    /// Body origin y in the world (m).
    #[serde(default)]
    pub y: f64,
    /// Roll (degrees).
    #[serde(default)]
    pub roll_deg: f64,
    /// Pitch (degrees).
    #[serde(default)]
    pub pitch_deg: f64,
    /// Yaw (degrees).
    #[serde(default)]
    pub yaw_deg: f64,
    /// Leg pose.
    #[serde(default)]
    pub pose: Pose,
    /// Vertical velocity (m/s); default the rig's rate (pulley, thrust) or 0.
    pub vertical_velocity: Option<f64>,
}

/// `[run]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Simulated duration (s).
    pub duration_s: f64,
    /// RNG seed for sensor noise and faults.
    #[serde(default)]
    pub seed: u64,
}

/// A scenario.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// One-line description.
    #[serde(default)]
    pub description: String,
    /// The daemon config this scenario is meant for (path relative to the scenario file), used
    /// by `landing-gear land` when no `--config` is given; e.g. the planar scenarios name
    /// `../sim_planar.toml`, which declares two legs.
    #[serde(default)]
    pub daemon_config: Option<String>,
    /// Plant parameter set.
    pub plant: PlantSection,
    /// Terrain.
    pub terrain: TerrainSection,
    /// Rig.
    pub rig: RigSection,
    /// Initial state.
    pub initial: InitialSection,
    /// Run settings.
    pub run: RunSection,
    /// Sensor settings.
    #[serde(default)]
    pub sensors: SensorConfig,
    /// Fault injection settings.
    #[serde(default)]
    pub faults: FaultConfig,
    /// The servos' position controller.
    #[serde(default)]
    pub servos: ServosSection,
    /// Where the scenario came from (file path or built-in name), for error messages.
    #[serde(skip)]
    pub source_name: String,
    /// Directory relative paths are resolved against.
    #[serde(skip)]
    pub base_dir: Option<PathBuf>,
    #[serde(skip)]
    source: String,
}

/// 1-based line of `key` inside `[section]` in `source`, else of the section header, else 1.
pub(crate) fn field_line(source: &str, section: &str, key: &str) -> usize {
    let header = format!("[{section}]");
    let mut in_section = section.is_empty();
    let mut header_line = 1;
    for (i, raw) in source.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('[') {
            in_section = line == header;
            if in_section {
                header_line = i + 1;
            }
            continue;
        }
        if in_section {
            if let Some(rest) = line.strip_prefix(key) {
                if rest.trim_start().starts_with('=') {
                    return i + 1;
                }
            }
        }
    }
    header_line
}

impl Scenario {
    /// Load a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let source = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let mut s = Self::from_toml_str(&source, &path.display().to_string())?;
        s.base_dir = path.parent().map(Path::to_path_buf);
        // A parameter file named relative to this one can only be checked now: a missing or
        // broken one is an error of this scenario, at load time.
        s.plant_params()?;
        Ok(s)
    }

    /// A built-in scenario: "flat", "slope20" or "steps12".
    pub fn builtin(name: &str) -> Result<Scenario, ScenarioError> {
        let (source, file) = match name {
            "flat" => (FLAT, "config/scenarios/flat.toml"),
            "slope20" => (SLOPE20, "config/scenarios/slope20.toml"),
            "steps12" => (STEPS12, "config/scenarios/steps12.toml"),
            _ => return Err(ScenarioError::UnknownBuiltin(name.to_string())),
        };
        Self::from_toml_str(source, file)
    }

    /// The TOML text this scenario was parsed from (what `sweep --vary` edits and re-parses).
    pub fn source(&self) -> &str {
        &self.source
    }

    /// A built-in name or a file path.
    pub fn resolve(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        if BUILTIN.contains(&name_or_path) {
            Self::builtin(name_or_path)
        } else if !Path::new(name_or_path).exists() {
            // Neither: say both, so `moon` shows the names it could have been.
            Err(ScenarioError::UnknownBuiltin(name_or_path.to_string()))
        } else {
            Self::load(name_or_path)
        }
    }

    /// Parse and validate scenario text; `file` names it in errors.
    pub fn from_toml_str(source: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let mut s: Scenario =
            parse_toml(source).map_err(|(line, column, message)| ScenarioError::Parse {
                file: file.to_string(),
                line,
                column,
                message,
            })?;
        s.source_name = file.to_string();
        s.source = source.to_string();
        s.validate()?;
        Ok(s)
    }

    fn invalid(&self, section: &str, key: &str, reason: &str) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.source_name.clone(),
            line: field_line(&self.source, section, key),
            field: if section.is_empty() {
                key.to_string()
            } else {
                format!("{section}.{key}")
            },
            reason: reason.to_string(),
        }
    }

    fn validate(&self) -> Result<(), ScenarioError> {
        let finite = |section: &str, key: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(self.invalid(section, key, "must be finite"))
            }
        };
        self.check_integrator()?;
        self.check_servos()?;
        if self.plant.model == PlantModel::Planar && self.rig.kind == RigKind::Pulley {
            return Err(self.invalid(
                "rig",
                "kind",
                "the planar model takes \"free\" or \"thrust\" (thesis 5.4 lowers it with thrust)",
            ));
        }
        // Bounds of what a landing test can mean; past them a value is a typo, and some (a
        // duration of years, a rope of 1e12 N/m) would hang or blow up the integration.
        let within = |section: &str, key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(self.invalid(section, key, &format!("{v} is outside {lo}..={hi}")))
            }
        };
        if !(self.run.duration_s.is_finite() && self.run.duration_s > 0.0) {
            return Err(self.invalid("run", "duration_s", "must be finite and > 0"));
        }
        within(
            "run",
            "duration_s",
            self.run.duration_s,
            0.0,
            MAX_DURATION_S,
        )?;
        let i = &self.initial;
        for (key, v) in [
            ("height", i.height),
            ("x", i.x),
            ("y", i.y),
            ("roll_deg", i.roll_deg),
            ("pitch_deg", i.pitch_deg),
            ("yaw_deg", i.yaw_deg),
        ] {
            finite("initial", key, v)?;
        }
        if i.height <= 0.0 {
            return Err(self.invalid("initial", "height", "must be > 0"));
        }
        within("initial", "height", i.height, 0.0, 10.0)?;
        within("initial", "x", i.x, -100.0, 100.0)?;
        within("initial", "y", i.y, -100.0, 100.0)?;
        within("initial", "roll_deg", i.roll_deg, -90.0, 90.0)?;
        within("initial", "pitch_deg", i.pitch_deg, -90.0, 90.0)?;
        within("initial", "yaw_deg", i.yaw_deg, -360.0, 360.0)?;
        if let Some(v) = i.vertical_velocity {
            within("initial", "vertical_velocity", v, -20.0, 20.0)?;
        }
        let t = &self.terrain;
        finite("terrain", "height", t.height)?;
        within("terrain", "height", t.height, -10.0, 10.0)?;
        match t.kind {
            TerrainKind::Flat => {}
            TerrainKind::Slope => {
                let Some(angle) = t.angle_deg else {
                    return Err(self.invalid(
                        "terrain",
                        "angle_deg",
                        "required for kind = \"slope\"",
                    ));
                };
                if !(angle.is_finite() && (0.0..80.0).contains(&angle)) {
                    return Err(self.invalid("terrain", "angle_deg", "must be in [0, 80) degrees"));
                }
                finite("terrain", "azimuth_deg", t.azimuth_deg.unwrap_or(0.0))?;
                within(
                    "terrain",
                    "azimuth_deg",
                    t.azimuth_deg.unwrap_or(0.0),
                    -360.0,
                    360.0,
                )?;
            }
            TerrainKind::MultiLevel => {
                if t.patches.is_empty() {
                    return Err(self.invalid(
                        "terrain",
                        "patches",
                        "kind = \"multi_level\" needs [[terrain.patches]]",
                    ));
                }
            }
        }
        let r = &self.rig;
        let allowed: &[&str] = match r.kind {
            RigKind::Free => &[],
            RigKind::Pulley => &[
                "anchor_height",
                "rate",
                "stiffness",
                "damping",
                "attachment_height",
            ],
            RigKind::Thrust => &["gain", "descent_rate", "release_s", "max_lift_ratio"],
        };
        if r.attitude_hold.is_some() && r.kind != RigKind::Thrust {
            return Err(self.invalid("rig", "attitude_hold", "not used by this rig kind"));
        }
        for (key, v) in [
            ("anchor_height", r.anchor_height),
            ("rate", r.rate),
            ("stiffness", r.stiffness),
            ("damping", r.damping),
            ("attachment_height", r.attachment_height),
            ("gain", r.gain),
            ("descent_rate", r.descent_rate),
            ("release_s", r.release_s),
            ("max_lift_ratio", r.max_lift_ratio),
        ] {
            if let Some(v) = v {
                if !allowed.contains(&key) {
                    return Err(self.invalid("rig", key, "not used by this rig kind"));
                }
                finite("rig", key, v)?;
                let (lo, hi) = match key {
                    "anchor_height" => (0.0, 50.0),
                    "rate" | "descent_rate" => (-5.0, 5.0),
                    "stiffness" => (1.0, 1e6),
                    "damping" => (0.0, 1e5),
                    "attachment_height" => (0.0, 5.0),
                    "gain" => (0.0, 1e4),
                    "max_lift_ratio" => (0.0, 10.0),
                    _ => (0.0, 60.0), // release_s
                };
                within("rig", key, v, lo, hi)?;
            }
        }
        if let Err(crate::sensors::SensorError::InvalidConfig { field, reason }) =
            self.sensors.validate()
        {
            let (sub, key) = field.split_once('.').unwrap_or(("", field));
            return Err(self.invalid(&format!("sensors.{sub}"), key, reason));
        }
        if self.faults.latency_us > MAX_FAULT_LATENCY_US {
            return Err(self.invalid(
                "faults",
                "latency_us",
                &format!(
                    "{} µs is outside 0..={MAX_FAULT_LATENCY_US}",
                    self.faults.latency_us
                ),
            ));
        }
        if let Err(e) = self.terrain() {
            return Err(self.invalid("terrain", "patches", &e.to_string()));
        }
        if let RigKind::Pulley = r.kind {
            if self.anchor_height() <= i.height + 0.5 {
                return Err(self.invalid(
                    "rig",
                    "anchor_height",
                    "must be well above the start height (at least 0.5 m)",
                ));
            }
        }
        Ok(())
    }

    fn anchor_height(&self) -> f64 {
        self.rig.anchor_height.unwrap_or(2.5)
    }

    /// The daemon config named by `daemon_config`, resolved against the scenario's directory.
    pub fn daemon_config_path(&self) -> Option<PathBuf> {
        let name = self.daemon_config.as_ref()?;
        let path = Path::new(name);
        Some(match (&self.base_dir, path.is_relative()) {
            (Some(dir), true) => dir.join(path),
            _ => path.to_path_buf(),
        })
    }

    /// Sets `[plant] integrator` (what `land --integrator` and `sweep --integrator` do), checked
    /// as in the file.
    pub fn set_integrator(&mut self, integrator: Integrator) -> Result<(), ScenarioError> {
        let before = self.plant.integrator.replace(integrator);
        self.check_integrator()
            .inspect_err(|_| self.plant.integrator = before)
    }

    /// The planar model has one integrator (RK4): another would be a key that does nothing.
    fn check_integrator(&self) -> Result<(), ScenarioError> {
        match self.plant.integrator {
            Some(i) if self.plant.model == PlantModel::Planar && i != Integrator::Rk4 => Err(self
                .invalid(
                    "plant",
                    "integrator",
                    "the planar model integrates with RK4 only",
                )),
            _ => Ok(()),
        }
    }

    /// The plant parameters named by `[plant] params`, with `[plant] integrator` if given.
    pub fn plant_params(&self) -> Result<PlantParams, ScenarioError> {
        let mut params = self.named_plant_params()?;
        if let Some(integrator) = self.plant.integrator {
            params.integrator = integrator;
        }
        Ok(params)
    }

    fn named_plant_params(&self) -> Result<PlantParams, ScenarioError> {
        if let Some(p) = PlantParams::named(&self.plant.params) {
            return Ok(p);
        }
        let path = Path::new(&self.plant.params);
        let path = match (&self.base_dir, path.is_relative()) {
            (Some(dir), true) => dir.join(path),
            _ => path.to_path_buf(),
        };
        if !path.exists() {
            return Err(self.invalid(
                "plant",
                "params",
                &format!(
                    "neither \"thesis\", \"prototype\", \"planar\" nor an existing file ({})",
                    path.display()
                ),
            ));
        }
        Ok(PlantParams::load(path)?)
    }

    /// The terrain.
    pub fn terrain(&self) -> Result<Terrain, PlantError> {
        let t = &self.terrain;
        Ok(match t.kind {
            TerrainKind::Flat => Terrain::flat(t.height),
            TerrainKind::Slope => Terrain::slope(
                t.angle_deg.unwrap_or(0.0).to_radians(),
                t.azimuth_deg.unwrap_or(0.0).to_radians(),
                t.height,
            ),
            TerrainKind::MultiLevel => Terrain::multi_level(t.height, t.patches.clone())?,
        })
    }

    /// The rig for a plant with parameters `params`.
    pub fn rig(&self, params: &PlantParams) -> Rig {
        let r = &self.rig;
        match r.kind {
            RigKind::Free => Rig::Free,
            RigKind::Pulley => {
                let mut p = Pulley::new(
                    self.anchor_height(),
                    r.rate.unwrap_or(-0.1),
                    params.body.size[2],
                );
                if let Some(k) = r.stiffness {
                    p.stiffness = k;
                }
                if let Some(h) = r.attachment_height {
                    p.attachment.z = h;
                }
                if let Some(b) = r.damping {
                    p.damping = b;
                }
                Rig::Pulley(p)
            }
            RigKind::Thrust => {
                let t = &params.thrust;
                Rig::Thrust(Thrust {
                    gain: r.gain.unwrap_or(t.gain),
                    descent_rate: r.descent_rate.unwrap_or(t.descent_rate),
                    release_time: r.release_s.unwrap_or(t.release_s),
                    max_lift_ratio: r.max_lift_ratio.unwrap_or(t.max_lift_ratio),
                    hold: r
                        .attitude_hold
                        .unwrap_or(t.attitude_hold)
                        .then_some(AttitudeHold {
                            kp: t.hold_kp,
                            kd: t.hold_kd,
                            hub_height: t.hub_height,
                            max_cyclic_rad: t.max_cyclic_deg.to_radians(),
                        }),
                })
            }
        }
    }

    /// The initial state for a plant with parameters `params` on `terrain`.
    pub fn initial_state(&self, params: &PlantParams, terrain: &Terrain) -> InitialState {
        let i = &self.initial;
        let vz = i.vertical_velocity.unwrap_or(match self.rig.kind {
            RigKind::Free => 0.0,
            RigKind::Pulley => self.rig.rate.unwrap_or(-0.1),
            RigKind::Thrust => self.rig.descent_rate.unwrap_or(params.thrust.descent_rate),
        });
        let joint_angles = match i.pose {
            // The firmware commands its flight pose through the angle-limit clamp, so the legs
            // of a gear in flight sit inside the servos' limits (a hip's pose lies beyond them).
            Pose::Flight => clamp_to_prototype_limits(kinematics::flight_pose(
                params.legs.upper_length,
                params.legs.lower_length,
            )),
            Pose::Landing => kinematics::landing_pose(),
        };
        InitialState {
            position: Vector3::new(i.x, i.y, terrain.height(i.x, i.y) + i.height),
            orientation: UnitQuaternion::from_euler_angles(
                i.roll_deg.to_radians(),
                i.pitch_deg.to_radians(),
                i.yaw_deg.to_radians(),
            ),
            velocity: Vector3::new(0.0, 0.0, vz),
            angular_velocity: Vector3::zeros(),
            joint_angles,
            joint_rates: [[0.0; 2]; 4],
        }
    }

    /// `[servos]`: the PID's four numbers are required with `"pid"`, bounded, and refused with
    /// `"ax18a"` (where they would do nothing).
    fn check_servos(&self) -> Result<(), ScenarioError> {
        let s = &self.servos;
        let keys = [
            ("kp", s.kp, 0.0, 1000.0),
            ("ki", s.ki, 0.0, 1000.0),
            ("kd", s.kd, 0.0, 100.0),
            ("max_torque_nm", s.max_torque_nm, 1e-3, 10.0),
        ];
        for (key, value, lo, hi) in keys {
            match (s.joint_controller, value) {
                (JointControllerKind::Ax18a, Some(_)) => {
                    return Err(self.invalid(
                        "servos",
                        key,
                        "only with joint_controller = \"pid\" (the AX-18A model has no such gain)",
                    ))
                }
                (JointControllerKind::Pid, None) => {
                    return Err(self.invalid(
                        "servos",
                        key,
                        "required with joint_controller = \"pid\"",
                    ))
                }
                (JointControllerKind::Pid, Some(v))
                    if !(v.is_finite() && (lo..=hi).contains(&v)) =>
                {
                    return Err(self.invalid("servos", key, &format!("{v} is outside {lo}..={hi}")))
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The simulated servos' parameters: the AX-18A's, with the joint controller of `[servos]`.
    pub fn servo_params(&self) -> ServoParams {
        let s = &self.servos;
        let joint_controller = match (s.joint_controller, s.kp, s.ki, s.kd, s.max_torque_nm) {
            (JointControllerKind::Pid, Some(kp), Some(ki), Some(kd), Some(max_torque_nm)) => {
                JointController::Pid(PidGains {
                    kp,
                    ki,
                    kd,
                    max_torque_nm,
                })
            }
            // Validation refuses "pid" without its four numbers.
            _ => JointController::Ax18a,
        };
        ServoParams {
            joint_controller,
            ..ServoParams::default()
        }
    }

    /// Build the plant this scenario describes, either model.
    pub fn build_any_plant(&self) -> Result<AnyPlant, ScenarioError> {
        match self.plant.model {
            PlantModel::FourLegs => Ok(AnyPlant::Full(Box::new(self.build_plant()?))),
            PlantModel::Planar => {
                let params = self.plant_params()?;
                let wrap = |source| ScenarioError::Plant {
                    file: self.source_name.clone(),
                    source,
                };
                let terrain = self.terrain().map_err(wrap)?;
                let initial = self.initial_state(&params, &terrain);
                let plant = PlanarPlant::new(&params, terrain, self.rig(&params), &initial)
                    .map_err(wrap)?;
                Ok(AnyPlant::Planar(Box::new(plant)))
            }
        }
    }

    /// Build the 4-legged plant this scenario describes (whatever `[plant] model` says).
    pub fn build_plant(&self) -> Result<Plant, ScenarioError> {
        let params = self.plant_params()?;
        let wrap = |source| ScenarioError::Plant {
            file: self.source_name.clone(),
            source,
        };
        let terrain = self.terrain().map_err(wrap)?;
        let initial = self.initial_state(&params, &terrain);
        Plant::new(&params, terrain, self.rig(&params), &initial).map_err(wrap)
    }
}

/// Each joint angle inside the prototype servos' CW..CCW angle limits.
fn clamp_to_prototype_limits(mut pose: [[f64; 2]; 4]) -> [[f64; 2]; 4] {
    use landing_gear_protocol::ax18::units::ticks_to_rad;
    for (leg, q) in pose.iter_mut().enumerate() {
        for (joint, a) in q.iter_mut().enumerate() {
            let (cw, ccw) = crate::servo::PROTOTYPE_ANGLE_LIMITS[leg][joint];
            *a = a.clamp(ticks_to_rad(cw), ticks_to_rad(ccw));
        }
    }
    pose
}
