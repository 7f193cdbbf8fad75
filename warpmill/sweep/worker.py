"""The worker task of a sweep: ``run_batch`` runs the worlds of one batch on a Dask worker
(pinned to its device by ``pick_device``) and ``WorldSplitter`` writes each world's own
run file."""

from __future__ import annotations

import json
import os
import socket
import time
import traceback
import uuid
from collections.abc import Mapping

import numpy as np

from ..schema import FIRST_ELEMENT_ID, KIND_BALL_BALL, KIND_BALL_LIFTER
from .common import DEVICE_ENV, FAIL_ENV, FAKE_GPUS_ENV, ROUTES

# ----------------------------------------------------------------------------- devices
def pick_device(requested: str, worker_name=None, n_gpus: int = 0, env: Mapping | None = None) -> str:
    """Device a worker runs a task on: "cpu" stays; the worker's WARPMILL_DEVICE wins;
    an explicit "cuda:N" is kept; "cuda" becomes "cuda:K", K = the worker's index
    (its name in a LocalCluster: 0, 1, ...) modulo the GPUs it sees."""
    env = os.environ if env is None else env
    if requested == "cpu":
        return "cpu"
    if env.get(DEVICE_ENV):
        return env[DEVICE_ENV]
    if requested != "cuda":
        return requested
    try:
        k = int(str(worker_name))
    except (TypeError, ValueError):
        k = 0
    return f"cuda:{k % max(1, int(n_gpus))}"


def local_gpu_count() -> tuple[int, bool]:
    """(number of CUDA devices here, fake?); WARPMILL_SWEEP_FAKE_GPUS overrides."""
    fake = os.environ.get(FAKE_GPUS_ENV)
    if fake:
        return int(fake), True
    return _cuda_count(), False


def _cuda_count() -> int:
    import warp as wp

    if hasattr(wp, "LOG_WARNING") and hasattr(wp.config, "log_level"):  # no greeting on stdout
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.config.quiet = True
    wp.init()
    return int(wp.get_cuda_device_count())


def _worker_name():
    try:
        from distributed import get_worker

        return get_worker().name
    except (ImportError, ValueError):
        return None


# ----------------------------------------------------------------------------- the worker task
FLUSH_EVERY = 2000
"""Appends between two flushes of a world's file in a batch.  The files are temporaries,
renamed onto their names only when the batch completes, so nothing is read from them
mid-run; a flush (open, append, close) costs ~10 ms, and a GPU batch of 36 worlds with
the default 50 spent more time flushing than stepping."""


