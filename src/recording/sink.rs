//! MCAP output: a typed writer for ROS 2 messages (schemas from `msgs/`, CDR payloads) and the
//! node's MCAP sink.

use crate::publish::{OutputConfig, Sink, SinkError};
use crate::payload::EventFrame;
use crate::payload::Reconstruction;
use crate::msgs::{Header, Image, MarkerArray, PointCloud2, RosMessage, TfMessage, VoxelGrid, ns_to_time, schema, to_cdr};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

/// The MCAP writer over the file being written.
type McapFile = mcap::Writer<BufWriter<std::fs::File>>;

/// Where a file is written until it is whole: `NAME.partial` beside `NAME`, renamed once finished,
/// so a reader (or a resumed run) never takes half a file for a finished one.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

/// Writes ROS 2 messages into an MCAP file (profile `ros2`, zstd chunks), the way rosbag2 does.
///
/// A regular file is written under `NAME.partial` beside it and renamed to its name when finished,
/// so a reader never sees half a file under the name asked for. [`McapWriter::checkpoint`] closes
/// the current chunk; after a write error [`McapWriter::salvage`] cuts the file back to the last
/// checkpoint and ends it there, so what was written before the error stays readable.
/// Devices and pipes (`/dev/full`, `/dev/stdout`) are written in place.
pub struct McapWriter {
    path: PathBuf,
    /// Where the bytes go until `finish` renames it to `path` (== `path` when written in place).
    partial: PathBuf,
    /// None once finished or salvaged.
    inner: Option<McapFile>,
    /// A second handle on the file, for its length, sync and truncation.
    file: std::fs::File,
    /// File length at the last checkpoint: every byte before it is a complete record.
    durable: u64,
    seq: BTreeMap<u16, u32>,
    /// Ended with its summary and under its name: nothing left to salvage.
    finished: bool,
}

impl McapWriter {
    pub fn create(path: &Path) -> Result<Self, SinkError> {
        let in_place = std::fs::metadata(path).is_ok_and(|m| !m.is_file());
        let partial = if in_place { path.to_path_buf() } else { partial_path(path) };
        let io = |source| SinkError::Io { path: partial.clone(), source };
        let file = if in_place { std::fs::OpenOptions::new().write(true).open(&partial) } else { std::fs::File::create(&partial) }.map_err(io)?;
        let handle = file.try_clone().map_err(io)?;
        let inner = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("evox ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|source| SinkError::Mcap { path: path.into(), source })?;
        let mut w = Self { path: path.into(), partial, inner: Some(inner), file: handle, durable: 0, seq: BTreeMap::new(), finished: false };
        w.checkpoint()?; // the magic and header: a salvaged file starts with them
        Ok(w)
    }

    /// The open writer, and how its errors name the file.
    fn open(&mut self) -> Result<(&mut McapFile, impl Fn(mcap::McapError) -> SinkError + '_), SinkError> {
        let path = &self.path;
        let w = self.inner.as_mut().ok_or_else(|| SinkError::Closed { path: path.clone() })?;
        Ok((w, move |source| SinkError::Mcap { path: path.clone(), source }))
    }

    /// The I/O errors of the file being written.
    fn io_err(&self) -> impl Fn(std::io::Error) -> SinkError + '_ {
        |source| SinkError::Io { path: self.partial.clone(), source }
    }

    /// Written in place (a device or pipe), not under `.partial`.
    fn in_place(&self) -> bool {
        self.partial == self.path
    }

    /// Registers `topic` carrying messages of type `T`; returns its channel id.
    pub fn channel<T: RosMessage>(&mut self, topic: &str) -> Result<u16, SinkError> {
        let text = schema::ros2msg(T::NAME).ok_or(SinkError::NoSchema { name: T::NAME })?;
        let (w, err) = self.open()?;
        let sid = w.add_schema(T::NAME, "ros2msg", text.as_bytes()).map_err(&err)?;
        w.add_channel(sid, topic, "cdr", &BTreeMap::new()).map_err(err)
    }

