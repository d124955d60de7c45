//! iniVation AEDAT 4.0 files (DV software: DAVIS, DVXplorer), read by `evox convert`.
//!
//! Layout: the magic `#!AER-DAT4.0\r\n`; a size-prefixed `IOHeader` flatbuffer (compression,
//! position of the file data table, and an XML description of the streams: type identifier and,
//! for events, `sizeX` / `sizeY`); then packets, each an i32 stream id, a u32 size and that many
//! bytes: a size-prefixed flatbuffer, compressed as a whole (LZ4 frame or zstd) when the header
//! says so. Event packets have the identifier `EVTS` and a vector of 16-byte structs
//! `{ t: i64 µs, x: i16, y: i16, on: bool }`. Packets end at the file data table, or at the end.
//!
//! Every length is checked against the file and every flatbuffer is run through the flatbuffers
//! verifier before it is read; a packet that fails is a named error with its byte offset, and the
//! packets after it are still read (their sizes chain from the file, not from the bad packet).

use super::{DecodeStats, EventSink, TimeTracker, checked_event};
use std::borrow::Cow;
use std::io::Read;
use std::path::{Path, PathBuf};

const MAGIC: &[u8] = b"#!AER-DAT4.0\r\n";
/// No packet decompresses to more than this (a hostile size cannot exhaust memory).
pub const MAX_PACKET_BYTES: u64 = 256 << 20;

/// Why an AEDAT4 file, or one of its packets, could not be read; names the file and the offset.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Aedat4Error {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not an AEDAT 4.0 file (no `#!AER-DAT4.0` magic)")]
    NotAedat4 { path: PathBuf },
    #[error("{path}: bad IOHeader: {reason}")]
    Header { path: PathBuf, reason: String },
    #[error("{path}: no event stream (typeIdentifier EVTS with sizeX/sizeY) in the description")]
    NoEventStream { path: PathBuf },
    #[error("{path}: the description says a {width}x{height} sensor, over evox's limit of {} pixels (16 Mpx, each side below 32768)", super::MAX_SENSOR_PIXELS)]
    SensorTooLarge { path: PathBuf, width: u32, height: u32 },
    #[error("{path}: packet at byte {offset}: {reason}")]
    Packet { path: PathBuf, offset: u64, reason: String },
}

/// How the packets are compressed (IOHeader `compression`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    None,
    Lz4,
    Zstd,
}

/// One stream of the file, from the description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stream {
    pub id: i32,
    /// `typeIdentifier`: EVTS, FRME, IMUS, TRIG, ...
    pub kind: String,
    /// `sizeX` x `sizeY`, where given.
    pub size: Option<(u32, u32)>,
}

/// An AEDAT4 file, mapped.
pub struct Aedat4File {
    path: PathBuf,
    map: memmap2::Mmap,
    pub compression: Compression,
    pub streams: Vec<Stream>,
    /// Where the packets start and end (the file data table, or the end of the file).
    packets: std::ops::Range<usize>,
}

/// One packet: its stream, where it starts, and its flatbuffer (decompressed).
pub struct Packet<'a> {
    pub stream: i32,
    pub offset: u64,
    pub data: Cow<'a, [u8]>,
}

