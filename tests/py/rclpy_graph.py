#!/usr/bin/env python3
"""What a ROS 2 Jazzy user sees with `ros2 node list`: a fresh rclpy node (rmw_fastrtps_cpp) spins
until every expected node is on the graph by name and namespace, or the timeout passes.

Usage (through tests/ros2/env): rclpy_graph.py --node NS/NAME [--node ...] [--timeout S]
Prints {"nodes": [[ns, name], ...], "missing": [...]}; exits 2 if any is missing.
"""
import argparse
import json
import sys
import time

import rclpy


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--node", action="append", required=True)
    ap.add_argument("--timeout", type=float, default=30.0)
    args = ap.parse_args()
    want = [tuple(n.rsplit("/", 1)) for n in args.node]
    want = [(ns or "/", name) for ns, name in want]
    rclpy.init()
    node = rclpy.create_node("evox_test_graph")
    seen, deadline = set(), time.monotonic() + args.timeout
    while True:
        rclpy.spin_once(node, timeout_sec=0.1)
        seen.update((ns, name) for name, ns in node.get_node_names_and_namespaces())
        missing = [w for w in want if w not in seen]
        if not missing or time.monotonic() > deadline:
            break
    print(json.dumps({"nodes": sorted(seen), "missing": missing}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 2 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