    /// Writes one message on a registered channel at `log_time_ns`.
    pub fn write<T: Serialize>(&mut self, channel: u16, log_time_ns: u64, msg: &T) -> Result<(), SinkError> {
        let seq = self.seq.entry(channel).or_default();
        *seq += 1;
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: *seq, log_time: log_time_ns, publish_time: log_time_ns };
        let data = to_cdr(msg);
        let (w, err) = self.open()?;
        w.write_to_known_channel(&header, &data).map_err(err)
    }

    /// Adds a metadata record (name + string map).
    pub fn metadata(&mut self, name: &str, fields: BTreeMap<String, String>) -> Result<(), SinkError> {
        let (w, err) = self.open()?;
        w.write_metadata(&mcap::records::Metadata { name: name.into(), metadata: fields }).map_err(err)
    }

    /// Ends the current chunk and hands it to the file: what was written so far survives a later
    /// failure (see [`McapWriter::salvage`]).
    pub fn checkpoint(&mut self) -> Result<(), SinkError> {
        let (w, err) = self.open()?;
        w.flush().map_err(err)?;
        self.durable = self.file.metadata().map_err(self.io_err())?.len();
        Ok(())
    }

    /// Writes the summary, syncs and gives the file its name.
    pub fn finish(&mut self) -> Result<(), SinkError> {
        let Some(mut w) = self.inner.take() else { return Ok(()) };
        w.finish().map_err(|source| SinkError::Mcap { path: self.path.clone(), source })?;
        w.into_inner().flush().map_err(self.io_err())?;
        self.publish_file()?;
        self.finished = true;
        Ok(())
    }

    /// After a write error: drops what is buffered, cuts the file back to the last checkpoint and
    /// ends it there with a footer (no summary; readers scan it from the start), then gives it its
    /// name. Returns the path of what was kept.
    pub fn salvage(&mut self) -> Result<PathBuf, SinkError> {
        if let Some(w) = self.inner.take() {
            // into_inner writes nothing; into_parts drops the buffer unwritten.
            drop(w.into_inner().into_parts());
        }
        if !self.in_place() {
            self.file.set_len(self.durable).map_err(self.io_err())?;
        }
        (&self.file).seek(std::io::SeekFrom::Start(self.durable)).map_err(self.io_err())?;
        (&self.file).write_all(&footer_without_summary()).map_err(self.io_err())?;
        self.publish_file()?;
        Ok(self.path.clone())
    }

    /// Syncs `.partial` and renames it to the name asked for.
    fn publish_file(&mut self) -> Result<(), SinkError> {
        if self.in_place() {
            return Ok(());
        }
        self.file.sync_all().map_err(self.io_err())?;
        std::fs::rename(&self.partial, &self.path).map_err(|source| SinkError::Io { path: self.path.clone(), source })
    }
}

/// DataEnd, Footer (no summary section) and the closing magic: a valid end for an MCAP whose data
/// section stops at a record boundary (MCAP spec: a zero CRC or offset means "not present").
pub(crate) fn footer_without_summary() -> Vec<u8> {
    let mut out = vec![0x0f];
    out.extend_from_slice(&4u64.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes()); // data_section_crc
    out.push(0x02);
    out.extend_from_slice(&20u64.to_le_bytes());
    out.extend_from_slice(&0u64.to_le_bytes()); // summary_start
    out.extend_from_slice(&0u64.to_le_bytes()); // summary_offset_start
    out.extend_from_slice(&0u32.to_le_bytes()); // summary_crc
    out.extend_from_slice(b"\x89MCAP0\r\n");
    out
}

/// A frame as sensor_msgs/msg/Image: 32FC1 (32FC2, channels interleaved, for two-channel frames).
pub fn frame_to_image(f: &EventFrame, frame_id: &str) -> Image {
    let (w, h, c) = (f.width, f.height, f.channels);
    let mut data = Vec::with_capacity(w * h * c * 4);
    let plane = w * h;
    for i in 0..plane {
        for k in 0..c {
            data.extend_from_slice(&f.data[k * plane + i].to_le_bytes());
        }
    }
    Image {
        // ROS time of the frame's start.
        header: Header { stamp: ns_to_time(f.stamp_ns.wrapping_sub(f.end_ns - f.start_ns)), frame_id: frame_id.into() },
        height: h as u32,
        width: w as u32,
        encoding: if c == 1 { "32FC1".into() } else { format!("32FC{c}") },
        is_bigendian: 0,
        step: (w * c * 4) as u32,
        data,
    }
}

/// Topic of the frames the node can write.
pub const FRAMES_TOPIC: &str = "/evox/frames";

