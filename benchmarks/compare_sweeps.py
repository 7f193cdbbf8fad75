"""Two sweeps of the same grid, run by run: do their power draws agree within their noise?

    python benchmarks/compare_sweeps.py docs/results/study/sweep_index.csv \
        docs/results/study/gpu_h200_2026-12-20/sweep_index.csv [--column power_torque_W]

Runs are matched on their grid point (the index's columns from the grid keys to the seed: for
the study dimension, speed, lifter, ball size, seed), not on the sweep's id (which includes
the device).  Printed per batch (dimension, ball size): the number
of runs, the mean and extreme relative difference of B against A, and the largest difference
in combined standard errors, z = (B - A) / sqrt(se_A^2 + se_B^2), where se is the run's own
standard error of its per-revolution means.  Two runs of the same physics on different
devices (or engines) differ by round-off that grows chaotically, so they agree as two
statistically independent runs do: |z| mostly below 2, rarely above 3.
"""

import argparse
import collections
import math
import sys

from warpmill.sweep import read_index


def load(path):
    """{grid point: row} of a sweep index's complete runs; the grid point is the tuple of the
    columns from the grid keys (after "id", "status") to "seed" (``sweep.write_index``)."""
    rows = read_index(path)
    cols = list(rows[0]) if rows else []
    key = cols[2:cols.index("seed") + 1] if "seed" in cols else []
    return {tuple(r[k] for k in key): r for r in rows if r.get("status") == "complete"}


def compare(a, b, column):
    """{(dimension, diameter): [(rel, z), ...]} over the grid points both sweeps completed."""
    out = collections.defaultdict(list)
    for key in sorted(set(a) & set(b)):
        va, vb = float(a[key][column]), float(b[key][column])
        sa, sb = float(a[key][column + "_stderr"]), float(b[key][column + "_stderr"])
        se = math.hypot(sa, sb)
        batch = (a[key].get("domain.dimension", ""), a[key].get("media.diameter", "nan"))
        out[batch].append(((vb - va) / va, (vb - va) / se if se > 0 else float("nan")))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--column", default="power_torque_W")
    args = ap.parse_args(argv)
    a, b = load(args.a), load(args.b)
    res = compare(a, b, args.column)
    print(f"{args.column}: {sum(map(len, res.values()))} runs in both "
          f"(A {len(a)}, B {len(b)} complete)")
    print(f"{'batch':<14} {'runs':>4} {'mean rel':>9} {'min rel':>9} {'max rel':>9} {'max |z|':>8} {'|z|>3':>6}")
    all_z = []
    for (dim, dia), v in sorted(res.items()):
        rel = [r for r, _ in v]
        z = [abs(q) for _, q in v if not math.isnan(q)]
        all_z += z
        print(f"{dim + ' ' + str(round(float(dia) * 1000)) + ' mm':<14} {len(v):>4} {100 * sum(rel) / len(rel):>8.2f}% "
              f"{100 * min(rel):>8.2f}% {100 * max(rel):>8.2f}% {max(z, default=float('nan')):>8.2f} "
              f"{sum(q > 3 for q in z):>6}")
    if all_z:
        print(f"all: {len(all_z)} runs, |z| > 2: {sum(q > 2 for q in all_z)}, |z| > 3: {sum(q > 3 for q in all_z)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
