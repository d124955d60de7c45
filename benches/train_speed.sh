#!/usr/bin/env bash
# Training speed, before and after, side by side in one run (issue 10): one epoch of the Sobel (Pos)
# + E2V row on the first 80 train / 80 val samples of data/tiny, batch 4, burn-flex, for each binary
# given. "samples/s per epoch" is 80 / the epoch's seconds (train pass + validation), as the
# binaries' metrics.csv give them; "command" is the whole `evox train` (load + epoch + p*).
#   bash benches/train_speed.sh NAME=BINARY [NAME=BINARY ...]
# A binary whose config has no `replicas` (before this field existed) gets a config without it.
# Nothing else should run meanwhile; each binary runs twice, the first run building its input cache.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -d data/tiny ] || { echo "data/tiny missing: evox simulate --preset tiny --out data/tiny --jobs 2" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf '| binary | run | epoch s | samples/s per epoch | command s |\n|---|---:|---:|---:|---:|\n'
for pair in "$@"; do
    name=${pair%%=*}; bin=${pair#*=}
    cfg=$work/$name.toml
    printf 'preset = "cpu"\nmode = "pos"\nrepresentation = "sobel"\neca = false\ndata = "data/tiny"\nepochs = 1\nbatch = 4\nlr = 1e-3\nseed = 1\nworkers = 2\nlimit = 80\n' > "$cfg"
    for run in 1 2; do
        out=$work/$name-$run
        start=$(date +%s.%N)
        "$bin" --log warn train --config "$cfg" --out "$out" > "$work/$name-$run.log" 2>&1 || { cat "$work/$name-$run.log" >&2; exit 1; }
        end=$(date +%s.%N)
        epoch_s=$(awk -F, 'NR==1{for(i=1;i<=NF;i++) if($i=="seconds") c=i} NR==2{print $c}' "$out/metrics.csv")
        awk -v n="$name" -v r="$run" -v e="$epoch_s" -v s="$start" -v t="$end" \
            'BEGIN{printf "| %s | %d | %.1f | %.2f | %.1f |\n", n, r, e, 80/e, t-s}'
    done
done
