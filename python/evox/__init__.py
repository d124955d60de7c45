"""evox for Python: an event camera's events to Sobel Event Frames to a 32^3 voxel reconstruction,
with numpy arrays in and out. Every computation is the evox library's, the code path its node runs.

    import evox
    events, sensor_size = evox.read_events("recordings/default.mcap")
    model = evox.Model("models/evox-tiny")
    grid = model.reconstruct(evox.frames(events, sensor_size, **model.input_spec)[:100])
"""

from __future__ import annotations

import os

import numpy as np

from . import _evox
from ._evox import Model

__all__ = ["EVENT_DTYPE", "Model", "frames", "read_events", "read_voxels"]

#: Events as faery and tonic lay them out: t in microseconds, x and y in pixels, p True for ON.
EVENT_DTYPE = np.dtype([("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "?")])


def read_events(path, topic=None, sensor_size=None):
    """Every event of a recording (MCAP, rosbag2 directory), Prophesee RAW (EVT 2.0, 2.1, 3.0) or
    AEDAT4 file: a structured array of EVENT_DTYPE, and the sensor's (width, height). `topic` picks
    the event stream of an MCAP or bag (default: the first); `sensor_size` (width, height) is for
    RAW files whose header does not say it (it wins over the header's). Raises OSError naming the
    file."""
    t, x, y, p, size = _evox.read_event_columns(os.fspath(path), topic, None if sensor_size is None else tuple(int(v) for v in sensor_size))
    events = np.empty(len(t), dtype=EVENT_DTYPE)
    events["t"], events["x"], events["y"], events["p"] = t, x, y, p
    return events, tuple(size)


def frames(events, sensor_size, mode="pos", representation="sobel", window_us=5000, size=(64, 64), fit="crop", scan_frames=100):
    """The frames of every complete scan of `events` (fields t, x, y, p), exactly as `evox frames`
    and the node make them: windows of `window_us`, one of the paper's five modes (pos, neg, last,
    any, sep), plain or Sobel, cut to the sensor's centre (`fit="crop"`), stretched (`"stretch"`) or
    to each scan's object (`"object"`), resized to `size` = (width, height) (None: the sensor's).
    float32 [N, H, W] ([N, 2, H, W] for sep), N a multiple of `scan_frames`; a partial last scan is
    left out. Raises ValueError on bad arguments."""
    events = np.asarray(events)
    if events.dtype.names is None or not {"t", "x", "y", "p"} <= set(events.dtype.names):
        raise ValueError("events must be a structured array with fields t, x, y, p (evox.EVENT_DTYPE)")
    columns = [np.ascontiguousarray(events[k], dtype=d) for k, d in (("t", np.int64), ("x", np.uint16), ("y", np.uint16), ("p", np.bool_))]
    width, height = (int(v) for v in sensor_size)
    out = None if size is None else (int(size[0]), int(size[1]))
    return _evox.frame_columns(*columns, (width, height), mode, representation, int(window_us), out, fit, int(scan_frames))


def read_voxels(path, topic="/evox/voxels"):
    """The VoxelGrids of an output MCAP, as arrays: seq, start_ns, end_ns, stamp_ns (int64 [N]),
    threshold (float32 [N]), occupancy (bool [N, 32, 32, 32]), probability (float32, NaN where a
    grid carries none), crop (int32 [N, 4]: x, y, width, height on the sensor) and model (list).
    Raises OSError naming the file."""
    return _evox.read_voxels(os.fspath(path), topic)
