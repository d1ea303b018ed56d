"""How well an IMU recording's vertical channel holds, measured against its reference.

    python3 docs/results/scripts/imu_vertical_error.py REC [REC ...]

For each recording folder (imu.csv, truth.csv with the attitude columns): the IMU's specific
force turned into the local frame by the reference attitude, gravity removed, against the
reference's acceleration (central differences of the positions over +-0.1 s, twice); the
vertical difference over the airborne part (reference z > 0.3 m, so that take-off and
touch-down impacts stay out), averaged over blocks of T seconds that lie wholly in the air.
The spread of the block means is taken about their median, so a constant bias (which the
filters estimate) drops out, and robustly (1.4826 times their median absolute deviation),
since the motion capture jumps by 1-2 cm now and then (ifo002 at 43.58 s), which the double
difference turns into spikes of tens of m/s^2. For white noise of density q the block means
have standard deviation q / sqrt(T): the script prints that std and q = std sqrt(T), the
white-noise density that would explain it, for T = 1, 2 and 5 s (the airborne part holds
nine 5 s blocks; longer ones are too few to say anything). Only the vertical axis: the
horizontal ones carry the IMU's mounting angle against the reference's body frame, rotated
with the heading. Needs numpy.
"""
import csv
import sys

import numpy as np

G = 9.80665


def read(path):
    rows = list(csv.reader(open(path)))
    return np.array([[float(v) for v in r] for r in rows[1:]])


def vertical_error(rec):
    imu = read(rec + "/imu.csv")
    truth = read(rec + "/truth.csv")
    q = truth[:, 4:8].copy()
    # q and -q are one attitude: make the sequence continuous before interpolating it
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    t = imu[:, 0]
    keep = (t > truth[0, 0] + 0.5) & (t < truth[-1, 0] - 0.5)
    t, f = t[keep], imu[keep, 1:4]
    p = np.stack([np.interp(t, truth[:, 0], truth[:, i]) for i in (1, 2, 3)], 1)
    qi = np.stack([np.interp(t, truth[:, 0], q[:, i]) for i in range(4)], 1)
    x, y, z, w = (qi / np.linalg.norm(qi, axis=1)[:, None]).T
    # the third row of R_nb: the body axes' vertical components
    r3 = np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1)
    a_imu = np.einsum("ni,ni->n", r3, f) - G
    dt = np.median(np.diff(t))
    h = int(round(0.1 / dt))
    v = (p[2 * h :, 2] - p[: -2 * h, 2]) / (t[2 * h :] - t[: -2 * h])
    a_ref = (v[2 * h :] - v[: -2 * h]) / (t[3 * h : -h] - t[h : -3 * h])
    e = a_imu[2 * h : -2 * h] - a_ref
    airborne = p[2 * h : -2 * h, 2] > 0.3
    return np.where(airborne, e, np.nan), dt


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for rec in sys.argv[1:]:
        e, dt = vertical_error(rec)
        cells = []
        for T in (1, 2, 5):
            n = int(round(T / dt))
            k = len(e) // n
            blocks = e[: k * n].reshape(k, n).mean(1)
            blocks = blocks[~np.isnan(blocks)]
            std = 1.4826 * np.median(np.abs(blocks - np.median(blocks)))
            cells.append(f"T {T} s ({len(blocks)}): {std:.4f} m/s^2, q {std * np.sqrt(T):.4f}")
        print(rec, "|", " | ".join(cells))


if __name__ == "__main__":
    main()