impl Aedat4File {
    pub fn open(path: &Path) -> Result<Self, Aedat4Error> {
        let io = |source| Aedat4Error::Io { path: path.into(), source };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: a read-only map; every read below is bounds-checked, so a concurrent writer can
        // only make packets fail as errors.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        if !map.starts_with(MAGIC) {
            return Err(Aedat4Error::NotAedat4 { path: path.into() });
        }
        let header_err = |reason: String| Aedat4Error::Header { path: path.into(), reason };
        let len_at = MAGIC.len();
        let len = map.get(len_at..len_at + 4).map(|b| u32::from_le_bytes(b.try_into().unwrap()) as usize).ok_or_else(|| header_err("file ends before the header length".into()))?;
        let start = len_at + 4;
        // The length and the header are one size-prefixed flatbuffer (its alignment counts from the prefix).
        let bytes = map.get(len_at..start.saturating_add(len)).ok_or_else(|| header_err(format!("declares {len} bytes, the file has {}", map.len() - start)))?;
        let header = flatbuffers::size_prefixed_root::<fb::IoHeader>(bytes).map_err(|e| header_err(e.to_string()))?;
        let compression = match header.compression() {
            0 => Compression::None,
            1 | 2 => Compression::Lz4,
            3 | 4 => Compression::Zstd,
            other => return Err(header_err(format!("unknown compression {other}"))),
        };
        let end = match header.file_data_position() {
            p if p < 0 => map.len(),
            p if p as u64 > map.len() as u64 => {
                tracing::warn!("{}: the file data table should be at byte {p}, past the end ({} bytes): a truncated file, read to its end", path.display(), map.len());
                map.len()
            }
            p if (p as u64) < (start + len) as u64 => return Err(header_err(format!("file data table at {p}, inside the header"))),
            p => p as usize,
        };
        let streams = parse_description(header.description().unwrap_or_default()).map_err(header_err)?;
        Ok(Self { path: path.into(), compression, streams, packets: start + len..end, map })
    }

    /// The first event stream that says its sensor size: (id, width, height).
    pub fn event_stream(&self) -> Result<(i32, u32, u32), Aedat4Error> {
        let (id, width, height) = self.streams.iter().find_map(|s| (s.kind == "EVTS").then_some(s.size.map(|(w, h)| (s.id, w, h))).flatten()).ok_or_else(|| Aedat4Error::NoEventStream { path: self.path.clone() })?;
        if !super::sensor_within_limits(width, height) {
            return Err(Aedat4Error::SensorTooLarge { path: self.path.clone(), width, height });
        }
        Ok((id, width, height))
    }

    /// The packets in file order. A packet whose bytes cannot be had (decompression) is an error
    /// and the next one is still read; a size that runs past the end ends the iteration.
    pub fn packets(&self) -> impl Iterator<Item = Result<Packet<'_>, Aedat4Error>> + '_ {
        let mut pos = self.packets.start;
        std::iter::from_fn(move || {
            if pos >= self.packets.end {
                return None;
            }
            let offset = pos as u64;
            let err = |reason: String| Aedat4Error::Packet { path: self.path.clone(), offset, reason };
            let head = &self.map[pos..self.packets.end];
            if head.len() < 8 {
                pos = self.packets.end;
                return Some(Err(err(format!("{} trailing bytes, not a packet header", head.len()))));
            }
            let stream = i32::from_le_bytes(head[0..4].try_into().unwrap());
            let size = u32::from_le_bytes(head[4..8].try_into().unwrap()) as usize;
            let Some(body) = head.get(8..8 + size) else {
                pos = self.packets.end;
                return Some(Err(err(format!("declares {size} bytes, only {} remain (truncated file)", head.len() - 8))));
            };
            pos += 8 + size;
            Some(self.decompress(body).map(|data| Packet { stream, offset, data }).map_err(err))
        })
    }

    fn decompress<'a>(&self, body: &'a [u8]) -> Result<Cow<'a, [u8]>, String> {
        let mut out = Vec::new();
        let limited = |r: &mut dyn Read, out: &mut Vec<u8>| -> Result<(), String> {
            r.take(MAX_PACKET_BYTES + 1).read_to_end(out).map_err(|e| e.to_string())?;
            match out.len() as u64 > MAX_PACKET_BYTES {
                true => Err(format!("decompresses to more than {MAX_PACKET_BYTES} bytes")),
                false => Ok(()),
            }
        };
        match self.compression {
            Compression::None => return Ok(Cow::Borrowed(body)),
            Compression::Lz4 => limited(&mut lz4::Decoder::new(body).map_err(|e| format!("LZ4: {e}"))?, &mut out).map_err(|e| format!("LZ4: {e}"))?,
            Compression::Zstd => limited(&mut zstd::Decoder::with_buffer(body).map_err(|e| format!("zstd: {e}"))?, &mut out).map_err(|e| format!("zstd: {e}"))?,
        }
        Ok(Cow::Owned(out))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Decodes the EVTS packets of one stream (times in ns), checked against the sensor; events with
