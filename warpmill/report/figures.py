"""The report's figures (matplotlib, no pyplot: every figure is a ``Figure`` saved as PNG).

Each function draws one figure from plain values and saves it; the choice of runs and the
notes on missing grid points are made by ``warpmill.report.document``.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrowPatch, Patch, Polygon
from matplotlib.ticker import LogLocator

from ..analysis.load import REGIMES
from .data import lifter_name, size_name

DPI = 110
LIFTER_STYLE = {"45": ("C0", "o"), "75": ("C1", "s"), "90": ("C2", "^")}
DIM_STYLE = {"2d": ("C0", "o"), "slab": ("C3", "D"), "3d": ("C4", "v")}
SIZE_COLOURS = ("C0", "C1", "C2", "C3", "C4", "C5")
REGIME_COLOURS = {"cascading": "#4c72b0", "en_masse": "#55a868", "cataracting": "#dd8452",
                  "centrifuging": "#8172b3"}
REGIME_NAMES = {"cascading": "cascading", "en_masse": "en masse (rising with the liner)",
                "cataracting": "cataracting (free flight)", "centrifuging": "centrifuging"}


def lifter_style(label, i=0):
    return LIFTER_STYLE.get(label, (f"C{(i + 3) % 10}", "P"))


def dim_style(dim, i=0):
    return DIM_STYLE.get(dim, (f"C{(i + 5) % 10}", "X"))


def _new(w, h):
    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    return fig


def _text_width(fig, text, fontsize) -> float:
    """Width in pixels of one line of plain text drawn in the figure at ``fontsize`` points."""
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.font_manager import FontProperties

    return RendererAgg(1, 1, fig.dpi).get_text_width_height_descent(text, FontProperties(size=fontsize),
                                                                    ismath=False)[0]


def _wrap(fig, text, fontsize, frac=0.96) -> str:
    """``text`` broken into lines that fit ``frac`` of the figure's width (measured, not guessed):
    first at its existing line breaks, then after " — " (a title's head and its scene), then
    between words.  Text with mathtext ($...$) is left as it is."""
    if "$" in text:
        return text
    room = frac * fig.get_figwidth() * fig.dpi
    lines = []
    for para in text.split("\n"):
        parts = para.split(" — ")
        if len(parts) > 1 and _text_width(fig, para, fontsize) > room:
            parts = [p + " —" for p in parts[:-1]] + parts[-1:]
        else:
            parts = [para]
        for part in parts:
            cur = ""
            for word in part.split(" "):
                cand = f"{cur} {word}" if cur else word
                if cur and _text_width(fig, cand, fontsize) > room:
                    lines.append(cur)
                    cur = word
                else:
                    cur = cand
            lines.append(cur)
    return "\n".join(lines)


def _title(fig, text, fontsize=12):
    """The figure's title, wrapped to its width."""
    return fig.suptitle(_wrap(fig, text, fontsize), fontsize=fontsize)


SAVED_HOOKS: list = []
"""Callables hook(fig, path), called after each figure is saved, while it is still open (the
tests check every figure's text layout this way)."""


def _save(fig, path, footnote=None):
    """Save as PNG; the footnote goes under the axes (wrapped to the figure's width), placed by the
    constrained layout like an x label of the whole figure."""
    if footnote:
        fig.supxlabel(_wrap(fig, footnote, 8.5), fontsize=8.5, color="0.25")
    fig.savefig(path, dpi=DPI, facecolor="white")
    for hook in SAVED_HOOKS:
        hook(fig, path)
    return path


def _legend_row(ax, handles, ncol):
    ax.axis("off")
    ax.legend(handles=handles, loc="center", ncol=ncol, fontsize=9, frameon=False)


def _grid(n, max_cols=2):
    cols = min(n, max_cols)
    return int(math.ceil(n / cols)), cols


def _empty(ax, text="no run"):
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_color("0.8")
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4", fontsize=10)


def _floor_zero(axes):
    """Common y range from 0 (or the lowest value) to 8 % above the highest plotted value, for shared axes."""
    lo, hi = 0.0, 0.0
    for ax in axes:
        for ln in ax.lines:
            y = np.asarray(ln.get_ydata(), float)
            y = y[np.isfinite(y)]
            if len(y):
                lo, hi = min(lo, y.min()), max(hi, y.max())
    if hi > lo:
        for ax in axes:
            ax.set_ylim(lo * 1.08, hi * 1.08)


def _errorbar(ax, x, y, e, **kw):
    x, y, e = (np.asarray(a, float) for a in (x, y, e))
    ok = np.isfinite(y)
    if not ok.any():
        return None
    return ax.errorbar(x[ok], y[ok], yerr=np.where(np.isfinite(e[ok]), e[ok], 0.0), capsize=3, lw=1.5, ms=5, **kw)


# ----------------------------------------------------------------------------- mill drawings
def _rot(poly, angle):
    c, s = math.cos(angle), math.sin(angle)
    p = np.asarray(poly, float)
    return np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], axis=1)


