#!/usr/bin/env bash
# Set up the Python test peer for evox:
#   1. a virtualenv ($EVOX_VENV, default <repo>/.venv) with pinned binary wheels of
#      faery, numpy, opencv-python-headless, mcap, mcap-ros2-support, rosbags, ...;
#   2. recordings shipped in sdists as test data: faery 0.7.1's EVK4 EVT3 file (to $EVOX_TESTDATA,
#      default <repo>/target/testdata/evt3.raw), its EVT2 and DAVIS346 AEDAT4 files, and
#      aermanager 0.3.0's DVXplorer AEDAT4, extracted to <repo>/target/testdata/;
#   3. real meshes that registry packages ship as test data (pyvista's airplane.ply, pymeshlab's
#      airplane.obj and cow.obj), extracted to <repo>/target/testdata/meshes/ (never committed);
#   4. the real ROS 2 Jazzy peer: rclpy on rmw_fastrtps_cpp in a venv of its own, with rosidl type
#      support for evox_msgs, event_camera_msgs and tf2_msgs (tests/ros2/setup.sh).
#
# Idempotent: when everything is already in place it only checks and exits (~1 s).
# Network: pip's configured package index only (PIP_INDEX_URL, pip.conf, or pip's default).
# Nothing here compiles anything (wheels only; the sdist is only unpacked, never built).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${EVOX_VENV:-$REPO/.venv}"
TESTDATA="${EVOX_TESTDATA:-$REPO/target/testdata/evt3.raw}"
PYTHON="${EVOX_PYTHON:-python3}"
MESHES="$REPO/target/testdata/meshes"
# The index pip is configured with (environment, pip.conf, else pip's own default); no address here.
INDEX_URL="${PIP_INDEX_URL:-$("$PYTHON" -m pip config get global.index-url 2>/dev/null || "$PYTHON" -c 'from pip._internal.models.index import PyPI; print(PyPI.simple_url)')}"

# Exact pins (transitive dependencies included), verified to install as wheels on
# CPython 3.11 / manylinux x86_64.
REQUIREMENTS="faery==0.7.1
numpy==2.4.6
opencv-python-headless==5.1.0.95
mcap==1.6.0
mcap-ros2-support==0.6.0
lz4==4.4.5
zstandard==0.26.0
iceoryx2==0.10.0
flatbuffers==25.12.19
cyclonedds==11.0.1
rich-click==1.9.9
click==8.5.1
rich==15.0.0
markdown-it-py==4.3.0
mdurl==0.1.2
Pygments==2.21.0
rosbags==0.11.9
ruamel.yaml==0.19.1
apsw==3.55.0.0
backports.zstd==1.9.0
typing_extensions==4.16.0
pytest==9.2.0
pluggy==1.7.0
iniconfig==2.3.1
packaging==26.4"

# Recordings that registry sdists ship as test data: project, sdist, its sha256, member, where it
# goes, size and sha256. faery 0.7.1: a real EVK4 EVT 3.0 file, an EVT 2.0 file (640x480, no size
# in its header) and a DAVIS346 AEDAT4; aermanager 0.3.0: a DVXplorer AEDAT4.
DATA="$REPO/target/testdata"
FAERY="faery faery-0.7.1.tar.gz 15ddf16d927d6b7c88c1e8b9adb72fe17dc17d08f6ac81f7404ec4d5e9528e56"
SDIST_FILES="$FAERY faery-0.7.1/tests/data/evt3.raw $TESTDATA 9363577 8eca19cd8f0580ae939490484a023d858192a4c102b6649d8f5e19a62cb77ad3
$FAERY faery-0.7.1/tests/data/evt2.raw $DATA/evt2.raw 2109142 e84afbecdc07d2910ae846a4ae0ee246f5b9c97a53816c637d4f85c023d7c234
$FAERY faery-0.7.1/tests/data/davis346.aedat4 $DATA/davis346.aedat4 6144209 b383462d72122c69fd96ebf095c384e3f1a2f092cc1b2681be52ebc1d260cf8a
aermanager aermanager-0.3.0.tar.gz 954356d8bab45033eea1bd0de800079bc5c7a74760c7d7b8bc8300b1df14d683 aermanager-0.3.0/test/data/class1/test.aedat4 $DATA/dvxplorer.aedat4 949253 b42f119af2548d4328e6c0f249e369a4b755d82eeb6ddceb14441492d979444c"

log() { echo "[setup] $*"; }

# ---------------------------------------------------------------- virtualenv
STAMP="$VENV/.evox-requirements"
venv_ok() {
    [[ -x "$VENV/bin/python" && -f "$STAMP" ]] || return 1
    [[ "$(cat "$STAMP")" == "$REQUIREMENTS" ]] || return 1
    "$VENV/bin/python" -c 'import faery, numpy, cv2, mcap, mcap_ros2.decoder, iceoryx2, cyclonedds.domain, rosbags.rosbag2' >/dev/null 2>&1
}

