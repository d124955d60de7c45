//! The ROS 2 sink: evox_msgs/msg/VoxelGrid, sensor_msgs/msg/PointCloud2 and
//! visualization_msgs/msg/MarkerArray on the configured topics, and the grid frame on /tf_static. A reader that lags makes a reliable publish wait at most `ros2.max_blocking_ms`; the
//! sample is then dropped and counted, so a slow subscriber never stalls the node.

use crate::publish::{OutputConfig, Sink, SinkError, TF_STATIC_TOPIC, voxel_grid};
use crate::payload::Reconstruction;
use crate::msgs::{MarkerArray, PointCloud2, RosMessage, TfMessage, VoxelGrid};
use crate::ros2::{OwnedEventPacket, Participant, Ros2Config, Ros2Error, publisher};
use ros2_client::{Node, Publisher};
use std::sync::Arc;

/// A message that stays readable after its publish consumed it: the grid goes out first, and
/// its points and markers are made from it afterwards, without a copy.
struct Shared<M>(Arc<M>);

impl<M: serde::Serialize> serde::Serialize for Shared<M> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

pub struct Ros2Sink {
    /// Each publisher with its resolved topic name.
    voxels: (Publisher<Shared<VoxelGrid>>, String),
    points: (Publisher<PointCloud2>, String),
    markers: (Publisher<MarkerArray>, String),
    fused: Option<(Publisher<VoxelGrid>, String)>,
    /// Kept for the node's life: transient local, so late listeners still get the transform.
    _tf_static: Option<Publisher<TfMessage>>,
    frame_id: String,
    linger: std::time::Duration,
    /// Samples dropped because a reliable reader stayed behind.
    pub dropped: u64,
    pub published: u64,
    _node: Node,
}

impl Ros2Sink {
    /// Publishers of the grid, its points and markers (and with `fused`, the fused grid) on the
    /// configured topics (in the node's namespace), and the grid frame's pose on /tf_static once,
    /// now.
    pub fn new(participant: &Participant, out: &OutputConfig, fused: bool) -> Result<Self, SinkError> {
        let cfg = participant.config();
        let mut node = participant.node("")?;
        let qos = cfg.qos();
        let voxels = publisher(cfg, &mut node, &cfg.voxels_topic, VoxelGrid::NAME, &qos)?;
        let points = publisher(cfg, &mut node, &cfg.points_topic, PointCloud2::NAME, &qos)?;
        let markers = publisher(cfg, &mut node, &cfg.markers_topic, MarkerArray::NAME, &qos)?;
        let fused = if fused { Some(publisher(cfg, &mut node, &cfg.fused_topic, VoxelGrid::NAME, &qos)?) } else { None };
        let tf_static = match crate::publish::grid_transform(out, crate::ros2::now_ns()) {
            Some(tf) => {
                let (p, _) = publisher(cfg, &mut node, TF_STATIC_TOPIC, TfMessage::NAME, &cfg.tf_static_qos())?;
                p.publish(tf).map_err(|e| Ros2Error::Publish { topic: TF_STATIC_TOPIC.into(), reason: e.to_string() })?;
                Some(p)
            }
            None => None,
        };
        let linger = std::time::Duration::from_millis(cfg.linger_ms);
        Ok(Self { voxels, points, markers, fused, _tf_static: tf_static, frame_id: out.frame_id.clone(), linger, dropped: 0, published: 0, _node: node })
    }
}

fn publish<M: serde::Serialize>((p, topic): &(Publisher<M>, String), m: M, dropped: &mut u64) -> Result<(), SinkError> {
    match p.publish(m) {
        Ok(()) => Ok(()),
        Err(ros2_client::WriteError::WouldBlock { .. }) => {
            *dropped += 1;
            Ok(())
        }
        Err(e) => Err(Ros2Error::Publish { topic: topic.clone(), reason: e.to_string() }.into()),
    }
}

impl Sink for Ros2Sink {
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        // The grid's subscribers do not wait for the points and markers (about 150 µs for a
        // few thousand occupied voxels): docs/transport-hop.md.
        let grid = Arc::new(voxel_grid(r, &self.frame_id));
        publish(&self.voxels, Shared(Arc::clone(&grid)), &mut self.dropped)?;
        publish(&self.points, grid.points(), &mut self.dropped)?;
        publish(&self.markers, grid.markers(), &mut self.dropped)?;
        self.published += 1;
        Ok(())
    }
    fn fused(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        if let Some(p) = &self.fused {
            publish(p, voxel_grid(r, &self.frame_id), &mut self.dropped)?;
        }
        Ok(())
    }
    fn dropped(&self) -> u64 {
        self.dropped
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        // publish() only queues a sample for RustDDS' event loop, and ros2-client exposes no wait for
        // acknowledgements (nor matched readers without a spinning node): a process that ended at
        // once would lose its last grids.
        if self.published > 0 {
            std::thread::sleep(self.linger);
        }
        if self.dropped > 0 {
            tracing::warn!("ROS 2: {} samples dropped (a reliable reader stayed behind)", self.dropped);
        }
        Ok(())
    }
}

impl Drop for Ros2Sink {
    fn drop(&mut self) {
        super::mark_closing();
    }
}

/// Publishes event packets as event_camera_msgs/msg/EventPacket (`evox replay --to ros2`).
pub struct Ros2PacketSink {
    /// With its resolved topic name.
    publisher: (Publisher<OwnedEventPacket>, String),
    frame_id: String,
    pub dropped: u64,
    _node: Node,
}

impl Ros2PacketSink {
    pub fn new(cfg: &Ros2Config, frame_id: &str) -> crate::ros2::Result<Self> {
        let mut node = cfg.node("_replay")?;
        let qos = cfg.events_writer_qos();
        let publisher = publisher(cfg, &mut node, &cfg.events_topic, crate::msgs::EventPacket::NAME, &qos)?;
        Ok(Self { publisher, frame_id: frame_id.into(), dropped: 0, _node: node })
    }
}

impl crate::publish::PacketSink for Ros2PacketSink {
    fn packet(&mut self, p: &crate::payload::SourcePacket) -> Result<(), SinkError> {
        let msg = crate::msgs::EventPacket {
            // The recorded stamp, as `ros2 bag play` republishes it (the time base where there is none).
            header: crate::msgs::Header { stamp: crate::msgs::ns_to_time(if p.stamp_ns > 0 { p.stamp_ns } else { p.time_base_ns }), frame_id: self.frame_id.clone() },
            height: p.height,
            width: p.width,
            seq: p.seq,
            time_base: p.time_base_ns,
            encoding: p.encoding.clone(),
            is_bigendian: p.big_endian,
            events: std::borrow::Cow::Owned(p.payload.clone()),
        };
        publish(&self.publisher, OwnedEventPacket(msg), &mut self.dropped)
    }
}

impl Drop for Ros2PacketSink {
    fn drop(&mut self) {
        super::mark_closing();
    }
}
