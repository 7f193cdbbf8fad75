"""Engine speed on what users run: a settled charge in a turning mill.

Used by ``warpmill bench`` and ``benchmarks/bench_engine.py``.  Each case first
settles its charge (``time.settle`` with the mill still, then ``TURN_REVOLUTIONS``
of the turning mill, or ``--turn``), keeps that state in a cache (``~/.cache/warpmill/bench``,
keyed by the scene), then restarts from it, steps ``WARM_STEPS`` (kernels
compiled, springs re-grown, lists rebuilt) and times ``steps`` steps of the turning
mill.  Where the time goes is measured per phase: the step kernel (ball-ball and
ball-liner contacts and the integration, fused into one launch), neighbour
rebuilds (hash grid + list), the host's flag checks and event drains; a probe
sample (energies, centre of mass, torque) is timed on its own.  What each
physics term costs comes from kernels built without it (the feature cases), all
in one run so ratios compare.

Groups: ``dims`` (2d / slab / 3d at 10, 20, 30 mm, the headline slab), ``sizes``
(3d mills of 1e3 .. 1e6 balls of 10 mm), ``batch`` (batches of 2D mills), ``precision``,
``terms`` (the step split into ball-ball, ball-liner and the rest, from kernels built
without each), ``features``; CPU cases on 1 and 2 threads.
"""

from __future__ import annotations

import hashlib
import math
import os
import platform
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scene import Scene, default_scene

TURN_REVOLUTIONS = 0.25
"""Revolutions (of the batch's slowest world) the settled charge turns before it is cached, by
default (``warpmill bench --turn``).  A quarter turn gives the charge its shoulder and toe, but
not yet the contacts of a steady state: one 2D mill of 10 mm balls at 65 % critical had 1.60
touching pairs a ball still, 0.16 at 0.01 revolution (the drive's start kicks the bed
apart), 0.22 at 0.25, 0.35 at 1 and 0.39 at 2 (2026-12-22); a steady state costs a step more
(``benchmarks/gpu_steady.py``: x1.19 for the 2D batch of 1e6 balls on an H100).  ``--turn 2``
times a steady state; its charges take longer to make, once (cached by the turn)."""
MAX_TURN_REVOLUTIONS = 20.0
"""The longest turn ``settled_charge`` accepts [revolutions]."""
WARM_STEPS = 300
"""Steps after a restart before timing (compilation, springs, first rebuilds)."""
CACHE_VERSION = 2


@dataclass
class Case:
    name: str
    sets: list
    group: str
    worlds: int = 1
    big: bool = False
    """Only with --big (GPU sizes)."""
    tags: dict = field(default_factory=dict)


def _size_case(n_target: int, big: bool) -> Case:
    """A 3d mill of about n_target balls of 10 mm: J = 30 %, length = diameter."""
    # 3d reference: 0.4 m mill, length 0.4 m, holds ~17 300 balls of 10 mm
    r = 0.2 * (n_target / 17300.0) ** (1.0 / 3.0)
    return Case(f"3d {n_target:.0e} balls of 10 mm (D = {2 * r:.2f} m)",
                ['domain.dimension="3d"', "media.diameter=0.01", f"mill.radius={r:.4f}", f"mill.length={2 * r:.4f}"],
                "sizes", big=big, tags={"target_balls": n_target})


HEADLINE = Case("slab 10 mm, 0.2 m slab (headline)",
                ['domain.dimension="slab"', "domain.slab_thickness=0.2", "media.diameter=0.01"], "dims")
