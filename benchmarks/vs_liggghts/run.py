"""warpmill against LIGGGHTS on the same mill, the same contact law, the same cores.

    .venv/bin/python benchmarks/vs_liggghts/run.py [--quick] [--out results.json]
        [--cases headline,reference,3d,3d20,3d30,slab20] [--ranks 1,2] [--threads 1,2] [--steps-per-contact 40]
        [--reference-steady] [--arc-deg 0.5] [--workdir DIR] [--no-install]

Installs Debian's ``liggghts`` package when it is absent (apt-get, nothing else is downloaded),
then runs each case in LIGGGHTS (1 and 2 MPI ranks) and in warpmill (1 and 2 threads), one run
after the other, and prints a table of particle-steps per second (whole run = settle + rotation,
and the rotating phase alone) and the power draw of the simulated slab (torque route of both,
balance route of both, warpmill's dissipation route).  See README.md beside this file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import deck  # noqa: E402
import liner_mesh  # noqa: E402
import mapping  # noqa: E402

SLAB = ["domain.dimension=slab"]
PROTOCOL = ["time.settle=0.3", "time.revolutions=0.1", "time.steady_start_rev=0"]
"""Settle 0.3 s, then 0.1 revolution; the steady window is the whole rotating part."""
STEADY = ["time.settle=0.5", "time.revolutions=5", "time.steady_start_rev=2"]
"""The study's protocol (--reference-steady): steady state over revolutions 2-5."""
QUICK = ["time.settle=0.02", "time.revolutions=0.01", "time.steady_start_rev=0"]
"""--quick: a smoke run of a few thousand steps."""

CASES = {
    "headline": {"title": "slab 0.2 m, 10 mm balls (8640), J 30 %, 45 deg lifters, 75 % critical",
                 "overrides": SLAB + ["domain.slab_thickness=0.2", "media.diameter=0.01"]},
    "reference": {"title": "slab reference: 90 mm slab, 30 mm balls (144), J 30 %, 45 deg lifters, 75 % critical",
                  "overrides": SLAB},
    "3d": {"title": "full 3D mill 0.4 m long with end walls, 10 mm balls (17280), J 30 %, 45 deg lifters, 75 % critical",
           "overrides": ["domain.dimension=3d", "media.diameter=0.01"]},
    "3d20": {"title": "full 3D mill 0.4 m long with end walls, 20 mm balls (2160), J 30 %, 45 deg lifters, 75 % critical",
             "overrides": ["domain.dimension=3d", "media.diameter=0.02"]},
    "3d30": {"title": "full 3D mill 0.4 m long with end walls, 30 mm balls (640), J 30 %, 45 deg lifters, 75 % critical",
             "overrides": ["domain.dimension=3d", "media.diameter=0.03"]},
    "slab20": {"title": "slab 0.2 m, 20 mm balls (1080), J 30 %, 45 deg lifters, 75 % critical",
               "overrides": SLAB + ["domain.slab_thickness=0.2", "media.diameter=0.02"]},
}


# ----------------------------------------------------------------------------- helpers
def load():
    return list(os.getloadavg())


def machine_info() -> dict:
    cpu = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"host": platform.node(), "cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform()}


def versions(exe: str | None) -> dict:
    out = {}
    try:
        import warp

        out["warp"] = warp.config.version
    except Exception:  # pragma: no cover
        out["warp"] = None
    try:
        from importlib.metadata import version

        import warpmill

        out["warpmill"] = version("warpmill")
        src = Path(warpmill.__file__).resolve().parent.parent
        out["warpmill_path"] = str(src)
        git = ["git", "-C", str(src)]
        head = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True)
        if head.returncode == 0:
            out["warpmill_commit"] = head.stdout.strip()
            dirty = subprocess.run(git + ["status", "--porcelain", "--", "warpmill", "kernels"],
                                   capture_output=True, text=True).stdout.split("\n")
            out["warpmill_uncommitted"] = [ln[3:] for ln in dirty if ln.strip()]
    except Exception:  # pragma: no cover
        out["warpmill"] = None
    try:
        out["liggghts_deb"] = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "liggghts"],
                                             capture_output=True, text=True).stdout.strip() or None
    except OSError:
        out["liggghts_deb"] = None
    try:
        mpi = deck.mpi_launcher()
        out["mpirun"] = subprocess.run([mpi, "--version"], capture_output=True, text=True).stdout.splitlines()[0] if mpi else None
    except (OSError, IndexError):
        out["mpirun"] = None
    return out


