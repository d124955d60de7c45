//! The publish stage: where the node's results go. The transports' sinks
//! ([`crate::recording::McapSink`], [`crate::ros2::Ros2Sink`], [`crate::shm::ShmSink`]) implement
//! [`Sink`], and [`crate::connect::sinks`] opens the configured ones.
//! Voxels are published as evox_msgs/msg/VoxelGrid on [`VOXELS_TOPIC`] (the grid fused over the
//! last revolutions on [`FUSED_TOPIC`]) and the occupied voxel centres as
//! sensor_msgs/msg/PointCloud2 on [`POINTS_TOPIC`].

use crate::payload::EventFrame;
use crate::transport::Transport;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use crate::payload::Reconstruction;
use crate::payload::Scan;

pub const VOXELS_TOPIC: &str = "/evox/voxels";
pub const POINTS_TOPIC: &str = "/evox/voxels/points";
pub const MARKERS_TOPIC: &str = "/evox/voxels/markers";
pub const FUSED_TOPIC: &str = "/evox/voxels/fused";
/// tf2's static transforms (global, never namespaced).
pub const TF_STATIC_TOPIC: &str = "/tf_static";

/// y up (the grid's, ShapeNet's object convention) to z up (REP-103): a quarter turn about x.
pub const Y_UP_TO_Z_UP: [f64; 4] = [std::f64::consts::FRAC_1_SQRT_2, 0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2];

/// The grid frame's pose in `output.parent_frame`, stamped `stamp_ns` (None when no parent is set).
pub fn grid_transform(out: &OutputConfig, stamp_ns: u64) -> Option<crate::msgs::TfMessage> {
    if out.parent_frame.is_empty() {
        return None;
    }
    let [x, y, z, w] = out.grid_rotation;
    let n = (x * x + y * y + z * z + w * w).sqrt();
    let q = crate::msgs::Quaternion { x: x / n, y: y / n, z: z / n, w: w / n };
    Some(crate::msgs::visualization::static_transform(&out.parent_frame, &out.frame_id, out.grid_translation, q, crate::msgs::ns_to_time(stamp_ns)))
}

/// The VoxelGrid message of a reconstruction.
/// Stamped in ROS time (`r.stamp_ns`); `scan_start` / `scan_end` stay in sensor time.
pub fn voxel_grid(r: &Reconstruction, frame_id: &str) -> crate::msgs::VoxelGrid {
    let mut g = crate::msgs::VoxelGrid::cube(frame_id, r.scan_seq, (r.start_ns, r.end_ns), crate::payload::GRID, r.threshold, r.occupancy.clone(), r.probability.clone(), &r.model);
    g.header.stamp = crate::msgs::ns_to_time(r.stamp_ns);
    (g.crop_x, g.crop_y, g.crop_width, g.crop_height) = (r.crop.x, r.crop.y, r.crop.width, r.crop.height);
    g
}

/// Why a sink could not take a result.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SinkError {
    #[error("{path}: {}", mcap_reason(source))]
    Mcap { path: std::path::PathBuf, source: ::mcap::McapError },
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
    /// A live transport's failure (ROS 2 or iceoryx2: `ros2::Ros2Error`, `shm::ShmError`), whole.
    #[error(transparent)]
    Live(Box<dyn std::error::Error + Send + Sync>),
    /// A message type evox has no .msg definition for, so it cannot be described in an MCAP schema.
    #[error("no .msg definition for {name}")]
    NoSchema { name: &'static str },
    #[error("{0:?} is not a live transport (ros2, shm)")]
    NotLive(Transport),
    /// A write after the file was finished or salvaged.
    #[error("{path}: already closed")]
    Closed { path: std::path::PathBuf },
    /// The MCAP output failed; what was written before is kept, ended where it was complete.
    #[error("{source}; the {scans} scan(s) written before it are kept, readable, in {kept}")]
    Salvaged { source: Box<SinkError>, scans: u64, kept: std::path::PathBuf },
}

pub type Result<T, E = SinkError> = std::result::Result<T, E>;

/// An MCAP error with the I/O error under it spelled out ("No space left on device").
fn mcap_reason(e: &::mcap::McapError) -> String {
    match e {
        ::mcap::McapError::Io(io) => format!("writing: {io}"),
        other => other.to_string(),
    }
}

/// Something that takes the node's results, in stream order.
pub trait Sink: Send {
    /// Every frame, if the sink wants them (`wants_frames`).
    fn frame(&mut self, _frame: &EventFrame) -> Result<()> {
        Ok(())
    }
    fn wants_frames(&self) -> bool {
        false
    }
    /// Every complete (or padded) scan.
    fn scan(&mut self, _scan: &Scan) -> Result<()> {
        Ok(())
    }
    /// Every scan's reconstruction.
    fn voxels(&mut self, _voxels: &Reconstruction) -> Result<()> {
        Ok(())
    }
    /// The grid fused over the last revolutions, after its newest scan's (`[fusion]`).
    fn fused(&mut self, _fused: &Reconstruction) -> Result<()> {
        Ok(())
    }
    /// End of stream: flush and close. Errors surface here, never in Drop.
    fn finish(&mut self) -> Result<()>;
    /// Results the sink dropped instead of delivering (a reliable ROS 2 reader that stayed behind
    /// `ros2.max_blocking_ms`); they make the run unclean.
    fn dropped(&self) -> u64 {
        0
    }
}

