#!/usr/bin/env python3
"""An EVT 2.1 encoder written from Prophesee's format description, independent of evox.

Usage: evt21_encode.py EVENTS.npy OUT.raw --size WxH [--legacy]

EVENTS.npy: int64 (N, 4) [t_us, x, y, p] in time order (faery_decode.py's output). No registry
package ships an EVT 2.1 recording and faery 0.7.1 has no EVT 2.1 codec, so the tests encode a
real recording's events here and check that evox decodes them back event for event.

Format (docs.prophesee.ai, "EVT 2.1 Format"): 64-bit words, type in bits 63..60:
  EVT_NEG 0x0 / EVT_POS 0x1: bits 59..54 time low (6 bits), 53..43 x of a 32-aligned group,
      42..32 y, 31..0 valid mask (bit i = an event at x + i);
  EVT_TIME_HIGH 0x8: bits 59..32 = time >> 6.
Words are little-endian; --legacy writes the IMX636 order instead, the upper 32-bit half first
(header `% format EVT21;...;endianness=legacy`).

Consecutive events share a word only when they have the same time, polarity, row and 32-pixel group
and increasing x, so that decoding a word's mask in x order gives back the input order.
Prints one JSON line: {"events": N, "words": W}.
"""

import argparse
import json

import numpy as np


def encode(events: np.ndarray) -> np.ndarray:
    t, x, y, p = (events[:, i].astype(np.uint64) for i in range(4))
    n = len(t)
    new_word = np.ones(n, dtype=bool)
    new_word[1:] = (t[1:] != t[:-1]) | (p[1:] != p[:-1]) | (y[1:] != y[:-1]) | ((x[1:] >> 5) != (x[:-1] >> 5)) | (x[1:] <= x[:-1])
    starts = np.flatnonzero(new_word)
    masks = np.bitwise_or.reduceat(np.left_shift(np.uint64(1), x & np.uint64(31)), starts)
    ts, xs, ys, ps = t[starts], x[starts], y[starts], p[starts]
    cd = (ps << np.uint64(60)) | ((ts & np.uint64(63)) << np.uint64(54)) | ((xs & ~np.uint64(31)) << np.uint64(43)) | (ys << np.uint64(32)) | masks
    high = ts >> np.uint64(6)
    needs_high = np.ones(len(starts), dtype=bool)
    needs_high[1:] = high[1:] != high[:-1]
    high_words = (np.uint64(0x8) << np.uint64(60)) | ((high & np.uint64(0xFFFFFFF)) << np.uint64(32))
    out = np.empty(len(starts) + int(needs_high.sum()), dtype=np.uint64)
    # Each group's position: its index plus the TIME_HIGH words up to and including its own.
    pos = np.arange(len(starts)) + np.cumsum(needs_high)
    out[pos] = cd
    out[pos[needs_high] - 1] = high_words[needs_high]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("events")
    parser.add_argument("output")
    parser.add_argument("--size", required=True)
    parser.add_argument("--legacy", action="store_true")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    words = encode(np.load(args.events))
    if args.legacy:
        halves = np.empty((len(words), 2), dtype="<u4")
        halves[:, 0] = (words >> np.uint64(32)).astype(np.uint32)
        halves[:, 1] = (words & np.uint64(0xFFFFFFFF)).astype(np.uint32)
        payload = halves.tobytes()
    else:
        payload = words.astype("<u8").tobytes()
    endianness = ";endianness=legacy" if args.legacy else ""
    with open(args.output, "wb") as f:
        f.write(f"% evt 2.1\n% format EVT21;height={height};width={width}{endianness}\n% end\n".encode())
        f.write(payload)
    print(json.dumps({"events": int(len(np.load(args.events))), "words": int(len(words))}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
