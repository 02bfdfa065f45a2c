//! The daemon configuration (`config/prototype.toml`, `config/sim.toml`).
//!
//! One TOML file describes one landing gear: how it is wired (`[link]`), how the Dynamixel bus is
//! driven (`[bus]`), the servos (`[servos]`), the leg geometry (`[kinematics]`, the controller's
//! [`LegGeometry`]), the controller (`[controller]`, [`ControllerConfig`]: gains, thresholds,
//! Moving Speeds, and in `[controller.estimator]` the IMU mounting and offsets) and the loop
//! (`[loop]`). Unknown keys are errors everywhere, so a typo never silently falls back to a
//! default. Each setting lives in exactly one place.
//!
//! [`DaemonConfig::load`] reports every problem as `file:line:column: message` (parse errors) or
//! `file:line: field: message` (semantic errors), so an editor can jump to it.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use landing_gear_protocol as protocol;
use protocol::link::Arrangement;

use crate::controller::config::ControllerConfig;
use crate::controller::kinematics::LegGeometry;
use crate::controller::{Controller, ControllerError};
use crate::safety::JointLimits;

/// Number of servos on the gear: four legs of hip + knee.
pub const SERVO_COUNT: usize = 8;

/// Index of a servo in every per-servo array: `2 * leg + joint` (legs LF, RF, LB, RB; joints hip,
/// knee), so the default IDs are `index + 1`.
pub const fn servo_index(leg: usize, joint: usize) -> usize {
    2 * leg + joint
}

/// Errors loading a daemon config. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read config: {source}")]
    Read {
        /// Config file.
        file: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax or schema error (unknown field, wrong type, missing field).
    #[error("{}", DisplayParse { file, line: *line, column: *column, field: field.as_deref(), message })]
    Parse {
        /// Config file.
        file: PathBuf,
        /// 1-based line of the offending text (0 when the parser gave no position).
        line: usize,
        /// 1-based column.
        column: usize,
        /// Dotted path of the key on that line (`link.baud`), when it could be located.
        field: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// The file parsed but a value is unacceptable.
    #[error("{}", DisplayInvalid { file, line: *line, field, message })]
    Invalid {
        /// Config file.
        file: PathBuf,
        /// 1-based line of the key, when it could be located.
        line: Option<usize>,
        /// Dotted path of the field (`servos.cw_limit[3]`).
        field: String,
        /// What is wrong.
        message: String,
    },
}

struct DisplayParse<'a> {
    file: &'a Path,
    line: usize,
    column: usize,
    field: Option<&'a str>,
    message: &'a str,
}

impl fmt::Display for DisplayParse<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}: ", self.file.display(), self.line, self.column)?;
        // Name the field unless the message already quotes the key (unknown/missing field).
        if let Some(field) = self.field {
            let key = field.rsplit('.').next().unwrap_or(field);
            if !self.message.contains(&format!("`{key}`")) {
                write!(f, "{field}: ")?;
            }
        }
        f.write_str(self.message)
    }
}

struct DisplayInvalid<'a> {
    file: &'a Path,
    line: Option<usize>,
    field: &'a str,
    message: &'a str,
}

impl fmt::Display for DisplayInvalid<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{}: ", self.file.display(), line)?,
            None => write!(f, "{}: ", self.file.display())?,
        }
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// `[link]`: ports and baud rates.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// Split or single link (`"split"` / `"single"`, the protocol crate's
    /// [`Arrangement`]).
    pub arrangement: Arrangement,
    /// Servo bus device (split arrangement).
    #[serde(default)]
    pub bus_path: Option<PathBuf>,
    /// Board telemetry device (split arrangement).
    #[serde(default)]
    pub telemetry_path: Option<PathBuf>,
    /// The one board device (single arrangement).
    #[serde(default)]
    pub single_path: Option<PathBuf>,
    /// Dynamixel bus baud rate; AX-18A default 1 Mbps. Used for the bus timing model.
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// Telemetry port baud rate (USB CDC ignores it; a pty accepts any).
    #[serde(default = "default_baud")]
    pub telemetry_baud: u32,
    /// Ask the serial driver for low latency (FTDI latency timer 1 ms). Best effort.
    #[serde(default = "default_true")]
    pub low_latency: bool,
}