CASES = [
    Case("2d 30 mm (default run)", ['domain.dimension="2d"'], "dims"),
    Case("2d 20 mm", ['domain.dimension="2d"', "media.diameter=0.02"], "dims"),
    Case("2d 10 mm", ['domain.dimension="2d"', "media.diameter=0.01"], "dims"),
    Case("slab 30 mm (90 mm slab)", ['domain.dimension="slab"'], "dims"),
    Case("slab 20 mm (0.2 m slab)", ['domain.dimension="slab"', "domain.slab_thickness=0.2",
                                     "media.diameter=0.02"], "dims"),
    HEADLINE,
    Case("3d 30 mm (0.4 m mill)", ['domain.dimension="3d"'], "dims"),
    Case("3d 20 mm", ['domain.dimension="3d"', "media.diameter=0.02"], "dims"),
    Case("3d 10 mm", ['domain.dimension="3d"', "media.diameter=0.01"], "dims"),
    _size_case(1000, False),
    _size_case(10000, False),
    _size_case(100000, True),
    _size_case(1000000, True),
    *[Case(f"2d 30 mm, batch of {k}", ['domain.dimension="2d"'], "batch", worlds=k, big=k > 256)
      for k in (1, 16, 256, 4096)],
    # a batch of 2D mills of a million balls (the GPU goal): 2560 worlds of 394 balls of 10 mm
    Case("2d 10 mm, batch of 2560 (1e6 balls)", ['domain.dimension="2d"', "media.diameter=0.01"], "batch",
         worlds=2560, big=True),
    Case("3d 20 mm float64", ['domain.dimension="3d"', "media.diameter=0.02", 'run.precision="float64"'],
         "precision"),
]
TERMS = [HEADLINE, Case("3d 30 mm (0.4 m mill)", ['domain.dimension="3d"'], "terms")]
"""Cases whose step is split into what each term costs (kernels built without it)."""
FEATURE_BASE = ['domain.dimension="3d"', "media.diameter=0.02"]
FEATURES = [
    ("baseline: lifters, friction, verlet, float32", []),
    ("events logged", ["run.events=true"]),
    ("no friction (no tangential history)", ["materials.ball_ball.friction=0.0", "materials.ball_liner.friction=0.0"]),
    ("plain shell (no lifter code)", ['liner.kind="plain"']),
    ("symplectic Euler", ['time.integrator="symplectic_euler"']),
]


def cache_dir() -> Path:
    return Path(os.environ.get("WARPMILL_BENCH_CACHE", Path.home() / ".cache" / "warpmill" / "bench"))


def scenes_of(case: Case, device: str) -> list[Scene]:
    """The scenes (one per world) of a case on ``device``."""
    s = default_scene().with_overrides(case.sets + [f'run.device="{device}"'])
    if case.worlds == 1:
        return [s]
    # worlds of one batch differ in speed and lifter, as a sweep's do
    out = []
    for k in range(case.worlds):
        pct = 60.0 + 30.0 * (k % 7) / 6.0
        out.append(s.with_overrides([f"mill.speed_percent_critical={pct}", f'liner.profile="{("45", "75", "90")[k % 3]}"',
                                     f"run.seed={k}"]))
    return out


def settled_charge(scenes: list[Scene], device: str, log=print, turn: float | None = None) -> dict:
    """Positions, velocities, spins and liner angles of the settled, turning charge of the
    batch after ``turn`` revolutions of its slowest world (default ``TURN_REVOLUTIONS``),
    computed once, then read from the cache."""
    from .engine import Simulation

    turn = TURN_REVOLUTIONS if turn is None else turn
    check_turn(turn)
    key = hashlib.sha1((f"v{CACHE_VERSION} turn={turn}\n" + "\n".join(
        s.with_overrides(['run.device="cpu"', "run.threads=1"]).to_toml() for s in scenes)).encode()).hexdigest()[:16]
    path = cache_dir() / f"{key}.npz"
    if path.exists():
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    t0 = time.perf_counter()
    sim = Simulation(scenes, device=device)
    settle = int(math.ceil(scenes[0].time.settle / sim.dt))
    sim.step(settle)
    sim.set_omega([s.omega() for s in scenes])
    period = max(s.revolution_period() for s in scenes)
    sim.step(int(math.ceil(turn * period / sim.dt)))
    x, v, w = sim.state_numpy()
    out = {"x": x, "v": v, "w": w, "theta": sim.liner_angle(), "steps": np.array(sim.step_index),
           "counts": np.bincount(sim.model.ball_world, minlength=sim.model.n_worlds)}
    sim.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **out)
    os.replace(tmp, path)
    log(f"  (settled {sim.model.n_balls} balls in {sim.step_index} steps, {time.perf_counter() - t0:.0f} s; cached)")
    return out


