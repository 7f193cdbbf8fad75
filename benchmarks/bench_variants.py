"""What each term of a settled bench case costs on the CPU: the case stepped from one settled
charge with the scene's variants (events, no friction, plain shell) and the kernels built without
ball-ball, without the liner and without both, round robin in one process, best window each:

    .venv/bin/python benchmarks/bench_variants.py "2d 10 mm" [STEPS] [ROUNDS]
"""
import sys
import time
import warpmill.bench as b
from warpmill.engine import Simulation
name = sys.argv[1]
cases = {c.name: c for c in b.CASES + [b.HEADLINE]}
sc0 = b.scenes_of(cases[name], "cpu")
ch = b.settled_charge(sc0, "cpu", log=print)
variants = {"base": [], "events": ["run.events=true"],
            "no friction": ["materials.ball_ball.friction=0.0", "materials.ball_liner.friction=0.0"],
            "plain shell": ['liner.kind="plain"']}
sims = {}
for k, sets in variants.items():
    sc = [s.with_overrides(sets) for s in sc0]
    sim = Simulation(sc, positions=b.charge_positions(ch), velocities=ch["v"], spins=ch["w"], threads=1, overlaps="allow")
    sim.set_omega([s.omega() for s in sc]); sim.set_liner_angle(ch["theta"])
    sim.step(300)
    sims[k] = sim
for k, co in (("no ball-ball", ("ball_ball",)), ("no liner", ("liner",)), ("neither", ("ball_ball", "liner"))):
    sim = Simulation(sc0, positions=b.charge_positions(ch), velocities=ch["v"], spins=ch["w"], threads=1, overlaps="allow", compile_out=co)
    sim.set_omega([s.omega() for s in sc0]); sim.set_liner_angle(ch["theta"]); sim.step(300); sims[k] = sim
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
best = {k: 1e9 for k in sims}
for r in range(int(sys.argv[3]) if len(sys.argv) > 3 else 6):
    for k, sim in sims.items():
        t0 = time.perf_counter(); sim.step(steps); best[k] = min(best[k], (time.perf_counter() - t0) / steps)
n = sims["base"].model.n_balls
for k in sims:
    print(f"{name}: {k:16s} {1e9*best[k]/n:6.1f} ns/ball-step  x{best[k]/best['base']:.3f}  rebuilds {sims[k].n_rebuilds} steps {sims[k].step_index}")
