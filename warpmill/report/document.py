"""``make_report``: read a sweep, pick the runs of each of the study's outputs, draw the figures
and write ``report.md`` (and ``results.csv``, one row per grid point).

A figure whose runs are missing is drawn with what the sweep has, with a note naming the
missing grid points, or skipped with a note when nothing is there; no value is ever made up.
"""

from __future__ import annotations

import csv
import math
import os
import time

import numpy as np

from . import figures as F
from .data import (ReportError, analyse_one, combine, differing_settings, lifter_name, load_sweep, read_events,
                   revolution_stderr, size_name, steady_window, this_machine)

STUDY_SPEEDS = tuple(range(10, 101, 10))
STUDY_LIFTERS = ("45", "75", "90")
STUDY_SIZES = (10.0, 15.0, 20.0, 30.0)
FIG2_SIZE, FIG2_SPEEDS = 30.0, (30, 60, 75, 90)
TABLE2_SPEED = 75.0
TABLE3_SIZES, TABLE3_LIFTERS, TABLE3_SPEEDS = (15.0, 20.0, 30.0), ("45", "75", "90"), (65.0, 70.0, 75.0)
FIG7_SIZES = (20.0, 30.0)
SPECTRUM_Q = 0.999
POOL_WORK = 20_000_000
"""Ball-frames of all runs above which the per-run analysis runs in a process pool."""

FIGURES = {
    "fig2": "fig2_dem_paths_pdp_30mm_{lifter}.png",
    "table2": "table2_pdp_grid_75pc.png",
    "fig3": "fig3_power_vs_speed.png",
    "fig6": "fig6_toe_shoulder.png",
    "fig7": "fig7_impact_spectra.png",
    "dims": "power_dimensions_torque_arm.png",
}
"""File names of the figures (fig2 once per lifter)."""


def _fmt(x, spec=".1f", none="—"):
    return format(x, spec) if x is not None and np.isfinite(x) else none


def _pm(v, e, spec=".1f"):
    if not np.isfinite(v):
        return "—"
    return f"{v:{spec}} ± {e:{spec}}" if np.isfinite(e) else f"{v:{spec}}"


def _speeds(vals):
    return ", ".join(f"{v:g}" for v in vals) + " %"


def _nearest(avail, targets, k):
    """Up to k distinct values of avail, nearest to each target in turn (all if few)."""
    avail = sorted(avail)
    if len(avail) <= k:
        return avail
    out = []
    for t in targets:
        left = [a for a in avail if a not in out]
        if left:
            out.append(min(left, key=lambda a: abs(a - t)))
    return sorted(out)


