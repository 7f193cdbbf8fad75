"""Headless rendering of the frame stream: numpy/PIL pictures, and videos through imageio-ffmpeg.

``Renderer(info).render(frame)`` draws one Frame (viewer/frames.py) as an (H, W, 3) uint8
image: the mill seen from the feed end (+z) along its axis, the shell and the lifters at the
frame's liner angle, the balls coloured as in the browser viewer (viewer/style.py), the toe and
shoulder lines and the repose chord with their angles, and a text panel (time, % critical,
revolutions, the three power routes; optionally a PDP heat-map). 3D and slab charges are drawn
far to near (painter's order), farther balls darker.

Anti-aliasing without a slow full-frame supersample: balls are pasted from cached sprites (disc
coverage, rim shade and highlight masks at quarter-pixel offsets); each liner polygon is drawn
4x supersampled inside its own bounding box; lines are coverage masks from a distance field,
cached while the overlay does not change. The background (shell ring, panel labels) is drawn
once. ``write_video`` sends frames to ffmpeg (H.264 MP4), or writes a GIF or PNG frames.
"""

from __future__ import annotations

import math
import os
import queue
import threading
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from . import style
from .backend import readouts
from .frames import ROUTES, WINDOW_REVS, Frame, MillInfo

PANEL_ROWS = ("simulated time", "revolutions", "mill speed", *(f"power, {r} route" for r in ROUTES), "toe",
              "shoulder", "repose (chord)")
"""Readouts (viewer/backend.py, the same texts as the browser viewer) in the video's panel."""

SS = 4
"""Supersampling factor of the liner polygons."""
VIEWS = ("axial", "perspective")
PERSPECTIVE_DISTANCE = 1.2
"""Camera distance in front of the feed end, in mill diameters (perspective view)."""
TUBE = (72, 77, 86)
"""The inside of the shell seen in perspective."""


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: bitmap font only
        return ImageFont.load_default()


def _fmt(x, spec):
    return format(x, spec) if x is not None and math.isfinite(x) else "n/a"


@dataclass
class _Layout:
    width: int
    height: int
    mill_w: int
    panel_x: int
    cx: float
    cy: float
    scale: float
    """Pixels per metre."""