/// a negative time are counted out of range.
#[derive(Debug, Clone)]
pub struct Aedat4Decoder {
    sensor: (u32, u32),
    clock: TimeTracker,
    pub stats: DecodeStats,
}

impl Aedat4Decoder {
    pub fn new(width: u32, height: u32) -> Self {
        Self { sensor: (width, height), clock: TimeTracker::default(), stats: DecodeStats::default() }
    }

    pub fn decode<S: EventSink>(&mut self, data: &[u8], sink: &mut S) -> Result<(), String> {
        // Size prefix, root offset, then the identifier (flatbuffers' own check asserts on short input).
        if data.get(8..12) != Some(b"EVTS".as_slice()) {
            return Err("not an event packet (no EVTS identifier)".into());
        }
        let packet = flatbuffers::size_prefixed_root::<fb::EventPacket>(data).map_err(|e| format!("bad event packet: {e}"))?;
        for e in packet.elements() {
            let t = i64::from_le_bytes(e[0..8].try_into().unwrap());
            let (x, y) = (i16::from_le_bytes([e[8], e[9]]), i16::from_le_bytes([e[10], e[11]]));
            match (u64::try_from(t), u32::try_from(x), u32::try_from(y)) {
                (Ok(t), Ok(x), Ok(y)) => {
                    self.clock.at(t.saturating_mul(1000), &mut self.stats, sink);
                    checked_event(x, y, e[12] != 0, self.sensor, &mut self.stats, sink);
                }
                _ => self.stats.out_of_range += 1,
            }
        }
        Ok(())
    }
}

/// The streams of the description XML: `<dv><node name="outInfo"><node name="ID">` with
/// `typeIdentifier` and an `info` node with `sizeX` / `sizeY`.
fn parse_description(xml: &str) -> Result<Vec<Stream>, String> {
    fn attr<'a>(node: roxmltree::Node<'a, '_>, key: &str) -> Option<&'a str> {
        node.children().find(|c| c.has_tag_name("attr") && c.attribute("key") == Some(key)).and_then(|c| c.text()).map(str::trim)
    }
    fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
        node.children().find(|c| c.has_tag_name("node") && c.attribute("name") == Some(name))
    }
    crate::text::check(xml, crate::text::Syntax::Xml).map_err(|line| format!("description XML: line {line} nests deeper than the limit of {} levels", crate::text::MAX_NESTING))?;
    let doc = roxmltree::Document::parse(xml).map_err(|e| format!("description XML: {e}"))?;
    let Some(out_info) = child(doc.root_element(), "outInfo") else { return Err("description has no outInfo node".into()) };
    let mut streams = Vec::new();
    for node in out_info.children().filter(|c| c.has_tag_name("node")) {
        let id = node.attribute("name").and_then(|n| n.parse().ok()).ok_or("a stream node without a numeric name")?;
        let kind = attr(node, "typeIdentifier").unwrap_or_default().to_string();
        let size = child(node, "info").and_then(|info| {
            let dim = |k| attr(info, k).and_then(|v| v.parse::<u32>().ok()).filter(|&v| v > 0);
            Some((dim("sizeX")?, dim("sizeY")?))
        });
        streams.push(Stream { id, kind, size });
    }
    Ok(streams)
}

/// The two flatbuffer tables evox reads, written as flatc would generate them (no build-time
/// flatc): accessors over a verified `Table`.
mod fb {
    use flatbuffers::{Follow, ForwardsUOffset, InvalidFlatbuffer, Table, Vector, Verifiable, Verifier};

    /// An event struct: 16 bytes, read field by field by [`super::Aedat4Decoder`].
    #[repr(transparent)]
    #[derive(Clone, Copy)]
    pub struct RawEvent(pub [u8; 16]);
    impl<'a> Follow<'a> for RawEvent {
        type Inner = &'a [u8; 16];
        unsafe fn follow(buf: &'a [u8], loc: usize) -> Self::Inner {
            buf[loc..loc + 16].try_into().unwrap()
        }
    }
    impl Verifiable for RawEvent {
        fn run_verifier(v: &mut Verifier, pos: usize) -> Result<(), InvalidFlatbuffer> {
            v.in_buffer::<Self>(pos)
        }
    }
    impl flatbuffers::SimpleToVerifyInSlice for RawEvent {}

