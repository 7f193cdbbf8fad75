"""Command line: ``warpmill run [scene.toml] [--set key=value ...] [--out run.h5] [--json]``.

``run`` with no scene file runs the embedded reference mill (0.4 m, 12 lifters of
45 deg, 30 mm balls, J = 30 %, 75 % of critical, Table-1 materials, 2D).

Options of ``run``: ``--set section.key=value`` (repeatable; the value is TOML,
a bare word is a string, ``none`` unsets an optional field), ``--out run.h5``
(HDF5 run file; an existing file is refused unless ``--overwrite``; ``run.xmf`` and
``run.xmf.h5`` for ParaView are written beside it, see ``warpmill export``),
``--json`` (summary as JSON on stdout; everything else goes to stderr),
``--device cpu|cuda|cuda:N`` (overrides run.device), ``--no-progress``.

JSON summary keys (``--json``): n_balls, n_worlds, dimension, device, precision,
threads, dt_s, steps, sim_time_s, wall_time_s, particle_steps_per_s,
neighbor_rebuilds, liner_slot_overflows, events, speed_rpm, percent_critical,
steady_revolutions [start, end],
slice_thickness_m, mill_length_m, and for each route R in power_torque,
power_balance, power_dissipation: R_W (whole mill length), R_W_stderr, R_W_per_m;
plus out (the HDF5 path or null).  ``events`` counts the collision events recorded
(0 unless run.events is true).  A value that is not finite (e.g. a standard
error from fewer than two steady revolutions) is written as null; the HDF5
/summary keeps it as NaN.

Exit status: 0 done; 2 a user error (bad scene field or file, bad option, --out
exists, no such device), with a one-line message on stderr and no file touched;
130 interrupted (Ctrl-C / SIGINT): the --out file is closed with status
"interrupted" and keeps the series and frames written so far.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys

import numpy as np

from .guards import InstabilityError
from .io import json_safe
from .cli_common import (ProgressBar, SceneError, UserError, check_device, load_scene, print_error, quiet_warp,
                         refuse_directory)

ROUTES = (("power_torque", "torque route"), ("power_balance", "balance route"),
          ("power_dissipation", "dissipation route"))

SUMMARY_KEYS = (
    "n_balls", "n_worlds", "dimension", "device", "precision", "threads", "dt_s", "steps", "sim_time_s",
    "wall_time_s", "particle_steps_per_s", "neighbor_rebuilds", "liner_slot_overflows", "events",
    "speed_rpm", "percent_critical",
    "steady_revolutions", "slice_thickness_m", "mill_length_m",
    *(f"{r}{suffix}" for r, _ in ROUTES for suffix in ("_W", "_W_stderr", "_W_per_m")),
    "out",
)
"""The keys of the JSON summary, as documented above (tests check both agree)."""


def _check_out(args) -> None:
    out = args.out
    if not out:
        return
    if os.path.isdir(out):
        raise UserError(f"--out {out}: is a directory; give a file name, e.g. --out {os.path.join(out, 'run.h5')}")
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        raise UserError(f"--out {out}: directory {parent} does not exist")
    if os.path.exists(out) and not args.overwrite:
        raise UserError(f"--out {out}: file exists; refusing to overwrite it (add --overwrite to replace it)")
    if not os.access(parent, os.W_OK) or (os.path.exists(out) and not os.access(out, os.W_OK)):
        raise UserError(f"--out {out}: not writable")


def summary_json(summary: dict) -> str:
    """The summary as strict JSON (numpy scalars as numbers, NaN/inf as null)."""
    return json.dumps(json_safe(summary), indent=2, allow_nan=False,
                      default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o))


def _fmt(x, spec=".2f"):
    return format(x, spec) if x is not None and math.isfinite(x) else "n/a"


def _print_summary(s: dict, out, file=None) -> None:
    file = file or sys.stderr
    print("", file=file)
    print("warpmill run summary", file=file)
    rows = [
        ("balls", f"{s['n_balls']} ({s['dimension']}, slice {s['slice_thickness_m'] * 1000:.1f} mm of a "
                  f"{s['mill_length_m']:.3g} m mill)"),
        ("mill speed", f"{s['speed_rpm']:.2f} rpm = {s['percent_critical']:.1f} % of critical"),
        ("steps", f"{s['steps']} of {s['dt_s'] * 1e6:.2f} us = {s['sim_time_s']:.3f} s simulated"),
        ("wall time", f"{s['wall_time_s']:.1f} s on {s['device']} ({s['threads']} thread(s), {s['precision']})"),
        ("speed", f"{s['particle_steps_per_s']:.3g} particle-steps/s"),
        ("steady state", f"revolutions {s['steady_revolutions'][0]:g}-{s['steady_revolutions'][1]:g}"),
    ]
    no_err = False
    for key, label in ROUTES:
        err = s[key + "_W_stderr"]
        no_err |= not (err is not None and math.isfinite(err))
        rows.append((f"power, {label}", f"{_fmt(s[key + '_W'])} +/- {_fmt(err)} W for the mill length "
                                        f"({_fmt(s[key + '_W_per_m'])} W/m)"))
    if out:
        rows.append(("results", out))
    w = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"  {k:<{w}}  {v}", file=file)
    if no_err:
        print("  (standard errors need at least two steady revolutions)", file=file)


@contextlib.contextmanager
def _stdout_to_stderr(enabled: bool):
    """Send everything written to stdout (also by native code) to stderr, so that stdout
    carries only the JSON summary."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _static_arrays(m) -> dict:
    polys = [np.asarray(p, dtype=float) for g in m.liners for p in getattr(g, "polygons", [])]
    return {
        "radii": m.radius, "masses": m.mass, "inertia": m.inertia, "ball_world": m.ball_world,
        "liner_vertices": np.concatenate(polys) if polys else np.zeros((0, 2)),
        "liner_counts": np.array([len(p) for p in polys], dtype=np.int64),
    }