class Renderer:
    """Draws Frames of one mill at ``width`` x ``height`` pixels.

    colouring: "speed" or "size"; pdp: add the position-density heat-map panel (needs frames
    whose overlay carries ``pdp``, i.e. a source made with ``pdp=True``); overlays: draw the
    toe / shoulder / repose lines.
    """

    def __init__(self, info: MillInfo, width: int = 1280, height: int = 720, colouring: str = "speed",
                 pdp: bool = False, overlays: bool = True, view: str = "axial"):
        if view not in VIEWS:
            raise ValueError(f"view = {view!r}: must be one of {', '.join(VIEWS)}")
        if colouring not in style.COLOURINGS:
            raise ValueError(f"colouring = {colouring!r}: must be one of {', '.join(style.COLOURINGS)}")
        if width < 64 or height < 64:
            raise ValueError(f"frame size {width}x{height}: at least 64x64 pixels")
        self.info, self.colouring, self.pdp, self.overlays = info, colouring, pdp, overlays
        self.wall = 0.05 * info.mill_radius
        mill_w = height if width - height >= 0.25 * height else width
        extent = max(info.outer_radius, info.mill_radius) + self.wall
        self.layout = _Layout(width, height, mill_w, mill_w, 0.5 * mill_w, 0.5 * height,
                              0.47 * min(mill_w, height) / extent)
        # perspective: a pinhole camera on the axis, PERSPECTIVE_DISTANCE mill diameters in front of
        # the feed end (z = thickness), looking along -z; the front plane keeps the axial scale
        self.persp = None
        if view == "perspective" and info.dimension != "2d":
            dist = PERSPECTIVE_DISTANCE * 2.0 * info.mill_radius
            self.persp = (info.thickness + dist, self.layout.scale * dist)  # (camera z, focal length [px])
        u = height / 720.0
        self.f_title, self.f_text, self.f_small = _font(round(26 * u)), _font(round(19 * u)), _font(round(15 * u))
        self.line_w = max(1.5, 2.5 * u)
        self._sprites: dict = {}
        self._lines: dict = {}
        self._texts: dict = {}
        self._pdp_key, self._pdp_img = None, None
        self.background = self._background()

    # -- coordinates ---------------------------------------------------------------------
    def to_px(self, xy) -> np.ndarray:
        """Mill coordinates [m] (..., 2) -> continuous pixel coordinates (pixel i spans [i, i+1))."""
        L = self.layout
        xy = np.asarray(xy, float)
        return np.stack([L.cx + xy[..., 0] * L.scale, L.cy - xy[..., 1] * L.scale], -1)

    def depth_scale(self, z) -> np.ndarray:
        """Pixels per metre at axial positions z: the front-plane scale times cam_dist / depth in
        the perspective view, the axial scale otherwise."""
        if self.persp is None:
            return np.full(np.shape(z), self.layout.scale)
        cam_z, f = self.persp
        return f / np.maximum(cam_z - np.asarray(z, float), 1e-9)

    def project(self, xyz) -> np.ndarray:
        """Mill points (..., 3) [m] -> pixel coordinates (..., 2) of the view."""
        L = self.layout
        p = np.asarray(xyz, float)
        k = self.depth_scale(p[..., 2])
        return np.stack([L.cx + p[..., 0] * k, L.cy - p[..., 1] * k], -1)

    # -- static parts --------------------------------------------------------------------
    def _background(self) -> Image.Image:
        L, info = self.layout, self.info
        img = Image.new("RGB", (L.width, L.height), style.BACKGROUND)
        big = Image.new("RGB", (L.mill_w * SS, L.height * SS), style.BACKGROUND)
        d = ImageDraw.Draw(big)
        c = np.array([L.cx, L.cy]) * SS
        if self.persp is not None and info.has_shell:  # front ring, inside of the tube, back end wall
            back = float(self.depth_scale(0.0))
            for r, k, col in ((info.mill_radius + self.wall, L.scale, style.SHELL), (info.mill_radius, L.scale, TUBE),
                              (info.mill_radius, back, style.INTERIOR)):
                rp = r * k * SS
                d.ellipse([c[0] - rp, c[1] - rp, c[0] + rp, c[1] + rp], fill=col)
        elif info.has_shell:
            for r, col in ((info.mill_radius + self.wall, style.SHELL), (info.mill_radius, style.INTERIOR)):
                rp = r * L.scale * SS
                d.ellipse([c[0] - rp, c[1] - rp, c[0] + rp, c[1] + rp], fill=col)
        else:  # a polyline liner: liner material around it, its inside drawn per frame
            rp = (max(info.outer_radius, info.mill_radius) + self.wall) * L.scale * SS
            d.rectangle([c[0] - rp, c[1] - rp, c[0] + rp, c[1] + rp], fill=style.SHELL)
        img.paste(big.reduce(SS), (0, 0))
        d = ImageDraw.Draw(img)
        d.ellipse([L.cx - 2, L.cy - 2, L.cx + 2, L.cy + 2], fill=style.TEXT_DIM)  # the axis
        if L.panel_x < L.width:
            self._panel_static(d)
        return img

    def _panel_static(self, d: ImageDraw.ImageDraw):
        L, info, s = self.layout, self.info, self.info.scene
        x = L.panel_x + 0.05 * (L.width - L.panel_x)
        y = 0.04 * L.height
        d.text((x, y), "warpmill", font=self.f_title, fill=style.TEXT)
        liner = {"lifters": f"{s.liner.count} lifters, {s.liner.dimensions()[3]:g} deg", "plain": "plain shell",
                 "polyline": "polyline liner"}[info.liner_kind]
        sizes = ", ".join(f"{1000 * d_:g}" for d_ in info.sizes)
        sense = "clockwise" if info.direction == "cw" else "counter-clockwise"
        sub = [f"{info.dimension}, D = {2 * info.mill_radius:g} m, {liner}, {len(info.radii)} balls of {sizes} mm",
               f"turning {sense} seen from the feed end; 12 o'clock = 0°, 9 o'clock = 90°"]
        for k, line in enumerate(sub):
            d.text((x, y + 1.6 * self.f_title.size + 1.3 * k * self.f_small.size), line, font=self.f_small,
                   fill=style.TEXT_DIM)
        self._rows_y = y + 1.6 * self.f_title.size + 3.4 * self.f_small.size
        self._rows_x = x
        labels = list(PANEL_ROWS)
        dy = 1.45 * self.f_text.size
        for k, lab in enumerate(labels):
            col = {"toe": style.TOE, "shoulder": style.SHOULDER, "repose (chord)": style.REPOSE}.get(lab, style.TEXT_DIM)
            d.text((x, self._rows_y + k * dy), lab, font=self.f_text, fill=col)
        self._value_x = x + 0.5 * (L.width - L.panel_x)
        self._legend_y = self._rows_y + len(labels) * dy + 0.6 * dy
        self._legend(d, x, self._legend_y)

    def _legend(self, d, x, y):
        L = self.layout
        w = int(0.6 * (L.width - L.panel_x))
        h = max(6, int(0.018 * L.height))
        if self.colouring == "speed":
            d.text((x, y), f"ball speed, 0 to {self.info.speed_scale:.2g} m/s", font=self.f_small,
                   fill=style.TEXT_DIM)
            ramp = style.SPEED_LUT[np.linspace(0, 255, w).astype(int)][None].repeat(h, 0)
            bar = Image.fromarray(np.ascontiguousarray(ramp))
            d._image.paste(bar, (int(x), int(y + 1.4 * self.f_small.size)))
        else:
            d.text((x, y), "ball size", font=self.f_small, fill=style.TEXT_DIM)
            for k, dia in enumerate(self.info.sizes):
                col = tuple(int(c) for c in style.size_colours([k])[0])
                yy = y + (1.4 + 1.3 * k) * self.f_small.size
                d.ellipse([x, yy, x + h * 1.6, yy + h * 1.6], fill=col)
                d.text((x + 2.5 * h, yy - 0.1 * h), f"{1000 * dia:g} mm", font=self.f_small, fill=style.TEXT)
        self._pdp_y = y + 4.0 * self.f_small.size

    # -- liner ---------------------------------------------------------------------------
    def _liner(self, img: Image.Image, polygons):
        info = self.info
        if self.persp is not None and info.has_shell:
            return self._liner_perspective(img, polygons)
        if not info.has_shell:
            for p in polygons:  # the free inside of a polyline liner
                self._polygon(img, p, style.INTERIOR)
            return
        R, out = info.mill_radius, info.mill_radius + 0.5 * self.wall
        for p in polygons:
            r = np.hypot(p[:, 0], p[:, 1])
            q = np.where((r >= R * (1 - 1e-6))[:, None], p * (out / np.maximum(r, 1e-12))[:, None], p)
            self._polygon(img, q, style.LINER)  # feet pushed into the shell ring: no seam

    def _liner_perspective(self, img: Image.Image, polygons):
        """Lifters as prisms from the back end (z = 0) to the front (z = thickness): the faces the
        camera on the axis sees (outward normal towards the axis), lit by a head light, then the
        front caps."""
        z1 = self.info.thickness
        for p in polygons:
            n = len(p)
            area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
            for k in range(n):
                a, b = p[k], p[(k + 1) % n]
                e = b - a
                normal = np.array([e[1], -e[0]]) * (1.0 if area > 0 else -1.0) / max(math.hypot(*e), 1e-12)
                mid = 0.5 * (a + b)
                facing = -float(normal @ mid) / max(math.hypot(*mid), 1e-12)
                if facing <= 0:
                    continue  # turned away from the axis
                quad = np.array([[*a, 0.0], [*b, 0.0], [*b, z1], [*a, z1]])
                self._polygon_px(img, self.project(quad), tuple(int(c * (0.45 + 0.5 * facing)) for c in style.LINER))
            self._polygon_px(img, self.project(np.column_stack([p, np.full(n, z1)])), style.LINER)

    def _polygon(self, img: Image.Image, poly, colour):
        self._polygon_px(img, self.to_px(poly), colour)

    def _polygon_px(self, img: Image.Image, px, colour):
        x0, y0 = np.floor(px.min(0)).astype(int) - 1
        x1, y1 = np.ceil(px.max(0)).astype(int) + 1
        w, h = x1 - x0, y1 - y0
        ss = SS if w * h * SS * SS <= 4_000_000 else 2
        mask = Image.new("L", (w * ss, h * ss), 0)
        ImageDraw.Draw(mask).polygon([tuple(v) for v in ((px - (x0, y0)) * ss)], fill=255)
        img.paste(colour, (int(x0), int(y0), int(x1), int(y1)), mask.reduce(ss))

    # -- balls ---------------------------------------------------------------------------
    def _sprite(self, r_q: int, fx: int, fy: int):
        """(disc, shade, highlight) masks of a ball of radius r_q / 4 px whose centre sits at
        quarter-pixel offset (fx, fy) / 4 (+ 1/8) inside pixel (h, h) of the patch."""
        key = (r_q, fx, fy)
        m = self._sprites.get(key)
        if m is None:
            r = r_q / 4.0
            h = int(math.ceil(r)) + 1
            g = np.arange(2 * h + 1) + 0.5
            cx, cy = h + (fx + 0.5) / 4.0, h + (fy + 0.5) / 4.0
            dx, dy = g[None, :] - cx, g[:, None] - cy
            dist = np.hypot(dx, dy)
            disc = np.clip(r + 0.5 - dist, 0.0, 1.0)
            shade = disc * 0.5 * np.clip(dist / max(r, 1e-6), 0, 1) ** 3
            hl = disc * 0.35 * np.exp(-((dx + 0.35 * r) ** 2 + (dy + 0.35 * r) ** 2) / (2 * (0.3 * r) ** 2 + 1e-9))
            m = tuple(Image.fromarray((255 * a).round().astype(np.uint8)) for a in (disc, shade, hl)) + (h,)
            self._sprites[key] = m
        return m

    def _balls(self, img: Image.Image, frame: Frame):
        L, info = self.layout, self.info
        cols = style.ball_colours(frame, self.colouring).astype(float)
        x = np.asarray(frame.positions, float)
        order = np.arange(len(x))
        if info.dimension != "2d" and len(x):
            z = x[:, 2]
            order = np.argsort(z, kind="stable")  # far (small z) first: the camera looks from +z
            span = max(float(info.thickness), 1e-12)
            depth = np.clip((z - 0.0) / span, 0.0, 1.0)
            cols *= (0.5 + 0.5 * depth)[:, None]
        px = self.project(x) if self.persp is not None else self.to_px(x[:, :2])
        k = self.depth_scale(x[:, 2]) if self.persp is not None else L.scale
        rq = np.maximum(1, np.round(np.asarray(frame.radii, float) * k * 4)).astype(int)
        fl = np.floor(px).astype(int)
        fq = np.minimum(((px - fl) * 4).astype(int), 3)
        cols = cols.round().astype(int)
        paste = img.paste
        W, H = L.mill_w, L.height
        for i in order:
            disc, shade, hl, h = self._sprite(rq[i], fq[i, 0], fq[i, 1])
            ox, oy = fl[i, 0] - h, fl[i, 1] - h
            n = 2 * h + 1
            if ox + n < 0 or oy + n < 0 or ox > W or oy > H:
                continue
            box = (int(ox), int(oy), int(ox + n), int(oy + n))
            paste(tuple(cols[i]), box, disc)
            paste((0, 0, 0), box, shade)
            paste((255, 255, 255), box, hl)

    # -- overlays ------------------------------------------------------------------------
    def _line_mask(self, p0, p1, width):
        key = (round(p0[0], 1), round(p0[1], 1), round(p1[0], 1), round(p1[1], 1), width)
        m = self._lines.get(key)
        if m is None:
            hw = 0.5 * width
            lo = np.floor(np.minimum(p0, p1) - hw - 1).astype(int)
            hi = np.ceil(np.maximum(p0, p1) + hw + 1).astype(int)
            gx = np.arange(lo[0], hi[0]) + 0.5
            gy = np.arange(lo[1], hi[1]) + 0.5
            d = np.asarray(p1, float) - p0
            dd = max(float(d @ d), 1e-12)
            qx, qy = gx[None, :] - p0[0], gy[:, None] - p0[1]
            t = np.clip((qx * d[0] + qy * d[1]) / dd, 0.0, 1.0)
            dist = np.hypot(qx - t * d[0], qy - t * d[1])
            a = np.clip(hw + 0.5 - dist, 0.0, 1.0)
            m = (Image.fromarray((255 * a).round().astype(np.uint8)), (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])))
            if len(self._lines) > 256:
                self._lines.clear()
            self._lines[key] = m
        return m

    def _overlay(self, img: Image.Image, frame: Frame):
        ov, R = frame.overlay, self.info.mill_radius
        lines = ov.lines(R)
        d = ImageDraw.Draw(img)
        for name, col in (("repose", style.REPOSE), ("toe", style.TOE), ("shoulder", style.SHOULDER)):
            if name not in lines:
                continue
            p0, p1 = self.to_px(np.array(lines[name]))
            mask, box = self._line_mask(p0, p1, self.line_w * (0.8 if name == "repose" else 1.0))
            img.paste(col, box, mask)
            if name != "repose":
                ang = ov.toe_deg if name == "toe" else ov.shoulder_deg
                q = self.to_px(np.array(ov.point(ang, 0.62 * R)))
                text = f"{name} {ang:.0f}°"
                mask = self._text_mask(text, self.f_small)
                left = q[0] < self.layout.cx
                x0 = int(q[0] - mask.width - 8 if left else q[0] + 8)
                y0 = int(q[1] - 0.5 * mask.height)
                d.rounded_rectangle([x0 - 4, y0 - 2, x0 + mask.width + 4, y0 + mask.height + 2], 4,
                                    fill=style.BACKGROUND)
                img.paste(col, (x0, y0, x0 + mask.width, y0 + mask.height), mask)

    def _text_mask(self, text: str, font) -> Image.Image:
        """Coverage mask of a text, cached: most readouts repeat from frame to frame."""
        key = (text, font.size)
        m = self._texts.get(key)
        if m is None:
            l, t, r, b = font.getbbox(text)
            m = Image.new("L", (max(1, r), max(1, b)), 0)
            ImageDraw.Draw(m).text((0, 0), text, font=font, fill=255)
            if len(self._texts) > 2048:
                self._texts.clear()
            self._texts[key] = m
        return m

    def _text(self, img: Image.Image, xy, text: str, font, colour):
        m = self._text_mask(text, font)
        x, y = int(xy[0]), int(xy[1])
        img.paste(colour, (x, y, x + m.width, y + m.height), m)

    # -- panel ---------------------------------------------------------------------------
    def _panel(self, img: Image.Image, frame: Frame):
        L = self.layout
        d = ImageDraw.Draw(img)
        texts = readouts(frame)
        vals = [texts[k] for k in PANEL_ROWS]
        if L.panel_x >= L.width:  # no side panel: a compact line at the top left
            d.text((8, 6), f"t {vals[0]}  rev {vals[1]}  {frame.percent_critical:.0f} %c  "
                           f"P {_fmt(frame.powers.get('torque'), '.0f')} W", font=self.f_small, fill=style.TEXT)
            return
        dy = 1.45 * self.f_text.size
        for k, v in enumerate(vals):
            self._text(img, (self._value_x, self._rows_y + k * dy), v, self.f_text, style.TEXT)
        if self.pdp:
            self._pdp_panel(img, frame)

    def _pdp_panel(self, img: Image.Image, frame: Frame):
        L = self.layout
        h_arr = frame.overlay.pdp
        size = int(min(0.9 * (L.width - L.panel_x), L.height - self._pdp_y - 0.04 * L.height))
        if size < 32:
            return
        x0, y0 = int(self._rows_x), int(self._pdp_y)
        key = (id(h_arr), size)
        if key != self._pdp_key:
            if h_arr is None or not np.size(h_arr):
                tile = np.zeros((8, 8, 3), np.uint8) + np.array(style.INTERIOR, np.uint8)
            else:
                top = float(np.max(h_arr)) or 1.0
                tile = style.heat_colours(np.asarray(h_arr, float).T[::-1] / top)  # rows = y, top row = +y
            im = Image.fromarray(np.ascontiguousarray(tile)).resize((size, size), Image.BILINEAR)
            dd = ImageDraw.Draw(im)
            dd.ellipse([0, 0, size - 1, size - 1], outline=style.SHELL, width=2)
            self._pdp_key, self._pdp_img = key, im
        img.paste(self._pdp_img, (x0, y0))
        ImageDraw.Draw(img).text((x0, y0 - 1.3 * self.f_small.size),
                                 f"position density (last {WINDOW_REVS:g} revolution)", font=self.f_small, fill=style.TEXT_DIM)

    # -- a frame -------------------------------------------------------------------------
    def render_image(self, frame: Frame) -> Image.Image:
        img = self.background.copy()
        self._liner(img, frame.liner_polygons)
        self._balls(img, frame)
        if self.overlays:
            self._overlay(img, frame)
        self._panel(img, frame)
        return img

    def render(self, frame: Frame) -> np.ndarray:
        """(height, width, 3) uint8 picture of the frame."""
        return np.asarray(self.render_image(frame))


