"""``warpmill bench``, ``warpmill accuracy`` and ``warpmill report`` (parsers and bodies;
warpmill/cli.py registers them): kernel speed on this machine (warpmill/bench.py), error against
run time (warpmill/accuracy.py) and the study's figures (warpmill/report)."""

from __future__ import annotations

import json
import sys

from .cli_common import SceneError, print_error


def add_bench_parser(sub) -> None:
    b = sub.add_parser("bench", help="measure engine speed on a settled, turning charge",
                       description="Time the engine on settled charges of turning mills (2d/slab/3d, 10-30 mm "
                                   "balls, mills of 1e3-1e6 balls, batches of worlds), on 1 and 2 CPU threads or the "
                                   "GPU, per phase, and what each physics feature costs. Settled charges are cached "
                                   "in ~/.cache/warpmill/bench (WARPMILL_BENCH_CACHE).")
    b.add_argument("--device", default="cpu", help="cpu or cuda:N")
    b.add_argument("--steps", type=int, default=2000, help="timed steps per case (default 2000)")
    b.add_argument("--big", action="store_true", help="add the GPU sizes (1e5 and 1e6 balls, 4096 worlds)")
    b.add_argument("--groups", nargs="+", choices=["dims", "sizes", "batch", "precision", "terms", "features"],
                   help="only these groups of cases (default: all)")
    b.add_argument("--threads", nargs="+", type=int, choices=[1, 2], help="CPU threads to time (default: 1 2)")
    b.add_argument("--pair-list", choices=["half", "full", "lanes"],
                   help="the engine's ball-ball list (default: half on the CPU, full on a GPU)")
    b.add_argument("--device-loop", action="store_true", default=None,
                   help="the device repeats steps until a flag (one thread)")
    b.add_argument("--list-layout", choices=["rows", "columns"],
                   help="list rows and liner slots stored row by row (default) or column by column")
    b.add_argument("--turn", type=float, metavar="REV",
                   help="revolutions each settled charge turns before it is timed (default 0.25; 2 for a steady "
                        "state), in (0, 20]")
    b.add_argument("--json", "--out", dest="json", metavar="FILE", help="also write the results as JSON")
    b.add_argument("--plot", metavar="FILE.png", help="also draw particle-steps/s against balls")
    b.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    import shlex

    from .bench import plot_bench, run_bench

    if args.steps < 10:
        return print_error("--steps must be >= 10")
    if args.turn is not None:
        from .bench import check_turn

        try:
            check_turn(args.turn, "--turn")
        except ValueError as e:
            return print_error(str(e))
    engine = {"pair_list": args.pair_list, "device_loop": args.device_loop, "list_layout": args.list_layout}
    one = [f for f, on in (("--device-loop", args.device_loop), ("--pair-list lanes", args.pair_list == "lanes"))
           if on]
    if one and args.threads and 2 in args.threads:
        return print_error(f"{one[0]} runs on one thread: --threads 1")
    threads = args.threads or ([1] if one else None)
    res = run_bench(args.device, args.steps, args.big, groups=args.groups, threads=threads, engine=engine,
                    log=lambda s: print(s, flush=True), turn=args.turn)
    res["command"] = " ".join(shlex.quote(a) for a in sys.argv)
    m = res["machine"]
    print(f"machine: {m.get('cpu_model', m['processor'])}, {m['cpus']} cpus, device {res['device']}, "
          f"warp {m['warp']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    if args.plot:
        plot_bench(res, args.plot)
    return 0


# ----------------------------------------------------------------------------- warpmill accuracy
def _float_list(text):
    import argparse

    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a comma list of numbers") from None
    if not vals or any(not v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: need numbers > 0")
    return vals


def _choice_list(options):
    import argparse

    def parse(text):
        vals = [x.strip() for x in text.split(",") if x.strip()]
        bad = [v for v in vals if v not in options]
        if not vals or bad:
            raise argparse.ArgumentTypeError(f"{text!r}: each must be one of {', '.join(options)}")
        return vals
    return parse


def add_accuracy_parser(sub) -> None:
    import argparse

    from .accuracy import INTEGRATORS, PRECISIONS

    a = sub.add_parser(
        "accuracy", help="error against run time, per time step, precision and integrator",
        description="A work-precision report: head-on restitution and contact time, energy with e = 1, "
                    "rolling and sliding on an incline (against analytic values) and the reference mill's "
                    "power, energy bookkeeping, toe and shoulder (against a float64 run at the finest step, "
                    "with the noise floor), for each time step t_c/N, precision and integrator. Writes "
                    "DIR/accuracy.json, DIR/accuracy.md (tables) and DIR/accuracy.png (error against time).",
        epilog="a step above t_c/10 (N < 10) runs with time.force_dt, watched by the guards; one that blows "
               "up is listed as 'unstable'. exit status: 0 done, 2 bad option")
    a.add_argument("-o", "--out", default="accuracy", metavar="DIR", help="output folder (default: accuracy)")
    a.add_argument("--quick", action="store_true",
                   help="short cases: steps 5,10,20,40; mill 3 revolutions (steady 1-3), steps 10,20,40, "
                        "reference t_c/80, 1 seed")
    a.add_argument("--steps-per-contact", type=_float_list, metavar="N,N,...",
                   help="time steps t_c/N (default 5,10,20,40,80,200; --quick 5,10,20,40)")
    a.add_argument("--precisions", type=_choice_list(PRECISIONS), default=list(PRECISIONS),
                   metavar="P,P", help="float32,float64 (default both)")
    a.add_argument("--integrators", type=_choice_list(INTEGRATORS), default=list(INTEGRATORS),
                   metavar="I,I", help="verlet,symplectic_euler (default both)")
    a.add_argument("--mill", action=argparse.BooleanOptionalAction, default=True,
                   help="run the reference-mill cases (the expensive part; default on)")
    a.add_argument("--seeds", type=int, help="mill seeds per case (default 3; --quick 1)")
    a.add_argument("--reference-steps", type=float, metavar="N",
                   help="the mill reference step t_c/N, verlet float64 (default the finest: 200; --quick 80)")
    a.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                   help="cost axis of the plot: process CPU time (default; not inflated by other work on "
                        "the machine) or wall time; both are in the tables")
    a.set_defaults(func=cmd_accuracy)


def cmd_accuracy(args) -> int:
    from .accuracy import command_line, run_accuracy

    if args.seeds is not None and args.seeds < 1:
        return print_error("--seeds must be >= 1")
    if args.reference_steps is not None and not args.reference_steps >= 10:
        return print_error("--reference-steps must be >= 10")
    rep = run_accuracy(args.out, quick=args.quick, steps=args.steps_per_contact, precisions=args.precisions,
                       integrators=args.integrators, mill=args.mill, seeds=args.seeds,
                       reference_steps=args.reference_steps, clock=args.clock, command=command_line(),
                       log=lambda s: print(s, file=sys.stderr, flush=True))
    d = rep["default"]
    print(f"warpmill accuracy: {rep['total_wall_s']:.0f} s; wrote {args.out}/accuracy.json, accuracy.md, "
          f"accuracy.png", file=sys.stderr)
    if "mill.power_error" in d:
        print(f"default (verlet, float32, t_c/40): mill power error {d['mill.power_error']:.2e} "
              f"(noise {d.get('mill.power_error_noise', float('nan')):.1e}), {d['mill.cpu_s']:.1f} s CPU a run",
              file=sys.stderr)
    return 0


def add_report_parser(sub) -> None:
    r = sub.add_parser(
        "report", help="the study's figures and a Markdown report from a sweep (or run the reference study)",
        description="Read SWEEP_DIR/index.csv and runs/*.h5 (a `warpmill sweep` folder) and write PNG figures, "
                    "report.md and results.csv into --out: DEM frames, paths and PDPs of 30 mm balls (Figure 2), "
                    "the PDP grid at 75 %% critical (Table 2), power against speed (Figure 3), toe and shoulder "
                    "(Figure 6), dynamic angle of repose (Table 3), impact and dissipated energy spectra of 20 and "
                    "30 mm balls (Figure 7), and 2d/slab/3d power against the torque-arm estimate. Figures whose runs are "
                    "missing are drawn with what there is, or skipped, with a note naming the missing grid points. "
                    "With --run-study the reference sweep is run first (into SWEEP_DIR, default OUT/sweep; a "
                    "second call resumes it).",
        epilog="examples: warpmill report speeds -o speeds-report;  warpmill report --run-study --quick -o quick.  "
               "exit status: 0 report written, 1 written but some study runs failed, 2 user error, 130 interrupted")
    r.add_argument("sweep_dir", nargs="?", metavar="SWEEP_DIR", help="sweep folder (index.csv, runs/)")
    r.add_argument("-o", "--out", default="report", metavar="REPORT_DIR", help="output folder (default: report)")
    r.add_argument("--run-study", action="store_true", help="run the reference study's sweep first (see --quick)")
    r.add_argument("--quick", action="store_true",
                   help="with --run-study: a small version (5 speeds, 20/30 mm balls, 2 revolutions) that runs in "
                        "minutes on a laptop; a smoke test of every output, not the study's values")
    r.add_argument("--seeds", type=int, metavar="K", help="with --run-study: K seeds per grid point (error bars)")
    r.add_argument("--workers", type=int, help="with --run-study: Dask worker processes (default: the cores)")
    r.add_argument("--device", help="with --run-study: cpu, cuda or cuda:N (cuda: one worker per GPU)")
    r.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="with --run-study: an existing Dask scheduler")
    r.add_argument("--jobs", type=int, help="processes for the per-run analysis (default: the cores, at most 8)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    import os

    from .report import ReportError, make_report, run_study

    def log(s):
        print(s, file=sys.stderr, flush=True)

    study_only = [n for n, v in (("--quick", args.quick), ("--seeds", args.seeds), ("--workers", args.workers),
                                 ("--device", args.device), ("--scheduler", args.scheduler)) if v]
    if not args.run_study and study_only:
        return print_error(f"{', '.join(study_only)}: only with --run-study")
    if not args.run_study and not args.sweep_dir:
        return print_error("give a sweep folder (SWEEP_DIR), or --run-study to run the reference study")
    for name, v in (("--seeds", args.seeds), ("--workers", args.workers), ("--jobs", args.jobs)):
        if v is not None and v < 1:
            return print_error(f"{name} {v}: must be an integer >= 1")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        return print_error(f"--out {args.out}: exists and is not a folder")
    try:
        if args.run_study:
            from .sweep import SweepError

            try:
                res = run_study(args.out, quick=args.quick, sweep_dir=args.sweep_dir, workers=args.workers,
                                device=args.device, seeds=args.seeds, scheduler=args.scheduler,
                                progress=not args.no_progress, log=log)
            except SweepError as e:
                return print_error(str(e))
        else:
            res = make_report(args.sweep_dir, args.out, log=log, jobs=args.jobs)
    except (ReportError, SceneError) as e:
        return print_error(str(e))
    except KeyboardInterrupt:
        print("\nwarpmill: interrupted" + ("; the finished study runs are kept (run the same command again to "
                                          "resume)" if args.run_study else ""), file=sys.stderr)
        return 130
    print(f"report: {res['report']}")
    print(f"figures: {len(res['figures'])} in {os.path.dirname(res['report'])}; runs used: {res['runs']}; "
          f"written in {res['wall_time_s']:.1f} s")
    for s in res["skipped"]:
        print(f"  skipped or incomplete: {s}")
    sweep = res.get("sweep")
    if sweep is not None:
        print(f"study sweep: {sweep.done} run, {sweep.skipped} already complete, {sweep.failed} failed, "
              f"{sweep.wall_time_s:.0f} s")
        if sweep.failed:
            return 1
    return 0
