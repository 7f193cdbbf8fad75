"""Registers and spills of the GPU step's kernels, without a GPU (a diagnostic):

    .venv/bin/python benchmarks/cuda_registers.py [--arch 90] [--cases 3d 3d-capped 2d ...]

Warp's ``compile_aot_module`` writes a kernel's CUDA module as PTX with its bundled NVRTC, which
needs no driver; ``ptxas -v`` (a CUDA toolkit's, on PATH) assembles the PTX and reports each
entry's registers, stack frame and spills.  Warp 1.20's PTX may name a newer ``.version`` than
an older ptxas knows: it is lowered to ``--ptx-version`` (what the kernels use assembles the
same).  Printed per case: the forward entry of the row pass, the step and the liner pass.

2-core VM, 2026-12-25 (ptxas 13.0, sm_90, at the commit that added this script): 3D with lanes,
the step 228 registers (capped at 128: 336 B of stack, 436 B of spill stores), the row pass 70
(64 capped, 8 B of spills); 2D full rows, the step 168 (capped: 80 B of spills); without the
liner's code (``liner_pass``) the 3D step 48 and the 2D step 71.  Before this session's split of
the step into its force functions the same build gave the 3D step 254 and the 2D step 167, the
counts Nsight Compute showed on an H100 (``benchmarks/results_h100_gpu_ncu_2026-12-25.log``).
"""

import argparse
import dataclasses
import os
import re
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

CASES = {
    "3d": dict(dim=3, endwalls=True, row_lanes=4, lane_sum=True),
    "3d-capped": dict(dim=3, endwalls=True, row_lanes=4, lane_sum=True, register_caps=True),
    "3d-liner-pass": dict(dim=3, endwalls=True, row_lanes=4, lane_sum=True, liner_pass=True),
    "2d": dict(dim=2),
    "2d-capped": dict(dim=2, register_caps=True),
    "2d-liner-pass": dict(dim=2, liner_pass=True),
    "2d-lanes-events": dict(dim=2, row_lanes=4, events=True),
}


def entries(ptx: str, ptxas: str, arch: int, ptx_version: str) -> dict:
    """{entry: 'R registers, S B stack, T B spill stores'} of the forward entries of a PTX file."""
    with open(ptx) as f:
        text = re.sub(r"^\.version \d+\.\d+", f".version {ptx_version}", f.read(), flags=re.M)
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "k.ptx")
        with open(src, "w") as f:
            f.write(text)
        out = subprocess.run([ptxas, f"-arch=sm_{arch}", "-v", src, "-o", os.path.join(d, "k.cubin")],
                             capture_output=True, text=True).stderr
    found, name = {}, None
    for line in out.splitlines():
        m = re.search(r"Compiling entry function '(\w+)'", line)
        if m:
            name = m.group(1)
        m = re.search(r"(\d+) bytes stack frame, (\d+) bytes spill stores", line)
        if m and name:
            found[name] = f"{m.group(1)} B stack, {m.group(2)} B spill stores"
        m = re.search(r"Used (\d+) registers", line)
        if m and name:
            found[name] = f"{m.group(1)} registers, " + found.get(name, "")
    return {k: v for k, v in found.items() if k.endswith("_forward")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", type=int, default=90)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--ptx-version", default="9.0", help="the .version ptxas is given (its newest)")
    a = ap.parse_args(argv)
    ptxas = shutil.which("ptxas")
    if not ptxas:
        sys.exit("ptxas not found on PATH (a CUDA toolkit's)")
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from warpmill.kernels.ball_ball import make_row_pass
    from warpmill.kernels.features import Features
    from warpmill.kernels.step import make_liner_pass, make_step_kernel

    for case in a.cases:
        feat = dataclasses.replace(Features(), **CASES[case])
        kernels = {"step": make_step_kernel(feat)}
        if feat.row_lanes:
            kernels["rows"] = make_row_pass(feat)
        if feat.liner_pass:
            kernels["liner"] = make_liner_pass(feat)
        with tempfile.TemporaryDirectory() as d:
            for name, k in kernels.items():
                for path in wp.compile_aot_module(k.module, arch=a.arch, module_dir=os.path.join(d, name),
                                                  use_ptx=True):
                    for _entry, info in entries(str(path), ptxas, a.arch, a.ptx_version).items():
                        print(f"{case:16s} {name:6s} {info}  ({feat.label()})", flush=True)


if __name__ == "__main__":
    main()
