"""Work-precision report (``warpmill accuracy``): error against run time, per time step,
precision and integrator.

Each case is one time step t_c/N (N steps per contact), one precision and one integrator; all
cases run in one process, and each records the CPU time and the wall time of its stepping
(Simulation construction, kernel compilation and the benchmarks' read-outs excluded; the
mill's frame collection, a few hundred copies, included). CPU time is the default cost axis:
on a shared machine it is not inflated by other work, and a case runs on one core.

* ``head_on``: 256 head-on impacts of two 30 mm discs (no gravity, no friction, e = 0.4 of
  Table 1) at contact phases spread over a step: mean and worst restitution against e (exact
  for the unclipped linear law), contact duration against t_c = pi / (omega_n sqrt(1 - zeta^2)).
* ``energy``: 40 discs with random velocities in a plain drum, e = 1, mu = 0, under gravity,
  for 0.6 s (about a thousand collisions): worst |E(t) - E(0)| / KE(0), E the kinetic +
  potential + elastic energy.
* ``incline_roll`` / ``incline_slide``: a disc released at rest on a floor tilted 20 deg
  (rolls: a = g sin / (1 + k), k = I/(m r^2) = 1/2) and 60 deg (slides: a = g (sin - mu cos)),
  mu = 0.3; a = slope of the downhill velocity fitted over t > 20 ms.
* ``mill``: the reference mill (2D, 75 % critical, 45 deg lifters, 30 mm balls, J = 30 %):
  steady power (torque route), energy bookkeeping (W - D - dE) / W, bulk toe and shoulder,
  against a reference run at the finest step in float64 with Verlet, on the same seeds. Noise
  floor: the standard error of the difference of two independent runs of this length,
  sqrt(2) x the reference's standard error (the larger of the revolution spread and the seed
  spread, each pooled over all cases); below it a smaller step cannot be seen to help.

A step above t_c/10 needs ``time.force_dt``; a case that blows up (a guard trips, the state
goes non-finite, an impact gains energy) is recorded with status "unstable" and its message.
See docs/accuracy.md for the measured report and the choice of the defaults; the mill statistics,
JSON, Markdown tables and plot are in ``warpmill.accuracy_report``.
"""

from __future__ import annotations

import math
import os
import shlex
import sys
import time

import numpy as np

from . import guards, physics
from .accuracy_report import (_per_revolution, _row, aggregate_mill, energy_closure, machine_info, markdown,
                              mill_errors, plot, pooled_noise, to_json)
from .engine import Simulation
from .model import build_model
from .scene import default_scene

INTEGRATORS = ("verlet", "symplectic_euler")
PRECISIONS = ("float32", "float64")
FULL_STEPS = (5.0, 10.0, 20.0, 40.0, 80.0, 200.0)
QUICK_STEPS = (5.0, 10.0, 20.0, 40.0)
QUICK_MILL_STEPS = (10.0, 20.0, 40.0)
QUICK_MILL_REFERENCE = 80.0
DEFAULT = {"integrator": "verlet", "precision": "float32", "steps_per_contact": 40.0}
"""The scene defaults (warpmill.scene.Time, Run) this report is about."""

QUANTITIES = [  # (benchmark, error key, panel title, definition, unit)
    ("head_on", "restitution_error", "head-on restitution (e = 0.4), mean of 256 phases",
     "|mean e_num - e| / e", "1"),
    ("head_on", "restitution_error_worst", "head-on restitution, worst phase", "max |e_num - e| / e", "1"),
    ("head_on", "contact_time_error", "head-on contact duration, mean of 256 phases", "|mean t_num - t_c| / t_c", "1"),
    ("energy", "energy_error", "energy, e = 1, mu = 0", "max_t |E(t) - E(0)| / KE(0)", "1"),
    ("incline_roll", "acceleration_error", "incline 20 deg: rolls", "|a - g sin/(1+k)| / a_exact", "1"),
    ("incline_slide", "acceleration_error", "incline 60 deg: slides", "|a - g (sin - mu cos)| / a_exact", "1"),
    ("mill", "power_error", "mill power (torque route)", "|P - P_ref| / P_ref", "1"),
    ("mill", "energy_closure_error", "mill energy bookkeeping (no noise)", "|W - D - dE| / W", "1"),
    ("mill", "toe_error", "mill toe", "|toe - toe_ref|", "deg"),
    ("mill", "shoulder_error", "mill shoulder", "|shoulder - shoulder_ref|", "deg"),
]


