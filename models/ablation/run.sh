#!/usr/bin/env bash
# The paper's ablation on our Tiny split: every row trained with the same data and budget
# (config/train/ablation-*.toml), p* chosen on val, reported on test. Resumable: a row whose
# model.bpk exists is not retrained; an interrupted row continues from its checkpoint.
#   bash models/ablation/run.sh [DATA]            (DATA defaults to data/tiny)
# Two rows run at a time, one thread each (faster on 2 cores than one row on two threads: burn-flex
# keeps about 1.4 of 2 cores busy with one training run).
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA=${1:-data/tiny}
EVOX=${EVOX:-target/release/evox}
row() {
    local name=$1 dir=models/ablation/$1
    if [ ! -f "$dir/model.bpk" ]; then   # weights are not committed: a clean clone retrains every row
        RAYON_NUM_THREADS=1 "$EVOX" train --config "config/train/ablation-$name.toml" --data "$DATA" --resume
        rm -f "$dir/eval.json"
    fi
    if [ ! -f "$dir/eval.json" ]; then
        RAYON_NUM_THREADS=1 "$EVOX" eval --model "$dir" --data "$DATA" --workers 1 --report "$dir/eval.json" > /dev/null
    fi
}
# The method's row and the baseline's first: they make the headline comparison.
( row sobel-pos-eca; row sobel-pos-e2v; row sobel-any-eca ) > models/ablation/stream-a.log 2>&1 &
a=$!
( row ef-pos-e2v; row ef-pos-eca ) > models/ablation/stream-b.log 2>&1 &
b=$!
wait $a $b
python3 - models/ablation/{ef-pos-e2v,ef-pos-eca,sobel-pos-e2v,sobel-pos-eca,sobel-any-eca}/eval.json <<'PY'
import json, os, sys
for path in sys.argv[1:]:
    r = json.load(open(path))
    print(f"| {os.path.basename(os.path.dirname(path))} | {r['threshold']:.2f} | {r['miou']:.4f} | {r['fscore']:.4f} |")
PY
