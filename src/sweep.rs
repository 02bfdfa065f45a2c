//! `landing-gear sweep`: many lockstep landings over a grid of a scenario's parameters, in
//! parallel, over the in-memory wire; one CSV row per landing and the landing-envelope figure.
//!
//! The grid is the cartesian product of the controllers, each `--vary KEY=SPEC` (first key
//! outermost) and the seeds (innermost). Row `index` numbers it in that order, so a shard
//! (`--shard K/N`: the rows with `index % N == K - 1`), a resumed run (rows already in
//! `results.csv` are skipped) and `sweep merge` all agree on what a row is. At the end the file
//! is rewritten sorted by index: sharded and merged results equal an unsharded run row for row.
//!
//! A varied key is `section.key` of the scenario file (`terrain.angle_deg`, `rig.rate`, ...): the
//! value is written into the scenario's TOML and the scenario is parsed and validated again, so
//! an unknown key or a value out of its range is the scenario's own error, reported against the
//! `--vary` argument (exit code 2).

use std::collections::{BTreeMap, BTreeSet};
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use landing_gear_hil::plant::Integrator;
use landing_gear_hil::scenario::{Scenario, ScenarioError};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::controller::AttitudeLaw;
use crate::land::{land, IntegratorArg, LandOptions, LandPlan, LandSummary, Wire};

/// Most values one `--vary` key may take.
pub const MAX_VALUES_PER_KEY: usize = 10_000;
/// Most landings one sweep may define.
pub const MAX_LANDINGS: usize = 1_000_000;
/// Most seeds.
pub const MAX_SEEDS: u64 = 10_000;
/// Most worker threads.
pub const MAX_JOBS: usize = 256;
/// Most shards.
pub const MAX_SHARDS: usize = 100_000;

const RESULTS: &str = "results.csv";
const DEFINITION: &str = "sweep.json";

/// Errors of `sweep`.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// Bad usage: a flag out of range, an unknown key, a mismatched output directory (exit 2).
    #[error("{0}")]
    Usage(String),
    /// The scenario, or a varied scenario, is invalid (exit 2).
    #[error(transparent)]
    Scenario(#[from] landing_gear_hil::scenario::ScenarioError),
    /// `land` refused the plan (exit 2).
    #[error(transparent)]
    Land(#[from] crate::land::LandError),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The CSV could not be read or written.
    #[error("{}: {source}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// The CSV error.
        #[source]
        source: csv::Error,
    },
    /// The figure could not be drawn.
    #[error("{}: {message}", path.display())]
    Plot {
        /// The figure file.
        path: PathBuf,
        /// What plotters said.
        message: String,
    },
    /// The worker pool could not be built.
    #[error("worker pool: {0}")]
    Pool(#[from] rayon::ThreadPoolBuildError),
}

impl SweepError {
    /// 2 for usage, scenario and plan errors, 1 otherwise (files, figure).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_) | Self::Scenario(_) | Self::Land(_) => 2,
            _ => 1,
        }
    }
}

fn usage(msg: impl Into<String>) -> SweepError {
    SweepError::Usage(msg.into())
}

/// One varied key and its values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vary {
    /// `section.key` in the scenario file.
    pub key: String,
    /// The values, in grid order.
    pub values: Vec<f64>,
}

/// Parses `KEY=A:B:STEP` (inclusive), `KEY=a,b,c` or `KEY=v`.
pub fn parse_vary(spec: &str) -> Result<Vary, SweepError> {
    let (key, values) = spec
        .split_once('=')
        .ok_or_else(|| usage(format!("--vary {spec}: expected KEY=A:B:STEP or KEY=a,b,c")))?;
    let key = key.trim();
    if key.split('.').count() != 2 || key.split('.').any(str::is_empty) {
        return Err(usage(format!(
            "--vary {spec}: the key must be section.key of the scenario file (e.g. terrain.angle_deg)"
        )));
    }
    let num = |s: &str| -> Result<f64, SweepError> {
        let v: f64 = s
            .trim()
            .parse()
            .map_err(|_| usage(format!("--vary {spec}: `{s}` is not a number")))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(usage(format!("--vary {spec}: `{s}` is not finite")))
        }
    };
    let values: Vec<f64> = if values.contains(':') {
        let parts: Vec<&str> = values.split(':').collect();
        let [a, b, step] = parts[..] else {
            return Err(usage(format!("--vary {spec}: a range is A:B:STEP")));
        };
        let (a, b, step) = (num(a)?, num(b)?, num(step)?);
        if step <= 0.0 || b < a {
            return Err(usage(format!(
                "--vary {spec}: a range needs STEP > 0 and B >= A"
            )));
        }
        let n = ((b - a) / step + 1e-9).floor() + 1.0;
        if n > MAX_VALUES_PER_KEY as f64 {
            return Err(usage(format!(
                "--vary {spec}: {n} values, at most {MAX_VALUES_PER_KEY} per key"
            )));
        }
        // Computed from the index, not accumulated: 0:26:0.1 gives 2.6, not 2.6000000000000005.
        (0..n as usize)
            .map(|i| round12(a + i as f64 * step))
            .collect()
    } else {
        values.split(',').map(num).collect::<Result<_, _>>()?
    };
    if values.is_empty() || values.len() > MAX_VALUES_PER_KEY {
        return Err(usage(format!(
            "--vary {spec}: 1 to {MAX_VALUES_PER_KEY} values"
        )));
    }
    Ok(Vary {
        key: key.to_owned(),
        values,
    })
}

