#!/usr/bin/env bash
# evox's one test command (README, .ci/run): installs the Python peers and the real test recording
# (tests/setup.sh), then builds in the release profile (the same one `cargo run --release` uses)
# and runs every test.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash tests/setup.sh
cargo test --release "$@"
