//! The ROS 2 sink: evox_msgs/msg/VoxelGrid and sensor_msgs/msg/PointCloud2 on the configured
//! topics. A reader that lags makes a reliable publish wait at most `ros2.max_blocking_ms`; the
//! sample is then dropped and counted, so a slow subscriber never stalls the node.

use super::{Sink, SinkError, voxel_grid};
use crate::payload::Reconstruction;
use crate::msgs::{PointCloud2, RosMessage, VoxelGrid};
use crate::ros2::{OwnedEventPacket, Participant, Ros2Config, Ros2Error, create_error, topic, type_name};
use ros2_client::{Node, Publisher};

pub struct Ros2Sink {
    voxels: Publisher<VoxelGrid>,
    points: Publisher<PointCloud2>,
    voxels_topic: String,
    points_topic: String,
    frame_id: String,
    /// Samples dropped because a reliable reader stayed behind.
    pub dropped: u64,
    pub published: u64,
    _node: Node,
}

impl Ros2Sink {
    pub fn new(participant: &Participant, frame_id: &str) -> crate::ros2::Result<Self> {
        let cfg = participant.config();
        let mut node = participant.node("")?;
        let qos = cfg.qos();
        let vt = node.create_topic(&topic(&cfg.voxels_topic)?, type_name(VoxelGrid::NAME)?, &qos).map_err(create_error(&cfg.voxels_topic))?;
        let pt = node.create_topic(&topic(&cfg.points_topic)?, type_name(PointCloud2::NAME)?, &qos).map_err(create_error(&cfg.points_topic))?;
        let voxels = node.create_publisher(&vt, Some(qos.clone())).map_err(create_error(&cfg.voxels_topic))?;
        let points = node.create_publisher(&pt, Some(qos)).map_err(create_error(&cfg.points_topic))?;
        Ok(Self { voxels, points, voxels_topic: cfg.voxels_topic.clone(), points_topic: cfg.points_topic.clone(), frame_id: frame_id.into(), dropped: 0, published: 0, _node: node })
    }
}

fn publish<M: serde::Serialize>(p: &Publisher<M>, topic: &str, m: M, dropped: &mut u64) -> Result<(), SinkError> {
    match p.publish(m) {
        Ok(()) => Ok(()),
        Err(ros2_client::WriteError::WouldBlock { .. }) => {
            *dropped += 1;
            Ok(())
        }
        Err(e) => Err(Ros2Error::Publish { topic: topic.into(), reason: e.to_string() }.into()),
    }
}

impl Sink for Ros2Sink {
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        let grid = voxel_grid(r, &self.frame_id);
        let points = grid.points();
        publish(&self.voxels, &self.voxels_topic, grid, &mut self.dropped)?;
        publish(&self.points, &self.points_topic, points, &mut self.dropped)?;
        self.published += 1;
        Ok(())
    }
    fn dropped(&self) -> u64 {
        self.dropped
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        if self.dropped > 0 {
            tracing::warn!("ROS 2: {} samples dropped (a reliable reader stayed behind)", self.dropped);
        }
        Ok(())
    }
}

/// Publishes event packets as event_camera_msgs/msg/EventPacket (`evox replay --to ros2`).
pub struct Ros2PacketSink {
    publisher: Publisher<OwnedEventPacket>,
    topic: String,
    frame_id: String,
    pub dropped: u64,
    _node: Node,
}

impl Ros2PacketSink {
    pub fn new(cfg: &Ros2Config, frame_id: &str) -> crate::ros2::Result<Self> {
        let mut node = cfg.node("_replay")?;
        let qos = cfg.events_writer_qos();
        let t = node.create_topic(&topic(&cfg.events_topic)?, type_name(crate::msgs::EventPacket::NAME)?, &qos).map_err(create_error(&cfg.events_topic))?;
        let publisher = node.create_publisher(&t, Some(qos)).map_err(create_error(&cfg.events_topic))?;
        Ok(Self { publisher, topic: cfg.events_topic.clone(), frame_id: frame_id.into(), dropped: 0, _node: node })
    }
}

impl super::PacketSink for Ros2PacketSink {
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
        publish(&self.publisher, &self.topic, OwnedEventPacket(msg), &mut self.dropped)
    }
}