fn round12(v: f64) -> f64 {
    (v * 1e12).round() / 1e12
}

/// Parses `A..B` (inclusive) or `a,b,c`.
pub fn parse_seeds(spec: &str) -> Result<Vec<u64>, SweepError> {
    let seed = |s: &str| -> Result<u64, SweepError> {
        s.trim().parse().map_err(|_| {
            usage(format!(
                "--seeds {spec}: `{s}` is not a non-negative integer"
            ))
        })
    };
    let seeds: Vec<u64> = if let Some((a, b)) = spec.split_once("..") {
        let (a, b) = (seed(a)?, seed(b)?);
        if b < a || b - a >= MAX_SEEDS {
            return Err(usage(format!(
                "--seeds {spec}: A..B needs B >= A and at most {MAX_SEEDS} seeds"
            )));
        }
        (a..=b).collect()
    } else {
        spec.split(',').map(seed).collect::<Result<_, _>>()?
    };
    if seeds.is_empty() || seeds.len() as u64 > MAX_SEEDS {
        return Err(usage(format!("--seeds {spec}: 1 to {MAX_SEEDS} seeds")));
    }
    Ok(seeds)
}

/// Parses `K/N` (1 <= K <= N).
pub fn parse_shard(spec: &str) -> Result<(usize, usize), SweepError> {
    let bad = || {
        usage(format!(
            "--shard {spec}: expected K/N with 1 <= K <= N <= {MAX_SHARDS}"
        ))
    };
    let (k, n) = spec.split_once('/').ok_or_else(bad)?;
    let k: usize = k.trim().parse().map_err(|_| bad())?;
    let n: usize = n.trim().parse().map_err(|_| bad())?;
    if k == 0 || k > n || n > MAX_SHARDS {
        return Err(bad());
    }
    Ok((k, n))
}

/// Parses `pd,smc,super-twisting`.
pub fn parse_controllers(spec: &str) -> Result<Vec<AttitudeLaw>, SweepError> {
    let laws: Vec<AttitudeLaw> = spec
        .split(',')
        .map(|c| match c.trim() {
            "pd" => Ok(AttitudeLaw::Pd),
            "smc" => Ok(AttitudeLaw::Smc),
            "super-twisting" => Ok(AttitudeLaw::SuperTwisting),
            other => Err(usage(format!(
                "--controller {other}: expected pd, smc or super-twisting"
            ))),
        })
        .collect::<Result<_, _>>()?;
    let unique: BTreeSet<String> = laws.iter().map(|l| law_name(*l).to_owned()).collect();
    if unique.len() != laws.len() {
        return Err(usage(format!("--controller {spec}: a controller twice")));
    }
    Ok(laws)
}

fn law_name(law: AttitudeLaw) -> &'static str {
    match law {
        AttitudeLaw::Pd => "pd",
        AttitudeLaw::Smc => "smc",
        AttitudeLaw::SuperTwisting => "super-twisting",
    }
}

/// What a sweep covers; stored as `DIR/sweep.json` so a rerun or a merge can check it is the
/// same sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepDef {
    /// Scenario name or file, as given.
    pub scenario: String,
    /// Controllers, in grid order.
    pub controllers: Vec<String>,
    /// Varied keys, first outermost.
    pub vary: Vec<Vary>,
    /// Seeds, innermost.
    pub seeds: Vec<u64>,
    /// Plant integrator override (`--integrator`); absent in files of sweeps without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator: Option<Integrator>,
}

impl SweepDef {
    /// Landings in the whole grid.
    pub fn len(&self) -> usize {
        self.controllers.len()
            * self.vary.iter().map(|v| v.values.len()).product::<usize>()
            * self.seeds.len()
    }

