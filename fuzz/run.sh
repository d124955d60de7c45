#!/usr/bin/env bash
# Fuzzes one target for a while with the limits the README names, on a working corpus under
# fuzz/target/corpus/TARGET that starts from the committed one (fuzz/corpus/TARGET), so a run never
# grows the committed corpus; a failing input is left in fuzz/artifacts/TARGET/.
#   fuzz/run.sh TARGET [MINUTES=30] [LIBFUZZER_FLAG ...]   (e.g. -max_len=4096)
# Needs cargo-fuzz (cargo install cargo-fuzz --locked); works on the stable toolchain.
set -euo pipefail
target="$1"
minutes="${2:-30}"
shift $(( $# < 2 ? $# : 2 ))
cd "$(dirname "$0")"
work="target/corpus/$target"
mkdir -p "$work" "artifacts/$target"
cp -n corpus/"$target"/* "$work"/
export RUSTC_BOOTSTRAP=1
# The harness writes each input to a temporary directory (a bag, a mesh file, a RAW file): on
# tmpfs where there is one, since on the disk the targets mostly waited for it (raw ran 666 inputs
# a second there, 14,000 on /dev/shm).
if [ -z "${TMPDIR:-}" ] && [ -d /dev/shm ] && [ -w /dev/shm ]; then
    export TMPDIR=/dev/shm
fi
exec cargo fuzz run -s none "$target" "$work" -- \
    -rss_limit_mb=2048 -malloc_limit_mb=2048 -timeout=60 \
    -max_total_time=$((minutes * 60)) -print_final_stats=1 \
    -artifact_prefix="artifacts/$target/" "$@"
