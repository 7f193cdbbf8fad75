"""The kernels of a step on one frozen state of the study's longest runs, per variant of the
physics compiled in (a diagnostic for the CPU; one process, one thread):

    python benchmarks/frozen_variants.py [--speed 10] [--worlds 16] [--rounds 4]

The study's 2d 10 mm world with 45° lifters at ``--speed`` % of critical (its 10 % runs are the
study's longest: 7.66 M steps) is settled (0.5 s) and turned (0.3 s), copied ``--worlds`` times
into one batch (so a launch's fixed cost is spread over thousands of balls), and frozen.  Each
variant is built on that state and times its kernels with ``Simulation.kernel_times`` (each
launch reads the same state), best of ``--rounds``: the pair pass and the step kernel (the
liner, integration) in ns a ball.  Variants: the study's scene; without events; without
friction; a plain shell; no liner (``compile_out``).

2-core VM, 2026-12-20, 10 % critical x16 (6 304 balls, 1.5 touching pairs a ball): pairs 87.5,
step 44.1 ns a ball; without events 80.1 / 43.7; without friction 41.2 / 35.9.  The liner skip
(``kernels/step.near_liner``, run at the revisions before and after it): step kernel 50.0 and
49.7 -> 41.2 and 42.3 ns a ball with lifters, 37.2 and 40.9 -> 29.9 and 30.0 with a plain
shell; 19.5 without a liner.

The 2D law on two components (``kernels/law.py``, 27c1acf), against the revision before
(9112936), both at once on the two cores (``--variants study``, pinned with taskset, the cores
swapped between rounds; three pairs of rounds, 08:16-09:52): pair pass 100.6 -> 96.7,
87.6 -> 75.0, 97.5 -> 92.7, 87.0 -> 76.5, 88.7 -> 75.9, 87.2 -> 80.3 ns a ball (-4 to -14 %,
median -9 %); the step kernel unchanged within noise.
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--worlds", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--variants", nargs="+", help="only these variants (default: all)")
    a = ap.parse_args(argv)
    from warpmill.engine import Simulation
    from warpmill.report.study import study_scenes

    s = [s for s in study_scenes() if s.domain.dimension == "2d" and s.media.diameter == 0.01
         and s.liner.profile == "45" and s.mill.speed_percent_critical == a.speed][0]
    W = a.worlds
    base = Simulation([s] * W, threads=1)
    base.step(int(0.5 / base.dt))
    base.set_omega([s.omega()] * W)
    base.step(int(0.3 / base.dt))
    x, v, w = base.state_numpy()
    bw = base.model.ball_world
    n = len(x)

    def per(arr):
        return [arr[bw == k] for k in range(W)]

    ii, jj = base.neighbor_pairs()
    r = base.model.radius
    touching = (np.linalg.norm(x[ii] - x[jj], axis=1) < r[ii] + r[jj]).sum() / 2 / n
    print(f"2d 10 mm, 45° lifters, {a.speed:g} % critical x {W}: {n} balls, {touching:.2f} touching pairs a ball")
    variants = {"study": ([s], ()), "no events": ([s.with_overrides(["run.events=false"])], ()),
                "no friction": ([s.with_overrides(["run.events=false", "materials.ball_ball.friction=0",
                                                   "materials.ball_liner.friction=0"])], ()),
                "plain shell": ([s.with_overrides(['liner.kind="plain"'])], ()), "no liner": ([s], ("liner",))}
    if a.variants:
        variants = {k: variants[k] for k in a.variants}
    sims = {}
    for name, (sc, off) in variants.items():
        sim = Simulation(sc * W, threads=1, positions=per(x), velocities=per(v), spins=per(w), compile_out=off,
                         overlaps="allow")
        sim.set_omega([s.omega()] * W)
        sim.step(2)
        sims[name] = sim
    best = {}
    for _ in range(a.rounds):
        for name, sim in sims.items():
            for k, t in sim.kernel_times(repeats=300).items():
                best[(name, k)] = min(best.get((name, k), float("inf")), t)
    for name in sims:
        print(f"  {name:12s} pairs {1e9 * best.get((name, 'pairs'), 0.0) / n:6.1f}  step "
              f"{1e9 * best[(name, 'step')] / n:6.1f} ns a ball")


if __name__ == "__main__":
    main()
