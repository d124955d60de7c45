//! What RViz and Foxglove draw without plugins: visualization_msgs/msg/MarkerArray (a CUBE_LIST of
//! the occupied voxels) and tf2_msgs/msg/TFMessage (the grid frame's pose on /tf_static), with
//! the geometry and colour types they are made of. Field order is the Jazzy definitions' under
//! `msgs/upstream/`, which CDR follows.

use super::{Header, Point, RosMessage, Time, VoxelGrid};
use serde::{Deserialize, Serialize};

/// geometry_msgs/msg/Vector3
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// geometry_msgs/msg/Quaternion (x, y, z, w)
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

impl Quaternion {
    /// `v` rotated by this (unit) quaternion.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let (qv, w) = ([self.x, self.y, self.z], self.w);
        let cross = |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        // v + 2w (q x v) + 2 q x (q x v)
        let t = cross(qv, v).map(|c| 2.0 * c);
        let u = cross(qv, t);
        [0, 1, 2].map(|i| v[i] + w * t[i] + u[i])
    }
}

/// geometry_msgs/msg/Pose
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// std_msgs/msg/ColorRGBA
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

/// builtin_interfaces/msg/Duration
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

/// sensor_msgs/msg/CompressedImage
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// visualization_msgs/msg/UVCoordinate
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    pub u: f32,
    pub v: f32,
}

/// visualization_msgs/msg/MeshFile
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// visualization_msgs/msg/Marker
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    #[serde(rename = "type")]
    pub kind: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRgba,
    /// 0 = forever (until the next marker with this ns and id replaces it).
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRgba>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UvCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    pub const CUBE_LIST: i32 = 6;
    pub const ADD: i32 = 0;
}

/// visualization_msgs/msg/MarkerArray
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}

/// geometry_msgs/msg/Transform
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// geometry_msgs/msg/TransformStamped: `child_frame_id`'s pose in `header.frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// tf2_msgs/msg/TFMessage
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl RosMessage for MarkerArray {
    const NAME: &'static str = "visualization_msgs/msg/MarkerArray";
}
impl RosMessage for TfMessage {
    const NAME: &'static str = "tf2_msgs/msg/TFMessage";
}

/// The marker namespace of the voxel CUBE_LIST (one marker, id 0, replaced by every scan).
pub const MARKER_NS: &str = "evox_voxels";

/// A perceptually ordered colour for `t` in [0, 1] (three stops of viridis: purple, teal, yellow).
pub fn colormap(t: f32) -> ColorRgba {
    const STOPS: [[f32; 3]; 3] = [[0.267, 0.005, 0.329], [0.128, 0.567, 0.551], [0.993, 0.906, 0.144]];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * 2.0;
    let (i, f) = if t >= 2.0 { (1, 1.0) } else { (t as usize, t.fract()) };
    let c = [0, 1, 2].map(|k| STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f);
    ColorRgba { r: c[0], g: c[1], b: c[2], a: 1.0 }
}

impl VoxelGrid {
    /// The occupied voxels as one CUBE_LIST marker (cubes of the voxel size at their centres, in
    /// the grid's frame), coloured from the threshold (purple) to certainty (yellow).
    pub fn markers(&self) -> MarkerArray {
        let s = f64::from(self.voxel_size);
        let lo = self.threshold.clamp(0.0, 1.0);
        let (points, colors) = self.occupied().map(|(c, p)| (c, colormap(if lo < 1.0 { (p - lo) / (1.0 - lo) } else { 1.0 }))).unzip();
        MarkerArray {
            markers: vec![Marker {
                header: self.header.clone(),
                ns: MARKER_NS.into(),
                id: 0,
                kind: Marker::CUBE_LIST,
                action: Marker::ADD,
                scale: Vector3 { x: s, y: s, z: s },
                color: ColorRgba { r: 1.0, g: 1.0, b: 1.0, a: 1.0 },
                points,
                colors,
                ..Default::default()
            }],
        }
    }
}

