//! A streaming, damage-tolerant reader over the records of an MCAP file.
//!
//! Built on the mcap crate's sans-io `LinearReader`, fed from a buffered file, so memory is
//! bounded by the largest chunk rather than the file. It reads the data section only (the
//! summary repeats schemas and channels) and, instead of failing, stops at the first damaged or
//! missing byte: what a killed recorder leaves behind (no summary, no footer, a torn chunk)
//! reads back up to the last complete record. Whether and why it stopped early is reported by
//! [`RecordScan::damage`], which names the damage (truncated at byte N, a bad record, or an
//! intact data section with a cut summary/footer), the time after which messages are lost and
//! the channels still recording at the cut. A file that is empty or does not start with the
//! MCAP magic is refused at [`RecordScan::open`] ([`RecordError::Unreadable`]).
//!
//! Every tool that reads recordings (`info`, `plot`, `export`, `recover`, `replay`) goes through
//! this scan, and the scan says the damage once at the default log level (WARN, stderr) when it
//! ends, so no tool can use a damaged prefix silently.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::error::RecordError;

/// A schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaRecord {
    /// Schema ID in the file.
    pub id: u16,
    /// Schema name.
    pub name: String,
    /// Schema encoding (`jsonschema` for this project).
    pub encoding: String,
    /// Schema text.
    pub data: Vec<u8>,
}

/// A channel record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelRecord {
    /// Channel ID in the file.
    pub id: u16,
    /// Schema ID (0: none).
    pub schema_id: u16,
    /// Topic name.
    pub topic: String,
    /// Message encoding (`json` for this project).
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// A message record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageRecord {
    /// Channel ID.
    pub channel_id: u16,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// Host time, ns.
    pub log_time: u64,
    /// Board time in ns where known, else host time.
    pub publish_time: u64,
    /// Payload (JSON text for this project).
    pub data: Vec<u8>,
}

/// One record of interest from the data section.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Item {
    /// A schema definition.
    Schema(SchemaRecord),
    /// A channel definition.
    Channel(ChannelRecord),
    /// A message.
    Message(MessageRecord),
    /// A metadata record: name and entries.
    Metadata(String, BTreeMap<String, String>),
}

/// The MCAP magic that opens and closes every file.
pub const MCAP_MAGIC: [u8; 8] = *b"\x89MCAP0\r\n";
/// Footer record (opcode, length, three fields) plus the closing magic: the last bytes of a
/// well-formed file.
const FOOTER_AND_MAGIC_LEN: u64 = 1 + 8 + 20 + 8;
/// MCAP footer opcode.
const OP_FOOTER: u8 = 0x02;
/// A channel counts as "still recording at the cut" when its last message read is this close to
/// the last message read on any channel (the recorder closes a chunk every 500 ms).
const CUT_WINDOW_NS: u64 = 1_000_000_000;

/// What kind of damage ended a scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DamageKind {
    /// The file ends inside the data section (a killed recorder, a cut copy): no data-end record.
    Truncated,
    /// A record in the data section could not be parsed.
    BadRecord,
    /// The data section is complete but the summary/footer after it is cut or wrong: every
    /// message is there, but readers that use the index (Python `mcap`) reject the file.
    Footer,
}

/// Why a scan ended before a well-formed end of file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// What kind of damage.
    pub kind: DamageKind,
    /// Bytes of the file consumed when the reader gave up (for a truncation, the file's length).
    pub near_byte: u64,
    /// The file's length, bytes.
    pub file_len: u64,
    /// What the reader reported.
    pub reason: String,
    /// Log time of the last message read, ns after the first one (`None`: no message).
    pub last_message_ns: Option<u64>,
    /// Channels still recording at the cut: their last message read is within 1 s of the last
    /// message read on any channel, so the lost tail most likely held more of theirs. Empty for
    /// [`DamageKind::Footer`] (no message is lost).
    pub channels_cut: Vec<String>,
}

impl Damage {
    /// True when messages may be lost (the data section itself is damaged).
    pub fn loses_messages(&self) -> bool {
        self.kind != DamageKind::Footer
    }
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.kind {
            DamageKind::Truncated => {
                write!(f, "truncated at byte {} ({})", self.near_byte, self.reason)?
            }
            DamageKind::BadRecord => write!(
                f,
                "unreadable from about byte {} of {} ({})",
                self.near_byte, self.file_len, self.reason
            )?,
            DamageKind::Footer => {
                return write!(
                    f,
                    "data complete, but the summary/footer is damaged at the end of the file \
                     ({} bytes: {}); no message is lost, but readers that use the index \
                     (Python mcap) reject the file",
                    self.file_len, self.reason
                )
            }
        }
        match self.last_message_ns {
            Some(t) => write!(f, "; messages after {:.3} s are lost", t as f64 * 1e-9)?,
            None => write!(f, "; no message could be read")?,
        }
        if !self.channels_cut.is_empty() {
            write!(
                f,
                "; channels still recording at the cut: {}",
                self.channels_cut.join(", ")
            )?;
        }
        Ok(())
    }
}

