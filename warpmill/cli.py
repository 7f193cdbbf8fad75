"""Command line: ``warpmill run [scene.toml] [--set key=value ...] [--out run.h5] [--json]``.

``run`` with no scene file runs the embedded reference mill (0.4 m, 12 lifters of
45 deg, 30 mm balls, J = 30 %, 75 % of critical, Table-1 materials, 2D).

JSON summary keys (``--json``): n_balls, n_worlds, dimension, device, precision,
threads, dt_s, steps, sim_time_s, wall_time_s, particle_steps_per_s,
neighbor_rebuilds, speed_rpm, percent_critical, steady_revolutions [start, end],
slice_thickness_m, mill_length_m, and for each route R in power_torque,
power_balance, power_dissipation: R_W (whole mill length), R_W_stderr, R_W_per_m;
plus out (the HDF5 path or null).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .scene import Scene, SceneError, default_scene


def _load_scene(args) -> Scene:
    scene = Scene.from_toml(args.scene) if args.scene else default_scene()
    if args.set:
        scene = scene.with_overrides(args.set)
    if getattr(args, "device", None):
        scene = scene.with_overrides([f'run.device="{args.device}"'])
    scene.validate()
    return scene


def _print_summary(s: dict, out) -> None:
    print("", file=sys.stderr)
    print("warpmill run summary", file=sys.stderr)
    rows = [
        ("balls", f"{s['n_balls']} ({s['dimension']}, slice {s['slice_thickness_m'] * 1000:.1f} mm of a "
                  f"{s['mill_length_m']:.3g} m mill)"),
        ("mill speed", f"{s['speed_rpm']:.2f} rpm = {s['percent_critical']:.1f} % of critical"),
        ("steps", f"{s['steps']} of {s['dt_s'] * 1e6:.2f} us = {s['sim_time_s']:.3f} s simulated"),
        ("wall time", f"{s['wall_time_s']:.1f} s on {s['device']} ({s['threads']} thread(s), {s['precision']})"),
        ("speed", f"{s['particle_steps_per_s']:.3g} particle-steps/s"),
        ("steady state", f"revolutions {s['steady_revolutions'][0]:g}-{s['steady_revolutions'][1]:g}"),
    ]
    for key, label in (("power_torque", "power, torque route"), ("power_balance", "power, balance route"),
                       ("power_dissipation", "power, dissipation route")):
        rows.append((label, f"{s[key + '_W']:.2f} +/- {s[key + '_W_stderr']:.2f} W for the mill length "
                            f"({s[key + '_W_per_m']:.2f} W/m)"))
    if out:
        rows.append(("results", out))
    w = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"  {k:<{w}}  {v}", file=sys.stderr)


def cmd_run(args) -> int:
    from .engine import Simulation
    from .run import SERIES, run

    scene = _load_scene(args)
    writer = None
    if args.out:
        import os

        if os.path.exists(args.out) and not args.overwrite:
            raise SceneError(f"--out {args.out}: file exists (use --overwrite to replace it)")
    sim = Simulation(scene)
    if args.out:
        from .io import RunWriter

        m = sim.model
        static = {
            "radii": m.radius, "masses": m.mass, "inertia": m.inertia, "ball_world": m.ball_world,
            "liner_vertices": np.concatenate([p for g in m.liners for p in g.polygons])
            if any(g.polygons for g in m.liners) else np.zeros((0, 2)),
            "liner_counts": np.array([len(p) for g in m.liners for p in g.polygons]),
        }
        writer = RunWriter(args.out, scene.to_toml(), scene.to_dict(), static, m.n_worlds,
                           series_names=SERIES, overwrite=args.overwrite)
    bar = None
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=1, unit="step", unit_scale=True, desc="warpmill run", file=sys.stderr)

        def progress(done, total):
            if bar.total != total:
                bar.total = total
            bar.n = done
            bar.refresh()

    try:
        res = run(scene, writer=writer, progress=progress, sim=sim)
    except BaseException:
        if writer is not None:
            writer.close(status="interrupted")
        raise
    finally:
        if bar is not None:
            bar.close()
    summary = dict(res.summary, out=args.out)
    if writer is not None:
        writer.write_summary(summary)
        writer.close()
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=float)
        print()
    _print_summary(summary, args.out)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="warpmill", description="DEM engine for tumbling ball mills")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run one mill (default: the embedded reference mill)")
    r.add_argument("scene", nargs="?", help="scene TOML file (default: the reference mill)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene field, e.g. --set mill.speed_percent_critical=80")
    r.add_argument("--out", help="HDF5 results file")
    r.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    r.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    r.add_argument("--device", help="cpu or cuda:0 (overrides run.device)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except SceneError as e:
        print(f"warpmill: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("warpmill: interrupted; results written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
