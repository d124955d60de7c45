"""Real objects for models/generalisation.sh that evox's families do not make: two tables, an open
shelf, a duck, a mug and a teddy bear from pybullet's data (pybullet_data, in its wheel).

    python3 models/eval_meshes.py WHEEL_DIR OUT_DIR

WHEEL_DIR holds the pinned pybullet wheel (`pip download pybullet==3.2.7 --no-deps --only-binary
:all:`); every member read is checked against its size and sha256. The two tables are URDFs of
boxes (pybullet_data's table.obj is a unit cube, scaled per part): each becomes one OBJ of its boxes,
the legs cut where the top begins so no two boxes overlap (ground truth fills closed surfaces).
"""
import glob
import hashlib
import os
import sys
import xml.etree.ElementTree as ET
import zipfile

WHEEL = "pybullet-3.2.7-*.whl"
# member, file written, size, sha256
MEMBERS = [
    ("pybullet_data/table/table.urdf", None, 1465, "64adb24b45e671a44f1b3f230e1826b9575c716cebecd638d8e13f0fd9c01dc2"),
    ("pybullet_data/table_square/table_square.urdf", None, 1515, "886dfc61ceb4d76456f24d82ec3892ffcc6e00cd9bdb4555e2a368543fc864dd"),
    ("pybullet_data/table/table.obj", None, 841, "bed08f447d185741d3b2787a251562a2ecd6ba2838c08a9bfd2383fa1a495df8"),
    ("pybullet_data/kiva_shelf/meshes/pod_lowres.stl", "kiva_shelf.stl", 509284, "c3f794bedb948d35b041aa11a8403af0967662e2c83898620578666020dbb1aa"),
    ("pybullet_data/duck.obj", "duck.obj", 233442, "354cf4615905e4aabb66a8525b41bf271a506dc1bf94ecc2e4abcea48eb0e4bb"),
    ("pybullet_data/objects/mug.obj", "mug.obj", 40563, "6f87a33f3838230102db3b987020194cc0ee833366a9d63cfaa82130d7d57b00"),
    ("pybullet_data/teddy2_VHACD_CHs.obj", "teddy.obj", 72316, "f1aa961b002b84dd90c69f4caa91e52f23e0a33e8a17ba227857024d097c808a"),
]
TABLES = [("pybullet_data/table/table.urdf", "table_low.obj"), ("pybullet_data/table_square/table_square.urdf", "table_square.obj")]


def read(z, member, size, sha):
    data = z.read(member)
    if len(data) != size or hashlib.sha256(data).hexdigest() != sha:
        sys.exit(f"{member}: size/sha256 mismatch ({len(data)} bytes, {hashlib.sha256(data).hexdigest()})")
    return data


def boxes(urdf):
    """(centre, size) of every visual of the URDF: boxes, or the unit cube mesh scaled."""
    out = []
    for v in ET.fromstring(urdf).iter("visual"):
        origin = v.find("origin")
        if origin is not None and any(float(a) != 0 for a in origin.get("rpy", "0 0 0").split()):
            sys.exit("a rotated part: not a box this script composes")
        xyz = [float(a) for a in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        geom = v.find("geometry")
        box, mesh = geom.find("box"), geom.find("mesh")
        if box is not None:
            size = [float(a) for a in box.get("size").split()]
        elif mesh is not None and mesh.get("filename") == "table.obj":
            size = [float(a) for a in mesh.get("scale", "1 1 1").split()]
        else:
            sys.exit(f"a part of another shape: {ET.tostring(geom)[:80]}")
        out.append((xyz, size))
    return out


def table_obj(parts):
    """One OBJ of the boxes; the highest is the top, and the others end where it begins."""
    top = max(parts, key=lambda p: p[0][2])
    top_z0 = top[0][2] - top[1][2] / 2
    lines, n = [], 0
    for c, s in parts:
        lo = [c[i] - s[i] / 2 for i in range(3)]
        hi = [c[i] + s[i] / 2 for i in range(3)]
        if (c, s) != top:
            hi[2] = min(hi[2], top_z0)
        for k in range(8):
            lines.append("v %.6f %.6f %.6f" % tuple(hi[i] if k >> i & 1 else lo[i] for i in range(3)))
        # Outward triangles of the cube whose corner k has bit i set for the high side of axis i.
        for q in [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]:
            a, b, c2, d = (n + 1 + i for i in q)
            lines += [f"f {a} {b} {c2}", f"f {a} {c2} {d}"]
        n += 8
    return "\n".join(lines) + "\n"


def main():
    wheel_dir, out = sys.argv[1:]
    os.makedirs(out, exist_ok=True)
    z = zipfile.ZipFile(glob.glob(os.path.join(wheel_dir, WHEEL))[0])
    data = {m: read(z, m, size, sha) for m, _, size, sha in MEMBERS}
    files = {name: data[m] for m, name, _, _ in MEMBERS if name}
    files.update({name: table_obj(boxes(data[urdf])).encode() for urdf, name in TABLES})
    for name, blob in files.items():
        with open(os.path.join(out, name + ".partial"), "wb") as f:
            f.write(blob)
        os.replace(os.path.join(out, name + ".partial"), os.path.join(out, name))
        print(f"{out}/{name}: {len(blob)} bytes")


if __name__ == "__main__":
    main()