class Unstable(RuntimeError):
    """A micro benchmark left the physical regime (non-finite, energy gained, ...)."""


# ----------------------------------------------------------------------------- scenes
def stepped_scene(sets, steps_per_contact: float, integrator: str, precision: str):
    """The reference scene with ``sets`` and a step of t_c / steps_per_contact; below 10 steps
    per contact the step is given as time.dt with time.force_dt = true (watched by the guards)."""
    sets = list(sets) + [f'time.integrator="{integrator}"', f'run.precision="{precision}"']
    spc = float(steps_per_contact)
    if spc >= 10.0:
        return default_scene().with_overrides(sets + [f"time.steps_per_contact={spc!r}"])
    s = default_scene().with_overrides(sets)
    return s.with_overrides([f"time.dt={s.contact_time() / spc!r}", "time.force_dt=true"])


def _unstable(row, err):
    row["status"], row["message"] = "unstable", str(err)
    return row


def compiled(sim):
    """Compile the step kernel now (Warp compiles on first launch), so no timing includes it."""
    import warp as wp

    wp.load_module(sim.k_step.module, device=sim.device)
    return sim


def _timed_step(sim, n, row):
    t0, c0 = time.perf_counter(), time.process_time()
    sim.step(n)
    row["wall_s"] += time.perf_counter() - t0
    row["cpu_s"] += time.process_time() - c0
    row["steps"] += n


# ----------------------------------------------------------------------------- micro benchmarks
def _impacts(sim, gap0, r, speed, tc, n0, row):
    """Step the head-on pairs until every contact has ended; (t_in, t_out, restitution) per pair."""
    dt, n = sim.dt, len(gap0)
    t_in, t_out = np.full(n, np.nan), np.full(n, np.nan)
    g_prev = gap0.copy()
    for k in range(int(20 * tc / dt) + n0 + 50):
        _timed_step(sim, 1, row)
        p = sim.state.x.numpy().astype(np.float64)
        if not np.isfinite(p).all():
            raise Unstable(f"non-finite positions at step {k + 1}")
        g = p[1::2, 0] - p[0::2, 0] - 2 * r
        cross = dt * (k + g_prev / np.where(g_prev != g, g_prev - g, 1.0))  # linear zero crossing
        start = np.isnan(t_in) & (g < 0)
        end = ~np.isnan(t_in) & np.isnan(t_out) & (g >= 0)
        t_in[start], t_out[end] = cross[start], cross[end]
        g_prev = g
        if not np.isnan(t_out).any():
            break
    if np.isnan(t_out).any():
        raise Unstable("a contact did not end within 20 t_c")
    _timed_step(sim, 2, row)  # free flight: the velocities are final
    vel = sim.state.v.numpy().astype(np.float64)
    e_num = (vel[1::2, 0] - vel[0::2, 0]) / (2 * speed)  # separation / approach speed
    if not np.isfinite(e_num).all() or e_num.max() > 1.0:
        raise Unstable(f"restitution {e_num.max():.4g} > 1: the impact gained energy")
    return t_in, t_out, e_num