    /// True when the grid is empty (it never is after [`SweepArgs::definition`]).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row `index` of the grid: (controller, one value per varied key, seed).
    pub fn point(&self, index: usize) -> (String, Vec<f64>, u64) {
        let mut rest = index;
        let seed = self.seeds[rest % self.seeds.len()];
        rest /= self.seeds.len();
        let mut values = vec![0.0; self.vary.len()];
        for (slot, v) in values.iter_mut().zip(&self.vary).rev() {
            *slot = v.values[rest % v.values.len()];
            rest /= v.values.len();
        }
        let controller = self.controllers[rest % self.controllers.len()].clone();
        (controller, values, seed)
    }
}

/// Arguments of `landing-gear sweep`.
#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepArgs {
    /// Join shards: `sweep merge DIR1 DIR2 ... --out DIR`.
    #[command(subcommand)]
    pub merge: Option<SweepCommand>,
    /// Built-in scenario (flat, slope20, steps12) or a scenario file.
    #[arg(long, value_name = "NAME|FILE", default_value = "slope20")]
    pub scenario: String,
    /// Output directory (results.csv, sweep.json, envelope.png, envelope.svg).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// A scenario key to vary: `section.key=A:B:STEP` (inclusive) or `section.key=a,b,c`;
    /// repeatable (first key outermost).
    #[arg(long, value_name = "KEY=SPEC")]
    pub vary: Vec<String>,
    /// Controllers, comma-separated: pd, smc, super-twisting.
    #[arg(long, value_name = "LIST", default_value = "pd")]
    pub controller: String,
    /// Seeds: `A..B` (inclusive) or `a,b,c`.
    #[arg(long, value_name = "SPEC", default_value = "1")]
    pub seeds: String,
    /// Worker threads (1..=256), each a landing at a time on its own current-thread runtime.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub jobs: usize,
    /// Run only the rows with `index % N == K - 1` (1 <= K <= N), e.g. one Slurm array task.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Plant integrator (default: the scenario's plant file, RK4 for the built-in sets);
    /// leapfrog sweeps about 1.7x as fast (the README's Benchmarks table).
    #[arg(long, value_enum)]
    pub integrator: Option<IntegratorArg>,
}

/// `sweep` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum SweepCommand {
    /// Join the results of shards into one directory (rows sorted by index, figure redrawn).
    Merge {
        /// Shard output directories.
        #[arg(required = true, value_name = "DIR")]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
}

impl SweepArgs {
    /// Checks every flag and builds the grid's definition.
    pub fn definition(&self) -> Result<SweepDef, SweepError> {
        let controllers = parse_controllers(&self.controller)?;
        let vary: Vec<Vary> = self
            .vary
            .iter()
            .map(|s| parse_vary(s))
            .collect::<Result<_, _>>()?;
        let keys: BTreeSet<&str> = vary.iter().map(|v| v.key.as_str()).collect();
        if keys.len() != vary.len() {
            return Err(usage("--vary: a key twice"));
        }
        let seeds = parse_seeds(&self.seeds)?;
        let mut total = controllers.len() as f64 * seeds.len() as f64;
        for v in &vary {
            total *= v.values.len() as f64;
        }
        if total > MAX_LANDINGS as f64 {
            return Err(usage(format!(
                "the grid has {total} landings, at most {MAX_LANDINGS}"
            )));
        }
        Ok(SweepDef {
            scenario: self.scenario.clone(),
            controllers: controllers
                .into_iter()
                .map(|l| law_name(l).to_owned())
                .collect(),
            vary,
            seeds,
            integrator: self.integrator.map(Into::into),
        })
    }
}

/// A scenario with `values` written into its `keys` and validated again.
fn varied(base: &Scenario, vary: &[Vary], values: &[f64]) -> Result<Scenario, SweepError> {
    if vary.is_empty() {
        return Ok(base.clone());
    }
    let mut doc: toml::Table =
        toml::from_str(base.source()).map_err(|e| usage(format!("{}: {e}", base.source_name)))?;
    for (v, value) in vary.iter().zip(values) {
        let (section, key) = v.key.split_once('.').unwrap_or((&v.key, ""));
        let table = doc
            .entry(section.to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| usage(format!("--vary {}: `{section}` is not a section", v.key)))?;
        let integral = value.fract() == 0.0 && value.abs() < 9.0e15;
        let new = match table.get(key) {
            Some(toml::Value::Integer(_)) if integral => toml::Value::Integer(*value as i64),
            Some(toml::Value::Integer(_) | toml::Value::Float(_)) | None => {
                toml::Value::Float(*value)
            }
            Some(_) => {
                return Err(usage(format!(
                    "--vary {}: the scenario's value is not a number",
                    v.key
                )))
            }
        };
        table.insert(key.to_owned(), new);
    }
    let text = toml::to_string(&doc).map_err(|e| usage(format!("--vary: {e}")))?;
    let label: Vec<String> = vary
        .iter()
        .zip(values)
        .map(|(v, x)| format!("{}={x}", v.key))
        .collect();
    let mut s = Scenario::from_toml_str(
        &text,
        &format!("{} with {}", base.source_name, label.join(", ")),
    )?;
    s.base_dir = base.base_dir.clone();
    // The file's text does not hold an `--integrator` override.
    if let Some(integrator) = base.plant.integrator {
        s.set_integrator(integrator)?;
    }
    Ok(s)
}