def _make_writer(args, scene, sim, series_names):
    from .io import RUN_FLUSH_SECONDS, RunWriter

    m = sim.model
    try:
        return RunWriter(args.out, scene.to_toml(), scene.to_dict(), _static_arrays(m), m.n_worlds,
                       series_names=series_names, overwrite=args.overwrite, flush_seconds=RUN_FLUSH_SECONDS)
    except FileExistsError:
        raise UserError(f"--out {args.out}: file exists; refusing to overwrite it (add --overwrite to replace it)")
    except OSError as e:
        raise UserError(f"--out {args.out}: cannot create the HDF5 file: {e}") from None


def _paraview_beside(args, check: bool = False) -> str | None:
    """run.xmf (+ run.xmf.h5) beside --out for ParaView (warpmill/export.py). ``check``: refuse
    existing ones as --out itself is; else write them, reporting a failure (the run file stays)."""
    from .export import ExportError, check_free, write_xdmf, xdmf_paths

    try:
        if check:
            return check_free(xdmf_paths(args.out), args.overwrite, f"--out {args.out}: ParaView file")
        return write_xdmf(args.out, overwrite=True)[0]
    except (ExportError, OSError) as e:
        if check:
            raise UserError(str(e)) from None
        print(f"warpmill: no ParaView file written beside {args.out}: {e}", file=sys.stderr)


def cmd_run(args) -> int:
    scene = load_scene(args.scene, args.set, args.device)
    _check_out(args)
    if args.out:
        _paraview_beside(args, check=True)
    quiet_warp()
    with _stdout_to_stderr(args.json):
        check_device(scene)
        from .engine import Simulation
        from .run import SERIES, run

        sim = Simulation(scene)
        writer = _make_writer(args, scene, sim, SERIES) if args.out else None
        bar = None if args.no_progress else ProgressBar("warpmill run")
        try:
            res = run(scene, writer=writer, progress=bar, sim=sim)
        except BaseException as e:
            if bar is not None:
                bar.close()
                bar = None
            kept = ""
            status = "unstable" if isinstance(e, InstabilityError) else "interrupted"
            if writer is not None:
                writer.close(status=status)
                xmf = _paraview_beside(args) if writer.n_frames else None
                kept = (f"; {args.out} closed with status '{status}' "
                        f"({writer.n_series} samples, {writer.n_frames} frames kept"
                        + (f"; ParaView: {xmf})" if xmf else ")"))
            if isinstance(e, KeyboardInterrupt):
                print(f"\nwarpmill: interrupted{kept}", file=sys.stderr)
                return 130
            if isinstance(e, InstabilityError):
                print(f"warpmill: stopped, unstable: {e}{kept}", file=sys.stderr)
                return 3
            if kept:
                print(f"warpmill: the run failed{kept}", file=sys.stderr)
            raise
        finally:
            if bar is not None:
                bar.close()
        summary = dict(res.summary, out=args.out)
        xmf = None
        if writer is not None:
            writer.write_summary(summary)
            writer.close()
            xmf = _paraview_beside(args)
    if args.json:
        sys.stdout.write(summary_json(summary) + "\n")
        sys.stdout.flush()
    _print_summary(json_safe(summary), f"{args.out} (ParaView: {xmf})" if args.out and xmf else args.out)
    return 0


