//! Sinks: where the node's results go (MCAP now; ROS 2 and iceoryx2 implement the same trait).
//! Voxels are published as evox_msgs/msg/VoxelGrid on [`VOXELS_TOPIC`] and the occupied voxel
//! centres as sensor_msgs/msg/PointCloud2 on [`POINTS_TOPIC`].

pub mod mcap;

pub use self::mcap::{McapSink, McapWriter};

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

/// A sink that only counts; what `evox run` uses when no output is configured.
#[derive(Debug, Default)]
pub struct NullSink;

impl Sink for NullSink {
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}