/// The channels of one output file.
struct Channels {
    frames: Option<u16>,
    voxels: u16,
    points: u16,
    markers: u16,
    tf_static: Option<u16>,
    /// Registered with the first fused grid (a file of a run without fusion has no such topic).
    fused: Option<u16>,
}

impl Channels {
    fn register(w: &mut McapWriter, out: &OutputConfig) -> Result<Self, SinkError> {
        Ok(Self {
            frames: if out.frames { Some(w.channel::<Image>(FRAMES_TOPIC)?) } else { None },
            voxels: w.channel::<VoxelGrid>(crate::publish::VOXELS_TOPIC)?,
            points: w.channel::<PointCloud2>(crate::publish::POINTS_TOPIC)?,
            markers: w.channel::<MarkerArray>(crate::publish::MARKERS_TOPIC)?,
            tf_static: if out.parent_frame.is_empty() { None } else { Some(w.channel::<TfMessage>(crate::publish::TF_STATIC_TOPIC)?) },
            fused: None,
        })
    }
}

/// The node's MCAP output: one file, or with `output.split_scans` a new file every that many
/// scans (`NAME_0.mcap`, `NAME_1.mcap`, ... as `ros2 bag record` splits), each of which stands
/// alone (its own schemas, /tf_static and summary). A file's summary indexes every chunk in it,
/// so splitting is also what bounds the writer's memory over a long run.
pub struct McapSink {
    writer: McapWriter,
    ch: Channels,
    /// /tf_static is still to be written into the current file (before its first grid).
    tf_pending: bool,
    out: OutputConfig,
    /// The path asked for; with splitting, its parts are named after it.
    path: PathBuf,
    /// Scans whose messages are all in the current file (up to its last checkpoint).
    scans: u64,
    /// Scans in the files already finished.
    earlier_scans: u64,
    /// Index of the current file when splitting.
    part: Option<u32>,
}

impl McapSink {
    /// The node's MCAP at `path`: frames if `out.frames`, the grid, its points and markers, and
    /// the grid frame on /tf_static where `out.parent_frame` is set.
    pub fn create(path: &Path, out: &OutputConfig) -> Result<Self, SinkError> {
        let part = (out.split_scans > 0).then_some(0);
        let mut writer = McapWriter::create(&part_path(path, part))?;
        let ch = Channels::register(&mut writer, out)?;
        Ok(Self { writer, ch, tf_pending: true, out: out.clone(), path: path.into(), scans: 0, earlier_scans: 0, part })
    }

    /// Once the current part holds its `split_scans`, finishes it and opens the next, before the
    /// first message of the next scan (its frames, or its grid) is written.
    fn next_part_if_due(&mut self) -> Result<(), SinkError> {
        if self.part.is_none() || self.scans < self.out.split_scans {
            return Ok(());
        }
        self.writer.finish()?;
        tracing::info!("{}: {} scan(s)", self.writer.path.display(), self.scans);
        self.earlier_scans += std::mem::take(&mut self.scans);
        let part = self.part.map(|p| p + 1);
        let mut writer = McapWriter::create(&part_path(&self.path, part))?;
        self.ch = Channels::register(&mut writer, &self.out)?;
        (self.writer, self.part, self.tf_pending) = (writer, part, true);
        Ok(())
    }

    fn write_voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        self.next_part_if_due()?;
        if let Some(ch) = self.ch.tf_static.filter(|_| self.tf_pending)
            && let Some(tf) = crate::publish::grid_transform(&self.out, r.stamp_ns)
        {
            self.writer.write(ch, r.stamp_ns, &tf)?;
            self.tf_pending = false;
        }
        let grid = crate::publish::voxel_grid(r, &self.out.frame_id);
        self.writer.write(self.ch.voxels, r.stamp_ns, &grid)?;
        self.writer.write(self.ch.points, r.stamp_ns, &grid.points())?;
        self.writer.write(self.ch.markers, r.stamp_ns, &grid.markers())?;
        // One chunk per scan: a later failure keeps every scan before it.
        self.writer.checkpoint()?;
        self.scans += 1;
        Ok(())
    }

    /// The fused grid, in the part of the scan it follows.
    fn write_fused(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        let ch = match self.ch.fused {
            Some(ch) => ch,
            None => *self.ch.fused.insert(self.writer.channel::<VoxelGrid>(crate::publish::FUSED_TOPIC)?),
        };
        self.writer.write(ch, r.stamp_ns, &crate::publish::voxel_grid(r, &self.out.frame_id))?;
        self.writer.checkpoint()
    }

    /// Ends the file at its last complete scan after `e`, and says so in the error.
    fn salvaged(&mut self, e: SinkError) -> SinkError {
        let earlier = if self.earlier_scans > 0 { format!(" ({} more in the earlier parts)", self.earlier_scans) } else { String::new() };
        if self.writer.finished {
            // The next part could not be opened; every scan so far is in finished files.
            tracing::error!("{e}; the {} scan(s) before it are in the finished parts", self.earlier_scans);
            return e;
        }
        match self.writer.salvage() {
            Ok(kept) => {
                tracing::error!("{e}: kept {} complete scan(s) in {}{earlier}", self.scans, kept.display());
                SinkError::Salvaged { source: Box::new(e), scans: self.scans, kept }
            }
            Err(again) => {
                tracing::error!("{e}; ending the file after it failed too: {again}");
                e
            }
        }
    }
}

