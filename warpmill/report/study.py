"""The reference study as a sweep: its grid, and ``run_study`` that runs it and reports.

Full study (``study_scenes()``), on the reference mill (0.4 m, 12 lifters, J = 30 %, Table-1
materials, settle 0.5 s, 5 revolutions, steady state revolutions 3-5):

* 2d: speed 10-100 % of critical in steps of 10, plus 65 and 75 % (Table 3 and Table 2 speeds)
  x lifters 45/75/90 x balls 10/15/20/30 mm; the sizes whose impact spectra Figure 7 draws
  (``sections.FIG7_SIZES``, 20 and 30 mm) with collision events (``run.events = true``), the
  others without (SPEC: no event logging unless spectra are asked for; the events cost a
  2d 10 mm batch about 9 % of its time, ``EVENT_SIZES``);
* slab and 3d: the same speeds for 45° lifters and 30 mm balls (the 2d curve is in the grid
  above), for the comparison of dimensions.

Quick study (``quick=True``, a smoke run of every figure in a few minutes on 2 CPU cores):
speeds 30, 65, 70, 75, 90 % x the three lifters x 20 and 30 mm balls in 2d, slab and 3d at
30, 65 and 90 % (45°, 30 mm); 2 revolutions with steady state from revolution 0.5, settling
0.25 s, a time step of t_c/20 instead of t_c/40, samples every 0.01 s.
"""

from __future__ import annotations

import os
import time

from ..scene import Scene, default_scene
from .sections import FIG7_SIZES

EVENT_SIZES = tuple(round(mm / 1000.0, 6) for mm in FIG7_SIZES)
"""Ball diameters [m] of the 2d runs that log collision events: those of Figure 7's spectra.
On the 2-core VM (2026-12-22) six 2d 10 mm worlds (10 and 50 % critical, three lifters, the
study's settling and 0.05 revolutions, through the sweep's ``run_batch``, one thread, four
alternating rounds) took 40.6-41.7 s with events and 37.2-37.4 s without, with the same
powers."""

FULL_SPEEDS = (10, 20, 30, 40, 50, 60, 65, 70, 75, 80, 90, 100)
FULL_SIZES = (0.01, 0.015, 0.02, 0.03)
LIFTERS = ("45", "75", "90")
QUICK_SPEEDS = (30, 65, 70, 75, 90)
QUICK_DIM_SPEEDS = (30, 65, 90)
QUICK_SIZES = (0.02, 0.03)
CPU_BATCH = 16
"""Most worlds in a batch on the CPU (batches spread over the local workers)."""
GPU_BATCH = 256
"""Most worlds in a batch on a GPU: one batch holds all mills of one ball size (36 in the
full study), so the GPU steps them together instead of one small mill at a time."""
QUICK_SETTINGS = ("time.revolutions=2", "time.steady_start_rev=0.5", "time.settle=0.25",
                  "time.steps_per_contact=20", "time.sample_interval=0.01")
"""Overrides of the reference scene in the quick study."""


def study_scenes(quick: bool = False, base: Scene | None = None, seeds: int | None = None) -> list[Scene]:
    """The scenes of the reference study (see the module docstring)."""
    from ..sweep import expand_grid

    base = base or default_scene()
    if quick:
        base = base.with_overrides(list(QUICK_SETTINGS))
    speeds, sizes = (QUICK_SPEEDS, QUICK_SIZES) if quick else (FULL_SPEEDS, FULL_SIZES)
    dim_speeds = QUICK_DIM_SPEEDS if quick else FULL_SPEEDS
    scenes = []
    for d in sizes:
        events = "true" if round(d, 6) in EVENT_SIZES else "false"
        scenes += expand_grid(base.with_overrides(['domain.dimension="2d"', f"run.events={events}"]),
                              {"mill.speed_percent_critical": list(speeds), "liner.profile": list(LIFTERS),
                               "media.diameter": [d]}, seeds)
    scenes += expand_grid(base.with_overrides(['liner.profile="45"', "media.diameter=0.03", "run.events=false"]),
                          {"domain.dimension": ["slab", "3d"], "mill.speed_percent_critical": list(dim_speeds)},
                          seeds)
    return scenes


def run_study(out_dir, quick: bool = False, sweep_dir=None, workers=None, device=None, seeds=None,
              scheduler=None, progress=True, log=print):
    """Run the reference study into ``sweep_dir`` (default ``out_dir/sweep``; finished runs are
    kept, so a second call resumes) and write the report into ``out_dir``.  Returns the
    report's result dict (``warpmill.report.make_report``) with the sweep result under "sweep"."""
    from ..sweep import run_sweep
    from .document import make_report

    base = default_scene()
    if device:
        base = base.with_overrides([f'run.device="{device}"'])
    scenes = study_scenes(quick, base, seeds)
    sweep_dir = os.fspath(sweep_dir or os.path.join(out_dir, "sweep"))
    log(f"warpmill report: running the {'quick ' if quick else ''}reference study, {len(scenes)} runs into "
        f"{sweep_dir}")
    t0 = time.perf_counter()
    # on a GPU all mills of one ball size (any speed and lifter) step as one batch
    batch = GPU_BATCH if device and str(device).startswith("cuda") else CPU_BATCH
    res = run_sweep(scenes, sweep_dir, scheduler=scheduler, workers=workers, progress=progress, batch=batch,
                    keys=["domain.dimension", "mill.speed_percent_critical", "liner.profile", "media.diameter"])
    wall = time.perf_counter() - t0
    n_workers = workers or os.cpu_count() or 1
    extra = {"study": "quick" if quick else "full", "sweep_wall_time_s": wall, "sweep_workers": n_workers,
             "sweep_done": res.done, "sweep_skipped": res.skipped, "sweep_failed": res.failed,
             "quick_settings": list(QUICK_SETTINGS) if quick else []}
    log(f"warpmill report: sweep finished in {wall:.0f} s ({res.done} run, {res.skipped} already there, "
        f"{res.failed} failed)")
    out = make_report(sweep_dir, out_dir, log=log, extra=extra)
    out["sweep"] = res
    return out
