//! MCAP output: a typed writer for ROS 2 messages (schemas from `msgs/`, CDR payloads) and the
//! node's MCAP sink.

use super::{Sink, SinkError};
use crate::payload::EventFrame;
use crate::payload::Reconstruction;
use crate::msgs::{Header, Image, MarkerArray, PointCloud2, RosMessage, TfMessage, VoxelGrid, ns_to_time, schema, to_cdr};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Writes ROS 2 messages into an MCAP file (profile `ros2`, zstd chunks), the way rosbag2 does.
pub struct McapWriter {
    path: PathBuf,
    inner: mcap::Writer<BufWriter<std::fs::File>>,
    seq: BTreeMap<u16, u32>,
}

impl McapWriter {
    pub fn create(path: &Path) -> Result<Self, SinkError> {
        let file = std::fs::File::create(path).map_err(|source| SinkError::Io { path: path.into(), source })?;
        let inner = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("evox ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|source| SinkError::Mcap { path: path.into(), source })?;
        Ok(Self { path: path.into(), inner, seq: BTreeMap::new() })
    }

    fn err(&self) -> impl Fn(mcap::McapError) -> SinkError + '_ {
        |source| SinkError::Mcap { path: self.path.clone(), source }
    }

    /// Registers `topic` carrying messages of type `T`; returns its channel id.
    pub fn channel<T: RosMessage>(&mut self, topic: &str) -> Result<u16, SinkError> {
        let text = schema::ros2msg(T::NAME).ok_or(SinkError::NoSchema { name: T::NAME })?;
        let sid = self.inner.add_schema(T::NAME, "ros2msg", text.as_bytes()).map_err(self.err())?;
        self.inner.add_channel(sid, topic, "cdr", &BTreeMap::new()).map_err(self.err())
    }

    /// Writes one message on a registered channel at `log_time_ns`.
    pub fn write<T: Serialize>(&mut self, channel: u16, log_time_ns: u64, msg: &T) -> Result<(), SinkError> {
        let seq = self.seq.entry(channel).or_default();
        *seq += 1;
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: *seq, log_time: log_time_ns, publish_time: log_time_ns };
        let data = to_cdr(msg);
        self.inner.write_to_known_channel(&header, &data).map_err(|source| SinkError::Mcap { path: self.path.clone(), source })
    }

    /// Adds a metadata record (name + string map).
    pub fn metadata(&mut self, name: &str, fields: BTreeMap<String, String>) -> Result<(), SinkError> {
        self.inner.write_metadata(&mcap::records::Metadata { name: name.into(), metadata: fields }).map_err(self.err())
    }

    /// Writes the summary and closes the file.
    pub fn finish(&mut self) -> Result<(), SinkError> {
        self.inner.finish().map(|_| ()).map_err(|source| SinkError::Mcap { path: self.path.clone(), source })
    }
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

/// The node's MCAP output.
pub struct McapSink {
    writer: McapWriter,
    frames: Option<u16>,
    voxels: u16,
    points: u16,
    markers: u16,
    /// /tf_static, until its one message is written (before the first grid, at its stamp).
    tf_static: Option<u16>,
    out: super::OutputConfig,
}

impl McapSink {
    /// The node's MCAP at `path`: frames if `out.frames`, the grid, its points and markers, and
    /// the grid frame on /tf_static where `out.parent_frame` is set.
    pub fn create(path: &Path, out: &super::OutputConfig) -> Result<Self, SinkError> {
        let mut writer = McapWriter::create(path)?;
        let frames = if out.frames { Some(writer.channel::<Image>(FRAMES_TOPIC)?) } else { None };
        let voxels = writer.channel::<VoxelGrid>(super::VOXELS_TOPIC)?;
        let points = writer.channel::<PointCloud2>(super::POINTS_TOPIC)?;
        let markers = writer.channel::<MarkerArray>(super::MARKERS_TOPIC)?;
        let tf_static = if out.parent_frame.is_empty() { None } else { Some(writer.channel::<TfMessage>(super::TF_STATIC_TOPIC)?) };
        Ok(Self { writer, frames, voxels, points, markers, tf_static, out: out.clone() })
    }
}

impl Sink for McapSink {
    fn wants_frames(&self) -> bool {
        self.frames.is_some()
    }
    fn frame(&mut self, f: &EventFrame) -> Result<(), SinkError> {
        match self.frames {
            Some(ch) => self.writer.write(ch, f.stamp_ns, &frame_to_image(f, &self.out.frame_id)),
            None => Ok(()),
        }
    }
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        if let Some(ch) = self.tf_static.take()
            && let Some(tf) = super::grid_transform(&self.out, r.stamp_ns)
        {
            self.writer.write(ch, r.stamp_ns, &tf)?;
        }
        let grid = super::voxel_grid(r, &self.out.frame_id);
        self.writer.write(self.voxels, r.stamp_ns, &grid)?;
        self.writer.write(self.points, r.stamp_ns, &grid.points())?;
        self.writer.write(self.markers, r.stamp_ns, &grid.markers())
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        self.writer.finish()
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
