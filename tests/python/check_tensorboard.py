#!/usr/bin/env python3
"""Checks a run folder's TensorBoard event files against its metrics CSVs, with the tensorboard
package's own readers: every record passes its CRC checks, and the scalars of every tag are the
finite values of the CSV column of that name at the CSV's step column, one point per step (the
last row written for it: a resumed run trains again the steps after its checkpoint).

    check_tensorboard.py RUN_DIR

Prints one line per process checked and exits 0, or says what differs and exits 1.
"""

import csv
import math
import os
import struct
import sys

try:
    from tensorboard.backend.event_processing import event_accumulator
    from tensorboard.compat.tensorflow_stub import errors, pywrap_tensorflow
except ImportError as e:
    sys.exit(f"the tensorboard package is missing ({e}): pip install -r tests/requirements.txt")

PROCESSES = [("metrics.csv", "learner", "env_steps"), ("disc-metrics.csv", "discriminator", "scored_steps")]


def f32(x):
    return struct.unpack("f", struct.pack("f", x))[0]


def strict_read(path):
    """Every record of one event file; raises on a bad CRC or a truncated record."""
    reader = pywrap_tensorflow.PyRecordReader_New(path)
    n = 0
    while True:
        try:
            reader.GetNext()
        except errors.OutOfRangeError:
            return n
        n += 1


def expected(csv_path, step):
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{csv_path}: no rows")
    last = {}
    for row in rows:
        last[int(float(row[step]))] = row
    tags = [c for c in rows[0] if c != step]
    want = {}
    for tag in tags:
        points = []
        for s in sorted(last):
            v = float(last[s][tag])
            if math.isfinite(v):
                points.append((s, f32(v)))
        want[tag] = points
    return want


def check(run, csv_name, process, step):
    csv_path = os.path.join(run, csv_name)
    tb = os.path.join(run, "tb", process)
    if not os.path.exists(csv_path):
        return None
    if not os.path.isdir(tb):
        sys.exit(f"{tb}: missing (the run has {csv_name})")
    files = sorted(f for f in os.listdir(tb) if "tfevents" in f)
    if not files:
        sys.exit(f"{tb}: no event files")
    records = sum(strict_read(os.path.join(tb, f)) for f in files)
    acc = event_accumulator.EventAccumulator(tb, size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    want = expected(csv_path, step)
    got_tags = sorted(acc.Tags()["scalars"])
    want_tags = sorted(t for t, p in want.items() if p)
    if got_tags != want_tags:
        sys.exit(f"{tb}: tags {got_tags}, {csv_name} has {want_tags}")
    points = 0
    for tag in want_tags:
        got = [(e.step, e.value) for e in acc.Scalars(tag)]
        if got != want[tag]:
            diff = [(g, w) for g, w in zip(got, want[tag]) if g != w][:3]
            sys.exit(f"{tb}: '{tag}' has {len(got)} points, {csv_name} {len(want[tag])}; first differences {diff}")
        points += len(got)
    return f"{tb}: {len(files)} file(s), {records} records, {len(want_tags)} tags, {points} points match {csv_name}"


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    lines = [line for line in (check(sys.argv[1], *p) for p in PROCESSES) if line]
    if not lines:
        sys.exit(f"{sys.argv[1]}: no metrics CSV")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
