"""The written side of ``warpmill accuracy``: the mill's statistics (per-revolution means, energy
closure, pooled noise, seed means, errors against the reference), the machine line, strict JSON,
the Markdown tables and the work-precision plot (accuracy.png).

Everything here works on the case rows and the report dict built by ``warpmill.accuracy``; no
simulation runs here.  ``warpmill.accuracy`` re-exports these names.
"""

from __future__ import annotations

import json
import math
import os
import platform

import numpy as np

from .io import json_safe

TINY = 1e-17
"""Errors are drawn at least this large on the log axes (an exact 0 has no place there)."""


def _row(bench, spc, integrator, precision, dt=None):
    return {"benchmark": bench, "integrator": integrator, "precision": precision,
            "steps_per_contact": float(spc), "dt_s": dt, "status": "ok", "message": "", "wall_s": 0.0, "cpu_s": 0.0,
            "steps": 0}


# ----------------------------------------------------------------------------- mill statistics
def _per_revolution(series, key, start, end, scale):
    rev = series["revolution"][:, 0]
    sel = (rev > start) & (rev <= end + 1e-9)
    blocks = np.floor(rev[sel] - start).astype(int)
    vals = series[key][sel, 0] * scale
    return [float(vals[blocks == b].mean()) for b in np.unique(blocks)]


def energy_closure(series, start_rev) -> float:
    """(W - D - dE) / W over the steady window: liner work W, contact dissipation D, change dE of
    the kinetic, potential and elastic energy; zero for exact integration, noise-free."""
    rev = series["revolution"][:, 0]
    i0, i1 = int(np.searchsorted(rev, start_rev)), len(rev) - 1
    e = sum(series[k][:, 0] for k in ("kinetic_energy", "potential_energy", "elastic_energy"))
    work = series["work_liner"][i1, 0] - series["work_liner"][i0, 0]
    diss = series["dissipated_energy"][i1, 0] - series["dissipated_energy"][i0, 0]
    return float((work - diss - (e[i1] - e[i0])) / work)


def _wrap(a):
    return (np.asarray(a, float) + 180.0) % 360.0 - 180.0


MILL_VALUES = (("power", "power_W", "power_per_revolution_W", False),
               ("toe", "toe_deg", "toe_per_revolution_deg", True),
               ("shoulder", "shoulder_deg", "shoulder_per_revolution_deg", True))
"""(name, run mean key, per-revolution key, is an angle) of the mill values compared."""


def mean_value(vals, angle):
    """Mean of ``vals``; ``angle``: of angles in degrees, taken about the first (no 0/360 wrap)."""
    vals = np.asarray(vals, float)
    return float((vals[0] + np.mean(_wrap(vals - vals[0]))) % 360.0) if angle else float(np.mean(vals))


def pooled_noise(cases) -> dict:
    """Spread of the mill values, pooled over every case (a list of lists of ok runs): the noise
    of a run does not depend on its (stable) step, so pooling gives a far steadier estimate than
    one case's two or three revolutions. Per value: ``rev_std`` (of one revolution's mean about its
    run's mean) and ``seed_std`` (of a run's mean about its case's mean), with their degrees of freedom."""
    out = {}
    for name, key, per_key, angle in MILL_VALUES:
        ss_r = ss_s = 0.0
        dof_r = dof_s = 0
        for runs in cases:
            for r in runs:
                v = np.asarray(r[per_key], float)
                v = v[np.isfinite(v)]
                if len(v) > 1:
                    d = _wrap(v - mean_value(v, angle)) if angle else v - v.mean()
                    ss_r, dof_r = ss_r + float(d @ d), dof_r + len(v) - 1
            means = np.array([r[key] for r in runs], float)
            means = means[np.isfinite(means)]
            if len(means) > 1:
                d = _wrap(means - mean_value(means, angle)) if angle else means - means.mean()
                ss_s, dof_s = ss_s + float(d @ d), dof_s + len(means) - 1
        out[name] = {"rev_std": math.sqrt(ss_r / dof_r) if dof_r else float("nan"), "rev_dof": dof_r,
                     "seed_std": math.sqrt(ss_s / dof_s) if dof_s else float("nan"), "seed_dof": dof_s}
    return out


