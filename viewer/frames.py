"""The frame stream: what every viewer backend shows, from a live simulation or a run file.

A ``Frame`` is one picture of one mill (world 0 of a run): ball positions, speeds and radii,
the liner polygons at the current liner angle, the mill's time, revolutions, % critical speed
and power draw (three routes, rolling means over half a revolution, scaled to the whole mill
length), and the toe / shoulder / repose overlays (``viewer/overlay.py``, from a rolling window of
frames). Two sources make frames the same way (``make_frame``):

* ``LiveSource`` steps a ``warpmill.engine.Simulation`` in a background thread (settle, then
  turn) and publishes a frame at a steady wall-clock rate; its controls (speed, pause, reset,
  restart with another liner or ball size) are commands the stepping thread applies between
  chunks of steps, so the viewer never touches the simulation's arrays;
* ``FileSource`` reads a run file (``warpmill.io.read_run``): frame ``i`` of the run, with the
  series (powers, revolutions) at that frame's time; ``playback.Player`` plays it back in wall time.

The browser viewer (``viewer/live.py``), the video renderer (``viewer/render.py``) and the null
backend of the tests (``viewer/null.py``) all read these frames.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from warpmill.fill import slice_thickness
from warpmill.geometry import build_liner
from warpmill.physics import STANDARD_GRAVITY
from warpmill.plan import plan as make_plan
from warpmill.scene import Scene, SceneError

from .overlay import Overlay, compute_overlay, no_overlay

ROUTES = ("torque", "balance", "dissipation")
"""Power routes of SPEC section 2, as keys of ``Frame.powers``."""

WINDOW_REVS = 0.5
"""Revolutions of frames the overlays and the power means are taken over."""


def _rotate(poly: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return poly @ np.array([[c, s], [-s, c]])


@dataclass
class MillInfo:
    """The static part of what is shown: the mill, its liner at angle 0 and its balls."""

    scene: Scene
    dimension: str
    """"2d", "slab" or "3d"."""
    direction: str
    """"cw" or "ccw", seen from +z (the feed end)."""
    liner_kind: str
    mill_radius: float
    """Shell radius [m] (also for a polyline liner: the scene's mill.radius)."""
    inner_radius: float
    """Smallest distance from the axis to the liner (lifter tips) [m]."""
    outer_radius: float
    """Largest radius of the liner [m]."""
    thickness: float
    """Axial extent of the simulated charge [m]: slice (2d), slab period or mill length (3d)."""
    world_scale: float
    """Factor from the simulated slice to the whole mill length."""
    polygons: list
    """Liner outlines [m] in the liner frame at angle 0, (K, 2) each (lifters, or the polyline)."""
    radii: np.ndarray
    """Ball radii [m], (n,)."""
    sizes: np.ndarray = field(default=None)
    """Distinct ball diameters [m], ascending."""
    size_index: np.ndarray = field(default=None)
    """Index of each ball's diameter in ``sizes``, (n,)."""
    critical_rpm: float = 0.0
    speed_scale: float = 1.0
    """Top of the speed colour ramp [m/s] (viewer/style.py)."""
    frame_interval: float = 0.02
    gravity: float = STANDARD_GRAVITY

    def __post_init__(self):
        d = np.round(2.0 * np.asarray(self.radii, float), 9)
        self.sizes, self.size_index = np.unique(d, return_inverse=True)

    @classmethod
    def from_scene(cls, scene: Scene, radii: np.ndarray, polygons: list | None = None) -> "MillInfo":
        g = build_liner(scene)
        R = float(scene.mill.radius)
        nc = scene.critical_speed_rpm()
        w_c = nc * 2.0 * math.pi / 60.0
        r = np.asarray(radii, float)
        return cls(scene=scene, dimension=scene.domain.dimension, direction=scene.mill.direction,
                   liner_kind=scene.liner.kind, mill_radius=R, inner_radius=float(g.inner_radius),
                   outer_radius=float(max(g.outer_radius, R if g.shell_radius else 0.0)),
                   thickness=float(slice_thickness(scene)), world_scale=scene.mill.length / slice_thickness(scene),
                   polygons=[np.asarray(p, float) for p in (g.polygons if polygons is None else polygons)],
                   radii=r, critical_rpm=nc, speed_scale=2.0 * w_c * (R - float(r.max())),
                   frame_interval=scene.time.frame_interval, gravity=scene.mill.gravity)

    @property
    def has_shell(self) -> bool:
        return self.liner_kind != "polyline"

    def liner_polygons(self, angle: float) -> list:
        """The liner outlines turned to liner angle ``angle`` [rad] (about +z)."""
        return [_rotate(p, angle) for p in self.polygons]

    def omega(self, percent_critical: float) -> float:
        """Signed angular velocity about +z [rad/s] at a % of critical speed ("cw" negative)."""
        w = percent_critical / 100.0 * self.critical_rpm * 2.0 * math.pi / 60.0
        return -w if self.direction == "cw" else w


@dataclass
class Frame:
    """One picture of the mill (SI units; angles of the overlay in degrees, study convention)."""

    info: MillInfo
    index: int
    time: float
    """Simulated time [s]."""
    revolutions: float
    """Revolutions turned since the mill started (0 while settling)."""
    liner_angle: float
    """Liner angle about +z [rad]."""
    percent_critical: float
    positions: np.ndarray
    """Ball centres [m], (n, 3)."""
    velocities: np.ndarray
    """Ball velocities [m/s], (n, 3)."""
    speeds: np.ndarray
    """|v| [m/s], (n,)."""
    radii: np.ndarray
    liner_polygons: list
    """Liner outlines at ``liner_angle`` [m], (K, 2) each."""
    powers: dict
    """Route ("torque", "balance", "dissipation") -> power draw [W] of the whole mill length
    (rolling mean over the last half revolution; NaN when unknown)."""
    overlay: Overlay
    steps_per_second: float = math.nan
    real_time_factor: float = math.nan
    """Simulated seconds per wall-clock second (live)."""
    paused: bool = False
    n_frames: int | None = None
    """Frames of the run (file playback)."""


def make_frame(info: MillInfo, index: int, t: float, revolutions: float, liner_angle: float,
               percent_critical: float, positions, velocities, powers: dict, overlay: Overlay, **kw) -> Frame:
    """Build a Frame (the one place both sources do it)."""
    x = np.asarray(positions)
    v = np.asarray(velocities)
    speeds = np.sqrt(np.einsum("ij,ij->i", v, v, dtype=np.float64))
    return Frame(info=info, index=int(index), time=float(t), revolutions=float(revolutions),
                 liner_angle=float(liner_angle), percent_critical=float(percent_critical), positions=x,
                 velocities=v, speeds=speeds, radii=info.radii, liner_polygons=info.liner_polygons(liner_angle),
                 powers=dict(powers), overlay=overlay, **kw)


# ---------------------------------------------------------------------------- live
class LiveSource:
    """A Simulation of ``scene`` stepped in a background thread; ``latest()`` is the newest Frame.

    ``publish_rate``: frames per wall-clock second; ``overlay_interval``: wall seconds between
    overlay updates (computed in a second thread from the frames of the last ``window_revs``
    revolutions, saved every ``scene.time.frame_interval`` of simulated time).
    """

    kind = "live"

    def __init__(self, scene: Scene, *, publish_rate: float = 30.0, overlay_interval: float = 0.5,
                 window_revs: float = WINDOW_REVS, max_window_values: int = 2_000_000):
        self.publish_rate = float(publish_rate)
        self.overlay_interval = float(overlay_interval)
        self.window_revs = float(window_revs)
        self.max_window_values = int(max_window_values)
        self.percent_critical = float(scene.percent_critical())
        self._cmds: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._latest: Frame | None = None
        self._threads: list[threading.Thread] = []
        self.error: BaseException | None = None
        self.paused = False
        self._build(scene)

    # -- state of one simulation --------------------------------------------------------
    def _build(self, scene: Scene):
        from warpmill.engine import Simulation
        from warpmill.run import Probe

        plan = make_plan(scene)  # the steps of warpmill.run.run, without an end; refuses what cannot run
        if scene.critical_speed_rpm() == 0.0:
            raise SceneError("mill.gravity = 0: the live viewer sets the mill speed in % of critical speed, and "
                             "without gravity there is none; run it (warpmill run --out run.h5) and view the file")
        if getattr(self, "sim", None) is not None:
            self.sim.close()
        self.scene = scene
        self.sim = Simulation(scene)
        self.info = MillInfo.from_scene(scene, self.sim.model.radius)
        self.probe = Probe(self.sim)
        self.plan = plan
        self.rotating = self.plan.settle_steps == 0
        if self.rotating:
            self._start_rotation()
        self.revolutions = 0.0
        n = self.sim.model.n_balls
        self._window = deque(maxlen=max(5, min(400, self.max_window_values // max(n, 1))))
        self._power_rows = deque(maxlen=20000)  # (t, P_torque, P_balance, P_dissipation) per sample
        self._overlay = no_overlay()
        self._rate_marks = deque(maxlen=64)
        self._rate_marks.append((time.perf_counter(), self.sim.step_index, self.sim.time))
        self._published = getattr(self, "_published", 0)  # frame indices go on across restarts
        self._t_publish = 0.0

    def _start_rotation(self):
        self.sim.set_omega(self.info.omega(self.percent_critical))
        self.probe.sample()  # closes the settling interval (start-up, not kept)
        self.probe.rows.clear()
        self.rotating = True

    # -- controls (any thread) ----------------------------------------------------------
    def set_percent_critical(self, percent: float):
        """Mill speed in % of critical (applied between chunks of steps)."""
        self._cmds.put(("speed", float(percent)))

    def pause(self):
        self._cmds.put(("pause",))

    def resume(self):
        self._cmds.put(("resume",))

    def reset(self):
        """Start the same scene again from its initial fill (settling first)."""
        self._cmds.put(("restart", []))

    def restart(self, overrides: list[str]):
        """Start again with scene overrides, e.g. ["liner.profile=75"] or ["media.diameter=0.02"];
        the current speed is kept. A bad override is refused (SceneError) here, before anything stops."""
        self.scene.with_overrides(list(overrides))
        self._cmds.put(("restart", list(overrides)))

    def _apply(self, cmd):
        if cmd[0] == "speed":
            self.percent_critical = cmd[1]
            if self.rotating:
                self.sim.set_omega(self.info.omega(cmd[1]))
        elif cmd[0] == "pause":
            self.paused = True
        elif cmd[0] == "resume":
            self.paused = False
            self._rate_marks.clear()
            self._rate_marks.append((time.perf_counter(), self.sim.step_index, self.sim.time))
        elif cmd[0] == "restart":
            sets = list(cmd[1]) + [f"mill.speed_percent_critical={self.percent_critical}"]
            with self._lock:
                self._build(self.scene.with_overrides(sets))
            self._publish()

    # -- the stepping thread -------------------------------------------------------------
    def start(self) -> "LiveSource":
        for target, name in ((self._loop, "warpmill-sim"), (self._overlay_loop, "warpmill-overlay")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self, timeout: float = 10.0):
        self._stop.set()
        for t in self._threads:
            t.join(timeout)
        self._threads = []
        self.sim.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _loop(self):
        try:
            self._publish()
            while not self._stop.is_set():
                while True:
                    try:
                        self._apply(self._cmds.get_nowait())
                    except queue.Empty:
                        break
                if self.paused:
                    self._publish(force=True)
                    self._stop.wait(1.0 / self.publish_rate)
                    continue
                self.advance()
        except BaseException as e:  # shown by the viewer; the thread ends
            self.error = e
            raise

    def advance(self):
        """One chunk of steps of the plan, up to its next sample, frame or phase boundary (the
        background thread calls it; a test may step the source by hand)."""
        sim, plan = self.sim, self.plan
        n = plan.chunk(sim.step_index, end=None)
        sim.step(n)
        if self.rotating:
            self.revolutions += n * sim.dt * abs(float(sim.omega_np[0])) / (2.0 * math.pi)
        if not self.rotating:  # settling: no samples (start-up)
            if sim.step_index >= plan.settle_steps:
                self._start_rotation()
            self._publish()
            return
        k = sim.step_index
        if plan.is_sample(k):
            row = self.probe.sample()
            self.probe.rows.clear()  # the rolling means below are all the viewer keeps
            s = self.info.world_scale
            self._power_rows.append((sim.time, *(float(row["power_" + r][0]) * s for r in ROUTES)))
        if plan.is_frame(k):
            x, v, _ = sim.state_numpy()
            with self._lock:
                self._window.append((sim.time, x, v, float(sim.omega_np[0])))
        self._publish()

    def _rates(self) -> tuple[float, float]:
        now = time.perf_counter()
        marks = self._rate_marks
        marks.append((now, self.sim.step_index, self.sim.time))
        while len(marks) > 2 and now - marks[0][0] > 2.0:
            marks.popleft()
        t0, s0, st0 = marks[0]
        if now - t0 <= 0 or self.paused:
            return math.nan, math.nan
        return (self.sim.step_index - s0) / (now - t0), (self.sim.time - st0) / (now - t0)

    def _powers(self) -> dict:
        rows = self._power_rows
        if not rows:
            return {r: math.nan for r in ROUTES}
        w = abs(self.info.omega(self.percent_critical)) or 1.0
        t_from = rows[-1][0] - self.window_revs * 2.0 * math.pi / w
        sel = [row for row in reversed(rows) if row[0] >= t_from] or [rows[-1]]
        return {r: float(np.mean([row[1 + j] for row in sel])) for j, r in enumerate(ROUTES)}

    def _publish(self, force: bool = False):
        now = time.perf_counter()
        if not force and now - self._t_publish < 1.0 / self.publish_rate:
            return
        sim = self.sim
        x, v, _ = sim.state_numpy()
        sps, rtf = self._rates()
        frame = make_frame(self.info, self._published, sim.time, self.revolutions, float(sim.liner_angle()[0]),
                           self.percent_critical, x, v, self._powers(), self._overlay,
                           steps_per_second=sps, real_time_factor=rtf, paused=self.paused)
        with self._lock:
            self._latest = frame
            self._published += 1
            self._t_publish = now

    def _overlay_loop(self):
        while not self._stop.wait(self.overlay_interval):
            with self._lock:
                info = self.info
                items = list(self._window)
            if len(items) < 3:
                continue
            w = abs(items[-1][3])
            t_from = items[-1][0] - self.window_revs * 2.0 * math.pi / max(w, 1e-9)
            items = [it for it in items if it[0] >= t_from - 1e-9]
            ov = compute_overlay(info, np.array([it[0] for it in items]), np.stack([it[1] for it in items]),
                                 np.stack([it[2] for it in items]), w, keep_window=True)
            with self._lock:
                if info is self.info:
                    self._overlay = ov

    # -- reading -----------------------------------------------------------------------
    def latest(self) -> Frame | None:
        with self._lock:
            return self._latest

    @property
    def n_power_samples(self) -> int:
        """Power samples kept for the live plot."""
        return len(self._power_rows)

    @property
    def n_window_frames(self) -> int:
        """Frames in the rolling analysis window (toe, shoulder, repose)."""
        return len(self._window)

    def power_history(self, max_points: int = 400) -> tuple[np.ndarray, ...]:
        """(time, P_torque, P_balance, P_dissipation) [s, W], block means down to ``max_points``."""
        rows = np.array(list(self._power_rows), float).reshape(-1, 4)
        return _decimate(rows, max_points, _plot_block(self.scene))


def _decimate(rows: np.ndarray, max_points: int, min_block: int = 1) -> tuple[np.ndarray, ...]:
    """Columns of ``rows`` as block means, blocks of at least ``min_block`` rows, at most ``max_points``."""
    k = max(int(min_block), int(math.ceil(len(rows) / max_points)) if len(rows) > max_points else 1)
    if k > 1:
        m = len(rows) // k * k
        rows = rows[len(rows) - m:].reshape(-1, k, rows.shape[1]).mean(axis=1)
    return tuple(rows[:, j].copy() for j in range(rows.shape[1]))


def _plot_block(scene: Scene) -> int:
    """Samples per point of the power plot: means over 1/20 of a revolution (the samples of a
    few milliseconds each swing with every impact)."""
    return max(1, int(round(0.05 * scene.revolution_period() / scene.time.sample_interval)))


# ---------------------------------------------------------------------------- file
def scene_of_run(run: dict) -> Scene:
    """The scene a run file was made with (its /scene/toml); a polyline CSV that is gone is
    replaced by the liner outline stored in /model."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib
    d = tomllib.loads(run["scene_toml"])
    try:
        return Scene.from_dict(d)
    except SceneError:
        liner = d.get("liner", {})
        if liner.get("polyline_csv") and len(run["model"].get("liner_vertices", ())):
            liner.pop("polyline_csv")
            liner["polyline"] = np.asarray(run["model"]["liner_vertices"], float)[:, :2].tolist()
            return Scene.from_dict(d)
        raise


class FileSource:
    """Frames of a run file (or of ``read_run``'s dict), world ``world``.

    The overlays of frame i come from the frames of the last ``window_revs`` revolutions up to
    frame i; they are recomputed every ``overlay_every`` frames (default: 0.1 s of simulated
    time) and cached. Powers are the series' rolling means over the same window.
    """

    kind = "file"

    def __init__(self, run, world: int = 0, window_revs: float = WINDOW_REVS, overlay_every: int | None = None,
                 pdp: bool = False):
        from warpmill.io import read_run

        self.run = read_run(run) if not isinstance(run, dict) else run
        self.path = None if isinstance(run, dict) else str(run)
        self.world = int(world)
        self.window_revs = float(window_revs)
        self.pdp = bool(pdp)
        scene = scene_of_run(self.run)
        model, fr, se = self.run["model"], self.run["frames"], self.run["series"]
        n_all = np.shape(fr["positions"])[1] if "positions" in fr else len(model["radii"])
        bw = np.asarray(model.get("ball_world", np.zeros(n_all, int)))
        self._sel = np.flatnonzero(bw == self.world)
        if not len(self._sel):
            raise ValueError(f"world {world}: no balls of that world in the run")
        polys = None
        if "liner_vertices" in model and "liner_counts" in model and self.run["attrs"].get("n_worlds", 1) == 1:
            verts, counts = np.asarray(model["liner_vertices"], float), np.asarray(model["liner_counts"], int)
            polys = np.split(verts[:, :2], np.cumsum(counts)[:-1]) if len(counts) else []
        self.info = MillInfo.from_scene(scene, np.asarray(model["radii"], float)[self._sel], polys)
        self.times = np.asarray(fr.get("time", np.zeros(0)), float)
        self.n_frames = len(self.times)
        if self.n_frames == 0:
            raise ValueError("the run has no frames (time.frame_interval, or a run stopped before its first frame)")
        ang = np.asarray(fr["liner_angle"], float).reshape(self.n_frames, -1)
        self.liner_angles = ang[:, min(self.world, ang.shape[1] - 1)]
        self._pos, self._vel = fr["positions"], fr["velocities"]
        self.percent_critical = float(scene.percent_critical())
        self.omega_abs = abs(scene.omega())
        self.period = 2.0 * math.pi / self.omega_abs
        st = np.asarray(se.get("time", np.zeros(0)), float)
        self._series_t = st
        if "revolution" in se and len(st):
            self.revolution = np.interp(self.times, st, np.asarray(se["revolution"], float)[:, self.world])
        else:
            self.revolution = np.clip((self.times - scene.time.settle) * self.omega_abs / (2 * math.pi), 0, None)
        self.power = {}
        for r in ROUTES:
            key = "power_" + r
            p = np.asarray(se[key], float)[:, self.world] * self.info.world_scale if key in se and len(st) else None
            self.power[r] = p
        dt_f = float(np.median(np.diff(self.times))) if self.n_frames > 1 else self.info.frame_interval
        self.frame_dt = dt_f
        self.overlay_every = overlay_every or max(1, int(round(0.1 / dt_f)))
        self._overlays: dict[int, Overlay] = {}

    def __len__(self):
        return self.n_frames

    def window(self, i: int) -> np.ndarray:
        """Indices of the frames the overlays of frame i are computed from (turning frames only)."""
        t = self.times
        t_from = t[i] - self.window_revs * self.period - 1e-9
        idx = np.flatnonzero((t >= t_from) & (t <= t[i] + 1e-12) & (self.revolution > 0))
        return idx

    def overlay(self, i: int) -> Overlay:
        b = i - i % self.overlay_every
        ov = self._overlays.get(b)
        if ov is None:
            idx = self.window(b)
            if len(idx) < 3:
                ov = no_overlay()
            else:
                sel = self._sel
                ov = compute_overlay(self.info, self.times[idx], np.asarray(self._pos[idx])[:, sel],
                                     np.asarray(self._vel[idx])[:, sel], self.omega_abs, frames=idx, pdp=self.pdp)
            self._overlays[b] = ov
        return ov

    def powers(self, t: float) -> dict:
        st = self._series_t
        out = {}
        for r in ROUTES:
            p = self.power[r]
            if p is None or not len(st):
                out[r] = math.nan
                continue
            sel = (st <= t + 1e-12) & (st >= t - self.window_revs * self.period)
            vals = p[sel]
            vals = vals[np.isfinite(vals)]
            out[r] = float(vals.mean()) if len(vals) else math.nan
        return out

    def frame(self, i: int, with_overlay: bool = True) -> Frame:
        i = int(i)
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i}: the run has frames 0..{self.n_frames - 1}")
        x = np.asarray(self._pos[i])[self._sel]
        v = np.asarray(self._vel[i])[self._sel]
        t = float(self.times[i])
        return make_frame(self.info, i, t, float(self.revolution[i]), float(self.liner_angles[i]),
                          self.percent_critical, x, v, self.powers(t),
                          self.overlay(i) if with_overlay else no_overlay(), n_frames=self.n_frames)

    def __iter__(self):
        for i in range(self.n_frames):
            yield self.frame(i)

    def power_history(self, t: float, max_points: int = 400) -> tuple[np.ndarray, ...]:
        st = self._series_t
        sel = (st <= t + 1e-12) & (st > self.info.scene.time.settle)  # settling is start-up
        cols = [st[sel]] + [(self.power[r][sel] if self.power[r] is not None else np.full(sel.sum(), np.nan))
                            for r in ROUTES]
        return _decimate(np.stack(cols, 1), max_points, _plot_block(self.info.scene))