def check_turn(turn, name: str = "turn") -> None:
    """Refuse a turn before timing outside (0, ``MAX_TURN_REVOLUTIONS``] revolutions."""
    if not (isinstance(turn, (int, float)) and math.isfinite(turn) and 0.0 < turn <= MAX_TURN_REVOLUTIONS):
        raise ValueError(f"{name} = {turn!r}: must be in (0, {MAX_TURN_REVOLUTIONS:g}] revolutions")


def charge_positions(charge: dict) -> list[np.ndarray]:
    """The settled charge's positions as ``Simulation`` takes them: one array per world."""
    return np.split(charge["x"], np.cumsum(charge["counts"])[:-1])


def _sync(sim):
    import warp as wp

    if not sim.device.is_cpu:
        wp.synchronize_device(sim.device)


def time_case(scenes: list[Scene], charge: dict, device: str = "cpu", threads: int = 1, steps: int = 2000,
              compile_out: tuple = (), engine: dict | None = None) -> dict:
    """Time ``steps`` steps of the turning mill from the settled charge, per phase
    (``compile_out``: terms left out of the kernels, to time what they cost; ``engine``: more
    Simulation options)."""
    import warp as wp

    from .engine import Simulation
    from .run import Probe

    dev = wp.get_device(device)
    pool = dev.is_cuda and wp.is_mempool_enabled(dev)
    pool0 = wp.get_mempool_used_mem_current(dev) if pool else 0
    sim = Simulation(scenes, positions=charge_positions(charge), velocities=charge["v"], spins=charge["w"], threads=threads,
                     overlaps="allow", device=device, compile_out=compile_out, **(engine or {}))
    sim.set_omega([s.omega() for s in scenes])
    sim.set_liner_angle(charge["theta"])
    sim.step(WARM_STEPS)
    _sync(sim)
    # what the device's memory pool holds for this simulation, measured (None off a GPU pool)
    pool_bytes = int(wp.get_mempool_used_mem_current(dev) - pool0) if pool else None
    timers = Counter()
    build = sim.build_neighbors

    def timed_build():
        t = time.perf_counter()
        build()
        _sync(sim)
        timers["neighbor_build"] += time.perf_counter() - t

    sim.build_neighbors = timed_build
    rebuilds0 = sim.n_rebuilds
    t0 = time.perf_counter()
    sim.step(steps)
    _sync(sim)
    total = time.perf_counter() - t0
    probe = Probe(sim)
    t1 = time.perf_counter()
    probe.sample()
    sample_s = time.perf_counter() - t1
    x = sim.state_numpy()[0]
    if not np.all(np.isfinite(x)):
        raise RuntimeError(f"benchmark case went non-finite: {scenes[0].to_dict()}")
    n = sim.model.n_balls
    memory = sim.memory_bytes()
    traffic = sim.step_traffic_bytes()
    sim.close()
    step_s = total - timers["neighbor_build"]
    return {"balls": n, "worlds": len(scenes), "threads": sim.threads, "steps": steps, "seconds": total,
            "particle_steps_per_s": n * steps / total, "us_per_step": 1e6 * total / steps,
            "ns_per_ball_step": 1e9 * total / (steps * n), "rebuilds": sim.n_rebuilds - rebuilds0,
            "phases_us_per_step": {"step_kernel_and_host": 1e6 * step_s / steps,
                                   "neighbor_build": 1e6 * timers["neighbor_build"] / steps,
                                   "probe_sample_us_each": 1e6 * sample_s},
            "kernel": sim.features.label(), "dt_s": sim.dt, "graphs": sim.graphs,
            "engine": {"pair_list": sim.pair_list, "device_loop": sim.device_loop, "list_layout": sim.list_layout,
                       "kernels": sim.features.label()},
            "bytes_per_ball": memory["per_ball"], "memory_bytes": memory, "device_pool_bytes": pool_bytes,
            "traffic_bytes_per_ball_step": traffic}


