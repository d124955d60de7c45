//! Every event of a file, decoded: MCAP recordings and rosbag2 directories (through the node's own
//! source and decoders), Prophesee RAW (EVT 2.0, 2.1, 3.0) and AEDAT4. What the Python package's
//! `evox.read_events` returns; the first event stream is read, or the one on `topic`. And the other
//! way's end: the voxel grids of an output MCAP (`evox.read_voxels`).

use super::RecordingError;
use crate::codec::aedat4::Aedat4File;
use crate::codec::raw::{RawFile, RawFormat};
use crate::codec::{Encoding, Event, EventVec, Evt2Decoder, StreamDecoder};
use crate::source::EventSource;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// A file's events (times in ns of sensor time) and its sensor size.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FileEvents {
    pub events: Vec<Event>,
    pub sensor: (u32, u32),
}

fn bad(path: &Path, reason: impl ToString) -> RecordingError {
    RecordingError::Events { path: path.into(), reason: reason.to_string() }
}

/// Reads every event of `path`; the first packet or word that does not decode is an error naming
/// the file. `sensor` is the sensor size of a RAW file whose header does not give it.
pub fn read_events(path: &Path, topic: Option<&str>, sensor: Option<(u32, u32)>) -> Result<FileEvents, RecordingError> {
    let mut head = [0u8; 12];
    let n = match std::fs::File::open(path).and_then(|mut f| std::io::Read::read(&mut f, &mut head)) {
        Ok(n) => n,
        Err(_) if path.is_dir() => 0,
        Err(source) => return Err(RecordingError::Open { path: path.into(), source }),
    };
    if head[..n].starts_with(b"#!AER-DAT4.0") {
        aedat4(path)
    } else if head[..n].starts_with(b"%") {
        raw(path, sensor)
    } else {
        mcap_or_bag(path, topic)
    }
}

fn raw(path: &Path, sensor: Option<(u32, u32)>) -> Result<FileEvents, RecordingError> {
    let file = RawFile::open(path, sensor).map_err(|e| bad(path, e))?;
    let mut sink = EventVec::new();
    match file.format {
        RawFormat::Evt3 => StreamDecoder::new(Encoding::Evt3, file.width, file.height).decode(file.data(), 0, &mut sink),
        RawFormat::Evt2(version) => Evt2Decoder::new(file.width, file.height, version).decode(file.data(), &mut sink),
    }
    .map_err(|e| bad(path, e))?;
    Ok(FileEvents { events: sink.events, sensor: (file.width, file.height) })
}

fn aedat4(path: &Path) -> Result<FileEvents, RecordingError> {
    let file = Aedat4File::open(path).map_err(|e| bad(path, e))?;
    let (stream, width, height) = file.event_stream().map_err(|e| bad(path, e))?;
    let mut decoder = crate::codec::aedat4::Aedat4Decoder::new(width, height);
    let mut sink = EventVec::new();
    for packet in file.packets() {
        let packet = packet.map_err(|e| bad(path, e))?;
        if packet.stream == stream {
            decoder.decode(&packet.data, &mut sink).map_err(|reason| bad(path, format!("packet at byte {}: {reason}", packet.offset)))?;
        }
    }
    Ok(FileEvents { events: sink.events, sensor: (width, height) })
}

fn mcap_or_bag(path: &Path, topic: Option<&str>) -> Result<FileEvents, RecordingError> {
    if path.is_dir() {
        super::Bag::open(path)?;
    } else {
        super::McapFile::open(path)?;
    }
    let mut source = super::McapSource::new(vec![path.into()], topic.map(String::from), 0.0);
    let (mut decoder, mut sink, mut error) = (None::<(String, StreamDecoder)>, EventVec::new(), None);
    let mut sensor = (0, 0);
    let report = source.run(&AtomicBool::new(false), &mut |p| {
        let decoded = Encoding::parse(&p.encoding).and_then(|enc| {
            let (stream, d) = decoder.get_or_insert_with(|| (p.stream.clone(), StreamDecoder::new(enc, p.width, p.height)));
            if *stream != p.stream {
                return Ok(()); // a second event stream: the first is read
            }
            sensor = (p.width, p.height);
            d.decode(&p.payload, p.time_base_ns, &mut sink)
        });
        match decoded {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                error = Some(format!("{} packet seq {}: {e}", p.stream, p.seq));
                ControlFlow::Break(())
            }
        }
    });
    if let Some(e) = error.or_else(|| report.input_errors.first().cloned()) {
        return Err(bad(path, e));
    }
    if report.bad_messages > 0 {
        return Err(bad(path, format!("{} event messages did not deserialise", report.bad_messages)));
    }
    if decoder.is_none() {
        return Err(bad(path, format!("no event messages{}", topic.map_or(String::new(), |t| format!(" on {t}")))));
    }
    Ok(FileEvents { events: sink.events, sensor })
}

/// Every VoxelGrid on `topic` of an MCAP file, in file order.
pub fn read_voxel_grids(path: &Path, topic: &str) -> Result<Vec<crate::msgs::VoxelGrid>, RecordingError> {
    let file = super::McapFile::open(path)?;
    let mut grids = Vec::new();
    for m in file.messages()? {
        let m = m?;
        if m.topic() == topic {
            grids.push(crate::msgs::VoxelGrid::from_cdr(&m.data).map_err(|e| bad(path, format!("{topic}: {e}")))?);
        }
    }
    Ok(grids)
}
