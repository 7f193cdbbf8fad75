"""HDF5 run file: a result that a crash or Ctrl-C leaves readable up to the last flush.

Layout (all lengths SI, angles in rad, see ``UNITS``)::

    /                 attrs: format, format_version, status, n_worlds, n_balls
    /scene/toml       the scene file text (string dataset); /scene attrs = scene dict, flattened
    /model/<name>     static arrays (radii, masses, ball_world, ...), attr ``units``
    /series/<name>    one row per sample: (S,) for GLOBAL_SERIES, else (S, n_worlds); float64
    /frames/time      (F,) s;  /frames/liner_angle (F, n_worlds) rad
    /frames/positions, velocities, spins   (F, N, 3) m, m/s, rad/s; float32
    /summary          attrs = scalar/string entries; /summary/json = the whole summary
    /analysis/<name>  analysis groups (write_group)

Every /series and /frames dataset is created up-front and the file is closed again.
Appends are buffered; ``flush()`` (every ``flush_every`` appends once ``flush_seconds`` have
passed since the last flush, and at close) opens the
file, writes the buffered rows in blocks and closes it. So between flushes the file on
disk is a closed, consistent HDF5 file: a reader (``h5py.File(path, "r")``, ParaView, a
user's script) may open it while the run goes on, and a killed writer leaves a file that
opens as it is, with every sample up to the last flush. The file is written without SWMR
and with superblock version 2 (``libver=("v108", "latest")``): SWMR (and any write access
to a version-3 superblock) marks the superblock "open for write", and a file so marked
when its writer dies opens only with ``swmr=True`` or after ``h5clear -s``.
(A kill inside the few milliseconds of a flush may leave that flush's block cut short
in some datasets; ``read_run`` cuts every group to its common length.) A writer that
finds the file locked by a reader waits up to ``LOCK_WAIT_S``, then writes without the lock. ``close()`` writes ``status``, the summary and the analysis groups.
``status`` is "running" while open (or in a file whose writer died), "complete" after a
clean close, "interrupted" after a close from an exception (``with`` block left by
KeyboardInterrupt, ...).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
import time
from typing import Any, Mapping, Sequence

import h5py
import numpy as np

from .schema import EVENT_FIELDS, EVENT_UNITS, KIND_NAMES

FORMAT = "warpmill-run"
FORMAT_VERSION = 1

UNITS: dict[str, str] = {
    # series (warpmill.run.SERIES): time and mill motion
    "time": "s", "revolution": "1", "liner_angle": "rad",
    # power, by the three routes of SPEC §2
    "torque": "N m", "power_torque": "W", "power_balance": "W", "power_dissipation": "W",
    # energies
    "kinetic_energy": "J", "potential_energy": "J", "elastic_energy": "J",
    "dissipated_energy": "J", "dissipated_normal": "J", "dissipated_tangential": "J", "work_liner": "J",
    # charge centre of mass
    "com_x": "m", "com_y": "m",
    # frames
    "positions": "m", "velocities": "m/s", "spins": "rad/s",
    # model (static)
    "radii": "m", "masses": "kg", "inertia": "kg m^2", "ball_world": "1",
    "liner_vertices": "m", "liner_counts": "1",
}
"""Unit of every known series/frame/model dataset. Add a name here before writing it."""

GLOBAL_SERIES = frozenset({"time"})
"""Series shared by all worlds: stored (S,), not (S, n_worlds)."""

FRAME_NAMES = ("time", "liner_angle", "positions", "velocities", "spins")

LIBVER = ("v108", "latest")
"""HDF5 format bounds of a new run file: superblock version 2, which HDF5 never refuses to
open after a crash (version 3, of ``libver="latest"``, is refused until ``h5clear -s``)."""
LOCK_WAIT_S = 2.0
"""How long a writer (or ``read_run``) waits for a file another process has open."""


def _unit(name: str) -> str:
    try:
        return UNITS[name]
    except KeyError:
        raise KeyError(f"no unit known for dataset {name!r}: add it to warpmill.io.UNITS") from None


def json_safe(x: Any) -> Any:
    """A nested structure made fit for strict JSON: numpy scalars and arrays as Python
    numbers and lists, NaN and inf as None (null)."""
    if isinstance(x, Mapping):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (set, tuple)):
        return list(x)
    return str(x)


def _flatten(d: Mapping, prefix: str = "") -> dict[str, Any]:
    """Nested dict -> {"a.b.c": value}; values an HDF5 attribute can hold as-is."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        elif isinstance(v, (bool, int, float, str, np.generic)):
            out[key] = v
        elif v is None:
            out[key] = "None"
        else:
            arr = np.asarray(v) if isinstance(v, (list, tuple, np.ndarray)) else None
            if arr is not None and arr.dtype.kind in "biuf" and arr.size > 0:
                out[key] = arr
            else:  # strings, ragged lists, lists of tables, ...: keep as JSON text
                out[key] = json.dumps(v, default=_jsonable)
    return out


