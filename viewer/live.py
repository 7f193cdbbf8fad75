"""The browser viewer: a viser backend of the frame stream (viser is imported only here, lazily).

Scene (metres, mill axis z, y up, the camera at the feed end +z looking along -z as in the
renderer): one point cloud per ball size, coloured by speed or size (viewer/style.py); the shell
ring and the lifters as meshes extruded over the charge's axial extent, turned to the liner angle
(a node rotation: only a quaternion goes over the wire per frame); a dark back wall; the toe and
shoulder lines from the axis and the repose chord, with labels, in front of the charge.  The
control panel is docked on the right, beside the canvas, and each browser's camera is framed
for the shape of its canvas (``frame_camera``: the whole shell fits the smaller side), again
after the window is resized.

GUI: mill speed (% critical, slider), lifter profile and ball size (restart the run), pause /
resume, reset, ball colouring; readouts (simulated time, revolutions, steps per second, real-time
factor, power by the three routes, toe, shoulder, repose); a live plot of power against time.
A run file gets a timeline slider, play / pause and a playback speed instead of the mill controls.

Every browser tab is a client of one server: all see the same stream, a closing tab changes
nothing, and a new tab gets the current scene on connecting.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from . import style
from .backend import BALL_SIZES_MM, LINER_CHOICES, Backend, Controls, Viewer, readouts
from .frames import ROUTES, Frame, MillInfo

PLAYBACK_SPEEDS = ("0.1", "0.25", "0.5", "1", "2")
POINT_SIZE_PER_DIAMETER = 0.5
"""viser draws a point of ``point_size`` s as a disc of diameter ~2 s world units (measured on
screenshots of the browser test), so a ball of diameter d gets point_size d / 2."""


def _prism(poly: np.ndarray, z0: float, z1: float, cap: bool = True):
    """Vertices and triangles of a polygon (K, 2) extruded from z0 to z1 (caps fan-triangulated:
    for convex outlines such as lifters)."""
    k = len(poly)
    v = np.concatenate([np.column_stack([poly, np.full(k, z0)]), np.column_stack([poly, np.full(k, z1)])])
    i = np.arange(k)
    j = (i + 1) % k
    faces = [np.stack([i, j, j + k], 1), np.stack([i, j + k, i + k], 1)]
    if cap:
        faces += [np.stack([np.zeros(k - 2, int), i[2:], i[1:-1]], 1),
                  np.stack([np.full(k - 2, k), i[1:-1] + k, i[2:] + k], 1)]
    return v, np.concatenate(faces)


def _ring(r0: float, r1: float, z0: float, z1: float, n: int = 128):
    """An annulus r0..r1 extruded from z0 to z1."""
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    v = np.concatenate([np.column_stack([r * c, r * s, np.full(n, z)]) for r in (r0, r1) for z in (z0, z1)])
    i = np.arange(n)
    j = (i + 1) % n
    in0, in1, out0, out1 = 0, n, 2 * n, 3 * n
    quads = [(in0, in1), (out1, out0), (in1, out1), (out0, in0)]  # inner wall, outer wall, front, back
    faces = []
    for a_, b_ in quads:
        faces += [np.stack([a_ + i, a_ + j, b_ + j], 1), np.stack([a_ + i, b_ + j, b_ + i], 1)]
    return v, np.concatenate(faces)


def _disc(r: float, z: float, n: int = 96):
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    v = np.concatenate([[[0.0, 0.0, z]], np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, z)])])
    i = np.arange(n)
    return v, np.stack([np.zeros(n, int), 1 + i, 1 + (i + 1) % n], 1)


def _merge(parts):
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs).astype(np.float32), np.concatenate(fs).astype(np.uint32)


def _axial_range(info: MillInfo) -> tuple[float, float]:
    if info.dimension == "2d":
        return -0.5 * info.thickness, 0.5 * info.thickness
    return 0.0, info.thickness


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle))


FRAME_MARGIN = 1.08
"""The framed circle is this much larger than the mill's outer radius: a thin dark border."""
DEFAULT_ASPECT = (1400 - 320) / 900
"""Canvas aspect (width / height) assumed before a browser reports its own: a 1400 x 900 window
less the docked control panel (20 em)."""