class _Report:
    def __init__(self, sweep_dir, out_dir, log, extra, jobs):
        self.t0 = time.perf_counter()
        self.out = os.fspath(out_dir)
        self.log = log or (lambda s: None)
        self.extra = dict(extra or {})
        self.jobs = jobs
        self.sw = load_sweep(sweep_dir)
        self.figures: dict[str, str] = {}
        self.sections: list[str] = []
        self.skipped: list[str] = []
        self.analysis: dict = {}
        self.arm: dict = {}
        self.failed_analysis: list = []
        runs = self.sw.runs
        dims = [r.dimension for r in runs]
        self.dim = "2d" if "2d" in dims else (max(set(dims), key=dims.count) if dims else "2d")
        self.base = self.sw.base
        self.direction = self.base.mill.direction if self.base else "cw"

    # ------------------------------------------------------------------ helpers
    def path(self, name):
        return os.path.join(self.out, name)

    def scene_title(self, dim=None, what=""):
        b = self.base
        if b is None:
            return what
        ln = b.liner
        liner = f"{ln.count} lifters" if ln.kind == "lifters" else f"{ln.kind} liner"
        fill = f"J = {b.media.filling_percent:g} %" if b.media.count is None else f"{b.media.count} balls"
        dim = dim or self.dim
        head = f"{what} — " if what else ""
        return (f"{head}{dim} mill D = {2 * b.mill.radius:.2f} m, L = {b.mill.length:g} m, {liner}, {fill}, "
                f"steel {b.media.density:g} kg/m³, turning {b.mill.direction}")

    def power_label(self):
        L = self.base.mill.length if self.base else 0.4
        return f"power draw (W, mill length L = {L:g} m)"

    def slice_caption(self, dims=("2d",)):
        parts = []
        if "2d" in dims:
            parts.append("2d: a slice one ball diameter d thick (discs with the mass of their spheres), power "
                         "× L/d")
        if "slab" in dims:
            parts.append("slab: an axially periodic slice of thickness t, power × L/t")
        if "3d" in dims:
            parts.append("3d: the whole mill with end walls")
        return "Power of the simulated slice scaled to the mill length L: " + "; ".join(parts) + "."

    def steady_text(self):
        b = self.base
        a, e = b.steady_window() if b else (2.0, 5.0)
        return f"revolutions {a:g}–{e:g} after the drive starts" if b else "the steady state"

    def err_caption(self):
        return ("Error bars: standard error over the seeds of a grid point when it has two or more, else the "
                "standard error of the per-revolution means of its run (none with fewer than two steady "
                "revolutions).")

    def add_figure(self, key, name, heading, caption, notes=()):
        self.figures[key] = name
        text = [f"![{heading}]({name})", "", f"*{caption}*"]
        for n in notes:
            text += ["", f"> **Missing:** {n}"]
        return "\n".join(text)

    def skip(self, heading, why):
        self.skipped.append(f"{heading}: {why}")
        return f"> **Skipped:** {why}"

    def missing_grid(self, sizes, lifters, speeds, dim=None, what="runs"):
        """Notes on the (size, lifter, speed) points of the study grid that the sweep lacks."""
        dim = dim or self.dim
        have = set(self.sw.points(dimension=dim))
        notes = []
        for s in sizes:
            if not any(k[2] == s for k in have):
                notes.append(f"{size_name(s)}: no {dim} {what}")
                continue
            per = {}
            for lf in lifters:
                miss = tuple(v for v in speeds if (dim, lf, s, float(v)) not in have)
                if miss:
                    per[lf] = miss
            if per and len(per) == len(lifters) and len(set(per.values())) == 1:
                miss = next(iter(per.values()))
                notes.append(f"{size_name(s)}, all lifters: " + ("no runs" if len(miss) == len(speeds) else
                                                                 f"speeds {_speeds(miss)}"))
            else:
                for lf, miss in per.items():
                    notes.append(f"{size_name(s)}, {lifter_name(lf)}: " +
                                 ("no runs" if len(miss) == len(speeds) else f"speeds {_speeds(miss)}"))
        return notes

    # ------------------------------------------------------------------ per-run results
    def compute(self):
        runs = self.sw.runs
        if not runs:
            return
        self.log(f"warpmill report: analysing {len(runs)} runs (load behaviour, torque arm)")
        jobs = self.jobs or min(os.cpu_count() or 1, 8)
        if jobs > 1 and len(runs) > 2 and sum(r.work for r in runs) > POOL_WORK:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=min(jobs, len(runs)), mp_context=mp.get_context("spawn")) as ex:
                an = list(ex.map(analyse_one, runs, chunksize=1))
        else:
            an = [analyse_one(r) for r in runs]
        for r, (a, arm, err) in zip(runs, an):
            self.analysis[r.id] = a
            self.arm[r.id] = arm
            if err:
                self.failed_analysis.append((r, err))

    def first(self, key):
        """The analysis of a grid point's lowest seed (None if none)."""
        runs = sorted(self.sw.points(*key).get(key, []), key=lambda r: r.seed)
        for r in runs:
            if self.analysis.get(r.id) is not None:
                return self.analysis[r.id]
        return None

    def point_value(self, runs, get, per_rev=None):
        """Mean over the seeds of a value from each run's analysis, with its standard error."""
        vals, errs = [], []
        for r in runs:
            a = self.analysis.get(r.id)
            vals.append(get(a) if a is not None else math.nan)
            errs.append(revolution_stderr(per_rev(a)) if (a is not None and per_rev) else math.nan)
        return combine(vals, errs)

    def power(self, runs, route="power_torque"):
        return combine([r.index_value(f"{route}_W") for r in runs], [r.index_value(f"{route}_W_stderr") for r in runs])

    # ------------------------------------------------------------------ figure 2
    def fig2(self):
        h = "Figure 2 — DEM frames, particle paths and position density plots, 30 mm balls"
        out = [f"## {h}", ""]
        pts = self.sw.points(dimension=self.dim, size=FIG2_SIZE)
        lifters = sorted({k[1] for k in pts}, key=lambda v: (v not in STUDY_LIFTERS, v))
        if not lifters:
            out.append(self.skip(h, f"no {self.dim} runs with 30 mm balls in the sweep."))
            return out
        for lf in lifters:
            speeds = [k[3] for k in pts if k[1] == lf]
            chosen = _nearest(speeds, FIG2_SPEEDS, 4)
            rows = [(v, self.first((self.dim, lf, FIG2_SIZE, v))) for v in chosen]
            rows = [(v, a) for v, a in rows if a is not None]
            if not rows:
                out += [self.skip(f"{h}, {lifter_name(lf)}", "no steady frames in the runs."), ""]
                continue
            name = FIGURES["fig2"].format(lifter=lf.replace(" ", "_"))
            F.fig_dem_paths_pdp(self.path(name), rows, self.scene_title(what=f"30 mm balls, {lifter_name(lf)}"),
                                "Balls coloured by motion regime (docs/analysis_load.md §5); dashed rays: bulk toe "
                                "and shoulder. PDP: fraction of the steady frames in which a cell (d/4) holds a "
                                "ball centre.")
            notes = []
            if len(speeds) > len(chosen):
                notes.append(f"(not missing) other speeds in the sweep, not drawn: "
                             f"{_speeds([v for v in speeds if v not in chosen])}")
            out += [f"### {lifter_name(lf)}", "",
                    self.add_figure(f"fig2_{lf}", name, f"{h}, {lifter_name(lf)}",
                                    f"{size_name(FIG2_SIZE)} balls, {lifter_name(lf)}, at "
                                    f"{_speeds([v for v, _ in rows])} of critical. Left: the last steady frame, "
                                    "balls coloured by motion regime, with the bulk toe and shoulder. Middle: paths "
                                    "of 10 balls from the start of the steady state to the next whole revolution. "
                                    "Right: position density over the "
                                    f"steady state ({self.steady_text()})."), ""]
            out += [n.replace("(not missing) ", "*Note:* ") + "\n" for n in notes]
        missing = [lf for lf in STUDY_LIFTERS if lf not in lifters]
        if missing:
            out += ["", f"> **Missing:** no {self.dim} runs with 30 mm balls and "
                        f"{', '.join(lifter_name(m) for m in missing)}."]
        return out

    # ------------------------------------------------------------------ table 2
    def table2(self):
        h = "Table 2 — position density plots of the three lifters at 75 % of critical"
        out = [f"## {h}", ""]
        pts = self.sw.points(dimension=self.dim, speed=TABLE2_SPEED)
        if not pts:
            return out + [self.skip(h, f"no {self.dim} runs at 75 % of critical in the sweep.")]
        sizes = sorted({k[2] for k in pts}, key=lambda v: (v is None, v or 0))
        lifters = list(STUDY_LIFTERS) + sorted({k[1] for k in pts} - set(STUDY_LIFTERS))
        grid = {(s, lf): self.first((self.dim, lf, s, TABLE2_SPEED)) for s in sizes for lf in lifters}
        if all(a is None for a in grid.values()):
            return out + [self.skip(h, "no steady frames in the runs at 75 % of critical.")]
        F.fig_pdp_grid(self.path(FIGURES["table2"]), grid, sizes, lifters,
                       self.scene_title(what="position density at 75 % of critical"),
                       "Fraction of the steady frames in which a cell (d/4 wide) holds a ball centre; white: never.")
        notes = [f"{size_name(s)}, {lifter_name(lf)} at 75 %" for (s, lf), a in grid.items() if a is None]
        notes += [f"{size_name(s)}: no runs at 75 %" for s in STUDY_SIZES if s not in sizes]
        out.append(self.add_figure("table2", FIGURES["table2"], h,
                                   f"Rows: ball sizes; columns: lifters; {self.dim} runs at 75 % of critical, "
                                   f"{self.steady_text()}.", ["; ".join(notes) + "."] if notes else ()))
        return out

    # ------------------------------------------------------------------ figure 3
    def fig3(self):
        h = "Figure 3 — power draw against mill speed"
        out = [f"## {h}", ""]
        pts = self.sw.points(dimension=self.dim)
        sizes = sorted({k[2] for k in pts}, key=lambda v: (v is None, v or 0))
        if not sizes:
            return out + [self.skip(h, f"no {self.dim} runs in the sweep.")]
        panels, src = [], set()
        for s in sizes:
            curves = {}
            lifters = sorted({k[1] for k in pts if k[2] == s}, key=lambda v: (v not in STUDY_LIFTERS, v))
            for lf in lifters:
                keys = [k for k in pts if k[1] == lf and k[2] == s]
                vals = [self.power(pts[k]) for k in keys]
                src |= {v[2] for v in vals}
                curves[lf] = ([k[3] for k in keys], [v[0] for v in vals], [v[1] for v in vals])
            panels.append((s, curves))
        F.fig_power_vs_speed(self.path(FIGURES["fig3"]), panels,
                             self.scene_title(what="power draw (torque route)"),
                             self.slice_caption((self.dim,)) + " " + self.err_caption(), self.power_label())
        notes = self.missing_grid(STUDY_SIZES, STUDY_LIFTERS, STUDY_SPEEDS)
        out.append(self.add_figure(
            "fig3", FIGURES["fig3"], h,
            f"Power draw P = ω T (torque of the liner contact forces about the axis), mean over "
            f"{self.steady_text()}, for the mill length. {self.slice_caption((self.dim,))} {self.err_caption()}",
            ["study grid points not in the sweep: " + "; ".join(notes) + "."] if notes else ()))
        return out

    # ------------------------------------------------------------------ figure 6
    def fig6(self):
        h = "Figure 6 — toe and shoulder against mill speed"
        out = [f"## {h}", ""]
        pts = self.sw.points(dimension=self.dim)
        sizes = sorted({k[2] for k in pts}, key=lambda v: (v is None, v or 0))
        panels, nan_pts = [], []
        for s in sizes:
            curves = {}
            for lf in sorted({k[1] for k in pts if k[2] == s}, key=lambda v: (v not in STUDY_LIFTERS, v)):
                keys = [k for k in pts if k[1] == lf and k[2] == s]
                toe = [self.point_value(pts[k], lambda a: a["toe"], lambda a: a["toe_per_rev"]) for k in keys]
                sh = [self.point_value(pts[k], lambda a: a["shoulder"], lambda a: a["shoulder_per_rev"]) for k in keys]
                nan_pts += [k for k, t_, s_ in zip(keys, toe, sh) if not (np.isfinite(t_[0]) and np.isfinite(s_[0]))]
                curves[lf] = ([k[3] for k in keys], [v[0] for v in toe], [v[1] for v in toe],
                              [v[0] for v in sh], [v[1] for v in sh])
            panels.append((s, curves))
        if not panels or len(nan_pts) == len(pts):
            return out + [self.skip(h, f"no {self.dim} run with a toe and shoulder in the sweep.")]
        F.fig_toe_shoulder(self.path(FIGURES["fig6"]), panels, self.scene_title(what="bulk toe and shoulder"),
                           "Angles about the mill axis, 12 o'clock = 0°, 9 o'clock = 90°. " + self.err_caption(),
                           self.direction)
        notes = self.missing_grid(STUDY_SIZES, STUDY_LIFTERS, STUDY_SPEEDS)
        if nan_pts:
            notes.append("no toe or shoulder (a centrifuging charge, or no steady frames) at " +
                         ", ".join(f"{size_name(k[2])}/{k[1]}°/{k[3]:g} %" for k in nan_pts))
        side = "9 o'clock" if self.direction == "cw" else "3 o'clock"
        out.append(self.add_figure(
            "fig6", FIGURES["fig6"], h,
            f"Angular positions about the mill axis, 12 o'clock = 0°, 9 o'clock = 90°; the mill turns "
            f"{self.direction}, so the charge rises on the {side} side. Bulk toe: where the cascading charge meets "
            "the shell; shoulder: where the charge carried by the liner leaves it (docs/analysis_load.md), from "
            f"the frames of {self.steady_text()}. A shoulder past 12 o'clock is drawn as a negative angle. "
            f"{self.err_caption()}",
            ["study grid points not in the sweep: " + "; ".join(notes) + "."] if notes else ()))
        return out

    # ------------------------------------------------------------------ table 3
    def table3(self):
        h = "Table 3 — dynamic angle of repose"
        out = [f"## {h}", "",
               f"Chord angle of the charge (the line from the toe to the shoulder on the shell, to the horizontal) "
               f"± its standard error, with the angle of the fitted free surface in brackets, in degrees; "
               f"{self.dim} runs, {self.steady_text()}. — : no run (or no toe/shoulder) in the sweep.", "",
               "| balls | lifters | " + " | ".join(f"{v:g} % critical" for v in TABLE3_SPEEDS) + " |",
               "| --- | --- | " + " | ".join("---" for _ in TABLE3_SPEEDS) + " |"]
        missing, n = [], 0
        for s in TABLE3_SIZES:
            for lf in TABLE3_LIFTERS:
                cells = []
                for v in TABLE3_SPEEDS:
                    runs = self.sw.points(self.dim, lf, s, v).get((self.dim, lf, s, v), [])
                    if not runs:
                        missing.append(f"{size_name(s)}/{lf}°/{v:g} %")
                        cells.append("—")
                        continue
                    c = self.point_value(runs, lambda a: a["chord"], lambda a: a["chord_per_rev"])
                    sf = self.point_value(runs, lambda a: a["surface"], lambda a: a["surface_per_rev"])
                    n += np.isfinite(c[0])
                    cells.append(_pm(c[0], c[1]) + (f" ({sf[0]:.1f})" if np.isfinite(sf[0]) else ""))
                out.append(f"| {size_name(s)} | {lf}° | " + " | ".join(cells) + " |")
        if missing:
            out += ["", f"> **Missing:** grid points of Table 3 not in the sweep: {', '.join(missing)}."]
        if not n:
            self.skipped.append(f"{h}: no value (no run at the grid points).")
        return out

    # ------------------------------------------------------------------ figure 7
    def _spectra_point(self, runs, edges):
        """Impact spectra of a grid point's seeds: the mean over seeds of the steady-window spectrum and
        the standard error over the steady revolutions of all seeds (per-revolution spectra)."""
        from ..analysis.spectra import spectra_by_group

        full, blocks = [], []
        for r in runs:
            ev = self._events(r)
            t_a, t_b, period = steady_window(r.scene)
            full.append(spectra_by_group(ev, (t_a, t_b), quantities=("impact",), edges=edges))
            k = 0
            while t_a + (k + 1) * period <= t_b + 1e-9:
                blocks.append(spectra_by_group(ev, (t_a + k * period, t_a + (k + 1) * period), quantities=("impact",),
                                               edges=edges))
                k += 1
        out = {}
        for g in ("ball-ball", "ball-liner"):
            reg = full[0][g]["impact"]["regular"]
            x = full[0][g]["impact"]["centre"][reg]
            d = {"x": x}
            for key in ("f", "d", "D"):
                d[key] = np.mean([s[g]["impact"][key][reg] for s in full], axis=0)
                b = np.array([s[g]["impact"][key][reg] for s in blocks])
                d[key + "_err"] = b.std(axis=0, ddof=1) / math.sqrt(len(b)) if len(b) >= 2 else np.full(len(x), np.nan)
            out[g] = d
        return out

    def _events(self, r):
        if not hasattr(self, "_ev_cache"):
            self._ev_cache = {}
        if r.id not in self._ev_cache:
            self._ev_cache = {r.id: read_events(r)}  # keep one run's events in memory
        return self._ev_cache[r.id]

    def _highest(self, runs):
        from ..analysis.spectra import highest_impact_energy

        hs = []
        for r in runs:
            t_a, t_b, _ = steady_window(r.scene)
            hs.append(highest_impact_energy(self._events(r), (t_a, t_b), q=SPECTRUM_Q))
        return {g: {k: float(np.nanmean([h[g][k] for h in hs])) for k in ("quantile", "max")} for g in hs[0]}

    def fig7(self):
        from ..analysis.spectra import classes_from_data, highest_impact_ratio

        h = "Figure 7 — impact energy spectra of 20 and 30 mm balls"
        out = [f"## {h}", ""]
        with_ev = {}
        for k, runs in self.sw.points(dimension=self.dim).items():
            if k[2] in FIG7_SIZES:
                runs = [r for r in runs if r.scene.run.events]
                if runs:
                    with_ev[k] = runs
        common = sorted({(k[1], k[3]) for k in with_ev if all((self.dim, k[1], s, k[3]) in with_ev
                                                               for s in FIG7_SIZES)},
                        key=lambda p: (p[0] != "45", abs(p[1] - 75.0), p[0]))
        if not common:
            have = sorted({size_name(k[2]) for k in with_ev})
            return out + [self.skip(h, f"needs {self.dim} runs with collision events (run.events = true) of both "
                                       f"20 and 30 mm balls at the same lifter and speed; the sweep has "
                                       f"{', '.join(have) if have else 'none'}.")]
        lf, v = common[0]
        pts = {s: with_ev[(self.dim, lf, s, v)] for s in FIG7_SIZES}
        e_all = []
        for runs in pts.values():
            for r in runs:
                ev = self._events(r)
                t_a, t_b, _ = steady_window(r.scene)
                sel = (ev["t0"] >= t_a) & (ev["t0"] < t_b)
                e_all.append(np.asarray(ev["e_imp"])[sel])
        edges = {"impact": classes_from_data(*e_all, per_decade=5, max_decades=8)}
        spectra = {s: self._spectra_point(runs, edges) for s, runs in pts.items()}
        ratio_rows, main_ratio = [], None
        for lf2, v2 in sorted(common, key=lambda p: (p[0], p[1])):
            hh = {s: self._highest(with_ev[(self.dim, lf2, s, v2)]) for s in FIG7_SIZES}
            rr = highest_impact_ratio(hh[20.0], hh[30.0])
            ratio_rows.append((lf2, v2, rr))
            if (lf2, v2) == (lf, v):
                main_ratio = rr
        cube = (20.0 / 30.0) ** 3
        q = f"{100 * SPECTRUM_Q:g} %"
        rtext = (f"highest impact energy, 20 mm / 30 mm balls ({lifter_name(lf)}, {v:g} % critical): "
                 f"{q} quantile {main_ratio['all']['quantile']:.3f}, maximum {main_ratio['all']['max']:.3f}; "
                 f"(20/30)³ = {cube:.3f}")
        F.fig_spectra(self.path(FIGURES["fig7"]), spectra,
                      self.scene_title(what=f"impact energy spectra, {lifter_name(lf)}, {v:g} % critical"),
                      "Impact energy ½ m* v_n² at first touch, classed in 5 classes per decade; rates over the steady "
                      "window. Bands: standard error over the steady revolutions.", rtext)
        t_a, t_b, _ = steady_window(pts[30.0][0].scene)
        cap = (f"{lifter_name(lf)}, {v:g} % of critical, {self.dim} runs. Collisions with their impact energy "
               f"I = ½ m* v_n² at first touch, in log classes (5 per decade) common to both sizes; columns: frequency "
               f"f_i (Hz), energy density d_i = f_i I_i (W) and cumulative D_j = Σ_{{i≤j}} d_i (W); rows: "
               f"ball–ball and ball–liner (lifters and shell) contacts. Rates over the steady window "
               f"({self.steady_text()}); bands: standard error over the steady revolutions (and seeds). "
               f"In a 2d slice the rates are those of the slice (one ball diameter thick).")
        notes = []
        for s in FIG7_SIZES:
            if not any(k[2] == s for k in with_ev):
                notes.append(f"{size_name(s)}: no runs with events")
        out.append(self.add_figure("fig7", FIGURES["fig7"], h, cap, notes))
        out += ["", f"**Ratio of the highest impact energies of 20 and 30 mm balls** ({lifter_name(lf)}, {v:g} % "
                    f"critical, all contacts): {main_ratio['all']['quantile']:.3f} ({q} quantile), "
                    f"{main_ratio['all']['max']:.3f} (maximum), beside (20/30)³ = {cube:.3f} (equal impact speeds: "
                    "the impact energy scales with the ball mass).", "",
                "| lifters | speed | ball–ball, " + q + " | ball–liner, " + q + " | all, " + q + " | all, maximum | "
                "(20/30)³ |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for lf2, v2, rr in ratio_rows:
            out.append(f"| {lf2}° | {v2:g} % | {_fmt(rr['ball-ball']['quantile'], '.3f')} | "
                       f"{_fmt(rr['ball-liner']['quantile'], '.3f')} | {_fmt(rr['all']['quantile'], '.3f')} | "
                       f"{_fmt(rr['all']['max'], '.3f')} | {cube:.3f} |")
        self.ratio = {"lifter": lf, "speed": v, "ratio": main_ratio, "cube": cube}
        return out

    # ------------------------------------------------------------------ beyond the study
    def dims(self):
        h = "Beyond the study — 2d, slab and 3d, and the torque-arm estimate"
        out = [f"## {h}", ""]
        by_ls = {}
        for k in self.sw.points():
            by_ls.setdefault((k[1], k[2]), set()).add(k[0])
        if not by_ls:
            return out + [self.skip(h, "no runs in the sweep.")]
        lf, s = max(by_ls, key=lambda p: (len(by_ls[p]), p == ("45", 30.0)))
        by_dim, speeds_all = {}, set()
        for dim in sorted(by_ls[(lf, s)], key=lambda d: ("2d", "slab", "3d").index(d) if d in ("2d", "slab", "3d")
                          else 9):
            pts = self.sw.points(dimension=dim, lifter=lf, size=s)
            x, P, Pe, est, este = [], [], [], [], []
            for k, runs in pts.items():
                p = self.power(runs)
                arm = [self.arm.get(r.id) or {} for r in runs]
                e = combine([a.get("power_W", math.nan) for a in arm], [a.get("power_W_stderr", math.nan) for a in arm])
                x.append(k[3]), P.append(p[0]), Pe.append(p[1]), est.append(e[0]), este.append(e[1])
            by_dim[dim] = {"x": x, "P": P, "P_err": Pe, "est": est, "est_err": este}
            speeds_all |= set(x)
        F.fig_dimensions(self.path(FIGURES["dims"]), by_dim,
                         f"power draw of {size_name(s)} balls, {lifter_name(lf)}, by dimension — "
                         + self.scene_title(dim="/".join(by_dim), what="").lstrip(" —"),
                         self.slice_caption(tuple(by_dim)) + " " + self.err_caption(), self.power_label())
        notes = [f"no {d} runs with {size_name(s)} balls and {lifter_name(lf)}" for d in ("2d", "slab", "3d")
                 if d not in by_dim]
        for d, v in by_dim.items():
            miss = sorted(speeds_all - set(v["x"]))
            if miss:
                notes.append(f"{d}: speeds {_speeds(miss)}")
        out.append(self.add_figure(
            "dims", FIGURES["dims"], h,
            f"{size_name(s)} balls, {lifter_name(lf)}. (a) Torque-route power of the {', '.join(by_dim)} runs, "
            f"{self.steady_text()}. (b) The same against the torque-arm estimate P = ω M g r_c sin α from the "
            "measured charge shape: r_c is the distance of the charge's centre of mass from the axis and α its "
            "angle from the downward vertical towards the rising side (time series com_x, com_y, mean over the "
            f"steady state), M the mass of the simulated charge. {self.slice_caption(tuple(by_dim))} "
            f"{self.err_caption()}", notes))
        rows = ["", "| dimension | speed | P, torque route (W) | P, torque arm (W) | r_c (mm) | α (°) |",
                "| --- | --- | --- | --- | --- | --- |"]
        for d, v in by_dim.items():
            pts = self.sw.points(dimension=d, lifter=lf, size=s)
            for (k, runs), P, Pe, E, Ee in zip(pts.items(), v["P"], v["P_err"], v["est"], v["est_err"]):
                arm = self.arm.get(runs[0].id) or {}
                rows.append(f"| {d} | {k[3]:g} % | {_pm(P, Pe)} | {_pm(E, Ee)} | "
                            f"{_fmt(1000 * arm.get('r_c_m', math.nan))} | {_fmt(arm.get('alpha_deg', math.nan))} |")
        return out + rows

    # ------------------------------------------------------------------ results.csv
    def results_csv(self):
        cols = ["dimension", "lifter", "ball_mm", "percent_critical", "n_seeds", "power_torque_W",
                "power_torque_W_stderr", "error_from", "power_balance_W", "power_dissipation_W", "torque_arm_W",
                "torque_arm_W_stderr", "r_c_m", "alpha_deg", "toe_deg", "toe_stderr_deg", "shoulder_deg",
                "shoulder_stderr_deg", "impact_toe_deg", "repose_chord_deg", "repose_chord_stderr_deg",
                "repose_surface_deg", "cascading", "en_masse", "cataracting", "centrifuging", "run_ids"]
        path = self.path("results.csv")
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(cols)
            for k, runs in self.sw.points().items():
                p = self.power(runs)
                arm = [self.arm.get(r.id) or {} for r in runs]
                e = combine([a.get("power_W", math.nan) for a in arm], [a.get("power_W_stderr", math.nan) for a in arm])
                toe = self.point_value(runs, lambda a: a["toe"], lambda a: a["toe_per_rev"])
                sh = self.point_value(runs, lambda a: a["shoulder"], lambda a: a["shoulder_per_rev"])
                ch = self.point_value(runs, lambda a: a["chord"], lambda a: a["chord_per_rev"])
                mean = lambda g: self.point_value(runs, g)[0]  # noqa: E731
                frac = [mean(lambda a, n=n: a["fractions"].get(n, math.nan)) for n in
                        ("cascading", "en_masse", "cataracting", "centrifuging")]
                row = [k[0], k[1], k[2], k[3], len(runs), p[0], p[1], p[2], self.power(runs, "power_balance")[0],
                       self.power(runs, "power_dissipation")[0], e[0], e[1],
                       np.nanmean([a.get("r_c_m", math.nan) for a in arm]) if arm else math.nan,
                       np.nanmean([a.get("alpha_deg", math.nan) for a in arm]) if arm else math.nan,
                       toe[0], toe[1], sh[0], sh[1], mean(lambda a: a["impact_toe"]), ch[0], ch[1],
                       mean(lambda a: a["surface"]), *frac, " ".join(r.id for r in runs)]
                w.writerow(["" if isinstance(x, float) and not np.isfinite(x) else
                            (f"{x:.6g}" if isinstance(x, (float, np.floating)) else x) for x in row])
        return path

    # ------------------------------------------------------------------ the document
    def header(self):
        sw, b = self.sw, self.base
        lines = ["# warpmill report", "",
                 f"Sweep `{os.path.abspath(sw.root)}`: {len(sw.rows)} runs in the index, {len(sw.runs)} complete and "
                 f"used, {len(sw.failed)} failed, {len(sw.pending)} pending, {len(sw.unreadable)} unreadable, "
                 f"{len(sw.left_out)} left out (other settings)."]
        if self.extra.get("study"):
            lines += ["", f"Run by `warpmill report --run-study{' --quick' if self.extra['study'] == 'quick' else ''}`"
                          f" (the {'quick smoke version of the ' if self.extra['study'] == 'quick' else ''}"
                          "reference study, `warpmill.report.study`)."]
            if self.extra.get("quick_settings"):
                lines += ["", "**Quick study**: far shorter than the study's five revolutions; the values are a "
                              "smoke test of every output, not results. Overrides of the reference mill: "
                              + ", ".join(f"`{s}`" for s in self.extra["quick_settings"]) + "."]
        if b is not None:
            bb, bl = b.materials.ball_ball, b.materials.ball_liner
            ln = b.liner
            lines += ["", "## Scene", "",
                      f"- mill: D = {2 * b.mill.radius:g} m, L = {b.mill.length:g} m, turning {b.mill.direction} seen "
                      f"from the feed end (+z); critical speed N_c = 42.3/√(D − d) rpm",
                      f"- liner: {ln.count} {ln.kind}" + (f", profiles of the sweep: "
                                                          f"{', '.join(sorted({r.lifter for r in sw.runs}))}"
                                                          if ln.kind == "lifters" else ""),
                      f"- balls: steel {b.media.density:g} kg/m³, "
                      + (f"filling J = {b.media.filling_percent:g} %" if b.media.count is None
                         else f"{b.media.count} balls (media.count)")
                      + "; sizes of the sweep: "
                      + ", ".join(size_name(s) for s in sorted({r.size_mm for r in sw.runs if r.size_mm})),
                      f"- contacts: ball–ball μ = {bb.friction:g}, e = {bb.restitution:g}, k_n = {bb.kn / 1e3:g} kN/m, "
                      f"k_s = {bb.ks / 1e3:g} kN/m; ball–wall μ = {bl.friction:g}, e = {bl.restitution:g}, "
                      f"k_n = {bl.kn / 1e3:g} kN/m, k_s = {bl.ks / 1e3:g} kN/m",
                      f"- time: settling {b.time.settle:g} s (the drive starts then), {b.time.revolutions:g} "
                      "revolutions, steady state "
                      f"{self.steady_text()}; time step t_c/{b.time.steps_per_contact:g}; frames every "
                      f"{b.time.frame_interval:g} s, samples every {b.time.sample_interval:g} s",
                      f"- dimensions of the sweep: {', '.join(sorted({r.dimension for r in sw.runs}))}"]
        if sw.left_out:
            lines += ["", f"> **Left out:** {len(sw.left_out)} complete runs whose settings outside the grid differ "
                          f"from the main group ({', '.join(differing_settings(sw.runs[:1] + sw.left_out))})."]
        if sw.failed:
            lines += ["", "> **Failed runs** (not in the figures): " + "; ".join(
                f"{r['id']}: {r.get('error', '')[:120]}" for r in sw.failed[:10]) + (" ..." if len(sw.failed) > 10
                                                                                    else "")]
        if sw.unreadable:
            lines += ["", "> **Unreadable run files:** " + "; ".join(f"{r['id']}: {e}" for r, e in sw.unreadable[:10])]
        return lines

    def method(self):
        return ["## Method and assumptions", "",
                f"- **Steady state.** Every value is a mean over {self.steady_text()} (the study: revolutions 3–5, "
                "the first two are start-up).",
                "- **Power** is the torque route P = ω T: T the mean torque about the axis of all contact forces on "
                "the liner (shell and lifters), integrated over every time step. The balance and dissipation routes "
                "(SPEC §2) are in `results.csv`. " + self.slice_caption(("2d", "slab", "3d")),
                "- **Error bars** come from seeds or revolutions, never from nothing: the standard error over the "
                "seeds of a grid point when it has at least two, else the standard error of the per-revolution "
                "means of its one run. A point with one steady revolution and one seed has no error bar.",
                f"- **Angles** about the mill axis: 12 o'clock = 0°, 9 o'clock = 90°; the mill turns "
                f"{self.direction} seen from the feed end. Toe, shoulder, repose and motion regimes: "
                "`warpmill.analysis.load.analyse_run` on the saved frames (docs/analysis_load.md).",
                "- **Dynamic angle of repose**: the chord from toe to shoulder, and the least-squares free "
                "surface of the cascading bed (cataracting balls left out).",
                "- **Impact energy spectra**: each collision's impact energy ½ m* v_n² at first touch, its "
                "frequency f_i (Hz), density d_i = f_i I_i (W) and cumulative D_j (W) per class "
                "(`warpmill.analysis.spectra`, docs/spectra.md), over the steady window.",
                "- **Torque-arm estimate**: P = ω M g r_c sin α with the mean centre of mass of the charge "
                "(r_c its distance from the axis, α its angle from the downward vertical towards the rising side), "
                "per steady revolution; it is the balance route written with the measured charge shape.",
                "- **Missing data**: a figure shows only runs of the sweep; grid points of the study that the "
                "sweep lacks are listed under the figure, and a figure with no run at all is skipped."]

    def footer(self):
        sw = self.sw
        allruns = sw.runs + sw.left_out
        sim = sum(float(r.summary.get("batch_wall_time_s", r.summary.get("wall_time_s", 0.0)) or 0.0)
                  / max(1, int(r.summary.get("batch_size", 1) or 1)) for r in allruns)
        hosts = sorted({str(r.summary.get("host")) for r in allruns if r.summary.get("host")})
        devices = sorted({str(r.summary.get("device") or r.row.get("device")) for r in allruns})
        lines = ["## Machine and wall time", "",
                 f"- runs: simulated on {', '.join(hosts) or 'unknown host'} "
                 f"({', '.join(devices) or 'unknown device'}); "
                 f"{sim:.0f} s of batch wall time in all ({sim / 3600:.2f} h)"]
        if "sweep_wall_time_s" in self.extra:
            lines.append(f"- sweep: {self.extra['sweep_wall_time_s']:.0f} s wall time with "
                         f"{self.extra['sweep_workers']} "
                         f"workers ({self.extra['sweep_done']} runs run, {self.extra['sweep_skipped']} already "
                         f"complete, {self.extra['sweep_failed']} failed)")
        import matplotlib

        lines.append(f"- this report: {this_machine()}, numpy {np.__version__}, matplotlib {matplotlib.__version__}; "
                     f"written in {time.perf_counter() - self.t0:.1f} s")
        if self.failed_analysis:
            lines += ["", "> **Analysis failed** for: "
                      + "; ".join(f"{r.id} ({e})" for r, e in self.failed_analysis[:10])]
        return lines

    def write(self):
        os.makedirs(self.out, exist_ok=True)
        self.compute()
        body = []
        for part in (self.fig2, self.table2, self.fig3, self.fig6, self.table3, self.fig7, self.dims):
            self.log(f"warpmill report: {part.__name__}")
            try:
                body += part() + [""]
            except Exception as e:  # noqa: BLE001  a bug in one figure must not lose the others
                import traceback

                self.skipped.append(f"{part.__name__}: failed: {type(e).__name__}: {e}")
                body += [f"> **Failed:** {part.__name__}: `{type(e).__name__}: {e}`", "",
                         "```", traceback.format_exc(limit=4).strip(), "```", ""]
        csv_path = self.results_csv() if self.sw.runs else None
        doc = self.header() + [""]
        if self.skipped:
            doc += ["**Skipped or incomplete:**", ""] + [f"- {x}" for x in self.skipped] + [""]
        doc += ["## Contents", ""] + [f"- {line[3:]}" for line in body if line.startswith("## ")] + [""]
        doc += body + self.method() + [""]
        if csv_path:
            doc += ["`results.csv`: one row per grid point (dimension, lifter, ball size, speed) with every value "
                    "above and its error.", ""]
        doc += self.footer()
        path = self.path("report.md")
        with open(path, "w", encoding="utf-8") as f:
            f.write("\n".join(doc).rstrip() + "\n")
        self.log(f"warpmill report: wrote {path} and {len(self.figures)} figures")
        return {"report": path, "figures": {k: self.path(v) for k, v in self.figures.items()},
                "results_csv": csv_path, "skipped": list(self.skipped), "runs": len(self.sw.runs),
                "ratio": getattr(self, "ratio", None), "wall_time_s": time.perf_counter() - self.t0}


def make_report(sweep_dir, out_dir, log=None, extra=None, jobs=None) -> dict:
    """Write the report of the sweep in ``sweep_dir`` into ``out_dir``: PNG figures, report.md and
    results.csv.  Returns {"report", "figures" {key: path}, "results_csv", "skipped", "runs", "ratio",
    "wall_time_s"}.  ``jobs``: processes for the per-run analysis (default: cores, at most 8)."""
    return _Report(sweep_dir, out_dir, log, extra, jobs).write()


__all__ = ["FIGURES", "ReportError", "make_report"]
