"""Kernel speed: particle-steps per second, per dimension and thread count, and what
each physics feature costs when present (all measured in one run, so ratios compare).

Used by ``warpmill bench`` and ``benchmarks/bench_engine.py``.  Each case places the
charge, turns the mill at 75 % critical and times ``steps`` steps after a warm-up
(kernels compiled and cached first, first neighbour rebuilds done).
"""

from __future__ import annotations

import platform
import time

import numpy as np

from .engine import Simulation
from .scene import default_scene

ENGINE_CASES = [
    ("2d reference (30 mm)", ['domain.dimension="2d"']),
    ("2d 10 mm balls", ['domain.dimension="2d"', "media.diameter=0.01"]),
    ("slab reference (30 mm, 90 mm slab)", ['domain.dimension="slab"']),
    ("3d reference (30 mm, 0.4 m)", ['domain.dimension="3d"']),
    ("3d 15 mm balls", ['domain.dimension="3d"', "media.diameter=0.015"]),
]
BIG_CASES = [
    ("3d 10 mm balls", ['domain.dimension="3d"', "media.diameter=0.01"]),
    ("3d 5 mm balls", ['domain.dimension="3d"', "media.diameter=0.005"]),
    ("3d 1.2 m mill, 20 mm balls", ['domain.dimension="3d"', "mill.radius=0.6", "mill.length=1.2",
                                    "media.diameter=0.02"]),
]
FEATURE_BASE = ['domain.dimension="3d"', "media.diameter=0.02"]
FEATURE_CASES = [
    ("baseline: lifters, friction, verlet, float32", []),
    ("events logged", ["run.events=true"]),
    ("no friction (no tangential history)", ["materials.ball_ball.friction=0.0",
                                             "materials.ball_liner.friction=0.0"]),
    ("plain shell (no lifter code)", ['liner.kind="plain"']),
    ("symplectic Euler", ['time.integrator="symplectic_euler"']),
    ("float64", ['run.precision="float64"']),
]


def time_case(sets, device="cpu", threads=1, steps=2000):
    s = default_scene().with_overrides(sets + [f'run.device="{device}"'])
    sim = Simulation(s, threads=threads)
    sim.set_omega(s.omega())
    sim.step(200)
    sim.state_numpy()
    rebuilds0 = sim.n_rebuilds
    t0 = time.perf_counter()
    sim.step(steps)
    x = sim.state_numpy()[0]  # completes the work on any device
    dt = time.perf_counter() - t0
    if not np.all(np.isfinite(x)):
        raise RuntimeError(f"benchmark case {sets} went non-finite")
    n = sim.model.n_balls
    sim.close()
    return {"balls": n, "threads": sim.threads, "steps": steps, "seconds": dt,
            "particle_steps_per_s": n * steps / dt, "us_per_step": 1e6 * dt / steps,
            "rebuilds": sim.n_rebuilds - rebuilds0, "kernel": sim.features.label()}


def run_bench(device="cpu", steps=2000, big=False, features=True, log=print) -> dict:
    rows, feats = [], []
    thread_opts = (1, 2) if device == "cpu" else (1,)
    for name, sets in ENGINE_CASES + (BIG_CASES if big else []):
        for th in thread_opts:
            r = dict(time_case(sets, device, th, steps), case=name)
            rows.append(r)
            log(f"{name:38s} threads={r['threads']} balls={r['balls']:7d} "
                f"{r['particle_steps_per_s']:.3e} particle-steps/s  {r['us_per_step']:8.1f} us/step")
    if features:
        base = None
        for name, sets in FEATURE_CASES:
            r = dict(time_case(FEATURE_BASE + sets, device, 1, steps), case=name)
            base = base or r["us_per_step"]
            r["cost_vs_baseline"] = r["us_per_step"] / base
            feats.append(r)
            log(f"feature: {name:42s} {r['us_per_step']:8.1f} us/step  x{r['cost_vs_baseline']:.2f} "
                f"[{r['kernel']}]")
    return {"machine": platform.processor() or platform.machine(), "device": device, "steps": steps,
            "cases": rows, "features": feats}