/// `NAME.mcap` itself, or part `i` of it: `NAME_i.mcap`.
fn part_path(path: &Path, part: Option<u32>) -> PathBuf {
    let Some(i) = part else { return path.to_path_buf() };
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    match path.extension() {
        Some(ext) => path.with_file_name(format!("{stem}_{i}.{}", ext.to_string_lossy())),
        None => path.with_file_name(format!("{stem}_{i}")),
    }
}

impl Sink for McapSink {
    fn wants_frames(&self) -> bool {
        self.ch.frames.is_some()
    }
    fn frame(&mut self, f: &EventFrame) -> Result<(), SinkError> {
        let Some(ch) = self.ch.frames else { return Ok(()) };
        let image = frame_to_image(f, &self.out.frame_id);
        self.next_part_if_due().and_then(|()| self.writer.write(ch, f.stamp_ns, &image)).map_err(|e| self.salvaged(e))
    }
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        self.write_voxels(r).map_err(|e| self.salvaged(e))
    }
    fn fused(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        self.write_fused(r).map_err(|e| self.salvaged(e))
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        if self.writer.inner.is_none() {
            return Ok(()); // salvaged after an error, which was returned then
        }
        match self.writer.finish() {
            Ok(()) => {
                tracing::info!("{}: {} scan(s)", self.writer.path.display(), self.scans);
                Ok(())
            }
            Err(e) => Err(self.salvaged(e)),
        }
    }
}

/// Records an event stream as EVT3 EventPackets of `period_ns` of sensor time each (1 ms, like
/// metavision_driver), on one topic of a [`McapWriter`].
pub struct EventPacketRecorder {
    channel: u16,
    width: u32,
    height: u32,
    period_ns: u64,
    frame_id: String,
    encoder: crate::codec::Evt3Encoder,
    pending: Vec<crate::codec::Event>,
    packet_start: Option<u64>,
    seq: u64,
}

impl EventPacketRecorder {
    pub fn new(writer: &mut McapWriter, topic: &str, width: u32, height: u32, period_ns: u64, frame_id: &str) -> Result<Self, SinkError> {
        let channel = writer.channel::<crate::msgs::EventPacket>(topic)?;
        Ok(Self { channel, width, height, period_ns, frame_id: frame_id.into(), encoder: Default::default(), pending: Vec::new(), packet_start: None, seq: 0 })
    }

    /// Adds events (time-sorted, continuing the previous ones).
    pub fn push(&mut self, w: &mut McapWriter, events: &[crate::codec::Event]) -> Result<(), SinkError> {
        for e in events {
            let start = *self.packet_start.get_or_insert(e.t - e.t % self.period_ns);
            if e.t >= start + self.period_ns {
                self.flush(w)?;
                self.packet_start = Some(e.t - e.t % self.period_ns);
            }
            self.pending.push(*e);
        }
        Ok(())
    }

    /// Writes the pending events as one packet.
    pub fn flush(&mut self, w: &mut McapWriter) -> Result<(), SinkError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let mut bytes = Vec::new();
        self.encoder.encode(&self.pending, &mut bytes);
        let t = self.packet_start.unwrap_or(0);
        self.seq += 1;
        let msg = crate::msgs::EventPacket::evt3(t, &self.frame_id, self.width, self.height, self.seq, std::borrow::Cow::Owned(bytes));
        self.pending.clear();
        w.write(self.channel, t, &msg)
    }
}