/// A varied scenario's parse or validation error, named by the `--vary` argument as the user
/// gave it: its line and column would point into the TOML [`varied`] wrote, which the user
/// never saw. The argument whose key the error names is blamed, else every `--vary`.
fn blame_vary(e: SweepError, given: &[String], vary: &[Vary]) -> SweepError {
    let (what, field) = match &e {
        SweepError::Scenario(ScenarioError::Parse { message, .. }) => (message.clone(), None),
        SweepError::Scenario(ScenarioError::Invalid { field, reason, .. }) => {
            (format!("field `{field}`: {reason}"), Some(field.as_str()))
        }
        _ => return e,
    };
    let names = |v: &Vary| match field {
        Some(f) => v.key == f,
        None => v
            .key
            .split('.')
            .any(|part| what.contains(&format!("`{part}`"))),
    };
    let mut blamed: Vec<&str> = given
        .iter()
        .zip(vary)
        .filter(|(_, v)| names(v))
        .map(|(g, _)| g.as_str())
        .collect();
    if blamed.is_empty() {
        blamed = given.iter().map(String::as_str).collect();
    }
    let args: Vec<String> = blamed.iter().map(|g| format!("--vary {g}")).collect();
    usage(format!("{}: {what}", args.join(", ")))
}

/// The CSV columns of a summary: every field, nested ones flattened with dots (fixed arrays by
/// index); the lists of varying length (`faults`, `servos_faulted_at_end`, `saturated_legs`) as
/// one JSON cell each.
fn summary_columns() -> Vec<String> {
    // Every optional field present, so that every column appears.
    let template = LandSummary {
        touchdown_s: [Some(0.0); 4],
        all_down_s: Some(0.0),
        lock_s: Some(0.0),
        touchdown_to_lock_s: Some(0.0),
        fsr_at_lock: Some([0.0; 4]),
        foot_forces_at_lock_n: Some([0.0; 4]),
        error: Some(String::new()),
        body_contact_s: Some(0.0),
        after_lock: Some(crate::land::AfterLock::default()),
        ..LandSummary::default()
    };
    flatten_summary(&template).into_keys().collect::<Vec<_>>()
}

const JSON_CELLS: [&str; 3] = ["faults", "servos_faulted_at_end", "saturated_legs"];

fn flatten_summary(s: &LandSummary) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(s) {
        for (k, v) in m {
            if JSON_CELLS.contains(&k.as_str()) {
                out.insert(k, v.to_string());
            } else {
                flatten(&k, &v, &mut out);
            }
        }
    }
    out
}

fn flatten(prefix: &str, v: &serde_json::Value, out: &mut BTreeMap<String, String>) {
    use serde_json::Value as V;
    match v {
        V::Object(m) => {
            for (k, x) in m {
                flatten(&format!("{prefix}.{k}"), x, out);
            }
        }
        V::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten(&format!("{prefix}.{i}"), x, out);
            }
        }
        V::Null => {
            out.insert(prefix.to_owned(), String::new());
        }
        V::String(s) => {
            out.insert(prefix.to_owned(), s.clone());
        }
        other => {
            out.insert(prefix.to_owned(), other.to_string());
        }
    }
}

fn header(def: &SweepDef) -> Vec<String> {
    let mut h = vec!["index".to_owned(), "seed".to_owned()];
    h.extend(def.vary.iter().map(|v| v.key.clone()));
    // The summary's own `controller` column names the law.
    h.extend(summary_columns());
    h
}

fn row(def: &SweepDef, index: usize, values: &[f64], seed: u64, s: &LandSummary) -> Vec<String> {
    let flat = flatten_summary(s);
    let mut r = vec![index.to_string(), seed.to_string()];
    r.extend(values.iter().map(|v| v.to_string()));
    r.extend(
        summary_columns()
            .iter()
            .map(|c| flat.get(c).cloned().unwrap_or_default()),
    );
    debug_assert_eq!(r.len(), header(def).len());
    r
}

/// CSV rows by their grid index.
type Rows = BTreeMap<usize, Vec<String>>;

