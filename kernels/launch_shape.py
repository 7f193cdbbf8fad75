"""How the heavy kernels are shaped for a CUDA launch: threads a block, the register cap.

A multiprocessor holds 65 536 registers.  A kernel compiled to R registers a thread keeps at
most 65 536 / R threads resident, in whole blocks: the step kernel of a 2D mill at 167
registers fits one block of 256 threads (12.5 % occupancy, Nsight Compute on an H100,
``benchmarks/gpu_ncu.py``), where blocks of 128 would fit three.  A latency-bound kernel
(the step waits on its loads) runs faster the more threads hide each other's waits.

``kernel_options(name, capped)`` gives the ``wp.kernel`` arguments of kernel ``name`` ("step",
"rows", "build"): Warp's own shape (``SHAPES``), or with ``capped`` (``Features.register_caps``,
a GPU grid of many balls) the shapes of ``CAPPED_SHAPES``.  The CPU ignores them (a CPU launch
has no blocks, no register file).  The environment variable ``WARPMILL_CUDA_KERNELS``
overrides both for benchmarks, e.g. ``step=128:96,rows=64`` (threads a block, then ``:`` the
register cap, 0 for none).

A cap spills what does not fit to local memory (through L1), and more threads resident pays
for that only where the grid has threads to fill them: measured on one H100 (2026-12-25,
``benchmarks/gpu_shapes.py``, ``benchmarks/results_h100_gpu_shapes_2026-12-25.log``, steps of the
turning mill, rebuilds included), the step capped at 128 registers and the row pass at 64
against Warp's shape: the batch of 2 560 2D mills after 2 revolutions (1 008 640 balls) 355.0
against 571.6 us a step (x0.621), its first 256 worlds (100 864) x0.82, its first 64 (25 216)
x1.03; the 3D mill of 998 844 balls x0.873; the study's 2d 10 and 30 mm batches (14 184 and 1 584
balls) x1.04 with the step capped alone.  Hence the caps from ``GPU_CAPPED_MIN_BALLS``
(``warpmill/gpu_defaults.py``) up.
"""

import os

DEFAULT_BLOCK = 256
"""Warp's own threads a block."""

SHAPES = {"step": (DEFAULT_BLOCK, 0), "rows": (DEFAULT_BLOCK, 0), "build": (DEFAULT_BLOCK, 0)}
"""(threads a block, register cap or 0) of each kernel."""
CAPPED_SHAPES = {"step": (128, 128), "rows": (128, 64), "build": (DEFAULT_BLOCK, 0)}
"""The same for a GPU grid of many balls: the step at 128 registers (4 blocks of 128 threads a
multiprocessor, against one of 256 at the 2D step's 167), the row pass at 64 (8 blocks of 128,
against 3 of 256 at its 68)."""

BLOCK_RANGE = (32, 1024)
REGISTER_RANGE = (24, 255)


def parse_shapes(text: str) -> dict:
    """``WARPMILL_CUDA_KERNELS``'s value as {name: (block, registers)} (checked)."""
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, _, spec = item.partition("=")
        name = name.strip()
        if name not in SHAPES:
            raise ValueError(f"WARPMILL_CUDA_KERNELS: kernel {name!r}: allowed {', '.join(SHAPES)}")
        block_s, _, regs_s = spec.partition(":")
        try:
            block, regs = int(block_s), int(regs_s or 0)
        except ValueError:
            raise ValueError(f"WARPMILL_CUDA_KERNELS: {item!r}: expected name=THREADS[:REGISTERS]") from None
        if not (BLOCK_RANGE[0] <= block <= BLOCK_RANGE[1] and block % 32 == 0):
            raise ValueError(f"WARPMILL_CUDA_KERNELS: {name} threads a block = {block}: allowed multiples of 32 "
                             f"in [{BLOCK_RANGE[0]}, {BLOCK_RANGE[1]}]")
        if regs and not REGISTER_RANGE[0] <= regs <= REGISTER_RANGE[1]:
            raise ValueError(f"WARPMILL_CUDA_KERNELS: {name} register cap = {regs}: allowed 0 (none) or "
                             f"[{REGISTER_RANGE[0]}, {REGISTER_RANGE[1]}]")
        out[name] = (block, regs)
    return out


def shape_of(name: str, capped: bool = False) -> tuple:
    """(threads a block, register cap or 0) of kernel ``name``, the environment's if it names it."""
    own = (CAPPED_SHAPES if capped else SHAPES)[name]
    return parse_shapes(os.environ.get("WARPMILL_CUDA_KERNELS", "")).get(name, own)


def kernel_options(name: str, capped: bool = False) -> dict:
    """Keyword arguments of ``wp.kernel`` for kernel ``name`` (a module of its own)."""
    block, regs = shape_of(name, capped)
    opts = {"module": "unique"}
    if block != DEFAULT_BLOCK:
        opts["module_options"] = {"block_dim": block}
    if regs:
        opts["cuda_max_registers"] = regs
    return opts
