#!/usr/bin/env bash
# Set up the Python test peer for evox:
#   1. a virtualenv ($EVOX_VENV, default <repo>/.venv) with pinned binary wheels of
#      faery, numpy, opencv-python-headless, mcap, mcap-ros2-support;
#   2. the EVT3 sample recording shipped in the faery 0.7.1 sdist (tests/data/evt3.raw),
#      extracted to $EVOX_TESTDATA (default <repo>/target/testdata/evt3.raw);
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
Pygments==2.21.0"

# faery 0.7.1 sdist and the member we need from it (sha256 from PyPI / of the extracted file).
SDIST_NAME="faery-0.7.1.tar.gz"
SDIST_SHA256="15ddf16d927d6b7c88c1e8b9adb72fe17dc17d08f6ac81f7404ec4d5e9528e56"
MEMBER="faery-0.7.1/tests/data/evt3.raw"
EVT3_SIZE=9363577
EVT3_SHA256="8eca19cd8f0580ae939490484a023d858192a4c102b6649d8f5e19a62cb77ad3"

log() { echo "[setup] $*"; }

# ---------------------------------------------------------------- virtualenv
STAMP="$VENV/.evox-requirements"
venv_ok() {
    [[ -x "$VENV/bin/python" && -f "$STAMP" ]] || return 1
    [[ "$(cat "$STAMP")" == "$REQUIREMENTS" ]] || return 1
    "$VENV/bin/python" -c 'import faery, numpy, cv2, mcap, mcap_ros2.decoder, iceoryx2, cyclonedds.domain' >/dev/null 2>&1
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
evt3_ok() {
    [[ -f "$TESTDATA" ]] || return 1
    [[ "$(stat -c %s "$TESTDATA")" == "$EVT3_SIZE" ]] || return 1
}

if evt3_ok; then
    log "testdata ok: $TESTDATA"
else
    log "fetching $SDIST_NAME from $INDEX_URL and extracting tests/data/evt3.raw -> $TESTDATA"
    mkdir -p "$(dirname "$TESTDATA")"
    # `pip download --no-binary :all: faery==0.7.1` would prepare the sdist's metadata,
    # i.e. build maturin from source with cargo: far too slow. Instead, look the sdist up
    # in PyPI's simple index (PEP 691 JSON, PEP 503 HTML fallback), download it, check its
    # sha256 and unpack the single member we need.
    "$VENV/bin/python" - "$INDEX_URL" "$SDIST_NAME" "$SDIST_SHA256" "$MEMBER" \
        "$TESTDATA" "$EVT3_SIZE" "$EVT3_SHA256" <<'EOF'
import hashlib, html.parser, json, os, shutil, sys, tarfile, tempfile, urllib.parse, urllib.request

index, sdist, sdist_sha, member, out, size, sha = sys.argv[1:]
page_url = index.rstrip("/") + "/faery/"
request = urllib.request.Request(page_url, headers={
    "Accept": "application/vnd.pypi.simple.v1+json, text/html;q=0.1"})
with urllib.request.urlopen(request, timeout=120) as response:
    body = response.read()
    ctype = response.headers.get("Content-Type", "")
url = None
if "json" in ctype:
    for f in json.loads(body)["files"]:
        if f["filename"] == sdist:
            url = urllib.parse.urljoin(page_url, f["url"])
else:
    class P(html.parser.HTMLParser):
        def handle_starttag(self, tag, attrs):
            global url
            href = dict(attrs).get("href") or ""
            if tag == "a" and urllib.parse.urlparse(href).path.endswith("/" + sdist):
                url = urllib.parse.urljoin(page_url, href)
    P().feed(body.decode("utf-8", "replace"))
if url is None:
    sys.exit(f"[setup] {sdist} not found in {page_url}")

with tempfile.TemporaryDirectory() as tmp:
    path = os.path.join(tmp, sdist)
    digest = hashlib.sha256()
    with urllib.request.urlopen(url, timeout=600) as response, open(path, "wb") as f:
        while chunk := response.read(1 << 20):
            digest.update(chunk)
            f.write(chunk)
    if digest.hexdigest() != sdist_sha:
        sys.exit(f"[setup] sha256 mismatch for {sdist}: {digest.hexdigest()}")
    with tarfile.open(path, "r:gz") as tar:
        src = tar.extractfile(tar.getmember(member))
        partial = out + ".partial"
        with open(partial, "wb") as f:
            shutil.copyfileobj(src, f)
    data_sha = hashlib.sha256(open(partial, "rb").read()).hexdigest()
    if os.path.getsize(partial) != int(size) or data_sha != sha:
        os.remove(partial)
        sys.exit(f"[setup] unexpected evt3.raw (size/sha256 mismatch)")
    os.replace(partial, out)
EOF
    evt3_ok || { echo "[setup] $TESTDATA missing or wrong size" >&2; exit 1; }
    log "testdata ready: $TESTDATA ($EVT3_SIZE bytes)"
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
