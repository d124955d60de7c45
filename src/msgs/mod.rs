//! ROS 2 messages evox reads and writes, as serde structs, with CDR (de)serialisation and the
//! MCAP schemas generated from `msgs/`.

pub mod schema;
pub mod visualization;

pub use visualization::{ColorRgba, Marker, MarkerArray, Quaternion, TfMessage, TransformStamped, Vector3};

use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// builtin_interfaces/msg/Time
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// Nanoseconds since the epoch of `t` (negative times clamp to 0).
pub fn time_to_ns(t: &Time) -> u64 {
    (i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)).max(0) as u64
}

/// A `Time` for `ns` nanoseconds.
pub fn ns_to_time(ns: u64) -> Time {
    Time { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
}

/// std_msgs/msg/Header
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// event_camera_msgs/msg/EventPacket. `events` borrows from the input when decoded.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EventPacket<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub seq: u64,
    pub time_base: u64,
    pub encoding: String,
    pub is_bigendian: bool,
    #[serde(borrow, with = "serde_bytes")]
    pub events: Cow<'a, [u8]>,
}

impl<'a> EventPacket<'a> {
    /// An EVT3 packet whose first event is at sensor time `t_ns` (stamp and time base).
    pub fn evt3(t_ns: u64, frame_id: &str, width: u32, height: u32, seq: u64, events: Cow<'a, [u8]>) -> Self {
        Self::encoded("evt3", t_ns, frame_id, width, height, seq, events)
    }

    /// A packet of `encoding` with stamp and time base `t_ns`.
    pub fn encoded(encoding: &str, t_ns: u64, frame_id: &str, width: u32, height: u32, seq: u64, events: Cow<'a, [u8]>) -> Self {
        Self {
            header: Header { stamp: ns_to_time(t_ns), frame_id: frame_id.into() },
            height,
            width,
            seq,
            time_base: t_ns,
            encoding: encoding.into(),
            is_bigendian: false,
            events,
        }
    }
}

/// dvs_msgs/msg/Event
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DvsEvent {
    pub x: u16,
    pub y: u16,
    pub ts: Time,
    pub polarity: bool,
}

/// dvs_msgs/msg/EventArray
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DvsEventArray {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub events: Vec<DvsEvent>,
}

/// sensor_msgs/msg/Image
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// geometry_msgs/msg/Point
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// Edge of the voxel grid on the data's way: SynthEVox3D's ground truth, the decoder's output,
/// VoxelGrid and the shared-memory VoxelFrame32 are all 32^3, index (x * 32 + y) * 32 + z.
pub const GRID: usize = 32;
/// Voxels in one grid.
pub const VOXELS: usize = GRID * GRID * GRID;

/// evox_msgs/msg/VoxelGrid
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VoxelGrid {
    pub header: Header,
    pub scan_seq: u64,
    pub scan_start: Time,
    pub scan_end: Time,
    pub size_x: u32,
    pub size_y: u32,
    pub size_z: u32,
    pub voxel_size: f32,
    pub origin: Point,
    pub threshold: f32,
    #[serde(with = "serde_bytes")]
    pub occupancy: Vec<u8>,
    pub probability: Vec<f32>,
    pub model: String,
    /// The part of the sensor the scan's frames showed (pixels; all 0 when unknown).
    pub crop_x: i32,
    pub crop_y: i32,
    pub crop_width: u32,
    pub crop_height: u32,
}

/// evox_msgs/msg/VoxelGrid as evox wrote it before the crop fields: recordings made then (the
/// ground truth in `recordings/`, datasets) still read.
#[derive(Deserialize)]
struct VoxelGridWithoutCrop {
    header: Header,
    scan_seq: u64,
    scan_start: Time,
    scan_end: Time,
    size_x: u32,
    size_y: u32,
    size_z: u32,
    voxel_size: f32,
    origin: Point,
    threshold: f32,
    #[serde(with = "serde_bytes")]
    occupancy: Vec<u8>,
    probability: Vec<f32>,
    model: String,
}