    macro_rules! table {
        ($name:ident) => {
            pub struct $name<'a>(Table<'a>);
            impl<'a> Follow<'a> for $name<'a> {
                type Inner = Self;
                unsafe fn follow(buf: &'a [u8], loc: usize) -> Self {
                    // SAFETY: as in flatc's output: `loc` is a table position the caller verified.
                    Self(unsafe { Table::new(buf, loc) })
                }
            }
        };
    }

    table!(IoHeader);
    impl Verifiable for IoHeader<'_> {
        fn run_verifier(v: &mut Verifier, pos: usize) -> Result<(), InvalidFlatbuffer> {
            v.visit_table(pos)?
                .visit_field::<i32>("compression", 4, false)?
                .visit_field::<i64>("file_data_position", 6, false)?
                .visit_field::<ForwardsUOffset<&str>>("description", 8, false)?
                .finish();
            Ok(())
        }
    }
    impl<'a> IoHeader<'a> {
        // SAFETY (all accessors): the buffer passed the verifier above for these slots and types.
        pub fn compression(&self) -> i32 {
            unsafe { self.0.get::<i32>(4, Some(0)) }.unwrap_or(0)
        }
        pub fn file_data_position(&self) -> i64 {
            unsafe { self.0.get::<i64>(6, Some(-1)) }.unwrap_or(-1)
        }
        pub fn description(&self) -> Option<&'a str> {
            unsafe { self.0.get::<ForwardsUOffset<&str>>(8, None) }
        }
    }

    table!(EventPacket);
    impl Verifiable for EventPacket<'_> {
        fn run_verifier(v: &mut Verifier, pos: usize) -> Result<(), InvalidFlatbuffer> {
            v.visit_table(pos)?.visit_field::<ForwardsUOffset<Vector<'_, RawEvent>>>("elements", 4, false)?.finish();
            Ok(())
        }
    }
    impl<'a> EventPacket<'a> {
        pub fn elements(&self) -> impl Iterator<Item = &'a [u8; 16]> + 'a {
            // SAFETY: verified above.
            unsafe { self.0.get::<ForwardsUOffset<Vector<'a, RawEvent>>>(4, None) }.into_iter().flat_map(|v| v.iter())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn description_gives_streams_and_sizes() {
        let xml = r#"<dv version="2.0"><node name="outInfo" path="/o/">
            <node name="0" path="/o/0/"><attr key="typeIdentifier" type="string">EVTS</attr>
              <node name="info" path="/o/0/info/"><attr key="sizeX" type="int">346</attr><attr key="sizeY" type="int">260</attr></node></node>
            <node name="2" path="/o/2/"><attr key="typeIdentifier" type="string">IMUS</attr></node></node></dv>"#;
        let s = parse_description(xml).unwrap();
        assert_eq!(s, vec![Stream { id: 0, kind: "EVTS".into(), size: Some((346, 260)) }, Stream { id: 2, kind: "IMUS".into(), size: None }]);
        assert!(parse_description("<dv><node name=\"x\"/></dv>").is_err());
        assert!(parse_description("<dv").is_err());
    }

    #[test]
    fn hostile_packets_are_named_errors() {
        let mut d = Aedat4Decoder::new(10, 10);
        let mut sink = crate::codec::EventVec::new();
        // Claims an EVTS packet with a vector running past the buffer.
        let mut bad = vec![0u8; 4];
        bad.extend_from_slice(&[12, 0, 0, 0]);
        bad.extend_from_slice(b"EVTS");
        bad.extend_from_slice(&[0xFF; 16]);
        let n = bad.len() as u32 - 4;
        bad[0..4].copy_from_slice(&n.to_le_bytes());
        assert!(d.decode(&bad, &mut sink).is_err());
        assert!(d.decode(b"", &mut sink).is_err());
        assert!(sink.events.is_empty());
    }
}
