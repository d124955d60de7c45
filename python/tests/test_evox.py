"""The `evox` package against the node and against faery: run by the README's test command
(tests/run.sh) after `pip install ./python`, with the test venv's faery and the built `evox` binary."""

import pathlib
import subprocess
import sys
import threading
import time

import faery
import numpy as np
import pytest

import evox

REPO = pathlib.Path(__file__).resolve().parents[2]
EVOX = REPO / "target" / "release" / "evox"
EVK4 = REPO / "target" / "testdata" / "evt3.raw"
DEFAULT = REPO / "recordings" / "default.mcap"
MODEL = REPO / "models" / "evox-tiny"


def run(*args):
    done = subprocess.run([str(EVOX), *map(str, args)], cwd=REPO, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done


def faery_events(path, file_type, size=None):
    kwargs = {"dimensions_fallback": size} if size else {}
    stream = faery.events_stream_from_file(path, file_type=file_type, **kwargs)
    packets = [p for p in stream if len(p)]
    return np.concatenate(packets), tuple(int(v) for v in stream.dimensions())


@pytest.mark.parametrize("path,file_type,size", [
    (EVK4, "evt", None),
    (REPO / "target/testdata/evt2.raw", "evt", (640, 480)),  # EVT 2.0, no size in its header
    (REPO / "target/testdata/davis346.aedat4", "aedat", None),
    (REPO / "target/testdata/dvxplorer.aedat4", "aedat", None),
])
def test_read_events_equals_faery_event_for_event(path, file_type, size):
    events, size = evox.read_events(path, sensor_size=size)
    theirs, their_size = faery_events(path, file_type, size)
    assert events.dtype == evox.EVENT_DTYPE and size == their_size
    assert len(events) == len(theirs) > 50_000
    assert np.array_equal(events["t"], theirs["t"].astype(np.int64))
    assert np.array_equal(events["x"], theirs["x"]) and np.array_equal(events["y"], theirs["y"])
    assert np.array_equal(events["p"], theirs["on"])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_rosbag2_directory_reads_as_its_recording(storage, tmp_path):
    bag = tmp_path / f"bag-{storage}"
    made = subprocess.run([sys.executable, REPO / "tests/py/bag_write.py", DEFAULT, bag, "--storage", storage], capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    theirs, size = evox.read_events(DEFAULT)
    events, bag_size = evox.read_events(bag)
    assert bag_size == size and np.array_equal(events, theirs) and len(events) > 1_000_000


@pytest.fixture(scope="module")
def evk4_mcap(tmp_path_factory):
    out = tmp_path_factory.mktemp("evk4") / "evk4.mcap"
    run("convert", EVK4, out)
    return out


@pytest.mark.parametrize("mode", ["pos", "neg", "last", "any", "sep"])
def test_frames_equal_evox_frames_on_the_real_evk4_recording(mode, evk4_mcap, tmp_path):
    npy = tmp_path / f"{mode}.npy"
    run("frames", evk4_mcap, "--mode", mode, "--size", "64x64", "--scan", "1", "--out", npy)
    want = np.load(npy)
    events, size = evox.read_events(EVK4)
    # `evox frames` stretches the sensor to the frame (frame.fit's default).
    got = evox.frames(events, size, mode=mode, size=(64, 64), fit="stretch")
    assert got.dtype == np.float32 and got.shape[1:] == want.shape[1:] and got.shape[0] % 100 == 0
    assert np.array_equal(got[100:200], want)
    assert want.max() > 0.1, "the frames show events"


def test_the_models_reconstruction_equals_the_nodes_voxel_grid(tmp_path):
    out = tmp_path / "out.mcap"
    run("run", "--input", DEFAULT, "--model", MODEL, "--output", out)
    node = evox.read_voxels(out)
    assert list(node["seq"]) == [0, 1] and node["occupancy"].shape == (2, 32, 32, 32)
    model = evox.Model(MODEL)
    assert model.threshold == pytest.approx(float(node["threshold"][0]))
    events, size = evox.read_events(DEFAULT)
    frames = evox.frames(events, size, **model.input_spec)
    assert frames.shape == (200, 64, 64)
    for k in range(2):
        # The node sees the k-th scan of its run from k quarter turns on (fusion.turn_views).
        scan = frames[100 * k:100 * (k + 1)]
        assert np.array_equal(model.reconstruct(scan, quarter_turns=k), node["occupancy"][k])
        assert np.abs(model.probabilities(scan, quarter_turns=k) - node["probability"][k]).max() <= 1e-6
    assert not np.array_equal(model.probabilities(frames[100:200]), node["probability"][1]), "scan 1 is another look"
    assert node["occupancy"][0].sum() > 1000


def test_bad_input_raises_with_evox_s_message(tmp_path):
    with pytest.raises(OSError, match="nope.mcap"):
        evox.read_events(tmp_path / "nope.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(DEFAULT.read_bytes()[:5000])
    with pytest.raises(OSError, match="cut.mcap"):
        evox.read_events(cut)
    events, size = evox.read_events(DEFAULT)
    with pytest.raises(ValueError, match="mode"):
        evox.frames(events, size, mode="bogus")
    with pytest.raises(ValueError, match="fields t, x, y, p"):
        evox.frames(np.zeros(10), size)
    with pytest.raises(ValueError, match="sensor_size"):
        evox.frames(events, (100_000, 100_000))
    with pytest.raises(ValueError, match="window"):
        evox.frames(events, size, window_us=0)
    with pytest.raises(OSError, match="model.toml"):
        evox.Model(tmp_path)
    model = evox.Model(MODEL)
    with pytest.raises(ValueError, match="scan is"):
        model.reconstruct(np.zeros((100, 32, 32), dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        model.probabilities(np.zeros((100,), dtype=np.float32))


def test_the_gil_is_released_while_evox_works():
    counted = 0
    done = threading.Event()

    def count():
        nonlocal counted
        while not done.is_set():
            counted += 1

    t = threading.Thread(target=count)
    t.start()
    start = time.perf_counter()
    events, size = evox.read_events(EVK4)
    frames = evox.frames(events, size, size=(64, 64))
    took = time.perf_counter() - start
    done.set()
    t.join()
    assert frames.shape[0] >= 100
    # With the GIL held for the whole call the counter would stand still until it returned.
    assert counted > 1000 * took, f"{counted} counts in {took:.2f} s"