def cmd_export(args) -> int:
    """``warpmill export run.h5 --xdmf | --vtk DIR``: files for ParaView (warpmill/export.py)."""
    from .export import ExportError, export_run

    try:
        for path in export_run(args.run, xdmf=args.xdmf, vtk_dir=args.vtk, overwrite=args.overwrite):
            print(f"warpmill: wrote {path}", file=sys.stderr)
    except ExportError as e:
        raise UserError(str(e)) from None
    return 0


def _add_export_parser(sub) -> None:
    e = sub.add_parser("export", help="write a run for ParaView: XDMF (run.xmf) or VTK files",
                       description="--xdmf: run.xmf beside the run file (and run.xmf.h5, its derived data); "
                                   "ParaView opens it as time series of the balls (radius, velocity, speed, "
                                   "spin, world) and of the turning liner. --vtk DIR: a .vtu per frame for the "
                                   "balls and one for the liner, and DIR/<run>.pvd, the series. The run file is "
                                   "only read (also a killed or running run's).",
                       epilog="exit status: 0 done, 2 user error (no such run file, outputs exist)")
    e.add_argument("run", help="run file (HDF5, from warpmill run --out)")
    e.add_argument("--xdmf", action="store_true", help="write run.xmf and run.xmf.h5 beside the run file")
    e.add_argument("--vtk", metavar="DIR", help="write VTK XML files into DIR (new or empty)")
    e.add_argument("--overwrite", action="store_true", help="replace existing output files")
    e.set_defaults(func=cmd_export)


def cmd_sweep(args) -> int:
    """``warpmill sweep [scene.toml | sweep.toml] --grid KEY=VALUES ... [--seeds K]``: run a grid
    of scenes on Dask (see warpmill.sweep), one HDF5 file per run under ``--outdir``/runs and
    an index ``--outdir``/index.csv.  Exit status: 0 all runs complete, 1 some runs failed
    (listed in the summary and the index), 2 user error (nothing written), 130 interrupted
    (finished runs are kept; run the same command again to resume)."""
    from . import sweep

    base, grid, opts, scene_file = None, {}, {}, None
    if args.file:
        refuse_directory(args.file, "a scene or sweep file")
        if sweep.is_sweep_file(args.file):
            base, grid, opts = sweep.load_sweep_file(args.file)
        else:
            scene_file = args.file
    base = load_scene(scene_file, args.set, args.device, base=base)
    for item in args.grid:
        key, values = sweep.parse_grid_arg(item)
        grid[key] = values
    seeds = args.seeds if args.seeds is not None else opts.get("seeds")
    batch = args.batch if args.batch is not None else opts.get("batch", 16)
    retries = args.retries if args.retries is not None else opts.get("retries", 2)
    for name, v, lo in (("--batch", batch, 1), ("--retries", retries, 0), ("--workers", args.workers, 1)):
        if v is not None and v < lo:
            raise UserError(f"{name} {v}: must be an integer >= {lo}")
    scenes = sweep.expand_grid(base, grid, seeds)
    keys = [k for k in grid if k != "run.seed"]
    if args.dry_run:
        points = sweep.prepare(scenes, args.outdir)
        todo = [p for p in points if not sweep.is_complete(p.path)]
        n_workers = args.workers or os.cpu_count() or 1
        batches = sweep.plan_batches(todo, batch, n_workers)
        print(sweep.format_grid(points, keys, batches))
        print(f"\n{len(points)} runs: {len(points) - len(todo)} already complete, {len(todo)} to run in "
              f"{len(batches)} batch(es) (at most {batch} worlds, {n_workers} workers); dry run, nothing written")
        return 0
    try:
        res = sweep.run_sweep(scenes, args.outdir, scheduler=args.scheduler, workers=args.workers, batch=batch,
                              retries=retries, progress=not args.no_progress, keys=keys)
    except sweep.SweepError as e:
        raise UserError(str(e)) from None
    except KeyboardInterrupt:
        print(f"\nwarpmill: interrupted; the finished runs are kept in {args.outdir} "
              "(run the same command again to resume)", file=sys.stderr)
        return 130
    print(sweep.format_summary(res), file=sys.stderr)
    return 1 if res.failed else 0


