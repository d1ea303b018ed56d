#!/usr/bin/env python3
"""How well a run's stated position uncertainty fits its error.

    python3 docs/results/scripts/stated_sigma.py RUN [RUN ...]

For every trajectory_M.csv of each run folder (written by `aoifusion run` on a recording with
a reference) that has the `sigma_x_m, sigma_y_m, sigma_z_m` columns: over all grid steps with
an estimate, a reference and a sigma, and over the three axes, the mean of e^2 / sigma^2 (1
for a covariance that fits; above 1, the method claims more than it has) and the share of
axis errors within 2 sigma (95.4 % for a Gaussian error that fits). Whole recording, not only
the test segment, as whole_flight_rmse.py.
"""
import csv
import glob
import os
import sys


def consistency(path):
    z, within = [], 0
    for r in csv.DictReader(open(path, newline="")):
        if not (r.get("x") and r.get("ref_x") and r.get("sigma_x_m")):
            continue
        for a in "xyz":
            e = float(r[a]) - float(r["ref_" + a])
            s = float(r["sigma_%s_m" % a])
            z.append(e * e / (s * s))
            within += abs(e) <= 2.0 * s
    if not z:
        return None
    return len(z) // 3, sum(z) / len(z), within / len(z)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for run in sys.argv[1:]:
        for path in sorted(glob.glob(os.path.join(run, "trajectory_*.csv"))):
            c = consistency(path)
            if c is None:
                continue
            method = os.path.basename(path)[len("trajectory_"):-len(".csv")]
            print("%s\t%s\t%d steps\tmean e^2/sigma^2 %.2f\twithin 2 sigma %.0f %%"
                  % (run, method, c[0], c[1], 100.0 * c[2]))


if __name__ == "__main__":
    main()
