"""Engine speed: particle-steps per second of the reference mill, per dimension and
thread count, measured in one run so the ratios compare like with like.

    python benchmarks/bench_engine.py [--device cpu|cuda:0] [--steps N] [--out FILE.json]

Each case settles nothing: it places the charge, turns the mill at 75 % critical
and times ``steps`` steps after a warm-up (kernels compiled and cached first).
"""

import argparse
import json
import platform
import time

import numpy as np

from warpmill.engine import Simulation
from warpmill.scene import default_scene

CASES = [
    ("2d reference (30 mm)", ["domain.dimension=\"2d\""]),
    ("2d 10 mm balls", ["domain.dimension=\"2d\"", "media.diameter=0.01"]),
    ("slab reference (30 mm, 90 mm slab)", ["domain.dimension=\"slab\""]),
    ("3d reference (30 mm, 0.4 m)", ["domain.dimension=\"3d\""]),
    ("3d 15 mm balls", ["domain.dimension=\"3d\"", "media.diameter=0.015"]),
]
BIG_CASES = [
    ("3d 10 mm balls", ["domain.dimension=\"3d\"", "media.diameter=0.01"]),
    ("3d 5 mm balls", ["domain.dimension=\"3d\"", "media.diameter=0.005"]),
    ("3d 1.2 m mill, 20 mm balls", ["domain.dimension=\"3d\"", "mill.radius=0.6", "mill.length=1.2",
                                    "media.diameter=0.02"]),
]


def time_case(sets, device, threads, steps):
    s = default_scene().with_overrides(sets + [f'run.device="{device}"'])
    sim = Simulation(s, threads=threads)
    sim.set_omega(s.omega())
    sim.step(200)  # warm-up: compile, first rebuilds
    if not sim.device.is_cpu:
        import warp as wp

        wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    sim.step(steps)
    x = sim.state_numpy()[0]  # forces completion on any device
    dt = time.perf_counter() - t0
    assert np.all(np.isfinite(x))
    n = sim.model.n_balls
    sim.close()
    return {"balls": n, "threads": sim.threads, "steps": steps, "seconds": dt,
            "particle_steps_per_s": n * steps / dt, "us_per_step": 1e6 * dt / steps,
            "rebuilds": sim.n_rebuilds}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--out")
    p.add_argument("--big", action="store_true", help="add large 3D mills (GPU sizes)")
    args = p.parse_args()
    rows = []
    thread_opts = (1, 2) if args.device == "cpu" else (1,)
    for name, sets in CASES + (BIG_CASES if args.big else []):
        for th in thread_opts:
            r = time_case(sets, args.device, th, args.steps)
            r["case"] = name
            rows.append(r)
            print(f"{name:38s} threads={r['threads']} balls={r['balls']:6d} "
                  f"{r['particle_steps_per_s']:.3e} particle-steps/s  {r['us_per_step']:.1f} us/step", flush=True)
    info = {"machine": platform.processor() or platform.machine(), "device": args.device, "cases": rows}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(info, f, indent=2)


if __name__ == "__main__":
    main()
