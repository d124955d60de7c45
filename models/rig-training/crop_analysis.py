"""Object crop diagnostics: evox's ObjectBounds (numpy re-implementation) vs the true projected
bounds of the ground-truth voxels over the revolution, on a SynthEVox3D-layout set written with
--format both (events.npz for the events, scan.mcap for metadata and ground truth)."""
import sys, os, math, numpy as np
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
root = sys.argv[1]
def meta_gt(p):
    with open(p, "rb") as f:
        meta = next(m.metadata for m in make_reader(f).iter_metadata() if m.name == "evox.simulation")
    gt = next(m.ros_msg for m in read_ros2_messages(p) if m.channel.topic == "/evox/ground_truth")
    return meta, np.frombuffer(gt.occupancy, dtype=np.uint8).reshape(32, 32, 32)
def true_box(meta, occ):
    w, h = int(meta["width"]), int(meta["height"]); fov = math.radians(float(meta["fov_deg"])); d = float(meta["distance"])
    el = math.radians(float(meta["elevation_deg"])); az0 = math.radians(float(meta["azimuth_deg"])); roll = math.radians(float(meta["roll_deg"]))
    ox, oy = [float(v) * h for v in meta["offset"].split(",")]
    f = h / 2 / math.tan(fov / 2); cx, cy = w / 2 + ox, h / 2 + oy
    idx = np.argwhere(occ > 0); pts = (idx + 0.5) / 32 - 0.5  # x, y, z
    us, vs = [], []
    for az in az0 + np.linspace(0, 2 * math.pi, 72, endpoint=False):
        pos = np.array([d * math.cos(el) * math.sin(az), d * math.sin(el), d * math.cos(el) * math.cos(az)])
        fwd = -pos / np.linalg.norm(pos); right = np.cross(fwd, [0, 1, 0]); right /= np.linalg.norm(right); up = np.cross(right, fwd)
        s, c = math.sin(roll), math.cos(roll); right, up = c * right - s * up, s * right + c * up
        dv = pts - pos; z = dv @ fwd
        us.append(cx + f * (dv @ right) / z); vs.append(cy - f * (dv @ up) / z)
    us, vs = np.concatenate(us), np.concatenate(vs)
    return us.min(), us.max(), vs.min(), vs.max(), w, h
def windows(ev, rev_s, t0=None):
    t = ev[:, 0]; t0 = t.min() if t0 is None else t0
    win = rev_s / 100
    k = np.floor((t - t0) / win).astype(int)
    return [ev[k == i] for i in range(100)]
def cell_counts(wins, w, h):
    cell = max(min(w, h) // 64, 2); cols, rows = -(-w // cell), -(-h // cell)
    counts = np.zeros(rows * cols)
    for e in wins:
        if len(e) == 0: continue
        x, y = e[:, 1].astype(int), e[:, 2].astype(int)
        m = np.zeros((h + 2, w + 2), bool); m[y + 1, x + 1] = True
        nb = sum(np.roll(np.roll(m, dy, 0), dx, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dx, dy) != (0, 0))
        keep = m & (nb > 0)  # supported: a neighbour fired in the same window
        yy, xx = np.nonzero(keep[1:-1, 1:-1])
        np.add.at(counts, (yy // cell) * cols + xx // cell, 1)
    return counts.reshape(rows, cols), cell
def span(hist, tail=0.01):
    c = np.cumsum(hist); tot = c[-1]
    lo = np.searchsorted(c, tot * tail, side="right"); hi = np.searchsorted(c, math.ceil(tot * (1 - tail)))
    return lo, hi + 1
def evox_crop(counts, cell, w, h, margin=0.12, q=0.1, times=4.0):
    """frame::object's crop: (centre x, centre y, side), or None where it falls back."""
    flat = np.sort(counts.ravel()); floor = flat[int((len(flat) - 1) * q)]
    obj = counts > times * floor + 2
    rows, cols = counts.shape
    colh = np.zeros(w); rowh = np.zeros(h)
    for (cy, cx) in np.argwhere(obj):
        colh[min(cx * cell + cell // 2, w - 1)] += counts[cy, cx]; rowh[min(cy * cell + cell // 2, h - 1)] += counts[cy, cx]
    if colh.sum() == 0: return None
    half = cell / 2
    x0, x1 = span(colh); y0, y1 = span(rowh)
    x0, x1, y0, y1 = max(x0 - half, 0), min(x1 + half - 1, w), max(y0 - half, 0), min(y1 + half - 1, h)
    bw, bh = (x1 - x0) * (1 + 2 * margin), (y1 - y0) * (1 + 2 * margin)
    side = max(bw, bh, 16)
    return (x0 + x1) / 2, (y0 + y1) / 2, side
rows = [l.strip().split(",") for l in open(os.path.join(root, "data_split/tiny_data_split.csv"))][1:]
print("category textured shot_hz leak_hz revolution_s sensor | true side | crop side, side / true, centre error / true side")
for syn, mid, split in rows:
    d = os.path.join(root, syn, mid)
    meta, occ = meta_gt(os.path.join(d, "scan.mcap"))
    x0, x1, y0, y1, w, h = true_box(meta, occ)
    tside = max(x1 - x0, y1 - y0) * 1.24; tcx, tcy = (x0 + x1) / 2, (y0 + y1) / 2
    ev = np.load(os.path.join(d, "events.npz")); ev = ev[ev.files[0]]
    wins = windows(ev, float(meta["revolution_s"]))
    counts, cell = cell_counts(wins, w, h)
    c = evox_crop(counts, cell, w, h)
    fmt = lambda c: "  none" if c is None else f"{c[2]:6.0f} {c[2]/tside:5.2f} {math.hypot(c[0]-tcx,c[1]-tcy)/tside:5.2f}"
    print(f"{meta['category']:10s} {meta['textured_background'][0]} {float(meta['shot_noise_hz']):.1f} {float(meta['leak_hz']):.2f} {float(meta['revolution_s']):.2f} {w}x{h} | {tside:6.0f} | " + fmt(c), flush=True)
