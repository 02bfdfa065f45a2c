//! The streaming MCAP recorder.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mcap::records::{MessageHeader, Metadata};

use super::error::RecordError;
use super::messages::RecordMessage;

/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// MCAP header profile (no ROS profile applies).
pub const PROFILE: &str = "";

/// Name of the metadata record holding [`TestInfo`]'s fields.
pub const METADATA_TEST: &str = "test";
/// Name of the metadata record holding the daemon configuration (`toml` key).
pub const METADATA_CONFIG: &str = "config";
/// Name of the metadata record holding the servo EEPROM snapshot (one key per servo).
pub const METADATA_EEPROM: &str = "eeprom";
/// Name of the metadata record a [`DaemonRecorder`](super::DaemonRecorder) writes when it
/// finishes: what it had to drop (keys `dropped_cycles`, `dropped_events`,
/// `dropped_bus_packets`, `truncated_bus_packets`) and its queue sizes.
pub const METADATA_RECORDER: &str = "recorder";

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// Uncompressed chunks.
    None,
    /// zstd (single-threaded, fast level): what Foxglove and the `mcap` tools expect by default.
    #[default]
    Zstd,
    /// LZ4.
    Lz4,
}

/// What a [`DaemonRecorder`](super::DaemonRecorder) does with a record when its queue to the
/// writer thread is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum QueueFull {
    /// [`Drop`](Self::Drop) in real time, [`Wait`](Self::Wait) in lockstep (no simulated time
    /// passes while a lockstep cycle waits, so the recording stays complete for `replay`).
    #[default]
    ByPacing,
    /// Drop the record (or bus packet) and count it: the control task never waits.
    Drop,
    /// Wait for the writer, polling, at most two seconds per record or packet; then drop and
    /// count it.
    Wait,
}

/// How the recorder bounds what a crash can lose, and how the daemon recorder queues.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderOptions {
    /// Close the open chunk (and write it to the file) once this much time has passed since the
    /// last flush: log time for a [`Recorder`], wall time on a
    /// [`DaemonRecorder`](super::DaemonRecorder)'s writer thread. A SIGKILL loses at most this
    /// much data plus the messages of one call (plus, for the daemon recorder, what its queue
    /// still held).
    pub flush_interval_ns: u64,
    /// Also close a chunk once it holds this many uncompressed bytes (bounds memory for bursty
    /// channels such as `/bus`).
    pub max_chunk_bytes: u64,
    /// `fdatasync` the file at every flush, so a power loss loses no more than a SIGKILL does.
    /// It blocks for the disk's sync latency twice a second; turn it off on slow media if the
    /// recorder runs on the control thread.
    pub sync_on_flush: bool,
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Daemon recorder only: records (cycles and events) its queue to the writer thread holds,
    /// allocated up front. 1024 is about a second of cycles at the highest control rate
    /// (1 kHz), about 50 s at the default 20 Hz.
    pub queue_capacity: usize,
    /// Daemon recorder only: bus packets its tap's ring holds ([`BUS_SLOT_BYTES`] each,
    /// allocated up front).
    ///
    /// [`BUS_SLOT_BYTES`]: crate::bus::BUS_SLOT_BYTES
    pub bus_capacity: usize,
    /// Daemon recorder only: what a record or bus packet meets when the writer is behind.
    pub queue_full: QueueFull,
    /// Test aid, daemon recorder only: the writer thread sleeps this long once, before it takes
    /// its first record, to show that a stalled writer costs the control task nothing. `None`
    /// (the default) everywhere else.
    pub writer_stall: Option<Duration>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            flush_interval_ns: 500_000_000,
            max_chunk_bytes: 256 * 1024,
            sync_on_flush: true,
            compression: ChunkCompression::Zstd,
            queue_capacity: 1024,
            bus_capacity: 4096,
            queue_full: QueueFull::ByPacing,
            writer_stall: None,
        }
    }
}

/// Everything the file says about the test besides the data (MCAP metadata records).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TestInfo {
    /// Short name of the test (plot title).
    pub test_name: String,
    /// Operator's note (`--note`).
    pub operator_note: String,
    /// Terrain or scenario description (plot subtitle).
    pub scenario: String,
    /// Controller in use (e.g. `PD`, `SMC`, `super-twisting`).
    pub controller: String,
    /// Controller gains, free text (e.g. TOML of the `[controller]` table).
    pub gains: String,
    /// Software version string; [`TestInfo::new`] fills it with this crate's version.
    pub software_version: String,
    /// The whole daemon configuration, as TOML text.
    pub config_toml: String,
    /// Further `key = value` entries for the `test` record (e.g. `fsr_threshold`).
    pub extra: BTreeMap<String, String>,
}