def aggregate_mill(runs, pooled=None):
    """Seed mean of one case's runs, with its standard errors per value: ``*_stderr_rev``
    (pooled revolution spread / sqrt(revolutions of all seeds)), ``*_stderr_seed`` (pooled seed
    spread / sqrt(seeds)) and ``*_noise``, the larger; ``pooled`` from ``pooled_noise`` (default:
    from these runs alone)."""
    ok = [r for r in runs if r["status"] == "ok"]
    r0 = runs[0]
    out = _row("mill", r0["steps_per_contact"], r0["integrator"], r0["precision"], r0["dt_s"])
    out.update(seeds=[r["seed"] for r in runs], wall_s=float(np.mean([r["wall_s"] for r in runs])),
               cpu_s=float(np.mean([r["cpu_s"] for r in runs])),
               steps=int(max(r["steps"] for r in runs)), balls=r0.get("balls"))
    bad = [r for r in runs if r["status"] != "ok"]
    if bad:
        out.update(status="unstable", message=f"seed {bad[0]['seed']}: {bad[0]['message']}")
        return out
    pooled = pooled or pooled_noise([ok])
    n = len(ok)
    n_rev = sum(len(r["power_per_revolution_W"]) for r in ok)
    out.update(power_balance_W=float(np.mean([r["power_balance_W"] for r in ok])),
               power_dissipation_W=float(np.mean([r["power_dissipation_W"] for r in ok])),
               particle_steps_per_s=float(np.mean([r["particle_steps_per_s"] for r in ok])),
               energy_closure_error=float(np.mean([abs(r["energy_closure"]) for r in ok])), revolutions=n_rev)
    for name, key, per_key, angle in MILL_VALUES:
        vals = [r[key] for r in ok]
        unit = key.rsplit("_", 1)[1]
        se_rev = pooled[name]["rev_std"] / math.sqrt(n_rev)
        se_seed = pooled[name]["seed_std"] / math.sqrt(n)
        out.update({key: mean_value(vals, angle), f"{name}_seed_values_{unit}": vals,
                    f"{name}_stderr_rev_{unit}": se_rev, f"{name}_stderr_seed_{unit}": se_seed,
                    f"{name}_noise_{unit}": float(np.nanmax([se_rev, se_seed]))})
    return out


def mill_errors(case, ref):
    """Errors of an aggregated case against the aggregated reference, and the noise of each
    difference, sqrt(noise_case^2 + noise_ref^2) (relative for the power, degrees for angles)."""
    if case["status"] != "ok" or ref["status"] != "ok":
        return case
    pr = ref["power_W"]
    case["power_error"] = abs(case["power_W"] - pr) / pr
    case["power_error_noise"] = math.hypot(case["power_noise_W"], ref["power_noise_W"]) / pr
    for name in ("toe", "shoulder"):
        case[name + "_error"] = float(abs(_wrap(case[name + "_deg"] - ref[name + "_deg"])))
        case[name + "_error_noise"] = math.hypot(case[name + "_noise_deg"], ref[name + "_noise_deg"])
    case["within_noise"] = bool(case["power_error"] <= 2 * case["power_error_noise"])
    return case


# ----------------------------------------------------------------------------- machine and JSON
def machine_info(device="cpu") -> dict:
    import warp as wp

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "warp": getattr(wp, "__version__", "?"), "numpy": np.__version__, "device": device}


def to_json(report) -> str:
    """Strict JSON (NaN and inf as null)."""
    return json.dumps(json_safe(report), indent=1, allow_nan=False)


