"""Sweeps: a grid of scenes run on Dask, one HDF5 file per grid point, one CSV index.

A sweep is a base scene (a scene TOML file or the reference mill) times axes of
scene settings, e.g. ``mill.speed_percent_critical = 10:100:10`` (start:stop:step,
inclusive), ``liner.profile = 45,75,90`` or ``media.diameter = [0.02, 0.03]``, times
``seeds`` (``run.seed = 0 .. seeds-1``).  The Python API::

    from warpmill.sweep import expand_grid, run_sweep
    scenes = expand_grid(None, {"mill.speed_percent_critical": "60:80:10",
                                "liner.profile": ["45", "90"]}, seeds=2)
    rows = run_sweep(scenes, "out", workers=2)      # list of index rows (dicts)

Layout of ``outdir``::

    runs/<id>.h5      one run file per grid point (warpmill.io format, one world)
    index.csv         one row per grid point (see INDEX_COLUMNS), rewritten atomically
                      after every finished task
    .sweep.lock       the pid of the sweep driver that is using the folder

**Run ids.** ``run_id(scene)`` is the first 16 hex digits of the SHA-256 of the
scene's canonical TOML (``Scene.to_toml()``), taken before a worker pins the run to
its GPU: the same grid point always gets the same id, and the same file.

**Resuming.** A run file is written under a temporary name (``runs/.<id>.h5.tmp-*``)
and renamed onto ``runs/<id>.h5`` only after it was closed with status "complete",
so a killed run never leaves a file that looks finished.  Running the same sweep
again skips every run whose file exists with status "complete" (it is not touched)
and runs the others; left-over temporary files are removed.  Failed runs are
retried up to ``retries`` times (a failed batch is retried world by world) and then
reported in the index with status "failed" and their error; the other runs go on.

**Batching.** Small mills (at most ``SMALL_MILL_BALLS`` balls) that can share a time
step -- same dimension, precision, device, ``Scene.time_step()``, settling time,
sample and frame intervals, threads and event recording -- and that run the same
number of steps (``run_steps``: a batch steps every world as long as its longest one,
so mixing lengths would only waste steps and add samples past a world's end) are
run as one batch of worlds in the engine (``warpmill.run.run(list_of_scenes)``), at
most ``batch`` worlds per batch, and fewer when that would leave workers idle.
Seeds, liner profiles and materials of one mill speed batch together.  Worlds of a
batch are independent; each world's file holds its own balls (``ball_world == w``),
samples, frames and events, so it equals the file of a single run of that scene:
exactly in float64; in float32 to round-off that the charge's chaotic motion grows
(the neighbour-list order differs in a batch), i.e. statistically.

**Execution.** Tasks are the batches, run on Dask: a ``LocalCluster`` of
processes on this machine (``workers`` processes, default the number of cores, one
thread each), or an existing cluster (``scheduler="tcp://host:port"``; warpmill must
be installed on its workers and ``outdir`` must be on a file system they share).
When the sweep's device is CUDA (``run.device = "cuda"``) and GPUs are present, the
local cluster has one worker per GPU, each with the worker resource ``GPU = 1``, and
each task is pinned to its worker's GPU: ``run.device = "cuda:K"`` with K the worker's
index (``pick_device``).  On an existing cluster a worker's ``WARPMILL_DEVICE``
environment variable names its device; tasks ask for the ``GPU`` resource only when
the cluster's workers offer it.  An explicit ``cuda:N`` in the scene is kept.

**Test hooks** (environment of the sweep driver, read when ``run_sweep`` starts):

- ``WARPMILL_SWEEP_FAIL=PATTERN[@N][;PATTERN[@N]...]``: a run whose id starts with
  PATTERN, or whose scene has the setting PATTERN = ``section.key=value`` (e.g.
  ``mill.speed_percent_critical=50``), raises ``RuntimeError("injected failure")``
  inside its worker task on its first N attempts (all attempts without ``@N``);
- ``WARPMILL_SWEEP_FAKE_GPUS=K``: behave as if this machine had K GPUs (one worker
  per "GPU", the ``GPU`` resource, tasks pinned to ``cuda:0 .. cuda:K-1``) but run
  the kernels on the CPU; the index's ``device`` column tells the pinned device.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import socket
import sys
import time
import traceback
import uuid
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .scene import _SCHEMA, Scene, SceneError, _get, _parse_value, _toml_value, default_scene

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

SMALL_MILL_BALLS = 4000
"""Mills of at most this many balls are batched with others; larger ones run alone."""

MAX_POINTS = 100_000
"""Largest grid a sweep accepts."""

ROUTES = ("power_torque", "power_balance", "power_dissipation")

RESULT_COLUMNS = ("n_balls", "dt_s", "wall_time_s", "batch_size", "attempts",
                  *(f"{r}{s}" for r in ROUTES for s in ("_W", "_W_stderr", "_W_per_m")),
                  "device", "file", "error")

INDEX_COLUMNS = ("id", "status", "<grid keys>", "seed", *RESULT_COLUMNS)
"""Columns of index.csv: id; status ("complete", "failed" or "pending"); one column per
grid key (dotted scene setting); seed (run.seed); n_balls; dt_s [s]; wall_time_s [s]
(of the task that ran it: a whole batch); batch_size (worlds in that batch);
attempts (tries in the latest sweep invocation, 0 if skipped); for each power route
R: R_W and R_W_stderr (steady-state mean and its standard error, whole mill length
[W]) and R_W_per_m [W/m]; device (where it ran); file (run file, relative to
outdir); error (the last error of a failed run, one line)."""

FAIL_ENV = "WARPMILL_SWEEP_FAIL"
FAKE_GPUS_ENV = "WARPMILL_SWEEP_FAKE_GPUS"
DEVICE_ENV = "WARPMILL_DEVICE"


class SweepError(RuntimeError):
    """A sweep that cannot start (outdir in use, no such device, no cluster)."""


# ----------------------------------------------------------------------------- grid
def _rule(key):
    sec, _, name = key.rpartition(".")
    if sec not in _SCHEMA or name not in _SCHEMA[sec]:
        allowed = ", ".join(f"{s}.{k}" for s in _SCHEMA for k in _SCHEMA[s])
        raise SceneError(f"grid key {key!r}: unknown setting (use section.key); allowed: {allowed}")
    return _SCHEMA[sec][name]


def _split_top(text):
    """Split at commas outside brackets and quotes."""
    out, depth, cur, quote = [], 0, [], None
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur))
    return [s.strip() for s in out]


def _as_number(s):
    try:
        v = tomllib.loads(f"v = {s.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return None
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def parse_range(key, spec):
    """Values of "start:stop:step" (inclusive; step defaults to 1), or None if spec is not a range."""
    parts = spec.split(":")
    if len(parts) not in (2, 3):
        return None
    nums = [_as_number(p) for p in parts]
    if any(n is None for n in nums):
        return None
    start, stop = nums[0], nums[1]
    step = nums[2] if len(nums) == 3 else 1
    if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)) or step <= 0 or stop < start:
        raise SceneError(f"grid {key}={spec}: a range is start:stop:step with start <= stop and step > 0")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > MAX_POINTS:
        raise SceneError(f"grid {key}={spec}: {n} values; at most {MAX_POINTS}")
    integer = all(isinstance(x, int) for x in (start, stop, step)) or _rule(key).kind == "int"
    vals = [start + i * step for i in range(n)]
    return [int(round(v)) for v in vals] if integer else [float(f"{v:.12g}") for v in vals]


def parse_values(key, spec):
    """Values of one axis from its command-line text: a range "start:stop:step", a comma
    list "45,75,90" (each item TOML, a bare word is a string) or a TOML array "[a, b]"."""
    rule = _rule(key)
    spec = str(spec).strip()
    if not spec:
        raise SceneError(f"grid {key}=: give values (a,b,c or start:stop:step)")
    rng = parse_range(key, spec)
    if rng is not None:
        return rng
    if spec.startswith("[") and rule.kind != "pairs":
        try:
            v = tomllib.loads(f"v = {spec}")["v"]
        except tomllib.TOMLDecodeError:
            v = None
        if isinstance(v, list):
            return v
    return [_parse_value(item, rule) for item in _split_top(spec)]


def parse_grid_arg(text):
    """"key=values" (a --grid option) -> (key, [values])."""
    key, eq, spec = str(text).partition("=")
    key = key.strip()
    if not eq or not key:
        raise SceneError(f"--grid {text!r}: use --grid section.key=values (a,b,c or start:stop:step)")
    return key, parse_values(key, spec)


def _override(key, value):
    return f"{key}=none" if value is None else f"{key}={_toml_value(value)}"


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _base_scene(base) -> Scene:
    if base is None:
        return default_scene()
    if isinstance(base, Scene):
        return base.validate()
    if isinstance(base, Mapping):
        return Scene.from_dict(base)
    return Scene.from_toml(base)


def _axis_values(key, values):
    if isinstance(values, str):
        return parse_values(key, values)
    if isinstance(values, (list, tuple, range, np.ndarray)):
        vals = [v.item() if isinstance(v, np.generic) else v for v in values]
        rule = _rule(key)
        return [_parse_value(v, rule) if isinstance(v, str) else v for v in vals]
    return [values]


def expand_grid(base=None, grid: Mapping | None = None, seeds: int | None = None) -> list[Scene]:
    """The scenes of a sweep: ``base`` (Scene, scene TOML path, nested dict or None = the
    reference mill) with every combination of ``grid`` (dotted key -> list of values, or a
    range/list string as on the command line), the last key varying fastest, and seeds
    innermost (``run.seed = 0 .. seeds-1``; None keeps the base seed).  Every point is
    validated first: a bad key or value raises SceneError naming it and its allowed range."""
    scene = _base_scene(base)
    axes = {}
    for key, values in (grid or {}).items():
        key = str(key).strip()
        vals = _axis_values(key, values)
        if not vals:
            raise SceneError(f"grid {key}: no values")
        for v in vals:
            try:
                scene.with_overrides([_override(key, v)])
            except SceneError as e:
                raise SceneError(f"grid {key}={v!r}: {e}") from None
        axes[key] = vals
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_POINTS:
            raise SceneError(f"seeds = {seeds!r}: must be an integer in [1, {MAX_POINTS}]")
        if "run.seed" in axes:
            raise SceneError("grid run.seed and seeds: give only one of them")
        axes["run.seed"] = list(range(seeds))
    n = math.prod(len(v) for v in axes.values())
    if n > MAX_POINTS:
        raise SceneError(f"grid: {n} points; at most {MAX_POINTS}")
    out = []
    for combo in itertools.product(*axes.values()):
        sets = [_override(k, v) for k, v in zip(axes, combo)]
        try:
            out.append(scene.with_overrides(sets) if sets else scene)
        except SceneError as e:
            point = ", ".join(f"{k}={v!r}" for k, v in zip(axes, combo))
            raise SceneError(f"grid point ({point}): {e}") from None
    return out


def load_sweep_file(path):
    """Read a sweep TOML file -> (base Scene, grid {key: values}, options {seeds, batch, retries}).

    Form::

        seeds = 3                 # optional; also batch, retries
        base = "scene.toml"       # optional base scene file (relative to this file) ...
        [base]                    # ... or a table of overrides (scene-file form), which may
        scene = "scene.toml"      #     name the base file with `scene`
        mill.length = 0.2
        [grid]
        "mill.speed_percent_critical" = "10:100:10"   # a range, or a list:
        liner.profile = ["45", "75", "90"]            # dotted keys nest; both forms work
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SceneError(f"{p}: sweep file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(f"{p}: cannot read the sweep file: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{p}: invalid TOML: {e}") from None
    return _sweep_from_dict(data, p.parent, str(p))


def is_sweep_file(path) -> bool:
    """True for a TOML file with a [grid] or a base entry (a sweep file), not a scene file."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return "grid" in data or "base" in data


def _sweep_from_dict(data, root, where):
    allowed = ("base", "grid", "seeds", "batch", "retries")
    for k in data:
        if k not in allowed:
            raise SceneError(f"{where}: {k}: unknown entry of a sweep file; allowed: {', '.join(allowed)}")
    base_entry = data.get("base")
    scene_file, overrides = None, {}
    if isinstance(base_entry, str):
        scene_file = base_entry
    elif isinstance(base_entry, Mapping):
        overrides = dict(base_entry)
        scene_file = overrides.pop("scene", None)
        if scene_file is not None and not isinstance(scene_file, str):
            raise SceneError(f"{where}: base.scene = {scene_file!r}: must be a scene file path")
    elif base_entry is not None:
        raise SceneError(f"{where}: base = {base_entry!r}: must be a scene file path or a table of settings")
    try:
        if scene_file is not None:
            f = Path(scene_file)
            base = Scene.from_toml(f if f.is_absolute() else Path(root) / f)
        else:
            base = default_scene()
        if overrides:
            base = base.with_overrides([_override(k, v) for k, v in _flatten(overrides).items()])
        grid_tab = data.get("grid", {})
        if not isinstance(grid_tab, Mapping):
            raise SceneError(f"grid = {grid_tab!r}: must be a table of key = [values]")
        grid = {}
        for k, v in _flatten(grid_tab).items():
            _rule(k)
            grid[k] = v
    except SceneError as e:
        raise SceneError(f"{where}: {e}") from None
    opts = {}
    for k in ("seeds", "batch", "retries"):
        if k in data:
            v = data[k]
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "retries" else 1):
                raise SceneError(f"{where}: {k} = {v!r}: must be an integer >= {0 if k == 'retries' else 1}")
            opts[k] = v
    return base, grid, opts


# ----------------------------------------------------------------------------- ids, files
def canonical_toml(scene: Scene) -> str:
    return scene.to_toml()


def run_id(scene: Scene) -> str:
    """Stable id of a grid point: 16 hex digits of the SHA-256 of its canonical TOML."""
    return hashlib.sha256(canonical_toml(scene).encode("utf-8")).hexdigest()[:16]


def _file_state(path):
    """(status, summary dict or None) of a run file; (None, None) if missing or unreadable."""
    if not os.path.exists(path):
        return None, None
    try:
        import h5py

        with h5py.File(path, "r") as f:
            status = f.attrs.get("status", "unknown")
            status = status.decode() if isinstance(status, bytes) else str(status)
            summary = json.loads(f["summary/json"].asstr()[()]) if "summary/json" in f else None
        return status, summary
    except (OSError, KeyError, ValueError):
        return "unreadable", None


def is_complete(path) -> bool:
    return _file_state(path)[0] == "complete"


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
class WorldSplitter:
    """Writer-like object for ``warpmill.run.run``: takes the batch's series rows, frames
    and events (``append_series``, ``append_frame``, ``append_events``) and writes each
    world's part to that world's own RunWriter (its balls: ``ball_world == w``, numbered
    from 0; its events with world-local ball and liner element numbers; its samples up to
    the end of its own run), so a world's file equals the file of a single run of its
    scene.  ``paths`` are the final file names: the writers write temporaries beside them
    (``.<name>.tmp-*``) that ``finish(w, summary)`` closes and renames onto them."""

    def __init__(self, model, scenes, paths, series_names):
        from .io import RunWriter

        self.model, self.scenes, self.paths = model, scenes, list(paths)
        self.tmp_paths = [os.path.join(os.path.dirname(p), f".{os.path.basename(p)}.tmp-{uuid.uuid4().hex[:8]}")
                          for p in self.paths]
        self.masks = [model.ball_world == w for w in range(model.n_worlds)]
        self.offsets = [int(np.argmax(k)) for k in self.masks]  # a world's balls are contiguous
        self.n_events = [0] * model.n_worlds
        dt = model.dt
        s0 = scenes[0]
        settle = int(math.ceil(s0.time.settle / dt))
        self.steps = [settle + int(math.ceil(s.time.revolutions * (2 * math.pi / abs(s.omega())) / dt))
                      for s in scenes]
        self.t_end = [n * dt + 0.5 * dt for n in self.steps]
        self.writers = []
        try:
            for w, (s, p) in enumerate(zip(scenes, self.tmp_paths)):
                self.writers.append(RunWriter(p, s.to_toml(), s.to_dict(), self._static(w), 1,
                                              series_names=series_names))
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
        bb = ev["kind"] == 0
        ev["j"][bb] -= off
        seg0, seg1 = int(m.seg_start[w]), int(m.seg_start[w + 1])
        n_seg_all, p0 = int(m.seg_start[-1]), int(m.pt_start[w])
        first = 3  # warpmill.kernels.contacts.FIRST_ELEMENT_ID: shell 0, end walls 1, 2
        lift = ev["kind"] == 1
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
        from .io import GLOBAL_SERIES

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
        results += _run_worlds(todo, device, run_device, worker, spec.get("attempt", 1), t0)
    except Exception as e:  # noqa: BLE001
        err = _error_text(e)
        if os.environ.get("WARPMILL_SWEEP_TRACEBACK"):
            err += " | " + " ".join(traceback.format_exc().split())[-1500:]
        results += [_failed(r, err, device, worker, t0, len(todo)) for r in todo]
    return results


def _failed(r, err, device, worker, t0, size):
    return {"id": r["id"], "status": "failed", "error": err, "summary": None, "device": device,
            "worker": worker, "wall_time_s": time.perf_counter() - t0, "batch_size": size}


def _run_worlds(todo, device, run_device, worker, attempt, t0):
    from .engine import Simulation
    from .run import SERIES, run

    scenes = []
    for r in todo:
        s = r["scene"]
        if s.run.device != run_device:
            s = s.with_overrides([f"run.device={json.dumps(run_device)}"])
        scenes.append(s)
    sim = Simulation(scenes)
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


# ----------------------------------------------------------------------------- planning
def run_steps(scene: Scene) -> int:
    """Time steps of a run (settling + turning), as ``warpmill.run.run`` counts them."""
    dt = scene.time_step()
    period = 2 * math.pi / abs(scene.omega())
    return int(math.ceil(scene.time.settle / dt)) + int(math.ceil(scene.time.revolutions * period / dt))


def batch_key(scene: Scene):
    """Scenes with equal keys can run as one batch of worlds: same dimension, precision,
    device, time step, settling time, sample and frame intervals, threads, event
    recording, and the same number of steps (so no world is stepped past its own end)."""
    t, r = scene.time, scene.run
    return (scene.domain.dimension, r.precision, r.device, repr(scene.time_step()), repr(float(t.settle)),
            repr(float(t.sample_interval)), repr(float(t.frame_interval)), r.threads,
            bool(getattr(r, "events", False)), run_steps(scene))


def plan_batches(items, batch: int = 16, n_workers: int = 1) -> list[list]:
    """Group items (objects with .scene and .n_balls) into batches: small mills with equal
    ``batch_key``, at most ``batch`` per batch, in near-equal chunks; batches are split
    further while there are fewer of them than workers.  Large mills run alone."""
    groups: dict = {}
    out = []
    for it in items:
        if it.n_balls > SMALL_MILL_BALLS or batch <= 1:
            out.append([it])
        else:
            groups.setdefault(batch_key(it.scene), []).append(it)

    def chunks(its, k):
        q, r = divmod(len(its), k)
        cuts = np.cumsum([0] + [q + (i < r) for i in range(k)])
        return [its[a:b] for a, b in zip(cuts[:-1], cuts[1:])]

    for its in groups.values():
        out.extend(chunks(its, math.ceil(len(its) / batch)))
    while len(out) < n_workers:
        big = max(range(len(out)), key=lambda i: len(out[i]), default=None)
        if big is None or len(out[big]) < 2:
            break
        out[big:big + 1] = chunks(out[big], 2)
    return out


class _Point:
    __slots__ = ("scene", "id", "path", "n_balls", "row", "attempts")

    def __init__(self, scene, rid, path, n_balls):
        self.scene, self.id, self.path, self.n_balls = scene, rid, path, n_balls
        self.row: dict = {}
        self.attempts = 0


def _fail_rules():
    text = os.environ.get(FAIL_ENV, "").strip()
    rules = []
    for part in filter(None, (p.strip() for p in text.split(";"))):
        pat, _, n = part.partition("@")
        rules.append((pat.strip(), int(n) if n.strip() else None))
    return rules


def _injected(rules, pt, attempt):
    for pat, n in rules:
        if n is not None and attempt > n:
            continue
        if "=" in pat:
            key, _, raw = pat.partition("=")
            key = key.strip()
            try:
                val = _get(pt.scene, key)
                want = _parse_value(raw.strip(), _rule(key))
            except (AttributeError, SceneError):
                continue
            if val == want or str(val) == str(want):
                return True
        elif pt.id.startswith(pat):
            return True
    return False


def _grid_keys(scenes):
    """Dotted settings whose values differ between the scenes (run.seed excluded)."""
    flat = [_flatten(s.to_dict()) for s in scenes]
    keys = []
    for k in dict.fromkeys(k for f in flat for k in f):
        if k == "run.seed":
            continue
        vals = {json.dumps(f.get(k), sort_keys=True, default=str) for f in flat}
        if len(vals) > 1:
            keys.append(k)
    return keys


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    if isinstance(v, (list, tuple)):
        return json.dumps(v)
    return str(v)


def write_index(path, rows, keys):
    """Write index.csv atomically (temporary file, fsync, rename)."""
    cols = ["id", "status", *keys, "seed", *RESULT_COLUMNS]
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: _cell(r.get(c)) for c in cols})
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_index(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


class SweepResult(list):
    """The index rows (dicts, one per run, in grid order) with the sweep's totals:
    done, skipped, failed, pending, wall_time_s, index_path, outdir."""

    done = skipped = failed = pending = 0
    wall_time_s = 0.0
    index_path = outdir = ""


def _lock(outdir):
    path = os.path.join(outdir, ".sweep.lock")
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                other = json.loads(Path(path).read_text())
                alive = other.get("host") == me["host"] and _pid_alive(int(other["pid"]))
            except (OSError, ValueError, KeyError, TypeError):
                alive = False
            if alive:
                raise SweepError(f"{outdir}: in use by another sweep (pid {other['pid']}); "
                                 f"remove {path} if that process is gone") from None
            os.remove(path)  # stale: its sweep was killed
            continue
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        return path
    raise SweepError(f"{outdir}: cannot take the lock {path}")


def _pid_alive(pid):
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def prepare(scenes, outdir) -> list[_Point]:
    """Validate the scenes, give each an id and a file path (duplicates dropped)."""
    from .fill import ball_count

    points, seen = [], set()
    for s in scenes:
        if not isinstance(s, Scene):
            raise SceneError(f"sweep scene {s!r}: must be a Scene")
        s.validate()
        rid = run_id(s)
        if rid in seen:
            continue
        seen.add(rid)
        points.append(_Point(s, rid, os.path.join(outdir, "runs", f"{rid}.h5"), ball_count(s)))
    return points


def _base_row(pt, keys, status):
    row = {"id": pt.id, "status": status, "seed": pt.scene.run.seed, "n_balls": pt.n_balls,
           "dt_s": pt.scene.time_step(), "file": os.path.join("runs", f"{pt.id}.h5"), "error": "",
           "attempts": pt.attempts, "device": pt.scene.run.device}
    for k in keys:
        try:
            row[k] = _get(pt.scene, k)
        except AttributeError:
            row[k] = None
    return row


def _fill_result(row, summary):
    if not summary:
        return
    for c in ("n_balls", "dt_s", "batch_size", "device"):
        if summary.get(c) is not None:
            row[c] = summary[c]
    row["wall_time_s"] = summary.get("batch_wall_time_s", summary.get("wall_time_s"))
    for r in ROUTES:
        for s in ("_W", "_W_stderr", "_W_per_m"):
            row[r + s] = summary.get(r + s)


def run_sweep(scenes, outdir, scheduler=None, workers=None, batch=16, retries=2, progress=True,
              keys=None) -> SweepResult:
    """Run the scenes of a sweep into ``outdir`` (see the module doc) and return the index rows.

    scheduler: None (a LocalCluster of processes on this machine) or a Dask scheduler
    address ("tcp://host:port"), or a ``distributed.Client``; workers: processes of the
    local cluster (default: the number of cores; one per GPU for a CUDA sweep); batch:
    most worlds per batch; retries: extra attempts of a failed run; progress: a tqdm bar
    over runs on stderr; keys: the grid keys for the index columns (default: the
    settings that differ between the scenes)."""
    t0 = time.perf_counter()
    scenes = list(scenes)
    batch = int(batch)
    retries = int(retries)
    if batch < 1:
        raise SceneError(f"batch = {batch!r}: must be an integer >= 1")
    if retries < 0:
        raise SceneError(f"retries = {retries!r}: must be an integer >= 0")
    if workers is not None and int(workers) < 1:
        raise SceneError(f"workers = {workers!r}: must be an integer >= 1")
    outdir = os.fspath(outdir)
    points = prepare(scenes, outdir)
    keys = list(keys) if keys is not None else _grid_keys([p.scene for p in points])
    keys = [k for k in keys if k != "run.seed"]
    fail_rules = _fail_rules()
    cuda = any(p.scene.run.device != "cpu" for p in points)
    n_gpus, fake = (0, False)
    if cuda and scheduler is None:
        n_gpus, fake = local_gpu_count()
        if n_gpus == 0:
            raise SweepError("run.device = 'cuda': no CUDA device on this machine; use run.device = \"cpu\" "
                             "(--device cpu) or a --scheduler whose workers have GPUs")
    os.makedirs(os.path.join(outdir, "runs"), exist_ok=True)
    lock = _lock(outdir)
    index_path = os.path.join(outdir, "index.csv")
    result = SweepResult()
    result.index_path, result.outdir = index_path, outdir
    try:
        for f in os.listdir(os.path.join(outdir, "runs")):  # temporaries of killed runs
            if f.startswith(".") and ".h5.tmp-" in f:
                try:
                    os.remove(os.path.join(outdir, "runs", f))
                except OSError:
                    pass
        pending = []
        for pt in points:
            status, summary = _file_state(pt.path)
            if status == "complete":
                pt.row = _base_row(pt, keys, "complete")
                pt.row["skipped"] = True
                _fill_result(pt.row, summary)
                result.skipped += 1
            else:
                pt.row = _base_row(pt, keys, "pending")
                pending.append(pt)
        rows = lambda: [p.row for p in points]  # noqa: E731
        write_index(index_path, rows(), keys)
        if pending:
            _execute(pending, scheduler, workers, batch, retries, progress, n_gpus, fake, cuda, fail_rules,
                     lambda: write_index(index_path, rows(), keys), len(points), result.skipped)
    finally:
        try:
            os.remove(lock)
        except OSError:
            pass
    result.extend(p.row for p in points)
    result.done = sum(1 for p in points if p.row["status"] == "complete" and not p.row.get("skipped"))
    result.failed = sum(1 for p in points if p.row["status"] == "failed")
    result.pending = sum(1 for p in points if p.row["status"] == "pending")
    result.wall_time_s = time.perf_counter() - t0
    return result


def _execute(pending, scheduler, workers, batch, retries, progress, n_gpus, fake, cuda, fail_rules, save,
             total, skipped):
    import logging

    from distributed import Client, LocalCluster, as_completed

    cluster = None
    own_client = True
    if scheduler is None:
        n = int(workers) if workers else (os.cpu_count() or 1)
        kw = {}
        if cuda:
            n = min(n, n_gpus) if workers else n_gpus
            kw["resources"] = {"GPU": 1}
        n = max(1, min(n, len(pending)))
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR, **kw)
        client = Client(cluster)
        gpu_resource = cuda
    elif isinstance(scheduler, Client):
        client, own_client = scheduler, False
    else:
        try:
            client = Client(scheduler, timeout=30)
        except OSError as e:
            raise SweepError(f"--scheduler {scheduler}: cannot connect: {e}") from None
    try:
        info = client.scheduler_info()["workers"]
        n_workers = max(1, len(info))
        if scheduler is not None:
            gpu_resource = cuda and any(w.get("resources", {}).get("GPU") for w in info.values())
        by_id = {p.id: p for p in pending}
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=skipped, unit="run", desc="warpmill sweep", file=sys.stderr,
                       dynamic_ncols=sys.stderr.isatty(), mininterval=0.2 if sys.stderr.isatty() else 5.0)

        def submit(batch_pts, ac=None):
            for p in batch_pts:
                p.attempts += 1
                p.row["attempts"] = p.attempts
            spec = {"runs": [{"id": p.id, "scene": p.scene, "path": p.path,
                              "fail": _injected(fail_rules, p, p.attempts)} for p in batch_pts],
                    "n_gpus": n_gpus if scheduler is None else 0, "fake_gpus": fake,
                    "attempt": max(p.attempts for p in batch_pts)}
            fut = client.submit(run_batch, spec, pure=False, key=f"warpmill-batch-{uuid.uuid4().hex}",
                                resources={"GPU": 1} if gpu_resource else None)
            fut.warpmill_ids = [p.id for p in batch_pts]
            if ac is not None:
                ac.add(fut)
            return fut

        futs = [submit(b) for b in plan_batches(pending, batch, n_workers)]
        ac = as_completed(futs)
        try:
            for fut in ac:
                ids = fut.warpmill_ids
                try:
                    results = fut.result()
                except Exception as e:  # noqa: BLE001  (a killed worker, a lost task, ...)
                    results = [{"id": i, "status": "failed", "error": _error_text(e), "summary": None}
                               for i in ids]
                retry = []
                for r in results:
                    p = by_id[r["id"]]
                    if r["status"] == "complete":
                        p.row["status"], p.row["error"] = "complete", ""
                        _fill_result(p.row, r["summary"])
                        if bar is not None:
                            bar.update(1)
                    elif p.attempts <= retries:
                        p.row["error"] = r.get("error", "")
                        retry.append(p)
                    else:
                        p.row["status"], p.row["error"] = "failed", r.get("error", "")
                        p.row["device"] = r.get("device", p.row["device"])
                        if bar is not None:
                            bar.update(1)
                for p in retry:  # a failed batch is retried world by world
                    submit([p], ac)
                save()
        finally:
            if bar is not None:
                bar.close()
            for f in futs:
                f.cancel()
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
        save()


# ----------------------------------------------------------------------------- reporting
def format_grid(points, keys, batches=None) -> str:
    """A table of the runs of a sweep (the --dry-run listing)."""
    bnum = {}
    for i, b in enumerate(batches or []):
        for p in b:
            bnum[p.id] = i
    head = ["#", "id", *keys, "seed", "balls", "dt [us]", "batch", "state"]
    rows = []
    for i, p in enumerate(points):
        state = "done" if is_complete(p.path) else "to run"
        rows.append([str(i), p.id, *(_cell(_get(p.scene, k)) for k in keys), str(p.scene.run.seed),
                     str(p.n_balls), f"{p.scene.time_step() * 1e6:.3f}",
                     "-" if p.id not in bnum else str(bnum[p.id]), state])
    widths = [max(len(r[c]) for r in [head, *rows]) for c in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [head, *rows]]
    return "\n".join(lines)


def format_summary(res: SweepResult) -> str:
    lines = ["", "warpmill sweep summary",
             f"  runs      {len(res)}: {res.done} done, {res.skipped} skipped (already complete), "
             f"{res.failed} failed" + (f", {res.pending} not run" if res.pending else ""),
             f"  wall time {res.wall_time_s:.1f} s",
             f"  index     {res.index_path}",
             f"  run files {os.path.join(res.outdir, 'runs')}"]
    for r in res:
        if r["status"] == "failed":
            lines.append(f"  failed    {r['id']} after {r.get('attempts', 0)} attempt(s): {r.get('error', '')}")
    return "\n".join(lines)


__all__ = ["expand_grid", "run_sweep", "run_id", "parse_grid_arg", "parse_values", "load_sweep_file",
           "is_sweep_file", "plan_batches", "batch_key", "pick_device", "run_batch", "WorldSplitter",
           "write_index", "read_index", "format_grid", "format_summary", "SweepResult", "SweepError",
           "INDEX_COLUMNS", "SMALL_MILL_BALLS"]