/// Iterates over the schema, channel, message and metadata records of a file's data section.
pub struct RecordScan {
    path: PathBuf,
    file: BufReader<File>,
    reader: LinearReader,
    bytes_fed: u64,
    file_len: u64,
    past_data_end: bool,
    done: bool,
    damage: Option<Damage>,
    /// Records of interest yielded so far.
    records: u64,
    /// Topic and last log time per channel ID, for the damage report.
    channel_last: HashMap<u16, (String, Option<u64>)>,
    /// First and last message log time, ns.
    first_log: Option<u64>,
    last_log: Option<u64>,
}

impl std::fmt::Debug for RecordScan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordScan")
            .field("path", &self.path)
            .field("bytes_fed", &self.bytes_fed)
            .field("damage", &self.damage)
            .finish_non_exhaustive()
    }
}

impl RecordScan {
    /// Opens `path` for a scan; an empty file or one without the MCAP magic is
    /// [`RecordError::Unreadable`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref().to_path_buf();
        let mut file = File::open(&path).map_err(|e| RecordError::io(&path, e))?;
        let meta = file.metadata().map_err(|e| RecordError::io(&path, e))?;
        if meta.is_dir() {
            return Err(RecordError::Unreadable {
                path,
                reason: "a directory, not an MCAP recording".to_owned(),
            });
        }
        let file_len = meta.len();
        let unreadable = |reason: String| RecordError::Unreadable {
            path: path.clone(),
            reason,
        };
        if file_len == 0 {
            return Err(unreadable(
                "empty file (0 bytes), not an MCAP recording".to_owned(),
            ));
        }
        let mut head = [0u8; 8];
        let got = read_up_to(&mut file, &mut head).map_err(|e| RecordError::io(&path, e))?;
        if got < head.len() || head != MCAP_MAGIC {
            return Err(unreadable(format!(
                "not an MCAP file: it does not start with the MCAP magic (first bytes {})",
                hex(&head[..got])
            )));
        }
        file.seek(SeekFrom::Start(0))
            .map_err(|e| RecordError::io(&path, e))?;
        // No record can be longer than the file: this turns the placeholder length of a torn
        // chunk (u64::MAX) into an error instead of a wait for bytes that never come.
        let limit = usize::try_from(file_len).unwrap_or(usize::MAX).max(1024);
        let reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_end_magic(true)
                .with_record_length_limit(limit),
        );
        Ok(Self {
            path,
            file: BufReader::with_capacity(256 * 1024, file),
            reader,
            bytes_fed: 0,
            file_len,
            past_data_end: false,
            done: false,
            damage: None,
            records: 0,
            channel_last: HashMap::new(),
            first_log: None,
            last_log: None,
        })
    }

    /// Records of interest (schema, channel, message, metadata) read so far.
    pub fn records_read(&self) -> u64 {
        self.records
    }

    /// The file being read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Size of the file in bytes.
    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// True once the data-end record was read and the file ends in a well-formed footer and
    /// the closing magic (the writer closed the file cleanly).
    pub fn complete(&self) -> bool {
        self.past_data_end && self.damage.is_none()
    }

    /// Where and why the scan stopped early, if it did (valid only after the iterator ended).
    pub fn damage(&self) -> Option<&Damage> {
        self.damage.as_ref()
    }

    fn stop(&mut self, kind: DamageKind, reason: String) {
        self.done = true;
        let last = self.last_log;
        let channels_cut = if kind == DamageKind::Footer {
            Vec::new()
        } else {
            let mut cut: Vec<String> = self
                .channel_last
                .values()
                .filter_map(|(topic, t)| {
                    let (t, last) = ((*t)?, last?);
                    (t.saturating_add(CUT_WINDOW_NS) >= last).then(|| topic.clone())
                })
                .collect();
            cut.sort_unstable();
            cut
        };
        let damage = Damage {
            kind,
            near_byte: self.bytes_fed,
            file_len: self.file_len,
            reason,
            last_message_ns: match (self.first_log, last) {
                (Some(a), Some(b)) => Some(b.saturating_sub(a)),
                _ => None,
            },
            channels_cut,
        };
        tracing::warn!("{}: {damage}", self.path.display());
        self.damage = Some(damage);
    }

    /// After the data-end record: the file must end in a footer record and the closing magic.
    fn check_footer(&mut self) -> Result<(), RecordError> {
        let len = self.file_len;
        if len < 8 + FOOTER_AND_MAGIC_LEN {
            self.stop(
                DamageKind::Footer,
                "too short for a footer and the closing magic".to_owned(),
            );
            return Ok(());
        }
        let mut tail = [0u8; FOOTER_AND_MAGIC_LEN as usize];
        let file = self.file.get_mut();
        let read = file
            .seek(SeekFrom::Start(len - FOOTER_AND_MAGIC_LEN))
            .and_then(|_| read_up_to(file, &mut tail));
        let got = read.map_err(|e| RecordError::io(&self.path, e))?;
        let magic_ok = got == tail.len() && tail[tail.len() - 8..] == MCAP_MAGIC;
        let footer_ok = tail[0] == OP_FOOTER && tail[1..9] == 20u64.to_le_bytes();
        if !magic_ok {
            self.stop(
                DamageKind::Footer,
                "it does not end with the MCAP magic".to_owned(),
            );
        } else if !footer_ok {
            self.stop(
                DamageKind::Footer,
                "no footer record before the closing magic".to_owned(),
            );
        }
        Ok(())
    }

    fn note(&mut self, item: &Item) {
        self.records += 1;
        match item {
            Item::Channel(c) => {
                let last = self.channel_last.get(&c.id).and_then(|(_, t)| *t);
                self.channel_last.insert(c.id, (c.topic.clone(), last));
            }
            Item::Message(m) => {
                self.first_log = Some(self.first_log.map_or(m.log_time, |t| t.min(m.log_time)));
                self.last_log = Some(self.last_log.map_or(m.log_time, |t| t.max(m.log_time)));
                if let Some((_, t)) = self.channel_last.get_mut(&m.channel_id) {
                    *t = Some(t.map_or(m.log_time, |t| t.max(m.log_time)));
                }
            }
            Item::Schema(_) | Item::Metadata(..) => {}
        }
    }
}