class WorldSplitter:
    """Writer-like object for ``warpmill.run.run``: takes the batch's series rows, frames
    and events (``append_series``, ``append_frame``, ``append_events``) and writes each
    world's part to that world's own RunWriter (its balls: ``ball_world == w``, numbered
    from 0; its events with world-local ball and liner element numbers; its samples up to
    the end of its own run), so a world's file equals the file of a single run of its
    scene.  ``paths`` are the final file names: the writers write temporaries beside them
    (``.<name>.tmp-*``) that ``finish(w, summary)`` closes and renames onto them."""

    def __init__(self, model, scenes, paths, series_names):
        from ..io import RunWriter
        from ..plan import plan as make_plan

        self.model, self.scenes, self.paths = model, scenes, list(paths)
        self.tmp_paths = [os.path.join(os.path.dirname(p), f".{os.path.basename(p)}.tmp-{uuid.uuid4().hex[:8]}")
                          for p in self.paths]
        self.masks = [model.ball_world == w for w in range(model.n_worlds)]
        self.offsets = [int(np.argmax(k)) for k in self.masks]  # a world's balls are contiguous
        self.n_events = [0] * model.n_worlds
        steps_plan = make_plan(scenes, model.dt)  # the plan warpmill.run.run steps by
        self.steps = [w.end_step for w in steps_plan.worlds]
        self.t_end = [steps_plan.end_time(w) + 0.5 * model.dt for w in range(len(scenes))]
        self.writers = []
        try:
            for w, (s, p) in enumerate(zip(scenes, self.tmp_paths)):
                self.writers.append(RunWriter(p, s.to_toml(), s.to_dict(), self._static(w), 1,
                                              series_names=series_names, flush_every=FLUSH_EVERY))
        except BaseException:
            self.abort()
            raise

    def _local_events(self, w, ev):
        """World w's events with world-local ball and liner element numbers."""
        m = self.model
        ev = ev.copy()
        off = self.offsets[w]
        ev["world"] = 0
        ev["i"] -= off
        bb = ev["kind"] == KIND_BALL_BALL
        ev["j"][bb] -= off
        seg0, seg1 = int(m.seg_start[w]), int(m.seg_start[w + 1])
        n_seg_all, p0 = int(m.seg_start[-1]), int(m.pt_start[w])
        first = FIRST_ELEMENT_ID  # the batch's segments from here on, then its corners (warpmill.schema)
        lift = ev["kind"] == KIND_BALL_LIFTER
        j = ev["j"]
        pt = lift & (j >= first + n_seg_all)
        seg = lift & ~pt
        j[seg] -= seg0
        j[pt] = first + (seg1 - seg0) + (j[pt] - first - n_seg_all - p0)
        return ev

    def append_events(self, events):
        if events is None or not len(events):
            return
        for w, wr in enumerate(self.writers):
            sel = events[events["world"] == w]
            if len(sel):
                self.n_events[w] += len(sel)
                wr.append_events(self._local_events(w, sel))

    def _static(self, w):
        m, k = self.model, self.masks[w]
        polys = [np.asarray(p, dtype=float) for p in getattr(m.liners[w], "polygons", [])]
        return {"radii": m.radius[k], "masses": m.mass[k], "inertia": m.inertia[k],
                "ball_world": np.zeros(int(k.sum()), dtype=np.int32),
                "liner_vertices": np.concatenate(polys) if polys else np.zeros((0, 2)),
                "liner_counts": np.array([len(p) for p in polys], dtype=np.int64)}

    def append_series(self, row):
        from ..io import GLOBAL_SERIES

        t = float(row["time"])
        for w, wr in enumerate(self.writers):
            if t <= self.t_end[w]:
                wr.append_series({k: (v if k in GLOBAL_SERIES else np.asarray(v).reshape(-1)[w])
                                  for k, v in row.items()})

    def append_frame(self, t, liner_angle, positions, velocities, spins):
        ang = np.broadcast_to(np.asarray(liner_angle, dtype=float), (self.model.n_worlds,))
        for w, wr in enumerate(self.writers):
            if t <= self.t_end[w]:
                k = self.masks[w]
                wr.append_frame(t, ang[w], positions[k], velocities[k], spins[k])

    def finish(self, w, summary):
        """Close world w's file as complete, fsync it and rename it onto its final name."""
        wr = self.writers[w]
        wr.write_summary(summary)
        wr.close("complete")
        fd = os.open(wr.path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(wr.path, self.paths[w])

    def abort(self):
        for wr in self.writers:
            try:
                wr.close("interrupted")
            except Exception:
                pass
            try:
                os.remove(wr.path)
            except OSError:
                pass


def _world_summary(res, model, w, scene, steps, n_events, extra):
    s = dict(res.summary)
    st = res.steady[w]
    dt = model.dt
    s.update(n_balls=int((model.ball_world == w).sum()), n_worlds=1, batch_worlds=int(model.n_worlds),
             steps=int(steps), sim_time_s=steps * dt, speed_rpm=scene.speed_rpm(),
             percent_critical=scene.percent_critical(), steady_revolutions=list(scene.steady_window()),
             slice_thickness_m=float(model.world_length[w]), mill_length_m=scene.mill.length)
    if "events" in s:
        s["events"] = int(n_events)
    for key in ROUTES:
        s[key + "_W"] = float(st[key + "_mill_W"])
        s[key + "_W_stderr"] = float(st[key + "_mill_W_stderr"])
        s[key + "_W_per_m"] = float(st[key + "_W_per_m"])
    s.update(extra)
    return s


def _error_text(e: BaseException) -> str:
    msg = f"{type(e).__name__}: {e}"
    return " ".join(msg.split())[:500]


def run_batch(spec: dict) -> list[dict]:
    """Worker task: run the worlds of one batch, write their files, return one result per run.

    spec: {"runs": [{"id", "scene", "path", "fail"}], "n_gpus", "fake_gpus", "attempt"}.
    A result: {"id", "status" ("complete" | "failed"), "error", "summary", "device",
    "worker", "wall_time_s", "batch_size"}.  Exceptions become failed results."""
    t0 = time.perf_counter()
    worker = _worker_name()
    runs = spec["runs"]
    results, todo = [], []
    requested = runs[0]["scene"].run.device
    device = requested
    try:
        if requested != "cpu":
            n_gpus = spec.get("n_gpus") or 0
            if not spec.get("fake_gpus") and not n_gpus:
                n_gpus = _cuda_count()
            device = pick_device(requested, worker, n_gpus)
    except Exception as e:  # noqa: BLE001
        return [_failed(r, _error_text(e), device, worker, t0, len(runs)) for r in runs]
    run_device = "cpu" if spec.get("fake_gpus") else device
    for r in runs:
        if r.get("fail"):
            results.append(_failed(r, f"RuntimeError: injected failure ({FAIL_ENV})", device, worker, t0,
                                   len(runs)))
        else:
            todo.append(r)
    if not todo:
        return results
    try:
        results += _run_worlds(todo, device, run_device, worker, spec.get("attempt", 1), t0, spec.get("cores"))
    except Exception as e:  # noqa: BLE001
        err = _error_text(e)
        if os.environ.get("WARPMILL_SWEEP_TRACEBACK"):
            err += " | " + " ".join(traceback.format_exc().split())[-1500:]
        results += [_failed(r, err, device, worker, t0, len(todo)) for r in todo]
    return results


def _failed(r, err, device, worker, t0, size):
    return {"id": r["id"], "status": "failed", "error": err, "summary": None, "device": device,
            "worker": worker, "wall_time_s": time.perf_counter() - t0, "batch_size": size}


def _run_worlds(todo, device, run_device, worker, attempt, t0, cores=None):
    """Run the worlds of a batch as one Simulation; ``cores``: the CPU cores this worker may
    use (None: all), which caps the threads of a scene that leaves them to the engine."""
    from ..engine import Simulation
    from ..run import SERIES, run

    from ..plan import end_step

    todo = sorted(todo, key=lambda r: -end_step(r["scene"]))  # longest first: finished worlds retire
    scenes = []
    for r in todo:
        s = r["scene"]
        if s.run.device != run_device:
            s = s.with_overrides([f"run.device={json.dumps(run_device)}"])
        scenes.append(s)
    threads = 1 if (cores is not None and cores < 2 and scenes[0].run.threads == 0) else None
    sim = Simulation(scenes, threads=threads)
    try:
        split = WorldSplitter(sim.model, scenes, [r["path"] for r in todo], SERIES)
        try:
            res = run(scenes, writer=split, sim=sim)
        except BaseException:
            split.abort()
            raise
        wall = time.perf_counter() - t0
        out = []
        try:
            for w, (r, s) in enumerate(zip(todo, scenes)):
                extra = {"id": r["id"], "seed": s.run.seed, "batch_size": len(todo), "device": device,
                         "worker": None if worker is None else str(worker), "attempt": attempt,
                         "batch_wall_time_s": wall, "host": socket.gethostname()}
                summary = _world_summary(res, sim.model, w, s, split.steps[w], split.n_events[w], extra)
                split.finish(w, summary)
                out.append({"id": r["id"], "status": "complete", "error": "", "summary": summary,
                            "device": device, "worker": worker, "wall_time_s": wall, "batch_size": len(todo)})
        except BaseException:
            split.abort()
            raise
        return out
    finally:
        sim.close()