# ---------------------------------------------------------------------------- writing
def video_kind(path: str) -> str:
    """"mp4", "gif" or "png" (a directory, or a .png name: numbered PNG frames) from the path."""
    p = str(path)
    ext = os.path.splitext(p)[1].lower()
    if ext in (".mp4", ".m4v", ".mov", ".mkv"):
        return "mp4"
    if ext == ".gif":
        return "gif"
    if ext == ".png" or p.endswith(os.sep) or os.path.isdir(p) or ext == "":
        return "png"
    raise ValueError(f"-o {p}: unknown output type {ext!r}; use .mp4, .gif, .png (numbered frames) or a directory")


def png_pattern(path: str) -> str:
    p = str(path)
    if os.path.splitext(p)[1].lower() == ".png":
        stem = os.path.splitext(p)[0]
        return p if "%" in p else stem + "_%05d.png"
    return os.path.join(p, "frame_%05d.png")


class VideoWriter:
    """Writes (H, W, 3) uint8 frames to an MP4 (H.264 through imageio-ffmpeg), a GIF or PNG files.

    The MP4 default (x264 superfast, diamond motion search, no sub-pixel refinement, no B-frames,
    CRF 20) encodes 1280x720 at ~150 fps on 2 cores, about 3x "veryfast", for files ~2x larger:
    the pictures are flat colours, so the cheap motion search costs little quality. A GIF keeps
    its (palette) frames in memory until ``close``: it is for short clips."""

    def __init__(self, path: str, width: int, height: int, fps: float, crf: int = 20, preset: str = "superfast",
                 x264_params: str = "me=dia:subme=0:bframes=0"):
        self.path, self.kind, self.fps, self.n = str(path), video_kind(path), float(fps), 0
        self.size = (int(width), int(height))
        self._gif: list = []
        if self.kind == "mp4":
            import imageio_ffmpeg

            if width % 2 or height % 2:
                raise ValueError(f"frame size {width}x{height}: H.264 (yuv420p) needs even width and height")
            self._gen = imageio_ffmpeg.write_frames(
                self.path, self.size, fps=self.fps, codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
                quality=None, macro_block_size=1, ffmpeg_log_level="error",
                output_params=["-preset", preset, "-crf", str(crf), "-movflags", "+faststart",
                               *(["-x264-params", x264_params] if x264_params else [])])
            self._gen.send(None)
            # a thread feeds ffmpeg's pipe, so the next frame is drawn while this one is written
            self._q: queue.Queue = queue.Queue(maxsize=4)
            self._err: list = []
            self._feeder = threading.Thread(target=self._feed, name="warpmill-ffmpeg", daemon=True)
            self._feeder.start()
        elif self.kind == "png":
            self.pattern = png_pattern(self.path)
            os.makedirs(os.path.dirname(os.path.abspath(self.pattern)), exist_ok=True)

    def write(self, image: np.ndarray):
        if image.shape[:2] != (self.size[1], self.size[0]):
            raise ValueError(f"frame of shape {image.shape}: want ({self.size[1]}, {self.size[0]}, 3)")
        if self.kind == "mp4":
            if self._err:
                raise self._err[0]
            self._q.put(np.ascontiguousarray(image))
        elif self.kind == "png":
            Image.fromarray(image).save(self.pattern % self.n, compress_level=1)
        else:
            self._gif.append(Image.fromarray(image).quantize(colors=255, method=Image.Quantize.MEDIANCUT))
        self.n += 1

    def _feed(self):
        while True:
            img = self._q.get()
            if img is None:
                return
            try:
                if not self._err:
                    self._gen.send(img)
            except BaseException as e:  # reported by the next write() or close()
                self._err.append(e)

    def close(self):
        if self.kind == "mp4":
            self._q.put(None)
            self._feeder.join()
            self._gen.close()
            if self._err:
                raise self._err[0]
        elif self.kind == "gif" and self._gif:
            self._gif[0].save(self.path, save_all=True, append_images=self._gif[1:], loop=0,
                              duration=round(1000.0 / self.fps), optimize=False)
            self._gif = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def frame_indices(times: np.ndarray, fps: float, speed: float = 1.0, start: float | None = None,
                  end: float | None = None) -> np.ndarray:
    """Run frames to show at ``fps`` video frames per second, ``speed`` simulated seconds per
    video second, over [start, end] of simulated time: the latest run frame at or before each
    video frame's time (no interpolation: every ball is where the run put it)."""
    t = np.asarray(times, float)
    t0 = t[0] if start is None else max(float(start), t[0])
    t1 = t[-1] if end is None else min(float(end), t[-1])
    if t1 < t0:
        raise ValueError(f"time range [{start}, {end}] holds no frame (the run's frames span {t[0]:.4g}..{t[-1]:.4g} s)")
    n = int(math.floor((t1 - t0) * fps / speed + 1e-6)) + 1
    want = t0 + np.arange(n) * speed / fps
    return np.clip(np.searchsorted(t, want + 1e-9, side="right") - 1, 0, len(t) - 1)


