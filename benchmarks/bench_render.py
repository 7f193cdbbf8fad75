"""Headless video speed: rendering plus H.264 encoding, frames per second, and the live viewer's
cost to the simulation.

    python benchmarks/bench_render.py [--run RUN.h5] [--frames N] [--size 1280x720] [--cores 2]
                                      [--out FILE.json] [--viewer]

Without ``--run`` it first simulates a short 2D reference-mill run (75 % critical, 45 deg lifters,
30 mm balls; 0.3 s settle + 2 revolutions, frames every 0.02 s). The render pass draws every frame
of the run (repeated to at least ``--frames``) at the given size and pipes it to ffmpeg (libx264,
veryfast, yuv420p), with the process and ffmpeg pinned to ``--cores`` CPU cores; the figure is
frames / wall time from the first frame to the closed MP4. The goal (issue 4) is >= 50 fps at
1280x720 on 2 cores.

``--viewer``: steps/s of the 2D reference mill stepped bare (with the power probe, as a run does),
through the live source on the null backend, and streaming to a viser server (no browser), to
check that the viewer costs the simulation < ~10 %.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time


def make_run(path: str) -> None:
    subprocess.run([sys.executable, "-m", "warpmill.cli", "run", "--set", "time.revolutions=2", "--set",
                    "time.settle=0.3", "--set", "time.steady_start_rev=0", "--out", path, "--overwrite",
                    "--no-progress"], check=True, stdout=subprocess.DEVNULL)


def bench_video(run: str, frames: int, width: int, height: int) -> dict:
    from warpmill.viewer.frames import FileSource
    from warpmill.viewer.render import Renderer, VideoWriter

    src = FileSource(run)
    idx = [i % src.n_frames for i in range(max(frames, src.n_frames))]
    r = Renderer(src.info, width, height)
    out = os.path.join(tempfile.mkdtemp(), "bench.mp4")
    t0 = time.perf_counter()
    with VideoWriter(out, width, height, fps=50) as w:
        for i in idx:
            w.write(r.render(src.frame(i)))
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    for i in idx:
        r.render(src.frame(i))
    render_only = time.perf_counter() - t1
    return {"frames": len(idx), "size": f"{width}x{height}", "fps_render_and_encode": len(idx) / wall,
            "fps_render_only": len(idx) / render_only, "mp4_bytes": os.path.getsize(out)}


def bench_viewer(seconds: float = 8.0) -> dict:
    """Steps per second of the 2D reference mill (turning from the start): bare stepping, the
    live source on the null backend, and the live source streaming to a viser server (no
    browser connected: the server still encodes every update)."""
    import math

    from warpmill.engine import Simulation
    from warpmill.run import Probe
    from warpmill.scene import default_scene
    from warpmill.viewer.frames import LiveSource
    from warpmill.viewer.null import null_viewer

    scene = default_scene().with_overrides(["time.settle=0"])

    def bare() -> float:
        sim = Simulation(scene)
        sim.set_omega(scene.omega())
        probe = Probe(sim)
        every = max(1, int(round(scene.time.sample_interval / sim.dt)))
        sim.step(every)
        t0, s0 = time.perf_counter(), sim.step_index
        while time.perf_counter() - t0 < seconds:
            sim.step(every)
            probe.sample()
            probe.rows.clear()
        r = (sim.step_index - s0) / (time.perf_counter() - t0)
        sim.close()
        return r

    def streamed(kind: str) -> float:
        src = LiveSource(scene)
        if kind == "viser":
            from warpmill.viewer.live import ViserViewer

            viewer = ViserViewer(src, host="127.0.0.1", port=0)
        else:
            viewer = null_viewer(src)
        viewer.start()
        time.sleep(1.0)
        s0, t0 = src.sim.step_index, time.perf_counter()
        time.sleep(seconds)
        r = (src.sim.step_index - s0) / (time.perf_counter() - t0)
        viewer.stop()
        return r

    out = {"steps_per_s_bare": bare(), "steps_per_s_null_viewer": streamed("null"),
           "steps_per_s_viser": streamed("viser")}
    out["slowdown_viser_vs_bare"] = 1.0 - out["steps_per_s_viser"] / out["steps_per_s_bare"]
    out["slowdown_null_vs_bare"] = 1.0 - out["steps_per_s_null_viewer"] / out["steps_per_s_bare"]
    assert all(math.isfinite(v) for v in out.values())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", help="run file to render (default: simulate a short reference run first)")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--cores", type=int, default=2, help="pin to this many CPU cores (0: no pinning)")
    ap.add_argument("--viewer", action="store_true", help="also measure the live viewer's cost")
    ap.add_argument("--out", help="write the results as JSON here")
    a = ap.parse_args(argv)
    if a.cores and hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))[: a.cores]
        os.sched_setaffinity(0, cpus)  # ffmpeg, started later, inherits it
    width, height = (int(v) for v in a.size.lower().split("x"))
    run = a.run
    if run is None:
        run = os.path.join(tempfile.mkdtemp(), "ref2d.h5")
        make_run(run)
    res = {"machine": platform.processor() or platform.machine(), "cores": len(os.sched_getaffinity(0))
           if hasattr(os, "sched_getaffinity") else os.cpu_count(), "video": bench_video(run, a.frames, width, height)}
    if a.viewer:
        res["viewer"] = bench_viewer()
    print(json.dumps(res, indent=2))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
