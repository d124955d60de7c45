#!/usr/bin/env python3
"""Subscribe to evox's ROS 2 outputs with Eclipse Cyclone DDS (an independent DDS implementation,
the one ROS 2 ships as rmw_cyclonedds), loopback only.

Usage: cyclone_sub.py --domain D --grids N [--timeout S] [--ready FILE]
Waits for N VoxelGrid messages on rt/evox/voxels and as many PointCloud2 on rt/evox/voxels/points;
prints one JSON line per message (VoxelGrid: scan_seq, sizes, threshold, occupied,
occupancy_sha256, occupied_at_threshold, model, recv_mono_ns; PointCloud2: width, fields,
points, max_abs). Exits 2 on timeout.
"""
import argparse
import hashlib
import json
import sys
import time

import numpy as np
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros_types import PointCloud2, VoxelGrid, participant, ros_qos, ros_topic


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--grids", type=int, required=True)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--ready")
    args = ap.parse_args()
    _d, dp = participant(args.domain)
    qos = ros_qos(10)
    vox = DataReader(dp, Topic(dp, ros_topic("/evox/voxels"), VoxelGrid, qos=qos), qos=qos)
    pts = DataReader(dp, Topic(dp, ros_topic("/evox/voxels/points"), PointCloud2, qos=qos), qos=qos)
    if args.ready:
        open(args.ready, "w").close()
    deadline = time.monotonic() + args.timeout
    grids = points = 0
    while grids < args.grids or points < args.grids:
        if time.monotonic() > deadline:
            print(json.dumps({"timeout": True, "grids": grids, "points": points}), flush=True)
            return 2
        got = False
        for m in vox.take(N=16):
            t = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            occ = np.frombuffer(bytes(m.occupancy), dtype=np.uint8)
            prob = np.asarray(m.probability, dtype=np.float32)
            print(json.dumps({"type": "VoxelGrid", "scan_seq": m.scan_seq,
                              "size": [m.size_x, m.size_y, m.size_z], "threshold": m.threshold,
                              "occupied": int(occ.sum()),
                              "occupancy_sha256": hashlib.sha256(occ.tobytes()).hexdigest(),
                              "occupied_at_threshold": int((prob >= np.float32(m.threshold)).sum()),
                              "frame_id": m.header.frame_id, "model": m.model, "recv_mono_ns": t}), flush=True)
            grids += 1
            got = True
        for m in pts.take(N=16):
            rows = np.frombuffer(bytes(m.data), dtype="<f4").reshape(-1, m.point_step // 4) if m.point_step % 4 == 0 else None
            xyz = None if rows is None else rows[:, :3]
            prob = rows[:, 3] if rows is not None and rows.shape[1] > 3 else None
            print(json.dumps({"type": "PointCloud2", "width": m.width, "point_step": m.point_step,
                              "fields": [[f.name, f.offset, f.datatype, f.count] for f in m.fields],
                              "points": 0 if xyz is None else int(xyz.shape[0]),
                              "max_abs": float(np.abs(xyz).max()) if xyz is not None and len(xyz) else 0.0,
                              "min_probability": float(prob.min()) if prob is not None and len(prob) else None}), flush=True)
            points += 1
            got = True
        if not got:
            time.sleep(0.001)
    return 0


if __name__ == "__main__":
    sys.exit(main())