def scene_of(case: str, args):
    import warpmill

    over = list(CASES[case]["overrides"])
    if args.quick:
        over += QUICK
    elif case == "reference" and args.reference_steady:
        over += STEADY
    else:
        over += PROTOCOL
    over.append(f"time.steps_per_contact={args.steps_per_contact:g}")
    return warpmill.load_scene(None, over), over


def block_stderr(values: np.ndarray, rev: np.ndarray, start: float) -> float:
    """Standard error of the mean from the per-revolution means (as warpmill.run.steady_state);
    NaN with fewer than two revolutions."""
    blocks = np.floor(rev - start).astype(int)
    means = [values[blocks == b].mean() for b in np.unique(blocks)]
    return float(np.std(means, ddof=1) / math.sqrt(len(means))) if len(means) > 1 else float("nan")


def series(rev, watts) -> dict:
    """A power series for the JSON: revolutions (6 decimals) and W (5 significant digits)."""
    return {"rev": [round(float(r), 6) for r in rev], "W": [float(f"{w:.5g}") for w in watts]}


def steady_select(steps: np.ndarray, dt: float, period: float, window) -> np.ndarray:
    """Samples (rows at step counts ``steps`` after the rotation started) inside the steady window
    (revolutions (start, end]), as warpmill.run.steady_state selects them."""
    rev = steps * dt / period
    return (rev > window[0]) & (rev <= window[1] + 1e-9)


# ----------------------------------------------------------------------------- LIGGGHTS
def prepare_liggghts(scene, workdir: Path, args) -> dict:
    """Write liner.stl and balls.data (warpmill's initial positions); return the run's plan and sizes."""
    from warpmill.model import build_model
    from warpmill.plan import plan

    model = build_model(scene)
    pl = plan(scene)
    p = mapping.liggghts_params(scene)
    slab = scene.domain.dimension == "slab"
    thick = scene.slab_thickness() if slab else scene.mill.length
    workdir.mkdir(parents=True, exist_ok=True)
    tris = liner_mesh.liner_mesh(scene, thick, args.arc_deg, end_walls=not slab)
    liner_mesh.write_stl(workdir / "liner.stl", tris)
    R = scene.mill.radius
    deck.write_data(workdir / "balls.data", model.x0, p.diameter, p.density, R + deck.MARGIN, thick, periodic=slab)
    info = {"n_balls": int(len(model.x0)), "dt_s": pl.dt, "settle_steps": pl.settle_steps,
            "rotation_steps": pl.rotation_steps, "sample_every": pl.sample_every, "skin_m": model.skin,
            "triangles": int(len(tris)), "arc_deg": args.arc_deg,
            "shell_sag_m": liner_mesh.sagitta(R, args.arc_deg), "omega_rad_s": scene.omega(),
            "centre_radius_limit_m": R - 0.5 * p.diameter,
            "period_s": scene.revolution_period(), "mass_kg": float(model.mass.sum())}
    return info


