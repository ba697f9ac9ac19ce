#!/usr/bin/env python3
"""Check a Hive run directory with TensorBoard's own reader.

Loads the run's event file with `tensorboard`'s EventAccumulator and asserts that every scalar of
`metrics.csv` is there, at the same steps, with the same values (as float32, TensorBoard's type). Also
checks each record's two CRCs with TensorBoard's masked_crc32c and that each record's bytes are exactly
what protobuf itself serialises for the decoded Event (our hand encoding is canonical).
Not run by CI (CI has no Python packages); run it by hand after changing the event writer:

    pip install tensorboard
    cargo run -p hive-common --release --example fake_run -- /tmp/tbcheck/demo-run
    python3 scripts/check_tensorboard.py /tmp/tbcheck/demo-run

Exits 0 and prints a summary when everything matches, 1 with the first mismatch otherwise.
"""

import csv
import math
import struct
import sys
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.compat.proto.event_pb2 import Event
from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import masked_crc32c


def as_f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def check_records(path: Path) -> int:
    """Every record's CRCs, and its bytes against protobuf's own serialisation; returns the count."""
    data = path.read_bytes()
    at, count = 0, 0
    while at < len(data):
        header = data[at : at + 8]
        (length,) = struct.unpack("<Q", header)
        (len_crc,) = struct.unpack("<I", data[at + 8 : at + 12])
        record = data[at + 12 : at + 12 + length]
        (data_crc,) = struct.unpack("<I", data[at + 12 + length : at + 16 + length])
        assert masked_crc32c(header) == len_crc, f"length CRC of record {count} at byte {at}"
        assert masked_crc32c(record) == data_crc, f"data CRC of record {count} at byte {at}"
        reencoded = Event.FromString(record).SerializeToString()
        assert reencoded == record, f"record {count}: protobuf encodes it as {reencoded!r}, file has {record!r}"
        at += 16 + length
        count += 1
    return count


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    run_dir = Path(sys.argv[1])
    events = sorted(run_dir.glob("events.out.tfevents.*"))
    if len(events) != 1:
        print(f"expected one event file in {run_dir}, found {len(events)}")
        return 1

    records = check_records(events[0])

    # size_guidance 0: keep every scalar (the default samples 10,000 per tag, which could hide a gap).
    acc = EventAccumulator(str(events[0]), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])

    with open(run_dir / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    columns = [c for c in rows[0].keys() if c not in ("env_steps", "wall_s")]

    checked = 0
    for column in columns:
        if column not in tags:
            print(f"tag {column!r} missing; TensorBoard sees {sorted(tags)}")
            return 1
        got = {e.step: e.value for e in acc.Scalars(column)}
        for row in rows:
            step = int(row["env_steps"])
            if row[column] == "":
                if step in got:
                    print(f"{column}: empty in metrics.csv at step {step}, but TensorBoard has {got[step]}")
                    return 1
                continue
            want = as_f32(float(row[column]))
            if step not in got:
                print(f"{column}: no value at step {step}")
                return 1
            if not (got[step] == want or (math.isnan(got[step]) and math.isnan(want))):
                print(f"{column} at step {step}: TensorBoard has {got[step]}, metrics.csv {want}")
                return 1
            checked += 1
    print(
        f"ok: {events[0].name}: {records} records with valid CRCs and canonical protobuf; "
        f"{len(columns)} tags, {checked} scalars match metrics.csv"
    )
    for column in columns:
        s = acc.Scalars(column)
        print(f"  {column}: {len(s)} points, steps {s[0].step}..{s[-1].step}, last {s[-1].value:.6g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
