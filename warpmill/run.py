"""Running a mill: settle, turn, sample the three power routes, write frames.

Power routes (SPEC §2), per world, for the simulated slice:

1. torque route  P_T = Omega * T, T = mean axial torque of all liner contact
   forces (shell, lifters, end walls) about the mill axis: the work the liner
   does on the balls, integrated exactly over every step of a sample interval;
2. balance route P_B = Omega * M g xbar, xbar the horizontal offset of the
   charge's centre of mass (its torque arm under gravity), sampled;
3. energy route  P_D = rate of energy dissipated in all contacts (normal and
   tangential dashpots, sliding, springs lost when contacts end), integrated
   exactly over every step.

They agree on the time average at steady state: P_T - P_D = dE/dt and
P_T - P_B = Omega dL/dt, whose means vanish.  Steady-state means are taken over
revolutions [steady_start_rev, steady_end_rev) after rotation starts; their
standard errors come from the spread of the per-revolution means.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import guards, streams
from .engine import Simulation
from .plan import plan as make_plan
from .plan import sample_spans
from .scene import Scene

SERIES = (
    "time", "revolution", "liner_angle", "torque", "power_torque", "power_balance", "power_dissipation",
    "dissipated_normal", "dissipated_tangential", "work_liner", "dissipated_energy",
    "kinetic_energy", "potential_energy", "elastic_energy", "com_x", "com_y",
)


@dataclass
class RunResult:
    series: dict = field(default_factory=dict)
    """name -> array (n_samples, n_worlds) (``time``: (n_samples,)); units in warpmill.io.UNITS."""
    steady: list = field(default_factory=list)
    """Per world: steady-state means and standard errors of the powers."""
    summary: dict = field(default_factory=dict)
    events: np.ndarray | None = None
    """Collision events (``run.events = true``): structured array, see kernels/events.py."""
    t_rotation_start: float = 0.0
    """Time the mill started turning [s] (after settling)."""


class Probe:
    """Collects the time series of a Simulation at sample points.

    A sample is read from the device (``read``: the per-world sums of ``Simulation.sample_sums``
    — the accumulators, the energies, the mass moments, the guards' tests — and the clock; the
    state itself only for a frame or when a guard's test failed) and then turned into a row
    (``process``: the power routes), so that a GPU run can process one sample while the device
    makes the next (``warpmill.run.Lag``)."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        self.rows: list[dict] = []
        self.t_last = sim.time
        nw = sim.model.n_worlds
        self.work = np.zeros(nw)
        self.diss = np.zeros(nw)
        self.t_rot = None  # time the rotation started
        self.periods = np.array([s.revolution_period() for s in sim.scenes])
        self.ke_max = guards.limits(sim)[-1]
        self.sim.take_accumulators()

    def read(self, state: bool = False) -> dict:
        """What a sample needs from the device now (the rest is ``process``); ``state``: the
        balls' state too (a frame).  It is read anyway when a guard's test failed, for the
        guards' message (``guards.check``, in the sample's job)."""
        sim = self.sim
        sums = sim.sample_sums()
        failed = bool(sums["unphysical"].any() or (sums["kinetic_translational"] > self.ke_max).any())
        return {"time": sim.time, "sums": sums, "omega": sim.omega_np.copy(), "liner_angle": sim.liner_angle(),
                "t_rot": self.t_rot, "state": sim.state_numpy() if (state or failed) else None,
                "guard_failed": failed}

    def process(self, raw: dict) -> dict:
        """The series row of a sample ``read`` before."""
        sim = self.sim
        t = raw["time"]
        dt_int = t - self.t_last
        sums, omega = raw["sums"], raw["omega"]
        imp, dn, dtn = sums["torque_impulse"], sums["diss_n"], sums["diss_t"]
        torque = imp / dt_int if dt_int > 0 else np.zeros_like(imp)
        self.work += omega * imp
        self.diss += dn + dtn
        com_x, com_y = sums["moment_x"] / sim.mass_world, sums["moment_y"] / sim.mass_world
        g = -sim.model.gravity[1]
        rev = np.zeros_like(omega) if raw["t_rot"] is None else (t - raw["t_rot"]) / self.periods
        row = {
            "time": t,
            "revolution": rev,
            "liner_angle": raw["liner_angle"],
            "torque": torque,
            "power_torque": omega * torque,
            "power_balance": omega * sim.mass_world * g * com_x,
            "power_dissipation": (dn + dtn) / dt_int if dt_int > 0 else np.zeros_like(dn),
            "dissipated_normal": dn,
            "dissipated_tangential": dtn,
            "work_liner": self.work.copy(),
            "dissipated_energy": self.diss.copy(),
            "kinetic_energy": sums["kinetic"],
            "potential_energy": sums["potential"],
            "elastic_energy": sums["elastic"],
            "com_x": com_x,
            "com_y": com_y,
        }
        self.t_last = t
        self.rows.append(row)
        return row

    def sample(self) -> dict:
        return self.process(self.read())

    def series(self) -> dict:
        return {k: np.array([r[k] for r in self.rows]) for k in SERIES}


EVENT_SAMPLES = 10
"""A run takes the collision events from the engine (and hands them to the writer) every this
many samples, and at the end (the engine drains its buffer itself whenever it could fill)."""

SAMPLE_LAG = None
"""How a run does the host's work on a sample (``Lag``): "now", "defer" or "thread"; None:
"defer" on a GPU, "now" on the CPU."""


class Lag:
    """Runs the host's work on a sample (its row, the guards, the file) one sample behind
    the stepping on a GPU, so that it costs no wall time while it is shorter than the steps to
    the next sample.  ``mode``:

    - "now": each job runs at once (the CPU, where the stepping already uses the cores);
    - "defer": a job waits for the next call of ``overlap``, which the run hands to
      ``Simulation.step``: the engine calls it once the device has the steps to the next sample
      queued, so the job runs on this thread while the device steps (no second thread, so no
      wait for Python's lock between the engine's calls);
    - "thread": the job runs on a second thread while this one steps.

    Jobs run in order; a job's exception (an ``InstabilityError`` of the guards) is raised by
    the next ``post``, ``overlap`` or ``wait``, before anything after it is written."""

    def __init__(self, mode: str = "now", device=None):
        if mode not in ("now", "defer", "thread"):
            raise ValueError(f"sample lag = {mode!r}: allowed 'now', 'defer', 'thread'")
        self.mode = mode
        self.device = device
        self.pool = None
        if mode == "thread":
            from concurrent.futures import ThreadPoolExecutor

            self.pool = ThreadPoolExecutor(1, thread_name_prefix="warpmill-sample")
        self.pending = None

    def overlap(self):
        """Run the deferred job, if any (``Simulation.step``'s ``overlap``)."""
        if self.mode == "defer" and self.pending is not None:
            job, self.pending = self.pending, None
            job()

    def wait(self):
        if self.mode == "defer":
            self.overlap()
        elif self.pending is not None:
            fut, self.pending = self.pending, None
            with streams.released(self.device):  # a batch beside others on one GPU lets them go on
                fut.result()

    def post(self, job):
        if self.mode == "now":
            job()
            return
        self.wait()
        self.pending = self.pool.submit(job) if self.pool is not None else job

    def close(self, error: bool = False):
        """Wait for the last job (``error``: the run is failing already; the job's own
        exception is then dropped, so the first error is the one raised, and a deferred job is
        not run)."""
        try:
            if error and self.mode == "defer":
                self.pending = None
            self.wait()
        except BaseException:
            if not error:
                raise
        finally:
            if self.pool is not None:
                self.pool.shutdown(wait=True)


def steady_state(series: dict, w: int, start_rev: float, end_rev: float) -> dict:
    """Means of the three power routes over revolutions [start, end) of world w,
    with standard errors from the per-revolution means.  Each sample stands for the interval
    since the one before (torque and dissipation are integrals over it), so the means are
    weighted by interval length: an interval cut short (at the end of a run, or where a
    world of a batch retires) counts for its length."""
    rev = series["revolution"][:, w]
    sel = (rev > start_rev) & (rev <= end_rev + 1e-9)
    out = {"n_samples": int(sel.sum())}
    span = sample_spans(series["time"])[sel]
    blocks = np.floor(rev[sel] - start_rev).astype(int)
    for key in ("power_torque", "power_balance", "power_dissipation", "torque"):
        vals = series[key][sel, w]
        out[key] = float(np.average(vals, weights=span)) if len(vals) else float("nan")
        means = [np.average(vals[blocks == b], weights=span[blocks == b]) for b in np.unique(blocks)] if len(vals) else []
        out[key + "_stderr"] = float(np.std(means, ddof=1) / math.sqrt(len(means))) if len(means) > 1 else float("nan")
    return out


def retirements(steps_plan) -> list[tuple[int, int]]:
    """When finished worlds of a batch stop being stepped: (step count, worlds left active),
    in order.  The last active world retires once it and every world after it are done, so
    a batch ordered longest run first spends no step on a finished mill (the sweep orders
    its batches so); worlds still running are never touched."""
    ends = [w.end_step for w in steps_plan.worlds]
    out, at = [], 0
    for k in range(len(ends) - 1, 0, -1):
        at = max(at, ends[k])
        if at < steps_plan.total_steps and (not out or out[-1][0] != at):
            out.append((at, k))
        elif out and out[-1][0] == at:
            out[-1] = (at, k)
    return out


def run(scene: Scene | list[Scene], writer=None, progress=None, sim: Simulation | None = None) -> RunResult:
    """Settle the charge, turn the mill for the scene's revolutions, return the series.

    ``progress``: None, or a callable(done_steps, total_steps).  ``writer``: a
    ``warpmill.io.RunWriter`` (frames and series are appended as they come).  The steps,
    samples and frames follow ``warpmill.plan.plan(scenes)``, which also refuses a batch whose
    worlds cannot share one engine (``warpmill.plan.SHARED``, one time step).
    """
    scenes = [scene] if isinstance(scene, Scene) else list(scene)
    t_wall0 = time.perf_counter()
    steps_plan = make_plan(scenes, sim.dt if sim is not None else None)  # refuses a batch that cannot share an engine
    sim = sim or Simulation(scenes)
    s0 = scenes[0]
    dt = sim.dt
    omega = np.array([w.omega for w in steps_plan.worlds])
    total = steps_plan.total_steps
    probe = Probe(sim)
    events: list[np.ndarray] = []
    done = 0
    n_samples = 0
    k0 = sim.step_index
    t_compute = time.perf_counter()

    retire = retirements(steps_plan)

    lag = Lag(("now" if sim.device.is_cpu else "defer") if SAMPLE_LAG is None else SAMPLE_LAG, device=sim.device)

    def sample_job(raw, check=True, ev=None, frame=None):
        def job():
            row = probe.process(raw)
            if writer is not None:
                writer.append_series(row)
            if check and raw["guard_failed"]:
                guards.check(sim, raw["state"], raw["time"])  # raises InstabilityError with the cause and the step to use
            if writer is not None and ev is not None:
                writer.append_events(ev)
            if writer is not None and frame is not None:
                writer.append_frame(*frame)
        return job

    def advance(end):
        """Step to step count ``end`` of the plan, sampling and writing frames at its points,
        and retiring finished worlds (``retirements``)."""
        nonlocal done, n_samples
        while sim.step_index - k0 < end:
            k = sim.step_index - k0
            chunk = steps_plan.chunk(k, end)
            if retire and retire[0][0] > k:
                chunk = min(chunk, retire[0][0] - k)
            sim.step(chunk, overlap=lag.overlap if lag.pending is not None else None)
            done += chunk
            k = sim.step_index - k0
            retiring = bool(retire) and retire[0][0] <= k
            while retire and retire[0][0] <= k:
                sim.set_active_worlds(retire.pop(0)[1])
            if retiring and not steps_plan.is_sample(k):
                lag.post(sample_job(probe.read(), check=False))  # the retired world's last interval ends here
            sampled = steps_plan.is_sample(k)
            framed = writer is not None and steps_plan.is_frame(k)
            if sampled:
                raw = probe.read(state=framed)
                ev = None
                n_samples += 1
                if sim.features.events and n_samples % EVENT_SAMPLES == 0:
                    ev = sim.take_events()
                    events.append(ev)
                frame = (raw["time"], raw["liner_angle"], *raw["state"]) if framed else None
                lag.post(sample_job(raw, ev=ev, frame=frame))
            elif framed:
                x, v, w = sim.state_numpy()
                fr = (sim.time, sim.liner_angle(), x, v, w)
                lag.post(lambda fr=fr: writer.append_frame(*fr))
            if progress is not None:
                progress(done, total)

    failed = True
    try:
        advance(steps_plan.settle_steps)
        sim.set_omega(omega)
        probe.t_rot = sim.time
        res_t_rot = sim.time
        raw = probe.read()
        lag.post(lambda raw=raw: probe.process(raw))  # close the settling interval; its row is start-up (not written)
        advance(steps_plan.total_steps)
        lag.wait()
        if sim.time > probe.t_last + 0.5 * dt:  # close the last, partial interval
            lag.post(sample_job(probe.read(), check=False))
        lag.wait()
        failed = False
    finally:
        lag.close(error=failed)
    wall = time.perf_counter() - t_wall0
    compute = time.perf_counter() - t_compute
    series = probe.series()
    res = RunResult(series=series, t_rotation_start=res_t_rot)
    if sim.features.events:
        # events still open at the end are closed now, so event totals balance the run's dissipation
        last = sim.take_events(close_open=True)
        events.append(last)
        if writer is not None:
            writer.append_events(last)
        res.events = np.concatenate(events)

    n = sim.model.n_balls
    for w, s in enumerate(scenes):
        end = s.time.steady_end_rev if s.time.steady_end_rev is not None else s.time.revolutions
        st = steady_state(series, w, s.time.steady_start_rev, end)
        scale = sim.model.world_scale[w]
        thick = sim.model.world_length[w]
        for key in ("power_torque", "power_balance", "power_dissipation"):
            st[key + "_mill_W"] = st[key] * scale
            st[key + "_mill_W_stderr"] = st[key + "_stderr"] * scale
            st[key + "_W_per_m"] = st[key] / thick
        res.steady.append(st)
    res.summary = {
        "n_balls": n,
        "n_worlds": sim.model.n_worlds,
        "dimension": s0.domain.dimension,
        "device": str(sim.device),
        "precision": s0.run.precision,
        "threads": sim.threads,
        "dt_s": dt,
        "steps": int(sim.step_index),
        "sim_time_s": float(sim.time),
        "wall_time_s": wall,
        "particle_steps_per_s": n * sim.step_index / compute if compute > 0 else 0.0,
        "neighbor_rebuilds": int(sim.n_rebuilds),
        "liner_slot_overflows": int(sim.n_slot_overflows),
        "events": int(len(res.events)) if res.events is not None else 0,
        "speed_rpm": s0.speed_rpm(),
        "percent_critical": s0.percent_critical(),
        "steady_revolutions": [s0.time.steady_start_rev,
                               s0.time.steady_end_rev if s0.time.steady_end_rev is not None else s0.time.revolutions],
        "slice_thickness_m": float(sim.model.world_length[0]),
        "mill_length_m": s0.mill.length,
    }
    st0 = res.steady[0]
    for key in ("power_torque", "power_balance", "power_dissipation"):
        res.summary[key + "_W"] = st0[key + "_mill_W"]
        res.summary[key + "_W_stderr"] = st0[key + "_mill_W_stderr"]
        res.summary[key + "_W_per_m"] = st0[key + "_W_per_m"]
    return res
