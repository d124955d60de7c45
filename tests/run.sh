#!/usr/bin/env bash
# evox's one test command (README, .ci/run): installs the Python peers and the real test recording
# (tests/setup.sh), then builds in the release profile (the same one `cargo run --release` uses)
# and runs every test; then builds and installs the Python package (`pip install ./python`, the
# wheel from this checkout) into the test venv and runs its tests with pytest.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash tests/setup.sh
cargo test --release "$@"
VENV="${EVOX_VENV:-$PWD/.venv}"
"$VENV/bin/python" -m pip install --quiet --force-reinstall --no-deps ./python
"$VENV/bin/python" -m pytest -q python/tests