impl VoxelGrid {
    /// Decodes a CDR VoxelGrid of this layout or of the one before the crop fields (crop 0).
    pub fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        from_cdr::<Self>(bytes).or_else(|e| {
            let Ok(g) = from_cdr::<VoxelGridWithoutCrop>(bytes) else { return Err(e) };
            let VoxelGridWithoutCrop { header, scan_seq, scan_start, scan_end, size_x, size_y, size_z, voxel_size, origin, threshold, occupancy, probability, model } = g;
            Ok(Self { header, scan_seq, scan_start, scan_end, size_x, size_y, size_z, voxel_size, origin, threshold, occupancy, probability, model, crop_x: 0, crop_y: 0, crop_width: 0, crop_height: 0 })
        })
    }

    /// A 32^3-style grid over the unit cube centred on the origin (model_normalized's frame:
    /// largest extent 1), stamped at the scan's end.
    #[allow(clippy::too_many_arguments)]
    pub fn cube(frame_id: &str, scan_seq: u64, (start_ns, end_ns): (u64, u64), n: usize, threshold: f32, occupancy: Vec<u8>, probability: Vec<f32>, model: &str) -> Self {
        Self {
            header: Header { stamp: ns_to_time(end_ns), frame_id: frame_id.into() },
            scan_seq,
            scan_start: ns_to_time(start_ns),
            scan_end: ns_to_time(end_ns),
            size_x: n as u32,
            size_y: n as u32,
            size_z: n as u32,
            voxel_size: 1.0 / n as f32,
            origin: Point { x: -0.5, y: -0.5, z: -0.5 },
            threshold,
            occupancy,
            probability,
            model: model.into(),
            crop_x: 0,
            crop_y: 0,
            crop_width: 0,
            crop_height: 0,
        }
    }

    /// The centre and probability of every occupied voxel, in index order. A grid without
    /// probabilities (ground truth) is certain.
    pub fn occupied(&self) -> impl Iterator<Item = (Point, f32)> + '_ {
        let (ny, nz) = (self.size_y as usize, self.size_z as usize);
        let s = f64::from(self.voxel_size);
        let centre = move |c: usize, o: f64| o + (c as f64 + 0.5) * s;
        self.occupancy.iter().enumerate().filter(|(_, v)| **v != 0).map(move |(i, _)| {
            let (x, y, z) = (i / (ny * nz), (i / nz) % ny, i % nz);
            let p = Point { x: centre(x, self.origin.x), y: centre(y, self.origin.y), z: centre(z, self.origin.z) };
            (p, self.probability.get(i).copied().unwrap_or(1.0))
        })
    }

    /// The centres of the occupied voxels as sensor_msgs/msg/PointCloud2 (x, y, z float32).
    pub fn points(&self) -> PointCloud2 {
        let mut data = Vec::new();
        for (c, p) in self.occupied() {
            for v in [c.x as f32, c.y as f32, c.z as f32, p] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let n = (data.len() / POINT_STEP as usize) as u32;
        let field = |name: &str, offset| PointField { name: name.into(), offset, datatype: PointField::FLOAT32, count: 1 };
        PointCloud2 {
            header: self.header.clone(),
            height: 1,
            width: n,
            fields: vec![field("x", 0), field("y", 4), field("z", 8), field("probability", 12)],
            is_bigendian: false,
            point_step: POINT_STEP,
            row_step: POINT_STEP * n,
            data,
            is_dense: true,
        }
    }
}

/// Bytes per point of [`VoxelGrid::points`]: x, y, z and the voxel's probability, float32 each
/// (RViz and Foxglove colour by any field).
pub const POINT_STEP: u32 = 16;

/// sensor_msgs/msg/PointField
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

impl PointField {
    pub const FLOAT32: u8 = 7;
}

/// sensor_msgs/msg/PointCloud2
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PointCloud2 {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
    pub is_dense: bool,
}

/// A message type with a known ROS 2 name.
pub trait RosMessage {
    /// `pkg/msg/Type`
    const NAME: &'static str;
}

impl RosMessage for EventPacket<'_> {
    const NAME: &'static str = "event_camera_msgs/msg/EventPacket";
}
impl RosMessage for DvsEventArray {
    const NAME: &'static str = "dvs_msgs/msg/EventArray";
}
impl RosMessage for Image {
    const NAME: &'static str = "sensor_msgs/msg/Image";
}
impl RosMessage for VoxelGrid {
    const NAME: &'static str = "evox_msgs/msg/VoxelGrid";
}
impl RosMessage for PointCloud2 {
    const NAME: &'static str = "sensor_msgs/msg/PointCloud2";
}

/// Why bytes did not decode as a message.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CdrError {
    #[error("CDR payload of {0} bytes is shorter than its 4-byte encapsulation header")]
    NoHeader(usize),
    #[error("unsupported CDR encapsulation {0:#06x} (expected CDR_LE 0x0001 or CDR_BE 0x0000)")]
    Encapsulation(u16),
    #[error("CDR: {0}")]
    Cdr(#[from] cdr_encoding::Error),
}

const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// Serialises `msg` as ROS 2 CDR (little endian, with the encapsulation header).
pub fn to_cdr<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = CDR_LE.to_vec();
    cdr_encoding::to_writer::<T, byteorder::LittleEndian, _>(&mut out, msg)
        .expect("serialising evox message types into a Vec cannot fail");
    out
}

/// Deserialises ROS 2 CDR (either byte order) borrowing from `bytes` where the type allows.
pub fn from_cdr<'a, T: Deserialize<'a>>(bytes: &'a [u8]) -> Result<T, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::NoHeader(bytes.len()));
    }
    let (head, body) = bytes.split_at(4);
    let (msg, _) = match [head[0], head[1]] {
        [0, 1] => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body)?,
        [0, 0] => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body)?,
        _ => return Err(CdrError::Encapsulation(u16::from_be_bytes([head[0], head[1]]))),
    };
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_packet_round_trips_and_borrows() {
        let p = EventPacket {
            header: Header { stamp: Time { sec: 3, nanosec: 7 }, frame_id: "cam".into() },
            height: 720,
            width: 1280,
            seq: 9,
            time_base: 11,
            encoding: "evt3".into(),
            is_bigendian: false,
            events: Cow::Owned(vec![1, 2, 3, 4, 5]),
        };
        let bytes = to_cdr(&p);
        assert_eq!(&bytes[..4], &CDR_LE);
        let q: EventPacket = from_cdr(&bytes).unwrap();
        assert_eq!(q, p);
        assert!(matches!(q.events, Cow::Borrowed(_)));
    }

    #[test]
    fn bad_cdr_is_an_error() {
        assert!(matches!(from_cdr::<Header>(&[0, 1]), Err(CdrError::NoHeader(2))));
        assert!(matches!(from_cdr::<Header>(&[9, 9, 0, 0]), Err(CdrError::Encapsulation(_))));
        let p = to_cdr(&Header { stamp: Time::default(), frame_id: "abcdef".into() });
        assert!(from_cdr::<EventPacket>(&p[..p.len() - 3]).is_err());
    }
}