def frame_camera(outer_radius: float, z_front: float, z_mid: float, aspect: float, fov: float):
    """(position, look_at) of a camera on the mill axis, looking along -z, at the distance where
    the front ring of radius ``outer_radius`` x FRAME_MARGIN fills the canvas's smaller extent:
    the height of a wide canvas, the width of a narrow one.  ``fov``: vertical field of view
    [rad] (three.js); ``aspect``: canvas width / height.  The control panel is docked beside the
    canvas (``ViserBackend.open``), so a centred mill lies beside it at any window size."""
    half_v = 0.5 * fov
    half_h = math.atan(max(aspect, 1e-3) * math.tan(half_v))
    dist = FRAME_MARGIN * outer_radius / math.tan(min(half_v, half_h))
    return (0.0, 0.0, z_front + dist), (0.0, 0.0, z_mid)


class ViserBackend(Backend):
    """Shows the stream in browsers through a viser server bound to ``host``:``port`` (0 = any
    free port; a taken port moves to the next free one: ``port`` / ``url`` hold the real one)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, readout_rate: float = 5.0,
                 plot_rate: float = 2.0):
        self.host, self.port = host, int(port)
        self.readout_rate, self.plot_rate = float(readout_rate), float(plot_rate)
        self.server = None
        self._info: MillInfo | None = None
        self._clouds: list = []
        self._t_readout = self._t_plot = 0.0
        self._overlay = None
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        return f"http://{host}:{self.port}/"

    # -- set-up --------------------------------------------------------------------------
    def open(self, stream, controls: Controls) -> None:
        import viser

        super().open(stream, controls)
        self.server = viser.ViserServer(host=self.host, port=self.port, label="warpmill", verbose=False)
        self.port = self.server.get_port()
        self.server.scene.set_up_direction("+y")
        self.server.gui.configure_theme(dark_mode=True, show_logo=False, show_share_button=False,
                                        control_width="medium")
        # docked, the panel takes its strip off the canvas instead of floating over the mill
        self.server.gui.main_panel.dock_right()
        self._aspects: dict = {}
        self.server.on_client_connect(self._watch_camera)
        self._build_gui()

    def _build_gui(self):
        gui, c, s = self.server.gui, self.controls, self.stream
        self.gui = {}
        if c.live:
            with gui.add_folder("Mill"):
                self.gui["speed"] = sl = gui.add_slider("speed (% critical)", 10.0, 120.0, 1.0,
                                                         float(round(s.percent_critical)))
                sl.on_update(lambda e: e.client is not None and c.set_speed(sl.value))
                lin = s.scene.liner
                init = "plain" if lin.kind == "plain" else (lin.profile if lin.profile in LINER_CHOICES else None)
                opts = LINER_CHOICES if init else (*LINER_CHOICES, "scene")
                self.gui["liner"] = dd = gui.add_dropdown("lifter profile", opts, initial_value=init or "scene")
                dd.on_update(lambda e: e.client is not None and dd.value != "scene" and c.set_liner(dd.value))
                mm = sorted({*BALL_SIZES_MM, *(round(1000 * d, 3) for d in s.info.sizes)})
                opts = tuple(f"{m:g}" for m in mm) + (("scene (mixed)",) if len(s.info.sizes) > 1 else ())
                init = f"{1000 * s.info.sizes[0]:g}" if len(s.info.sizes) == 1 else "scene (mixed)"
                self.gui["size"] = bs = gui.add_dropdown("ball size (mm)", opts, initial_value=init)
                bs.on_update(lambda e: e.client is not None and not bs.value.startswith("scene")
                             and c.set_ball_size(float(bs.value)))
                self.gui["pause"] = pb = gui.add_button("Pause")
                pb.on_click(lambda e: self._toggle())
                self.gui["reset"] = rb = gui.add_button("Reset")
                rb.on_click(lambda e: c.reset())
        else:
            with gui.add_folder("Playback"):
                n = s.source.n_frames
                self.gui["frame"] = fs = gui.add_slider("timeline", 0, max(n - 1, 1), 1, 0)
                fs.on_update(lambda e: e.client is not None and c.seek(fs.value))
                self.gui["pause"] = pb = gui.add_button("Pause")
                pb.on_click(lambda e: self._toggle())
                self.gui["playback"] = ps = gui.add_dropdown("playback speed", PLAYBACK_SPEEDS, initial_value="1")
                ps.on_update(lambda e: e.client is not None and c.set_playback_speed(float(ps.value)))
        self.gui["colouring"] = cd = gui.add_dropdown("colour by", style.COLOURINGS, initial_value=c.colouring)
        cd.on_update(lambda e: c.set_colouring(cd.value))
        self.readout = {}
        with gui.add_folder("Readouts"):
            keys = list(readouts(self.stream.latest() or _blank_frame(self.stream.info)).keys())
            for k in keys + (["state"] if "state" not in keys else []):
                self.readout[k] = gui.add_text(k, "", disabled=True)
        self.readout["state"].value = "running"
        import viser.uplot as up

        series = (up.Series(label="time [s]"),
                  *(up.Series(label=f"{r} [W]", stroke="#%02x%02x%02x" % style.POWER_ROUTES[r], width=2)
                    for r in ROUTES))
        empty = tuple(np.zeros(0) for _ in range(4))
        self.plot = gui.add_uplot(empty, series, title="power draw, whole mill [W] against time [s]", aspect=1.6,
                                  scales={"x": {"time": False}, "y": {"auto": True}})

    def _toggle(self):
        paused = self.controls.toggle_pause()
        self.gui["pause"].label = "Resume" if paused else "Pause"
        if paused and "frame" in self.gui:
            # the timeline follows playback only at the readout rate: paused, it shows the frame
            # the player stopped on (else a seek to the stale frame it showed would not move)
            self.gui["frame"].value = self.stream.index()

    def _build_scene(self, info: MillInfo):
        sc = self.server.scene
        for h in self._clouds:
            h.remove()
        self._clouds = []
        z0, z1 = _axial_range(info)
        R, wall = info.mill_radius, 0.05 * info.mill_radius
        back = z0 - 0.5 * wall
        self.z_front = z1 + 0.25 * wall
        sc.add_mesh_simple("/mill/back", *_merge([_disc(info.outer_radius + wall, back)]),
                           color=style.INTERIOR, side="double", cast_shadow=False, receive_shadow=False)
        if info.has_shell:
            sc.add_mesh_simple("/mill/shell", *_merge([_ring(R, R + wall, z0, z1)]), color=style.SHELL,
                               side="double", cast_shadow=False, receive_shadow=False)
        parts = []
        for p in info.polygons:
            r = np.hypot(p[:, 0], p[:, 1])
            q = np.where((r >= R * (1 - 1e-6))[:, None], p * ((R + 0.5 * wall) / np.maximum(r, 1e-12))[:, None], p)
            parts.append(_prism(q, z0, z1, cap=info.has_shell))
        if parts:
            self.liner = sc.add_mesh_simple("/mill/liner", *_merge(parts), color=style.LINER, side="double",
                                            flat_shading=True, cast_shadow=False, receive_shadow=False)
        else:
            self.liner = None
        big = info.mill_radius > 1.0
        for k, d in enumerate(info.sizes):
            n_k = int(np.sum(info.size_index == k))
            self._clouds.append(sc.add_point_cloud(
                f"/balls/d{k}", np.zeros((n_k, 3), np.float32), np.zeros((n_k, 3), np.uint8),
                point_size=POINT_SIZE_PER_DIAMETER * float(d),
                point_shape="circle", point_shading="gradient", precision="float32" if big else "float16"))
        self._sel = [np.flatnonzero(info.size_index == k) for k in range(len(info.sizes))]
        col = {"toe": style.TOE, "shoulder": style.SHOULDER, "repose": style.REPOSE}
        self.lines = {n: sc.add_line_segments(f"/overlay/{n}", np.zeros((1, 2, 3), np.float32), col[n],
                                              thickness=3.0, thickness_units="screen", visible=False)
                      for n in col}
        self.labels = {n: sc.add_label(f"/overlay/{n}_label", n, visible=False) for n in ("toe", "shoulder")}
        self._frame = (info.outer_radius + wall, z1, 0.5 * (z0 + z1))
        cam = self.server.initial_camera
        cam.position, cam.look_at = frame_camera(*self._frame, DEFAULT_ASPECT, cam.fov)
        cam.up = (0.0, 1.0, 0.0)
        self._aspects.clear()  # a new mill: every browser is framed again
        for client in self.server.get_clients().values():
            self._fit(client)
        self._info = info

    # -- camera framing ------------------------------------------------------------------
    def _watch_camera(self, client) -> None:
        """Frame a new browser once it reports its canvas, and again whenever the canvas changes
        shape (a resized window); the user's own orbiting and zooming are left alone."""
        client.camera.on_update(lambda cam: self._fit(client))

    def camera_for(self, aspect: float, fov: float):
        """(position, look_at) that frames the mill shown now for a canvas of ``aspect`` (width /
        height) and vertical field of view ``fov`` [rad] (``frame_camera``); None before the first mill."""
        framing = getattr(self, "_frame", None)
        return None if framing is None else frame_camera(*framing, aspect, fov)

    def _fit(self, client) -> None:
        cam = client.camera
        if cam.update_timestamp == 0.0 or not cam.image_height or getattr(self, "_frame", None) is None:
            return  # the browser has not said how big its canvas is yet
        aspect = cam.image_width / cam.image_height
        if abs(self._aspects.get(client.client_id, -1.0) - aspect) < 1e-3:
            return
        self._aspects[client.client_id] = aspect
        position, look_at = self.camera_for(aspect, cam.fov)
        with client.atomic():
            cam.position = position
            cam.look_at = look_at

    # -- frames --------------------------------------------------------------------------
    def show(self, frame: Frame) -> None:
        with self._lock:
            if frame.info is not self._info:
                self._build_scene(frame.info)
                self._sync_controls(frame)
            now = time.perf_counter()
            with self.server.atomic():
                self._show_balls(frame)
                if self.liner is not None:
                    self.liner.wxyz = _quat_z(frame.liner_angle)
                self._show_overlay(frame)
                texts = None
                if now - self._t_readout >= 1.0 / self.readout_rate or frame.overlay is not self._overlay:
                    # the overlay readouts change with the overlay lines, in the same message batch
                    self._t_readout, self._overlay = now, frame.overlay
                    texts = readouts(frame)
                    texts.setdefault("state", "running")
                    for k, v in texts.items():
                        if k in self.readout:
                            self.readout[k].value = v
                if "frame" in self.gui and frame.n_frames and (texts is not None or frame.index == frame.n_frames - 1):
                    # at the readout rate, and on the last frame, where playback without a loop stops
                    self.gui["frame"].value = frame.index
            if now - self._t_plot >= 1.0 / self.plot_rate:
                self._t_plot = now
                data = self.stream.power_history()
                if len(data[0]) >= 2:
                    self.plot.data = tuple(np.nan_to_num(np.asarray(a, float)) for a in data)

    def _sync_controls(self, frame: Frame):
        """After a restart: the controls show the new scene's liner and size."""
        if not self.controls.live:
            return
        info = frame.info
        if len(info.sizes) == 1 and f"{1000 * info.sizes[0]:g}" in self.gui["size"].options:
            self.gui["size"].value = f"{1000 * info.sizes[0]:g}"
        lin = info.scene.liner
        choice = "plain" if lin.kind == "plain" else lin.profile
        if choice in self.gui["liner"].options:
            self.gui["liner"].value = choice

    def _show_balls(self, frame: Frame):
        cols = style.ball_colours(frame, self.controls.colouring)
        x = np.asarray(frame.positions, np.float32)
        for h, sel in zip(self._clouds, self._sel):
            h.points = x[sel]
            h.colors = cols[sel]

    def _show_overlay(self, frame: Frame):
        ov, R = frame.overlay, frame.info.mill_radius
        lines = ov.lines(R)
        z = self.z_front
        for name, h in self.lines.items():
            if name in lines:
                (x0, y0), (x1, y1) = lines[name]
                h.points = np.array([[[x0, y0, z], [x1, y1, z]]], np.float32)
                h.visible = True
            else:
                h.visible = False
        for name, h in self.labels.items():
            ang = ov.toe_deg if name == "toe" else ov.shoulder_deg
            if name in lines:
                x, y = ov.point(ang, 0.62 * R)
                h.position = (x, y, z)
                h.text = f"{name} {ang:.1f}°"
                h.visible = True
            else:
                h.visible = False

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None


def _blank_frame(info: MillInfo) -> Frame:
    from .frames import make_frame
    from .overlay import no_overlay

    n = len(info.radii)
    return make_frame(info, -1, 0.0, 0.0, 0.0, 0.0, np.zeros((n, 3)), np.zeros((n, 3)),
                      {r: math.nan for r in ROUTES}, no_overlay())


class ViserViewer(Viewer):
    """A Viewer of ``stream`` in the browser: ``start()``, then open ``url``."""

    def __init__(self, stream, host: str = "127.0.0.1", port: int = 8080, rate: float = 30.0):
        super().__init__(stream, ViserBackend(host, port), rate)

    @property
    def url(self) -> str:
        return self.backend.url

    @property
    def server(self):
        return self.backend.server