/// Something that takes event packets: what `evox replay` publishes into (ROS 2, iceoryx2).
pub trait PacketSink: Send {
    fn packet(&mut self, p: &crate::payload::SourcePacket) -> Result<()>;
}

/// Several sinks at once (`--sink mcap,ros2,shm`), each given every item in turn. A sink that fails
/// is set aside (its first error is kept) and the others go on; the error surfaces when they have
/// all finished, or at once when no sink is left.
pub struct Fanout {
    sinks: Vec<Box<dyn Sink>>,
    failed: Vec<Option<SinkError>>,
}

impl Fanout {
    pub fn new(sinks: Vec<Box<dyn Sink>>) -> Self {
        let failed = sinks.iter().map(|_| None).collect();
        Self { sinks, failed }
    }

    /// Hands one item to every sink still working.
    fn each(&mut self, mut f: impl FnMut(&mut dyn Sink) -> Result<()>) -> Result<()> {
        for (s, failed) in self.sinks.iter_mut().zip(&mut self.failed) {
            if failed.is_none()
                && let Err(e) = f(s.as_mut())
            {
                tracing::error!("{e}; the other sinks go on");
                *failed = Some(e);
            }
        }
        if self.failed.iter().all(Option::is_some) {
            return Err(self.failed.iter_mut().find_map(Option::take).expect("every sink failed"));
        }
        Ok(())
    }
}

impl Sink for Fanout {
    fn frame(&mut self, frame: &EventFrame) -> Result<()> {
        self.each(|s| if s.wants_frames() { s.frame(frame) } else { Ok(()) })
    }
    fn wants_frames(&self) -> bool {
        self.sinks.iter().any(|s| s.wants_frames())
    }
    fn scan(&mut self, scan: &Scan) -> Result<()> {
        self.each(|s| s.scan(scan))
    }
    fn voxels(&mut self, voxels: &Reconstruction) -> Result<()> {
        self.each(|s| s.voxels(voxels))
    }
    fn fused(&mut self, fused: &Reconstruction) -> Result<()> {
        self.each(|s| s.fused(fused))
    }
    fn dropped(&self) -> u64 {
        self.sinks.iter().map(|s| s.dropped()).sum()
    }
    fn finish(&mut self) -> Result<()> {
        // Every sink is finished, even after one fails; the first error is returned.
        let mut first = self.failed.iter_mut().find_map(Option::take).map_or(Ok(()), Err);
        for s in &mut self.sinks {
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
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

/// `[output]`: where results go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputConfig {
    /// Sinks: any of "mcap" (needs `path`), "ros2", "shm".
    pub sinks: Vec<Transport>,
    /// Output MCAP; empty = none.
    pub path: PathBuf,
    /// Also write every frame as sensor_msgs/msg/Image 32FC1 (32FC2 for sep) on /evox/frames.
    pub frames: bool,
    /// A new output file every this many scans (`NAME_0.mcap`, `NAME_1.mcap`, ...); 0 = one file.
    pub split_scans: u64,
    /// frame_id of published headers: the grid frame, the object convention of the training data
    /// (y up, unit cube centred on the origin).
    pub frame_id: String,
    /// The frame the grid frame hangs from on /tf_static (a world, map or camera frame; "" = no
    /// transform published).
    pub parent_frame: String,
    /// The grid frame's origin in `parent_frame`, in metres.
    pub grid_translation: [f64; 3],
    /// The grid frame's orientation in `parent_frame` (x, y, z, w). The default turns the grid's y
    /// up into the parent's z up (REP-103).
    pub grid_rotation: [f64; 4],
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            sinks: vec![Transport::Mcap],
            path: PathBuf::new(),
            frames: false,
            split_scans: 0,
            frame_id: "evox".into(),
            parent_frame: "world".into(),
            grid_translation: [0.0; 3],
            grid_rotation: Y_UP_TO_Z_UP,
        }
    }
}

/// The node's sinks, by the thread they run on.
///
/// `immediate` sinks never wait (iceoryx2: a full subscriber queue gives up its oldest sample), so
/// the pipeline hands them each grid on the reconstruction thread the moment it exists: handing
/// it to another thread first costs that thread's wake-up, which on a small VM was most of a
/// shared-memory hop (README, "Transport hop"). They get grids only, never frames or scans. `queued` sinks get every item
/// in order on the sink thread, so a slow disk or a reliable ROS 2 reader never holds up the model.
pub struct Sinks {
    pub queued: Box<dyn Sink>,
    pub immediate: Option<Box<dyn Sink>>,
}

impl Sinks {
    /// Every sink on the sink thread.
    pub fn queued(sink: Box<dyn Sink>) -> Self {
        Self { queued: sink, immediate: None }
    }
}

impl<S: Sink + 'static> From<S> for Sinks {
    fn from(sink: S) -> Self {
        Self::queued(Box::new(sink))
    }
}

/// Several sinks as one: a [`Fanout`] when there are several, [`NullSink`] when none.
pub fn joined(mut sinks: Vec<Box<dyn Sink>>) -> Box<dyn Sink> {
    match sinks.len() {
        0 => Box::new(NullSink),
        1 => sinks.pop().expect("one sink"),
        _ => Box::new(Fanout::new(sinks)),
    }
}

