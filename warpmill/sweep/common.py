"""Constants of a sweep (index columns, power routes, size limits, test-hook variable
names) and ``SweepError``, shared by the modules of ``warpmill.sweep``."""

from __future__ import annotations

SMALL_MILL_BALLS = 4000
"""Mills of at most this many balls are batched with others; larger ones run alone."""

MAX_POINTS = 100_000
"""Largest grid a sweep accepts."""

ROUTES = ("power_torque", "power_balance", "power_dissipation")

RESULT_COLUMNS = ("n_balls", "dt_s", "wall_time_s", "batch_size", "attempts",
                  *(f"{r}{s}" for r in ROUTES for s in ("_W", "_W_stderr", "_W_per_m")),
                  "device", "file", "error")

INDEX_COLUMNS = ("id", "status", "<grid keys>", "seed", *RESULT_COLUMNS)
"""Columns of index.csv: id; status ("complete", "failed" or "pending"); one column per
grid key (dotted scene setting); seed (run.seed); n_balls; dt_s [s]; wall_time_s [s]
(of the task that ran it: a whole batch); batch_size (worlds in that batch);
attempts (tries in the latest sweep invocation, 0 if skipped); for each power route
R: R_W and R_W_stderr (steady-state mean and its standard error, whole mill length
[W]) and R_W_per_m [W/m]; device (where it ran); file (run file, relative to
outdir); error (the last error of a failed run, one line)."""

FAIL_ENV = "WARPMILL_SWEEP_FAIL"
FAKE_GPUS_ENV = "WARPMILL_SWEEP_FAKE_GPUS"
DEVICE_ENV = "WARPMILL_DEVICE"
STREAMS_ENV = "WARPMILL_SWEEP_GPU_STREAMS"
"""Batches a CUDA sweep on one GPU runs side by side, 1 to 64 (overrides ``execute.STREAMS_PER_GPU``)."""


class SweepError(RuntimeError):
    """A sweep that cannot start (outdir in use, no such device, no cluster)."""