def _mill(ax, radius, polygons=(), angle=0.0, direction="cw", shell=True, arrow=True):
    """Shell circle, liner polygons at ``angle`` [rad], a sense-of-rotation arrow; equal axes in m."""
    if shell:
        ax.add_patch(Circle((0, 0), radius, fill=False, lw=1.2, color="0.2", zorder=3))
    if len(polygons):
        ax.add_collection(PatchCollection([Polygon(_rot(p, angle), closed=True) for p in polygons],
                                          facecolor="0.55", edgecolor="0.2", lw=0.6, zorder=3))
    if arrow:
        sgn = -1.0 if direction == "cw" else 1.0
        a0, a1 = math.radians(60), math.radians(60 + sgn * 35)
        r = 1.08 * radius
        ax.add_patch(FancyArrowPatch((r * math.cos(a0), r * math.sin(a0)), (r * math.cos(a1), r * math.sin(a1)),
                                     connectionstyle=f"arc3,rad={-0.18 * sgn:.2f}", arrowstyle="-|>",
                                     mutation_scale=12, color="0.2", lw=1.2, zorder=4))
        ax.text(1.12 * radius * math.cos(math.radians(60 + sgn * 18)),
                1.12 * radius * math.sin(math.radians(60 + sgn * 18)), direction, fontsize=8, color="0.2",
                ha="center", va="center")
    lim = 1.18 * radius
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _ray(ax, theta_deg, radius, label, colour):
    """A line from the axis to the shell at the study angle theta (12 o'clock 0°, 9 o'clock 90°)."""
    if not np.isfinite(theta_deg):
        return
    t = math.radians(theta_deg)
    x, y = -radius * math.sin(t), radius * math.cos(t)
    ax.plot([0, x], [0, y], color=colour, lw=1.2, ls="--", zorder=5)
    ax.text(0.86 * x, 0.86 * y, f"{label} {theta_deg:.0f}°", color=colour, fontsize=8, ha="center",
            va="center", zorder=6, bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})


def dem_frame_axes(ax, a):
    fr = a["frame"]
    x = fr["positions"]
    labels = fr["labels"]
    cols = [REGIME_COLOURS[REGIMES[int(c)]] for c in labels] if labels is not None else "C0"
    ax.add_collection(PatchCollection([Circle((p[0], p[1]), r) for p, r in zip(x, fr["radii"])],
                                      facecolor=cols, edgecolor="0.15", lw=0.3, zorder=2))
    _mill(ax, a["mill_radius"], a["liner_polygons"], fr["liner_angle"], a["direction"])
    _ray(ax, a["toe"], a["mill_radius"], "toe", "crimson")
    _ray(ax, a["shoulder"], a["mill_radius"], "shoulder", "darkgreen")


def paths_axes(ax, a):
    for i, p in enumerate(a["paths"]):
        ax.plot(p[:, 0], p[:, 1], lw=0.9, color=f"C{i % 10}", zorder=2)
        ax.plot(p[:1, 0], p[:1, 1], "o", ms=3, color=f"C{i % 10}", zorder=2)
    _mill(ax, a["mill_radius"], a["liner_polygons"], a["frame"]["liner_angle"], a["direction"])


def pdp_vmax(analyses) -> float:
    """Common top of the PDP colour scale: the largest cell value of the panels."""
    v = [float(np.max(a["pdp"]["H"])) for a in analyses if a is not None and np.size(a["pdp"]["H"])]
    return max(v + [1e-9])


def pdp_axes(ax, a, vmax=1.0):
    p = a["pdp"]
    h = np.ma.masked_less_equal(np.asarray(p["H"], float).T, 0.0)
    xe, ye = p["x_edges"], p["y_edges"]
    im = ax.imshow(h, origin="lower", extent=(xe[0], xe[-1], ye[0], ye[-1]), cmap="viridis", vmin=0,
                   vmax=vmax, interpolation="nearest", zorder=1)
    _mill(ax, a["mill_radius"], a["liner_polygons"], 0.0, a["direction"], arrow=True)
    return im