def time_terms(scenes: list[Scene], charge: dict, device: str = "cpu", repeats: int = 100) -> dict:
    """What each term of a step costs [us], each kernel timed on one frozen state of the
    turning charge (``Simulation.kernel_times``): ball-ball (the half list's pair pass; on a
    full list the step less the step built without ball-ball), ball-liner (the step less the
    step built without the liner, on the same state), integration and the rest (the step
    built without both), and one rebuild of the list.  Every variant restarts from the same
    state of the warmed, turning charge and takes one step (springs one step old)."""
    from .engine import Simulation

    def sim_at(x, v, w, compile_out=()):
        sim = Simulation(scenes, positions=x, velocities=v, spins=w, threads=1, overlaps="allow", device=device,
                         compile_out=compile_out)
        sim.set_omega([s.omega() for s in scenes])
        sim.set_liner_angle(theta)
        return sim

    theta = charge["theta"]
    warm = sim_at(charge_positions(charge), charge["v"], charge["w"])
    warm.step(WARM_STEPS)
    theta, state = warm.liner_angle(), warm.state_numpy()
    warm.close()
    kt, steps = {}, {}
    for name, co in (("full", ()), ("no_liner", ("liner",)), ("no_ball_ball", ("ball_ball",)),
                     ("neither", ("liner", "ball_ball"))):
        sim = sim_at(charge_positions({"x": state[0], "counts": charge["counts"]}), *state[1:], compile_out=co)
        sim.step(1)  # every variant from the same state, its springs one step old
        t = sim.kernel_times(repeats)
        if name == "full":
            kt, half, n = t, sim.half_list, sim.model.n_balls
        steps[name] = t["step"] + t.get("pairs", 0.0)
        sim.close()
    step = steps["full"]
    out = {"balls": n, "pair_list": "half" if half else "full",
           "kernels_us": {k: 1e6 * v for k, v in kt.items()}, "variants_us": {k: 1e6 * v for k, v in steps.items()},
           "step_us": 1e6 * step, "ball_liner_us": 1e6 * (step - steps["no_liner"]),
           "ball_ball_us": 1e6 * (kt["pairs"] if "pairs" in kt else step - steps["no_ball_ball"]),
           "integration_and_rest_us": 1e6 * steps["neither"], "neighbor_build_us": 1e6 * kt["neighbor_build"]}
    return out


def measure_bandwidth(device: str, nbytes: int = 1 << 30, repeats: int = 20) -> float:
    """The card's device-to-device copy bandwidth [bytes/s], counting bytes read plus written
    (a 1 GiB copy, median of ``repeats``, timed with CUDA events)."""
    import warp as wp

    n = nbytes // 4
    a = wp.zeros(n, dtype=wp.float32, device=device)
    b = wp.zeros(n, dtype=wp.float32, device=device)
    wp.copy(b, a)
    times = []
    for _ in range(repeats):
        e0, e1 = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
        wp.record_event(e0)
        wp.copy(b, a)
        wp.record_event(e1)
        wp.synchronize_device(device)
        times.append(wp.get_event_elapsed_time(e0, e1) * 1e-3)
    return 2.0 * nbytes / float(np.median(times))


