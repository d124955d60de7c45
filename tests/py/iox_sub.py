#!/usr/bin/env python3
"""Receive evox voxel frames from the iceoryx2 service evox/voxels with the iceoryx2 Python
bindings (an independent peer of evox's Rust publisher).

Usage: iox_sub.py --count N [--timeout S] [--ready FILE] [--service evox/voxels]
Prints one JSON line per frame: seq, scan_start_ns, scan_end_ns, size, threshold, occupied,
occupancy_sha256, probability_sum, occupied_at_threshold, recv_mono_ns (CLOCK_MONOTONIC).
Touches FILE once subscribed. Exits 2 on timeout.
"""
import argparse
import hashlib
import json
import sys
import time

import numpy as np

import iceoryx2 as iox2

from iox_common import VoxelFrame32, node, voxels_service


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--ready")
    ap.add_argument("--service", default="evox/voxels")
    ap.add_argument("--defaults", action="store_true",
                    help="create the service first with iceoryx2's default settings, not evox's")
    args = ap.parse_args()
    n = node("evox_test_sub")
    if args.defaults:
        svc = (n.service_builder(iox2.ServiceName.new(args.service))
               .publish_subscribe(VoxelFrame32).open_or_create())
    else:
        svc = voxels_service(n, args.service)
    sub = svc.subscriber_builder().create()
    if args.ready:
        open(args.ready, "w").close()
    deadline = time.monotonic() + args.timeout
    seen = 0
    try:
        while seen < args.count:
            sample = sub.receive()
            if sample is None:
                if time.monotonic() > deadline:
                    print(json.dumps({"timeout": True, "received": seen}), flush=True)
                    return 2
                time.sleep(0.0002)
                continue
            t = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            f = sample.payload().contents
            occ = np.frombuffer(bytes(f.occupancy), dtype=np.uint8)
            prob = np.ctypeslib.as_array(f.probability).copy()
            rec = {"seq": f.seq, "scan_start_ns": f.scan_start_ns, "scan_end_ns": f.scan_end_ns,
                   "size": list(f.size), "threshold": f.threshold, "occupied": int(occ.sum()),
                   "occupancy_sha256": hashlib.sha256(occ.tobytes()).hexdigest(),
                   "probability_sum": float(prob.sum(dtype=np.float64)),
                   "occupied_at_threshold": int((prob >= np.float32(f.threshold)).sum()),
                   "recv_mono_ns": t}
            del f
            sample.delete()
            print(json.dumps(rec), flush=True)
            seen += 1
    finally:
        sub.delete()
    return 0


if __name__ == "__main__":
    sys.exit(main())