def fig_dem_paths_pdp(path, rows, title, footnote):
    """Figure 2: one row per speed: DEM frame (balls coloured by motion regime, toe and shoulder),
    particle paths over a steady revolution, PDP over the steady state.
    rows: [(speed %, analysis dict)]."""
    n = len(rows)
    fig = _new(13.5, 4.3 * n + 0.9)
    gs = fig.add_gridspec(n + 1, 3, height_ratios=[1.0] * n + [0.09 * max(1, 3 - n) + 0.06])
    axs = np.array([[fig.add_subplot(gs[i, j]) for j in range(3)] for i in range(n)])
    im = None
    for i, (speed, a) in enumerate(rows):
        ax0, ax1, ax2 = axs[i]
        fr = a["frame"]
        dem_frame_axes(ax0, a)
        ax0.set_title(f"{speed:g} % critical: DEM frame\nt = {fr['time']:.2f} s (revolution {fr['revolution']:.2f})",
                      fontsize=10)
        paths_axes(ax1, a)
        ax1.set_title(f"{speed:g} % critical: paths of {len(a['paths'])} balls\nrevolutions "
                      f"{a['first_rev']:.2g}–{math.floor(a['first_rev'] + 1e-6) + 1}", fontsize=10)
        im = pdp_axes(ax2, a, pdp_vmax([b for _, b in rows]))
        r0, r1 = a["revolutions"]
        ax2.set_title(f"{speed:g} % critical: position density\nrevolutions {r0:g}–{r1:g}, {a['n_frames']} frames",
                      fontsize=10)
    handles = [Patch(facecolor=REGIME_COLOURS[k], edgecolor="0.15", label=REGIME_NAMES[k]) for k in REGIMES]
    handles += [Line2D([], [], color="crimson", ls="--", label="bulk toe"),
                Line2D([], [], color="darkgreen", ls="--", label="shoulder")]
    _legend_row(fig.add_subplot(gs[n, :]), handles, ncol=3)
    if im is not None:
        fig.colorbar(im, ax=axs[:, 2].tolist(), shrink=0.8, label="occupancy (fraction of frames a cell holds a "
                                                                   "ball centre)")
    _title(fig, title)
    return _save(fig, path, footnote)


def fig_pdp_grid(path, grid, sizes, lifters, title, footnote):
    """Table 2: PDPs at one speed, rows ball sizes, columns lifters; grid {(size, lifter): analysis}."""
    fig = _new(4.0 * len(lifters) + 1.2, 3.9 * len(sizes) + 0.6)
    axs = fig.subplots(len(sizes), len(lifters), squeeze=False)
    im = None
    vmax = pdp_vmax(grid.values())
    for i, s in enumerate(sizes):
        for j, lf in enumerate(lifters):
            ax = axs[i, j]
            a = grid.get((s, lf))
            if a is None:
                _empty(ax, "no run in the sweep")
            else:
                im = pdp_axes(ax, a, vmax)
            ax.set_title(f"{size_name(s)} balls, {lifter_name(lf)}", fontsize=10)
    if im is not None:
        fig.colorbar(im, ax=axs.ravel().tolist(), shrink=0.8,
                     label="occupancy (fraction of frames a cell holds a ball centre)")
    _title(fig, title)
    return _save(fig, path, footnote)


# ----------------------------------------------------------------------------- curves
def fig_power_vs_speed(path, panels, title, footnote, ylabel):
    """Figure 3: one panel per ball size, one curve per lifter.
    panels: [(size_mm, {lifter: (speeds, P, err)})]."""
    rows, cols = _grid(len(panels))
    fig = _new(max(6.2 * cols, 8.0), 4.4 * rows + 0.5)  # one panel: wide enough for its title
    axs = fig.subplots(rows, cols, squeeze=False, sharey=True)
    for k, (size, curves) in enumerate(panels):
        ax = axs.ravel()[k]
        for i, (lf, (x, y, e)) in enumerate(curves.items()):
            c, m = lifter_style(lf, i)
            _errorbar(ax, x, y, e, color=c, marker=m, label=lifter_name(lf))
        ax.set_title(f"{size_name(size)} balls", fontsize=11)
        ax.set_xlabel("mill speed (% of critical)")
        ax.set_ylabel(ylabel)
        ax.set_xlim(0, 105)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=9, loc="upper left")
    _floor_zero(axs.ravel()[:len(panels)])
    for ax in axs.ravel()[len(panels):]:
        ax.set_visible(False)
    _title(fig, title)
    return _save(fig, path, footnote)


