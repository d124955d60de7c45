#!/usr/bin/env python3
"""Publish the EventPackets of an MCAP recording (read with the Python mcap + mcap-ros2 readers)
on rt/event_camera/events with Eclipse Cyclone DDS, loopback only, as a camera driver would.

Usage: cyclone_pub.py FILE.mcap --domain D [--rate R] [--start-delay S] [--kill-self-after N]
Prints {"sent": n}. With --kill-self-after N it prints {"sent": N} once the N-th packet has had a
second to be delivered, and then dies by SIGKILL (a driver that crashes mid-stream).
"""
import argparse
import json
import os
import signal
import sys
import time

from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from pacing import Pacer

from ros_types import EventPacket, Header, driver_qos, ns_to_time, participant, ros_qos, ros_topic


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mcap")
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--start-delay", type=float, default=2.0)
    ap.add_argument("--kill-self-after", type=int, default=0)
    ap.add_argument("--qos", choices=["reliable", "driver"], default="reliable",
                    help="reliable keep-last 1000, or the drivers' best effort keep-last 1000")
    args = ap.parse_args()
    _d, dp = participant(args.domain)
    qos = ros_qos(1000) if args.qos == "reliable" else driver_qos(1000)  # metavision_driver's send_queue_size
    w = DataWriter(dp, Topic(dp, ros_topic("/event_camera/events"), EventPacket, qos=qos), qos=qos)
    time.sleep(args.start_delay)  # discovery
    sent, pacer = 0, Pacer(args.rate)
    with open(args.mcap, "rb") as f:
        for schema, channel, message, p in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if schema.name != "event_camera_msgs/msg/EventPacket":
                continue
            pacer.wait(message.log_time)
            w.write(EventPacket(header=Header(stamp=ns_to_time(p.header.stamp.sec * 10**9 + p.header.stamp.nanosec), frame_id=p.header.frame_id),
                                height=p.height, width=p.width, seq=p.seq, time_base=p.time_base,
                                encoding=p.encoding, is_bigendian=p.is_bigendian, events=bytes(p.events)))
            sent += 1
            if sent == args.kill_self_after:
                time.sleep(1.0)  # what was written is on the wire: the crash loses no written packet
                print(json.dumps({"sent": sent}), flush=True)
                os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(1.0)  # let the reliable writer deliver its last samples
    print(json.dumps({"sent": sent}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
