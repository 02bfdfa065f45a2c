//! `landing-gear export FILE.mcap -o OUT.csv [--channel NAME]`: one tidy CSV per channel.
//!
//! One row per message. Columns: `t_s` (seconds since the first message of the file),
//! `log_time_ns`, `publish_time_ns`, then the message's JSON fields in their recorded order,
//! flattened: nested objects join keys with `.`, arrays get `_0`, `_1`, ... suffixes (nested
//! arrays `feet_m_0_0`, ...), `null` becomes an empty cell, booleans `true`/`false`. The header
//! comes from the first message of the channel; a later message lacking a column leaves it
//! empty.
//!
//! Output naming: with `--channel NAME`, exactly `-o OUT`. Without it, every channel with
//! messages gets its own file: `OUT_<channel>.csv` next to `OUT` (`/telemetry/raw` ->
//! `OUT_telemetry_raw.csv`), or `<channel>.csv` inside `OUT` when `OUT` is an existing directory
//! or ends with `/`.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};

use super::error::RecordError;
use super::reader::{Catalog, Item, RecordScan};

/// Arguments of `landing-gear export`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// The recording.
    pub input: PathBuf,
    /// Output CSV (with `--channel`), or the base name / directory for one CSV per channel.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Export only this channel (e.g. `/estimate`).
    #[arg(long)]
    pub channel: Option<String>,
}

/// A JSON value that keeps object keys in their recorded order (serde_json's own map sorts).
#[derive(Debug, Clone, PartialEq)]
enum Json {
    Null,
    Bool(bool),
    Num(serde_json::Number),
    Str(String),
    Arr(Vec<Json>),
    Obj(Vec<(String, Json)>),
}

struct JsonVisitor;

