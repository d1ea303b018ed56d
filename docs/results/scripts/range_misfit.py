#!/usr/bin/env python3
"""How well trajectories fit a recording's UWB ranges, against its reference.

    python3 docs/results/scripts/range_misfit.py REC [RUN/trajectory_M.csv ...]

REC is an aoifusion recording with tags.csv and a truth.csv with attitude (an imported MILUV
drone). For every range: the measured range minus the range from the tag's antenna (its
lever arm turned by the reference attitude) to the anchor, with the antenna at the reference
position ("truth") or at each trajectory's nearest grid step. Prints the percentiles of the
truth's residuals and, for the truth and each trajectory, the sum of Huber's rho of the
residuals whitened by sigma (the misfit that `tc-rts` compares its starts and passes by),
symmetric (k 1.345 on both sides) and with a smaller k for positive residuals (a range
measured longer than predicted, as NLOS makes it).
"""
import bisect
import csv
import math
import sys


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def rotate(q, v):
    x, y, z, w = q
    m = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return [sum(m[i][j] * v[j] for j in range(3)) for i in range(3)]


def nearest(ts, t):
    i = bisect.bisect_left(ts, t)
    if i == 0:
        return 0
    if i == len(ts):
        return len(ts) - 1
    return i if ts[i] - t < t - ts[i - 1] else i - 1


def residuals(rec, trajectory=None):
    truth = rows(rec + "/truth.csv")
    tt = [float(r["t"]) for r in truth]
    anchors = {int(r["id"]): [float(r[c]) for c in "xyz"] for r in rows(rec + "/anchors.csv")}
    levers = {int(r["id"]): [float(r[c]) for c in ("lx", "ly", "lz")] for r in rows(rec + "/tags.csv")}
    est = rows(trajectory) if trajectory else None
    te = [float(r["t"]) for r in est] if est else None
    out = []
    for r in rows(rec + "/uwb.csv"):
        t = float(r["t"])
        i = bisect.bisect_left(tt, t)
        if i <= 0 or i >= len(tt):
            continue
        q = [float(truth[i][c]) for c in ("qx", "qy", "qz", "qw")]
        p = [float(truth[i][c]) for c in "xyz"]
        if est:
            e = est[nearest(te, t)]
            if e["x"] == "":
                continue
            p = [float(e[c]) for c in "xyz"]
        lever = rotate(q, levers[int(r["tag_id"])])
        a = anchors[int(r["anchor_id"])]
        predicted = math.dist([p[k] + lever[k] for k in range(3)], a)
        out.append(float(r["range_m"]) - predicted)
    return out


def huber(r, k):
    a = abs(r)
    return 0.5 * a * a if a <= k else k * a - 0.5 * k * k


def misfit(res, sigma, k_neg, k_pos):
    return sum(huber(r / sigma, k_pos if r > 0 else k_neg) for r in res)


def percentile(v, q):
    s = sorted(v)
    x = q / 100 * (len(s) - 1)
    lo = math.floor(x)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (x - lo)


def main():
    rec = sys.argv[1]
    truth = residuals(rec)
    pcts = [5, 10, 25, 50, 75, 90, 95]
    print(rec, "ranges", len(truth), "truth residual percentiles",
          " ".join(f"{q}:{percentile(truth, q):+.3f}" for q in pcts))
    for name, res in [("truth", truth)] + [(t, residuals(rec, t)) for t in sys.argv[2:]]:
        print(f"{name}: symmetric {misfit(res, 0.15, 1.345, 1.345):.1f}, "
              f"positive k 0.5 {misfit(res, 0.15, 1.345, 0.5):.1f}")


if __name__ == "__main__":
    main()
