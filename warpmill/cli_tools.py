"""``warpmill bench``: kernel speed on this machine (see warpmill/bench.py)."""

from __future__ import annotations

import json
import sys


def add_bench_parser(sub) -> None:
    b = sub.add_parser("bench", help="measure kernel speed (particle-steps/s) and feature costs",
                       description="Time the engine on the reference mill in 2d/slab/3d, on 1 and 2 CPU "
                                   "threads (or the GPU), and what each physics feature costs.")
    b.add_argument("--device", default="cpu", help="cpu or cuda:N")
    b.add_argument("--steps", type=int, default=2000, help="timed steps per case (default 2000)")
    b.add_argument("--big", action="store_true", help="add large 3D mills (GPU sizes)")
    b.add_argument("--no-features", action="store_true", help="skip the feature-cost cases")
    b.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    b.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    from .bench import run_bench

    if args.steps < 10:
        print("warpmill: error: --steps must be >= 10", file=sys.stderr)
        return 2
    res = run_bench(args.device, args.steps, args.big, not args.no_features,
                    log=lambda s: print(s, flush=True))
    print(f"machine: {res['machine']}, device {res['device']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0
