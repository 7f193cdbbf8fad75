"""Ball order and memory locality: one settled bench case stepped from the same charge in four
ball orders (as settled, shuffled, Morton curve of cells, rows of cells), round robin in one
process, best window each:

    .venv/bin/python benchmarks/bench_order.py "slab 10 mm, 0.2 m slab (headline)" [STEPS] [ROUNDS]
"""
import time, sys
import numpy as np
import warpmill.bench as b
from warpmill.engine import Simulation
name = sys.argv[1]
cases = {c.name: c for c in b.CASES + [b.HEADLINE]}
sc = b.scenes_of(cases[name], "cpu")
ch = b.settled_charge(sc, "cpu", log=print)  # one world: positions as one array
x, v, w = ch["x"], ch["v"], ch["w"]
n = len(x)
cell = 2.2 * sc[0].max_diameter()
def morton_order(x):
    q = np.floor((x - x.min(0)) / cell).astype(np.int64)
    key = np.zeros(len(x), dtype=np.int64)
    for bit in range(10):
        for d in range(3):
            key |= ((q[:, d] >> bit) & 1) << (3 * bit + d)
    return np.argsort(key, kind="stable")
orders = {"as is": np.arange(n), "random": np.random.default_rng(1).permutation(n), "morton": morton_order(x),
          "y-x": np.lexsort((x[:, 0], np.floor(x[:, 1] / cell)))}
sims = {}
for k, o in orders.items():
    sim = Simulation(sc, positions=x[o], velocities=v[o], spins=w[o], threads=1, overlaps="allow")
    sim.set_omega([s.omega() for s in sc]); sim.set_liner_angle(ch["theta"])
    sim.step(200)
    sims[k] = sim
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 200
best = {k: 1e9 for k in sims}
for r in range(int(sys.argv[3]) if len(sys.argv) > 3 else 5):
    for k, sim in sims.items():
        t0 = time.perf_counter(); sim.step(steps); dt = time.perf_counter() - t0
        best[k] = min(best[k], dt / steps)
for k in sims:
    print(f"{name}: {k:8s} {1e6*best[k]:8.1f} us/step  {1e9*best[k]/n:6.1f} ns/ball-step  x{best[k]/best['as is']:.3f}")