/// Reads `DIR/results.csv`: its header and rows by index (none when the file does not exist).
fn read_results(dir: &Path) -> Result<Option<(Vec<String>, Rows)>, SweepError> {
    let path = dir.join(RESULTS);
    if !path.exists() {
        return Ok(None);
    }
    let csv_err = |source| SweepError::Csv {
        path: path.clone(),
        source,
    };
    let mut reader = csv::Reader::from_path(&path).map_err(csv_err)?;
    let head: Vec<String> = reader
        .headers()
        .map_err(csv_err)?
        .iter()
        .map(str::to_owned)
        .collect();
    let mut rows = BTreeMap::new();
    for rec in reader.records() {
        // A run killed mid-row leaves a short last line: that row is run again.
        let Ok(rec) = rec else { continue };
        if rec.len() != head.len() {
            continue;
        }
        let Some(index) = rec.get(0).and_then(|i| i.parse::<usize>().ok()) else {
            continue;
        };
        rows.insert(index, rec.iter().map(str::to_owned).collect());
    }
    Ok(Some((head, rows)))
}

fn write_sorted(
    dir: &Path,
    head: &[String],
    rows: &BTreeMap<usize, Vec<String>>,
) -> Result<(), SweepError> {
    let path = dir.join(RESULTS);
    let tmp = dir.join(format!("{RESULTS}.tmp"));
    let csv_err = |source| SweepError::Csv {
        path: tmp.clone(),
        source,
    };
    let mut w = csv::Writer::from_path(&tmp).map_err(csv_err)?;
    w.write_record(head).map_err(csv_err)?;
    for r in rows.values() {
        w.write_record(r).map_err(csv_err)?;
    }
    w.flush().map_err(|source| SweepError::Io {
        path: tmp.clone(),
        source,
    })?;
    drop(w);
    std::fs::rename(&tmp, &path).map_err(|source| SweepError::Io { path, source })
}

fn read_def(dir: &Path) -> Result<Option<SweepDef>, SweepError> {
    let path = dir.join(DEFINITION);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| usage(format!("{}: {e}", path.display()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(SweepError::Io { path, source }),
    }
}

fn write_def(dir: &Path, def: &SweepDef) -> Result<(), SweepError> {
    let path = dir.join(DEFINITION);
    let text = serde_json::to_string_pretty(def).map_err(|e| usage(e.to_string()))?;
    std::fs::write(&path, text + "\n").map_err(|source| SweepError::Io { path, source })
}

/// What a sweep run did.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepReport {
    /// Landings in the whole grid.
    pub total: usize,
    /// Landings in this shard.
    pub in_shard: usize,
    /// Rows found already written (resume) and skipped.
    pub skipped: usize,
    /// Landings run now.
    pub ran: usize,
    /// Of those, how many locked.
    pub locked: usize,
    /// Wall time of the landings run now.
    pub wall: Duration,
    /// Worker threads.
    pub jobs: usize,
}

impl SweepReport {
    /// Landings per second of wall time (0 when none ran).
    pub fn rate(&self) -> f64 {
        if self.ran == 0 || self.wall.is_zero() {
            0.0
        } else {
            self.ran as f64 / self.wall.as_secs_f64()
        }
    }
}

thread_local! {
    /// Each worker's runtime: simulator and daemon as tasks on that worker's one thread.
    static RUNTIME: std::cell::RefCell<Option<tokio::runtime::Runtime>> =
        const { std::cell::RefCell::new(None) };
}

fn land_here(plan: &LandPlan) -> Result<LandSummary, crate::land::LandError> {
    RUNTIME.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.is_none() {
            let rt = crate::land::memory_runtime(false)
                .map_err(|e| crate::land::LandError::Sim(format!("runtime: {e}")))?;
            *slot = Some(rt);
        }
        let Some(rt) = slot.as_ref() else {
            return Err(crate::land::LandError::Sim("no runtime".to_owned()));
        };
        let (_stop_tx, stop) = tokio::sync::watch::channel(false);
        rt.block_on(land(plan, None, &stop))
    })
}