def fig_toe_shoulder(path, panels, title, footnote, direction):
    """Figure 6: one column per ball size; top row toe, bottom row shoulder, one curve per lifter.
    panels: [(size_mm, {lifter: (speeds, toe, toe_err, shoulder, shoulder_err)})]."""
    n = len(panels)
    fig = _new(max(4.6 * n + 0.6, 7.5), 8.2)
    axs = fig.subplots(2, n, squeeze=False, sharex=True)
    side = "9 o'clock" if direction == "cw" else "3 o'clock"
    for k, (size, curves) in enumerate(panels):
        top, bot = axs[0, k], axs[1, k]
        for i, (lf, (x, toe, te, sh, se)) in enumerate(curves.items()):
            c, m = lifter_style(lf, i)
            _errorbar(top, x, toe, te, color=c, marker=m, label=lifter_name(lf))
            _errorbar(bot, x, sh, se, color=c, marker=m, ls="--", mfc="white", label=lifter_name(lf))
        top.set_title(f"{size_name(size)} balls: bulk toe", fontsize=11)
        bot.set_title(f"{size_name(size)} balls: shoulder", fontsize=11)
        for ax in (top, bot):
            ax.grid(alpha=0.3)
            ax.set_xlim(0, 105)
            ax.legend(fontsize=8.5)
        if k == 0:  # one label a row; the angle convention is in the title
            top.set_ylabel("bulk toe angle (°)")
            bot.set_ylabel("shoulder angle (°)")
        bot.set_xlabel("mill speed (% of critical)")
    _title(fig, f"{title}\nangles about the mill axis, 12 o'clock = 0°, 9 o'clock = 90°; the mill turns {direction}: "
                f"the charge rises on the {side} side")
    return _save(fig, path, footnote)


SPECTRUM_X = {"impact": "impact energy class $I_i$ (J): ½ m* v_n² at first touch",
              "dissipated": "dissipated energy class $I_i$ (J): energy a collision dissipates"}
"""The x label of Figure 7 for each classed energy."""


def fig_spectra(path, spectra, title, footnote, ratio_text, quantity="impact"):
    """Figure 7: rows ball-ball / ball-liner, columns frequency, density, cumulative density of the
    collisions classed by ``quantity`` ("impact": the impact energy at first touch; "dissipated":
    the energy each collision dissipates).
    spectra: {size_mm: {group: {"x", "f", "f_err", "d", "d_err", "D", "D_err"}}}."""
    groups = ("ball-ball", "ball-liner")
    fig = _new(15, 9.2)
    gs = fig.add_gridspec(3, 3, height_ratios=[1.0, 1.0, 0.12 if ratio_text else 0.01])
    axs = np.array([[fig.add_subplot(gs[i, j]) for j in range(3)] for i in range(2)])
    cols = (("f", "collision frequency $f_i$ (Hz)", True), ("d", "energy density $d_i = f_i I_i$ (W)", True),
            ("D", r"cumulative density $D_j = \sum_{i \leq j} d_i$ (W)", False))
    for i, g in enumerate(groups):
        for j, (key, label, logy) in enumerate(cols):
            ax = axs[i, j]
            for k, (size, by_group) in enumerate(sorted(spectra.items())):
                s = by_group.get(g)
                if s is None:
                    continue
                x, y, e = np.asarray(s["x"]), np.asarray(s[key]), np.asarray(s[key + "_err"])
                ok = np.isfinite(x) & np.isfinite(y) & ((y > 0) if logy else True)
                if not ok.any():
                    continue
                c = SIZE_COLOURS[k % len(SIZE_COLOURS)]
                ax.plot(x[ok], y[ok], "-o", ms=3.5, color=c, label=f"{size_name(size)} balls")
                if np.isfinite(e[ok]).any():
                    lo = np.clip(y[ok] - np.nan_to_num(e[ok]), y[ok] * 1e-3 if logy else -np.inf, None)
                    ax.fill_between(x[ok], lo, y[ok] + np.nan_to_num(e[ok]), color=c, alpha=0.2, lw=0)
            ax.set_xscale("log")
            ax.xaxis.set_major_locator(LogLocator(numticks=7))  # few mathtext labels: they are slow to draw
            if logy:
                ax.set_yscale("log")
                ax.yaxis.set_major_locator(LogLocator(numticks=7))
            ax.minorticks_off()
            ax.set_ylabel(label)
            ax.set_title(f"{g} contacts" + (" (lifters and shell)" if g == "ball-liner" else ""), fontsize=10.5)
            ax.grid(alpha=0.3)
            ax.set_xlabel(SPECTRUM_X[quantity], fontsize=9)
            if ax.lines:
                ax.legend(fontsize=9)
    _title(fig, title)
    tax = fig.add_subplot(gs[2, :])
    tax.axis("off")
    if ratio_text:
        tax.text(0.5, 0.5, ratio_text, ha="center", va="center", fontsize=9.5, transform=tax.transAxes,
                 bbox={"boxstyle": "round", "fc": "#f4f4f4", "ec": "0.7"})
    return _save(fig, path, footnote)


