//! `landing-gear info FILE.mcap`: what a recording holds.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::error::RecordError;
use super::messages::{Event, LinkHealth, RecordMessage};
use super::reader::{Catalog, Damage, Item, RecordScan};
use super::recorder::METADATA_TEST;

/// Arguments of `landing-gear info`.
#[derive(Debug, Clone, clap::Args)]
pub struct InfoArgs {
    /// The recording.
    pub input: PathBuf,
}

/// One channel's line in the report.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ChannelInfo {
    /// Messages on the channel.
    pub messages: u64,
    /// Schema name.
    pub schema: String,
    /// First and last log time, ns.
    pub time_range_ns: Option<(u64, u64)>,
}

/// What `info` found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FileInfo {
    /// The recording.
    pub path: PathBuf,
    /// File size, bytes.
    pub bytes: u64,
    /// The writer closed the file cleanly.
    pub complete: bool,
    /// Where reading stopped early, if it did.
    pub damage: Option<Damage>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Channels by topic.
    pub channels: BTreeMap<String, ChannelInfo>,
    /// First and last log time over all messages, ns.
    pub time_range_ns: Option<(u64, u64)>,
    /// All events, in file order.
    pub events: Vec<Event>,
    /// The last link-health snapshot.
    pub last_health: Option<LinkHealth>,
}

impl FileInfo {
    /// A `test` metadata entry, or `""`.
    pub fn test_field(&self, key: &str) -> &str {
        self.metadata
            .get(METADATA_TEST)
            .and_then(|m| m.get(key))
            .map_or("", String::as_str)
    }

    /// Duration from the first to the last message, seconds.
    pub fn duration_s(&self) -> f64 {
        self.time_range_ns
            .map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9)
    }

    /// Total messages.
    pub fn total_messages(&self) -> u64 {
        self.channels.values().map(|c| c.messages).sum()
    }
}

