#!/usr/bin/env python3
"""Read an MCAP file with the official Python `mcap` reader and decode EVERY message with
`mcap_ros2.decoder.DecoderFactory` (ros2msg schemas, CDR payloads).

Usage: read_mcap.py FILE.mcap

Prints one JSON object:
  {"profile": .., "library": ..,
   "topics":   {topic: {"schema": name, "count": n}},
   "messages": total, "roundtrip_checked": n,
   "first":    {topic: summary of the first decoded message},
   "grids":    {topic: [[scan_seq, sha256 of occupancy], ...]} for every VoxelGrid}
where the summary is
  - event_camera_msgs/msg/EventPacket (fields height, width, seq, time_base, encoding, events):
    those fields + "events_len" (+ "stamp_ns", "frame_id" when there is a std_msgs/Header);
  - sensor_msgs/msg/Image: height, width, encoding, step, "data_len", "data_f32_sum" (sum of
    data read as float32 — little/big endian per is_bigendian — accumulated in float64, for
    32FC* encodings; null otherwise) (+ stamp_ns, frame_id);
  - evox_msgs/msg/VoxelGrid: size_x/y/z, threshold, model, "occupancy_len", "occupied" (sum),
    "probability_len", "occupied_at_threshold" (probabilities >= threshold, recomputed here);
  - sensor_msgs/msg/PointCloud2: width, height, point_step, field names/offsets/datatypes,
    "points" (count from data), "min"/"max" of x, y, z (decoded with numpy);
  - visualization_msgs/msg/MarkerArray: per marker type, action, ns, "points", "colors", scale,
    "colors_in_range" (every r, g, b, a in [0, 1]) (+ stamp_ns, frame_id of the first marker);
  - tf2_msgs/msg/TFMessage: "transforms": [parent, child, translation, rotation (x, y, z, w)];
  - anything else: {"fields": [field names]}.
Exits non-zero (message on stderr) on any error: unreadable file, bad chunk CRC, missing
decoder / schema, schema that does not parse, CDR payload that does not decode or does not
re-encode to the same bytes (catches truncated / trailing data, see RoundTrip), or a message
count that disagrees with the summary's Statistics record.
"""

import hashlib
import json
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
# Public-API gap: mcap_ros2's CdrReader does not bounds-check uint8[] reads, so a payload
# truncated inside its last uint8[] field (EventPacket.events, Image.data) decodes silently.
# We therefore re-encode every decoded message with mcap_ros2's own encoder (the one
# mcap_ros2.writer uses) and require the same bytes.
from mcap_ros2._dynamic import serialize_dynamic

EVENT_PACKET_FIELDS = ("height", "width", "seq", "time_base", "encoding", "events")
IMAGE_FIELDS = ("height", "width", "encoding", "step", "data")


def fields_of(msg) -> list[str]:
    return list(getattr(msg, "__slots__", []))


def header_summary(msg) -> dict:
    header = getattr(msg, "header", None)
    if header is None or not hasattr(header, "stamp"):
        return {}
    stamp = header.stamp
    return {"stamp_ns": int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
            "frame_id": header.frame_id}


