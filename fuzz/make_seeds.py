"""Writes the seed corpus of every fuzz target into fuzz/corpus/<target>/seed-* (run from the
repository root with the test venv: .venv/bin/python fuzz/make_seeds.py; tests/setup.sh makes
the venv and fetches target/testdata). Seeds stay small: libFuzzer mutates them, and the whole
committed corpus stays under 5 MB."""

import io
import pathlib
import struct

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "fuzz" / "corpus"


def header_end(data: bytes) -> int:
    """Where a RAW file's words start: after the last line that begins with `%`."""
    pos = 0
    while data[pos:pos + 1] == b"%":
        pos = data.index(b"\n", pos) + 1
    return pos


def seed(target: str, name: str, data: bytes) -> None:
    d = OUT / target
    d.mkdir(parents=True, exist_ok=True)
    (d / f"seed-{name}").write_bytes(data)


def messages(path: pathlib.Path):
    with open(path, "rb") as f:
        r = make_reader(f)
        for schema, channel, message in r.iter_messages():
            yield schema, channel, message


def small_mcap(path: pathlib.Path, keep: int, compression: CompressionType) -> bytes:
    buf = io.BytesIO()
    w = Writer(buf, compression=compression, chunk_size=64 * 1024)
    w.start(profile="ros2", library="evox fuzz seeds")
    schemas, channels, kept = {}, {}, {}
    for schema, channel, message in messages(path):
        if kept.get(channel.topic, 0) >= keep:
            continue
        if schema.name not in schemas:
            schemas[schema.name] = w.register_schema(schema.name, schema.encoding, schema.data)
        if channel.topic not in channels:
            channels[channel.topic] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.name])
        w.add_message(channels[channel.topic], message.log_time, message.data, message.publish_time, message.sequence)
        kept[channel.topic] = kept.get(channel.topic, 0) + 1
    w.finish()
    return buf.getvalue()


def cdr_seeds() -> None:
    packets, grids = 0, 0
    for schema, _, message in messages(ROOT / "recordings" / "default.mcap"):
        if schema.name.endswith("EventPacket") and packets < 3 and len(message.data) < 16 * 1024:
            seed("cdr", f"event-packet-{packets}", message.data)
            packets += 1
        elif schema.name.endswith("VoxelGrid") and grids < 1:
            seed("cdr", "voxel-grid", message.data)
            grids += 1
    # dvs_msgs/EventArray: header (stamp, frame_id), height, width, events {x, y, ts, polarity}.
    frame = b"camera\0"
    body = struct.pack("<iI", 1, 0) + struct.pack("<I", len(frame)) + frame
    body += b"\0" * (-len(body) % 4) + struct.pack("<III", 260, 346, 3)
    for i, (x, y, p) in enumerate([(1, 2, 1), (345, 259, 0), (10, 20, 1)]):
        body += struct.pack("<HH", x, y) + struct.pack("<iI", 1, 1000 * i) + bytes([p])
        body += b"\0" * (-len(body) % 4)
    seed("cdr", "dvs-event-array", b"\0\1\0\0" + body)


def codec_seeds() -> None:
    evt3 = (ROOT / "target" / "testdata" / "evt3.raw").read_bytes()
    words = evt3[header_end(evt3):]
    # setting: encoding, width (u16), height (u16), time base, two cut points
    seed("codec", "evt3-evk4", bytes([0]) + struct.pack("<HH", 1279, 719) + bytes([0, 80, 200]) + words[:8192])
    rng = np.random.default_rng(1)
    mono = b"".join(struct.pack("<Q", (int(p) << 63) | (int(y) << 48) | (int(x) << 32) | int(t)) for x, y, p, t in zip(rng.integers(0, 640, 200), rng.integers(0, 480, 200), rng.integers(0, 2, 200), np.sort(rng.integers(0, 5_000_000, 200))))
    seed("codec", "mono", bytes([1]) + struct.pack("<HH", 639, 479) + bytes([7, 30, 90]) + mono)
    libcaer = b"".join(struct.pack("<Ii", (int(x) << 17) | (int(y) << 2) | (int(p) << 1) | 1, int(t)) for x, y, p, t in zip(rng.integers(0, 346, 100), rng.integers(0, 260, 100), rng.integers(0, 2, 100), np.sort(rng.integers(0, 20_000, 100))))
    seed("codec", "libcaer", bytes([2]) + struct.pack("<HH", 345, 259) + bytes([3, 0, 0]) + libcaer)
    evt2 = (ROOT / "target" / "testdata" / "evt2.raw").read_bytes()
    seed("codec", "evt20", bytes([4]) + struct.pack("<HH", 639, 479) + bytes([0, 60, 180]) + evt2[header_end(evt2):][:8192])
    cmp = struct.pack("<8H", 0x0001, 0x1005, 0x2010, 0x3020, 0x3821, 0x4030, 0x50FF, 0x1FFF)
    seed("codec", "libcaer-cmp", bytes([3]) + struct.pack("<HH", 345, 259) + bytes([3, 0, 0]) + cmp)


