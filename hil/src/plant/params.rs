//! Physical parameters of the plant (`config/plant/*.toml`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The thesis simulation parameter set (Table 5-1, section 5.5.1, Appendix B), compiled in.
const THESIS_TOML: &str = include_str!("../../../config/plant/thesis.toml");
/// The prototype parameter set (Appendix C link lengths, 3 kg), compiled in.
const PROTOTYPE_TOML: &str = include_str!("../../../config/plant/prototype.toml");
/// The two-legged planar model's set (Table 5-1, 5.4.1 ground).
const PLANAR_TOML: &str = include_str!("../../../config/plant/planar.toml");

/// Error loading or validating a parameter file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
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
        /// 1-based line of the offending text.
        line: usize,
        /// 1-based column of the offending text.
        column: usize,
        /// The parser's message (names the key).
        message: String,
    },
    /// A value parsed but is physically meaningless.
    #[error("{file}:{}field `{field}`: {reason}", line.map_or(" ".to_string(), |l| format!("{l}: ")))]
    Invalid {
        /// Path (or built-in name) of the file.
        file: String,
        /// 1-based line of the field (of its section when the field is absent), when the
        /// source text is known.
        line: Option<usize>,
        /// Dotted name of the field.
        field: String,
        /// Why the value is rejected.
        reason: String,
    },
}

/// 1-based (line, column) of a byte offset in `source`.
pub(crate) fn line_column(source: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(source.len());
    let before = source.get(..offset).unwrap_or(source);
    let line = before.matches('\n').count() + 1;
    let column = before.rfind('\n').map_or(before.chars().count(), |nl| {
        before.get(nl + 1..).map_or(0, |s| s.chars().count())
    }) + 1;
    (line, column)
}

/// Parse `source` as TOML into `T`, reporting errors as (line, column, message).
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    source: &str,
) -> Result<T, (usize, usize, String)> {
    toml::from_str(source).map_err(|e| {
        let (line, column) = e
            .span()
            .map_or((1, 1), |span| line_column(source, span.start));
        // toml's Display repeats the source excerpt; the message alone names the key.
        (line, column, e.message().to_string())
    })
}

/// Main body: a box carrying the helicopter, with the hips at its bottom lateral edges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyParams {
    /// Mass of the body box (kg), legs excluded.
    pub mass: f64,
    /// Box dimensions along body x, y, z (m).
    pub size: [f64; 3],
    /// Hip position magnitudes (D_x, D_y, D_z) relative to the box centre (m): the hips sit at
    /// (+-D_x, +-D_y, -D_z), Appendix B.
    pub hip_offset: [f64; 3],
    /// Mass of the main rotor blades (kg), modelled as rods about the body z axis (Appendix B).
    pub rotor_mass: f64,
    /// Main rotor radius (m).
    pub rotor_radius: f64,
    /// Height of the rotor above the box centre (m).
    pub rotor_height: f64,
}

/// Leg links and joints (identical for the four legs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegParams {
    /// Upper link length L1, hip to knee (m).
    pub upper_length: f64,
    /// Lower link length L2, knee to foot (m).
    pub lower_length: f64,
    /// Upper link mass (kg).
    pub upper_mass: f64,
    /// Lower link mass (kg).
    pub lower_mass: f64,
    /// Square cross-section side of the links, for their inertia (m).
    pub link_thickness: f64,
    /// Reflected rotor inertia per joint (kg m^2): rotor inertia times the gear ratio squared.
    pub armature: f64,
    /// Viscous joint friction (N m s/rad), on top of what the servo model produces.
    pub joint_damping: f64,
    /// Mechanical end stop, |angle| beyond which the stop spring acts (rad).
    pub stop_angle: f64,
    /// End stop stiffness (N m/rad).
    pub stop_stiffness: f64,
    /// End stop damping (N m s/rad), only while in the stop.
    pub stop_damping: f64,
}

impl LegParams {
    /// Joint torque (N m) from the end stops and the extra joint friction at angle `q` and rate
    /// `qd`: both plants' joints.
    pub fn passive_torque(&self, q: f64, qd: f64) -> f64 {
        let mut tau = -self.joint_damping * qd;
        let over = q.abs() - self.stop_angle;
        if over > 0.0 {
            tau -= q.signum() * self.stop_stiffness * over + self.stop_damping * qd;
        }
        tau
    }
}

