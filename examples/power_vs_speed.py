"""Power draw against mill speed for the three lifter profiles (the study's Figure 3, 30 mm balls).

    python examples/power_vs_speed.py [--quick] [--out DIR] [--workers N]

A sweep (``warpmill.sweep``) of the reference mill over 10-100 % of critical speed x 45°, 75°
and 90° lifters: 30 runs of 5 revolutions, the power averaged over revolutions 2-5 (roughly
5 minutes on 2 cores, estimated from short runs; the slow speeds take longest).  It prints the torque-route power for the mill length (W) with its
standard error, and writes DIR/power_vs_speed.png; the runs are kept in DIR/sweep (a second call
reuses them).  ``--quick`` (or the environment variable WARPMILL_EXAMPLE_QUICK=1): 2 speeds and
0.6 revolutions, a few seconds: a smoke test of the script, not results.
"""

from __future__ import annotations

import argparse
import math
import os

import warpmill

LIFTERS = ("45", "75", "90")


def settings(quick: bool) -> tuple[list[str], dict]:
    """(overrides of the reference mill, the sweep's grid)."""
    if quick:
        return (["time.revolutions=0.6", "time.steady_start_rev=0.2", "time.settle=0.2"],
                {"mill.speed_percent_critical": [50, 80], "liner.profile": list(LIFTERS)})
    return [], {"mill.speed_percent_critical": "10:100:10", "liner.profile": list(LIFTERS)}


def power_table(rows) -> dict:
    """{lifter: [(speed %, P W, stderr W)]} from the sweep's index rows, by speed."""
    out = {lf: [] for lf in LIFTERS}
    for r in rows:
        if r["status"] == "complete":
            e = r["power_torque_W_stderr"]
            out[str(r["liner.profile"])].append((float(r["mill.speed_percent_critical"]), float(r["power_torque_W"]),
                                                 math.nan if e is None else float(e)))
    return {lf: sorted(v) for lf, v in out.items()}


def plot(table, path, title):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.5), dpi=110, layout="constrained")
    ax = fig.subplots()
    for (lf, pts), marker in zip(table.items(), "os^"):
        if pts:
            x, p, e = zip(*pts)
            ax.errorbar(x, p, yerr=[0 if math.isnan(v) else v for v in e], marker=marker, capsize=3,
                        label=f"{lf}° lifters")
    ax.set_xlabel("mill speed (% of critical)")
    ax.set_ylabel("power draw, torque route (W, mill length 0.4 m)")
    ax.set_xlim(0, 105)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    ax.set_title(title, fontsize=10)
    fig.savefig(path)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 speeds, 0.6 revolutions: seconds (a smoke test)")
    ap.add_argument("--out", default="power_vs_speed", help="output folder (default: power_vs_speed)")
    ap.add_argument("--workers", type=int, help="Dask worker processes (default: the cores)")
    args = ap.parse_args(argv)
    quick = args.quick or os.environ.get("WARPMILL_EXAMPLE_QUICK", "") not in ("", "0")
    overrides, grid = settings(quick)
    base = warpmill.load_scene(None, overrides)
    os.makedirs(args.out, exist_ok=True)
    rows = warpmill.sweep(grid, os.path.join(args.out, "sweep"), base=base, workers=args.workers)
    table = power_table(rows)
    print("power draw, torque route (W, whole mill length; ± standard error over the steady revolutions, "
          "where there are two or more)")
    print("speed %   " + "".join(f"{lf + '° lifters':>20}" for lf in LIFTERS))
    for v in sorted({s for pts in table.values() for s, _, _ in pts}):
        cells = []
        for lf in LIFTERS:
            p = [(pp, e) for s, pp, e in table[lf] if s == v]
            if not p:
                cells.append(f"{'—':>18}")
            else:
                err = f" ± {p[0][1]:.1f}" if math.isfinite(p[0][1]) else ""
                cells.append(f"{p[0][0]:8.1f}{err:<10}")
        print(f"{v:7g}   " + "  ".join(cells))
    steady = base.steady_window()
    png = plot(table, os.path.join(args.out, "power_vs_speed.png"),
               f"reference mill, 30 mm balls, revolutions {steady[0]:g}–{steady[1]:g}" + (" (quick: not results)"
                                                                                       if quick else ""))
    print(f"figure: {png}; {rows.failed} failed runs; runs in {rows.outdir or os.path.join(args.out, 'sweep')}")
    return 1 if rows.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
