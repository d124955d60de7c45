//! Reading MCAP recordings: one reader for every place that reads them (the MCAP source,
//! `evox info`, the dataset), and rosbag2 directories of MCAP or SQLite files ([`bag`]). Files are
//! memory-mapped and read through the mcap crate's sans-io reader, which bounds every record,
//! chunk and message length it reads by [`MAX_RECORD_BYTES`] (and by what the file has left).
//!
//! The MCAP transport's home: the source that replays recordings ([`McapSource`]) and the sink
//! and typed writer that make them ([`McapSink`], [`McapWriter`]) sit here beside the reader.

pub mod bag;
pub mod events;
pub mod sink;
pub mod source;
pub mod inspect;
pub mod recover;

pub use bag::{Bag, BagStorage};
pub use events::{FileEvents, read_events, read_voxel_grids};
pub use sink::{McapSink, McapWriter, partial_path};
pub use source::McapSource;

pub use inspect::{McapInfo, TopicInfo, inspect};

use crate::msgs::{DvsEventArray, EventPacket, RosMessage, from_cdr};
use crate::payload::SourcePacket;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why a recording could not be read; every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Open { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a readable MCAP file: {source}")]
    Format { path: PathBuf, source: mcap::McapError },
    /// The file broke off or is corrupt after `messages` good messages.
    #[error("{path}: stopped reading after {messages} messages: {source}")]
    Read { path: PathBuf, messages: u64, source: mcap::McapError },
    /// A rosbag2 directory that cannot be replayed as it is (metadata, a missing file, SQLite).
    #[error("{path}: rosbag2: {reason}")]
    Bag { path: PathBuf, reason: String },
    /// A bag's metadata.yaml that is unreadable or over the text limits.
    #[error("rosbag2: {0}")]
    Text(Box<crate::text::TextError>),
    #[error("{path}: cannot recover: {reason}")]
    Recover { path: PathBuf, reason: String },
    /// Events that do not decode (`read_events`).
    #[error("{path}: {reason}")]
    Events { path: PathBuf, reason: String },
}

pub type Result<T, E = RecordingError> = std::result::Result<T, E>;

/// The longest record (a chunk, uncompressed, or a message) evox reads: what bounds its memory on a
/// hostile file. Writers cut chunks at 1 to 16 MiB (ros2 bag: 4 MiB).
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// An MCAP file, mapped.
pub struct McapFile {
    path: PathBuf,
    map: memmap2::Mmap,
}

impl McapFile {
    pub fn open(path: &Path) -> Result<Self> {
        let open = |source| RecordingError::Open { path: path.into(), source };
        let file = std::fs::File::open(path).map_err(open)?;
        // SAFETY: a read-only map; nothing borrowed from it outlives `self`, and a concurrent writer
        // can only make the parser see bad bytes, which it reports as errors.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(open)?;
        Ok(Self { path: path.into(), map })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The messages in file order (the order they were written), with their channel.
    pub fn messages(&self) -> Result<Messages<'_>> {
        // Why the sans-io reader: the crate's mapped message stream sets no record-length limit
        // inside chunks and reserves what a chunk or record declares, so a 55 KB file declaring a
        // 3 EB record aborted the process. This reader takes the limit for every length it reads.
        let options = mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES);
        Ok(Messages { file: self, reader: mcap::sans_io::LinearReader::new_with_options(options), channels: Default::default(), at: 0, read: 0, failed: false })
    }

    /// The summary section, when the file has one (and it holds only summary records).
    pub fn summary(&self) -> Option<mcap::Summary> {
        summary_is_plain(&self.map).then(|| mcap::Summary::read(&self.map).ok().flatten()).flatten()
    }

    /// Every metadata record the summary indexes, as (name, key-value pairs).
    pub fn metadata(&self) -> Vec<(String, BTreeMap<String, String>)> {
        let Some(summary) = self.summary() else { return Vec::new() };
        summary.metadata_indexes.iter().filter_map(|idx| mcap::read::metadata(&self.map, idx).ok()).map(|m| (m.name, m.metadata)).collect()
    }
}

/// Whether the summary section the footer points at is a run of whole summary records. mcap
/// 0.26.0's `Summary::read` parses every record there, and its parser panics on a short
/// attachment (the same find as in [`Messages`]); a summary is only an index, so one that holds
/// anything else is not used and the file is read from its start.
fn summary_is_plain(map: &[u8]) -> bool {
    use mcap::records::op;
    const FOOTER: usize = 1 + 8 + 20 + 8; // opcode, length, fields, magic
    let Some(footer) = map.len().checked_sub(FOOTER).map(|at| &map[at..]) else { return false };
    let u64_at = |b: &[u8], i: usize| b.get(i..i + 8).map(|v| u64::from_le_bytes(v.try_into().expect("8 bytes")));
    let Some(start) = u64_at(footer, 9).and_then(|s| usize::try_from(s).ok()) else { return false };
    if start == 0 {
        return true; // no summary: `Summary::read` says so
    }
    let end = map.len() - FOOTER;
    let mut at = start;
    while at < end {
        let (Some(&opcode), Some(len)) = (map.get(at), u64_at(map, at + 1)) else { return false };
        let summary_record = matches!(opcode, op::SCHEMA | op::CHANNEL | op::CHUNK_INDEX | op::ATTACHMENT_INDEX | op::METADATA_INDEX | op::STATISTICS | op::SUMMARY_OFFSET);
        match usize::try_from(len).ok().and_then(|len| (at + 9).checked_add(len)) {
            Some(next) if summary_record && next <= end => at = next,
            _ => return false,
        }
    }
    at == end
}