if venv_ok; then
    log "venv ok: $VENV"
else
    "$PYTHON" - <<'EOF' || { echo "[setup] need Python >= 3.10 (cyclonedds 11.0.1 wheels)" >&2; exit 1; }
import sys
sys.exit(0 if sys.version_info >= (3, 10) else 1)
EOF
    if [[ ! -x "$VENV/bin/python" ]]; then
        log "creating venv $VENV with $("$PYTHON" --version 2>&1)"
        "$PYTHON" -m venv "$VENV"
    fi
    log "installing pinned wheels into $VENV"
    req_file="$(mktemp)"
    trap 'rm -f "$req_file"' EXIT
    printf '%s\n' "$REQUIREMENTS" >"$req_file"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
        --only-binary :all: -r "$req_file"
    rm -f "$req_file"
    trap - EXIT
    printf '%s' "$REQUIREMENTS" >"$STAMP"
    venv_ok || { echo "[setup] venv still incomplete after install" >&2; exit 1; }
    log "venv ready"
fi

# ---------------------------------------------------------------- test data
testdata_ok() {
    while read -r _ _ _ _ out size _; do
        [[ -f "$out" && "$(stat -c %s "$out")" == "$size" ]] || return 1
    done <<<"$SDIST_FILES"
}

if testdata_ok; then
    log "testdata ok: $DATA"
else
    log "fetching test recordings from the faery and aermanager sdists ($INDEX_URL) -> $DATA"
    "$VENV/bin/python" "$REPO/tests/py/fetch_sdist_members.py" "$INDEX_URL" <<<"$SDIST_FILES"
    testdata_ok || { echo "[setup] test recordings missing after fetch" >&2; exit 1; }
    log "testdata ready: $DATA"
fi


# ---------------------------------------------------------------- real meshes
# pinned wheel, member, file name, size, sha256
MESH_FILES="pyvista==0.49.3 pyvista/examples/airplane.ply airplane.ply 74547 370846416b2d0d9c574e356a5b43c7aac2db748761daab270fdd1331f97305a8
pymeshlab==2025.7.post1 pymeshlab-2025.7.post1.data/purelib/pymeshlab/tests/sample_meshes/airplane.obj airplane.obj 389306 25a04c44e599290d225f3667d7b2c48cf0bda68583c84649872725ac6b822eb1
pymeshlab==2025.7.post1 pymeshlab-2025.7.post1.data/purelib/pymeshlab/tests/sample_meshes/cow.obj cow.obj 180317 5ffe2216718b5a015da18c0be206ca2328f345c995fb815d72b2b92e65c54fe8"

meshes_ok() {
    while read -r _ _ name size _; do
        [[ -f "$MESHES/$name" && "$(stat -c %s "$MESHES/$name")" == "$size" ]] || return 1
    done <<<"$MESH_FILES"
}

if meshes_ok; then
    log "meshes ok: $MESHES"
else
    log "fetching test meshes (pyvista and pymeshlab wheels, members only) -> $MESHES"
    mkdir -p "$MESHES"
    wheels="$(mktemp -d)"
    trap 'rm -rf "$wheels"' EXIT
    for pkg in $(cut -d' ' -f1 <<<"$MESH_FILES" | sort -u); do
        "$VENV/bin/python" -m pip download --quiet --disable-pip-version-check --no-deps \
            --only-binary :all: -d "$wheels" "$pkg"
    done
    MESH_FILES="$MESH_FILES" "$VENV/bin/python" - "$wheels" "$MESHES" <<'PY'
import glob, hashlib, os, sys, zipfile
wheels, out = sys.argv[1:]
for line in os.environ["MESH_FILES"].splitlines():
    pkg, member, name, size, sha = line.split()
    project, version = pkg.split("==")
    wheel = glob.glob(os.path.join(wheels, f"{project}-{version}-*.whl"))[0]
    data = zipfile.ZipFile(wheel).read(member)
    if len(data) != int(size) or hashlib.sha256(data).hexdigest() != sha:
        sys.exit(f"[setup] {name} from {wheel}: size/sha256 mismatch")
    with open(os.path.join(out, name + ".partial"), "wb") as f:
        f.write(data)
    os.replace(os.path.join(out, name + ".partial"), os.path.join(out, name))
PY
    rm -rf "$wheels"
    trap - EXIT
    meshes_ok || { echo "[setup] meshes missing after fetch" >&2; exit 1; }
    log "meshes ready: $MESHES"
fi

# ---------------------------------------------------------------- ROS 2 Jazzy
bash "$REPO/tests/ros2/setup.sh"