/// The static transform that places `child` (the grid frame) in `parent` at `stamp`.
pub fn static_transform(parent: &str, child: &str, translation: [f64; 3], rotation: Quaternion, stamp: Time) -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header: Header { stamp, frame_id: parent.into() },
            child_frame_id: child.into(),
            transform: Transform { translation: Vector3 { x: translation[0], y: translation[1], z: translation[2] }, rotation },
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{from_cdr, to_cdr};

    fn grid() -> VoxelGrid {
        let mut occ = vec![0u8; 32 * 32 * 32];
        let mut prob = vec![0.1f32; occ.len()];
        for (i, p) in [(0usize, 0.5f32), ((31 * 32 + 2) * 32 + 7, 1.0), (5 * 1024 + 17, 0.75)] {
            occ[i] = 1;
            prob[i] = p;
        }
        VoxelGrid::cube("evox", 3, (1, 2), 32, 0.5, occ, prob, "m")
    }

    #[test]
    fn the_cube_list_has_a_cube_per_occupied_voxel_at_the_point_clouds_centres() {
        let g = grid();
        let m = &g.markers().markers[0];
        assert_eq!((m.kind, m.action, m.ns.as_str(), m.id), (6, 0, "evox_voxels", 0));
        assert_eq!(m.points.len(), 3);
        assert_eq!(m.colors.len(), 3);
        assert_eq!(m.scale, Vector3 { x: 1.0 / 32.0, y: 1.0 / 32.0, z: 1.0 / 32.0 });
        let cloud = g.points();
        for (k, p) in m.points.iter().enumerate() {
            let row = &cloud.data[k * 16..k * 16 + 12];
            let xyz: Vec<f32> = row.chunks(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
            assert_eq!([p.x as f32, p.y as f32, p.z as f32], [xyz[0], xyz[1], xyz[2]]);
        }
        // Probability 0.5 (= p*) is the colormap's start, 1.0 its end, 0.75 between.
        assert_eq!(m.colors[0], colormap(0.0));
        assert_eq!(m.colors[1], colormap(0.5));
        assert_eq!(m.colors[2], colormap(1.0));
        assert_eq!(m.header, g.header);
    }

    #[test]
    fn colormap_is_bounded_and_monotone_in_brightness() {
        let lum = |c: ColorRgba| 0.2126 * c.r + 0.7152 * c.g + 0.0722 * c.b;
        let mut last = -1.0;
        for k in 0..=100 {
            let c = colormap(k as f32 / 100.0);
            assert!([c.r, c.g, c.b].iter().all(|v| (0.0..=1.0).contains(v)));
            assert!(lum(c) > last);
            last = lum(c);
        }
        assert_eq!(colormap(f32::NAN), colormap(0.0));
        assert_eq!(colormap(7.0), colormap(1.0));
    }

    #[test]
    fn marker_and_tf_round_trip_through_cdr() {
        let m = grid().markers();
        assert_eq!(from_cdr::<MarkerArray>(&to_cdr(&m)).unwrap(), m);
        let q = Quaternion { x: std::f64::consts::FRAC_1_SQRT_2, y: 0.0, z: 0.0, w: std::f64::consts::FRAC_1_SQRT_2 };
        let tf = static_transform("world", "evox", [0.0, 0.0, 0.5], q, Time { sec: 5, nanosec: 6 });
        assert_eq!(from_cdr::<TfMessage>(&to_cdr(&tf)).unwrap(), tf);
    }

    #[test]
    fn a_quarter_turn_about_x_takes_y_up_to_z_up() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = Quaternion { x: h, y: 0.0, z: 0.0, w: h };
        let r = |v| q.rotate(v).map(|c: f64| (c * 1e12).round() / 1e12);
        assert_eq!(r([0.0, 1.0, 0.0]), [0.0, 0.0, 1.0]);
        assert_eq!(r([0.0, 0.0, 1.0]), [0.0, -1.0, 0.0]);
        assert_eq!(r([1.0, 0.0, 0.0]), [1.0, 0.0, 0.0]);
    }
}
