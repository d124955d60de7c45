//! Sinks: where the node's results go (MCAP now; ROS 2 and iceoryx2 implement the same trait).
//! Voxels are published as evox_msgs/msg/VoxelGrid on [`VOXELS_TOPIC`] and the occupied voxel
//! centres as sensor_msgs/msg/PointCloud2 on [`POINTS_TOPIC`].

pub mod listen;
pub mod mcap;
pub mod ros2;
pub mod shm;

pub use self::mcap::{McapSink, McapWriter};
pub use self::ros2::{Ros2PacketSink, Ros2Sink};
pub use self::shm::{ShmPacketSink, ShmSink};

use crate::frame::EventFrame;
use crate::model::reconstruct::Reconstruction;
use crate::scan::Scan;

pub const VOXELS_TOPIC: &str = "/evox/voxels";
pub const POINTS_TOPIC: &str = "/evox/voxels/points";

/// The VoxelGrid message of a reconstruction.
pub fn voxel_grid(r: &Reconstruction, frame_id: &str) -> crate::msgs::VoxelGrid {
    crate::msgs::VoxelGrid::cube(frame_id, r.scan_seq, (r.start_ns, r.end_ns), crate::model::GRID, r.threshold, r.occupancy.clone(), r.probability.clone(), &r.model)
}

/// Why a sink could not take a result.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SinkError {
    #[error("{path}: {source}")]
    Mcap { path: std::path::PathBuf, source: ::mcap::McapError },
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error("{0}")]
    Other(String),
}

/// Something that takes the node's results, in stream order.
pub trait Sink: Send {
    /// Every frame, if the sink wants them (`wants_frames`).
    fn frame(&mut self, _frame: &EventFrame) -> Result<(), SinkError> {
        Ok(())
    }
    fn wants_frames(&self) -> bool {
        false
    }
    /// Every complete (or padded) scan.
    fn scan(&mut self, _scan: &Scan) -> Result<(), SinkError> {
        Ok(())
    }
    /// Every scan's reconstruction.
    fn voxels(&mut self, _voxels: &Reconstruction) -> Result<(), SinkError> {
        Ok(())
    }
    /// End of stream: flush and close. Errors surface here, never in Drop.
    fn finish(&mut self) -> Result<(), SinkError>;
}

/// Something that takes event packets: what `evox replay` publishes into (ROS 2, iceoryx2).
pub trait PacketSink: Send {
    fn packet(&mut self, p: &crate::source::SourcePacket) -> Result<(), SinkError>;
}

/// Several sinks at once (`--sink mcap,ros2,shm`), each given every item in turn.
pub struct Fanout(pub Vec<Box<dyn Sink>>);

impl Sink for Fanout {
    fn frame(&mut self, frame: &EventFrame) -> Result<(), SinkError> {
        self.0.iter_mut().filter(|s| s.wants_frames()).try_for_each(|s| s.frame(frame))
    }
    fn wants_frames(&self) -> bool {
        self.0.iter().any(|s| s.wants_frames())
    }
    fn scan(&mut self, scan: &Scan) -> Result<(), SinkError> {
        self.0.iter_mut().try_for_each(|s| s.scan(scan))
    }
    fn voxels(&mut self, voxels: &Reconstruction) -> Result<(), SinkError> {
        self.0.iter_mut().try_for_each(|s| s.voxels(voxels))
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        // Every sink is finished, even after one fails; the first error is returned.
        let mut first = Ok(());
        for s in &mut self.0 {
            if let Err(e) = s.finish()
                && first.is_ok()
            {
                first = Err(e);
            }
        }
        first
    }
}

/// A sink that only counts; what `evox run` uses when no output is configured.
#[derive(Debug, Default)]
pub struct NullSink;

impl Sink for NullSink {
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}
