"""The CPU's ways of stepping one thread, timed against each other in one process, round robin:

    .venv/bin/python benchmarks/bench_launches.py ["2d 10 mm;slab 20 mm (0.2 m slab)"] [--steps 1000] [--rounds 6]

For each bench case (``warpmill bench``'s names, its cached settled charges), three Simulations
of the same turning charge: ``loop`` (the default: the threads' kernel alone, several steps a
launch, stopping after the step that sets a flag), ``launch`` (``steps_per_launch=1``: the pair
pass and the step kernel launched once a step from Python, flags after every step) and
``graphs`` (lazy flags and Warp's CPU graph of the K steps between looks).  Each round times
every Simulation for ``--steps`` steps in turn; the fastest round of each counts, so a noisy
VM's drift hits all three alike.  Prints us a step, ns a ball-step and rebuilds per 1000 steps.
"""

from __future__ import annotations

import argparse
import time

from warpmill import bench as b
from warpmill.engine import Simulation

MODES = {"loop": {}, "launch": {"steps_per_launch": 1}, "graphs": {"graphs": True}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="?", default="2d 30 mm (default run);2d 10 mm;slab 20 mm (0.2 m slab)",
                    help="bench case names, separated by ';'")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=6)
    args = ap.parse_args(argv)
    known = {c.name: c for c in b.CASES + [b.HEADLINE]}
    sims = {}
    for name in args.cases.split(";"):
        if name not in known:
            raise SystemExit(f"case {name!r}: one of {sorted(known)}")
        sc = b.scenes_of(known[name], "cpu")
        ch = b.settled_charge(sc, "cpu", log=lambda *a: None)
        for mode, kw in MODES.items():
            sim = Simulation(sc, positions=ch["x"], velocities=ch["v"], spins=ch["w"], threads=1, overlaps="allow",
                             **kw)
            sim.set_omega([s.omega() for s in sc])
            sim.set_liner_angle(ch["theta"])
            sim.step(300)
            sims[(name, mode)] = sim
    best = dict.fromkeys(sims, float("inf"))
    r0 = {k: s.n_rebuilds for k, s in sims.items()}
    for _ in range(args.rounds):
        for k, sim in sims.items():
            t0 = time.perf_counter()
            sim.step(args.steps)
            best[k] = min(best[k], time.perf_counter() - t0)
    for (name, mode), sim in sims.items():
        t, n = best[(name, mode)], sim.n_active
        rebuilds = (sim.n_rebuilds - r0[(name, mode)]) / (args.rounds * args.steps) * 1000
        print(f"{name:36s} {mode:7s} {n:6d} balls {t / args.steps * 1e6:9.1f} us/step "
              f"{t / args.steps / n * 1e9:7.1f} ns/ball-step  rebuilds/1000 steps {rebuilds:5.2f}", flush=True)
    for sim in sims.values():
        sim.close()


if __name__ == "__main__":
    main()