/// `[bus]`: how requests are timed, retried and checked.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// Added to the computed wire time of every request (adapter latency, OS scheduling), µs.
    pub timeout_padding_us: u32,
    /// Extra attempts after a timeout or a corrupt reply (0 = try once).
    pub retries: u8,
    /// Return Delay Time the servos are expected to have, µs (EEPROM address 5 holds half of it).
    pub return_delay_us: u32,
    /// Status Return Level the servos are expected to have: 0 PING only, 1 + READ, 2 all.
    pub status_return_level: u8,
    /// Bus time per control cycle for reading present positions, µs.
    pub read_budget_us: u32,
    /// The adapter echoes our own bytes back (some half-duplex adapters do): remove them.
    pub echo_cancel: bool,
    /// Send each cycle's goal SYNC_WRITE twice (before and after the reads), for a noisy bus:
    /// nobody answers a SYNC_WRITE, so a lost copy is otherwise only replaced next cycle.
    #[serde(default)]
    pub repeat_goals: bool,
    /// Real time: put each cycle's Present Position reads just before the next sensor frame is
    /// due (so the next cycle's controller sees positions read a few ms before its frame), not
    /// right after the goals (positions nearly a period old at a low rate). Either way the
    /// cycle runs on its frame's arrival and the goals go out first.
    #[serde(default)]
    pub reads_before_frame: bool,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            timeout_padding_us: 3_000,
            retries: 2,
            return_delay_us: 500,
            status_return_level: 2,
            read_budget_us: 2_000,
            echo_cancel: false,
            repeat_goals: false,
            reads_before_frame: false,
        }
    }
}

/// `[servos]`: IDs, angle limits and model, in servo index order (see [`servo_index`]). The
/// Moving Speeds are controller settings (`[controller] speed_positioning`, `speed_landing`).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoConfig {
    /// Dynamixel IDs: LF hip, LF knee, RF hip, RF knee, LB hip, LB knee, RB hip, RB knee.
    pub ids: [u8; SERVO_COUNT],
    /// CW angle limits (ticks), the lower end of each joint's range.
    pub cw_limit: [u16; SERVO_COUNT],
    /// CCW angle limits (ticks), the upper end.
    pub ccw_limit: [u16; SERVO_COUNT],
    /// Model number every servo must report (AX-18A: 18).
    pub model_number: u16,
}

impl ServoConfig {
    /// The limits as the safety layer's [`JointLimits`] (same index order), whose
    /// [`clamp`](JointLimits::clamp) is the last step before goals reach the wire.
    pub fn joint_limits(&self) -> Result<JointLimits, crate::safety::SafetyError> {
        JointLimits::new(self.cw_limit, self.ccw_limit)
    }
}

impl Default for ServoConfig {
    fn default() -> Self {
        // The firmware's App. C servosLimits (thesis Table 4-3 prints slightly different
        // figures; docs/CONVENTIONS.md section 5), the same as `JointLimits::default`.
        Self {
            ids: [1, 2, 3, 4, 5, 6, 7, 8],
            cw_limit: [611, 51, 61, 512, 611, 51, 61, 512],
            ccw_limit: [963, 512, 413, 973, 963, 512, 413, 973],
            model_number: 18,
        }
    }
}

/// `[loop]`: control loop timing.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Control rate, Hz (thesis firmware: 20).
    pub rate_hz: u32,
    /// Telemetry silence after which the loop holds the legs and stops integrating, ms.
    pub telemetry_silence_ms: u32,
    /// Wait allowed for the first sensor frame after start before it counts as silence, ms.
    pub startup_grace_ms: u32,
    /// Sensor frames the board streams per control cycle: the daemon uses the newest, so a
    /// frame lost on a noisy link rarely costs the cycle its sample.
    pub frames_per_cycle: u8,
    /// Consecutive missed Present Position reads after which a servo counts as missing.
    pub missed_reads: u8,
    /// How far a present position may sit beyond the configured limits before it is a fault,
    /// ticks.
    pub limit_margin_ticks: u16,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20,
            telemetry_silence_ms: 250,
            startup_grace_ms: 1000,
            frames_per_cycle: 4,
            missed_reads: 5,
            limit_margin_ticks: 40,
        }
    }
}

