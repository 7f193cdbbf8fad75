"""Sweeps: a grid of scenes run on Dask, one HDF5 file per grid point, one CSV index.

A sweep is a base scene (a scene TOML file or the reference mill) times axes of
scene settings, e.g. ``mill.speed_percent_critical = 10:100:10`` (start:stop:step,
inclusive), ``liner.profile = 45,75,90`` or ``media.diameter = [0.02, 0.03]``, times
``seeds`` (``run.seed = 0 .. seeds-1``).  The Python API::

    from warpmill.sweep import expand_grid, run_sweep
    scenes = expand_grid(None, {"mill.speed_percent_critical": "60:80:10",
                                "liner.profile": ["45", "90"]}, seeds=2)
    rows = run_sweep(scenes, "out", workers=2)      # list of index rows (dicts)

Layout of ``outdir``::

    runs/<id>.h5      one run file per grid point (warpmill.io format, one world)
    index.csv         one row per grid point (see INDEX_COLUMNS), rewritten atomically
                      after every finished task
    .sweep.lock       the pid of the sweep driver that is using the folder

**Run ids.** ``run_id(scene)`` is the first 16 hex digits of the SHA-256 of the
scene's canonical TOML (``Scene.to_toml()``), taken before a worker pins the run to
its GPU: the same grid point always gets the same id, and the same file.

**Resuming.** A run file is written under a temporary name (``runs/.<id>.h5.tmp-*``)
and renamed onto ``runs/<id>.h5`` only after it was closed with status "complete",
so a killed run never leaves a file that looks finished.  Running the same sweep
again skips every run whose file exists with status "complete" (it is not touched)
and runs the others; left-over temporary files are removed.  Failed runs are
retried up to ``retries`` times (a failed batch is retried world by world) and then
reported in the index with status "failed" and their error; the other runs go on.

**Batching.** Small mills (at most ``SMALL_MILL_BALLS`` balls) that can share an engine
-- the same ``warpmill.plan.SHARED`` fields (dimension, precision, integrator, gravity,
event recording, device, threads, settling time, sample and frame intervals) and
``Scene.time_step()`` (``batch_key``, from ``warpmill.plan``), at any speed, lifter or
length of run, are run as one batch of worlds in the engine
(``warpmill.run.run(list_of_scenes)``), ordered longest run first: each world stops being
stepped at its own end (``warpmill.run.retirements``), so no step is wasted on a finished
mill; at most ``batch`` worlds per batch, and fewer when that would leave workers idle.  A still mill (0 % critical)
runs for its revolutions counted in periods at critical speed (``warpmill.plan``).
Speeds, seeds, liner profiles and materials of one ball size batch together.  Worlds of a
batch are independent; each world's file holds its own balls (``ball_world == w``),
samples, frames and events, so it equals the file of a single run of that scene:
exactly in float64; in float32 to round-off that the charge's chaotic motion grows
(the neighbour-list order differs in a batch), i.e. statistically.

**Execution.** Tasks are the batches, run on Dask: a ``LocalCluster`` of
processes on this machine (``workers`` processes, default the number of cores, one
thread each), or an existing cluster (``scheduler="tcp://host:port"``; warpmill must
be installed on its workers and ``outdir`` must be on a file system they share).
When the sweep's device is CUDA (``run.device = "cuda"``) and GPUs are present, the
local cluster has one worker per GPU, each with the worker resource ``GPU = 1``, and
each task is pinned to its worker's GPU: ``run.device = "cuda:K"`` with K the worker's
index (``pick_device``).  On an existing cluster a worker's ``WARPMILL_DEVICE``
environment variable names its device; tasks ask for the ``GPU`` resource only when
the cluster's workers offer it.  An explicit ``cuda:N`` in the scene is kept.

**Test hooks** (environment of the sweep driver, read when ``run_sweep`` starts):

- ``WARPMILL_SWEEP_FAIL=PATTERN[@N][;PATTERN[@N]...]``: a run whose id starts with
  PATTERN, or whose scene has the setting PATTERN = ``section.key=value`` (e.g.
  ``mill.speed_percent_critical=50``), raises ``RuntimeError("injected failure")``
  inside its worker task on its first N attempts (all attempts without ``@N``);
- ``WARPMILL_SWEEP_FAKE_GPUS=K``: behave as if this machine had K GPUs (one worker
  per "GPU", the ``GPU`` resource, tasks pinned to ``cuda:0 .. cuda:K-1``) but run
  the kernels on the CPU; the index's ``device`` column tells the pinned device.

**Modules.** ``common`` (constants, SweepError), ``grid`` (grid parsing, expansion,
sweep files, run ids), ``files`` (run files, index.csv, the lock, listings), ``worker``
(the worker task: ``run_batch``, ``WorldSplitter``, ``pick_device``) and ``execute``
(batching, retries, ``run_sweep`` on Dask).  The public names (``__all__``) are re-exported here.
"""

from ..plan import batch_key
from .common import FAIL_ENV, FAKE_GPUS_ENV, INDEX_COLUMNS, ROUTES, SMALL_MILL_BALLS, SweepError
from .execute import plan_batches, run_sweep
from .files import SweepResult, format_grid, format_summary, is_complete, prepare, read_index, write_index
from .grid import expand_grid, is_sweep_file, load_sweep_file, parse_grid_arg, parse_values, run_id
from .worker import WorldSplitter, pick_device, run_batch

__all__ = ["expand_grid", "run_sweep", "run_id", "parse_grid_arg", "parse_values", "load_sweep_file",
           "is_sweep_file", "plan_batches", "batch_key", "pick_device", "run_batch", "WorldSplitter",
           "write_index", "read_index", "format_grid", "format_summary", "SweepResult", "SweepError",
           "INDEX_COLUMNS", "SMALL_MILL_BALLS", "prepare", "is_complete", "ROUTES", "FAIL_ENV", "FAKE_GPUS_ENV"]