def _write_array(g: h5py.Group, name: str, value: Any) -> None:
    """Write ``value`` (array, or (array, unit)) as dataset ``name`` with a units attr when known."""
    unit = UNITS.get(name.rsplit("/", 1)[-1])
    if isinstance(value, tuple) and len(value) == 2 and isinstance(value[1], str):
        value, unit = value
    ds = g.create_dataset(name, data=np.asarray(value))
    if unit is not None:
        ds.attrs["units"] = unit


RUN_FLUSH_SECONDS = 1.0
"""Least time between two flushes of a single run's file (``warpmill run``, ``warpmill.api``):
a reader sees the run at most about a second late, and a killed run loses at most that."""


class RunWriter:
    """Writer of one run file; use as a context manager.

    path: file to create; an existing file is refused (FileExistsError) unless
        ``overwrite=True``.
    scene_toml: scene file text; scene_dict: the validated scene (nested dict).
    static: model arrays for /model; a value may be ``(array, unit)``.
    n_worlds: worlds run side by side; series rows hold one value per world.
    series_names: every /series dataset, created up-front (names must be in UNITS).
    flush_every: flush after this many appends (series and frames together) ...
    flush_seconds: ... once this long has passed since the last flush [s] (0: at once).  A
        flush costs ~10 ms (open, append, close); a small mill makes 50 samples in a few
        milliseconds, so a run (``warpmill run``) flushes at most about once a second.
    n_balls: balls in a frame (all worlds); default ``len(static["radii"])``.
    """

    def __init__(self, path, scene_toml: str, scene_dict: dict, static: dict[str, Any],
                 n_worlds: int, series_names: Sequence[str] = ("time",), flush_every: int = 50,
                 *, n_balls: int | None = None, overwrite: bool = False, flush_seconds: float = 0.0):
        self.path = os.fspath(path)
        self.n_worlds = int(n_worlds)
        self.flush_every = max(1, int(flush_every))
        self.flush_seconds = float(flush_seconds)
        if not self.flush_seconds >= 0.0:
            raise ValueError(f"flush_seconds = {flush_seconds!r}: must be >= 0")
        self._flushed_at = time.monotonic()
        self.series_names = list(dict.fromkeys(series_names))
        for name in self.series_names:
            _unit(name)
        if n_balls is None:
            if "radii" not in static:
                raise ValueError("give n_balls or static['radii']")
            r = static["radii"]
            n_balls = len(r[0] if isinstance(r, tuple) else r)
        self.n_balls = int(n_balls)
        if self.n_worlds < 1 or self.n_balls < 1:
            raise ValueError("n_worlds and n_balls must be >= 1")
        if os.path.exists(self.path) and not overwrite:
            raise FileExistsError(f"{self.path} exists; refusing to overwrite it (overwrite=True to replace)")
        self.n_series = 0  # rows appended (written to the file at the next flush)
        self.n_frames = 0
        self._since_flush = 0
        self._pending: list[tuple[str, Any]] = []
        self._sbuf: list[dict] = []  # series rows, frames and events waiting for flush()
        self._fbuf: list[tuple] = []
        self._ebuf: list[dict] = []
        self.status = "running"
        self.closed = False
        self._critical, self._sigint_pending, self._prev_sigint = 0, False, None
        f = h5py.File(self.path, "w" if overwrite else "x", libver=LIBVER)
        try:
            with f:
                self._create(f, scene_toml, scene_dict, static)
        except BaseException:
            os.remove(self.path)
            raise
        if threading.current_thread() is threading.main_thread():
            prev = signal.getsignal(signal.SIGINT)
            if callable(prev):  # defer Ctrl-C while a row is written (see _atomic)
                self._prev_sigint = prev
                signal.signal(signal.SIGINT, self._on_sigint)

    def _on_sigint(self, signum, frame):
        if self._critical:
            self._sigint_pending = True
        else:
            self._prev_sigint(signum, frame)

    @contextlib.contextmanager
    def _atomic(self):
        """Hold back SIGINT while HDF5 calls run: a KeyboardInterrupt raised inside h5py
        (e.g. in a weakref callback, where Python swallows it) would be lost or leave a
        half-written row; it is raised when the block ends instead."""
        self._critical += 1
        try:
            yield
        finally:
            self._critical -= 1
        if not self._critical and self._sigint_pending:
            self._sigint_pending = False
            raise KeyboardInterrupt

    def _create(self, f, scene_toml, scene_dict, static):
        w, n = self.n_worlds, self.n_balls
        f.attrs.update(format=FORMAT, format_version=FORMAT_VERSION, status="running",
                       n_worlds=w, n_balls=n)
        sc = f.create_group("scene")
        sc.create_dataset("toml", data=scene_toml, dtype=h5py.string_dtype())
        sc.attrs.update(_flatten(scene_dict))
        model = f.create_group("model")
        for name, value in static.items():
            _write_array(model, name, value)
        series = f.create_group("series")
        for name in self.series_names:
            shape = (0,) if name in GLOBAL_SERIES else (0, w)
            ds = series.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:],
                                       chunks=(1024,) + shape[1:], dtype="f8", fillvalue=np.nan)
            ds.attrs["units"] = UNITS[name]
        frames = f.create_group("frames")
        per = max(1, min(64, (1 << 20) // (n * 12)))  # frames per chunk, chunks <= ~1 MiB
        for name, shape, chunk in (("time", (0,), (256,)), ("liner_angle", (0, w), (256, w)),
                                   *((k, (0, n, 3), (per, n, 3)) for k in FRAME_NAMES[2:])):
            ds = frames.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:],
                                       chunks=chunk, dtype="f8" if name == "time" else "f4")
            ds.attrs["units"] = UNITS[name]
        ev = f.create_group("events")
        for name, dtype, _, _ in EVENT_FIELDS:
            ds = ev.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(8192,), dtype=dtype)
            ds.attrs["units"] = EVENT_UNITS[name]
        ev.attrs["kinds"] = ", ".join(f"{k} {name}" for k, name in enumerate(KIND_NAMES))

    # -- appends ----------------------------------------------------------------
    def append_series(self, row: Mapping[str, float | np.ndarray]) -> None:
        """Append one sample. Each value is a scalar or an (n_worlds,) array (SI units,
        see UNITS); series missing from ``row`` get NaN. Unknown names raise KeyError."""
        self._check_open()
        for name in row:
            _unit(name)
            if name not in self.series_names:
                raise KeyError(f"series {name!r} was not declared in series_names")
        values = {}
        for name, v in row.items():
            v = np.asarray(v, dtype=np.float64)
            if name in GLOBAL_SERIES and v.ndim != 0:
                raise ValueError(f"series {name!r} is shared by all worlds: give a scalar")
            if v.ndim not in (0, 1) or (v.ndim == 1 and v.shape != (self.n_worlds,)):
                raise ValueError(f"series {name!r}: want a scalar or shape ({self.n_worlds},), got {v.shape}")
            values[name] = v
        self._sbuf.append(values)  # written in blocks at flush(): one resize per dataset
        self.n_series += 1
        self._tick()

    def _write_buffers(self, f: h5py.File) -> None:
        """Append the buffered series rows, frames and events, one block per dataset."""
        rows, frames, events = self._sbuf, self._fbuf, self._ebuf
        self._sbuf, self._fbuf, self._ebuf = [], [], []
        if rows:
            for name in self.series_names:
                block = np.full((len(rows),) + ((self.n_worlds,) if name not in GLOBAL_SERIES else ()), np.nan)
                for r, values in enumerate(rows):
                    if name in values:
                        block[r] = values[name]
                _extend(f["series"][name], block)
        if frames:
            for k, name in enumerate(FRAME_NAMES):
                _extend(f["frames"][name], np.stack([fr[k] for fr in frames]))
        for name, *_ in EVENT_FIELDS if events else ():
            _extend(f["events"][name], np.concatenate([ev[name] for ev in events]))

    def append_events(self, events: np.ndarray) -> None:
        """Append collision events: a structured array with the fields of
        ``warpmill.schema.EVENT_FIELDS`` (``Simulation.take_events()``); ``kind``: an index of
        ``KIND_NAMES``; ``j``: partner ball or liner element."""
        self._check_open()
        if not len(events):
            return
        self._ebuf.append({name: np.array(events[name], dtype=dt) for name, dt, _, _ in EVENT_FIELDS})
        self._tick()

    def append_frame(self, t: float, liner_angle, positions, velocities, spins) -> None:
        """Append one frame: t [s], liner_angle (n_worlds,) [rad], positions [m],
        velocities [m/s], spins [rad/s] each (n_balls, 3); a 2-column array is padded with z = 0."""
        self._check_open()
        n = self.n_balls
        arrays = {}
        for name, a in (("positions", positions), ("velocities", velocities), ("spins", spins)):
            a = np.asarray(a, dtype=np.float32)
            if a.ndim == 2 and a.shape == (n, 2):
                a = np.concatenate([a, np.zeros((n, 1), np.float32)], axis=1)
            if a.shape != (n, 3):
                raise ValueError(f"frame {name}: want shape ({n}, 3), got {a.shape}")
            arrays[name] = a
        ang = np.array(np.broadcast_to(np.asarray(liner_angle, dtype=np.float32), (self.n_worlds,)))
        self._fbuf.append((np.float64(t), ang, *(arrays[k] for k in FRAME_NAMES[2:])))
        self.n_frames += 1
        self._tick()

    def _tick(self):
        self._since_flush += 1
        if self._since_flush >= self.flush_every and time.monotonic() - self._flushed_at >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Write every appended sample to the file (visible to readers, durable against a
        crash of this process): open, append the buffered rows, close."""
        self._check_open()
        if self._sbuf or self._fbuf or self._ebuf:
            with self._atomic():
                with _open_write(self.path) as f:
                    self._write_buffers(f)
        self._since_flush = 0
        self._flushed_at = time.monotonic()

    # -- post-run content (written at close) -------------------------------------
    def write_summary(self, summary: Mapping[str, Any]) -> None:
        """Store the run summary: scalar/string entries as /summary attrs, all of it as
        /summary/json. Written at close() (or at once if already closed)."""
        self._post(("summary", dict(summary)))

    def write_group(self, name: str, arrays: Mapping[str, Any], attrs: Mapping[str, Any] | None = None) -> None:
        """Store analysis results as /analysis/<name>: datasets (a value may be (array, unit);
        known names get UNITS) and attributes. Replaces an existing group of that name."""
        self._post(("group", (name, dict(arrays), dict(attrs or {}))))

    def _post(self, item):
        if self.closed:
            with _open_write(self.path) as f:
                _write_post(f, [item])
        else:
            self._pending.append(item)

    # -- closing ----------------------------------------------------------------
    def close(self, status: str = "complete") -> None:
        """Write the buffered rows, status, summary and analysis groups. Idempotent."""
        if self.closed:
            return
        try:
            with self._atomic():
                self.closed = True
                with _open_write(self.path) as f:
                    self._write_buffers(f)
                    for grp in ("series", "frames"):  # rows of a block half-written by an exception
                        n = min(ds.shape[0] for ds in f[grp].values())
                        for ds in f[grp].values():
                            if ds.shape[0] != n:
                                ds.resize(n, axis=0)
                        setattr(self, "n_" + grp, n)
                    _write_post(f, self._pending)
                    f.attrs.update(status=status, n_series=self.n_series, n_frames=self.n_frames)
                self._pending = []
                self.status = status
        finally:
            if self._prev_sigint is not None and signal.getsignal(signal.SIGINT) == self._on_sigint:
                signal.signal(signal.SIGINT, self._prev_sigint)

    def _check_open(self):
        if self.closed:
            raise ValueError("run file is closed")

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close("complete" if exc_type is None else "interrupted")


def _extend(ds: h5py.Dataset, block: np.ndarray) -> None:
    i0 = ds.shape[0]
    ds.resize(i0 + len(block), axis=0)
    ds[i0:] = block


def _is_lock_error(e: OSError) -> bool:
    return e.errno in (11, 35) or "unable to lock file" in str(e)  # EAGAIN (Linux, macOS)


def _open_locked(path, mode: str) -> h5py.File:
    """h5py.File(path, mode), waiting up to LOCK_WAIT_S while another process has it open
    (a writer between its appends, or a reader); then, for writing, without the lock."""
    deadline = time.monotonic() + LOCK_WAIT_S
    while True:
        try:
            return h5py.File(path, mode)
        except OSError as e:
            if not _is_lock_error(e):
                raise
            if time.monotonic() > deadline:
                if mode == "r":
                    raise
                return h5py.File(path, mode, locking=False)
            time.sleep(0.005)


def _open_write(path) -> h5py.File:
    return _open_locked(path, "r+")


def _write_post(f: h5py.File, items) -> None:
    for kind, value in items:
        if kind == "summary":
            if "summary" in f:
                del f["summary"]
            g = f.create_group("summary")
            g.create_dataset("json", data=json.dumps(value, default=_jsonable), dtype=h5py.string_dtype())
            g.attrs.update({k: v for k, v in _flatten(value).items() if not isinstance(v, np.ndarray)})
        else:
            name, arrays, attrs = value
            path = f"analysis/{name}"
            if path in f:
                del f[path]
            g = f.require_group("analysis").create_group(name)
            for k, a in arrays.items():
                _write_array(g, k, a)
            g.attrs.update(_flatten(attrs))


def _open_read(path) -> h5py.File:
    try:
        return _open_locked(path, "r")
    except OSError as e:
        if _is_lock_error(e):
            raise
        try:  # a file of an older warpmill, written in SWMR mode, whose writer died
            return h5py.File(path, "r", swmr=True)
        except OSError:
            raise e from None


def _attrs(obj) -> dict[str, Any]:
    return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in obj.attrs.items()}


def _read_group(into: dict, name: str, obj) -> None:
    if isinstance(obj, h5py.Group) and (len(obj.attrs) or any(isinstance(v, h5py.Dataset) for v in obj.values())):
        into[name] = {"arrays": {k: v[()] for k, v in obj.items() if isinstance(v, h5py.Dataset)},
                      "attrs": _attrs(obj)}


def read_run(path) -> dict[str, Any]:
    """Read a run file, complete or not (a live or dead writer's file is read to its last flush).

    Returns {"status", "attrs", "scene_toml", "scene" (flattened attrs), "model",
    "series", "frames", "events" (columns of schema.EVENT_FIELDS), "units", "summary",
    "analysis": {name: {"arrays", "attrs"}}}.
    Series (and frames) are cut to their common length, so rows line up.
    """
    with _open_read(path) as f:
        out: dict[str, Any] = {"attrs": _attrs(f), "units": {}}
        out["status"] = out["attrs"].get("status", "unknown")
        out["scene_toml"] = f["scene/toml"].asstr()[()] if "scene/toml" in f else ""
        out["scene"] = _attrs(f["scene"]) if "scene" in f else {}
        for grp in ("model", "series", "frames", "events"):
            g = f.get(grp, {})
            n = min((g[k].shape[0] for k in g if grp != "model"), default=None)
            out[grp] = {k: (g[k][:n] if grp != "model" else g[k][()]) for k in g}
            if grp != "events":  # event units are schema.EVENT_UNITS
                out["units"].update({k: g[k].attrs["units"] for k in g if "units" in g[k].attrs})
        out["summary"] = {}
        if "summary" in f:
            s = f["summary"]
            out["summary"] = json.loads(s["json"].asstr()[()]) if "json" in s else _attrs(s)
        out["analysis"] = {}
        if "analysis" in f:
            f["analysis"].visititems(lambda name, obj: _read_group(out["analysis"], name, obj))
    return out
