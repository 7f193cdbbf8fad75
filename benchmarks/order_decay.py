"""How fast a turning 3D charge loses the fill's memory order (a diagnostic for sorting the balls):

    python benchmarks/order_decay.py [--balls 10000] [--settle 0.3] [--revolutions 1] [--every 0.1]

A 3D mill of ``--balls`` balls of 10 mm (``warpmill.bench``'s size cases) is filled, settled
for ``--settle`` s, then turned.  Every ``--every`` revolution the listed pairs (i, j) of the
Verlet list are read, and their index distance |i - j| is summarised as its median and the
fraction of pairs farther apart than 32 and 1 024 indices (a GPU warp; a block of memory a
cache keeps near).  The same is printed for the balls shuffled at random (where |i - j| has
median ~0.29 N) and sorted by cell.  On one H100 a shuffled 1e6-ball charge stepped 1.71x
slower than the fill's order (``benchmarks/results_h100_gpu_order_2026-12-22.log``): how far
a real run drifts toward the shuffled figure says whether the engine must sort its balls.
"""

import argparse

import numpy as np


def pair_distance(sim, perm=None):
    """(median |i - j|, fraction > 32, fraction > 1024) over the listed pairs; ``perm``: new
    index of each ball (None: as stored)."""
    lst = sim.lists[sim.nlist]
    nbr, count = lst.nbr.numpy(), np.minimum(lst.count.numpy(), lst.nbr.shape[1])
    n = len(count)
    cols = np.arange(nbr.shape[1])[None, :] < count[:, None]
    i = np.repeat(np.arange(n)[:, None], nbr.shape[1], axis=1)[cols]
    j = nbr[cols]
    if perm is not None:
        i, j = perm[i], perm[j]
    d = np.abs(i - j)
    return float(np.median(d)), float(np.mean(d > 32)), float(np.mean(d > 1024))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--balls", type=int, default=10000)
    ap.add_argument("--settle", type=float, default=0.3)
    ap.add_argument("--revolutions", type=float, default=1.0)
    ap.add_argument("--every", type=float, default=0.1)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args(argv)
    from gpu_order import order_of  # this folder's (the script's own folder is on sys.path)
    from warpmill.bench import _size_case, scenes_of
    from warpmill.engine import Simulation

    scenes = scenes_of(_size_case(a.balls, False), a.device)
    sim = Simulation(scenes, device=a.device)
    n = sim.model.n_balls
    rng = np.random.default_rng(0)
    print(f"{n} balls; |i - j| of listed pairs: median, fraction > 32, fraction > 1024", flush=True)

    def show(label):
        order = order_of({"x": sim.state_numpy()[0], "counts": [n]}, "by cell", float(scenes[0].media.diameter))
        by_cell = np.empty(n, dtype=np.int64)
        by_cell[order] = np.arange(n)  # the new index of each ball
        rows = [("as stored", None), ("shuffled", rng.permutation(n)), ("by cell", by_cell)]
        print(f"{label}: " + "; ".join("%s %.0f, %.3f, %.3f" % ((k,) + pair_distance(sim, p)) for k, p in rows),
              flush=True)

    sim.step(int(np.ceil(a.settle / sim.dt)))
    show(f"settled {a.settle:g} s")
    sim.set_omega([s.omega() for s in scenes])
    period = scenes[0].revolution_period()
    per = int(np.ceil(a.every * period / sim.dt))
    turned = 0.0
    while turned < a.revolutions - 1e-9:
        sim.step(per)
        turned += a.every
        show(f"{turned:.2f} rev")
    sim.close()


if __name__ == "__main__":
    main()
