#!/usr/bin/env python3
"""Read a Hive checkpoint (`checkpoints/*.ckpt`) in Python, with nothing but the standard library and
NumPy: the layout is documented at the top of `learner/src/checkpoint/mod.rs`.

    python3 scripts/read_checkpoint.py runs/cartpole-ppo-*/checkpoints/final.ckpt

Prints the header and each section's size; `load(path)` returns the header dict and a dict of sections
(f32 arrays for weights / adam.m / adam.v / target, the config as text, raw bytes otherwise). Exits 1 with
the reason if the file is not a valid checkpoint (wrong magic, version, length or CRC-32C).

The header's `spec_hash` (the network's hash, printed in hex) is absent in checkpoints written before it
was stored; both kinds read the same way.
"""

import json
import struct
import sys

import numpy as np

MAGIC = b"HIVECKPT"
VERSION = 1
FLOAT_SECTIONS = {"weights", "adam.m", "adam.v", "target"}


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), bitwise; fine for checkpoints of a few MB."""
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    crc = 0xFFFFFFFF
    for b in data:
        crc = table[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def load(path):
    data = open(path, "rb").read()
    if data[:8] != MAGIC:
        raise ValueError(f"{path} is not a Hive checkpoint (starts with {data[:8]!r})")
    version, crc, length = struct.unpack_from("<IIQ", data, 8)
    if version != VERSION:
        raise ValueError(f"format version {version}; this script reads {VERSION}")
    if len(data) != 24 + length:
        raise ValueError(f"expected {24 + length} bytes, got {len(data)}")
    payload = data[24:]
    if crc32c(payload) != crc:
        raise ValueError("CRC-32C mismatch: the file is corrupt")
    sections, at = {}, 0
    while at < len(payload):
        (name_len,) = struct.unpack_from("<I", payload, at)
        name = payload[at + 4 : at + 4 + name_len].decode()
        (size,) = struct.unpack_from("<Q", payload, at + 4 + name_len)
        start = at + 12 + name_len
        sections[name] = payload[start : start + size]
        at = start + size
    header = json.loads(sections.pop("header"))
    out = {}
    for name, raw in sections.items():
        if name in FLOAT_SECTIONS:
            out[name] = np.frombuffer(raw, dtype="<f4")
        elif name == "config":
            out[name] = raw.decode()
        elif name in ("obs_norm", "reward_norm"):
            (dim,) = struct.unpack_from("<Q", raw)
            (count,) = struct.unpack_from("<d", raw, 8)
            values = np.frombuffer(raw, dtype="<f8", offset=16)
            out[name] = {"count": count, "mean": values[:dim], "var": values[dim:]}
        else:
            out[name] = raw
    return header, out


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    try:
        header, sections = load(sys.argv[1])
    except (OSError, ValueError, struct.error) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(header, indent=2))
    if "spec_hash" in header:
        print(f"spec_hash: {header['spec_hash']:#018x}")
    else:
        print("spec_hash: none (written before checkpoints stored it)")
    for name, value in sections.items():
        size = value.shape if isinstance(value, np.ndarray) else len(value)
        print(f"{name}: {size}")
    weights = sections["weights"]
    assert weights.size == header["num_params"], "weights do not match num_params"
    print(f"weights: mean {weights.mean():.6f}, |max| {np.abs(weights).max():.6f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
