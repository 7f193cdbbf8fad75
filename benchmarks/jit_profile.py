"""Where the CPU time of one kernel goes, instruction by instruction (a diagnostic for the CPU):

    python benchmarks/jit_profile.py [--case "2d 10 mm" | --batch 36] [--kernel step|pairs]
                                     [--events] [--seconds 10] [--top 30]

Warp compiles a CPU kernel to an object file in its kernel cache and runs it from memory, so
``perf`` sees only anonymous addresses.  Here a child process builds the bench's settled charge
(``warpmill.bench.settled_charge``; ``--batch N``: the 2d 10 mm study batch of N worlds),
looks up the kernel's entry address (``KernelHooks.forward``) and launches the kernel on that
frozen state for ``--seconds``; ``perf record -e cpu-clock`` samples it, and each sample's
offset from the entry is matched with ``objdump -d`` of the cached object file.  Printed: the
share of samples per 128-byte region of the kernel and the ``--top`` instructions.  A sample
lands on the instruction after the one that stalls (skid), so read a hot instruction with the
few before it.  Needs Debian's ``linux-perf`` (``perf``) and ``binutils`` (``objdump``).

2-core VM, 2026-12-22: the step kernel of the 2d 10 mm batch is flat (no 128-byte region
above 12 %; the rebuild test's read of ``x_build`` and the near-liner test the largest), the
pair pass of the headline slab spends its time on the partner's position (a load that waits
on the list's index), the touching tests' branches and the law's square root and division.
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import re
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import ctypes, json, sys, time
import numpy as np
import warp as wp
from warpmill import bench as b
from warpmill.engine import Simulation
case, batch, kernel, events, seconds, out = sys.argv[1:7]
if int(batch):
    c = b.Case("2d 10 mm batch", ['domain.dimension="2d"', "media.diameter=0.01"], "batch", worlds=int(batch))
else:
    c = {x.name: x for x in b.CASES + [b.HEADLINE]}[case]
plain = b.scenes_of(c, "cpu")
sc = [x.with_overrides(["run.events=true"]) for x in plain] if int(events) else plain
ch = b.settled_charge(plain, "cpu", log=lambda *a: None)
cut = np.cumsum(ch["counts"])[:-1]
split = (lambda a: np.split(a, cut)) if len(sc) > 1 else (lambda a: a)
sim = Simulation(sc, positions=split(ch["x"]), velocities=split(ch["v"]), spins=split(ch["w"]), threads=1,
                 overlaps="allow")
sim.set_omega([s.omega() for s in sc])
sim.set_liner_angle(ch["theta"])
sim.kernel_times(repeats=3)  # compiles and loads the kernels
k = sim.k_pairs if kernel == "pairs" else sim.k_step
if k is None:
    sys.exit(f"no {kernel} kernel in this case")
ex = [v for (ctx, _bd), v in k.module.execs.items() if ctx is None][0]
addr = ctypes.cast(ex.get_kernel_hooks(k).forward, ctypes.c_void_p).value
if kernel == "pairs":
    inputs = sim._pair_inputs(sim.nlist, 0, 0, sim.state)
else:
    inputs = sim._step_inputs(sim.nlist, 0, 0, sim.state, sim.state_next)
json.dump({"addr": addr, "mangled": ex.get_kernel_mangled_name(k), "balls": sim.n_active}, open(out, "w"))
t0 = time.time()
while time.time() - t0 < float(seconds) + 3.0:
    wp.launch(k, dim=sim.n_active, device=sim.device, inputs=inputs)
"""


def object_file(mangled: str) -> str:
    """The cached object file that holds the kernel's entry ``<mangled>_cpu_forward``."""
    import warp as wp

    from warpmill.device import init_warp

    init_warp()
    for cpp in glob.glob(os.path.join(wp.config.kernel_cache_dir, "*", "*.cpp")):
        with open(cpp) as f:
            if mangled + "_cpu_forward" in f.read():
                found = glob.glob(os.path.join(os.path.dirname(cpp), "*.o"))
                if found:
                    return found[0]
    raise SystemExit(f"no object file for {mangled} in the kernel cache")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="slab 10 mm, 0.2 m slab (headline)", help="a warpmill bench case")
    ap.add_argument("--batch", type=int, default=0, help="instead: the 2d 10 mm study batch of this many worlds")
    ap.add_argument("--kernel", choices=("step", "pairs"), default="step")
    ap.add_argument("--events", action="store_true", help="with collision events (as the study runs)")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--top", type=int, default=30)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        info_path, data = os.path.join(d, "info.json"), os.path.join(d, "perf.data")
        child = subprocess.Popen([sys.executable, "-c", CHILD, a.case, str(a.batch), a.kernel, str(int(a.events)),
                                  str(a.seconds), info_path])
        while not os.path.exists(info_path) or os.path.getsize(info_path) == 0:
            if child.poll() is not None:
                raise SystemExit("the child ended before its kernel ran")
            time.sleep(0.5)
        time.sleep(0.5)
        subprocess.run(["perf", "record", "-q", "-e", "cpu-clock", "-F", "4000", "-p", str(child.pid), "-o", data,
                        "--", "sleep", str(a.seconds)], check=True, capture_output=True)
        child.wait()
        info = json.load(open(info_path))
        ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True,
                             check=True).stdout.split()
    asm = subprocess.run(["objdump", "-d", "--no-show-raw-insn", object_file(info["mangled"])], capture_output=True,
                         text=True, check=True).stdout
    lines = [(int(m.group(1), 16), m.group(2).strip()) for m in re.finditer(r"^\s+([0-9a-f]+):\s+(.*)$", asm, re.M)]
    hits = collections.Counter(int(x, 16) - info["addr"] for x in ips)
    inside = sum(hits[off] for off, _ in lines)
    print(f"{a.kernel} kernel of {a.case if not a.batch else f'the 2d 10 mm batch of {a.batch}'} "
          f"({info['balls']} balls): {len(ips)} samples, {inside} in the kernel ({len(lines)} instructions)")
    if not inside:
        return
    regions = collections.Counter()
    for off, _ in lines:
        regions[off // 128] += hits[off]
    print("by 128-byte region (above 1.5 %):")
    for r, n in sorted(regions.items()):
        if n / inside > 0.015:
            print(f"  {r * 128:6x}-{r * 128 + 127:6x} {100 * n / inside:5.1f} %")
    print(f"top {a.top} instructions:")
    for off, ins in sorted(lines, key=lambda x: -hits[x[0]])[:a.top]:
        print(f"  {off:6x} {100 * hits[off] / inside:5.1f} %  {ins}")


if __name__ == "__main__":
    main()