/// Foot-ground contact (eq. 3.58-3.61).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FootContactParams {
    /// Normal spring k_z (N/m).
    pub stiffness: f64,
    /// Maximum normal damping b_max (N s/m).
    pub damping: f64,
    /// Penetration h_max at which the damping reaches b_max (m), eq. 3.59.
    pub damping_depth: f64,
    /// Tangential spring k_x = k_y (N/m).
    pub tangential_stiffness: f64,
    /// Tangential damping b_x = b_y (N s/m).
    pub tangential_damping: f64,
    /// Static friction coefficient mu_s.
    pub mu_static: f64,
    /// Dynamic friction coefficient mu_D.
    pub mu_dynamic: f64,
}

/// Body-ground contact (a crash), a stiff penalty so the simulation stays sane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyContactParams {
    /// Normal spring per contact point (N/m).
    pub stiffness: f64,
    /// Maximum normal damping per contact point (N s/m).
    pub damping: f64,
    /// Penetration at which the damping reaches its maximum (m).
    pub damping_depth: f64,
    /// Coulomb friction coefficient.
    pub mu: f64,
    /// Slip speed below which friction is regularised linearly (m/s).
    pub slip_speed: f64,
}

/// The thesis' thrust rig (eq. 3.55) and the helicopter around it: the defaults of a scenario's
/// `[rig] kind = "thrust"` (its keys override them). `config/plant/*.toml` give each one's source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThrustParams {
    /// Descent-rate gain C of eq. 3.55 (N s/m).
    pub gain: f64,
    /// Desired vertical CoM velocity of eq. 3.55 (m/s, negative descends).
    pub descent_rate: f64,
    /// Time over which the pilot fades the lift to zero after the first ground contact (s).
    pub release_s: f64,
    /// Upper bound of the lift, as a multiple of the total weight.
    pub max_lift_ratio: f64,
    /// Whether the helicopter holds its attitude (cyclic) with limited authority.
    pub attitude_hold: bool,
    /// Attitude hold: moment per radian of roll or pitch (N m/rad).
    pub hold_kp: f64,
    /// Attitude hold: moment per rad/s of roll or pitch rate (N m s/rad).
    pub hold_kd: f64,
    /// Attitude hold authority: the lift's lever above the CoM (rotor head height, m).
    pub hub_height: f64,
    /// Attitude hold authority: largest tilt of the lift by the cyclic (deg); the moment is
    /// bounded by lift x hub_height x sin(this).
    pub max_cyclic_deg: f64,
}

impl Default for ThrustParams {
    fn default() -> Self {
        Self {
            gain: 20.0,
            descent_rate: -0.1,
            release_s: 4.0,
            max_lift_ratio: 1.5,
            attitude_hold: false,
            hold_kp: 30.0,
            hold_kd: 3.0,
            hub_height: 0.3,
            max_cyclic_deg: 8.0,
        }
    }
}

/// Time integration scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Classical 4th-order Runge-Kutta (quaternion integrated as a 4-vector and re-normalised),
    /// joint torques held over the step.
    #[default]
    Rk4,
    /// Semi-implicit (symplectic) Euler: one evaluation per step, first order.
    SemiImplicitEuler,
    /// Leapfrog (velocity Verlet with the velocity extrapolated from the last two
    /// accelerations): one evaluation per step, second order.
    Leapfrog,
}

/// Every physical parameter of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Name of the parameter set.
    pub name: String,
    /// Integration step (s).
    pub dt: f64,
    /// Integration scheme.
    #[serde(default)]
    pub integrator: Integrator,
    /// Gravitational acceleration magnitude (m/s^2), acting along world -z.
    pub gravity: f64,
    /// Main body.
    pub body: BodyParams,
    /// Legs.
    pub legs: LegParams,
    /// Foot contact.
    pub foot_contact: FootContactParams,
    /// Body contact.
    pub body_contact: BodyContactParams,
    /// Thrust rig defaults (eq. 3.55).
    #[serde(default)]
    pub thrust: ThrustParams,
}

