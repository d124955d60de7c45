#!/usr/bin/env python3
"""Write a rosbag2 directory with the `rosbags` library (an independent rosbag2 writer) from the
messages of an MCAP recording, as `ros2 bag record` would have stored them.

Usage: bag_write.py IN.mcap OUT_DIR --storage mcap|sqlite3

Every message keeps its topic, type, log time and CDR bytes; each connection gets the message
definition from the MCAP's schema. Prints one JSON line: {"messages": N, "topics": {topic: type}}.
"""

import argparse
import json

from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("input")
    parser.add_argument("output")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), required=True)
    args = parser.parse_args()
    plugin = StoragePlugin.MCAP if args.storage == "mcap" else StoragePlugin.SQLITE3
    connections, topics, count = {}, {}, 0
    with open(args.input, "rb") as f, Writer(args.output, version=9, storage_plugin=plugin) as bag:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.id not in connections:
                connections[channel.id] = bag.add_connection(
                    channel.topic, schema.name, msgdef=schema.data.decode(), rihs01="RIHS01_" + "0" * 64)
                topics[channel.topic] = schema.name
            bag.write(connections[channel.id], message.log_time, message.data)
            count += 1
    print(json.dumps({"messages": count, "topics": topics}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
