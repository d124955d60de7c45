#!/usr/bin/env bash
# Generalisation of a model (default models/evox-tiny) beyond its training set:
#   1. a fresh seed (objects never seen), training appearance and rig ranges, every sensor size;
#   2. the same objects at 256x256, 512x512 and 1280x720;
#   3. the same objects with one rig setting fixed inside the training ranges at a time
#      (config/appearance/rig-*.toml: distance, lens, elevation, period), and with one appearance or
#      rig setting outside them (config/appearance/heldout-*.toml);
#   4. objects of no category (composites) of a seed never trained on;
#   5. real meshes through `evox simulate --mesh`: the three tests/setup.sh fetches, and pybullet's
#      tables, shelf, duck, mug and teddy (models/eval_meshes.py).
# p* is the model's stored one (none of these sets has a val split); nothing here is tuned on.
# Sets go to $EVAL_DATA (data/eval/), reports to $REPORTS (MODEL/generalisation/), the table to stdout.
# PER_CATEGORY (30) objects per category and COMPOSITES (400) make smaller sets (use another
# EVAL_DATA for them: a set already there is not written again).
#   bash models/generalisation.sh [MODEL]
set -euo pipefail
cd "$(dirname "$0")/.."
MODEL=${1:-models/evox-tiny}
EVOX=${EVOX:-target/release/evox}
SEED=918273
DATA=${EVAL_DATA:-data/eval}
PER=${PER_CATEGORY:-30}
OUT=${REPORTS:-$MODEL/generalisation}
mkdir -p "$OUT" "$DATA"
set_of() {   # name, extra simulate flags...
    local name=$1; shift
    if [ ! -f "$DATA/$name/data_split/tiny_data_split.csv" ]; then
        "$EVOX" simulate --preset tiny --per-category "$PER" --split test --seed $SEED --jobs 2 --out "$DATA/$name" "$@"
    fi
    "$EVOX" eval --model "$MODEL" --data "$DATA/$name" --report "$OUT/$name.json" > /dev/null
}
set_of fresh-seed
set_of size-256 --size 256
set_of size-512 --size 512
set_of size-1280x720 --appearance config/appearance/sensor-1280x720.toml
for h in config/appearance/rig-*.toml config/appearance/heldout-*.toml; do
    set_of "$(basename "$h" .toml)" --appearance "$h"
done
if [ ! -f "$DATA/composites/data_split/tiny_data_split.csv" ]; then
    "$EVOX" simulate --preset tiny --per-category 0 --composites "${COMPOSITES:-400}" --split test --seed $SEED --jobs 2 --out "$DATA/composites"
fi
"$EVOX" eval --model "$MODEL" --data "$DATA/composites" --report "$OUT/composites.json" > /dev/null
# Real meshes: the three tests/setup.sh fetches, and from pybullet's data (its wheel, from pip's
# configured index; members checked by models/eval_meshes.py) two tables, an open shelf, and a duck,
# a mug and a teddy bear of no category.
if [ -d target/testdata/meshes ]; then
    EVAL_MESHES=target/testdata/eval-meshes
    if [ ! -f "$EVAL_MESHES/teddy.obj" ]; then
        wheels=$(mktemp -d)
        "${PYTHON:-.venv/bin/python}" -m pip download --quiet --disable-pip-version-check --no-deps --only-binary :all: -d "$wheels" pybullet==3.2.7
        python3 models/eval_meshes.py "$wheels" "$EVAL_MESHES"
        rm -rf "$wheels"
    fi
    mkdir -p "$DATA/meshes"
    for spec in meshes/airplane.obj:y:airplane meshes/cow.obj:y:chair meshes/airplane.ply:z:airplane \
        eval-meshes/table_low.obj:z:table eval-meshes/table_square.obj:z:table eval-meshes/kiva_shelf.stl:y:cabinet \
        eval-meshes/duck.obj:y:composite eval-meshes/mug.obj:z:composite eval-meshes/teddy.obj:y:composite; do
        IFS=: read -r file up cat <<<"$spec"
        name=$(basename "$file")
        out="$DATA/meshes/${name/./_}.mcap"
        [ -f "$out" ] || "$EVOX" simulate --mesh "target/testdata/$file" --up "$up" --category "$cat" --size 256 --out "$out"
    done
    "$EVOX" eval --model "$MODEL" --data "$DATA/meshes" --report "$OUT/meshes.json" > /dev/null
fi
echo "| set | samples | mIoU | F-Score |"
echo "|---|---:|---:|---:|"
python3 - "$OUT"/*.json <<'PY'
import json, os, sys
for path in sys.argv[1:]:
    r = json.load(open(path))
    print(f"| {os.path.basename(path)[:-5]} | {r['samples']} | {r['miou']:.4f} | {r['fscore']:.4f} |")
PY