/// The whole daemon config file.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// Ports and baud rates.
    pub link: LinkConfig,
    /// Bus timing and checks.
    #[serde(default)]
    pub bus: BusConfig,
    /// Servo IDs, limits and speeds.
    #[serde(default)]
    pub servos: ServoConfig,
    /// Leg link lengths and kinematic limits (required: they differ between the prototype and
    /// the thesis simulation).
    pub kinematics: LegGeometry,
    /// Controller settings, including the estimator's IMU mounting (defaults: the prototype
    /// preset, [`ControllerConfig::prototype`]).
    #[serde(default)]
    pub controller: ControllerConfig,
    /// Loop timing (`[loop]` in the file).
    #[serde(rename = "loop", default)]
    pub cycle: LoopConfig,
}

/// Telemetry baud rates accepted: a USB CDC port ignores the rate and a pty accepts any, so
/// only nonsense is refused (what a UART on the board could run).
const TELEMETRY_BAUD_MIN: u32 = 300;
/// See [`TELEMETRY_BAUD_MIN`].
const TELEMETRY_BAUD_MAX: u32 = 12_000_000;
fn default_baud() -> u32 {
    1_000_000
}

fn default_true() -> bool {
    true
}

impl DaemonConfig {
    /// Servos not fitted on this gear, bit `i` = servo index `i`: none on a four-legged gear,
    /// servos 4-7 (LB, RB) on the two-legged one (`[controller] legs = 2`).
    pub fn absent_servos(&self) -> u8 {
        if self.controller.legs == 2 {
            0xF0
        } else {
            0
        }
    }