def machine() -> dict:
    import warp as wp

    info = {"machine": platform.machine(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "warp": wp.__version__, "numpy": np.__version__}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def run_bench(device: str = "cpu", steps: int = 2000, big: bool = False, groups=None, threads=None,
              features: bool = True, engine: dict | None = None, log=print, turn: float | None = None) -> dict:
    """All cases of ``groups`` (default: every group) on ``device``; returns the results.
    ``engine``: options of the timed Simulations (pair_list, device_loop, list_layout);
    ``turn``: revolutions each charge turns before it is timed (``settled_charge``)."""
    import warp as wp

    turn = TURN_REVOLUTIONS if turn is None else turn
    check_turn(turn)
    dev = wp.get_device(device)
    is_cpu = dev.is_cpu
    thread_opts = threads or ((1, 2) if is_cpu else (1,))
    bandwidth = None if is_cpu else measure_bandwidth(device)
    rows = []
    for case in CASES:
        if (groups and case.group not in groups) or (case.big and not big):
            continue
        scenes = scenes_of(case, device)
        log(f"{case.name}")
        charge = settled_charge(scenes, device, log, turn)
        for th in thread_opts:
            r = dict(time_case(scenes, charge, device, th, steps, engine=engine), case=case.name, group=case.group,
                     **case.tags)
            if bandwidth:
                r["memory_floor_ns_per_ball_step"] = 1e9 * r["traffic_bytes_per_ball_step"] / bandwidth
                r["times_memory_floor"] = r["ns_per_ball_step"] / r["memory_floor_ns_per_ball_step"]
            rows.append(r)
            log(f"  threads={r['threads']} balls={r['balls']:8d} {r['particle_steps_per_s']:.3e} particle-steps/s "
                f"{r['us_per_step']:9.1f} us/step {r['ns_per_ball_step']:7.1f} ns/ball-step "
                f"(rebuild {r['phases_us_per_step']['neighbor_build']:.1f} us/step, {r['rebuilds']} rebuilds, "
                f"{r['bytes_per_ball']:.0f} B/ball"
                + (f" ({r['device_pool_bytes'] / r['balls']:.0f} in the device pool)" if r["device_pool_bytes"] else "")
                + f", {r['traffic_bytes_per_ball_step']:.0f} B moved a ball-step"
                + (f", x{r['times_memory_floor']:.1f} the memory floor" if bandwidth else "") + ")")
    terms = []
    if not groups or "terms" in groups:
        for case in TERMS:
            scenes = scenes_of(case, device)
            log(f"terms: {case.name}")
            charge = settled_charge(scenes, device, log, turn)
            r = {"case": case.name, **time_terms(scenes, charge, device)}
            terms.append(r)
            log(f"  step {r['step_us']:.1f} us: ball-ball {r['ball_ball_us']:.1f}, ball-liner {r['ball_liner_us']:.1f}, "
                f"integration + memory {r['integration_and_rest_us']:.1f} us; a list rebuild "
                f"{r['neighbor_build_us']:.0f} us (1 thread, {r['pair_list']} list)")
    feats = []
    if features and (not groups or "features" in groups):
        base = None
        for name, sets in FEATURES:
            case = Case(name, FEATURE_BASE + sets, "features")
            scenes = scenes_of(case, device)
            log(f"feature: {name}")
            r = dict(time_case(scenes, settled_charge(scenes, device, log, turn), device, 1, steps), case=name)
            base = base or r["us_per_step"]
            r["cost_vs_baseline"] = r["us_per_step"] / base
            feats.append(r)
            log(f"  {r['us_per_step']:8.1f} us/step  x{r['cost_vs_baseline']:.2f} [{r['kernel']}]")
    return {"machine": machine(), "device": str(dev), "bandwidth_bytes_per_s": bandwidth, "steps": steps,
            "warm_steps": WARM_STEPS,
            "turn_revolutions_before_timing": turn, "cases": rows, "terms": terms, "features": feats}


def plot_bench(res: dict, path: str) -> None:
    """Particle-steps per second against the number of balls, one line per group and
    thread count (log-log: linear growth of the cost with N is a flat line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    series = {}
    for r in res["cases"]:
        series.setdefault((r["group"], r["threads"]), []).append((r["balls"], r["particle_steps_per_s"], r["case"]))
    for (group, th), pts in sorted(series.items()):
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=f"{group}, {th} thread(s)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("balls (all worlds)")
    ax.set_ylabel("particle-steps per second")
    m = res["machine"]
    ax.set_title(f"warpmill bench on {res['device']} ({m.get('cpu_model', m['processor'])[:40]}), settled turning charges",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
