"""ctypes mirrors of evox's iceoryx2 payloads (src/shm.rs) and the service settings both sides use.

iceoryx2 matches a service by type name, size and alignment of header, user header and payload,
and by the exact iceoryx2 version (this wheel: 0.10.0, the Rust crate: =0.10.0). The binding takes
a type's name from its `type_name()` static method.
"""
import ctypes

import iceoryx2 as iox2

VOXELS = 32 * 32 * 32
ENCODING_EVT3, ENCODING_MONO = 1, 2


class VoxelFrame32(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("scan_start_ns", ctypes.c_uint64),
        ("scan_end_ns", ctypes.c_uint64),
        ("size", ctypes.c_uint32 * 3),
        ("threshold", ctypes.c_float),
        ("crop", ctypes.c_int32 * 4),
        ("occupancy", ctypes.c_uint8 * VOXELS),
        ("probability", ctypes.c_float * VOXELS),
    ]

    @staticmethod
    def type_name() -> str:
        return "evox::VoxelFrame32.v2"


class EventPacketHeader(ctypes.Structure):
    _fields_ = [
        ("encoding", ctypes.c_uint32),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("time_base", ctypes.c_uint64),
        ("seq", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "evox::EventPacketHeader.v1"


assert ctypes.sizeof(VoxelFrame32) == 163_896 and ctypes.alignment(VoxelFrame32) == 8
assert VoxelFrame32.occupancy.offset == 56 and VoxelFrame32.probability.offset == 56 + VOXELS
assert ctypes.sizeof(EventPacketHeader) == 32 and ctypes.alignment(EventPacketHeader) == 8

# src/shm.rs `mod qos`: whoever creates a service fixes these.
VOX = dict(max_publishers=2, max_subscribers=8, max_nodes=16, subscriber_max_buffer_size=4,
           subscriber_max_borrowed_samples=2, history_size=1)
EV = dict(max_publishers=2, max_subscribers=2, max_nodes=8, subscriber_max_buffer_size=1024,
          subscriber_max_borrowed_samples=2, history_size=0)


def node(name: str):
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    return (iox2.NodeBuilder.new().name(iox2.NodeName.new(name))
            .config(iox2.config.default()).create(iox2.ServiceType.Ipc))


def _apply(builder, q: dict):
    return (builder.max_publishers(q["max_publishers"]).max_subscribers(q["max_subscribers"])
            .max_nodes(q["max_nodes"]).subscriber_max_buffer_size(q["subscriber_max_buffer_size"])
            .subscriber_max_borrowed_samples(q["subscriber_max_borrowed_samples"])
            .history_size(q["history_size"]).enable_safe_overflow(True))


def voxels_service(n, name="evox/voxels"):
    return _apply(n.service_builder(iox2.ServiceName.new(name)).publish_subscribe(VoxelFrame32), VOX).open_or_create()


def events_service(n, name="evox/events"):
    b = (n.service_builder(iox2.ServiceName.new(name)).publish_subscribe(iox2.Slice[ctypes.c_uint8])
         .user_header(EventPacketHeader))
    return _apply(b, EV).open_or_create()
