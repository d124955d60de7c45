"""Per-sample IoU of an eval report against the rig each sample was simulated with."""
import json, sys, os, math
from mcap.reader import make_reader
report, root = sys.argv[1], sys.argv[2]
r = json.load(open(report))
rows = []
for s in r["per_sample"]:
    path = os.path.join(root, s["sample"], "scan.mcap")
    with open(path, "rb") as f:
        meta = next(m.metadata for m in make_reader(f).iter_metadata() if m.name == "evox.simulation")
    h = float(meta["height"]); fov = float(meta["fov_deg"]); d = float(meta["distance"])
    coverage = 1.0 / (2.0 * d * math.tan(math.radians(fov) / 2.0))
    rows.append(dict(iou=s["iou"], cat=s["category"], rev=float(meta["revolution_s"]), el=float(meta["elevation_deg"]),
                     cov=coverage, px=coverage * h, fov=fov, shot=float(meta["shot_noise_hz"]), tex=meta["textured_background"] == "true",
                     off=math.hypot(*map(float, meta["offset"].split(",")))))
def by(key, edges):
    out = []
    for lo, hi in zip(edges, edges[1:]):
        xs = [x["iou"] for x in rows if lo <= x[key] < hi]
        out.append(f"{lo:g}-{hi:g}: {sum(xs)/len(xs):.3f} (n={len(xs)})" if xs else f"{lo:g}-{hi:g}: -")
    print(f"{key:5s}", " | ".join(out))
print(f"{len(rows)} samples, mean IoU {sum(x['iou'] for x in rows)/len(rows):.3f}")
by("rev", [0.2, 0.4, 0.7, 1.0, 1.5, 2.1])
by("el", [0, 15, 30, 45, 61])
by("cov", [0.1, 0.3, 0.5, 0.7, 1.0])
by("px", [0, 60, 100, 150, 250, 800])
by("fov", [29, 40, 50, 60, 76])
by("shot", [-1, 0.01, 1, 2.5, 5.1])
by("off", [0, 0.05, 0.1, 0.18, 0.26])
for t in (False, True):
    xs = [x["iou"] for x in rows if x["tex"] == t]
    print(f"textured background {t}: {sum(xs)/len(xs):.3f} (n={len(xs)})")
