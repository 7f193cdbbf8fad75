"""The study's outputs, one method each: Figures 2, 3, 6 and 7, Tables 2 and 3, and the
comparison of 2d, slab and 3d runs (``Sections``, a mixin of ``document._Report``).

Each method picks the sweep's runs of its output, draws its figure (``figures``) and returns its
Markdown lines; a figure whose runs are missing is drawn with what the sweep has, with a note
naming the missing grid points, or skipped with a note when nothing is there.
"""

from __future__ import annotations

import math

import numpy as np

from . import figures as F
from .data import combine, lifter_name, read_events, size_name, steady_window

STUDY_SPEEDS = tuple(range(10, 101, 10))
STUDY_LIFTERS = ("45", "75", "90")
STUDY_SIZES = (10.0, 15.0, 20.0, 30.0)
FIG2_SIZE, FIG2_SPEEDS = 30.0, (30, 60, 75, 90)
TABLE2_SPEED = 75.0
TABLE3_SIZES, TABLE3_LIFTERS, TABLE3_SPEEDS = (15.0, 20.0, 30.0), ("45", "75", "90"), (65.0, 70.0, 75.0)
FIG7_SIZES = (20.0, 30.0)
SPECTRUM_Q = 0.999

FIGURES = {
    "fig2": "fig2_dem_paths_pdp_30mm_{lifter}.png",
    "table2": "table2_pdp_grid_75pc.png",
    "fig3": "fig3_power_vs_speed.png",
    "fig6": "fig6_toe_shoulder.png",
    "fig7": "fig7_impact_spectra.png",
    "fig7_dissipated": "fig7_dissipated_spectra.png",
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


class Sections:
    """The study's sections of the report; needs the attributes and helpers of ``document._Report``
    (``sw``, ``dim``, ``path``, ``first``, ``point_value``, ``power``, the captions, ...)."""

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
    def _spectra_point(self, runs, edges, quantity="impact"):
        """Spectra of a grid point's seeds, collisions classed by ``quantity`` ("impact": the impact
        energy at first touch; "dissipated": the energy each collision dissipated, prorated to the
        window): the mean over seeds of the steady-window spectrum and the standard error over the
        steady revolutions of all seeds (per-revolution spectra)."""
        from ..analysis.spectra import spectra_by_group

        full, blocks = [], []
        for r in runs:
            ev = self._events(r)
            t_a, t_b, period = steady_window(r.scene)
            full.append(spectra_by_group(ev, (t_a, t_b), quantities=(quantity,), edges=edges))
            k = 0
            while t_a + (k + 1) * period <= t_b + 1e-9:
                blocks.append(spectra_by_group(ev, (t_a + k * period, t_a + (k + 1) * period), quantities=(quantity,),
                                               edges=edges))
                k += 1
        out = {}
        for g in ("ball-ball", "ball-liner"):
            reg = full[0][g][quantity]["regular"]
            x = full[0][g][quantity]["centre"][reg]
            d = {"x": x}
            for key in ("f", "d", "D"):
                d[key] = np.mean([s[g][quantity][key][reg] for s in full], axis=0)
                b = np.array([s[g][quantity][key][reg] for s in blocks])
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

        h = "Figure 7 — impact and dissipated energy spectra of 20 and 30 mm balls"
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
        e_all = {"impact": [], "dissipated": []}
        for runs in pts.values():
            for r in runs:
                ev = self._events(r)
                t_a, t_b, _ = steady_window(r.scene)
                sel = (ev["t0"] < t_b) & (ev["t1"] >= t_a)  # touching the window (dissipation is prorated)
                e_all["impact"].append(np.asarray(ev["e_imp"])[sel & (ev["t0"] >= t_a)])
                e_all["dissipated"].append((np.asarray(ev["dn"]) + np.asarray(ev["dt"]))[sel])
        edges = {q: classes_from_data(*e, per_decade=5, max_decades=8) for q, e in e_all.items()}
        spectra = {q: {s: self._spectra_point(runs, edges, q) for s, runs in pts.items()} for q in edges}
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
        where = f"{lifter_name(lf)}, {v:g} % critical"
        F.fig_spectra(self.path(FIGURES["fig7"]), spectra["impact"],
                      self.scene_title(what=f"(a) impact energy spectra (energy at first touch), {where}"),
                      "Impact energy ½ m* v_n² at first touch, classed in 5 classes per decade; rates over the steady "
                      "window. Bands: standard error over the steady revolutions.", rtext)
        F.fig_spectra(self.path(FIGURES["fig7_dissipated"]), spectra["dissipated"],
                      self.scene_title(what=f"(b) dissipated energy spectra (energy a collision dissipates), {where}"),
                      "Energy dissipated in each collision (normal and tangential dashpots and sliding, from first touch "
                      "to separation), prorated to the steady window, classed in 5 classes per decade; the cumulative "
                      "density D ends at the dissipation-route power of the contacts. Bands: standard error over the "
                      "steady revolutions.", "", quantity="dissipated")
        common_cap = (f"{lifter_name(lf)}, {v:g} % of critical, {self.dim} runs; log classes (5 per decade) common to "
                      f"both sizes; columns: frequency f_i (Hz), energy density d_i = f_i I_i (W) and cumulative "
                      f"D_j = Σ_{{i≤j}} d_i (W); rows: ball–ball and ball–liner (lifters and shell) contacts. Rates "
                      f"over the steady window ({self.steady_text()}); bands: standard error over the steady "
                      f"revolutions (and seeds). In a 2d slice the rates are those of the slice (one ball diameter "
                      f"thick).")
        cap_a = ("(a) **Impact energy spectra**: each collision classed by its impact energy I = ½ m* v_n² at first "
                 "touch (the kinetic energy of the normal approach). " + common_cap)
        cap_b = ("(b) **Dissipated energy spectra**, the spectra the study speaks of: each collision classed by the "
                 "energy it dissipated from first touch to separation (normal and tangential dashpots and sliding), "
                 "a long-lasting contact prorated to its share of the window, so D_j ends at the dissipation-route "
                 "power of the contacts. " + common_cap)
        notes = []
        for s in FIG7_SIZES:
            if not any(k[2] == s for k in with_ev):
                notes.append(f"{size_name(s)}: no runs with events")
        out.append(self.add_figure("fig7", FIGURES["fig7"], h + " (a) impact energy", cap_a, notes))
        out += ["", self.add_figure("fig7_dissipated", FIGURES["fig7_dissipated"], h + " (b) dissipated energy",
                                    cap_b)]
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
