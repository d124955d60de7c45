#!/usr/bin/env bash
# Fusion over revolutions, measured: one 4-revolution recording per category (seed 21, the noisy sensor by default;
# 256x256; `--appearance random`: rig and appearance drawn from the training ranges, or fixed: the
# previous rig), each run through MODEL with `fusion.turn_views` on (the default) and off, the
# period given. Prints per object the mean IoU of the 4 scans' grids and the IoU of the grid fused
# over all 4 (the last written), at the model's p*.
#   bash models/rig-training/fusion.sh MODEL DIR [random|fixed]
set -euo pipefail
cd "$(dirname "$0")/../.."
MODEL=$1 DIR=$2 APPEARANCE=${3:-random}
EVOX=${EVOX:-target/release/evox}
mkdir -p "$DIR"
printf '[fusion]\nturn_views = false\n' > "$DIR/plain.toml"
for c in airplane bench cabinet car chair display lamp speaker rifle sofa table telephone watercraft; do
    [ -f "$DIR/$c.mcap" ] || "$EVOX" simulate --category "$c" --seed 21 --size 256 --revolutions 4 --appearance "$APPEARANCE" --out "$DIR/$c.mcap" 2> /dev/null
    rev=$("$EVOX" info "$DIR/$c.mcap" | grep -o 'revolution_s=[0-9.]*' | cut -d= -f2)
    "$EVOX" run --input "$DIR/$c.mcap" --model "$MODEL" --revolution-s "$rev" --output "$DIR/turned_$c.mcap" > /dev/null 2>&1
    "$EVOX" run --input "$DIR/$c.mcap" --model "$MODEL" --revolution-s "$rev" --config "$DIR/plain.toml" --output "$DIR/plain_$c.mcap" > /dev/null 2>&1
done
"${PYTHON:-.venv/bin/python}" - "$MODEL" "$DIR" <<'PY'
import os, sys, tomllib
import numpy as np
from mcap_ros2.reader import read_ros2_messages
model, d = sys.argv[1:]
p = tomllib.load(open(os.path.join(model, "model.toml"), "rb"))["threshold"]["miou"]
cats = "airplane bench cabinet car chair display lamp speaker rifle sofa table telephone watercraft".split()
def iou(prob, gt):
    b = prob >= p
    return (b & gt).sum() / max((b | gt).sum(), 1)
def grids(path):
    scans, fused = [], []
    for m in read_ros2_messages(path):
        if m.channel.topic == "/evox/voxels":
            scans.append(np.array(m.ros_msg.probability, dtype=np.float32))
        elif m.channel.topic == "/evox/voxels/fused":
            fused.append(np.array(m.ros_msg.probability, dtype=np.float32))
    return scans, fused
print(f"p* {p}")
print("| object | per scan, plain | fused 4, plain | per scan, turned views | fused 4, turned views |")
print("|---|---:|---:|---:|---:|")
rows = []
for c in cats:
    gt = next(np.frombuffer(m.ros_msg.occupancy, dtype=np.uint8) > 0 for m in read_ros2_messages(os.path.join(d, f"{c}.mcap")) if m.channel.topic == "/evox/ground_truth")
    row = []
    for mode in ("plain", "turned"):
        scans, fused = grids(os.path.join(d, f"{mode}_{c}.mcap"))
        assert len(scans) == 4 and len(fused) == 4, (c, mode, len(scans), len(fused))
        row += [np.mean([iou(s, gt) for s in scans]), iou(fused[-1], gt)]
    rows.append(row)
    print(f"| {c} | " + " | ".join(f"{v:.3f}" for v in row) + " |")
m = np.mean(rows, axis=0)
print(f"| **mean** | **{m[0]:.3f}** | **{m[1]:.3f}** ({m[1]-m[0]:+.3f}) | **{m[2]:.3f}** | **{m[3]:.3f}** ({m[3]-m[2]:+.3f}) |")
PY
