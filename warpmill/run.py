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

    A sample is read from the device (``read``: the state, the accumulators, the clock —
    what the next steps would change) and then turned into a row (``process``: energies,
    centre of mass, the power routes), so that a GPU run can process one sample while the
    device makes the next (``warpmill.run.Lag``)."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        self.rows: list[dict] = []
        self.t_last = sim.time
        nw = sim.model.n_worlds
        self.work = np.zeros(nw)
        self.diss = np.zeros(nw)
        self.t_rot = None  # time the rotation started
        self.periods = np.array([s.revolution_period() for s in sim.scenes])
        self.sim.take_accumulators()

    def read(self) -> dict:
        """What a sample needs from the device now (the rest is ``process``)."""
        sim = self.sim
        imp, dn, dtn = sim.take_accumulators()
        return {"time": sim.time, "imp": imp, "dn": dn, "dtn": dtn, "state": sim.state_numpy(),
                "elastic": sim.elastic_numpy(), "omega": sim.omega_np.copy(), "liner_angle": sim.liner_angle(),
                "t_rot": self.t_rot}

    def process(self, raw: dict) -> dict:
        """The series row of a sample ``read`` before."""
        sim = self.sim
        t = raw["time"]
        dt_int = t - self.t_last
        imp, dn, dtn, omega = raw["imp"], raw["dn"], raw["dtn"], raw["omega"]
        torque = imp / dt_int if dt_int > 0 else np.zeros_like(imp)
        self.work += omega * imp
        self.diss += dn + dtn
        ke, pe, el = sim.energies(raw["state"], raw["elastic"])
        com = sim.centre_of_mass(raw["state"][0])
        g = -sim.model.gravity[1]
        rev = np.zeros_like(omega) if raw["t_rot"] is None else (t - raw["t_rot"]) / self.periods
        row = {
            "time": t,
            "revolution": rev,
            "liner_angle": raw["liner_angle"],
            "torque": torque,
            "power_torque": omega * torque,
            "power_balance": omega * sim.mass_world * g * com[:, 0],
            "power_dissipation": (dn + dtn) / dt_int if dt_int > 0 else np.zeros_like(dn),
            "dissipated_normal": dn,
            "dissipated_tangential": dtn,
            "work_liner": self.work.copy(),
            "dissipated_energy": self.diss.copy(),
            "kinetic_energy": ke,
            "potential_energy": pe,
            "elastic_energy": el,
            "com_x": com[:, 0],
            "com_y": com[:, 1],
        }
        self.t_last = t
        self.rows.append(row)
        return row

    def sample(self) -> dict:
        return self.process(self.read())

    def series(self) -> dict:
        return {k: np.array([r[k] for r in self.rows]) for k in SERIES}


SAMPLE_THREAD = None
"""Whether a run processes its samples on a second thread (``Lag``); None: on a GPU only."""


class Lag:
    """Runs the host's work on a sample (its row, the guards, the file) one sample behind
    the stepping on a GPU: the work of sample k is done on a second thread while the device
    makes the steps to sample k + 1 (the thread waits on the device with the GIL released),
    so it costs no wall time while it is shorter than those steps.  Jobs run in order; a
    job's exception (an ``InstabilityError`` of the guards) is raised by the next ``post``
    or by ``close``, before anything after it is written.  On the CPU (``threaded=False``)
    each job runs at once, where the stepping already uses the cores."""

    def __init__(self, threaded: bool, device=None):
        self.device = device
        self.pool = None
        if threaded:
            from concurrent.futures import ThreadPoolExecutor

            self.pool = ThreadPoolExecutor(1, thread_name_prefix="warpmill-sample")
        self.pending = None

    def wait(self):
        if self.pending is not None:
            fut, self.pending = self.pending, None
            with streams.released(self.device):  # a batch beside others on one GPU lets them go on
                fut.result()

    def post(self, job):
        if self.pool is None:
            job()
            return
        self.wait()
        self.pending = self.pool.submit(job)

    def close(self, error: bool = False):
        """Wait for the last job (``error``: the run is failing already; the job's own
        exception is then dropped, so the first error is the one raised)."""
        try:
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
    k0 = sim.step_index
    t_compute = time.perf_counter()

    retire = retirements(steps_plan)

    lag = Lag(threaded=(not sim.device.is_cpu) if SAMPLE_THREAD is None else SAMPLE_THREAD, device=sim.device)

    def sample_job(raw, check=True, ev=None, frame=None):
        def job():
            row = probe.process(raw)
            if writer is not None:
                writer.append_series(row)
            if check:
                guards.check(sim, raw["state"], raw["time"])  # raises InstabilityError with the cause and the step to use
            if writer is not None and ev is not None:
                writer.append_events(ev)
            if writer is not None and frame is not None:
                writer.append_frame(*frame)
        return job

    def advance(end):
        """Step to step count ``end`` of the plan, sampling and writing frames at its points,
        and retiring finished worlds (``retirements``)."""
        nonlocal done
        while sim.step_index - k0 < end:
            k = sim.step_index - k0
            chunk = steps_plan.chunk(k, end)
            if retire and retire[0][0] > k:
                chunk = min(chunk, retire[0][0] - k)
            sim.step(chunk)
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
                raw = probe.read()
                ev = None
                if sim.features.events:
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