def fig_dimensions(path, by_dim, title, footnote, ylabel):
    """Beyond the study: (a) the power curve of 2d, slab and 3d runs; (b) each against the torque-arm
    estimate omega M g r_c sin(alpha) of the same runs.
    by_dim: {dim: {"x", "P", "P_err", "est", "est_err"}}."""
    fig = _new(14, 5.2)
    a, b = fig.subplots(1, 2, sharey=True)
    for i, (dim, v) in enumerate(by_dim.items()):
        c, m = dim_style(dim, i)
        _errorbar(a, v["x"], v["P"], v["P_err"], color=c, marker=m, label=f"{dim} (torque route)")
        _errorbar(b, v["x"], v["P"], v["P_err"], color=c, marker=m, ls="none", label=f"{dim}: torque route")
        _errorbar(b, v["x"], v["est"], v["est_err"], color=c, marker=m, mfc="white", ls="--",
                  label=r"%s: torque arm $\omega M g r_c \sin\alpha$" % dim)
    a.set_title("(a) power draw by dimension", fontsize=11)
    b.set_title("(b) measured power against the torque-arm estimate", fontsize=11)
    for ax in (a, b):
        ax.set_xlabel("mill speed (% of critical)")
        ax.set_ylabel(ylabel)
        ax.set_xlim(0, 105)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8.5, loc="upper left")
    _floor_zero((a, b))
    _title(fig, title)
    return _save(fig, path, footnote)


def drawn_texts(fig) -> list:
    """[(text, extent)] of every text the figure draws (titles, labels, tick labels, legends,
    annotations, footnote), with its window extent in pixels; draws the figure (Agg)."""
    from unittest import mock

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    drawn, draw = [], Text.draw

    def record(self, renderer):
        draw(self, renderer)
        if self.get_visible() and self.get_text().strip():
            drawn.append(self)

    with mock.patch.object(Text, "draw", record):
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    return [(t, t.get_window_extent(renderer)) for t in dict.fromkeys(drawn)]


def text_problems(fig, tol=1.0) -> list[str]:
    """Texts that run off the canvas or overlap another text (by more than ``tol`` pixels each
    way), as readable lines; an empty list for a figure that reads at a glance."""
    texts = drawn_texts(fig)
    w, h = fig.bbox.width, fig.bbox.height
    out = []

    def name(t):
        s = " ".join(t.get_text().split())
        return repr(s if len(s) <= 50 else s[:47] + "...")

    for t, e in texts:
        if e.x0 < -tol or e.y0 < -tol or e.x1 > w + tol or e.y1 > h + tol:
            out.append(f"{name(t)} runs off the canvas: x {e.x0:.0f}..{e.x1:.0f} of {w:.0f}, "
                       f"y {e.y0:.0f}..{e.y1:.0f} of {h:.0f} px")
    for i, (a, ea) in enumerate(texts):
        for b, eb in texts[i + 1:]:
            dx = min(ea.x1, eb.x1) - max(ea.x0, eb.x0)
            dy = min(ea.y1, eb.y1) - max(ea.y0, eb.y0)
            if dx > tol and dy > tol:
                out.append(f"{name(a)} overlaps {name(b)} by {dx:.0f} x {dy:.0f} px")
    return out


def image_stats(path) -> tuple[int, int]:
    """(size in bytes, number of distinct colours) of a PNG, for checks."""
    import os

    from matplotlib.image import imread

    img = imread(path)
    flat = np.round(np.asarray(img)[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    return os.path.getsize(path), len(np.unique(flat[:: max(1, len(flat) // 200_000)], axis=0))
