"""ROS 2 message types for Eclipse Cyclone DDS Python (cyclonedds==11.0.1), field-for-field with
msgs/ (evox_msgs/msg/VoxelGrid.msg, msgs/upstream/*) and src/msgs/mod.rs.

DDS type names follow the ROS 2 rosidl mangling "<pkg>::msg::dds_::<Type>_"; topics are "rt/<ros topic>".
Only the top-level type name is compared by DDS matching with RustDDS (RustDDS sends no XTypes
TypeInformation), but the nested names are given the ROS spelling too so `ros2 topic echo` on a
Cyclone/FastDDS ROS 2 install would also agree.

Wire format: plain CDR (XCDR1, encapsulation CDR_LE 00 01 00 00), which is what ROS 2 and RustDDS
use. All structs are @final (cyclonedds-python's default), so XCDR1 is what the writer emits;
the QoS helpers below also pin DataRepresentation to XCDR1 explicitly.

uint8[] fields are `types.sequence[types.uint8]`: on the wire u32 length + raw bytes (CDR
sequence<octet>). Writing accepts a `bytes` object (it is unpacked into struct.pack), reading returns a
list of ints: use bytes(msg.occupancy) / numpy.frombuffer(bytes(...)) for speed. (A plain `bytes`
annotation serialises the same way but cyclonedds 11.0.1 cannot build the XTypes TypeObject for it:
"Cannot construct typeobject for entity <class 'bytes'>" when the Topic is created.)
float32[] is `types.sequence[types.float32]`.
"""
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types
from cyclonedds.core import Policy, Qos
from cyclonedds.util import duration


# builtin_interfaces/msg/Time
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: types.int32 = 0
    nanosec: types.uint32 = 0


# std_msgs/msg/Header
@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


# geometry_msgs/msg/Point
@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0


# evox_msgs/msg/VoxelGrid  (msgs/evox_msgs/msg/VoxelGrid.msg)
@dataclass
class VoxelGrid(IdlStruct, typename="evox_msgs::msg::dds_::VoxelGrid_"):
    header: Header = field(default_factory=Header)
    scan_seq: types.uint64 = 0
    scan_start: Time = field(default_factory=Time)
    scan_end: Time = field(default_factory=Time)
    size_x: types.uint32 = 0
    size_y: types.uint32 = 0
    size_z: types.uint32 = 0
    voxel_size: types.float32 = 0.0
    origin: Point = field(default_factory=Point)
    threshold: types.float32 = 0.0
    occupancy: types.sequence[types.uint8] = b""            # uint8[]
    probability: types.sequence[types.float32] = field(default_factory=list)  # float32[]
    model: str = ""
    crop_x: types.int32 = 0
    crop_y: types.int32 = 0
    crop_width: types.uint32 = 0
    crop_height: types.uint32 = 0


# sensor_msgs/msg/PointField
@dataclass
class PointField(IdlStruct, typename="sensor_msgs::msg::dds_::PointField_"):
    name: str = ""
    offset: types.uint32 = 0
    datatype: types.uint8 = 0
    count: types.uint32 = 0


# PointField.datatype constants
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)


# sensor_msgs/msg/PointCloud2
@dataclass
class PointCloud2(IdlStruct, typename="sensor_msgs::msg::dds_::PointCloud2_"):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    fields: types.sequence[PointField] = field(default_factory=list)
    is_bigendian: bool = False
    point_step: types.uint32 = 0
    row_step: types.uint32 = 0
    data: types.sequence[types.uint8] = b""              # uint8[]
    is_dense: bool = False


# event_camera_msgs/msg/EventPacket
@dataclass
class EventPacket(IdlStruct, typename="event_camera_msgs::msg::dds_::EventPacket_"):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    seq: types.uint64 = 0
    time_base: types.uint64 = 0
    encoding: str = ""
    is_bigendian: bool = False
    events: types.sequence[types.uint8] = b""            # uint8[]


# dvs_msgs/msg/Event
@dataclass
class DvsEvent(IdlStruct, typename="dvs_msgs::msg::dds_::Event_"):
    x: types.uint16 = 0
    y: types.uint16 = 0
    ts: Time = field(default_factory=Time)
    polarity: bool = False


# dvs_msgs/msg/EventArray
@dataclass
class DvsEventArray(IdlStruct, typename="dvs_msgs::msg::dds_::EventArray_"):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    events: types.sequence[DvsEvent] = field(default_factory=list)


def ros_qos(depth: int = 10) -> Qos:
    """ROS 2 default QoS (rmw_qos_profile_default): reliable, volatile, keep-last 10; XCDR1 on the wire."""
    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def driver_qos(depth: int = 1000) -> Qos:
    """metavision_driver's and libcaer_driver's event QoS: best effort, volatile, keep-last 1000."""
    return Qos(
        Policy.Reliability.BestEffort,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def ros_topic(ros_name: str) -> str:
    """'/evox/voxels' -> 'rt/evox/voxels' (ROS 2 topic name mangling for DDS)."""
    return "rt" + (ros_name if ros_name.startswith("/") else "/" + ros_name)


def ns_to_time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def time_to_ns(t: Time) -> int:
    return max(0, t.sec * 1_000_000_000 + t.nanosec)


LOOPBACK_XML = """<?xml version="1.0" encoding="UTF-8"?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lo" multicast="false"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
"""


def participant(domain_id: int):
    """A participant on a loopback-only, unicast-only domain (CYCLONEDDS_URI wins if set).

    ParticipantIndex=auto binds the standard RTPS ports that RustDDS probes on 127.0.0.1, and the
    127.0.0.1 peer makes Cyclone probe RustDDS's. Returns (domain, participant): keep both alive.
    """
    import os
    from cyclonedds.domain import Domain, DomainParticipant
    domain = None if os.environ.get("CYCLONEDDS_URI") else Domain(domain_id, LOOPBACK_XML)
    return domain, DomainParticipant(domain_id)
