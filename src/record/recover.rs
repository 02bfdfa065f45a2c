//! `landing-gear recover BROKEN.mcap -o FIXED.mcap`: rewrite what survives of an unfinished
//! recording into a complete file.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};

use super::error::RecordError;
use super::reader::{Damage, Item, RecordScan};
use super::recorder::{write_options, RecorderOptions};

/// Arguments of `landing-gear recover`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecoverArgs {
    /// The damaged or unfinished recording.
    pub input: PathBuf,
    /// Where to write the repaired recording (must differ from the input).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
}

/// What `recover` got back.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RecoverReport {
    /// Messages rewritten, per channel.
    pub messages: BTreeMap<String, u64>,
    /// Schemas rewritten.
    pub schemas: usize,
    /// Channels rewritten.
    pub channels: usize,
    /// Metadata records rewritten.
    pub metadata: usize,
    /// Messages dropped because their channel record was lost.
    pub orphans: u64,
    /// Last log time recovered, ns.
    pub last_log_time_ns: Option<u64>,
    /// The input was already complete (had its data-end record).
    pub input_complete: bool,
    /// Where the input's damage starts, if any.
    pub damage: Option<Damage>,
}

impl RecoverReport {
    /// Total messages rewritten.
    pub fn total_messages(&self) -> u64 {
        self.messages.values().sum()
    }
}

/// Reads `input` up to its first damaged byte and writes every complete record to `output`.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, RecordError> {
    if same_file(input, output) {
        return Err(RecordError::BadOutput {
            path: output.to_path_buf(),
            reason: "the output must not be the input".to_owned(),
        });
    }
    let mut scan = RecordScan::open(input)?;
    let file = File::create(output).map_err(|e| RecordError::io(output, e))?;
    let mut writer = write_options(&RecorderOptions::default())
        .create(BufWriter::new(file))
        .map_err(|e| RecordError::mcap(output, e))?;

    let mut report = RecoverReport::default();
    let mut schema_map: HashMap<u16, u16> = HashMap::new();
    let mut channel_map: HashMap<u16, (u16, String)> = HashMap::new();
    for item in scan.by_ref() {
        match item? {
            Item::Schema(s) => {
                let id = writer
                    .add_schema(&s.name, &s.encoding, &s.data)
                    .map_err(|e| RecordError::mcap(output, e))?;
                if schema_map.insert(s.id, id).is_none() {
                    report.schemas += 1;
                }
            }
            Item::Channel(c) => {
                let schema_id = if c.schema_id == 0 {
                    0
                } else {
                    match schema_map.get(&c.schema_id) {
                        Some(id) => *id,
                        None => continue,
                    }
                };
                let id = writer
                    .add_channel(schema_id, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(|e| RecordError::mcap(output, e))?;
                if channel_map.insert(c.id, (id, c.topic)).is_none() {
                    report.channels += 1;
                }
            }
            Item::Message(m) => {
                let Some((channel_id, topic)) = channel_map.get(&m.channel_id) else {
                    report.orphans += 1;
                    continue;
                };
                let header = MessageHeader {
                    channel_id: *channel_id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                };
                writer
                    .write_to_known_channel(&header, &m.data)
                    .map_err(|e| RecordError::mcap(output, e))?;
                *report.messages.entry(topic.clone()).or_default() += 1;
                report.last_log_time_ns = Some(
                    report
                        .last_log_time_ns
                        .map_or(m.log_time, |t| t.max(m.log_time)),
                );
            }
            Item::Metadata(name, metadata) => {
                writer
                    .write_metadata(&Metadata { name, metadata })
                    .map_err(|e| RecordError::mcap(output, e))?;
                report.metadata += 1;
            }
        }
    }
    report.input_complete = scan.complete();
    report.damage = scan.damage().cloned();
    if scan.records_read() == 0 {
        // Nothing to write: a "recovered" empty file would only hide that the input is lost.
        drop(writer);
        let _ = std::fs::remove_file(output);
        return Err(RecordError::Unreadable {
            path: input.to_path_buf(),
            reason: match &report.damage {
                Some(d) => format!("nothing to recover: {d}"),
                None => "nothing to recover: no record in the file".to_owned(),
            },
        });
    }
    writer.finish().map_err(|e| RecordError::mcap(output, e))?;
    let mut inner = writer.into_inner();
    inner.flush().map_err(|e| RecordError::io(output, e))?;
    Ok(report)
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Runs `recover`, writing the report to `out`.
pub fn run_recover_to(
    args: &RecoverArgs,
    out: &mut dyn Write,
) -> Result<RecoverReport, RecordError> {
    let report = recover(&args.input, &args.output)?;
    let w = |e| RecordError::io("<stdout>", e);
    let input = args.input.display();
    match (&report.damage, report.input_complete) {
        (_, true) => writeln!(out, "{input}: complete file (nothing was lost)").map_err(w)?,
        (Some(d), false) => writeln!(out, "{input}: {d}").map_err(w)?,
        (None, false) => writeln!(out, "{input}: unfinished").map_err(w)?,
    }
    writeln!(
        out,
        "recovered {} messages, {} channels, {} schemas, {} metadata records into {}",
        report.total_messages(),
        report.channels,
        report.schemas,
        report.metadata,
        args.output.display()
    )
    .map_err(w)?;
    for (topic, n) in &report.messages {
        writeln!(out, "  {topic:<20} {n:>9}").map_err(w)?;
    }
    if report.orphans > 0 {
        writeln!(
            out,
            "dropped {} messages whose channel record was lost",
            report.orphans
        )
        .map_err(w)?;
    }
    Ok(report)
}

/// `landing-gear recover`: report on stdout.
pub fn run_recover(args: RecoverArgs) -> Result<(), RecordError> {
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    run_recover_to(&args, &mut lock).map(|_| ())
}
