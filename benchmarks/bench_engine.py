"""Engine speed and feature costs (see warpmill/bench.py); the same as ``warpmill bench``.

    python benchmarks/bench_engine.py [--device cpu|cuda:0] [--steps N] [--big] [--out FILE.json]
"""

import argparse
import json

from warpmill.bench import run_bench


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--big", action="store_true", help="add large 3D mills (GPU sizes)")
    p.add_argument("--no-features", action="store_true")
    p.add_argument("--out")
    a = p.parse_args()
    res = run_bench(a.device, a.steps, a.big, not a.no_features)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