impl TestInfo {
    /// A test description with the software version filled in.
    pub fn new(test_name: impl Into<String>) -> Self {
        Self {
            test_name: test_name.into(),
            software_version: software_version(),
            ..Self::default()
        }
    }

    /// The `test` metadata record's entries.
    pub fn test_record(&self) -> BTreeMap<String, String> {
        let mut m = self.extra.clone();
        for (k, v) in [
            ("test_name", &self.test_name),
            ("operator_note", &self.operator_note),
            ("scenario", &self.scenario),
            ("controller", &self.controller),
            ("gains", &self.gains),
            ("software_version", &self.software_version),
        ] {
            m.insert(k.to_owned(), v.clone());
        }
        m
    }
}

/// `landing-gear <CARGO_PKG_VERSION>`.
pub fn software_version() -> String {
    format!("landing-gear {}", env!("CARGO_PKG_VERSION"))
}

/// The host clock in nanoseconds since the Unix epoch (0 if the clock is before 1970).
///
/// The recorder never reads a clock itself; this is a convenience for callers that stamp
/// messages with wall-clock time.
pub fn host_time_ns_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// What a [`DaemonRecorder`](super::DaemonRecorder) left out because its writer fell behind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DropCounts {
    /// Cycle records dropped (queue full).
    pub cycles: u64,
    /// Event records dropped (queue full).
    pub events: u64,
    /// Bus packets dropped (ring full).
    pub bus_packets: u64,
    /// Bus packets longer than a ring slot, recorded cut (not dropped).
    pub bus_truncated: u64,
}

impl DropCounts {
    /// Cycle and event records dropped.
    pub fn records(&self) -> u64 {
        self.cycles.saturating_add(self.events)
    }

    /// True when nothing was dropped or cut.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// What [`Recorder::finish`] reports.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RecordSummary {
    /// The file written.
    pub path: PathBuf,
    /// Messages per channel.
    pub messages: BTreeMap<String, u64>,
    /// Chunks closed by the flush timer or size limit (excluding the final one).
    pub flushes: u64,
    /// First and last log time, ns.
    pub time_range_ns: Option<(u64, u64)>,
    /// What a daemon recorder dropped (always empty from a plain [`Recorder`]).
    pub dropped: DropCounts,
}

struct ChannelState {
    id: u16,
    sequence: u32,
}

/// Streams messages to an MCAP file.
///
/// Memory does not follow the data: messages go through a chunk of at most
/// [`RecorderOptions::max_chunk_bytes`] to the file. What grows is only the writer's chunk
/// index for the summary, about 300 bytes per closed chunk (two chunks per second: ~2 MB per
/// hour, measured by `tests/record_memory.rs`).
///
/// Crash safety: the file is valid up to the last closed chunk at any moment, and
/// `landing-gear recover` rewrites such a file with its summary. The caller's clock drives the
/// flush timer: every [`Recorder::write`] checks it with the message's host time, and
/// [`Recorder::maybe_flush`] lets a quiet loop flush too. [`Recorder::finish`] (also run on drop,
/// ignoring errors) writes the summary and footer so the file is complete.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    // A second handle to the same open file, for fdatasync (the mcap writer owns the first).
    sync_file: File,
    options: RecorderOptions,
    channels: HashMap<&'static str, ChannelState>,
    counts: BTreeMap<&'static str, u64>,
    buf: Vec<u8>,
    last_flush_ns: Option<u64>,
    flushes: u64,
    time_range_ns: Option<(u64, u64)>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("options", &self.options)
            .field("messages", &self.counts)
            .finish_non_exhaustive()
    }
}

/// mcap write options matching the recorder's (also used by `recover`).
pub(crate) fn write_options(options: &RecorderOptions) -> mcap::WriteOptions {
    let compression = match options.compression {
        ChunkCompression::None => None,
        ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
        ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
    };
    mcap::WriteOptions::new()
        .profile(PROFILE)
        .library(software_version())
        .compression(compression)
        // Level 1 and no worker threads: the recorder shares two cores with the control loop.
        .compression_level(1)
        .compression_threads(0)
        .chunk_size(Some(options.max_chunk_bytes))
}

