"""The GPU's engine defaults: what a ``Simulation`` on a CUDA device takes for ``pair_list``,
``device_loop`` and ``list_layout`` when the caller passes None, as measured, and their
override from the environment (``GPU_ENGINE_ENV``) for timing them in whole runs and sweeps."""

from __future__ import annotations

import os

GPU_ENGINE_ENV = "WARPMILL_GPU_ENGINE"
"""Environment variable with the GPU's engine defaults, for timing them in whole runs and sweeps
without a code change: comma-separated ``pair_list=full|lanes``, ``device_loop=0|1``,
``list_layout=rows|columns``, ``loop_steps=2|4|8``, ``register_caps=0|1``, ``lane_sum=0|1``, ``liner_pass=0|1`` (what a Simulation on a
CUDA device takes when the caller passes None; the CPU ignores it)."""
GPU_ENGINE_CHOICES = {"pair_list": ("full", "lanes"), "device_loop": ("0", "1"), "list_layout": ("rows", "columns"),
                      "loop_steps": ("2", "4", "8"), "register_caps": ("0", "1"), "lane_sum": ("0", "1"),
                      "liner_pass": ("0", "1")}
_PARSE = {"device_loop": lambda v: v == "1", "loop_steps": int, "register_caps": lambda v: v == "1",
          "lane_sum": lambda v: v == "1", "liner_pass": lambda v: v == "1"}
"""How a value of ``GPU_ENGINE_ENV`` becomes the keyword's (the others stay strings)."""
GPU_DEFAULTS = {"pair_list": "lanes", "device_loop": True, "list_layout": "rows", "lane_sum": True, "liner_pass": False}
"""The GPU's engine defaults, from ``benchmarks/gpu_lanes.py`` on an H200 (2026-12-20,
``benchmarks/results_h200_gpu_lanes_2026-12-20.log``; the study's 2d 10 and 30 mm batches, 36 worlds):
the list split over lanes with the device's own loop took 14.8-15.0 and 19.6-20.4 us a step
against 19.0-19.2 and 28.9-29.2 for the full list with the host's look every K steps; rows by
columns gained nothing (15.1-15.5, 20.7-20.9).  The full study ran on them
(``docs/results/study/gpu_h200_2026-12-20``).  In 2D, lanes only below ``GPU_LANES_MAX_BALLS``.

``lane_sum`` (``Features.lane_sum``), on one H100 (2026-12-25, ``benchmarks/gpu_shapes.py``,
``benchmarks/results_h100_gpu_lane_sum_2026-12-25.log``): the 3D mill of 998 844 balls at
start-up 525.0 against 571.3 us a step, the study's 2d 10 mm batch 16.6 against 16.8; but with
collision events the row pass takes 3x as long (the study's 2d 30 mm batch, events on: 18.7
against 6.6 us a launch in a graph, 36.6 against 24.6 a step; the 10 mm batch with events 19.7
against 7.0; without events 5.5 against 5.3, ``benchmarks/gpu_lane_probe.py``), a cost not
understood: so by default only where no events are logged.

``liner_pass`` (``Features.liner_pass``) is off: on one H100 (2026-12-25,
``benchmarks/results_h100_gpu_liner_pass_2026-12-25.log``) the 3D mill of 998 844 balls at start-up
took 509.8 us a step with the pass (capped at 128 registers) and 537.2 uncapped, against 496.4
fused: the pass runs over every ball and most return after the near-liner test, which at the
pass's registers costs more than the step kernel's fewer registers save.  A pass over a compact
list of the balls that can reach the liner before the next rebuild is the untried next step."""
GPU_LANES_MAX_BALLS = 50_000
"""A GPU lists the pairs of a 2D batch by lanes (``pair_list="lanes"``) below this many balls and
in full rows at or above it; slabs and 3D mills by lanes at any size (``gpu_pair_list``).  Lanes
shorten a thread's chain of loads, which bounds a step of a few thousand balls (the study's
batches: measured faster, above) and the long rows of a 3D bed; they add the lanes' sums to a
step's memory traffic, which a 2D row, short (a disc touches at most 6), does not repay at 1e6
balls.  On one H100 (2026-12-22, ``benchmarks/gpu_order.py``, the same state for both, a charge
0.3 s settled and turning, ``benchmarks/results_h100_gpu_order_2026-12-22.log``): a 3D mill of
998 844 balls of 10 mm 660.8 / 660.1 us a step with lanes against 771.7 / 770.7 in full rows
(alternating); 2 560 2D mills of 394 balls (1 008 640) 510.7 with lanes against 486.9 in full."""


def gpu_pair_list(n_balls: int, env: dict, dim: int = 3) -> str:
    """The GPU's default pair list for a batch of ``n_balls`` balls of dimension ``dim`` (2 for
    a 2D scene, 3 for a slab or 3D mill; ``GPU_ENGINE_ENV`` first)."""
    if "pair_list" in env:
        return env["pair_list"]
    if dim == 2 and n_balls >= GPU_LANES_MAX_BALLS:
        return "full"
    return GPU_DEFAULTS["pair_list"]


GPU_CAPPED_MIN_BALLS = 50_000
"""A GPU compiles the step and row-pass kernels under register caps (``Features.register_caps``,
``kernels/launch_shape.py`` ``REGISTER_CAPS``) for a batch of this many balls or more: on one H100
the caps gave x0.62 a step at 1e6 2D balls, x0.82 at 1e5, x0.91 for the 3D mill of 1e6, and
x1.03-1.04 (slower) at 1.5e3-2.5e4, where the grid has too few threads to fill what they free."""


def gpu_register_caps(n_balls: int, env: dict) -> bool:
    """Whether a GPU batch of ``n_balls`` balls runs the capped kernels (``GPU_ENGINE_ENV`` first)."""
    if "register_caps" in env:
        return env["register_caps"]
    return n_balls >= GPU_CAPPED_MIN_BALLS


def gpu_lane_sum(env: dict, events: bool) -> bool:
    """Whether a GPU's row pass adds its lanes' sums through warp shuffles (``GPU_ENGINE_ENV``
    first): by default where the scene logs no collision events (``GPU_DEFAULTS``)."""
    if "lane_sum" in env:
        return env["lane_sum"]
    return GPU_DEFAULTS["lane_sum"] and not events


def gpu_engine_defaults() -> dict:
    """The engine defaults set by ``WARPMILL_GPU_ENGINE`` (empty when unset); a bad entry
    raises ValueError naming the variable, the key and the allowed values."""
    raw = os.environ.get(GPU_ENGINE_ENV, "").strip()
    out = {}
    for part in filter(None, (p.strip() for p in raw.split(","))):
        key, _, val = part.partition("=")
        key, val = key.strip(), val.strip()
        if key not in GPU_ENGINE_CHOICES:
            raise ValueError(f"{GPU_ENGINE_ENV}: {key!r} is not an engine option; allowed: "
                             f"{', '.join(GPU_ENGINE_CHOICES)}")
        if val not in GPU_ENGINE_CHOICES[key]:
            raise ValueError(f"{GPU_ENGINE_ENV}: {key} = {val!r}; allowed: {', '.join(GPU_ENGINE_CHOICES[key])}")
        out[key] = _PARSE.get(key, str)(val)
    return out
