#!/usr/bin/env python3
"""Publish the event packets of an MCAP recording (read with the Python mcap + mcap-ros2 readers)
on the iceoryx2 service evox/events, as a camera driver process would: a slice of the packet's
bytes with an evox::EventPacketHeader user header. An independent peer of evox's Rust subscriber.

Usage: iox_pub.py FILE.mcap [FILE.mcap ...] [--wait-subscriber S] [--rate R] [--service evox/events]
                  [--kill-self-after N] [--until S] [--ready FILE]
Several files are sent one after another as one stream: seq keeps counting up across them (so a
second file of another sensor size is a size change mid-stream, not a restart).
Prints {"sent": n} on success. With --kill-self-after N it prints {"sent": N} after the N-th packet
and then SIGKILLs itself (no clean-up: what a crashed driver leaves behind). With --until S it sends
only the packets of each file's first S seconds of log time. FILE is touched when
the subscriber is connected, just before the first packet.
"""
import argparse
import ctypes
import json
import os
import signal
import sys
import time

import iceoryx2 as iox2
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from iox_common import ENCODING_EVT3, ENCODING_MONO, events_service, node


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mcap", nargs="+")
    ap.add_argument("--wait-subscriber", type=float, default=20.0)
    ap.add_argument("--service", default="evox/events")
    ap.add_argument("--rate", type=float, default=0.0, help="x recorded time; 0 = as fast as the buffer allows")
    ap.add_argument("--kill-self-after", type=int, default=0)
    ap.add_argument("--until", type=float, default=0.0, help="seconds of log time per file; 0 = all")
    ap.add_argument("--ready")
    args = ap.parse_args()
    n = node("evox_test_pub")
    svc = events_service(n, args.service)
    pub = (svc.publisher_builder().initial_max_slice_len(64 * 1024)
           .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo).create())
    deadline = time.monotonic() + args.wait_subscriber
    while svc.dynamic_config.number_of_subscribers == 0:
        if time.monotonic() > deadline:
            print("no subscriber", file=sys.stderr)
            return 2
        time.sleep(0.02)
    pub.update_connections()
    if args.ready:
        open(args.ready, "w").close()
    sent, seq = 0, 0
    for path in args.mcap:
        t0, first = time.monotonic(), None  # each file is paced from its own start
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, channel, message, p in reader.iter_decoded_messages():
                if schema.name != "event_camera_msgs/msg/EventPacket":
                    continue
                data = bytes(p.events)
                first = first if first is not None else message.log_time
                if args.until > 0 and message.log_time - first >= args.until * 1e9:
                    break
                if args.rate > 0:
                    delay = t0 + (message.log_time - first) / 1e9 / args.rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                seq = p.seq if len(args.mcap) == 1 else seq + 1
                s = pub.loan_slice_uninit(len(data))
                h = s.user_header().contents
                h.encoding = {"evt3": ENCODING_EVT3, "mono": ENCODING_MONO}[p.encoding]
                h.width, h.height, h.flags = p.width, p.height, int(p.is_bigendian)
                h.time_base, h.seq = p.time_base, seq
                ctypes.memmove(s.payload().as_ptr(), data, len(data))
                s.assume_init().send()
                sent += 1
                if sent == args.kill_self_after:
                    print(json.dumps({"sent": sent}), flush=True)
                    os.kill(os.getpid(), signal.SIGKILL)
                if args.rate == 0 and sent % 256 == 0:
                    time.sleep(0.002)  # let the subscriber drain its 1024-sample buffer
    time.sleep(0.2)
    pub.delete()
    print(json.dumps({"sent": sent}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