impl Recorder {
    /// Creates (truncating) `path` and writes the test's metadata records.
    pub fn create(
        path: impl AsRef<Path>,
        info: &TestInfo,
        options: RecorderOptions,
    ) -> Result<Self, RecordError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|e| RecordError::io(&path, e))?;
        let sync_file = file.try_clone().map_err(|e| RecordError::io(&path, e))?;
        let writer = write_options(&options)
            .create(BufWriter::new(file))
            .map_err(|e| RecordError::mcap(&path, e))?;
        let mut rec = Self {
            path,
            writer,
            sync_file,
            options,
            channels: HashMap::new(),
            counts: BTreeMap::new(),
            buf: Vec::with_capacity(1024),
            last_flush_ns: None,
            flushes: 0,
            time_range_ns: None,
        };
        rec.write_metadata(METADATA_TEST, &info.test_record())?;
        if !info.config_toml.is_empty() {
            let config = BTreeMap::from([("toml".to_owned(), info.config_toml.clone())]);
            rec.write_metadata(METADATA_CONFIG, &config)?;
        }
        rec.flush()?;
        Ok(rec)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes a metadata record (e.g. [`METADATA_EEPROM`] once the servos have been read).
    ///
    /// MCAP metadata sits between chunks, so this closes the open chunk first.
    pub fn write_metadata(
        &mut self,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let record = Metadata {
            name: name.to_owned(),
            metadata: entries.clone(),
        };
        self.writer
            .write_metadata(&record)
            .map_err(|e| RecordError::mcap(&self.path, e))
    }

    fn channel_id<M: RecordMessage>(&mut self) -> Result<u16, RecordError> {
        if let Some(c) = self.channels.get(M::TOPIC) {
            return Ok(c.id);
        }
        let schema = M::schema().to_string();
        let schema_id = self
            .writer
            .add_schema(M::SCHEMA_NAME, SCHEMA_ENCODING, schema.as_bytes())
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        let id = self
            .writer
            .add_channel(schema_id, M::TOPIC, MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        self.channels
            .insert(M::TOPIC, ChannelState { id, sequence: 0 });
        Ok(id)
    }

    /// Records one message on its channel, then flushes if the flush interval has passed.
    ///
    /// The first message of a channel also writes its schema and channel records.
    pub fn write<M: RecordMessage>(&mut self, message: &M) -> Result<(), RecordError> {
        let channel_id = self.channel_id::<M>()?;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, message).map_err(|source| RecordError::Json {
            path: self.path.clone(),
            channel: M::TOPIC.to_owned(),
            source,
        })?;
        let stamp = message.stamp();
        let sequence = match self.channels.get_mut(M::TOPIC) {
            Some(c) => {
                c.sequence = c.sequence.wrapping_add(1);
                c.sequence
            }
            None => 0,
        };
        let header = MessageHeader {
            channel_id,
            sequence,
            log_time: stamp.host_time_ns,
            publish_time: stamp.publish_time_ns(),
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        *self.counts.entry(M::TOPIC).or_default() += 1;
        let t = stamp.host_time_ns;
        self.time_range_ns = Some(match self.time_range_ns {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        self.maybe_flush(t)?;
        Ok(())
    }

    /// Flushes if at least [`RecorderOptions::flush_interval_ns`] of the caller's clock has
    /// passed since the last flush; returns whether it did. Call it every cycle.
    pub fn maybe_flush(&mut self, now_ns: u64) -> Result<bool, RecordError> {
        let last = *self.last_flush_ns.get_or_insert(now_ns);
        if now_ns.saturating_sub(last) < self.options.flush_interval_ns {
            return Ok(false);
        }
        self.flush()?;
        self.flushes += 1;
        self.last_flush_ns = Some(now_ns);
        Ok(true)
    }

    /// Flushes now and counts it as a timed flush (for a writer that keeps its own schedule).
    pub(crate) fn flush_timed(&mut self) -> Result<(), RecordError> {
        self.flush()?;
        self.flushes += 1;
        Ok(())
    }

    /// Closes the open chunk, writes it to the file and (per options) syncs the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer
            .flush()
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        if self.options.sync_on_flush {
            self.sync_file
                .sync_data()
                .map_err(|e| RecordError::io(&self.path, e))?;
        }
        Ok(())
    }

    /// Writes the summary and footer and closes the file. Call it on SIGINT/SIGTERM.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.writer
            .finish()
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        let Self {
            path,
            writer,
            sync_file,
            counts,
            flushes,
            time_range_ns,
            ..
        } = self;
        let mut inner = writer.into_inner();
        inner.flush().map_err(|e| RecordError::io(&path, e))?;
        sync_file
            .sync_all()
            .map_err(|e| RecordError::io(&path, e))?;
        let messages = counts.into_iter().map(|(k, v)| (k.to_owned(), v)).collect();
        Ok(RecordSummary {
            path,
            messages,
            flushes,
            time_range_ns,
            dropped: DropCounts::default(),
        })
    }
}