    /// Reads, parses and validates `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let source = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&source, path)
    }

    /// Parses and validates `source`; `file` is only used to name the file in errors.
    pub fn from_toml_str(source: &str, file: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let file = file.as_ref();
        let config: Self = toml::from_str(source).map_err(|e| parse_error(source, file, &e))?;
        config.validate(source, file)?;
        Ok(config)
    }

    /// Control period derived from `[loop] rate_hz`.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / f64::from(self.cycle.rate_hz.max(1)))
    }

    /// Telemetry silence threshold.
    pub fn telemetry_silence(&self) -> Duration {
        Duration::from_millis(u64::from(self.cycle.telemetry_silence_ms))
    }

    /// Semantic checks the schema cannot express. `source` is used to find line numbers.
    fn validate(&self, source: &str, file: &Path) -> Result<(), ConfigError> {
        let bad =
            |section: &str, key: &str, suffix: String, message: String| ConfigError::Invalid {
                file: file.to_path_buf(),
                line: locate_key(source, section, key),
                field: format!("{section}.{key}{suffix}"),
                message,
            };

        // [link]
        let l = &self.link;
        match l.arrangement {
            Arrangement::Split => {
                if l.bus_path.is_none() {
                    return Err(bad(
                        "link",
                        "bus_path",
                        String::new(),
                        "required when arrangement = \"split\"".into(),
                    ));
                }
                if l.telemetry_path.is_none() {
                    return Err(bad(
                        "link",
                        "telemetry_path",
                        String::new(),
                        "required when arrangement = \"split\"".into(),
                    ));
                }
            }
            Arrangement::Single => {
                if l.single_path.is_none() {
                    return Err(bad(
                        "link",
                        "single_path",
                        String::new(),
                        "required when arrangement = \"single\"".into(),
                    ));
                }
            }
        }
        if protocol::ax18::units::ax18_baud_code(l.baud).is_none() {
            return Err(bad(
                "link",
                "baud",
                String::new(),
                format!(
                    "{} is not in the AX-18A's Baud Rate table; accepted rates: {}",
                    l.baud,
                    protocol::ax18::units::ax18_baud_list()
                ),
            ));
        }
        if !(TELEMETRY_BAUD_MIN..=TELEMETRY_BAUD_MAX).contains(&l.telemetry_baud) {
            return Err(bad(
                "link",
                "telemetry_baud",
                String::new(),
                format!(
                    "{} is outside {TELEMETRY_BAUD_MIN}..={TELEMETRY_BAUD_MAX} baud",
                    l.telemetry_baud
                ),
            ));
        }

        // [bus]
        let b = &self.bus;
        if b.status_return_level > 2 {
            return Err(bad(
                "bus",
                "status_return_level",
                String::new(),
                format!(
                    "{} is not a Status Return Level (0, 1 or 2)",
                    b.status_return_level
                ),
            ));
        }
        if b.return_delay_us > 508 || !b.return_delay_us.is_multiple_of(2) {
            return Err(bad(
                "bus",
                "return_delay_us",
                String::new(),
                format!(
                    "{} µs is not representable (0..=508 in steps of 2 µs)",
                    b.return_delay_us
                ),
            ));
        }
        if b.retries > 10 {
            return Err(bad(
                "bus",
                "retries",
                String::new(),
                format!("{} retries is unreasonable (max 10)", b.retries),
            ));
        }
        if !(1..=1_000_000).contains(&b.read_budget_us) {
            return Err(bad(
                "bus",
                "read_budget_us",
                String::new(),
                format!("{} µs is outside 1..=1000000", b.read_budget_us),
            ));
        }
        if b.timeout_padding_us > 1_000_000 {
            return Err(bad(
                "bus",
                "timeout_padding_us",
                String::new(),
                "must be at most 1 s".into(),
            ));
        }

        // [servos]
        let s = &self.servos;
        let mut seen = HashSet::new();
        for (i, &id) in s.ids.iter().enumerate() {
            if id > protocol::dxl::MAX_ID {
                return Err(bad(
                    "servos",
                    "ids",
                    format!("[{i}]"),
                    format!("{id} is not a servo ID (0..=253)"),
                ));
            }
            if !seen.insert(id) {
                return Err(bad(
                    "servos",
                    "ids",
                    format!("[{i}]"),
                    format!("ID {id} appears twice; the eight IDs must be distinct"),
                ));
            }
        }
        for i in 0..SERVO_COUNT {
            let (cw, ccw) = (s.cw_limit[i], s.ccw_limit[i]);
            if ccw > 1023 {
                return Err(bad(
                    "servos",
                    "ccw_limit",
                    format!("[{i}]"),
                    format!("{ccw} is beyond 1023 ticks"),
                ));
            }
            if cw >= ccw {
                return Err(bad(
                    "servos",
                    "cw_limit",
                    format!("[{i}]"),
                    format!("CW limit {cw} must be below the CCW limit {ccw}"),
                ));
            }
        }

        // [loop]
        if !(1..=1000).contains(&self.cycle.rate_hz) {
            return Err(bad(
                "loop",
                "rate_hz",
                String::new(),
                format!("{} Hz is outside 1..=1000", self.cycle.rate_hz),
            ));
        }
        if !(1..=60_000).contains(&self.cycle.telemetry_silence_ms) {
            return Err(bad(
                "loop",
                "telemetry_silence_ms",
                String::new(),
                format!(
                    "{} ms is outside 1..=60000",
                    self.cycle.telemetry_silence_ms
                ),
            ));
        }
        if self.cycle.startup_grace_ms > 60_000 {
            return Err(bad(
                "loop",
                "startup_grace_ms",
                String::new(),
                format!("{} ms is outside 0..=60000", self.cycle.startup_grace_ms),
            ));
        }
        if !(1..=10).contains(&self.cycle.frames_per_cycle) {
            return Err(bad(
                "loop",
                "frames_per_cycle",
                String::new(),
                format!("{} is outside 1..=10", self.cycle.frames_per_cycle),
            ));
        }
        if !(1..=100).contains(&self.cycle.missed_reads) {
            return Err(bad(
                "loop",
                "missed_reads",
                String::new(),
                format!("{} is outside 1..=100", self.cycle.missed_reads),
            ));
        }
        if self.cycle.limit_margin_ticks > 100 {
            return Err(bad(
                "loop",
                "limit_margin_ticks",
                String::new(),
                format!("{} ticks is outside 0..=100", self.cycle.limit_margin_ticks),
            ));
        }

        // [kinematics] and [controller]: the controller's own checks (reachability of every
        // pose, gain domains), reported against this file.
        if let Err(e) = Controller::new(&self.controller, &self.kinematics) {
            return Err(match e {
                ControllerError::InvalidConfig { field, reason } => {
                    let (section, key) = match field.rsplit_once('.') {
                        Some((sub, key)) => (format!("controller.{sub}"), key),
                        None => ("controller".to_string(), field),
                    };
                    ConfigError::Invalid {
                        file: file.to_path_buf(),
                        line: locate_key(source, &section, key),
                        field: format!("{section}.{key}"),
                        message: reason.to_string(),
                    }
                }
                ControllerError::Geometry(g) => ConfigError::Invalid {
                    file: file.to_path_buf(),
                    line: locate_header(source, "kinematics"),
                    field: "kinematics".to_string(),
                    message: g.to_string(),
                },
            });
        }
        Ok(())
    }
}

