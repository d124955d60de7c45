//! MCAP `ros2msg` schemas, generated from the `.msg` files under `msgs/`.
//!
//! A schema is the type's own definition followed, for each type it depends on (recursively, each
//! once, in first-use order), by a line of 80 `=`, `MSG: pkg/Type` and that type's definition:
//! the layout rosbag2 writes and every ROS 2 MCAP reader parses.

/// `(full name, definition)` of every message evox reads or writes; the files are the source of truth.
const DEFINITIONS: &[(&str, &str)] = &[
    ("evox_msgs/msg/VoxelGrid", include_str!("../../msgs/evox_msgs/msg/VoxelGrid.msg")),
    ("event_camera_msgs/msg/EventPacket", include_str!("../../msgs/upstream/event_camera_msgs/msg/EventPacket.msg")),
    ("dvs_msgs/msg/EventArray", include_str!("../../msgs/upstream/dvs_msgs/msg/EventArray.msg")),
    ("dvs_msgs/msg/Event", include_str!("../../msgs/upstream/dvs_msgs/msg/Event.msg")),
    ("sensor_msgs/msg/Image", include_str!("../../msgs/upstream/sensor_msgs/msg/Image.msg")),
    ("sensor_msgs/msg/PointCloud2", include_str!("../../msgs/upstream/sensor_msgs/msg/PointCloud2.msg")),
    ("sensor_msgs/msg/PointField", include_str!("../../msgs/upstream/sensor_msgs/msg/PointField.msg")),
    ("std_msgs/msg/Header", include_str!("../../msgs/upstream/std_msgs/msg/Header.msg")),
    ("builtin_interfaces/msg/Time", include_str!("../../msgs/upstream/builtin_interfaces/msg/Time.msg")),
    ("geometry_msgs/msg/Point", include_str!("../../msgs/upstream/geometry_msgs/msg/Point.msg")),
    ("geometry_msgs/msg/Pose", include_str!("../../msgs/upstream/geometry_msgs/msg/Pose.msg")),
    ("geometry_msgs/msg/Quaternion", include_str!("../../msgs/upstream/geometry_msgs/msg/Quaternion.msg")),
    ("geometry_msgs/msg/Vector3", include_str!("../../msgs/upstream/geometry_msgs/msg/Vector3.msg")),
    ("geometry_msgs/msg/Transform", include_str!("../../msgs/upstream/geometry_msgs/msg/Transform.msg")),
    ("geometry_msgs/msg/TransformStamped", include_str!("../../msgs/upstream/geometry_msgs/msg/TransformStamped.msg")),
    ("std_msgs/msg/ColorRGBA", include_str!("../../msgs/upstream/std_msgs/msg/ColorRGBA.msg")),
    ("builtin_interfaces/msg/Duration", include_str!("../../msgs/upstream/builtin_interfaces/msg/Duration.msg")),
    ("sensor_msgs/msg/CompressedImage", include_str!("../../msgs/upstream/sensor_msgs/msg/CompressedImage.msg")),
    ("visualization_msgs/msg/MarkerArray", include_str!("../../msgs/upstream/visualization_msgs/msg/MarkerArray.msg")),
    ("visualization_msgs/msg/Marker", include_str!("../../msgs/upstream/visualization_msgs/msg/Marker.msg")),
    ("visualization_msgs/msg/UVCoordinate", include_str!("../../msgs/upstream/visualization_msgs/msg/UVCoordinate.msg")),
    ("visualization_msgs/msg/MeshFile", include_str!("../../msgs/upstream/visualization_msgs/msg/MeshFile.msg")),
    ("tf2_msgs/msg/TFMessage", include_str!("../../msgs/upstream/tf2_msgs/msg/TFMessage.msg")),
];

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "string", "wstring",
];

/// The definition text of a known message type (`pkg/msg/Type`).
pub fn definition(name: &str) -> Option<&'static str> {
    DEFINITIONS.iter().find(|(n, _)| *n == name).map(|(_, d)| *d)
}

/// Full names of the non-primitive field types of `def`, a type in package `pkg`.
fn dependencies(def: &str, pkg: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in def.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let Some(ty) = line.split_whitespace().next() else { continue };
        // Constants (`uint8 X = 1`) have primitive types; skip them with the primitives.
        let base = ty.split('[').next().unwrap_or(ty);
        let base = base.split("<=").next().unwrap_or(base);
        if PRIMITIVES.contains(&base) {
            continue;
        }
        let full = match base.split('/').collect::<Vec<_>>()[..] {
            [p, t] => format!("{p}/msg/{t}"),
            [p, "msg", t] => format!("{p}/msg/{t}"),
            [t] => format!("{pkg}/msg/{t}"),
            _ => continue,
        };
        if !out.contains(&full) {
            out.push(full);
        }
    }
    out
}

/// The complete `ros2msg` schema text for `name`, or None if evox has no definition for it
/// or for one of its dependencies.
pub fn ros2msg(name: &str) -> Option<String> {
    let mut text = definition(name)?.trim_end().to_string();
    text.push('\n');
    let mut seen = vec![name.to_string()];
    let mut queue = vec![name.to_string()];
    while let Some(n) = queue.first().cloned() {
        queue.remove(0);
        let pkg = n.split('/').next().unwrap_or("");
        for dep in dependencies(definition(&n)?, pkg) {
            if seen.contains(&dep) {
                continue;
            }
            let def = definition(&dep)?;
            let short = dep.replace("/msg/", "/");
            text.push_str(&"=".repeat(80));
            text.push_str(&format!("\nMSG: {short}\n{}\n", def.trim_end()));
            seen.push(dep.clone());
            queue.push(dep);
        }
    }
    Some(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_grid_schema_lists_each_dependency_once() {
        let s = ros2msg("evox_msgs/msg/VoxelGrid").unwrap();
        assert!(s.starts_with("# A dense occupancy grid"));
        for dep in ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Point"] {
            assert_eq!(s.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep}");
        }
        assert_eq!(s.matches(&"=".repeat(80)).count(), 3);
    }

    #[test]
    fn package_local_types_resolve() {
        let s = ros2msg("sensor_msgs/msg/PointCloud2").unwrap();
        assert!(s.contains("MSG: sensor_msgs/PointField\n"));
        let s = ros2msg("dvs_msgs/msg/EventArray").unwrap();
        assert!(s.contains("MSG: dvs_msgs/Event\n"));
        assert!(ros2msg("foo_msgs/msg/Nope").is_none());
        let s = ros2msg("visualization_msgs/msg/MarkerArray").unwrap();
        for dep in ["visualization_msgs/Marker", "visualization_msgs/UVCoordinate", "visualization_msgs/MeshFile", "geometry_msgs/Pose", "geometry_msgs/Quaternion", "std_msgs/ColorRGBA", "builtin_interfaces/Duration", "sensor_msgs/CompressedImage"] {
            assert_eq!(s.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep}");
        }
        assert!(ros2msg("tf2_msgs/msg/TFMessage").unwrap().contains("MSG: geometry_msgs/Transform\n"));
    }
}
