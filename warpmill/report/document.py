"""``make_report``: read a sweep, analyse its runs, and assemble ``report.md`` (header, scene,
contents, the study's sections, method, machine) and ``results.csv`` (one row per grid point).

The sections themselves (one per figure or table) are in ``sections``; this module holds the
run selection and per-run analysis, the caption helpers they share, and the document around them.

A figure whose runs are missing is drawn with what the sweep has, with a note naming the
missing grid points, or skipped with a note when nothing is there; no value is ever made up.
"""

from __future__ import annotations

import csv
import math
import os
import time

import numpy as np

from .data import (ReportError, analyse_one, combine, differing_settings, lifter_name, load_sweep,
                   revolution_stderr, size_name, this_machine)
from .sections import FIGURES, Sections, _speeds

POOL_WORK = 20_000_000
"""Ball-frames of all runs above which the per-run analysis runs in a process pool."""


class _Report(Sections):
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
                "- **Energy spectra** (Figure 7), two of them: (a) the **impact energy** spectrum classes each "
                "collision by its impact energy ½ m* v_n² at first touch; (b) the **dissipated energy** spectrum, "
                "the one the study speaks of, by the energy the collision dissipated from first touch to "
                "separation (dashpots and sliding; a long contact prorated to the window). Per class: frequency "
                "f_i (Hz), density d_i = f_i I_i (W) and cumulative D_j (W) (`warpmill.analysis.spectra`, "
                "docs/spectra.md), over the steady window.",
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