# ----------------------------------------------------------------------------- tables and plot
def _f(x, spec=".3g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


MD_COLUMNS = {  # benchmark: [(header, key, format)]
    "head_on": [("mean e", "restitution", ".5f"), ("e err", "restitution_error", ".2e"),
                ("e err, worst", "restitution_error_worst", ".2e"), ("mean t_c [ms]", "contact_time_s", "ms"),
                ("t_c err", "contact_time_error", ".2e"), ("t_c err, worst", "contact_time_error_worst", ".2e")],
    "energy": [("max dE/KE0", "energy_error", ".2e"), ("end dE/KE0", "energy_error_end", ".2e"),
               ("collisions", "collisions_seen", "d")],
    "incline_roll": [("a [m/s2]", "acceleration", ".6f"), ("a err", "acceleration_error", ".2e"),
                     ("a err vs r - overlap", "acceleration_error_soft", ".2e"),
                     ("slip/v", "slip_ratio", ".1e")],
    "incline_slide": [("a [m/s2]", "acceleration", ".6f"), ("a err", "acceleration_error", ".2e"),
                      ("slip/v", "slip_ratio", ".2f")],
    "mill": [("P [W]", "power_W", ".2f"), ("s.e. [W]", "power_noise_W", ".2f"), ("P err", "power_error", ".2e"),
             ("noise", "power_error_noise", ".1e"), ("closure", "energy_closure_error", ".1e"),
             ("toe [deg]", "toe_deg", ".1f"),
             ("toe err", "toe_error", ".2f"), ("shoulder [deg]", "shoulder_deg", ".1f"),
             ("sh. err", "shoulder_error", ".2f")],
}
TITLES = {"head_on": "Head-on impact, 256 pairs of 30 mm discs, e = 0.4 (exact: e, t_c)",
          "energy": "Energy, 40 discs, e = 1, mu = 0 (exact: constant)",
          "incline_roll": "Incline 20 deg, mu = 0.3: rolls, a = g sin / (1 + 1/2)",
          "incline_slide": "Incline 60 deg, mu = 0.3: slides, a = g (sin - mu cos)",
          "mill": "Reference mill (2D, 75 % critical): against verlet float64 at the finest step"}


def _cell(r, key, spec):
    v = r.get(key)
    if spec == "ms":
        return _f(None if v is None else 1e3 * v, ".5f")
    if spec == "d":
        return "n/a" if v is None else str(int(v))
    return _f(v, spec)


def markdown(report) -> str:
    m = report["machine"]
    lines = ["# warpmill accuracy report", "",
             f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, Python {m['python']}, "
             f"Warp {m['warp']}, device {m['device']}.", "",
             f"Command: `{report['command']}` ({'quick' if report['quick'] else 'full'} mode; "
             f"total {report['total_wall_s']:.0f} s).", "",
             "cpu, wall: CPU and wall time of the stepping of one case (the mill: of one run, the mean over "
             "the seeds), all measured in this one process, compilation excluded; the plot's cost axis is "
             f"{report['settings'].get('clock', 'cpu')} time. `unstable`: a step that blew up (forced above "
             "t_c/10).", ""]
    for name, b in report["benchmarks"].items():
        cols = MD_COLUMNS[name]
        lines += [f"## {TITLES[name]}", ""]
        if name == "mill":
            ref, nf = b["reference"], b["noise_floor"]
            st = b["settings"]
            lines += [f"Reference: verlet, float64, t_c/{st['reference_steps_per_contact']:g}, "
                      f"seeds 0..{st['seeds'] - 1}"
                      f" (`{' '.join(st['sets'])}`): P = {_f(ref.get('power_W'), '.2f')} W +/- "
                      f"{_f(ref.get('power_noise_W'), '.2f')} W, toe {_f(ref.get('toe_deg'), '.1f')} deg, shoulder "
                      f"{_f(ref.get('shoulder_deg'), '.1f')} deg; {_f(ref.get('cpu_s'), '.1f')} s CPU "
                      f"({_f(ref.get('wall_s'), '.1f')} s wall) a run. "
                      f"Noise floor (1 s.e. of a difference): power {_f(nf['power_error'], '.1e')}, toe "
                      f"{_f(nf['toe_error'], '.2f')} deg, shoulder {_f(nf['shoulder_error'], '.2f')} deg.", ""]
        hdr = (["integrator", "precision", "steps/t_c", "dt [us]", "cpu [s]", "wall [s]"] + [c[0] for c in cols]
               + ["status"])
        lines += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
        for r in b["cases"]:
            st = "reference" if r.get("is_reference") else r["status"]
            cells = [r["integrator"], r["precision"], f"{r['steps_per_contact']:g}", _f(1e6 * r["dt_s"], ".2f"),
                     _f(r["cpu_s"], ".3g"), _f(r["wall_s"], ".3g")]
            cells += ["" if r["status"] != "ok" else _cell(r, k, spec) for _, k, spec in cols]
            lines.append("| " + " | ".join(cells + [st]) + " |")
        bad = [r for r in b["cases"] if r["status"] != "ok"]
        if bad:
            lines += [""] + [f"- unstable {r['integrator']} {r['precision']} t_c/{r['steps_per_contact']:g}: "
                             f"{r['message']}" for r in bad]
        lines.append("")
    d = report["default"]
    if "mill.power_error" in d:
        lines += ["## Default (verlet, float32, t_c/40)", "",
                  f"Mill power error {_f(d['mill.power_error'], '.2e')} (noise of the difference "
                  f"{_f(d.get('mill.power_error_noise'), '.1e')}), energy bookkeeping "
                  f"{_f(d.get('mill.energy_closure_error'), '.1e')}, at {_f(d['mill.cpu_s'], '.1f')} s CPU "
                  f"({_f(d['mill.wall_s'], '.1f')} s wall) a run.", ""]
    return "\n".join(lines)


STYLE = {("verlet", "float64"): ("C0", "-", "o"), ("verlet", "float32"): ("C0", "--", "s"),
         ("symplectic_euler", "float64"): ("C3", "-", "o"), ("symplectic_euler", "float32"): ("C3", "--", "s")}


def plot(report, path) -> None:
    """One panel per quantity: error against wall time, log-log, one line per (integrator,
    precision), points labelled with the steps per contact; the mill panels shade the noise floor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    qs = report["quantities"]
    clock = report["settings"].get("clock", "cpu")
    ncol = len(qs) if len(qs) <= 3 else (3 if len(qs) <= 6 else (4 if len(qs) <= 8 else 5))
    nrow = int(math.ceil(len(qs) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.6 * nrow), squeeze=False)
    for ax, q in zip(axes.flat, qs):
        b = report["benchmarks"][q["benchmark"]]
        ys_all, unstable = [], []
        for key, (color, ls, mk) in STYLE.items():
            rows = [r for r in b["cases"] if (r["integrator"], r["precision"]) == key]
            good = sorted((r for r in rows if r["status"] == "ok" and q["key"] in r and not r.get("is_reference")),
                          key=lambda r: r["steps_per_contact"])
            unstable += [f"{key[0][:4]}/{key[1][-2:]} t_c/{r['steps_per_contact']:g}" for r in rows
                         if r["status"] != "ok"]
            if not good:
                continue
            xs = [max(r[clock + "_s"], 1e-6) for r in good]
            ys = [max(r[q["key"]], TINY) for r in good]
            ys_all += ys
            ax.plot(xs, ys, ls=ls, marker=mk, color=color, ms=4, lw=1.2, label=f"{key[0]}, {key[1]}")
            for x, y, r in zip(xs, ys, good):
                ax.annotate(f"{r['steps_per_contact']:g}", (x, y), textcoords="offset points", xytext=(3, 3),
                            fontsize=6, color=color)
        ax.set_xscale("log")
        ax.set_yscale("log")
        floor = b.get("noise_floor", {}).get(q["key"]) if q["benchmark"] == "mill" else None
        if floor is not None and math.isfinite(floor) and floor > 0:
            lo = min(ys_all + [floor]) / 3.0
            hi = max(ys_all + [floor]) * 3.0
            ax.axhspan(lo, floor, color="0.6", alpha=0.3, lw=0, label="noise floor")
            ax.set_ylim(lo, hi)
        ax.set_title(q["label"], fontsize=9)
        ax.set_xlabel("CPU time [s] (one core)" if clock == "cpu" else "wall time [s]", fontsize=8)
        ax.set_ylabel(f"error: {q['definition']}" + (f" [{q['unit']}]" if q["unit"] != "1" else ""), fontsize=7)
        ax.tick_params(labelsize=6, which="both")
        if q["benchmark"] == "incline_roll":
            ax.text(0.98, 0.98, "floor: the soft contact rolls on r - overlap", transform=ax.transAxes,
                    fontsize=6, ha="right", va="top", color="0.3")
        ax.grid(True, which="major", alpha=0.3)
        if unstable:
            ax.text(0.02, 0.02, "unstable: " + ", ".join(unstable), transform=ax.transAxes, fontsize=5.5,
                    color="0.3", va="bottom", wrap=True)
    for ax in list(axes.flat)[len(qs):]:
        ax.set_visible(False)
    h, lab = axes.flat[len(qs) - 1].get_legend_handles_labels()
    h0, lab0 = axes.flat[0].get_legend_handles_labels()
    handles = dict(zip(lab0, h0)) | dict(zip(lab, h))
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    what = "CPU time (one core)" if clock == "cpu" else "wall time"
    fig.suptitle(f"warpmill accuracy: error against {what} (point labels: steps per contact N, dt = t_c/N)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    fig.savefig(path, dpi=130)
    plt.close(fig)
