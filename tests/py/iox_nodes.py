#!/usr/bin/env python3
"""List the iceoryx2 nodes of one process with the iceoryx2 Python bindings: what a user would run
to see whether a killed process left anything behind (a dead node keeps its shared-memory
resources until another node cleans it up).

Usage: iox_nodes.py --pid PID
Prints one JSON object: {"nodes": [{"state": "alive"|"dead"|..., "name": ..., "id": ...,
"ports": [...]}]} for the nodes whose details name that process id. "ports" are the ids of the
node's ports, from the port tags iceoryx2 keeps in the node's directory (NODES below, the default
config's root path); a port's shared memory under /dev/shm carries its id in the file name.
"""
import argparse
import json
import os
import sys

import iceoryx2 as iox2


NODES = "/tmp/iceoryx2/nodes"


def ports(node_id: str) -> list:
    try:
        names = os.listdir(os.path.join(NODES, node_id))
    except FileNotFoundError:
        return []
    return sorted(n[len("iox2_"):-len(".port_tag")] for n in names if n.startswith("iox2_") and n.endswith(".port_tag"))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pid", type=int, required=True)
    args = ap.parse_args()
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    found = []
    for state in iox2.Node.list(iox2.ServiceType.Ipc, iox2.config.default()):
        view = state[0]
        details = view.details
        if details is None or details.process_id != args.pid:
            continue
        node_id = str(view.id.value)
        found.append({"state": type(state).__name__.lower(), "name": details.name.as_str(), "id": node_id,
                      "ports": ports(node_id)})
    print(json.dumps({"nodes": found}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
