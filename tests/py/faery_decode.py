#!/usr/bin/env python3
"""Decode a Prophesee RAW (EVT2/EVT3) or AEDAT4 file with faery's own reader.

Usage: faery_decode.py IN OUT.npy [--type evt|aedat] [--size WxH]

--type (default evt) forces faery's file type, so that any extension works; --size is the sensor
size for RAW files whose header does not give it. For AEDAT4, faery reads the first event stream.

Writes an int64 array of shape (N, 4), columns t (µs), x, y, p (0/1), in file order.
Prints one JSON line: {"n": N, "width": W, "height": H, "t_first": .., "t_last": ..}.

API used (faery 0.7.1, python/faery/events_input.py + file_decoder.py):
    stream = faery.events_stream_from_file(path)   # -> faery.file_decoder.Decoder
    stream.dimensions()                             # (width, height), from "% geometry"
    for packet in stream: ...                       # numpy structured arrays, dtype
        # faery.events_stream.EVENTS_DTYPE = [("t","<u8"),("x","<u2"),("y","<u2"),(("p","on"),"?")]
"""

import argparse
import json
import pathlib
import sys

import numpy as np
import faery


def decode(path: pathlib.Path, file_type: str, size: tuple[int, int] | None) -> tuple[np.ndarray, tuple[int, int]]:
    kwargs = {"dimensions_fallback": size} if size else {}
    stream = faery.events_stream_from_file(path, file_type=file_type, **kwargs)
    width, height = stream.dimensions()
    chunks = []
    for packet in stream:
        if len(packet) == 0:
            continue
        chunk = np.empty((len(packet), 4), dtype=np.int64)
        chunk[:, 0] = packet["t"]
        chunk[:, 1] = packet["x"]
        chunk[:, 2] = packet["y"]
        chunk[:, 3] = packet["on"]
        chunks.append(chunk)
    events = np.concatenate(chunks) if chunks else np.empty((0, 4), dtype=np.int64)
    return events, (int(width), int(height))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("input", type=pathlib.Path)
    parser.add_argument("output")
    parser.add_argument("--type", choices=("evt", "aedat"), default="evt")
    parser.add_argument("--size", type=lambda s: tuple(int(v) for v in s.split("x")))
    args = parser.parse_args()
    events, (width, height) = decode(args.input, args.type, args.size)
    np.save(args.output, events)
    n = int(events.shape[0])
    print(json.dumps({
        "n": n,
        "width": width,
        "height": height,
        "t_first": int(events[0, 0]) if n else None,
        "t_last": int(events[-1, 0]) if n else None,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