impl PlantParams {
    /// Load and validate a parameter file.
    pub fn load(path: impl AsRef<Path>) -> Result<PlantParams, ConfigError> {
        let path = path.as_ref();
        let source = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&source, &path.display().to_string())
    }

    /// Parse and validate parameters from TOML text; `file` names the source in errors.
    pub fn from_toml_str(source: &str, file: &str) -> Result<PlantParams, ConfigError> {
        let params: PlantParams =
            parse_toml(source).map_err(|(line, column, message)| ConfigError::Parse {
                file: file.to_string(),
                line,
                column,
                message,
            })?;
        params.check(file, Some(source))?;
        Ok(params)
    }

    /// The thesis simulation model (`config/plant/thesis.toml`): Table 5-1 legs, 3.5 kg, body
    /// 0.2 x 0.1 x 0.2 m, Table 5-4 / section 5.5.1 contact coefficients.
    pub fn thesis() -> PlantParams {
        Self::builtin(THESIS_TOML, "config/plant/thesis.toml")
    }

    /// The lab prototype (`config/plant/prototype.toml`): 3 kg, Appendix C links 0.093 / 0.096 m.
    pub fn prototype() -> PlantParams {
        Self::builtin(PROTOTYPE_TOML, "config/plant/prototype.toml")
    }

    /// The planar model's set (`config/plant/planar.toml`): Table 5-1 and the 5.4.1 ground.
    pub fn planar() -> PlantParams {
        Self::builtin(PLANAR_TOML, "config/plant/planar.toml")
    }

    /// A built-in set by name: "thesis", "prototype" or "planar".
    pub fn named(name: &str) -> Option<PlantParams> {
        match name {
            "thesis" => Some(Self::thesis()),
            "prototype" => Some(Self::prototype()),
            "planar" => Some(Self::planar()),
            _ => None,
        }
    }

    fn builtin(source: &str, file: &str) -> PlantParams {
        // The built-in files are checked by the test suite (`builtin_parameter_sets_parse`);
        // falling back keeps library code free of panics should one ever be broken.
        Self::from_toml_str(source, file).unwrap_or_else(|e| {
            tracing::error!("built-in plant parameters invalid: {e}");
            Self::fallback()
        })
    }

    /// Hard-coded copy of the thesis values, used only if a compiled-in file failed to parse.
    fn fallback() -> PlantParams {
        PlantParams {
            name: "thesis-fallback".to_string(),
            thrust: ThrustParams::default(),
            dt: 0.001,
            integrator: Integrator::Rk4,
            gravity: 9.81,
            body: BodyParams {
                mass: 2.5,
                size: [0.2, 0.1, 0.2],
                hip_offset: [0.1, 0.05, 0.1],
                rotor_mass: 0.0,
                rotor_radius: 0.489,
                rotor_height: 0.1,
            },
            legs: LegParams {
                upper_length: 0.0935,
                lower_length: 0.1045,
                upper_mass: 0.1,
                lower_mass: 0.15,
                link_thickness: 0.03,
                armature: 0.003,
                joint_damping: 0.0,
                stop_angle: 2.618,
                stop_stiffness: 50.0,
                stop_damping: 0.5,
            },
            foot_contact: FootContactParams {
                stiffness: 900.0,
                damping: 25.0,
                damping_depth: 0.002,
                tangential_stiffness: 900.0,
                tangential_damping: 25.0,
                mu_static: 0.8,
                mu_dynamic: 0.6,
            },
            body_contact: BodyContactParams {
                stiffness: 20_000.0,
                damping: 200.0,
                damping_depth: 0.001,
                mu: 0.5,
                slip_speed: 0.01,
            },
        }
    }

    /// Total mass of the system (kg): body, rotor and the eight links.
    pub fn total_mass(&self) -> f64 {
        self.body.mass + self.body.rotor_mass + 4.0 * (self.legs.upper_mass + self.legs.lower_mass)
    }

    /// Check that every value is finite and physically meaningful.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        self.check(file, None)
    }

    /// [`validate`](Self::validate), naming the line of a bad field when `source` is given.
    fn check(&self, file: &str, source: Option<&str>) -> Result<(), ConfigError> {
        let invalid = |field: &str, reason: &str| {
            // `body.size[0]` sits on the `size = ...` line of `[body]`.
            let line = source.map(|src| {
                let (section, key) = field.split_once('.').unwrap_or(("", field));
                let key = key.split('[').next().unwrap_or(key);
                crate::scenario::field_line(src, section, key)
            });
            ConfigError::Invalid {
                file: file.to_string(),
                line,
                field: field.to_string(),
                reason: reason.to_string(),
            }
        };
        let positive: [(&str, f64); 12] = [
            ("dt", self.dt),
            ("gravity", self.gravity),
            ("body.mass", self.body.mass),
            ("body.size[0]", self.body.size[0]),
            ("body.size[1]", self.body.size[1]),
            ("body.size[2]", self.body.size[2]),
            ("legs.upper_length", self.legs.upper_length),
            ("legs.lower_length", self.legs.lower_length),
            ("legs.upper_mass", self.legs.upper_mass),
            ("legs.lower_mass", self.legs.lower_mass),
            (
                "foot_contact.damping_depth",
                self.foot_contact.damping_depth,
            ),
            (
                "body_contact.damping_depth",
                self.body_contact.damping_depth,
            ),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(invalid(field, "must be finite and > 0"));
            }
        }
        let t = &self.thrust;
        let thrust_bounded: [(&str, f64, f64, f64); 8] = [
            ("thrust.gain", t.gain, 0.0, 1e4),
            ("thrust.descent_rate", t.descent_rate, -5.0, 5.0),
            ("thrust.release_s", t.release_s, 0.0, 60.0),
            ("thrust.max_lift_ratio", t.max_lift_ratio, 0.0, 10.0),
            ("thrust.hold_kp", t.hold_kp, 0.0, 1e3),
            ("thrust.hold_kd", t.hold_kd, 0.0, 1e3),
            ("thrust.hub_height", t.hub_height, 0.0, 5.0),
            ("thrust.max_cyclic_deg", t.max_cyclic_deg, 0.0, 45.0),
        ];
        for (field, value, lo, hi) in thrust_bounded {
            if !(value.is_finite() && (lo..=hi).contains(&value)) {
                return Err(invalid(
                    field,
                    "out of its range (see config/plant/thesis.toml)",
                ));
            }
        }
        let non_negative: [(&str, f64); 19] = [
            ("body.hip_offset[0]", self.body.hip_offset[0]),
            ("body.hip_offset[1]", self.body.hip_offset[1]),
            ("body.hip_offset[2]", self.body.hip_offset[2]),
            ("body.rotor_mass", self.body.rotor_mass),
            ("body.rotor_radius", self.body.rotor_radius),
            ("legs.link_thickness", self.legs.link_thickness),
            ("legs.armature", self.legs.armature),
            ("legs.joint_damping", self.legs.joint_damping),
            ("legs.stop_stiffness", self.legs.stop_stiffness),
            ("legs.stop_damping", self.legs.stop_damping),
            ("foot_contact.stiffness", self.foot_contact.stiffness),
            ("foot_contact.damping", self.foot_contact.damping),
            (
                "foot_contact.tangential_stiffness",
                self.foot_contact.tangential_stiffness,
            ),
            (
                "foot_contact.tangential_damping",
                self.foot_contact.tangential_damping,
            ),
            ("foot_contact.mu_static", self.foot_contact.mu_static),
            ("foot_contact.mu_dynamic", self.foot_contact.mu_dynamic),
            ("body_contact.stiffness", self.body_contact.stiffness),
            ("body_contact.damping", self.body_contact.damping),
            ("body_contact.mu", self.body_contact.mu),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(invalid(field, "must be finite and >= 0"));
            }
        }
        if !(self.body.rotor_height.is_finite()) {
            return Err(invalid("body.rotor_height", "must be finite"));
        }
        if !(self.legs.stop_angle.is_finite() && self.legs.stop_angle > 0.0) {
            return Err(invalid("legs.stop_angle", "must be finite and > 0"));
        }
        if !(self.body_contact.slip_speed.is_finite() && self.body_contact.slip_speed > 0.0) {
            return Err(invalid("body_contact.slip_speed", "must be finite and > 0"));
        }
        if self.foot_contact.mu_dynamic > self.foot_contact.mu_static {
            return Err(invalid(
                "foot_contact.mu_dynamic",
                "must not exceed foot_contact.mu_static",
            ));
        }
        if self.dt > 0.01 {
            return Err(invalid("dt", "must be <= 0.01 s for the stiff contacts"));
        }
        // Upper (and for dt lower) bounds: past them a value is a typo, and a tiny dt would
        // make a run of seconds take days.
        let bounded: [(&str, f64, f64, f64); 31] = [
            ("dt", self.dt, 1e-5, 0.01),
            ("gravity", self.gravity, 0.0, 100.0),
            ("body.mass", self.body.mass, 0.0, 1000.0),
            ("body.size[0]", self.body.size[0], 0.0, 5.0),
            ("body.size[1]", self.body.size[1], 0.0, 5.0),
            ("body.size[2]", self.body.size[2], 0.0, 5.0),
            ("body.hip_offset[0]", self.body.hip_offset[0], 0.0, 5.0),
            ("body.hip_offset[1]", self.body.hip_offset[1], 0.0, 5.0),
            ("body.hip_offset[2]", self.body.hip_offset[2], 0.0, 5.0),
            ("body.rotor_mass", self.body.rotor_mass, 0.0, 100.0),
            ("body.rotor_radius", self.body.rotor_radius, 0.0, 10.0),
            ("body.rotor_height", self.body.rotor_height, -5.0, 5.0),
            ("legs.upper_length", self.legs.upper_length, 0.0, 2.0),
            ("legs.lower_length", self.legs.lower_length, 0.0, 2.0),
            ("legs.upper_mass", self.legs.upper_mass, 0.0, 100.0),
            ("legs.lower_mass", self.legs.lower_mass, 0.0, 100.0),
            ("legs.link_thickness", self.legs.link_thickness, 0.0, 1.0),
            ("legs.armature", self.legs.armature, 0.0, 10.0),
            ("legs.joint_damping", self.legs.joint_damping, 0.0, 1e3),
            (
                "legs.stop_angle",
                self.legs.stop_angle,
                0.0,
                std::f64::consts::TAU,
            ),
            ("legs.stop_stiffness", self.legs.stop_stiffness, 0.0, 1e6),
            ("legs.stop_damping", self.legs.stop_damping, 0.0, 1e4),
            (
                "foot_contact.stiffness",
                self.foot_contact.stiffness,
                0.0,
                1e7,
            ),
            ("foot_contact.damping", self.foot_contact.damping, 0.0, 1e5),
            (
                "foot_contact.damping_depth",
                self.foot_contact.damping_depth,
                0.0,
                1.0,
            ),
            (
                "foot_contact.mu_static",
                self.foot_contact.mu_static,
                0.0,
                10.0,
            ),
            (
                "body_contact.stiffness",
                self.body_contact.stiffness,
                0.0,
                1e7,
            ),
            ("body_contact.damping", self.body_contact.damping, 0.0, 1e5),
            (
                "body_contact.damping_depth",
                self.body_contact.damping_depth,
                0.0,
                1.0,
            ),
            ("body_contact.mu", self.body_contact.mu, 0.0, 10.0),
            (
                "body_contact.slip_speed",
                self.body_contact.slip_speed,
                0.0,
                10.0,
            ),
        ];
        for (field, value, lo, hi) in bounded {
            if !(lo..=hi).contains(&value) {
                return Err(invalid(field, &format!("{value} is outside {lo}..={hi}")));
            }
        }
        let tangential = [
            (
                "foot_contact.tangential_stiffness",
                self.foot_contact.tangential_stiffness,
                1e7,
            ),
            (
                "foot_contact.tangential_damping",
                self.foot_contact.tangential_damping,
                1e5,
            ),
        ];
        for (field, value, hi) in tangential {
            if value > hi {
                return Err(invalid(field, &format!("{value} is outside 0..={hi}")));
            }
        }
        Ok(())
    }
}