def npz_seeds() -> None:
    ev = np.array([[0.0, 1, 2, 1], [0.001, 3, 4, -1], [0.4, 100, 50, 1]], dtype=np.float64)
    for name, arrays in [("events", {"arr_0": ev}), ("voxels-bool", {"arr_0": np.zeros((32, 32, 32), dtype=bool)}), ("voxels-f32", {"arr_0": np.ones((32, 32, 32), dtype=np.float32)})]:
        for compressed in (False, True):
            buf = io.BytesIO()
            (np.savez_compressed if compressed else np.savez)(buf, **arrays)
            seed("npz", f"{name}{'-compressed' if compressed else ''}", buf.getvalue())


def mesh_seeds() -> None:
    # first byte: 0 obj, 1 stl, 2 ply, 3 off
    obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    seed("mesh", "tetra-obj", bytes([0]) + obj)
    tri = [((0, 0, 0), (1, 0, 0), (0, 1, 0)), ((0, 0, 0), (1, 0, 0), (0, 0, 1)), ((0, 0, 0), (0, 1, 0), (0, 0, 1)), ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
    stl = b"\0" * 80 + struct.pack("<I", len(tri)) + b"".join(struct.pack("<12fH", 0, 0, 0, *a, *b, *c, 0) for a, b, c in tri)
    seed("mesh", "tetra-stl", bytes([1]) + stl)
    ply = b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n"
    seed("mesh", "tetra-ply", bytes([2]) + ply)
    off = b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n"
    seed("mesh", "tetra-off", bytes([3]) + off)
    seed("mesh", "airplane-ply", bytes([2]) + (ROOT / "target" / "testdata" / "meshes" / "airplane.ply").read_bytes())


def raw_seeds() -> None:
    for name in ("evt3", "evt2"):
        data = (ROOT / "target" / "testdata" / f"{name}.raw").read_bytes()
        end = header_end(data)
        seed("raw", f"{name}-header-and-words", struct.pack("<H", 1000) + data[: end + 16384])


def bag_seeds() -> None:
    # first byte: even, the rest is metadata.yaml; odd, the rest is the .db3 under a fixed metadata.yaml
    import subprocess, sys, tempfile
    with tempfile.TemporaryDirectory() as tmp:
        small = pathlib.Path(tmp) / "small.mcap"
        small.write_bytes(small_mcap(ROOT / "recordings" / "default.mcap", 4, CompressionType.NONE))
        bag = pathlib.Path(tmp) / "bag"
        subprocess.run([sys.executable, ROOT / "tests" / "py" / "bag_write.py", small, bag, "--storage", "sqlite3"], check=True)
        seed("bag", "rosbags-metadata", bytes([0]) + (bag / "metadata.yaml").read_bytes())
        seed("bag", "rosbags-db3", bytes([1]) + next(bag.glob("*.db3")).read_bytes())


def events_seeds() -> None:
    # first byte: 0 AEDAT4, 1 RAW, 2 MCAP
    for name in ("davis346", "dvxplorer"):
        seed("events", f"{name}-aedat4-head", bytes([0]) + (ROOT / "target" / "testdata" / f"{name}.aedat4").read_bytes()[:49152])
    for name in ("evt3", "evt2"):
        data = (ROOT / "target" / "testdata" / f"{name}.raw").read_bytes()
        seed("events", f"{name}-raw-head", bytes([1]) + data[: header_end(data) + 16384])
    seed("events", "default-4-mcap", bytes([2]) + small_mcap(ROOT / "recordings" / "default.mcap", 4, CompressionType.NONE))


if __name__ == "__main__":
    for rec, keep, comp, name in [("default", 4, CompressionType.NONE, "default-4"), ("default", 60, CompressionType.ZSTD, "default-60-zstd"), ("car", 6, CompressionType.LZ4, "car-6-lz4")]:
        seed("mcap", name, small_mcap(ROOT / "recordings" / f"{rec}.mcap", keep, comp))
    cdr_seeds()
    codec_seeds()
    npz_seeds()
    mesh_seeds()
    raw_seeds()
    bag_seeds()
    events_seeds()