def run_liggghts_case(scene, base: Path, info: dict, ranks: int, exe: str, args) -> dict:
    wd = base / f"liggghts_np{ranks}"
    wd.mkdir(parents=True, exist_ok=True)
    for f in ("liner.stl", "balls.data"):
        target = wd / f
        if target.exists() or target.is_symlink():
            target.unlink()
        target.symlink_to(base / f)
    (wd / "in.mill").write_text(deck.deck(scene, settle_steps=info["settle_steps"],
                                          rotation_steps=info["rotation_steps"], sample_every=info["sample_every"],
                                          dt=info["dt_s"], skin=info["skin_m"], ranks=ranks))
    l0 = load()
    r = deck.run_liggghts(wd, exe, ranks, yield_when_idle=not args.mpi_busy_wait)
    l1 = load()
    loops = r["loops"]
    if len(loops) != 2:
        raise RuntimeError(f"expected 2 'Loop time' lines in {wd}/log.liggghts, found {len(loops)}")
    n = info["n_balls"]
    settle, rot = loops
    steps = settle["steps"] + rot["steps"]
    loop_s = settle["time_s"] + rot["time_s"]
    omega, dt, period = info["omega_rad_s"], info["dt_s"], info["period_s"]
    window = scene.steady_window()
    tq = deck.read_ave_time(wd / "torque.txt")
    com = deck.read_ave_time(wd / "com.txt")
    sel_t = steady_select(tq[:, 0], dt, period, window)
    sel_c = steady_select(com[:, 0], dt, period, window)
    g = scene.mill.gravity
    p_torque = float(np.mean(-omega * tq[sel_t, 3]))
    p_balance = float(np.mean(omega * info["mass_kg"] * g * com[sel_c, 1]))
    err_t = block_stderr(-omega * tq[sel_t, 3], tq[sel_t, 0] * dt / period, window[0])
    err_b = block_stderr(omega * info["mass_kg"] * g * com[sel_c, 1], com[sel_c, 0] * dt / period, window[0])
    fin = deck.read_dump(wd / "final.dump")
    r_max = float(np.max(np.hypot(fin[:, 1], fin[:, 2]))) if len(fin) else float("nan")
    return {"code": "liggghts", "config": f"{ranks} MPI rank{'s' if ranks > 1 else ''}", "ranks": ranks,
            "n_balls": n, "steps": steps, "settle_steps": settle["steps"], "rotation_steps": rot["steps"],
            "loop_time_s": loop_s, "settle_time_s": settle["time_s"], "rotation_time_s": rot["time_s"],
            "process_wall_s": r["wall_s"], "mpi_yield_when_idle": ranks > 1 and not args.mpi_busy_wait,
            "particle_steps_per_s": n * steps / loop_s,
            "rotation_particle_steps_per_s": n * rot["steps"] / rot["time_s"],
            "power_torque_W": p_torque, "power_balance_W": p_balance, "power_dissipation_W": None,
            "power_torque_W_stderr": err_t, "power_balance_W_stderr": err_b,
            "n_power_samples": int(sel_t.sum()), "atoms_end": len(fin), "max_centre_radius_m": r_max,
            "power_torque_series": series(tq[:, 0] * dt / period, -omega * tq[:, 3]),
            "neighbor_rebuilds": r["neighbor_builds"],
            "load_before": l0, "load_after": l1, "workdir": str(wd)}


# ----------------------------------------------------------------------------- warpmill
def run_warpmill_case(scene, threads: int) -> dict:
    import warpmill
    from warpmill.plan import plan

    s = scene.with_overrides([f"run.threads={threads}"])
    pl = plan(s)
    # warm-up: the same kernels (compiled once, cached on disk) on a few steps, not timed
    warm = s.with_overrides([f"time.settle={3 * pl.dt:.12g}", f"time.revolutions={3 * pl.dt / s.revolution_period():.12g}",
                             "time.steady_start_rev=0"])
    warpmill.run(warm)
    marks = {}

    def progress(done, total):
        now = time.perf_counter()
        if done >= pl.settle_steps and "settled" not in marks:
            marks["settled"] = now
        marks["last"] = now

    l0 = load()
    res = warpmill.run(s, progress=progress)
    l1 = load()
    summ, st = res.summary, res.steady[0]
    rot = res.series["time"] > res.t_rotation_start + 0.5 * pl.dt  # samples of the rotating phase
    n, steps = summ["n_balls"], summ["steps"]
    compute = n * steps / summ["particle_steps_per_s"]
    rot_time = marks["last"] - marks["settled"]
    rot_steps = steps - pl.settle_steps
    return {"code": "warpmill", "config": f"{threads} thread{'s' if threads > 1 else ''}", "threads": summ["threads"],
            "n_balls": n, "steps": steps, "settle_steps": pl.settle_steps, "rotation_steps": rot_steps,
            "loop_time_s": compute, "settle_time_s": compute - rot_time, "rotation_time_s": rot_time,
            "process_wall_s": summ["wall_time_s"],
            "particle_steps_per_s": summ["particle_steps_per_s"],
            "rotation_particle_steps_per_s": n * rot_steps / rot_time if rot_time > 0 else float("nan"),
            "power_torque_W": st["power_torque"], "power_balance_W": st["power_balance"],
            "power_dissipation_W": st["power_dissipation"], "n_power_samples": st["n_samples"],
            "power_torque_W_stderr": st["power_torque_stderr"], "power_balance_W_stderr": st["power_balance_stderr"],
            "power_dissipation_W_stderr": st["power_dissipation_stderr"],
            "precision": summ["precision"], "load_before": l0, "load_after": l1,
            "neighbor_rebuilds": summ["neighbor_rebuilds"],
            "power_torque_series": series(res.series["revolution"][rot, 0], res.series["power_torque"][rot, 0])}


