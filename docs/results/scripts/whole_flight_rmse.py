#!/usr/bin/env python3
"""3D RMSE of a run's trajectories over the whole recording.

    python3 docs/results/scripts/whole_flight_rmse.py RUN [RUN ...]

For every trajectory_M.csv of each run folder (written by `aoifusion run`): the RMSE over
all grid steps that have both an estimate and a reference (the reference interpolated to the
step's time), not only the test segment that metrics.json scores. Fair for methods that fit
nothing to the recording, as the classical ones and a model trained on other data.
"""
import csv
import glob
import math
import os
import sys


def rmse(path):
    se, n = 0.0, 0
    for r in csv.DictReader(open(path, newline="")):
        if r["x"] == "" or r["ref_x"] == "":
            continue
        se += sum((float(r[k]) - float(r["ref_" + k])) ** 2 for k in "xyz")
        n += 1
    return math.sqrt(se / n) if n else float("nan")


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for run in sys.argv[1:]:
        for path in sorted(glob.glob(os.path.join(run, "trajectory_*.csv"))):
            method = os.path.basename(path)[len("trajectory_"):-len(".csv")]
            print(f"{run}\t{method}\t{rmse(path):.3f}")


if __name__ == "__main__":
    main()
