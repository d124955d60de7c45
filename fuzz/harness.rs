//! What each fuzz target does with its bytes. The same file is the `evox-fuzz` library that the
//! libFuzzer binaries in `fuzz_targets/` call and a module of the normal test suite
//! (`tests/fuzz_corpus.rs`), which replays the committed corpus through every target, so CI keeps
//! them honest without fuzzing.
//!
//! A target returns normally for any input that evox refuses with an error; it panics (a crash
//! for libFuzzer) only where an oracle fails or evox itself panics.

use evox::codec::{Encoding, EventSink, EventVec, Evt2Decoder, Evt2Version, StreamDecoder};
use evox::frame::WindowAccumulator;
use evox::msgs::{DvsEventArray, EventPacket, VoxelGrid, from_cdr, to_cdr};
use evox::recording::{EventSchema, message_to_packets};
use evox::recording::McapSource;
use evox::source::EventSource;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

/// A target's name and its entry point.
pub type Target = (&'static str, fn(&[u8]));

/// Every target by name, for the corpus replay.
pub const TARGETS: [Target; 8] = [("mcap", mcap), ("cdr", cdr), ("codec", codec), ("npz", npz), ("mesh", mesh), ("raw", raw), ("bag", bag), ("events", events)];

/// Writes `bytes` to a file named `name` in this process's scratch directory: the readers under
/// test map files, as they do in the node.
fn scratch(name: &str, bytes: &[u8]) -> PathBuf {
    thread_local! {
        static DIR: tempfile::TempDir = tempfile::Builder::new().prefix("evox-fuzz-").tempdir().expect("scratch directory");
    }
    let path = DIR.with(|d| d.path().join(name));
    std::fs::write(&path, bytes).expect("writing the scratch file");
    path
}

/// MCAP bytes -> packets -> scans, at the sensor's size and at 256x256. Scans of 4 frames (20 ms),
/// not the paper's 100: the framing is the same, and a small seed then makes several scans.
pub fn mcap(bytes: &[u8]) {
    let path = scratch("input.mcap", bytes);
    let mut packets = Vec::new();
    let report = McapSource::new(vec![path], None, 0.0).run(&AtomicBool::new(false), &mut |p| {
        packets.push(p);
        ControlFlow::Continue(())
    });
    assert_eq!(report.packets, packets.len() as u64, "the report counts every packet handed on");
    let base = evox::config::Config::default().framing();
    for out_size in [None, Some((256, 256))] {
        let cfg = evox::framing::FramingConfig { out_size, scan_frames: 4, ..base.clone() };
        cfg.validate().expect("the fuzz framing is valid");
        // Scans are checked as they come and not kept: a stream may hold any number of them.
        evox::framing::FramingChain::new(&cfg, false).offline_each(packets.iter().cloned(), |s| {
            assert_eq!(s.frames, cfg.scan_frames, "a scan holds exactly its frames");
            assert_eq!(s.data.len(), s.frames * s.channels * s.height * s.width, "a scan's data is its frames");
            // (Values of scans with events only: a time jump makes thousands of empty ones.)
            assert!(s.events == 0 || s.data.iter().all(|v| (0.0..=1.0).contains(v)), "frame values outside [0, 1]");
            ControlFlow::Continue(())
        });
    }
}

/// CDR of EventPacket, EventArray and VoxelGrid: what decodes re-encodes to bytes that decode to
/// the same message (compared as bytes, so NaN probabilities compare equal), and the event
/// messages become packets or a named error.
pub fn cdr(bytes: &[u8]) {
    macro_rules! round_trip {
        ($t:ty) => {
            if let Ok(m) = from_cdr::<$t>(bytes) {
                let once = to_cdr(&m);
                let twice = to_cdr(&from_cdr::<$t>(&once).unwrap_or_else(|e| panic!("evox's own {} CDR did not decode: {e}", stringify!($t))));
                assert_eq!(once, twice, "{}: encode(decode(encode(m))) != encode(m)", stringify!($t));
            }
        };
    }
    round_trip!(EventPacket);
    round_trip!(DvsEventArray);
    round_trip!(VoxelGrid);
    for schema in [EventSchema::Packet, EventSchema::DvsArray] {
        let _ = message_to_packets(schema, "/events", bytes, 0);
    }
}

/// Reads `N` bytes from the front of `data` (zeros past its end).
fn take<const N: usize>(data: &mut &[u8]) -> [u8; N] {
    let mut out = [0; N];
    let n = N.min(data.len());
    out[..n].copy_from_slice(&data[..n]);
    *data = &data[n..];
    out
}

/// The codecs the targets drive: the node's packet encodings, and EVT 2.0 / 2.1 (RAW files).
#[derive(Debug, Clone, Copy)]
enum Codec {
    Stream(Encoding),
    Evt2(Evt2Version),
}

impl Codec {
    const ALL: [Codec; 7] = [
        Codec::Stream(Encoding::Evt3),
        Codec::Stream(Encoding::Mono),
        Codec::Stream(Encoding::Libcaer),
        Codec::Stream(Encoding::LibcaerCmp),
        Codec::Evt2(Evt2Version::V20),
        Codec::Evt2(Evt2Version::V21 { halves_swapped: false }),
        Codec::Evt2(Evt2Version::V21 { halves_swapped: true }),
    ];

    /// The word size at which a stream may be cut without changing what it decodes to; `None`
    /// where the packet is the unit (libcaer's time offsets start over in every packet).
    fn cut_word(self) -> Option<usize> {
        match self {
            Codec::Stream(Encoding::Evt3) => Some(2),
            Codec::Stream(Encoding::Mono) => Some(8),
            Codec::Stream(_) => None,
            Codec::Evt2(Evt2Version::V20) => Some(4),
            Codec::Evt2(Evt2Version::V21 { .. }) => Some(8),
        }
    }

    /// Decodes `pieces` in order with one decoder: (events, event count, windows where the sensor
    /// is small enough to make them quickly).
    fn decode(self, pieces: &[&[u8]], width: u32, height: u32, time_base: u64) -> (Vec<evox::codec::Event>, u64, Option<Vec<evox::payload::EventWindow>>) {
        let mut events = EventVec::new();
        let count = self.run(pieces, width, height, time_base, &mut events, |_| {});
        let windows = (u64::from(width) * u64::from(height) <= 1 << 20).then(|| {
            let mut acc = WindowAccumulator::new(width, height, 5_000_000);
            let mut out = Vec::new();
            // Closed windows leave after every packet, as the node's windower takes them.
            self.run(pieces, width, height, time_base, &mut acc, |acc| out.append(&mut acc.out));
            acc.finish();
            out.append(&mut acc.out);
            out
        });
        (events.events, count, windows)
    }

    fn run<S: EventSink>(self, pieces: &[&[u8]], width: u32, height: u32, time_base: u64, sink: &mut S, mut after_packet: impl FnMut(&mut S)) -> u64 {
        match self {
            Codec::Stream(e) => {
                let mut d = StreamDecoder::new(e, width, height);
                for piece in pieces {
                    let _ = d.decode(piece, time_base, sink);
                    after_packet(sink);
                }
                d.stats().events
            }
            Codec::Evt2(v) => {
                let mut d = Evt2Decoder::new(width, height, v);
                for piece in pieces {
                    let _ = d.decode(piece, sink);
                    after_packet(sink);
                }
                d.stats.events
            }
        }
    }
}

/// Each codec on arbitrary sensor sizes, time bases and packet cuts. The input starts with an
/// 8-byte setting (codec, width, height, time base, two cut points), then the payload. Every event
/// lies inside the sensor, and where the stream's state carries across packets (EVT3, EVT 2.x) or
/// its words stand alone (mono), the payload cut at two word boundaries decodes to exactly the
/// events and windows of the whole.
pub fn codec(mut data: &[u8]) {
    let [c, w0, w1, h0, h1, tb, c0, c1] = take::<8>(&mut data);
    let codec = Codec::ALL[usize::from(c) % Codec::ALL.len()];
    let (width, height) = (u32::from(u16::from_le_bytes([w0, w1]) & 0x7FFF) + 1, u32::from(u16::from_le_bytes([h0, h1]) & 0x7FFF) + 1);
    let time_base = u64::from(tb) << (tb % 64);
    let whole = codec.decode(&[data], width, height, time_base);
    for ev in &whole.0 {
        assert!(u32::from(ev.x) < width && u32::from(ev.y) < height, "{codec:?} event ({}, {}) outside {width}x{height}", ev.x, ev.y);
    }
    for w in whole.2.iter().flatten() {
        assert!(w.start_ns < w.end_ns && w.end_ns - w.start_ns == 5_000_000, "{codec:?}: window {} spans {}..{} ns", w.index, w.start_ns, w.end_ns);
    }
    let Some(word) = codec.cut_word() else { return };
    let cut = |c: u8| (usize::from(c) * data.len() / 255) / word * word;
    let (a, b) = (cut(c0.min(c1)), cut(c0.max(c1)));
    let split = codec.decode(&[&data[..a], &data[a..b], &data[b..]], width, height, time_base);
    assert_eq!(whole.0, split.0, "{codec:?}: cut at {a} and {b}, the events differ");
    assert_eq!(whole.1, split.1, "{codec:?}: cut at {a} and {b}, the event counts differ");
    assert_eq!(whole.2, split.2, "{codec:?}: cut at {a} and {b}, the windows differ");
}

/// events.npz and voxels.npz of the dataset layout: read, or a named error.
pub fn npz(bytes: &[u8]) {
    let path = scratch("events.npz", bytes);
    let _ = evox::dataset::read_events_npz(&path);
    let _ = evox::dataset::read_voxels(&path);
}

/// OBJ, STL, PLY and OFF (the first byte picks the extension): a mesh that loads normalises and
/// voxelises into a 32^3 grid.
pub fn mesh(bytes: &[u8]) {
    let Some((&kind, rest)) = bytes.split_first() else { return };
    let path = scratch(["mesh.obj", "mesh.stl", "mesh.ply", "mesh.off"][usize::from(kind % 4)], rest);
    if let Ok(mut m) = evox::sim::mesh::load(&path) {
        m.normalise();
        assert_eq!(m.voxelize(32).len(), 32 * 32 * 32);
    }
}

/// A Prophesee RAW file cut into packets as `evox convert` does: the packets, joined, are the
/// file's words, in order, with nothing left out.
pub fn raw(bytes: &[u8]) {
    let (period, rest) = bytes.split_at(bytes.len().min(2));
    let period_us = u64::from(u16::from_le_bytes([period.first().copied().unwrap_or(1), period.get(1).copied().unwrap_or(0)])).max(1);
    let path = scratch("input.raw", rest);
    let Ok(file) = evox::codec::raw::RawFile::open(&path, Some((1280, 720))) else { return };
    let words = &file.data()[..file.data().len() & !1];
    let packets = evox::codec::raw::split_by_time(words, period_us);
    let mut at = 0;
    for (_, range) in &packets {
        assert_eq!(range.start, at, "packets leave a gap or overlap at byte {at}");
        assert!(range.end > range.start, "an empty packet at byte {at}");
        at = range.end;
    }
    assert_eq!(at, words.len(), "the packets end before the words do");
}

/// A rosbag2 directory: the first byte picks what the rest is, its `metadata.yaml` (a `.db3` of
/// the seed's beside it) or its `.db3` file (under a fixed metadata.yaml). A bag that opens replays
/// into packets, each counted.
pub fn bag(bytes: &[u8]) {
    // What rosbags writes for the seed bag (tests/py/bag_write.py), one event topic.
    const METADATA: &str = "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n  relative_file_paths:\n  - bag.db3\n  duration:\n    nanoseconds: 1000000000\n  starting_time:\n    nanoseconds_since_epoch: 0\n  message_count: 4\n  topics_with_message_count:\n  - message_count: 4\n    topic_metadata:\n      name: /event_camera/events\n      offered_qos_profiles: []\n      serialization_format: cdr\n      type: event_camera_msgs/msg/EventPacket\n";
    let Some((&kind, rest)) = bytes.split_first() else { return };
    let dir = scratch("bag", b"").with_extension("d");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("the bag directory");
    let (meta, db3): (&[u8], &[u8]) = if kind % 2 == 0 { (rest, b"") } else { (METADATA.as_bytes(), rest) };
    std::fs::write(dir.join("metadata.yaml"), meta).expect("metadata.yaml");
    std::fs::write(dir.join("bag.db3"), db3).expect("bag.db3");
    if evox::recording::Bag::open(&dir).is_err() {
        return;
    }
    let mut n = 0u64;
    let report = McapSource::new(vec![dir], None, 0.0).run(&AtomicBool::new(false), &mut |_| {
        n += 1;
        ControlFlow::Continue(())
    });
    assert_eq!(report.packets, n, "the report counts every packet handed on");
}

/// Any file through `recording::read_events` (RAW, AEDAT4 with its header and packets, MCAP), as
/// the Python package reads them: events inside the sensor, or a named error.
pub fn events(bytes: &[u8]) {
    let Some((&kind, rest)) = bytes.split_first() else { return };
    let path = scratch(["input.aedat4", "input.raw", "input.mcap"][usize::from(kind % 3)], rest);
    if let Ok(f) = evox::recording::read_events(&path, None, Some((1280, 720))) {
        let (w, h) = f.sensor;
        assert!(f.events.iter().all(|e| u32::from(e.x) < w && u32::from(e.y) < h), "an event outside the {w}x{h} sensor");
    }
}