/// Runs the sweep `args` describes (its shard, skipping rows already written) and writes
/// `results.csv`, `sweep.json` and the envelope figure into `--out`.
pub fn run_sweep(args: &SweepArgs) -> Result<SweepReport, SweepError> {
    let out = args
        .out
        .clone()
        .ok_or_else(|| usage("sweep: --out DIR is required"))?;
    if !(1..=MAX_JOBS).contains(&args.jobs) {
        return Err(usage(format!(
            "--jobs {}: must be 1..={MAX_JOBS}",
            args.jobs
        )));
    }
    let (k, n) = match &args.shard {
        Some(s) => parse_shard(s)?,
        None => (1, 1),
    };
    let def = args.definition()?;
    let mut base = Scenario::resolve(&def.scenario)?;
    if let Some(integrator) = def.integrator {
        base.set_integrator(integrator)?;
    }
    // Every grid point's scenario is built (and so validated) before the first landing.
    let mut points = Vec::new();
    let total = def.len();
    for index in (0..total).filter(|i| i % n == k - 1) {
        let (controller, values, seed) = def.point(index);
        points.push((index, controller, values, seed));
    }
    let mut scenarios: BTreeMap<String, Scenario> = BTreeMap::new();
    for (_, _, values, _) in &points {
        let key = format!("{values:?}");
        if let std::collections::btree_map::Entry::Vacant(slot) = scenarios.entry(key) {
            let s = varied(&base, &def.vary, values)
                .map_err(|e| blame_vary(e, &args.vary, &def.vary))?;
            slot.insert(s);
        }
    }
    let template = LandOptions {
        scenario: def.scenario.clone(),
        wire: Wire::Memory,
        integrator: def.integrator,
        ..LandOptions::default()
    }
    .plan()?;

    std::fs::create_dir_all(&out).map_err(|source| SweepError::Io {
        path: out.clone(),
        source,
    })?;
    let head = header(&def);
    let mut done: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    if let Some(prev) = read_def(&out)? {
        if prev != def {
            return Err(usage(format!(
                "{}: holds another sweep ({}); use another --out",
                out.display(),
                out.join(DEFINITION).display()
            )));
        }
    }
    if let Some((prev_head, rows)) = read_results(&out)? {
        if prev_head != head {
            return Err(usage(format!(
                "{}: its columns differ from this sweep's; use another --out",
                out.join(RESULTS).display()
            )));
        }
        done = rows;
    }
    write_def(&out, &def)?;
    let todo: Vec<_> = points
        .iter()
        .filter(|(i, ..)| !done.contains_key(i))
        .collect();
    let skipped = points.len() - todo.len();

    // Rows go to the file as they finish (a killed run resumes from them); sorted at the end.
    let path = out.join(RESULTS);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|source| SweepError::Io {
            path: path.clone(),
            source,
        })?;
    let fresh = done.is_empty() && file.metadata().map(|m| m.len() == 0).unwrap_or(true);
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(file);
    let csv_err = |source| SweepError::Csv {
        path: path.clone(),
        source,
    };
    if fresh {
        writer.write_record(&head).map_err(csv_err)?;
        writer.flush().map_err(|source| SweepError::Io {
            path: path.clone(),
            source,
        })?;
    }

    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    if std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} landings, {per_sec}, ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }

    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs)
        .thread_name(|i| format!("lg-sweep-{i}"))
        .build()?;
    let (tx, rx) = std::sync::mpsc::channel::<Result<(usize, Vec<String>, bool), SweepError>>();
    let start = Instant::now();
    let mut locked = 0usize;
    let mut first_error = None;
    std::thread::scope(|scope| {
        let todo = &todo;
        let scenarios = &scenarios;
        let template = &template;
        let def = &def;
        scope.spawn(move || {
            pool.install(|| {
                todo.par_iter()
                    .for_each_with(tx, |tx, (index, law, values, seed)| {
                        let mut plan = template.clone();
                        if let Some(s) = scenarios.get(&format!("{values:?}")) {
                            plan.scenario = s.clone();
                        }
                        plan.seed = *seed;
                        plan.config.controller.attitude = match law.as_str() {
                            "smc" => AttitudeLaw::Smc,
                            "super-twisting" => AttitudeLaw::SuperTwisting,
                            _ => AttitudeLaw::Pd,
                        };
                        let result = land_here(&plan)
                            .map(|s| (*index, row(def, *index, values, *seed, &s), s.locked))
                            .map_err(SweepError::from);
                        let _ = tx.send(result);
                    });
            });
        });
        for result in rx {
            match result {
                Ok((index, r, ok)) => {
                    locked += usize::from(ok);
                    let written = writer
                        .write_record(&r)
                        .and_then(|()| writer.flush().map_err(csv::Error::from));
                    if let Err(e) = written {
                        first_error.get_or_insert(csv_err(e));
                    }
                    done.insert(index, r);
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
            bar.inc(1);
        }
    });
    let wall = start.elapsed();
    bar.finish_and_clear();
    drop(writer);
    if let Some(e) = first_error {
        return Err(e);
    }
    write_sorted(&out, &head, &done)?;
    draw_envelope(&out, &def, &head, &done)?;
    Ok(SweepReport {
        total,
        in_shard: points.len(),
        skipped,
        ran: todo.len(),
        locked,
        wall,
        jobs: args.jobs,
    })
}

/// `sweep merge`: joins shard directories of one sweep into `out`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<usize, SweepError> {
    let mut def: Option<SweepDef> = None;
    let mut head: Option<Vec<String>> = None;
    let mut rows: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    for dir in dirs {
        let d = read_def(dir)?.ok_or_else(|| {
            usage(format!(
                "{}: no {DEFINITION} (not a sweep directory)",
                dir.display()
            ))
        })?;
        if def.as_ref().is_some_and(|prev| *prev != d) {
            return Err(usage(format!(
                "{}: a different sweep from the first directory",
                dir.display()
            )));
        }
        def = Some(d);
        let Some((h, r)) = read_results(dir)? else {
            return Err(usage(format!("{}: no {RESULTS}", dir.display())));
        };
        if head.as_ref().is_some_and(|prev| *prev != h) {
            return Err(usage(format!("{}: other columns", dir.display())));
        }
        head = Some(h);
        for (i, row) in r {
            if let Some(prev) = rows.get(&i) {
                if *prev != row {
                    return Err(usage(format!(
                        "{}: row {i} differs from the same row in another directory",
                        dir.display()
                    )));
                }
            }
            rows.insert(i, row);
        }
    }
    let (Some(def), Some(head)) = (def, head) else {
        return Err(usage("sweep merge: no directories"));
    };
    std::fs::create_dir_all(out).map_err(|source| SweepError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    write_def(out, &def)?;
    write_sorted(out, &head, &rows)?;
    draw_envelope(out, &def, &head, &rows)?;
    Ok(rows.len())
}

/// Per controller and (slope, azimuth) cell: landings, locked, sum of peak attitudes.
type Cells = BTreeMap<(String, u64, u64), (usize, usize, f64)>;

fn draw_envelope(
    out: &Path,
    def: &SweepDef,
    head: &[String],
    rows: &BTreeMap<usize, Vec<String>>,
) -> Result<(), SweepError> {
    let col = |name: &str| head.iter().position(|h| h == name);
    let (Some(c_law), Some(c_locked), Some(c_roll), Some(c_pitch)) = (
        col("controller"),
        col("locked"),
        col("true_peak_roll_deg"),
        col("true_peak_pitch_deg"),
    ) else {
        return Err(usage("results.csv lacks the summary columns"));
    };
    let base = Scenario::resolve(&def.scenario)?;
    let c_slope = col("terrain.angle_deg");
    let c_az = col("terrain.azimuth_deg");
    let num = |r: &[String], c: usize| r.get(c).and_then(|v| v.parse::<f64>().ok());
    // Cells keyed by the value's bits so they sort and compare exactly.
    let mut cells: Cells = BTreeMap::new();
    let mut slopes = BTreeSet::new();
    let mut azimuths = BTreeSet::new();
    for r in rows.values() {
        let slope = c_slope
            .and_then(|c| num(r, c))
            .or(base.terrain.angle_deg)
            .unwrap_or(0.0);
        let az = c_az
            .and_then(|c| num(r, c))
            .or(base.terrain.azimuth_deg)
            .unwrap_or(0.0);
        let peak = num(r, c_roll)
            .unwrap_or(0.0)
            .max(num(r, c_pitch).unwrap_or(0.0));
        let key = (r[c_law].clone(), ordered(slope), ordered(az));
        slopes.insert(ordered(slope));
        azimuths.insert(ordered(az));
        let cell = cells.entry(key).or_insert((0, 0, 0.0));
        cell.0 += 1;
        cell.1 += usize::from(r[c_locked] == "true");
        cell.2 += peak;
    }
    let slopes: Vec<f64> = slopes.into_iter().map(f64::from_bits_ordered).collect();
    let azimuths: Vec<f64> = azimuths.into_iter().map(f64::from_bits_ordered).collect();
    let laws: Vec<String> = def
        .controllers
        .iter()
        .filter(|l| cells.keys().any(|(c, ..)| c == *l))
        .cloned()
        .collect();
    let figure = Envelope {
        title: format!("{}: {} landings", def.scenario, rows.len()),
        laws,
        slopes,
        azimuths,
        cells,
    };
    crate::record::plot::fonts().map_err(|message| SweepError::Plot {
        path: out.join("envelope.png"),
        message,
    })?;
    let size = (420 * figure.laws.len().max(1) as u32 + 40, 2 * 380 + 60);
    let png = out.join("envelope.png");
    let root = BitMapBackend::new(&png, size).into_drawing_area();
    figure
        .draw(&root)
        .and_then(|()| root.present().map_err(|e| e.to_string()))
        .map_err(|message| SweepError::Plot {
            path: png.clone(),
            message,
        })?;
    let svg = out.join("envelope.svg");
    let root = SVGBackend::new(&svg, size).into_drawing_area();
    figure
        .draw(&root)
        .and_then(|()| root.present().map_err(|e| e.to_string()))
        .map_err(|message| SweepError::Plot {
            path: svg.clone(),
            message,
        })?;
    Ok(())
}

/// An f64 as a key that sorts as the number does (finite values only reach here).
fn ordered(v: f64) -> u64 {
    let b = v.to_bits();
    if v.is_sign_negative() {
        !b
    } else {
        b | (1 << 63)
    }
}

trait FromOrdered {
    fn from_bits_ordered(b: u64) -> f64;
}

impl FromOrdered for f64 {
    fn from_bits_ordered(b: u64) -> f64 {
        if b & (1 << 63) != 0 {
            f64::from_bits(b & !(1 << 63))
        } else {
            f64::from_bits(!b)
        }
    }
}

struct Envelope {
    title: String,
    laws: Vec<String>,
    slopes: Vec<f64>,
    azimuths: Vec<f64>,
    cells: Cells,
}

impl Envelope {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), String> {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let root = root.titled(&self.title, ("sans-serif", 22)).map_err(e)?;
        let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 / 2);
        let cols = self.laws.len().max(1);
        let step = |v: &[f64]| {
            v.windows(2)
                .map(|w| w[1] - w[0])
                .fold(f64::INFINITY, f64::min)
                .min(if v.len() < 2 { 1.0 } else { f64::INFINITY })
        };
        let (ds, da) = (step(&self.slopes), step(&self.azimuths));
        let range = |v: &[f64], d: f64| {
            let lo = v.first().copied().unwrap_or(0.0) - d / 2.0;
            let hi = v.last().copied().unwrap_or(0.0) + d / 2.0;
            lo..hi
        };
        let peak_max = self
            .cells
            .values()
            .map(|c| c.2 / c.0.max(1) as f64)
            .fold(1.0, f64::max);
        for (row, area) in [top, bottom].iter().enumerate() {
            for (i, panel) in area.split_evenly((1, cols)).iter().enumerate() {
                let Some(law) = self.laws.get(i) else {
                    continue;
                };
                let caption = if row == 0 {
                    format!("{law}: fraction locked (white 0, blue 1)")
                } else {
                    format!("{law}: mean true peak |attitude| (white 0, red {peak_max:.1} deg)")
                };
                let mut chart = ChartBuilder::on(panel)
                    .caption(caption, ("sans-serif", 14))
                    .margin(8)
                    .x_label_area_size(36)
                    .y_label_area_size(44)
                    .build_cartesian_2d(range(&self.slopes, ds), range(&self.azimuths, da))
                    .map_err(e)?;
                chart
                    .configure_mesh()
                    .disable_mesh()
                    .x_desc("slope (terrain.angle_deg)")
                    .y_desc("azimuth (terrain.azimuth_deg)")
                    .draw()
                    .map_err(e)?;
                let rects = self.cells.iter().filter(|((l, ..), _)| l == law).map(
                    |((_, s, a), (n, locked, peak))| {
                        let (s, a) = (f64::from_bits_ordered(*s), f64::from_bits_ordered(*a));
                        let frac = if row == 0 {
                            *locked as f64 / (*n).max(1) as f64
                        } else {
                            (peak / (*n).max(1) as f64 / peak_max).clamp(0.0, 1.0)
                        };
                        let shade = (255.0 * (1.0 - frac)).round() as u8;
                        let color = if row == 0 {
                            RGBColor(shade, shade, 255)
                        } else {
                            RGBColor(255, shade, shade)
                        };
                        Rectangle::new(
                            [(s - ds / 2.0, a - da / 2.0), (s + ds / 2.0, a + da / 2.0)],
                            color.filled(),
                        )
                    },
                );
                chart.draw_series(rects).map_err(e)?;
            }
        }
        Ok(())
    }
}

/// Prints what `run_sweep` did, with the landings per second.
pub fn report_text(r: &SweepReport, out: &Path) -> String {
    format!(
        "sweep: {} landings in the grid, {} in this shard, {} already written, {} run now \
         ({} locked) in {:.2} s: {:.1} landings/s with --jobs {}\nresults: {}\nenvelope: {} and {}\n",
        r.total,
        r.in_shard,
        r.skipped,
        r.ran,
        r.locked,
        r.wall.as_secs_f64(),
        r.rate(),
        r.jobs,
        out.join(RESULTS).display(),
        out.join("envelope.png").display(),
        out.join("envelope.svg").display(),
    )
}