# ----------------------------------------------------------------------------- table
def fmt(v, spec=".3g"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def table(results: dict) -> str:
    out = []
    head = (f"{'case':<10} {'code':<9} {'config':<12} {'balls':>6} {'steps':>7} {'p-steps/s':>10} "
            f"{'rot p-st/s':>10} {'loop s':>8} {'P_torque W':>10} {'P_bal W':>8} {'P_diss W':>8} {'load':>5}")
    out.append(head)
    out.append("-" * len(head))
    for case, c in results["cases"].items():
        for r in c["runs"]:
            out.append(f"{case:<10} {r['code']:<9} {r['config']:<12} {r['n_balls']:>6} {r['steps']:>7} "
                       f"{fmt(r['particle_steps_per_s']):>10} {fmt(r['rotation_particle_steps_per_s']):>10} "
                       f"{fmt(r['loop_time_s'], '.1f'):>8} {fmt(r['power_torque_W'], '.2f'):>10} "
                       f"{fmt(r['power_balance_W'], '.2f'):>8} {fmt(r['power_dissipation_W'], '.2f'):>8} "
                       f"{fmt(r['load_before'][0], '.1f'):>5}")
        for r in c["runs"]:
            if r["code"] == "liggghts":
                out.append(f"{case:<10} check: LIGGGHTS {r['config']} ends with {r['atoms_end']} of {r['n_balls']} balls, "
                           f"largest centre radius {r['max_centre_radius_m']:.5f} m (R - r = {c['centre_radius_limit_m']:.5f} m)")
        errs = [(r["config"], r["code"], r.get("power_torque_W_stderr")) for r in c["runs"]]
        if any(e is not None and math.isfinite(e) for _, _, e in errs):
            out.append(f"{case:<10} stderr of P_torque (per-revolution means): " + ", ".join(
                f"{code} {cfg} {fmt(e, '.2f')} W" for cfg, code, e in errs))
        s = c["summary"]
        out.append(f"{case:<10} ratio warpmill best / LIGGGHTS best: whole run x{fmt(s.get('ratio_whole'))}, "
                   f"rotating phase x{fmt(s.get('ratio_rotation'))}; power (torque route) warpmill "
                   f"{fmt(s.get('power_torque_warpmill_W'), '.2f')} W, LIGGGHTS {fmt(s.get('power_torque_liggghts_W'), '.2f')} W "
                   f"(simulated slab)")
        out.append("")
    return "\n".join(out)


def summarise(runs: list[dict]) -> dict:
    def best(code, key):
        vals = [r[key] for r in runs if r["code"] == code and r.get(key) is not None and math.isfinite(r[key])]
        return max(vals) if vals else None

    def first(code, key):
        for r in runs:
            if r["code"] == code:
                return r[key]
        return None

    out = {}
    for key, name in (("particle_steps_per_s", "whole"), ("rotation_particle_steps_per_s", "rotation")):
        w, lg = best("warpmill", key), best("liggghts", key)
        out[f"warpmill_best_{name}"] = w
        out[f"liggghts_best_{name}"] = lg
        out[f"ratio_{name}"] = w / lg if w and lg else None
    out["power_torque_warpmill_W"] = first("warpmill", "power_torque_W")
    out["power_torque_liggghts_W"] = first("liggghts", "power_torque_W")
    out["power_balance_warpmill_W"] = first("warpmill", "power_balance_W")
    out["power_balance_liggghts_W"] = first("liggghts", "power_balance_W")
    return out


def dumps(results: dict) -> str:
    """JSON with an indent, but each list of numbers on one line (the power series stay compact)."""
    text = json.dumps(results, indent=1, default=float)
    return re.sub(r"\[\s*([-0-9.eE+,\sNaInfity]*?)\s*\]",
                  lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]" if m.group(1).strip() else "[]",
                  text)


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a smoke run: 0.02 s settle, 0.01 revolution")
    ap.add_argument("--out", help="write the results as JSON here")
    ap.add_argument("--cases", default="headline,reference", help="comma-separated: " + ", ".join(CASES))
    ap.add_argument("--ranks", default="1,2", help="LIGGGHTS MPI rank counts (default 1,2; empty: skip LIGGGHTS)")
    ap.add_argument("--threads", default="1,2", help="warpmill CPU threads (default 1,2; empty: skip warpmill)")
    ap.add_argument("--steps-per-contact", type=float, default=40.0,
                    help="dt = t_c / this, in both codes (default 40: warpmill's default step)")
    ap.add_argument("--reference-steady", action="store_true",
                    help="run the 30 mm reference for 0.5 s + 5 revolutions, steady over revolutions 2-5")
    ap.add_argument("--arc-deg", type=float, default=0.5, help="shell facet angle of the STL (default 0.5 deg)")
    ap.add_argument("--mpi-busy-wait", action="store_true",
                    help="let waiting MPI ranks spin (Open MPI's default) instead of mpi_yield_when_idle=1")
    ap.add_argument("--workdir", help="keep the LIGGGHTS decks and outputs here (default: a temporary folder)")
    ap.add_argument("--note", help="free text stored in the JSON (e.g. which warpmill tree was measured)")
    ap.add_argument("--no-install", action="store_true", help="do not apt-get install liggghts when it is missing")
    args = ap.parse_args(argv)

    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    for c in cases:
        if c not in CASES:
            ap.error(f"--cases: unknown case {c!r}; known: {', '.join(CASES)}")
    ranks = [int(x) for x in args.ranks.split(",") if x.strip()]
    threads = [int(x) for x in args.threads.split(",") if x.strip()]

    exe = None
    if ranks:
        exe = deck.find_binary() if args.no_install else deck.ensure_installed()
        if exe is None:
            print("vs_liggghts: liggghts is not installed (--no-install); LIGGGHTS runs skipped", file=sys.stderr)
            ranks = []
        elif any(r > 1 for r in ranks) and deck.mpi_launcher() is None:
            print("vs_liggghts: no mpirun: LIGGGHTS runs on 1 rank only", file=sys.stderr)
            ranks = [r for r in ranks if r == 1]

    tmp = None
    if args.workdir:
        base = Path(args.workdir).resolve()
    else:
        tmp = tempfile.TemporaryDirectory(prefix="vs_liggghts_")
        base = Path(tmp.name)

    results = {"command": " ".join([Path(sys.argv[0]).name] + (argv if argv is not None else sys.argv[1:])),
               "started": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine_info(), "versions": versions(exe),
               "note": args.note, "load_start": load(), "cases": {}}
    for case in cases:
        scene, over = scene_of(case, args)
        info = prepare_liggghts(scene, base / case, args)
        p = mapping.liggghts_params(scene)
        rec = {"title": CASES[case]["title"], "overrides": over, "scene_toml": scene.to_toml(), **info,
               "steady_window_rev": list(scene.steady_window()),
               "liggghts_params": {"ball_ball": vars(p.ball_ball), "ball_wall": vars(p.ball_wall),
                                   "diameter_m": p.diameter, "density": p.density, "ball_mass_kg": p.mass},
               "runs": []}
        results["cases"][case] = rec
        print(f"[{case}] {rec['title']}: {info['n_balls']} balls, dt {info['dt_s']:.4g} s, "
              f"{info['settle_steps']} + {info['rotation_steps']} steps", flush=True)
        for nr in ranks:
            print(f"[{case}] LIGGGHTS, {nr} rank(s) ...", flush=True)
            r = run_liggghts_case(scene, base / case, info, nr, exe, args)
            rec["runs"].append(r)
            print(f"[{case}]   {r['particle_steps_per_s']:.3g} particle-steps/s, {r['loop_time_s']:.1f} s, "
                  f"P_torque {r['power_torque_W']:.2f} W", flush=True)
        for nt in threads:
            print(f"[{case}] warpmill, {nt} thread(s) ...", flush=True)
            r = run_warpmill_case(scene, nt)
            rec["runs"].append(r)
            print(f"[{case}]   {r['particle_steps_per_s']:.3g} particle-steps/s, {r['loop_time_s']:.1f} s, "
                  f"P_torque {r['power_torque_W']:.2f} W", flush=True)
        rec["summary"] = summarise(rec["runs"])
    results["load_end"] = load()
    results["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    print()
    print(table(results))
    print("p-steps/s: particle-steps per second of the whole run (settle + rotation, stepping time only); "
          "rot: the rotating phase alone; powers: means over the steady window, W for the simulated slab; "
          "load: 1-min load average before the run (of this machine's cores: "
          f"{os.cpu_count()})")
    if args.out:
        Path(args.out).write_text(dumps(results) + "\n")
        print(f"wrote {args.out}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
