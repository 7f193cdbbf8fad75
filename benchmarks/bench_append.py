"""Speed of appending to a run file (warpmill.io.RunWriter), as ``warpmill run`` does it.

    python benchmarks/bench_append.py [--balls 100 5000] [--frames 400] [--repeat 3]

Per frame: ``--rows`` series rows (the default 10 = frame_interval / sample_interval of
the default scene) of the 16 series of warpmill.run.SERIES, then one frame of N balls.
Prints frames/s (series rows included) and the wall time of close(); best of --repeat.
"""

import argparse
import os
import tempfile
import time

import numpy as np

from warpmill.io import RunWriter
from warpmill.run import SERIES


def one(n_balls: int, n_frames: int, rows: int, path: str) -> tuple[float, float]:
    static = {"radii": np.full(n_balls, 0.015), "ball_world": np.zeros(n_balls, np.int64)}
    rng = np.random.default_rng(0)
    x = rng.random((n_balls, 3), dtype=np.float32)
    row = {k: (0.0 if k == "time" else np.zeros(1)) for k in SERIES}
    t0 = time.perf_counter()
    w = RunWriter(path, "", {}, static, 1, series_names=SERIES, overwrite=True)
    for i in range(n_frames):
        for _ in range(rows):
            w.append_series(row)
        w.append_frame(0.02 * i, 0.1 * i, x, x, x)
    t1 = time.perf_counter()
    w.close()
    return n_frames / (t1 - t0), time.perf_counter() - t1


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--balls", type=int, nargs="+", default=[100, 5000])
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--rows", type=int, default=10)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.h5")
        for n in a.balls:
            res = [one(n, a.frames, a.rows, path) for _ in range(a.repeat)]
            fps = max(r[0] for r in res)
            close = min(r[1] for r in res)
            print(f"{n:6d} balls: {fps:8.0f} frames/s ({fps * a.rows:8.0f} series rows/s), close {close * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
