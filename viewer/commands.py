"""The ``warpmill view`` and ``warpmill render`` commands (parsers and bodies; warpmill/cli.py
registers them).

``warpmill view [scene.toml | run.h5] [--set KEY=VALUE ...] [--port N] [--host 127.0.0.1]``
    a browser viewer (viser) of a live simulation, or the playback of a run file (a .h5 /
    .hdf5 argument) with a timeline; it binds 127.0.0.1 unless --host names another address and
    prints the URL with the real port; Ctrl-C stops it (exit status 0).

``warpmill render [run.h5] -o run.mp4 [--scene [scene.toml]] [--size 1280x720] [--fps N] ...``
    a video of a run file, or of a run simulated first (``--scene``: that scene file, or the
    reference mill without one; ``--save-run`` keeps its run file): H.264 MP4, GIF, or numbered
    PNG frames (a .png name or a directory).

Exit status: 0 done; 2 user error (``warpmill.cli_common.UserError`` or a SceneError: bad
option, scene or file; output exists without --overwrite); 130 interrupted (render: the frames
written so far stay in the output).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

from warpmill.cli_common import ProgressBar, UserError, check_device, load_scene, quiet_warp

RUN_EXTENSIONS = (".h5", ".hdf5")


def add_parsers(sub) -> None:
    v = sub.add_parser(
        "view", help="live browser viewer of a mill (or playback of a run file)",
        description="Simulate a mill (a scene file, or the reference mill) and watch it in a browser: a "
                    "viser server streams the balls, the turning liner and the toe/shoulder/repose overlays, "
                    "with controls for speed, lifter profile, ball size, pause and reset. Given a run file "
                    "(.h5), it plays the recorded frames back with a timeline. Ctrl-C stops the server.",
        epilog="exit status: 0 stopped (Ctrl-C), 2 user error")
    v.add_argument("input", nargs="?", help="scene TOML file, or a run file (.h5) to play back "
                                            "(default: the reference mill)")
    v.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene field (repeatable)")
    v.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    v.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken; "
                                                         "0 = any free port)")
    v.add_argument("--device", help="cpu, cuda or cuda:N (overrides run.device)")
    v.add_argument("--rate", type=float, default=30.0, help="frames per second sent to the browser (default 30)")
    v.set_defaults(func=cmd_view)

    r = sub.add_parser(
        "render", help="headless video of a run (MP4, GIF or PNG frames)",
        description="Draw the frames of a run file (or of a run simulated first with --scene) as a video: "
                    "balls coloured by speed or size, shell and lifters, toe/shoulder/repose overlays and a "
                    "text panel (time, %% critical, revolutions, power); 3D runs are seen along the axis.",
        epilog="examples: warpmill render run.h5 -o run.mp4;  warpmill render --scene mill.toml -o mill.mp4 "
               "--pdp.  exit status: 0 done, 2 user error, 130 interrupted")
    r.add_argument("input", nargs="?", help="run file (.h5) to render")
    r.add_argument("-o", "--out", required=True, metavar="VIDEO",
                   help="output: .mp4 (H.264), .gif, or .png / a directory (numbered PNG frames)")
    r.add_argument("--scene", nargs="?", const="", metavar="SCENE.toml",
                   help="simulate first: this scene file, or the reference mill when no file is given")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="with --scene: override a scene field (repeatable)")
    r.add_argument("--device", help="with --scene: cpu, cuda or cuda:N")
    r.add_argument("--save-run", metavar="RUN.h5", help="with --scene: keep the simulated run file here")
    r.add_argument("--size", default="1280x720", metavar="WxH", help="frame size in pixels (default 1280x720)")
    r.add_argument("--fps", type=float, help="video frames per second (default: the run's frame rate, at most 60)")
    r.add_argument("--speed", type=float, default=1.0, help="simulated seconds per video second (default 1)")
    r.add_argument("--start", type=float, help="first simulated time to show [s]")
    r.add_argument("--end", type=float, help="last simulated time to show [s]")
    r.add_argument("--colour", "--color", dest="colour", default="speed", choices=("speed", "size"),
                   help="ball colouring (default speed)")
    r.add_argument("--pdp", action="store_true", help="add a position-density heat-map panel")
    r.add_argument("--view", default="axial", choices=("axial", "perspective"),
                   help="axial: along the mill axis (default); perspective: from the feed end into a 3D or "
                        "slab mill")
    r.add_argument("--no-overlays", action="store_true", help="no toe/shoulder/repose lines")
    r.add_argument("--overwrite", action="store_true", help="replace an existing output")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_render)


def _is_run_file(path) -> bool:
    return bool(path) and os.path.splitext(str(path))[1].lower() in RUN_EXTENSIONS


def _open_run(path):
    from .frames import FileSource

    if not os.path.isfile(path):
        raise UserError(f"{path}: run file not found")
    try:
        return FileSource(path)
    except (OSError, KeyError, ValueError) as e:
        raise UserError(f"{path}: cannot read it as a warpmill run file: {e}") from None


# ---------------------------------------------------------------------------- view
def cmd_view(args) -> int:
    if not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: must be in 0..65535")
    if not args.rate > 0:
        raise UserError(f"--rate {args.rate}: must be > 0")
    quiet_warp()
    if _is_run_file(args.input):
        if args.set:
            raise UserError("--set: a run file is played back as recorded; --set is for scenes")
        from .playback import Player

        source = Player(_open_run(args.input))
    else:
        scene = load_scene(args.input, args.set, args.device)
        check_device(scene)
        from .frames import LiveSource

        source = LiveSource(scene, publish_rate=args.rate)
    from .live import ViserViewer

    viewer = ViserViewer(source, host=args.host, port=args.port, rate=args.rate)

    def on_term(signum, frame):  # a service manager's stop: as clean as Ctrl-C
        raise KeyboardInterrupt

    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_term)
    try:
        viewer.start()
        print(f"warpmill view: open {viewer.url} in a browser (Ctrl-C stops)", file=sys.stderr, flush=True)
        viewer.wait()
    except KeyboardInterrupt:
        print("\nwarpmill view: stopping", file=sys.stderr)
    finally:
        viewer.stop()
    if getattr(source, "error", None) is not None:
        print(f"warpmill view: the simulation stopped: {source.error}", file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------------------- render
def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--size {text}: give WIDTHxHEIGHT in pixels, e.g. 1280x720") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise UserError(f"--size {text}: width and height must be in 64..8192")
    return w, h


def cmd_render(args) -> int:
    from .render import render_run, video_kind

    width, height = _size(args.size)
    try:
        kind = video_kind(args.out)
    except ValueError as e:
        raise UserError(str(e)) from None
    if kind == "mp4" and (width % 2 or height % 2):
        raise UserError(f"--size {args.size}: an MP4 (H.264) needs an even width and height")
    if args.fps is not None and not 0 < args.fps <= 240:
        raise UserError(f"--fps {args.fps}: must be in (0, 240]")
    if not args.speed > 0:
        raise UserError(f"--speed {args.speed}: must be > 0")
    if kind != "png" and os.path.exists(args.out) and not args.overwrite:
        raise UserError(f"-o {args.out}: file exists; refusing to overwrite it (add --overwrite to replace it)")
    parent = os.path.dirname(os.path.abspath(args.out.rstrip(os.sep) if kind == "png" else args.out))
    if kind != "png" and not os.path.isdir(parent):
        raise UserError(f"-o {args.out}: directory {parent} does not exist")
    if args.scene is None and not args.input:
        raise UserError("give a run file to render, or --scene [scene.toml] to simulate one first")
    if args.scene is not None and args.input:
        raise UserError("give either a run file or --scene, not both")
    if args.scene is None and (args.set or args.save_run or args.device):
        raise UserError("--set, --device and --save-run go with --scene")
    tmp = None
    run_path = args.input
    if args.scene is not None:
        from warpmill.cli import cmd_run

        run_path = args.save_run
        if run_path is None:
            tmp = tempfile.TemporaryDirectory(prefix="warpmill-render-")
            run_path = os.path.join(tmp.name, "run.h5")
        rc = cmd_run(argparse.Namespace(scene=args.scene or None, set=args.set, out=run_path,
                                        overwrite=args.overwrite or run_path != args.save_run, json=False,
                                        device=args.device, no_progress=args.no_progress))
        if rc != 0:
            return rc
    try:
        source = _open_run(run_path)
        source.pdp = args.pdp
        bar = None if args.no_progress else ProgressBar("warpmill render", unit="frame", unit_scale=False)
        progress = bar
        try:
            res = render_run(source, args.out, width=width, height=height, fps=args.fps, speed=args.speed,
                             start=args.start, end=args.end, colouring=args.colour, pdp=args.pdp,
                             overlays=not args.no_overlays, view=args.view, progress=progress)
        except ValueError as e:
            raise UserError(str(e)) from None
        except KeyboardInterrupt:
            print(f"\nwarpmill render: interrupted; {args.out} holds the frames written so far", file=sys.stderr)
            return 130
        finally:
            if bar is not None:
                bar.close()
    finally:
        if tmp is not None:
            tmp.cleanup()
    print(f"warpmill render: {res['frames']} frames, {res['width']}x{res['height']} at {res['fps']:g} fps "
          f"({res['kind']}) -> {args.out} in {res['wall_s']:.1f} s ({res['frames'] / max(res['wall_s'], 1e-9):.0f} "
          "frames/s)", file=sys.stderr)
    return 0