impl<'de> Visitor<'de> for JsonVisitor {
    type Value = Json;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_unit<E: de::Error>(self) -> Result<Json, E> {
        Ok(Json::Null)
    }
    fn visit_none<E: de::Error>(self) -> Result<Json, E> {
        Ok(Json::Null)
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Json, E> {
        Ok(Json::Bool(v))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Json, E> {
        Ok(Json::Num(v.into()))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Json, E> {
        Ok(Json::Num(v.into()))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Json, E> {
        Ok(serde_json::Number::from_f64(v).map_or(Json::Null, Json::Num))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Json, E> {
        Ok(Json::Str(v.to_owned()))
    }
    fn visit_string<E: de::Error>(self, v: String) -> Result<Json, E> {
        Ok(Json::Str(v))
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Json, A::Error> {
        let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0));
        while let Some(x) = seq.next_element()? {
            v.push(x);
        }
        Ok(Json::Arr(v))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Json, A::Error> {
        let mut v = Vec::with_capacity(map.size_hint().unwrap_or(0));
        while let Some((k, x)) = map.next_entry::<String, Json>()? {
            v.push((k, x));
        }
        Ok(Json::Obj(v))
    }
}

impl<'de> Deserialize<'de> for Json {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Json, D::Error> {
        d.deserialize_any(JsonVisitor)
    }
}

/// Appends the flattened `(column, cell)` pairs of `value` under `prefix`.
fn flatten(prefix: &str, value: &Json, out: &mut Vec<(String, String)>) {
    let join = |sep: &str, key: &str| {
        if prefix.is_empty() {
            key.to_owned()
        } else {
            format!("{prefix}{sep}{key}")
        }
    };
    match value {
        Json::Obj(fields) => {
            for (k, v) in fields {
                flatten(&join(".", k), v, out);
            }
        }
        Json::Arr(items) => {
            for (i, v) in items.iter().enumerate() {
                flatten(&join("_", &i.to_string()), v, out);
            }
        }
        Json::Null => out.push((prefix.to_owned(), String::new())),
        Json::Bool(b) => out.push((prefix.to_owned(), b.to_string())),
        Json::Num(n) => out.push((prefix.to_owned(), n.to_string())),
        Json::Str(s) => out.push((prefix.to_owned(), s.clone())),
    }
}

/// The file name part for a channel: `/telemetry/raw` -> `telemetry_raw`.
pub fn channel_file_stem(topic: &str) -> String {
    let s: String = topic
        .trim_start_matches('/')
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "channel".to_owned()
    } else {
        s
    }
}

/// Where the CSV for `topic` goes when exporting every channel to `output`.
pub fn per_channel_path(output: &Path, topic: &str) -> PathBuf {
    let stem = channel_file_stem(topic);
    let is_dir = output.is_dir() || output.as_os_str().to_string_lossy().ends_with('/');
    if is_dir {
        return output.join(format!("{stem}.csv"));
    }
    let base = output
        .file_stem()
        .map_or_else(|| "export".into(), |s| s.to_string_lossy().into_owned());
    output.with_file_name(format!("{base}_{stem}.csv"))
}

struct Sink {
    path: PathBuf,
    writer: csv::Writer<BufWriter<File>>,
    columns: Vec<String>,
    index: HashMap<String, usize>,
    rows: u64,
    dropped_cells: u64,
}

/// One file written by `export`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportedFile {
    /// The channel.
    pub topic: String,
    /// The CSV written.
    pub path: PathBuf,
    /// Data rows (excluding the header).
    pub rows: u64,
    /// Columns.
    pub columns: usize,
    /// Cells of later messages with no column in the header (dropped).
    pub dropped_cells: u64,
}

const FIXED_COLUMNS: [&str; 3] = ["t_s", "log_time_ns", "publish_time_ns"];

/// Exports `input` per `args`; returns the files written.
pub fn export(args: &ExportArgs) -> Result<Vec<ExportedFile>, RecordError> {
    let input = &args.input;
    check_output_dir(args)?;
    let mut scan = RecordScan::open(input)?;
    let mut catalog = Catalog::default();
    let mut sinks: BTreeMap<String, Sink> = BTreeMap::new();
    let mut t0: Option<u64> = None;
    let mut cells: Vec<(String, String)> = Vec::new();
    for item in scan.by_ref() {
        let item = item?;
        catalog.note(&item);
        let Item::Message(m) = item else { continue };
        let t_first = *t0.get_or_insert(m.log_time);
        let Some(channel) = catalog.channels.get(&m.channel_id) else {
            continue;
        };
        if args.channel.as_deref().is_some_and(|c| c != channel.topic) {
            continue;
        }
        if channel.message_encoding != "json" {
            continue;
        }
        let topic = channel.topic.clone();
        let value: Json = serde_json::from_slice(&m.data).map_err(|source| RecordError::Json {
            path: input.clone(),
            channel: topic.clone(),
            source,
        })?;
        cells.clear();
        let t_s = (i128::from(m.log_time) - i128::from(t_first)) as f64 * 1e-9;
        cells.push((FIXED_COLUMNS[0].to_owned(), format!("{t_s:.6}")));
        cells.push((FIXED_COLUMNS[1].to_owned(), m.log_time.to_string()));
        cells.push((FIXED_COLUMNS[2].to_owned(), m.publish_time.to_string()));
        flatten("", &value, &mut cells);
        if !sinks.contains_key(&topic) {
            let path = match &args.channel {
                Some(_) => args.output.clone(),
                None => per_channel_path(&args.output, &topic),
            };
            let file = File::create(&path).map_err(|e| RecordError::io(&path, e))?;
            let mut writer = csv::Writer::from_writer(BufWriter::new(file));
            let columns: Vec<String> = cells.iter().map(|(k, _)| k.clone()).collect();
            writer
                .write_record(&columns)
                .map_err(|source| RecordError::Csv {
                    path: path.clone(),
                    source,
                })?;
            let index = columns
                .iter()
                .enumerate()
                .map(|(i, c)| (c.clone(), i))
                .collect();
            sinks.insert(
                topic.clone(),
                Sink {
                    path,
                    writer,
                    columns,
                    index,
                    rows: 0,
                    dropped_cells: 0,
                },
            );
        }
        let Some(sink) = sinks.get_mut(&topic) else {
            continue;
        };
        let same_shape = sink.columns.len() == cells.len()
            && sink.columns.iter().zip(&cells).all(|(c, (k, _))| c == k);
        let result = if same_shape {
            sink.writer
                .write_record(cells.iter().map(|(_, v)| v.as_str()))
        } else {
            let mut row = vec![String::new(); sink.columns.len()];
            for (k, v) in cells.drain(..) {
                match sink.index.get(&k) {
                    Some(&i) => row[i] = v,
                    None => sink.dropped_cells += 1,
                }
            }
            sink.writer.write_record(&row)
        };
        result.map_err(|source| RecordError::Csv {
            path: sink.path.clone(),
            source,
        })?;
        sink.rows += 1;
    }
    if let Some(wanted) = &args.channel {
        if !sinks.contains_key(wanted) {
            let mut topics: Vec<&str> = catalog
                .channels
                .values()
                .map(|c| c.topic.as_str())
                .collect();
            topics.sort_unstable();
            return Err(RecordError::UnknownChannel {
                path: input.clone(),
                channel: wanted.clone(),
                available: topics.join(", "),
            });
        }
    }
    let mut written = Vec::with_capacity(sinks.len());
    for (topic, mut sink) in sinks {
        sink.writer
            .flush()
            .map_err(|e| RecordError::io(&sink.path, e))?;
        written.push(ExportedFile {
            topic,
            path: sink.path,
            rows: sink.rows,
            columns: sink.columns.len(),
            dropped_cells: sink.dropped_cells,
        });
    }
    if written.is_empty() {
        return Err(RecordError::NoData {
            path: input.clone(),
            what: "no JSON messages to export".to_owned(),
        });
    }
    Ok(written)
}

/// The directory the CSV files go to must exist (checked before reading, so a typo costs no scan).
fn check_output_dir(args: &ExportArgs) -> Result<(), RecordError> {
    let out = &args.output;
    let as_dir = args.channel.is_none()
        && (out.as_os_str().to_string_lossy().ends_with('/') || out.is_dir());
    if args.channel.is_some() && out.is_dir() {
        return Err(RecordError::BadOutput {
            path: out.clone(),
            reason: "is a directory; with --channel, -o names the CSV file".to_owned(),
        });
    }
    let dir = if as_dir {
        out.as_path()
    } else {
        match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        }
    };
    if dir.is_dir() {
        Ok(())
    } else {
        Err(RecordError::BadOutput {
            path: out.clone(),
            reason: format!(
                "the output directory {} does not exist (create it first)",
                dir.display()
            ),
        })
    }
}

/// Runs `export`, listing the files written on `out`.
pub fn run_export_to(
    args: &ExportArgs,
    out: &mut dyn Write,
) -> Result<Vec<ExportedFile>, RecordError> {
    let files = export(args)?;
    let w = |e| RecordError::io("<stdout>", e);
    for f in &files {
        writeln!(
            out,
            "{:<20} {:>9} rows {:>4} columns -> {}",
            f.topic,
            f.rows,
            f.columns,
            f.path.display()
        )
        .map_err(w)?;
        if f.dropped_cells > 0 {
            writeln!(
                out,
                "  {} cells had no column in the header and were dropped",
                f.dropped_cells
            )
            .map_err(w)?;
        }
    }
    Ok(files)
}

/// `landing-gear export`: list of files on stdout.
pub fn run_export(args: ExportArgs) -> Result<(), RecordError> {
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    run_export_to(&args, &mut lock).map(|_| ())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn flattening_keeps_order_and_names_array_items() {
        let v: Json =
            serde_json::from_str(r#"{"b":1,"a":[true,null],"f":[[1,2]],"o":{"x":"s"}}"#).unwrap();
        let mut out = Vec::new();
        flatten("", &v, &mut out);
        let got: Vec<(&str, &str)> = out.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        assert_eq!(
            got,
            [
                ("b", "1"),
                ("a_0", "true"),
                ("a_1", ""),
                ("f_0_0", "1"),
                ("f_0_1", "2"),
                ("o.x", "s")
            ]
        );
    }

    #[test]
    fn per_channel_names() {
        assert_eq!(
            per_channel_path(Path::new("/tmp/run.csv"), "/telemetry/raw"),
            Path::new("/tmp/run_telemetry_raw.csv")
        );
        assert_eq!(
            per_channel_path(Path::new("/tmp/x/"), "/sim/truth"),
            Path::new("/tmp/x/sim_truth.csv")
        );
    }
}
