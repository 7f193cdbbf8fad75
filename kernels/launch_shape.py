"""The heavy kernels' register caps on a GPU.

A multiprocessor holds 65 536 registers.  A kernel compiled to R registers a thread keeps at
most 65 536 / R threads resident, in whole blocks of Warp's 256: the step kernel of a 2D mill
at 167 registers fits one block (12.5 % occupancy, Nsight Compute on an H100,
``benchmarks/gpu_ncu.py``), at 128 two.  A latency-bound kernel (the step waits on its loads)
runs faster the more threads hide each other's waits.

``kernel_options(name, capped)`` gives the ``wp.kernel`` arguments of kernel ``name`` (a key of
``REGISTER_CAPS``): no cap, or with ``capped`` (``Features.register_caps``, a GPU grid of many
balls) the cap of ``REGISTER_CAPS``.  The CPU ignores them (a CPU launch has no register file).
The environment variable ``WARPMILL_CUDA_KERNELS`` overrides both for benchmarks, e.g.
``step=96,rows=64`` (the register cap, 0 for none); ``WARPMILL_CUDA_BLOCKS``, e.g.
``rows=128,step=64``, sets the threads a block of a step's launches (``launch_blocks``; Warp's
256 otherwise).

A cap spills what does not fit to local memory (through L1), and more threads resident pays
for that only where the grid has threads to fill them: measured on one H100 (2026-12-25,
``benchmarks/gpu_shapes.py``, ``benchmarks/results_h100_gpu_shapes_2026-12-25.log``, steps of the
turning mill, rebuilds included), the step capped at 128 registers and the row pass at 64
against no cap: the batch of 2 560 2D mills after 2 revolutions (1 008 640 balls) 355.0
against 572.9 us a step (x0.620), its first 256 worlds (100 864) x0.82, its first 64 (25 216)
x1.03; the 3D mill of 998 844 balls x0.908 after 0.6 revolution; the study's 2d 10 and 30 mm
batches (14 184 and 1 584 balls) x1.04 with the step capped alone.  Hence the caps from
``GPU_CAPPED_MIN_BALLS`` (``warpmill/gpu_defaults.py``) up.
"""

import os

REGISTER_CAPS = {"step": 128, "rows": 64, "build": 0, "liner": 128, "bulk": 64}
"""Registers a thread of each kernel for a GPU grid of many balls (0: no cap): the step at 128
(2 blocks of 256 threads a multiprocessor, against one at the 2D step's 167 or the 3D step's
254), the row pass at 64 (4 blocks, against 3 at its 68).  The rebuild's kernel takes 38.  With
``Features.liner_pass`` (off by default) the liner pass at 128 and the step after it ("bulk") at 64."""

REGISTER_RANGE = (24, 255)
ENV = "WARPMILL_CUDA_KERNELS"


def _entries(var: str, text: str, names, what: str, unit: str):
    """The ``name=INTEGER`` entries of environment variable ``var``'s value ``text`` (comma
    separated), each name one of ``names`` (a ``what``), as (name, value) pairs (checked)."""
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, eq, spec = item.partition("=")
        name = name.strip()
        if eq and name not in names:
            raise ValueError(f"{var}: {what} {name!r}: allowed {', '.join(names)}")
        try:
            value = int(spec) if eq else None
        except ValueError:
            value = None
        if value is None:
            raise ValueError(f"{var}: {item!r}: expected name={unit}")
        yield name, value


def parse_caps(text: str) -> dict:
    """``WARPMILL_CUDA_KERNELS``'s value as {name: register cap} (checked)."""
    out = {}
    for name, regs in _entries(ENV, text, REGISTER_CAPS, "kernel", "REGISTERS"):
        if regs and not REGISTER_RANGE[0] <= regs <= REGISTER_RANGE[1]:
            raise ValueError(f"{ENV}: {name} register cap = {regs}: allowed 0 (none) or "
                             f"[{REGISTER_RANGE[0]}, {REGISTER_RANGE[1]}]")
        out[name] = regs
    return out


CAPPED_BLOCKS = {"step": 128, "rows": 64}
"""Threads a block of the capped kernels' launches (Warp's 256 otherwise).  On one H100
(2026-12-25, ``benchmarks/results_h100_gpu_lane_sum_2026-12-25.log``, with the lane sum): the 3D
mill of 998 844 balls at start-up 503.4 us a step against 525.0 at 256 (step 128 alone 512.4,
with rows 128 505.9, step 64 510.3); the batch of 2 560 2D mills, step 128, 345.8 against 349.1;
the study's small batches (uncapped) not faster (2d 10 mm, step 128: 16.9 against 16.6)."""

BLOCK_ENV = "WARPMILL_CUDA_BLOCKS"
BLOCK_KERNELS = ("rows", "pairs", "liner", "step")
"""The launches of a step whose threads a block ``BLOCK_ENV`` may set."""


def launch_blocks(text: str | None = None) -> dict:
    """``WARPMILL_CUDA_BLOCKS``'s value (or ``text``) as {launch: threads a block} (checked: a
    whole number of warps, 32 to 1024; a row pass over lanes needs whole rows in a warp)."""
    text = os.environ.get(BLOCK_ENV, "") if text is None else text
    out = {}
    for name, threads in _entries(BLOCK_ENV, text, BLOCK_KERNELS, "launch", "THREADS"):
        if not (32 <= threads <= 1024 and threads % 32 == 0):
            raise ValueError(f"{BLOCK_ENV}: {name} threads a block = {threads}: allowed a multiple of 32 in [32, 1024]")
        out[name] = threads
    return out


def cap_of(name: str, capped: bool = False) -> int:
    """The register cap of kernel ``name`` (0: none), the environment's if it names it."""
    own = REGISTER_CAPS[name] if capped else 0
    return parse_caps(os.environ.get(ENV, "")).get(name, own)


def kernel_options(name: str, capped: bool = False) -> dict:
    """Keyword arguments of ``wp.kernel`` for kernel ``name`` (a module of its own)."""
    regs = cap_of(name, capped)
    return {"module": "unique", "cuda_max_registers": regs} if regs else {"module": "unique"}
