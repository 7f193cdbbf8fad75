"""A/B timing of two revisions of the engine on one settled bench case, in alternating processes.

    .venv/bin/python benchmarks/ab_kernel.py REV_A REV_B [--case "2d 10 mm"] [--rounds 8] [--steps 150] [--repeats 15]
                                             [--frozen]

A noisy or drifting machine (a shared VM) moves a timing by tens of percent from one minute to
the next, so two timings taken minutes apart compare nothing.  Here each round runs A and then
B (the order swapped every other round), each in a fresh process from its own copy of the
package (``git archive`` of the revision), timing the same steps of the same cached settled
charge (``warpmill bench``'s cache) on one thread, the fastest of many short windows; the
ratio B/A is taken within each round and
the median over the rounds is reported, with the spread.  Slow drift cancels within a round.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

TIMER = r"""
import json, sys, time
from warpmill import bench as b
from warpmill.engine import Simulation
cases = {c.name: c for c in b.CASES + [b.HEADLINE]}
c = cases[sys.argv[1]]
sc = b.scenes_of(c, "cpu")
ch = b.settled_charge(sc, "cpu", log=lambda *a: None)
sim = Simulation(sc, positions=ch["x"], velocities=ch["v"], spins=ch["w"], threads=1, overlaps="allow")
sim.set_omega([s.omega() for s in sc])
sim.set_liner_angle(ch["theta"])
sim.step(300)
n = int(sys.argv[2])
best = float("inf")
if sys.argv[4] == "frozen":  # the step's kernels on one frozen state (Simulation.kernel_times)
    for _ in range(int(sys.argv[3])):
        t = sim.kernel_times(repeats=n)
        best = min(best, t.get("pairs", 0.0) + t.get("rows", 0.0) + t["step"])
    print(json.dumps({"ns_per_ball_step": 1e9 * best / sim.model.n_balls, "rebuilds": 0, "package": b.__file__}))
    sys.exit(0)
for _ in range(int(sys.argv[3])):  # the fastest of many short windows: bursts of a busy host fall out
    t0 = time.perf_counter()
    sim.step(n)
    best = min(best, time.perf_counter() - t0)
print(json.dumps({"ns_per_ball_step": 1e9 * best / (n * sim.model.n_balls), "rebuilds": sim.n_rebuilds,
                  "package": b.__file__}))
"""


def package_of(rev: str, into: Path) -> Path:
    """The importable package of revision ``rev`` (kernels/ and viewer/ placed as in the wheel)."""
    out = into / rev.replace("/", "_")
    src = out / "src"
    src.mkdir(parents=True)
    tar = out / "rev.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(tar), rev, "warpmill", "kernels", "viewer"],
                   check=True)
    with tarfile.open(tar) as t:
        t.extractall(src, filter="data")
    pkg = out / "site"
    (pkg).mkdir()
    os.rename(src / "warpmill", pkg / "warpmill")
    os.rename(src / "kernels", pkg / "warpmill" / "kernels")
    os.rename(src / "viewer", pkg / "warpmill" / "viewer")
    return pkg


def time_once(site: Path, case: str, steps: int, repeats: int, mode: str = "steps") -> dict:
    """One timing in a fresh process that imports the package at ``site``.  It runs in ``site``:
    ``python -c`` puts its working directory first on ``sys.path``, so run from the checkout it
    would import the checkout's warpmill, not the revision's (both sides the same code); the
    child's warpmill is checked to be the revision's."""
    env = dict(os.environ, PYTHONPATH=str(site))
    r = subprocess.run([sys.executable, "-c", TIMER, case, str(steps), str(repeats), mode], env=env, cwd=str(site),
                       capture_output=True, text=True, check=True)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if not Path(out["package"]).resolve().is_relative_to(site.resolve()):
        raise RuntimeError(f"the timing imported warpmill from {out['package']}, not from {site}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev_a")
    ap.add_argument("rev_b")
    ap.add_argument("--case", default="2d 10 mm")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=150, help="steps in one timed window")
    ap.add_argument("--repeats", type=int, default=15, help="timed windows a process (the fastest counts)")
    ap.add_argument("--frozen", action="store_true",
                    help="time the step's kernels on one frozen state (Simulation.kernel_times, --steps launches "
                         "a window) instead of stepping: no rebuilds, no drift of the charge between A and B")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        # one folder per side, so that A = B (the noise of the method) works too
        sites = {side: package_of(rev, Path(d) / side) for side, rev in (("a", a.rev_a), ("b", a.rev_b))}
        ratios, rows = [], []
        for k in range(a.rounds):
            order = ("a", "b") if k % 2 == 0 else ("b", "a")
            t = {side: time_once(sites[side], a.case, a.steps, a.repeats, "frozen" if a.frozen else "steps")
                 for side in order}
            ta, tb = t["a"]["ns_per_ball_step"], t["b"]["ns_per_ball_step"]
            ratios.append(tb / ta)
            rows.append({"round": k, "a_ns": ta, "b_ns": tb, "b_over_a": tb / ta})
            print(f"round {k}: A {ta:7.1f}  B {tb:7.1f} ns/ball-step  B/A {tb / ta:.3f}", flush=True)
    med = statistics.median(ratios)
    print(f"{a.case}: B/A median {med:.3f} (min {min(ratios):.3f}, max {max(ratios):.3f}) over {a.rounds} rounds; "
          f"A = {a.rev_a}, B = {a.rev_b}, 1 thread")
    return {"case": a.case, "rev_a": a.rev_a, "rev_b": a.rev_b, "median_b_over_a": med, "rounds": rows}


if __name__ == "__main__":
    main()