def _add_sweep_parser(sub) -> None:
    s = sub.add_parser(
        "sweep", help="run a grid of scenes on Dask (local cluster or --scheduler)",
        description="Run a grid of scenes: the base scene (a scene file, or the reference mill) times the "
                    "--grid axes times --seeds, on a Dask LocalCluster or an existing cluster. Each run gets "
                    "<outdir>/runs/<id>.h5 (id = hash of its scene) and a row of <outdir>/index.csv; running "
                    "the same sweep again skips the finished runs and retries the rest.",
        epilog="examples: warpmill sweep --grid mill.speed_percent_critical=10:100:10 --grid liner.profile=45,75,90 "
               "--seeds 3 --outdir speeds;  warpmill sweep study.toml --dry-run.  "
               "exit status: 0 all complete, 1 some runs failed, 2 user error, 130 interrupted")
    s.add_argument("file", nargs="?", help="scene TOML (the base scene) or sweep TOML ([base] and [grid] tables)")
    s.add_argument("--grid", action="append", default=[], metavar="KEY=VALUES",
                   help="an axis: start:stop:step (inclusive) or a comma list, e.g. "
                        "mill.speed_percent_critical=10:100:10, liner.profile=45,75,90 (repeatable)")
    s.add_argument("--seeds", type=int, metavar="K", help="K seeds per grid point: run.seed = 0..K-1")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field of the base scene (repeatable)")
    s.add_argument("--device", help="cpu, cuda or cuda:N (run.device of the base scene; cuda: one worker per GPU)")
    s.add_argument("--outdir", default="sweep", help="output folder (default: sweep)")
    s.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="use this Dask scheduler (default: a LocalCluster)")
    s.add_argument("--workers", type=int, help="LocalCluster worker processes (default: the number of cores; "
                                               "one per GPU for cuda)")
    s.add_argument("--batch", type=int, help="most worlds run together as one batch (default 16)")
    s.add_argument("--retries", type=int, help="extra attempts of a failed run (default 2)")
    s.add_argument("--dry-run", action="store_true", help="list the grid and the batches, run nothing")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sweep)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="warpmill", description="DEM engine for tumbling ball mills")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="run one mill (default: the embedded reference mill)",
                       description="Run one mill and print a summary (the reference mill without a scene file).",
                       epilog="exit status: 0 done, 2 user error (bad scene/option, --out exists), "
                              "3 stopped unstable (a guard tripped), 130 interrupted")
    r.add_argument("scene", nargs="?", help="scene TOML file (default: the reference mill)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene field, e.g. --set mill.speed_percent_critical=80 (repeatable)")
    r.add_argument("--out", metavar="RUN.h5", help="HDF5 results file (refused if it exists, see --overwrite)")
    r.add_argument("--overwrite", action="store_true", help="replace an existing --out file (and its run.xmf)")
    r.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    r.add_argument("--device", help="cpu, cuda or cuda:N (overrides run.device)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    _add_sweep_parser(sub)
    from .viewer.commands import add_parsers as add_view_render_parsers  # warpmill/viewer/commands.py

    add_view_render_parsers(sub)
    _add_export_parser(sub)
    from .cli_tools import add_accuracy_parser, add_bench_parser, add_report_parser

    add_report_parser(sub)
    add_bench_parser(sub)
    add_accuracy_parser(sub)
    return p


_WARP_COMMANDS = ("run", "sweep", "view", "render", "bench", "accuracy", "report")
"""Commands that may start Warp: it is initialised first, quietly (no CUDA-driver warning on a CPU)."""


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command in _WARP_COMMANDS:
            quiet_warp()
        return args.func(args)
    except (SceneError, UserError) as e:
        return print_error(e)
    except KeyboardInterrupt:
        print("warpmill: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