/// One message and its channel.
pub struct Message<'a> {
    pub channel: Arc<mcap::Channel<'a>>,
    pub sequence: u32,
    pub log_time: u64,
    pub data: Cow<'a, [u8]>,
}

impl Message<'_> {
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// The schema name ("" for a schemaless channel).
    pub fn schema(&self) -> &str {
        self.channel.schema.as_ref().map_or("", |s| s.name.as_str())
    }
}

/// The messages of an [`McapFile`]; after the first error it ends.
pub struct Messages<'a> {
    file: &'a McapFile,
    /// The records, chunks opened. Not the crate's `MessageReader`: that one parses every record,
    /// and mcap 0.26.0's parser slices an attachment by its declared lengths unchecked, so a
    /// 1 KB file with a short attachment panicked (the `mcap` fuzz target, 2026-12-18). Only the
    /// schema, channel and message records that messages need are parsed here.
    reader: mcap::sans_io::LinearReader,
    channels: mcap::read::ChannelAccumulator<'static>,
    /// Bytes of the map handed to the reader so far.
    at: usize,
    read: u64,
    failed: bool,
}

impl<'a> Iterator for Messages<'a> {
    type Item = Result<Message<'a>>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        use mcap::records::op;
        use mcap::sans_io::LinearReadEvent;
        let fail = |this: &mut Self, source| {
            this.failed = true;
            Some(Err(RecordingError::Read { path: this.file.path.clone(), messages: this.read, source }))
        };
        loop {
            // What the event asks for, decided while its record borrows the reader.
            enum Step<'m> {
                Feed(usize),
                Got(Message<'m>),
                Skip,
                Fail(mcap::McapError),
            }
            let channels = &mut self.channels;
            let mut record = |opcode, data| -> Result<Option<Message<'static>>, mcap::McapError> {
                Ok(match mcap::parse_record(opcode, data)? {
                    mcap::records::Record::Schema { header, data } => channels.add_schema_from_slice(header, &data).map(|()| None)?,
                    mcap::records::Record::Channel(c) => channels.add_channel(c).map(|()| None)?,
                    mcap::records::Record::Message { header, data } => {
                        let channel = channels.get(header.channel_id).ok_or(mcap::McapError::UnknownChannel(header.sequence, header.channel_id))?;
                        Some(Message { channel, sequence: header.sequence, log_time: header.log_time, data: Cow::Owned(data.into_owned()) })
                    }
                    _ => None,
                })
            };
            let step = match self.reader.next_event()? {
                Ok(LinearReadEvent::ReadRequest(need)) => Step::Feed(need),
                // Schemas and channels also come again in the summary; identical repeats are fine.
                Ok(LinearReadEvent::Record { opcode: opcode @ (op::SCHEMA | op::CHANNEL | op::MESSAGE), data }) => match record(opcode, data) {
                    Ok(Some(m)) => Step::Got(m),
                    Ok(None) => Step::Skip,
                    Err(e) => Step::Fail(e),
                },
                Ok(LinearReadEvent::Record { .. }) => Step::Skip,
                Err(e) => Step::Fail(e),
            };
            match step {
                Step::Feed(need) => {
                    // Never more than the file has left: a record length is only a claim.
                    let rest = &self.file.map[self.at..];
                    let n = need.min(rest.len());
                    self.reader.insert(n)[..n].copy_from_slice(&rest[..n]);
                    self.reader.notify_read(n);
                    self.at += n;
                }
                Step::Got(m) => {
                    self.read += 1;
                    return Some(Ok(m));
                }
                Step::Skip => {}
                Step::Fail(e) => return fail(self, e),
            }
        }
    }
}

/// Which event message type a channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventSchema {
    Packet,
    DvsArray,
}

impl EventSchema {
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            n if n == EventPacket::NAME => Some(Self::Packet),
            n if n == DvsEventArray::NAME => Some(Self::DvsArray),
            _ => None,
        }
    }
}

/// Decodes one event message into packets (one for EventPacket, one or more for EventArray).
pub fn message_to_packets(schema: EventSchema, topic: &str, data: &[u8], log_time_ns: u64) -> Result<Vec<SourcePacket>, crate::msgs::CdrError> {
    Ok(match schema {
        EventSchema::Packet => vec![SourcePacket::from_event_packet(topic, from_cdr(data)?, log_time_ns)],
        EventSchema::DvsArray => SourcePacket::from_dvs(topic, &from_cdr(data)?, log_time_ns),
    })
}
