#!/usr/bin/env python3
"""Is a trajectory the mirror image of the reference across the plane of three anchors?

    python3 docs/results/scripts/anchor_plane_mirror.py RUN/trajectory_M.csv REC A,B,C [T0]

REC is the recording the run read (its anchors.csv and uwb.csv); A,B,C are three anchor ids.
Ranges to only three anchors fit two points, the truth and its reflection across the plane
through the anchors. Prints, every 10 s: the estimate's error, its distance to the reference
reflected across that plane, and the reference's signed distance from the plane (m). Then,
from T0 s on (default 90), the ranges' misfit (the sum of Huber's rho, k 1.345, of the range
residuals whitened by 0.15 m, as `tc-rts` scores its passes; antennas at the body origin) of
the reference and of the trajectory, each at the grid step nearest to the range.
"""
import csv
import math
import sys

from range_misfit import huber, nearest


def sub(a, b):
    return [x - y for x, y in zip(a, b)]


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def steps(path):
    """(t, estimate, reference) of every grid step that has both."""
    out = []
    for r in csv.DictReader(open(path, newline="")):
        if r["x"] == "" or r["ref_x"] == "":
            continue
        est = [float(r[k]) for k in "xyz"]
        ref = [float(r["ref_" + k]) for k in "xyz"]
        out.append((float(r["t"]), est, ref))
    return out


def misfit(rows, ranges, anchors, which, t0):
    ts = [t for t, _, _ in rows]
    cost, n = 0.0, 0
    for t, a, r in ranges:
        if t < t0 or a not in anchors:
            continue
        i = nearest(ts, t)
        cost += huber((r - math.dist(rows[i][which], anchors[a])) / 0.15, 1.345)
        n += 1
    return cost, n


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    traj, rec, ids = sys.argv[1], sys.argv[2], sys.argv[3].split(",")
    t0 = float(sys.argv[4]) if len(sys.argv) > 4 else 90.0
    anchors = {
        r["id"]: [float(r[k]) for k in "xyz"]
        for r in csv.DictReader(open(rec + "/anchors.csv", newline=""))
    }
    if len(ids) != 3 or any(i not in anchors for i in ids):
        sys.exit(f"three anchor ids of {rec}/anchors.csv expected, not {sys.argv[3]}")
    a, b, c = (anchors[i] for i in ids)
    n = cross(sub(b, a), sub(c, a))
    norm = math.sqrt(dot(n, n))
    n = [x / norm for x in n]
    rows = steps(traj)
    print("t s | error m | to the reference's mirror m | reference from the plane m")
    next_t = 0.0
    for t, est, ref in rows:
        if t < next_t:
            continue
        next_t = t + 10.0
        d = dot(sub(ref, a), n)
        mirror = [x - 2.0 * d * y for x, y in zip(ref, n)]
        print(f"{t:6.1f} | {math.dist(est, ref):8.2f} | {math.dist(est, mirror):8.2f} | {d:+8.2f}")
    ranges = [
        (float(r["t"]), r["anchor_id"], float(r["range_m"]))
        for r in csv.DictReader(open(rec + "/uwb.csv", newline=""))
    ]
    truth, n_ranges = misfit(rows, ranges, anchors, 2, t0)
    est, _ = misfit(rows, ranges, anchors, 1, t0)
    print(f"misfit of the {n_ranges} ranges from {t0:g} s: reference {truth:.1f}, trajectory {est:.1f}")


if __name__ == "__main__":
    main()
