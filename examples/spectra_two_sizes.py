"""Impact and dissipated energy spectra of 20 and 30 mm balls (the study's Figure 7).

    python examples/spectra_two_sizes.py [--quick] [--out DIR]

Runs the reference mill (45° lifters, 75 % of critical, 5 revolutions) with 20 mm and with 30 mm
balls, recording every collision (``run.events = true``; about 30 s on one core), and classes the
collisions of the steady state (revolutions 2-5) by energy, for ball-ball and ball-liner contacts:

* the **impact** energy spectrum: each collision's impact energy 1/2 m* v_n^2 at first touch;
* the **dissipated** energy spectrum: the energy each collision dissipated (normal and tangential
  dashpots and sliding), which is what the study's spectra speak of; its cumulative density ends
  at the dissipation-route power of the slice.

For each it prints the collision frequency, the energy density and the highest impact energies
(their ratio beside (20/30)^3 = 0.296: equal impact speeds), and writes DIR/spectra.png
(frequency f_i, energy density d_i = f_i I_i and cumulative D_j per class).  ``--quick`` (or the
environment variable WARPMILL_EXAMPLE_QUICK=1): 0.6 revolutions, a few seconds: a smoke test.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

import warpmill

SIZES_MM = (20, 30)
GROUPS = ("ball-ball", "ball-liner")
QUANTITIES = ("impact", "dissipated")


def settings(quick: bool) -> list[str]:
    """Overrides of the reference mill (45° lifters, 75 % of critical) for both sizes."""
    base = ["run.events=true"]
    return base + (["time.revolutions=0.6", "time.steady_start_rev=0.2", "time.settle=0.2"] if quick else [])


def steady_window(scene) -> tuple[float, float]:
    """The steady state in seconds: the drive starts after ``time.settle``."""
    return tuple(scene.time.settle + k * scene.revolution_period() for k in scene.steady_window())


def spectra_of(size_mm, overrides, per_decade=5):
    scene = warpmill.load_scene(None, overrides + [f"media.diameter={size_mm / 1000}"])
    res = warpmill.run(scene)
    window = steady_window(scene)
    return {"scene": scene, "result": res, "window": window,
            "spectra": warpmill.spectra_by_group(res.events, window, GROUPS, QUANTITIES, per_decade=per_decade),
            "highest": warpmill.highest_impact_energy(res.events, window, q=0.999)}


def plot(runs, path, title):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 7.5), dpi=100, layout="constrained")
    axs = fig.subplots(2, 3)
    cols = (("f", "collision frequency f_i (Hz)"), ("d", "energy density d_i = f_i I_i (W)"),
            ("D", "cumulative density D_j (W)"))
    for i, q in enumerate(QUANTITIES):
        for j, (key, label) in enumerate(cols):
            ax = axs[i, j]
            for k, (size, run) in enumerate(runs.items()):
                for g, ls in zip(GROUPS, ("-", "--")):
                    s = run["spectra"][g][q]
                    reg = s["regular"]
                    x, y = s["centre"][reg], s[key][reg]
                    ok = y > 0 if key != "D" else np.isfinite(y)
                    ax.plot(x[ok], y[ok], ls, marker="o", ms=3, color=f"C{k}", label=f"{size} mm, {g}")
            ax.set_xscale("log")
            ax.set_xlim(left=1e-8)  # below 10 nJ: grazing touches, no energy to speak of
            if key != "D":
                ax.set_yscale("log")
            ax.set_xlabel(("impact" if q == "impact" else "dissipated") + " energy class I_i (J)")
            ax.set_ylabel(label)
            ax.set_title(f"{q} energy spectrum", fontsize=10)
            ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="0.6 revolutions: seconds (a smoke test)")
    ap.add_argument("--out", default="spectra_two_sizes", help="output folder (default: spectra_two_sizes)")
    args = ap.parse_args(argv)
    quick = args.quick or os.environ.get("WARPMILL_EXAMPLE_QUICK", "") not in ("", "0")
    overrides = settings(quick)
    os.makedirs(args.out, exist_ok=True)
    runs = {size: spectra_of(size, overrides) for size in SIZES_MM}
    for size, run in runs.items():
        t_a, t_b = run["window"]
        summ = run["result"].summary
        p_slice = summ["power_dissipation_W_per_m"] * summ["slice_thickness_m"]
        print(f"{size} mm balls: {summ['n_balls']} balls, {summ['events']} collisions; steady window "
              f"{t_a:.2f}-{t_b:.2f} s; dissipation route {p_slice:.2f} W (slice)")
        for g in GROUPS:
            imp, dis = run["spectra"][g]["impact"], run["spectra"][g]["dissipated"]
            print(f"  {g:<10}  {imp['total']['rate']:8.1f} collisions/s; impact energy {imp['total']['power']:7.3f} W, "
                  f"dissipated {dis['total']['power']:7.3f} W; highest impact (99.9 %) "
                  f"{run['highest'][g]['quantile'] * 1000:.2f} mJ")
    h20, h30 = (runs[s]["highest"]["all"]["quantile"] for s in SIZES_MM)
    print(f"highest impact energies, 20 mm / 30 mm: {h20 / h30:.3f} (99.9 % quantile); (20/30)^3 = "
          f"{(20 / 30) ** 3:.3f}")
    scene = runs[SIZES_MM[-1]]["scene"]
    steady = scene.steady_window()
    png = plot(runs, os.path.join(args.out, "spectra.png"),
               f"impact (top) and dissipated (bottom) energy spectra, 45° lifters, "
               f"{scene.percent_critical():.0f} % critical, revolutions {steady[0]:g}–{steady[1]:g}"
               + (" (quick: not results)" if quick else ""))
    print(f"figure: {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