fn parse_error(source: &str, file: &Path, e: &toml::de::Error) -> ConfigError {
    let (line, column, field) = match e.span() {
        Some(span) => {
            let (line, column) = line_col(source, span.start);
            (line, column, field_at_line(source, line))
        }
        None => (0, 0, None),
    };
    ConfigError::Parse {
        file: file.to_path_buf(),
        line,
        column,
        field,
        message: e.message().trim_end().to_string(),
    }
}

/// 1-based line and column (in characters) of byte offset `pos`.
fn line_col(source: &str, pos: usize) -> (usize, usize) {
    let pos = pos.min(source.len());
    let before = source.get(..pos).unwrap_or(source);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before.get(line_start..).map_or(0, |s| s.chars().count()) + 1;
    (line, column)
}

/// The table header a line is in and the key it (or, for a continuation line, the nearest line
/// above it) assigns: `link.baud`. Best effort: dotted keys and inline tables are not resolved.
/// A header line (even a broken one such as `[servos`) assigns no key: `None`, so a syntax
/// error in it never names the key of the line above.
fn field_at_line(source: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = source.lines().collect();
    let at = lines
        .get(line.checked_sub(1)?)
        .map(|l| strip_comment(l).trim())?;
    if at.starts_with('[') {
        return None;
    }
    let mut key = None;
    for idx in (0..line.min(lines.len())).rev() {
        let text = strip_comment(lines[idx]).trim();
        if let Some(header) = table_header(text) {
            return Some(match key {
                Some(k) => format!("{header}.{k}"),
                None => header.to_string(),
            });
        }
        if key.is_none() {
            if let Some(k) = assigned_key(text) {
                key = Some(k.to_string());
            }
        }
    }
    key
}

/// Line (1-based) of the `[section]` header.
fn locate_header(source: &str, section: &str) -> Option<usize> {
    source
        .lines()
        .position(|raw| table_header(strip_comment(raw).trim()) == Some(section))
        .map(|i| i + 1)
}

/// Line (1-based) where `key` is assigned inside `[section]`.
fn locate_key(source: &str, section: &str, key: &str) -> Option<usize> {
    let mut current = String::new();
    for (idx, raw) in source.lines().enumerate() {
        let text = strip_comment(raw).trim();
        if let Some(header) = table_header(text) {
            current = header.to_string();
        } else if current == section && assigned_key(text) == Some(key) {
            return Some(idx + 1);
        }
    }
    None
}

fn strip_comment(line: &str) -> &str {
    // Good enough for config files: '#' inside strings is not expected in our keys' lines.
    line.split('#').next().unwrap_or("")
}

fn table_header(text: &str) -> Option<&str> {
    let inner = text.strip_prefix('[')?.strip_suffix(']')?;
    let inner = inner.trim_start_matches('[').trim_end_matches(']').trim();
    (!inner.is_empty()).then_some(inner)
}

fn assigned_key(text: &str) -> Option<&str> {
    let (key, _) = text.split_once('=')?;
    let key = key.trim();
    let ok = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.');
    ok.then_some(key)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_from_one() {
        let s = "a = 1\nbb = 2\n";
        assert_eq!(line_col(s, 0), (1, 1));
        assert_eq!(line_col(s, 6), (2, 1));
        assert_eq!(line_col(s, 9), (2, 4));
    }

    #[test]
    fn field_at_line_finds_section_and_key() {
        let s = "[link]\n# c\nbaud = 1\nids = [\n 1,\n]\n";
        assert_eq!(field_at_line(s, 3).as_deref(), Some("link.baud"));
        assert_eq!(field_at_line(s, 5).as_deref(), Some("link.ids"));
        assert_eq!(field_at_line(s, 1), None, "a header assigns no key");
        assert_eq!(field_at_line("[a]\nk = 1\n[servos\n", 3), None);
        assert_eq!(locate_key(s, "link", "ids"), Some(4));
    }
}