/// Reads until `buf` is full or the file ends; returns the bytes read.
fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

fn hex(bytes: &[u8]) -> String {
    let parts: Vec<String> = bytes.iter().map(|b| format!("{b:02X}")).collect();
    parts.join(" ")
}

impl Iterator for RecordScan {
    type Item = Result<Item, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    if !self.past_data_end {
                        self.stop(
                            DamageKind::Truncated,
                            "the file ends without a data-end record: an unfinished recording"
                                .to_owned(),
                        );
                    }
                    return None;
                }
                Some(Err(e)) => {
                    // A record that runs past the end of the file is a truncation too.
                    let kind = if self.bytes_fed >= self.file_len {
                        DamageKind::Truncated
                    } else {
                        DamageKind::BadRecord
                    };
                    self.stop(kind, e.to_string());
                    return None;
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let n = loop {
                        match self.file.read(self.reader.insert(need)) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => {
                                self.done = true;
                                return Some(Err(RecordError::io(&self.path, e)));
                            }
                        }
                    };
                    self.bytes_fed += n as u64;
                    self.reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            let reason = format!("bad record (opcode 0x{opcode:02X}): {e}");
                            self.stop(DamageKind::BadRecord, reason);
                            return None;
                        }
                    };
                    let item = match record {
                        Record::Schema { header, data } => Item::Schema(SchemaRecord {
                            id: header.id,
                            name: header.name,
                            encoding: header.encoding,
                            data: data.into_owned(),
                        }),
                        Record::Channel(c) => Item::Channel(ChannelRecord {
                            id: c.id,
                            schema_id: c.schema_id,
                            topic: c.topic,
                            message_encoding: c.message_encoding,
                            metadata: c.metadata,
                        }),
                        Record::Message { header, data } => Item::Message(MessageRecord {
                            channel_id: header.channel_id,
                            sequence: header.sequence,
                            log_time: header.log_time,
                            publish_time: header.publish_time,
                            data: data.into_owned(),
                        }),
                        Record::Metadata(m) => Item::Metadata(m.name, m.metadata),
                        Record::DataEnd(_) => {
                            // The summary section after this repeats schemas and channels and
                            // adds indexes: nothing a linear reader needs.
                            self.past_data_end = true;
                            self.done = true;
                            if let Err(e) = self.check_footer() {
                                return Some(Err(e));
                            }
                            return None;
                        }
                        _ => continue,
                    };
                    self.note(&item);
                    return Some(Ok(item));
                }
            }
        }
        None
    }
}

/// Channel and schema tables built up while scanning.
#[derive(Debug, Clone, Default)]
pub struct Catalog {
    /// Schemas by ID.
    pub schemas: HashMap<u16, SchemaRecord>,
    /// Channels by ID.
    pub channels: HashMap<u16, ChannelRecord>,
}

impl Catalog {
    /// Records a schema or channel; other items are ignored.
    pub fn note(&mut self, item: &Item) {
        match item {
            Item::Schema(s) => {
                self.schemas.insert(s.id, s.clone());
            }
            Item::Channel(c) => {
                self.channels.insert(c.id, c.clone());
            }
            _ => {}
        }
    }

    /// The topic of channel `id`, or `channel#id` for a message whose channel was never seen.
    pub fn topic(&self, id: u16) -> String {
        self.channels
            .get(&id)
            .map_or_else(|| format!("channel#{id}"), |c| c.topic.clone())
    }
}
