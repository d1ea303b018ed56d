#!/usr/bin/env python3
"""A copy of a recording whose local frame is turned about the vertical.

    python3 docs/results/scripts/turn_recording.py SRC DST YAW_DEG

SRC is an aoifusion recording folder. DST gets the same files with the anchors' and the
reference's positions turned by YAW_DEG about z and the reference attitude (qx, qy, qz, qw,
where present) turned with them: the same flight in a frame whose x axis points elsewhere.
The IMU, the ranges, the tags' lever arms (body frame) and the rangefinder are copied as
they are. A method that assumes nothing about the frame gives the same errors on both.
"""
import csv
import math
import os
import shutil
import sys


def turned(path_in, path_out, c, s, half):
    rows = list(csv.DictReader(open(path_in, newline="")))
    fields = list(rows[0].keys()) if rows else []
    hz, hw = math.sin(half), math.cos(half)
    for r in rows:
        x, y = float(r["x"]), float(r["y"])
        r["x"], r["y"] = repr(c * x - s * y), repr(s * x + c * y)
        if r.get("qw", "") != "":
            qx, qy, qz, qw = (float(r[k]) for k in ("qx", "qy", "qz", "qw"))
            # q' = q_z(yaw) * q (Hamilton product): body-to-turned-local
            r["qw"] = repr(hw * qw - hz * qz)
            r["qx"] = repr(hw * qx - hz * qy)
            r["qy"] = repr(hw * qy + hz * qx)
            r["qz"] = repr(hw * qz + hz * qw)
    with open(path_out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    src, dst, deg = sys.argv[1], sys.argv[2], float(sys.argv[3])
    a = math.radians(deg)
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    for name in ("anchors.csv", "truth.csv"):
        if os.path.exists(os.path.join(src, name)):
            turned(os.path.join(src, name), os.path.join(dst, name), math.cos(a), math.sin(a), a / 2)


if __name__ == "__main__":
    main()