def render_run(source, out: str, *, width: int = 1280, height: int = 720, fps: float | None = None,
               speed: float = 1.0, start: float | None = None, end: float | None = None,
               colouring: str = "speed", pdp: bool = False, overlays: bool = True, view: str = "axial",
               progress=None) -> dict:
    """Render the frames of a FileSource to ``out``; ``progress``: callable(done, total) or None.
    Returns {"frames", "fps", "width", "height", "path", "kind", "indices" (run frames shown),
    "wall_s"}."""
    import time

    if fps is None:
        fps = 1.0 / source.frame_dt if source.frame_dt > 0 else 30.0
        fps = min(60.0, float(round(fps)) if abs(fps - round(fps)) < 0.01 * fps else fps)
    idx = frame_indices(source.times, fps, speed, start, end)
    source.pdp = source.pdp or pdp
    r = Renderer(source.info, width, height, colouring=colouring, pdp=pdp, overlays=overlays, view=view)
    t0 = time.perf_counter()
    with VideoWriter(out, width, height, fps) as w:
        for k, i in enumerate(idx):
            w.write(r.render(source.frame(int(i), with_overlay=overlays or pdp)))
            if progress is not None:
                progress(k + 1, len(idx))
    return {"frames": len(idx), "fps": fps, "width": width, "height": height, "path": out, "kind": w.kind,
            "indices": idx, "wall_s": time.perf_counter() - t0}