def head_on(steps_per_contact, integrator="verlet", precision="float32", *, e=0.4, diameter=0.03, speed=1.0,
            phases=256, batch=32, repeats=1):
    """Head-on impacts of pairs of discs (ball-ball, e) against the analytic restitution and
    contact duration.

    The step that ends a contact carries the full (attractive, for the unclipped law) dashpot
    force -c v, so one impact's restitution depends on where its contact falls between two steps
    (an O(dt) jump between two values as the phase crosses a threshold). ``phases`` pairs start
    their contacts at offsets (j + 1/2)/phases of a step: ``restitution`` is their mean (its error
    is the bias an ensemble of impacts sees; the midpoint rule over the jump leaves at most
    jump/phases), ``restitution_error_worst`` the worst single impact; the same for the contact
    duration (gap zero crossings interpolated linearly between steps). The pairs run ``batch`` at
    a time on a grid within 0.2 m of the axis, so float32 rounds positions as it does in the
    reference mill. Timing: the stepping of all batches, the best of ``repeats`` runs.
    """
    rows = int(math.ceil(math.sqrt(batch / 2)))  # the pairs of a batch on a grid, apart
    cols = int(math.ceil(batch / rows))
    dx, dy = 2.4 * diameter, 1.1 * diameter
    base = ['domain.dimension="2d"', "mill.gravity=0.0", 'liner.kind="plain"',
            f"materials.ball_ball.restitution={float(e)!r}", "materials.ball_ball.friction=0.0",
            "materials.ball_liner.friction=0.0", f"media.diameter={float(diameter)!r}",
            f"mill.radius={math.hypot(cols * dx, rows * dy) / 2 + 2 * diameter!r}"]
    s = stepped_scene(base, steps_per_contact, integrator, precision)
    m = physics.sphere_mass(diameter, s.media.density)
    tc = physics.contact_time(s.materials.ball_ball.kn, m / 2.0, e)
    dt = s.time_step()
    r = diameter / 2.0
    n0 = math.ceil(0.25 * tc / dt)  # free steps before the first touch
    gap_all = 2 * speed * dt * (n0 + (np.arange(phases) + 0.5) / phases)  # closing speed 2 v
    row = _row("head_on", steps_per_contact, integrator, precision, dt)
    row.update(restitution_exact=float(e), contact_time_exact_s=tc, impacts=int(phases), repeats=int(repeats))
    best = (math.inf, math.inf)
    for _ in range(repeats):
        row["wall_s"], row["cpu_s"], row["steps"] = 0.0, 0.0, 0
        res = []
        for b0 in range(0, phases, batch):
            gap0 = gap_all[b0:b0 + batch]
            j = np.arange(len(gap0))
            xc, yc = (j // rows - (cols - 1) / 2) * dx, (j % rows - (rows - 1) / 2) * dy
            x = [[c + sg * (r + g / 2), y, 0.0] for g, c, y in zip(gap0, xc, yc) for sg in (-1, 1)]
            v = [[-sg * speed, 0.0, 0.0] for _ in j for sg in (-1, 1)]
            sim = compiled(Simulation(s, positions=x, velocities=v, threads=1))
            try:
                res.append(_impacts(sim, gap0, r, speed, tc, n0, row))
            except Unstable as err:
                return _unstable(row, err)
            finally:
                sim.close()
        best = (min(best[0], row["wall_s"]), min(best[1], row["cpu_s"]))
    row["wall_s"], row["cpu_s"] = best
    t_in, t_out, e_num = (np.concatenate(a) for a in zip(*res))
    dur = t_out - t_in
    row.update(restitution=float(e_num.mean()), contact_time_s=float(dur.mean()),
               restitution_error=abs(e_num.mean() - e) / e,
               restitution_error_worst=float(np.abs(e_num - e).max() / e),
               contact_time_error=abs(dur.mean() - tc) / tc,
               contact_time_error_worst=float(np.abs(dur - tc).max() / tc),
               restitution_per_impact=e_num.tolist())
    return row


def energy_drift(steps_per_contact, integrator="verlet", precision="float32", *, duration=0.6, count=40,
                 sigma=1.0, seed=1):
    """e = 1, mu = 0: ``count`` discs with N(0, sigma) velocities in the plain drum under gravity
    for ``duration`` s; energy_error = max over the samples (every 0.5 ms) of |E - E0| / KE0
    (the excursions inside contacts included), energy_error_end its mean over the last tenth.
    Without dashpots and friction the two integrators are the same scheme."""
    base = ['domain.dimension="2d"', 'liner.kind="plain"', "materials.ball_ball.restitution=1.0",
            "materials.ball_liner.restitution=1.0", "materials.ball_ball.friction=0.0",
            "materials.ball_liner.friction=0.0", f"media.count={int(count)}", "mill.speed_percent_critical=0.0001"]
    s = stepped_scene(base, steps_per_contact, integrator, precision)
    x0 = build_model(s).x0
    v0 = np.zeros_like(x0)
    v0[:, :2] = np.random.default_rng(seed).normal(0.0, sigma, size=(len(x0), 2))
    sim = compiled(Simulation(s, positions=x0, velocities=v0, threads=1))
    dt = sim.dt
    row = _row("energy", steps_per_contact, integrator, precision, dt)
    r = float(sim.model.radius[0])
    shell = float(sim.model.world_shell_r[0])
    iu = np.triu_indices(len(x0), 1)

    def total():
        ke, pe, el = sim.energies()
        return float(ke[0] + pe[0] + el[0]), float(ke[0])

    def touching():
        p = sim.state_numpy()[0][:, :2]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)[iu] < 2 * r
        return np.concatenate([d, np.hypot(p[:, 0], p[:, 1]) > shell - r])

    e0, ke0 = total()
    n_total, every = int(math.ceil(duration / dt)), max(1, int(round(5e-4 / dt)))
    worst, collisions, prev, errs = 0.0, 0, touching(), []
    try:
        while row["steps"] < n_total:
            _timed_step(sim, min(every, n_total - row["steps"]), row)
            e, _ = total()
            if not math.isfinite(e):
                raise Unstable(f"non-finite energy at t = {sim.time:.4g} s")
            errs.append(abs(e - e0) / ke0)
            worst = max(worst, errs[-1])
            if worst > 1.0:
                raise Unstable(f"the energy changed by {worst:.3g} x its initial kinetic energy")
            guards.check(sim)
            now = touching()
            collisions += int(np.count_nonzero(now & ~prev))
            prev = now
    except (Unstable, guards.InstabilityError) as err:
        return _unstable(row, err)
    finally:
        sim.close()
    row.update(duration_s=duration, balls=len(x0), kinetic_energy_J=ke0, energy_error=worst,
               energy_error_end=float(np.mean(errs[-max(1, len(errs) // 10):])), collisions_seen=collisions)
    return row


def incline(steps_per_contact, integrator="verlet", precision="float32", *, tilt=20.0, mu=0.3, duration=0.1,
            fit_from=0.02, diameter=0.03):
    """A disc released at rest (at its static overlap) on a floor tilted ``tilt`` deg: the fitted
    downhill acceleration against the analytic rolling or sliding value (2D disc: k = 1/2)."""
    g, k_rot = physics.STANDARD_GRAVITY, 0.5  # the scene's gravity; a disc's I = 1/2 m r^2
    th = math.radians(tilt)
    c, sn = math.cos(th), math.sin(th)
    box = (np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) @ np.array([[c, sn], [-sn, c]])).tolist()
    base = ['domain.dimension="2d"', 'liner.kind="polyline"', f"liner.polyline={box!r}",
            f"materials.ball_liner.friction={float(mu)!r}", "materials.ball_liner.restitution=0.5",
            "mill.radius=0.8", "mill.speed_percent_critical=0.0001", f"media.diameter={float(diameter)!r}"]
    s = stepped_scene(base, steps_per_contact, integrator, precision)
    r = diameter / 2.0
    m = physics.sphere_mass(diameter, s.media.density)
    overlap = m * g * c / s.materials.ball_liner.kn
    normal, along = np.array([-sn, c, 0.0]), np.array([-c, -sn, 0.0])
    floor_pt = np.array([0.0, -0.5, 0.0]) @ np.array([[c, sn, 0], [-sn, c, 0], [0, 0, 1]])
    x0 = floor_pt + normal * (r - overlap)
    sim = compiled(Simulation(s, positions=[x0], threads=1))
    dt = sim.dt
    bench = "incline_roll" if math.tan(th) <= mu * (1 + 1 / k_rot) else "incline_slide"
    rolls = bench == "incline_roll"
    exact = g * sn / (1 + k_rot) if rolls else g * (sn - mu * c)
    row = _row(bench, steps_per_contact, integrator, precision, dt)
    row.update(tilt_deg=float(tilt), friction=float(mu), rolls=rolls, acceleration_exact=exact)
    n_total, every = int(math.ceil(duration / dt)), max(1, int(round(5e-4 / dt)))
    ts, vs = [], []
    try:
        while row["steps"] < n_total:
            _timed_step(sim, min(every, n_total - row["steps"]), row)
            x, v, w = sim.state_numpy()
            if not (np.isfinite(x).all() and np.isfinite(v).all()):
                raise Unstable(f"non-finite state at t = {sim.time:.4g} s")
            lift = (x[0] - floor_pt) @ normal - r
            if abs(lift) > 0.5 * r:
                raise Unstable(f"the disc left the floor (gap {lift:.3g} m) at t = {sim.time:.4g} s")
            ts.append(sim.time)
            vs.append(v[0] @ along)
    except Unstable as err:
        return _unstable(row, err)
    finally:
        sim.close()
    ts, vs = np.array(ts), np.array(vs)
    sel = ts > fit_from
    a = float(np.polyfit(ts[sel], vs[sel], 1)[0])
    slip = float((v[0] + np.cross(w[0], -r * normal)) @ along)
    # the soft contact: the contact point lies the overlap inside the disc, so it rolls on r - overlap
    soft = g * sn / (1 + k_rot * (r / (r - overlap)) ** 2) if rolls else exact
    row.update(acceleration=a, acceleration_error=abs(a - exact) / exact, acceleration_soft=soft,
               acceleration_error_soft=abs(a - soft) / soft, slip_ratio=abs(slip) / max(abs(vs[-1]), 1e-300))
    return row


# ----------------------------------------------------------------------------- the mill
class FrameCollector:
    """A stand-in for warpmill.io.RunWriter that keeps the frames in memory (for analyse_run)."""

    def __init__(self):
        self.time, self.liner_angle, self.positions, self.velocities = [], [], [], []

    def append_series(self, row):
        pass

    def append_events(self, events):
        pass

    def append_frame(self, t, liner_angle, positions, velocities, spins):
        self.time.append(float(t))
        self.liner_angle.append(np.array(liner_angle, dtype=np.float64))
        self.positions.append(np.asarray(positions, dtype=np.float32))
        self.velocities.append(np.asarray(velocities, dtype=np.float32))

    def frames(self) -> dict:
        return {"time": np.array(self.time), "liner_angle": np.array(self.liner_angle),
                "positions": np.array(self.positions), "velocities": np.array(self.velocities)}


def mill_case(steps_per_contact, integrator="verlet", precision="float32", seed=0, sets=()):
    """One run of the reference mill (with ``sets`` overrides): steady powers, toe and
    shoulder with their per-revolution values; status "unstable" if a guard trips."""
    from .analysis.load import analyse_run
    from .run import run

    s = stepped_scene(list(sets) + [f"run.seed={int(seed)}"], steps_per_contact, integrator, precision)
    sim = compiled(Simulation(s))
    row = _row("mill_run", steps_per_contact, integrator, precision, sim.dt)
    row.update(seed=int(seed), balls=sim.model.n_balls, threads=sim.threads)
    col = FrameCollector()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = run(s, writer=col, sim=sim)
    except guards.InstabilityError as err:
        row["steps"] = int(sim.step_index)
        return _unstable(row, err)
    finally:
        row["wall_s"], row["cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        sim.close()
    st = res.steady[0]
    start, end = s.steady_window()
    scale = float(sim.model.world_scale[0])
    row.update(steps=int(res.summary["steps"]), particle_steps_per_s=res.summary["particle_steps_per_s"],
               steady_revolutions=[start, end])
    for key, name in (("power_torque", "power"), ("power_balance", "power_balance"),
                      ("power_dissipation", "power_dissipation")):
        row[name + "_W"] = st[key + "_mill_W"]
        row[name + "_stderr_W"] = st[key + "_mill_W_stderr"]
    row["power_per_revolution_W"] = _per_revolution(res.series, "power_torque", start, end, scale)
    row["energy_closure"] = energy_closure(res.series, start)
    run_dict = {"scene": s.to_dict(), "frames": col.frames(),
                "model": {"radii": sim.model.radius, "ball_world": sim.model.ball_world,
                          "world_inner_r": sim.model.world_inner_r}}
    st_an = analyse_run(run_dict, 0, start, end)["shoulder_toe"]
    for name in ("toe", "shoulder"):
        row[name + "_deg"] = float(st_an[name + "_deg"])
        row[name + "_std_deg"] = float(st_an[name + "_std_deg"])
        row[name + "_per_revolution_deg"] = [float(a) for a in np.atleast_1d(st_an[name + "_per_group"])]
    row["n_revolutions"] = int(st_an["n_groups"])
    return row


# ----------------------------------------------------------------------------- the report
def run_accuracy(out_dir="accuracy", *, quick=False, steps=None, precisions=PRECISIONS, integrators=INTEGRATORS,
                 mill=True, seeds=None, mill_steps=None, reference_steps=None, clock="cpu", command=None,
                 log=None) -> dict:
    """Run every case, write ``out_dir``/accuracy.json, accuracy.md and accuracy.png; return the report.

    ``clock``: the cost axis of the plot, "cpu" (process CPU time of the stepping: the one-core cost,
    not inflated when other work shares the machine) or "wall"; both are recorded for every case."""
    if clock not in ("cpu", "wall"):
        raise ValueError(f"clock = {clock!r}: must be 'cpu' or 'wall'")
    log = log or (lambda msg: None)
    t_start = time.perf_counter()
    steps = [float(x) for x in (steps or (QUICK_STEPS if quick else FULL_STEPS))]
    if mill_steps is None:
        mill_steps = QUICK_MILL_STEPS if quick and not _given(steps, quick) else steps
    mill_steps = [float(x) for x in mill_steps]
    if reference_steps is None:
        reference_steps = max(max(mill_steps), QUICK_MILL_REFERENCE if quick else max(FULL_STEPS))
    seeds = int(seeds if seeds is not None else (1 if quick else 3))
    mill_sets = (['domain.dimension="2d"', "time.revolutions=3.0", "time.steady_start_rev=1.0"]
                 if quick else ['domain.dimension="2d"'])
    combos = [(i, p) for i in integrators for p in precisions]
    micro = {
        "head_on": (head_on, {}),
        "energy": (energy_drift, {"duration": 0.2 if quick else 0.6}),
        "incline_roll": (incline, {"tilt": 20.0, "duration": 0.06 if quick else 0.1}),
        "incline_slide": (incline, {"tilt": 60.0, "duration": 0.06 if quick else 0.1}),
    }
    benches = {}
    for name, (fn, kw) in micro.items():
        rows = []
        for integ, prec in combos:
            for spc in steps:
                r = fn(spc, integ, prec, **kw)
                rows.append(r)
                log(_log_line(name, r))
        benches[name] = {"settings": kw, "cases": rows}
    if mill:
        ref_runs = []
        for seed in range(seeds):
            ref_runs.append(mill_case(reference_steps, "verlet", "float64", seed, mill_sets))
            log(_log_line("mill reference", ref_runs[-1]))
        groups = []
        for integ, prec in combos:
            for spc in mill_steps:
                if (integ, prec, spc) == ("verlet", "float64", float(reference_steps)):
                    groups.append(ref_runs)
                    continue
                groups.append([mill_case(spc, integ, prec, seed, mill_sets) for seed in range(seeds)])
                for r in groups[-1]:
                    log(_log_line("mill", r))
        pooled = pooled_noise([[r for r in g if r["status"] == "ok"] for g in groups + [ref_runs]])
        ref = aggregate_mill(ref_runs, pooled)
        cases = []
        for g in groups:
            case = mill_errors(aggregate_mill(g, pooled), ref)
            case["is_reference"] = g is ref_runs
            cases.append(case)
        ok = ref["status"] == "ok"
        benches["mill"] = {
            "settings": {"sets": mill_sets, "seeds": seeds, "reference_steps_per_contact": float(reference_steps),
                         "reference": "verlet, float64"},
            "reference": ref, "cases": cases, "pooled_spread": pooled,
            "runs": [r for g in groups for r in g] + ([] if any(g is ref_runs for g in groups) else ref_runs),
            "noise_floor": {
                "power_error": math.sqrt(2.0) * ref["power_noise_W"] / ref["power_W"] if ok else float("nan"),
                "toe_error": math.sqrt(2.0) * ref["toe_noise_deg"] if ok else float("nan"),
                "shoulder_error": math.sqrt(2.0) * ref["shoulder_noise_deg"] if ok else float("nan"),
                "definition": "sqrt(2) x the reference's standard error (the larger of the pooled revolution "
                              "spread / sqrt(revolutions) and the pooled seed spread / sqrt(seeds)): one standard "
                              "error of the difference of two independent runs of this length"}}
    report = {
        "format": "warpmill-accuracy", "version": 1,
        "command": command or "warpmill accuracy", "quick": bool(quick), "machine": machine_info(),
        "settings": {"steps_per_contact": steps, "mill_steps_per_contact": mill_steps if mill else [],
                     "precisions": list(precisions), "integrators": list(integrators), "mill": bool(mill),
                     "clock": clock},
        "quantities": [{"benchmark": b, "key": k, "label": lab, "definition": d, "unit": u}
                       for b, k, lab, d, u in QUANTITIES if b in benches],
        "benchmarks": benches, "default": default_summary(benches),
        "total_wall_s": time.perf_counter() - t_start,
    }
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "accuracy.json"), "w") as f:
        f.write(to_json(report))
    with open(os.path.join(out_dir, "accuracy.md"), "w") as f:
        f.write(markdown(report))
    plot(report, os.path.join(out_dir, "accuracy.png"))
    return report


def _given(steps, quick):
    return list(steps) != [float(x) for x in (QUICK_STEPS if quick else FULL_STEPS)]


def _log_line(name, r):
    s = (f"{name:15s} {r['integrator']:16s} {r['precision']:7s} t_c/{r['steps_per_contact']:<5g} "
         f"wall {r['wall_s']:8.3f} s  cpu {r['cpu_s']:8.3f} s")
    return s + ("  UNSTABLE" if r["status"] != "ok" else "")


def default_summary(benches) -> dict:
    """The errors and wall times of the default case (verlet, float32, t_c/40) per benchmark."""
    out = {**DEFAULT}
    for b, k, _, _, _ in QUANTITIES:
        for r in benches.get(b, {}).get("cases", []):
            if (r["integrator"], r["precision"], r["steps_per_contact"]) == tuple(DEFAULT.values()) and k in r:
                out[f"{b}.{k}"] = r[k]
                out[f"{b}.wall_s"], out[f"{b}.cpu_s"] = r["wall_s"], r["cpu_s"]
                if k + "_noise" in r:
                    out[f"{b}.{k}_noise"] = r[k + "_noise"]
    return out


def command_line(argv=None) -> str:
    argv = sys.argv[1:] if argv is None else argv
    return "warpmill " + " ".join(shlex.quote(a) for a in argv)