"""Does the bench's quarter turn time a steady state?  (A diagnostic for the CPU.)

    .venv/bin/python benchmarks/bench_turn.py [--turns 0.25 2] [--rounds 2] [--steps 2000] [--skip "3d 10 mm"]

Each case of ``warpmill bench``'s ``dims`` group is timed (``warpmill.bench.time_case``, one
thread) from its charge after each of ``--turns`` revolutions (``settled_charge(turn=...)``,
cached), the turns alternating within each round in one process, so the VM's drift falls on
both.  ``--skip`` leaves out cases whose long turn takes too long to make (the 3d 10 mm mill's
two revolutions: ~20 minutes on one core).
"""

import argparse

from warpmill import bench as b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--turns", type=float, nargs="+", default=[0.25, 2.0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--skip", nargs="*", default=["3d 10 mm"])
    a = ap.parse_args(argv)
    for c in b.CASES:
        if c.group != "dims" or c.name in a.skip:
            continue
        sc = b.scenes_of(c, "cpu")
        charges = {t: b.settled_charge(sc, "cpu", log=print, turn=t) for t in a.turns}
        for rnd in range(a.rounds):
            for t in a.turns:
                r = b.time_case(sc, charges[t], "cpu", 1, a.steps)
                print(f"{c.name:40s} turn {t:4g} round {rnd}: {r['ns_per_ball_step']:7.1f} ns/ball-step, "
                      f"{r['rebuilds']} rebuilds", flush=True)


if __name__ == "__main__":
    main()
