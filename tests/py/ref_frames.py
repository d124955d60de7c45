#!/usr/bin/env python3
"""Independent reference for evox's event frames and Sobel frames.

Usage:
  ref_frames.py EVENTS.npy OUT.npy --mode pos|neg|last|any|sep --width W --height H
                [--plain] [--scan N] [--window-us 5000] [--frames 100]

EVENTS.npy: int64 (N, 4) array with columns t (µs), x, y, p (0/1) in file order (as written
by faery_decode.py), or a structured array with fields t, x, y and p (or on).

Windows: window k covers [t0 + k*window, t0 + (k+1)*window), t0 = the first event's t.
Scan N is windows [N*frames, (N+1)*frames); frame i of the output is window N*frames + i.
Per-pixel value inside one window:
  pos  : 1 if the LAST event at that pixel is positive, else 0
  neg  : 1 if the LAST event at that pixel is negative, else 0
  last : +1 / -1 = polarity of the last event, 0 if no event
  any  : 1 if the pixel has any event
  sep  : two channels [any positive event, any negative event]
"Last" is by file order (the array order), which is also time order for faery's output.
Events with x >= W or y >= H (or negative) are dropped (counted in the JSON summary).

Unless --plain, each frame (each channel for sep) is replaced by its Sobel magnitude:
  gx = cv2.Sobel(f, CV_64F, 1, 0, ksize=3, borderType=BORDER_REPLICATE), gy likewise (0, 1),
  m = sqrt(gx^2 + gy^2), then min-max normalised to [0, 1]: (m - min) / (max - min),
  or all zeros if max == min.
Output: float32 (frames, H, W), or (frames, 2, H, W) for sep.
Prints one JSON line with the output shape, sum and event counts.
"""

import argparse
import json
import sys

import cv2
import numpy as np

MODES = ("pos", "neg", "last", "any", "sep")


def load_events(path: str) -> np.ndarray:
    """Returns an int64 (N, 4) array [t, x, y, p]."""
    raw = np.load(path)
    if raw.dtype.names is not None:
        names = raw.dtype.names
        pol = "p" if "p" in names else "on"
        out = np.empty((raw.shape[0], 4), dtype=np.int64)
        for i, name in enumerate(("t", "x", "y", pol)):
            out[:, i] = raw[name]
        return out
    if raw.ndim != 2 or raw.shape[1] != 4:
        raise SystemExit(f"{path}: expected an (N, 4) array, got shape {raw.shape}")
    return raw.astype(np.int64, copy=False)


def last_per_key(keys: np.ndarray) -> np.ndarray:
    """Indices (into keys) of the last occurrence of each distinct key."""
    rev = keys[::-1]
    _, first_in_rev = np.unique(rev, return_index=True)
    return keys.shape[0] - 1 - first_in_rev


def accumulate(events: np.ndarray, mode: str, width: int, height: int, scan: int,
               window_us: int, frames: int) -> tuple[np.ndarray, dict]:
    channels = 2 if mode == "sep" else 1
    out = np.zeros((frames, channels, height, width), dtype=np.float32)
    info = {"events_total": int(events.shape[0]), "t0": None, "events_in_scan": 0,
            "dropped_out_of_range": 0}
    if events.shape[0] == 0:
        return out, info
    t, x, y, p = (events[:, i] for i in range(4))
    t0 = int(t[0])
    info["t0"] = t0
    k = np.floor_divide(t - t0, window_us)
    frame = k - scan * frames
    sel = (frame >= 0) & (frame < frames)
    in_range = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    info["dropped_out_of_range"] = int((sel & ~in_range).sum())
    sel &= in_range
    info["events_in_scan"] = int(sel.sum())
    frame, x, y, p = frame[sel], x[sel], y[sel], (p[sel] != 0)
    pix = (frame * height + y) * width + x  # flat index into (frames, H, W)

    if mode == "sep":
        for channel, mask in ((0, p), (1, ~p)):
            flat = np.unique(pix[mask])
            f, rem = np.divmod(flat, height * width)
            out[f, channel, rem // width, rem % width] = 1.0
        return out, info
    if mode == "any":
        flat = np.unique(pix)
        values = np.ones(flat.shape[0], dtype=np.float32)
    else:
        idx = last_per_key(pix)
        flat = pix[idx]
        last_pos = p[idx]
        if mode == "pos":
            values = last_pos.astype(np.float32)
        elif mode == "neg":
            values = (~last_pos).astype(np.float32)
        else:  # last
            values = np.where(last_pos, 1.0, -1.0).astype(np.float32)
    plane = out.reshape(-1)  # channels == 1: a view of out
    assert np.shares_memory(plane, out)
    plane[flat] = values  # flat indices are unique here
    return out, info


def sobel_normalised(frame: np.ndarray) -> np.ndarray:
    gx = cv2.Sobel(frame, cv2.CV_64F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(frame, cv2.CV_64F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    m = np.sqrt(gx * gx + gy * gy)
    lo, hi = m.min(), m.max()
    if hi == lo:
        return np.zeros_like(m)
    return (m - lo) / (hi - lo)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("events")
    ap.add_argument("out")
    ap.add_argument("--mode", required=True, choices=MODES)
    ap.add_argument("--plain", action="store_true", help="write the event frames, no Sobel")
    ap.add_argument("--scan", type=int, default=0)
    ap.add_argument("--window-us", type=int, default=5000)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--width", type=int, required=True)
    ap.add_argument("--height", type=int, required=True)
    a = ap.parse_args()
    if a.window_us <= 0 or a.frames <= 0 or a.width <= 0 or a.height <= 0 or a.scan < 0:
        ap.error("window-us, frames, width, height must be > 0 and scan >= 0")

    events = load_events(a.events)
    frames, info = accumulate(events, a.mode, a.width, a.height, a.scan, a.window_us, a.frames)
    if not a.plain:
        for i in range(frames.shape[0]):
            for c in range(frames.shape[1]):
                frames[i, c] = sobel_normalised(frames[i, c].astype(np.float64))
    result = frames
    if a.mode != "sep":
        result = result[:, 0]
    np.save(a.out, result)
    info.update({"shape": list(result.shape), "sum": float(result.sum(dtype=np.float64)),
                 "mode": a.mode, "plain": a.plain, "scan": a.scan})
    print(json.dumps(info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
