"""What the report reads from a sweep: the index, each run's scene and summary, and the
per-run results the figures need (load analysis, torque-arm estimate, impact spectra).

Grid points are keyed by ``(dimension, lifter, ball size [mm], % critical)``; the runs of
one point that differ only in ``run.seed`` are its seeds.  Values of a point are the mean
over its seeds; the error bar is the standard error over the seeds when there are at least
two, else the standard error of the per-revolution means of the single run.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..plan import sample_spans
from ..scene import PROFILES, Scene, SceneError, flatten

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

GRID_SETTINGS = frozenset({
    "mill.speed_percent_critical", "mill.speed_rpm", "liner.profile", "liner.height", "liner.top_width",
    "liner.bottom_width", "liner.face_angle", "media.diameter", "domain.dimension", "domain.slab_thickness",
    "run.seed", "run.device", "run.threads", "run.events",
})
"""Settings that make the grid (or do not change the physics); every other setting must be
equal for runs to share a figure."""

DIM_ORDER = ("2d", "slab", "3d")


class ReportError(RuntimeError):
    """A sweep the report cannot read (no index, no complete run)."""


# ----------------------------------------------------------------------------- runs
@dataclass
class RunInfo:
    """One complete run of the sweep."""

    id: str
    path: str
    scene: Scene
    summary: dict
    row: dict
    dimension: str
    lifter: str
    size_mm: float | None
    speed: float
    seed: int
    signature: str
    work: int = 0
    """Ball-frames in the file (the cost of its load analysis)."""

    @property
    def key(self):
        return (self.dimension, self.lifter, self.size_mm, self.speed)

    def index_value(self, column: str) -> float:
        """A float column of the index row (the summary's value when the row lacks it)."""
        v = self.row.get(column)
        if v in (None, ""):
            v = self.summary.get(column)
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan


def lifter_label(scene: Scene) -> str:
    ln = scene.liner
    if ln.kind == "lifters":
        if ln.profile in PROFILES:
            return str(ln.profile)
        return f"custom {ln.face_angle:g}"
    return ln.kind


def lifter_name(label: str) -> str:
    """'45' -> '45° lifters'."""
    return f"{label}° lifters" if label in PROFILES else f"{label} liner"


def size_mm(scene: Scene) -> float | None:
    if scene.media.sizes is not None:
        return None
    return round(1000.0 * float(scene.media.diameter), 3)


def size_name(mm: float | None) -> str:
    return "mixed sizes" if mm is None else f"{mm:g} mm"


_flat = flatten


def signature(scene: Scene) -> str:
    """The scene's settings outside GRID_SETTINGS, as sorted JSON."""
    flat = {k: v for k, v in _flat(scene.to_dict()).items() if k not in GRID_SETTINGS}
    return json.dumps(flat, sort_keys=True, default=str)


def open_h5(path):
    import h5py

    try:  # a file written in SWMR mode opens only this way
        return h5py.File(path, "r", swmr=True)
    except OSError:
        return h5py.File(path, "r")


def scene_of_file(f) -> Scene:
    text = f["scene/toml"].asstr()[()]
    data = tomllib.loads(text)
    try:
        return Scene.from_dict(data)
    except SceneError:  # e.g. a liner CSV that is not here any more: the stored points do
        liner = data.get("liner", {})
        if liner.get("polyline_csv") and "model/liner_vertices" in f:
            liner.pop("polyline_csv")
            liner["polyline"] = np.asarray(f["model/liner_vertices"][()], float)[:, :2].tolist()
            return Scene.from_dict(data)
        raise


@dataclass
class Sweep:
    """A sweep folder as the report sees it."""

    root: str
    rows: list
    runs: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    pending: list = field(default_factory=list)
    unreadable: list = field(default_factory=list)
    left_out: list = field(default_factory=list)
    """Complete runs whose settings outside the grid differ from the main group's."""
    base: Scene | None = None

    def points(self, dimension=None, lifter=None, size=None, speed=None) -> dict:
        """{key: [RunInfo (seeds)]} of the runs that match the given values (None: any)."""
        out: dict = {}
        for r in self.runs:
            d, l_, s, v = r.key
            if (dimension is None or d == dimension) and (lifter is None or l_ == lifter) and \
                    (size is None or s == size) and (speed is None or abs(v - speed) < 0.05):
                out.setdefault(r.key, []).append(r)
        return dict(sorted(out.items(), key=lambda kv: _sort_key(kv[0])))

    def values(self, axis: str, **match) -> list:
        i = ("dimension", "lifter", "size", "speed").index(axis)
        return sorted({k[i] for k in self.points(**match)}, key=lambda v: _order(axis, v))


def _order(axis, v):
    if axis == "dimension":
        return (DIM_ORDER.index(v) if v in DIM_ORDER else 9, str(v))
    if axis == "lifter":
        try:
            return (0, float(v), "")
        except ValueError:
            return (1, 0.0, str(v))
    return (v is None, v or 0.0)


def _sort_key(k):
    return (_order("dimension", k[0]), _order("lifter", k[1]), _order("size", k[2]), k[3])


def read_index(path) -> list[dict]:
    import csv

    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def load_sweep(root) -> Sweep:
    """Read ``root/index.csv`` and the scene and summary of every complete run file."""
    root = os.fspath(root)
    index = os.path.join(root, "index.csv")
    if not os.path.isfile(index):
        raise ReportError(f"{root}: no index.csv here (not a sweep folder; make one with `warpmill sweep` "
                          "or use `warpmill report --run-study`)")
    rows = read_index(index)
    sw = Sweep(root=root, rows=rows)
    for row in rows:
        status = row.get("status", "")
        if status == "failed":
            sw.failed.append(row)
            continue
        if status != "complete":
            sw.pending.append(row)
            continue
        path = os.path.join(root, row.get("file") or os.path.join("runs", f"{row['id']}.h5"))
        try:
            with open_h5(path) as f:
                scene = scene_of_file(f)
                summary = json.loads(f["summary/json"].asstr()[()]) if "summary/json" in f else {}
                work = int(f["frames/positions"].shape[0] * f["frames/positions"].shape[1]) \
                    if "frames/positions" in f else 0
        except (OSError, KeyError, ValueError, SceneError) as e:
            sw.unreadable.append((row, f"{type(e).__name__}: {e}"))
            continue
        sw.runs.append(RunInfo(id=row["id"], path=path, scene=scene, summary=summary, row=row,
                               dimension=scene.domain.dimension, lifter=lifter_label(scene),
                               size_mm=size_mm(scene), speed=round(scene.percent_critical(), 1),
                               seed=int(scene.run.seed), signature=signature(scene), work=work))
    if sw.runs:
        main, _ = Counter(r.signature for r in sw.runs).most_common(1)[0]
        sw.left_out = [r for r in sw.runs if r.signature != main]
        sw.runs = [r for r in sw.runs if r.signature == main]
        sw.base = sw.runs[0].scene
    return sw


def differing_settings(runs) -> list[str]:
    """Settings outside the grid whose values differ between the given runs."""
    flats = [json.loads(r.signature) for r in runs]
    keys = sorted({k for f in flats for k in f})
    return [k for k in keys if len({json.dumps(f.get(k), sort_keys=True) for f in flats}) > 1]


# ----------------------------------------------------------------------------- statistics
def combine(values, stderrs=None):
    """(mean, standard error, source) of a grid point's seeds: over the seeds when at least two
    values are finite ("seeds"), else the single run's own standard error ("revolutions")."""
    v = np.asarray(values, float)
    ok = np.isfinite(v)
    if ok.sum() >= 2:
        return float(v[ok].mean()), float(v[ok].std(ddof=1) / math.sqrt(ok.sum())), "seeds"
    if ok.sum() == 1:
        e = np.asarray(stderrs if stderrs is not None else [math.nan] * len(v), float)[ok]
        return float(v[ok][0]), float(e[0]), "revolutions"
    return math.nan, math.nan, "none"


def revolution_stderr(per_rev) -> float:
    """Standard error of the mean of per-revolution values (NaN with fewer than two)."""
    a = np.asarray(per_rev, float)
    a = a[np.isfinite(a)]
    return float(a.std(ddof=1) / math.sqrt(len(a))) if len(a) >= 2 else math.nan


# ----------------------------------------------------------------------------- run file parts
def read_parts(path, frames=True, series=False, events=False) -> dict:
    """The parts of a run file the report needs, in ``warpmill.io.read_run``'s layout."""
    with open_h5(path) as f:
        out = {"scene": {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f["scene"].attrs.items()},
               "model": {k: f["model"][k][()] for k in f["model"]}}
        for grp, want in (("frames", frames), ("series", series), ("events", events)):
            if want and grp in f:
                g = f[grp]
                n = min((g[k].shape[0] for k in g), default=0)
                out[grp] = {k: g[k][:n] for k in g}
            else:
                out[grp] = {}
    return out


def steady_window(scene: Scene) -> tuple[float, float, float]:
    """(t_a, t_b, period) [s] of the steady state: rotation starts at time.settle."""
    a, b = scene.steady_window()
    period = 60.0 / scene.speed_rpm()
    t0 = float(scene.time.settle)
    return t0 + a * period, t0 + b * period, period


def load_analysis(run: RunInfo) -> dict | None:
    """``analysis.load.analyse_run`` of a run over its steady state, reduced to what the report
    draws; None when it has no steady frames."""
    from ..analysis.load import REGIMES, analyse_run

    d = read_parts(run.path, frames=True)
    if not len(d["frames"].get("time", ())):
        return None
    a, b = run.scene.steady_window()
    try:
        res = analyse_run(d, world=0, start_rev=a, end_rev=b)
    except ValueError:
        return None
    st, rep, reg = res["shoulder_toe"], res["repose"], res["regimes"]
    frames = res["frames"]
    last = int(frames[-1])
    fr = d["frames"]
    model = d["model"]
    polys = []
    if "liner_vertices" in model and "liner_counts" in model:
        verts, counts = np.asarray(model["liner_vertices"], float), np.asarray(model["liner_counts"], int)
        if len(counts):
            polys = np.split(verts[:, :2], np.cumsum(counts)[:-1])
    rev_of = lambda i: (float(fr["time"][i]) - res["rotation_start_s"]) / res["period_s"]  # noqa: E731
    return {
        "direction": res["direction"], "period_s": res["period_s"], "mill_radius": res["mill_radius"],
        "inner_radius": res["inner_radius"], "n_frames": res["n_frames"],
        "revolutions": res["revolutions"], "first_rev": rev_of(int(frames[0])),
        "toe": plot_angle(st["toe_deg"], res["direction"], "toe"),
        "shoulder": plot_angle(st["shoulder_deg"], res["direction"], "shoulder"),
        "impact_toe": st["impact_toe_deg"],
        "toe_per_rev": plot_angle(st["toe_per_group"], res["direction"], "toe"),
        "shoulder_per_rev": plot_angle(st["shoulder_per_group"], res["direction"], "shoulder"),
        "chord": rep.get("chord_deg", math.nan), "surface": rep.get("surface_deg", math.nan),
        "chord_per_rev": chord_angles(st["toe_per_group"], st["shoulder_per_group"], res["direction"]),
        "surface_per_rev": np.asarray(rep.get("surface_per_group", []), float),
        "fractions": {k: float(reg[k]) for k in REGIMES if k in reg},
        "pdp": res["position_density"],
        "paths": res["paths"]["polylines"], "path_revolution": math.floor(rev_of(int(frames[0]))),
        "frame": {"positions": np.asarray(fr["positions"][last], float), "radii": np.asarray(model["radii"], float),
                  "liner_angle": float(np.asarray(fr["liner_angle"], float).reshape(len(fr["time"]), -1)[last, 0]),
                  "time": float(fr["time"][last]), "revolution": rev_of(last),
                  "labels": np.asarray(reg["labels"][-1]) if "labels" in reg else None},
        "liner_polygons": polys,
    }


def chord_angles(toe_deg, shoulder_deg, direction) -> np.ndarray:
    """Chord angle of repose [deg] from toe and shoulder (study convention), as
    ``analysis.load.dynamic_angle_of_repose`` computes it: the rise of the toe-to-shoulder
    chord over its run, atan2(y_s - y_t, x_t - x_s), in the cw-equivalent frame."""
    from ..analysis.angles import convert, point

    t = np.atleast_1d(np.asarray(toe_deg, float))
    s = np.atleast_1d(np.asarray(shoulder_deg, float))
    if t.size == 0:
        return np.zeros(0)
    xt, yt = point(np.atleast_1d(convert(t, direction)), 1.0)
    xs, ys = point(np.atleast_1d(convert(s, direction)), 1.0)
    return np.degrees(np.arctan2(ys - yt, xt - xs))


def plot_angle(deg, direction, kind):
    """Study angles made continuous for plotting and averaging: in the rotation sense the shoulder
    is wrapped to [-90, 270) (a shoulder past 12 o'clock stays next to the others) and the toe to
    [0, 360); then back to the study convention without wrapping (for ccw: 360 - phi)."""
    from ..analysis.angles import convert

    a = np.asarray(deg, float)
    phi = np.asarray(convert(a, direction), float)
    phi = (phi + 90.0) % 360.0 - 90.0 if kind == "shoulder" else phi % 360.0
    out = phi if direction == "cw" else 360.0 - phi
    return float(out) if np.ndim(out) == 0 else out


def torque_arm(run: RunInfo) -> dict:
    """Torque-arm estimate of the power from the charge's shape: P = omega M g r_c sin(alpha),
    r_c the distance of the charge's centre of mass from the axis and alpha its angle from the
    downward vertical towards the rising side (series com_x, com_y), for the mill length
    (x L / slice).  Per steady revolution, then the mean and its standard error.  Also the
    torque-route power of the same revolutions."""
    d = read_parts(run.path, frames=False, series=True)
    s, model, sc = d["series"], d["model"], run.scene
    nan = {"power_W": math.nan, "power_W_stderr": math.nan, "r_c_m": math.nan, "alpha_deg": math.nan}
    if "com_x" not in s or not len(s["com_x"]):
        return nan
    rev = np.asarray(s["revolution"], float).reshape(len(s["com_x"]), -1)[:, 0]
    cx = np.asarray(s["com_x"], float).reshape(len(rev), -1)[:, 0]
    cy = np.asarray(s["com_y"], float).reshape(len(rev), -1)[:, 0]
    a, b = sc.steady_window()
    sel = (rev > a) & (rev <= b + 1e-9) & np.isfinite(cx) & np.isfinite(cy)
    if not sel.any():
        return nan
    blocks = np.floor(rev[sel] - a).astype(int)
    sgn = 1.0 if sc.mill.direction == "cw" else -1.0  # the charge rises at x < 0 in a cw mill
    mass = float(np.sum(model["masses"]))
    w, g = abs(sc.omega()), float(sc.mill.gravity)
    thick = float(run.summary.get("slice_thickness_m") or _slice(sc))
    scale = float(sc.mill.length) / thick

    def est(x, y):
        r_c = math.hypot(x, y)
        alpha = math.atan2(-sgn * x, -y)
        return w * mass * g * r_c * math.sin(alpha) * scale, r_c, math.degrees(alpha)

    span = sample_spans(s["time"])[sel]  # weighted as the balance route's means (warpmill.run.steady_state)

    def mean(v, keep):
        return np.average(v[sel][keep], weights=span[keep])

    per = [est(mean(cx, blocks == k), mean(cy, blocks == k))[0] for k in np.unique(blocks)]
    every = np.ones(len(span), dtype=bool)
    p, r_c, alpha = est(mean(cx, every), mean(cy, every))
    return {"power_W": p, "power_W_stderr": revolution_stderr(per), "r_c_m": r_c, "alpha_deg": alpha,
            "mass_kg": mass, "scale": scale}


def _slice(sc: Scene) -> float:
    if sc.domain.dimension == "2d":
        return sc.max_diameter()
    if sc.domain.dimension == "slab":
        return sc.slab_thickness()
    return float(sc.mill.length)


def analyse_one(run: RunInfo):
    """(load analysis, torque-arm estimate, error text) of one run (a process-pool task)."""
    a = arm = None
    err = ""
    try:
        a = load_analysis(run)
    except Exception as e:  # noqa: BLE001  reported in the report, the other runs go on
        err = f"load analysis: {type(e).__name__}: {e}"
    try:
        arm = torque_arm(run)
    except Exception as e:  # noqa: BLE001
        err += f" torque arm: {type(e).__name__}: {e}"
    return a, arm, err.strip()


def read_events(run: RunInfo) -> dict:
    return read_parts(run.path, frames=False, events=True)["events"]


def this_machine() -> str:
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{platform.node()} ({platform.system()} {platform.release()}, {cpu}, {os.cpu_count()} cores, " \
           f"Python {platform.python_version()})"


def relpath(path, start) -> str:
    try:
        return os.path.relpath(path, start)
    except ValueError:
        return str(Path(path).resolve())