fn widen(range: &mut Option<(u64, u64)>, t: u64) {
    *range = Some(range.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
}

/// Scans `path` once and gathers the report.
pub fn file_info(path: &Path) -> Result<FileInfo, RecordError> {
    let mut scan = RecordScan::open(path)?;
    let mut info = FileInfo {
        path: path.to_path_buf(),
        bytes: scan.file_len(),
        ..FileInfo::default()
    };
    let mut catalog = Catalog::default();
    for item in scan.by_ref() {
        let item = item?;
        catalog.note(&item);
        match item {
            Item::Metadata(name, entries) => {
                info.metadata.insert(name, entries);
            }
            Item::Channel(c) => {
                let schema = catalog
                    .schemas
                    .get(&c.schema_id)
                    .map(|s| s.name.clone())
                    .unwrap_or_default();
                info.channels.entry(c.topic).or_default().schema = schema;
            }
            Item::Message(m) => {
                let topic = catalog.topic(m.channel_id);
                widen(&mut info.time_range_ns, m.log_time);
                if topic == Event::TOPIC {
                    let event = serde_json::from_slice::<Event>(&m.data).map_err(|source| {
                        RecordError::Json {
                            path: path.to_path_buf(),
                            channel: topic.clone(),
                            source,
                        }
                    })?;
                    info.events.push(event);
                } else if topic == LinkHealth::TOPIC {
                    let health =
                        serde_json::from_slice::<LinkHealth>(&m.data).map_err(|source| {
                            RecordError::Json {
                                path: path.to_path_buf(),
                                channel: topic.clone(),
                                source,
                            }
                        })?;
                    info.last_health = Some(health);
                }
                let ch = info.channels.entry(topic).or_default();
                ch.messages += 1;
                widen(&mut ch.time_range_ns, m.log_time);
            }
            Item::Schema(_) => {}
        }
    }
    info.complete = scan.complete();
    info.damage = scan.damage().cloned();
    if scan.records_read() == 0 {
        if let Some(d) = &info.damage {
            return Err(RecordError::Unreadable {
                path: path.to_path_buf(),
                reason: d.to_string(),
            });
        }
    }
    Ok(info)
}

/// Writes the human-readable report of `info`.
pub fn write_report(info: &FileInfo, out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        out,
        "file:       {} ({} bytes)",
        info.path.display(),
        info.bytes
    )?;
    match (&info.damage, info.complete) {
        (_, true) => writeln!(out, "state:      complete")?,
        (Some(d), false) => writeln!(
            out,
            "state:      DAMAGED: {d}. Read up to there; \
             `landing-gear recover` writes a complete copy."
        )?,
        (None, false) => writeln!(out, "state:      UNFINISHED")?,
    }
    for (label, key) in [
        ("test", "test_name"),
        ("scenario", "scenario"),
        ("note", "operator_note"),
        ("controller", "controller"),
        ("gains", "gains"),
        ("software", "software_version"),
    ] {
        let v = info.test_field(key);
        if !v.is_empty() {
            writeln!(out, "{:<11} {v}", format!("{label}:"))?;
        }
    }
    let others: Vec<&str> = info
        .metadata
        .keys()
        .filter(|k| k.as_str() != METADATA_TEST)
        .map(String::as_str)
        .collect();
    if !others.is_empty() {
        writeln!(out, "metadata:   {}", others.join(", "))?;
    }
    writeln!(
        out,
        "duration:   {:.3} s, {} messages",
        info.duration_s(),
        info.total_messages()
    )?;
    writeln!(out, "channels:")?;
    for (topic, ch) in &info.channels {
        let rate = match ch.time_range_ns {
            // A rate means something for streams, not for a handful of events.
            Some((a, b)) if b > a && ch.messages >= 20 => {
                format!(
                    "{:8.1} Hz",
                    (ch.messages - 1) as f64 / ((b - a) as f64 * 1e-9)
                )
            }
            _ => String::new(),
        };
        writeln!(
            out,
            "  {topic:<20} {:>9} msgs {rate}  ({})",
            ch.messages, ch.schema
        )?;
    }
    let t0 = info.time_range_ns.map_or(0, |(a, _)| a);
    let rel = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
    writeln!(out, "events:     {}", info.events.len())?;
    for e in &info.events {
        writeln!(out, "  {:>9.3} s  {}", rel(e.stamp.host_time_ns), e.text)?;
    }
    match &info.last_health {
        None => writeln!(out, "link health: none recorded")?,
        Some(h) => {
            writeln!(
                out,
                "link health (last, at {:.3} s):",
                rel(h.stamp.host_time_ns)
            )?;
            writeln!(
                out,
                "  telemetry: {} frames, {} lost, {} bad, {} bytes dropped",
                h.telemetry_frames,
                h.telemetry_lost_frames,
                h.telemetry_bad_frames,
                h.telemetry_dropped_bytes
            )?;
            writeln!(
                out,
                "  bus:       {} requests, {} replies, {} timeouts, {} bad replies, {} retries",
                h.bus_requests, h.bus_replies, h.bus_timeouts, h.bus_bad_replies, h.bus_retries
            )?;
            writeln!(
                out,
                "  cycles:    {} run, {} overruns",
                h.cycles, h.cycle_overruns
            )?;
            let b = |v: Option<u32>| v.map_or_else(|| "-".to_owned(), |v| v.to_string());
            writeln!(
                out,
                "  board:     {} rx bytes dropped, {} rx CRC failures, {} tx overruns, {} bus overruns",
                b(h.board_rx_dropped_bytes),
                b(h.board_rx_crc_failures),
                b(h.board_tx_overruns),
                b(h.board_bus_overruns)
            )?;
        }
    }
    Ok(())
}

/// Runs `info`, writing the report to `out`.
pub fn run_info_to(args: &InfoArgs, out: &mut dyn Write) -> Result<FileInfo, RecordError> {
    let info = file_info(&args.input)?;
    write_report(&info, out).map_err(|e| RecordError::io("<stdout>", e))?;
    Ok(info)
}

/// `landing-gear info`: report on stdout.
pub fn run_info(args: InfoArgs) -> Result<(), RecordError> {
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    run_info_to(&args, &mut lock).map(|_| ())
}