def summarise(schema_name: str, msg) -> dict:
    names = set(fields_of(msg))
    if set(EVENT_PACKET_FIELDS) <= names:
        out = {k: getattr(msg, k) for k in EVENT_PACKET_FIELDS[:-1]}
        out["events_len"] = len(msg.events)
        out.update(header_summary(msg))
        return out
    if schema_name == "sensor_msgs/msg/Image" or set(IMAGE_FIELDS) <= names:
        data = bytes(msg.data)
        f32_sum = None
        if str(msg.encoding).upper().startswith("32F"):
            if len(data) % 4:
                raise ValueError(f"32F image data length {len(data)} is not a multiple of 4")
            dtype = ">f4" if getattr(msg, "is_bigendian", 0) else "<f4"
            f32_sum = float(np.frombuffer(data, dtype=dtype).sum(dtype=np.float64))
        out = {"height": msg.height, "width": msg.width, "encoding": msg.encoding,
               "step": msg.step, "data_len": len(data), "data_f32_sum": f32_sum}
        out.update(header_summary(msg))
        return out
    if schema_name == "evox_msgs/msg/VoxelGrid":
        occ = np.frombuffer(bytes(msg.occupancy), dtype=np.uint8)
        prob = np.asarray(msg.probability, dtype=np.float32)
        out = {"size_x": msg.size_x, "size_y": msg.size_y, "size_z": msg.size_z,
               "threshold": float(msg.threshold), "model": msg.model,
               "occupancy_len": int(occ.size), "occupied": int(occ.sum()),
               "probability_len": int(prob.size),
               "occupied_at_threshold": int((prob >= np.float32(msg.threshold)).sum())}
        out.update(header_summary(msg))
        return out
    if schema_name == "sensor_msgs/msg/PointCloud2":
        data = bytes(msg.data)
        pts = np.frombuffer(data, dtype="<f4").reshape(-1, msg.point_step // 4)[:, :3]
        out = {"width": msg.width, "height": msg.height, "point_step": msg.point_step,
               "fields": [[f.name, f.offset, f.datatype, f.count] for f in msg.fields],
               "points": int(pts.shape[0]),
               "min": pts.min(axis=0).tolist() if len(pts) else None,
               "max": pts.max(axis=0).tolist() if len(pts) else None}
        out.update(header_summary(msg))
        return out
    if schema_name == "visualization_msgs/msg/MarkerArray":
        markers = [{"type": m.type, "action": m.action, "ns": m.ns, "points": len(m.points),
                    "colors": len(m.colors), "scale": [m.scale.x, m.scale.y, m.scale.z],
                    "colors_in_range": all(0.0 <= v <= 1.0 for c in m.colors for v in (c.r, c.g, c.b, c.a))}
                   for m in msg.markers]
        out = {"markers": markers}
        if msg.markers:
            out.update(header_summary(msg.markers[0]))
        return out
    if schema_name == "tf2_msgs/msg/TFMessage":
        return {"transforms": [[t.header.frame_id, t.child_frame_id,
                                [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z],
                                [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]]
                               for t in msg.transforms]}
    return {"fields": fields_of(msg)}


class RoundTrip:
    """Checks that re-encoding a decoded message reproduces its CDR payload exactly
    (encapsulation kind bytes and body; options bytes and up to 3 trailing zero pad
    bytes may differ). Big-endian payloads are not compared (the encoder writes LE)."""

    def __init__(self) -> None:
        self.encoders: dict[int, object] = {}
        self.checked = 0

    def check(self, schema, channel, message, decoded) -> None:
        data = bytes(message.data)
        if len(data) < 4 or not (data[1] & 1):
            return
        encoder = self.encoders.get(schema.id)
        if encoder is None:
            encoder = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
            self.encoders[schema.id] = encoder
        again = encoder(decoded)
        a, b = data[4:], again[4:]
        n = min(len(a), len(b))
        same = (data[:2] == again[:2] and a[:n] == b[:n] and len(a) - n < 4
                and len(b) - n < 4 and not any(a[n:]) and not any(b[n:]))
        if not same:
            raise ValueError(
                f"topic {channel.topic} message seq={message.sequence} "
                f"log_time={message.log_time}: CDR payload ({len(data)} bytes) does not "
                f"match its re-encoding ({len(again)} bytes): truncated, trailing or "
                f"malformed data")
        self.checked += 1


def read(path: str) -> dict:
    topics: dict[str, dict] = {}
    first: dict[str, dict] = {}
    grids: dict[str, list] = {}
    total = 0
    roundtrip = RoundTrip()
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            schema_name = schema.name if schema is not None else None
            entry = topics.setdefault(channel.topic, {"schema": schema_name, "count": 0})
            if entry["schema"] != schema_name:
                raise ValueError(f"topic {channel.topic}: schema changes "
                                 f"{entry['schema']} -> {schema_name}")
            entry["count"] += 1
            roundtrip.check(schema, channel, message, decoded)
            total += 1
            if schema_name == "evox_msgs/msg/VoxelGrid":
                occ = bytes(decoded.occupancy)
                grids.setdefault(channel.topic, []).append([decoded.scan_seq, hashlib.sha256(occ).hexdigest()])
            if channel.topic not in first:
                first[channel.topic] = summarise(schema_name or "", decoded)
        summary = reader.get_summary()
    if summary is not None and summary.statistics is not None:
        if summary.statistics.message_count != total:
            raise ValueError(f"decoded {total} messages but Statistics says "
                             f"{summary.statistics.message_count}")
    return {"profile": header.profile, "library": header.library,
            "topics": topics, "messages": total, "roundtrip_checked": roundtrip.checked,
            "first": first, "grids": grids}


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: read_mcap.py FILE.mcap", file=sys.stderr)
        return 2
    try:
        result = read(sys.argv[1])
    except Exception as error:  # noqa: BLE001 - any failure must be a non-zero exit
        print(f"read_mcap.py: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    print(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
