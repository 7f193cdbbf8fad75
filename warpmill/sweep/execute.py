"""Running a sweep: batching of small mills (``plan_batches``), the injected-failure test
hook, and ``run_sweep``, which runs the batches on Dask (a LocalCluster, one worker per
GPU for a CUDA sweep, or an existing scheduler) with retries and keeps index.csv current."""

from __future__ import annotations

import math
import os
import sys
import time
import uuid

import numpy as np

from ..plan import batch_key, end_step
from ..scene import SceneError
from ..scene_rules import get_field, parse_value
from .common import FAIL_ENV, SMALL_MILL_BALLS, STREAMS_ENV, SweepError
from .files import SweepResult, _base_row, _file_state, _fill_result, _lock, prepare, write_index
from .grid import _grid_keys, _rule
from .worker import _error_text, local_gpu_count, run_batch


# ----------------------------------------------------------------------------- planning
BATCHES_PER_WORKER = 3
"""With several workers, no batch holds more than 1 / (this x workers) of the sweep's
ball-steps, so the workers end close together (the batches go out largest first)."""


STREAMS_PER_GPU = 2
"""A CUDA sweep on one GPU runs up to this many batches side by side, each on its own
stream (``warpmill.streams``); ``WARPMILL_SWEEP_GPU_STREAMS=N`` (or this) sets N.  A study
batch is bound by the latency of a step (16-26 us a step of its slowest world on an H100,
whether it holds 1 600 balls or 14 000), not by the card, so a second batch beside it fills
some of the idle card.  Measured on the full reference study (168 runs in six batches,
``warpmill report --run-study --device cuda``) on one H100 on 2026-12-22 at c223520:

- one after another, Warp's kernel cache cold: batches 238.5 + 119.2 + 78.6 + 52.0 + 48.0 +
  56.7 s (2d 10/15/20/30 mm, slab, 3d), about 600 s of sweep and 620 s in all (the call was
  cut at 585 s in the 3d batch; resumed, that batch took 56.7 s);
- two side by side, the kernel cache warm from those calls: 515 s of sweep, 536.6 s in all
  (each batch stretched 1.4-1.9x: 10 mm 335.8 s, 15 mm 242.0, 20 mm 152.7, 30 mm 96.4, slab
  88.4, 3d 76.7); the same powers, bit for bit, as one after another;
- six side by side (the earlier default; 9ae2f22, the same day): after 440 s only 132 runs
  had ended, every batch stretched 2.7-6x, the 10 mm batch not ended.

The study cut short (``benchmarks/gpu_profile.py --side``) favours six (12.07 s against
18.73 s one after another, H200), but its batches are too short for the 10 mm batch's long
tail to count; the full study decides.  Three side by side are not measured."""


def streams_per_gpu() -> int:
    """``STREAMS_PER_GPU``, or the WARPMILL_SWEEP_GPU_STREAMS environment variable (1 to 64)."""
    raw = os.environ.get(STREAMS_ENV)
    if raw is None:
        return STREAMS_PER_GPU
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if not 1 <= n <= 64:
        raise SweepError(f"{STREAMS_ENV}={raw!r}: must be an integer from 1 to 64 (batches side by side on one GPU)")
    return n


def run_cost(it) -> int:
    """Ball-steps of one run (its balls x its end step): what it costs a CPU worker."""
    return int(it.n_balls) * int(end_step(it.scene))


def plan_batches(items, batch: int = 16, n_workers: int = 1) -> list[list]:
    """Group items (objects with .scene and .n_balls) into batches: small mills with equal
    ``batch_key``, runs of like length together (longest first), at most ``batch`` per
    batch.  With one worker (a GPU) a key's runs are cut into near-equal chunks.  With
    several, a batch also holds at most 1 / (BATCHES_PER_WORKER x workers) of all the
    ball-steps (``run_cost``; a world retires at its own end, so a batch costs about the
    sum of its worlds'), and the batches come largest first, so that workers taking the
    next batch as they free up end together; batches are split further while there are
    fewer of them than workers.  Large mills run alone."""
    groups: dict = {}
    out = []
    for it in items:
        key = batch_key(it.scene)
        if it.n_balls > SMALL_MILL_BALLS or batch <= 1 or key is None:
            out.append([it])
        else:
            groups.setdefault(key, []).append(it)

    def chunks(its, k):
        q, r = divmod(len(its), k)
        cuts = np.cumsum([0] + [q + (i < r) for i in range(k)])
        return [its[a:b] for a, b in zip(cuts[:-1], cuts[1:])]

    cap = math.inf
    if n_workers > 1:
        cap = sum(run_cost(it) for it in items) / (BATCHES_PER_WORKER * n_workers)
    for its in groups.values():
        its.sort(key=lambda it: -end_step(it.scene))  # runs of like length share a batch
        for part in chunks(its, math.ceil(len(its) / batch)):
            cur, cost = [], 0
            for it in part:
                if cur and cost + run_cost(it) > cap:
                    out.append(cur)
                    cur, cost = [], 0
                cur.append(it)
                cost += run_cost(it)
            out.append(cur)
    while len(out) < n_workers:
        big = max(range(len(out)), key=lambda i: len(out[i]), default=None)
        if big is None or len(out[big]) < 2:
            break
        out[big:big + 1] = chunks(out[big], 2)
    if n_workers > 1:
        out.sort(key=lambda b: -sum(run_cost(it) for it in b))  # largest first
    return out


def _fail_rules():
    text = os.environ.get(FAIL_ENV, "").strip()
    rules = []
    for part in filter(None, (p.strip() for p in text.split(";"))):
        pat, _, n = part.partition("@")
        rules.append((pat.strip(), int(n) if n.strip() else None))
    return rules


def _injected(rules, pt, attempt):
    for pat, n in rules:
        if n is not None and attempt > n:
            continue
        if "=" in pat:
            key, _, raw = pat.partition("=")
            key = key.strip()
            try:
                val = get_field(pt.scene, key)
                want = parse_value(raw.strip(), _rule(key))
            except (AttributeError, SceneError):
                continue
            if val == want or str(val) == str(want):
                return True
        elif pt.id.startswith(pat):
            return True
    return False


# ----------------------------------------------------------------------------- running
def run_sweep(scenes, outdir, scheduler=None, workers=None, batch=16, retries=2, progress=True,
              keys=None) -> SweepResult:
    """Run the scenes of a sweep into ``outdir`` (see the ``warpmill.sweep`` doc) and return the index rows.

    scheduler: None (a LocalCluster of processes on this machine) or a Dask scheduler
    address ("tcp://host:port"), or a ``distributed.Client``; workers: processes of the
    local cluster (default: the number of cores; one per GPU for a CUDA sweep; one worker,
    and so a CUDA sweep on a one-GPU machine, runs in this process, without Dask); batch:
    most worlds per batch; retries: extra attempts of a failed run; progress: a tqdm bar
    over runs on stderr; keys: the grid keys for the index columns (default: the
    settings that differ between the scenes)."""
    t0 = time.perf_counter()
    scenes = list(scenes)
    batch = int(batch)
    retries = int(retries)
    if batch < 1:
        raise SceneError(f"batch = {batch!r}: must be an integer >= 1")
    if retries < 0:
        raise SceneError(f"retries = {retries!r}: must be an integer >= 0")
    streams_per_gpu()  # a bad WARPMILL_SWEEP_GPU_STREAMS stops the sweep before it writes anything
    if workers is not None and int(workers) < 1:
        raise SceneError(f"workers = {workers!r}: must be an integer >= 1")
    outdir = os.fspath(outdir)
    points = prepare(scenes, outdir)
    keys = list(keys) if keys is not None else _grid_keys([p.scene for p in points])
    keys = [k for k in keys if k != "run.seed"]
    fail_rules = _fail_rules()
    cuda = any(p.scene.run.device != "cpu" for p in points)
    n_gpus, fake = (0, False)
    if cuda and scheduler is None:
        n_gpus, fake = local_gpu_count()
        if n_gpus == 0:
            raise SweepError("run.device = 'cuda': no CUDA device on this machine; use run.device = \"cpu\" "
                             "(--device cpu) or a --scheduler whose workers have GPUs")
    os.makedirs(os.path.join(outdir, "runs"), exist_ok=True)
    lock = _lock(outdir)
    index_path = os.path.join(outdir, "index.csv")
    result = SweepResult()
    result.index_path, result.outdir = index_path, outdir
    try:
        for f in os.listdir(os.path.join(outdir, "runs")):  # temporaries of killed runs
            if f.startswith(".") and ".h5.tmp-" in f:
                try:
                    os.remove(os.path.join(outdir, "runs", f))
                except OSError:
                    pass
        pending = []
        for pt in points:
            status, summary = _file_state(pt.path)
            if status == "complete":
                pt.row = _base_row(pt, keys, "complete")
                pt.row["skipped"] = True
                _fill_result(pt.row, summary)
                result.skipped += 1
            else:
                pt.row = _base_row(pt, keys, "pending")
                pending.append(pt)
        rows = lambda: [p.row for p in points]  # noqa: E731
        write_index(index_path, rows(), keys)
        if pending:
            _execute(pending, scheduler, workers, batch, retries, progress, n_gpus, fake, cuda, fail_rules,
                     lambda: write_index(index_path, rows(), keys), len(points), result.skipped)
    finally:
        try:
            os.remove(lock)
        except OSError:
            pass
    result.extend(p.row for p in points)
    result.done = sum(1 for p in points if p.row["status"] == "complete" and not p.row.get("skipped"))
    result.failed = sum(1 for p in points if p.row["status"] == "failed")
    result.pending = sum(1 for p in points if p.row["status"] == "pending")
    result.wall_time_s = time.perf_counter() - t0
    return result


def _execute(pending, scheduler, workers, batch, retries, progress, n_gpus, fake, cuda, fail_rules, save,
             total, skipped):
    """Run the pending points: in this process when one local worker is asked for or one GPU
    is used (``workers=1``, or a CUDA sweep on a machine with one GPU: Dask only adds start-up
    and transfers there), else on Dask (a LocalCluster, or the given scheduler)."""
    n_local = int(workers) if workers else (os.cpu_count() or 1)
    if cuda:
        n_local = min(n_local, n_gpus) if workers else n_gpus
    by_id = {p.id: p for p in pending}
    # local CPU workers share the cores: a run left to choose (run.threads = 0) gets its share,
    # so two workers on two cores do not each start two threads that spin at a barrier
    cores_each = max(1, (os.cpu_count() or 1) // n_local) if (scheduler is None and not cuda and n_local > 1) \
        else None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=skipped, unit="run", desc="warpmill sweep", file=sys.stderr,
                   dynamic_ncols=sys.stderr.isatty(), mininterval=0.2 if sys.stderr.isatty() else 5.0)

    def spec_of(batch_pts):
        for p in batch_pts:
            p.attempts += 1
            p.row["attempts"] = p.attempts
        return {"runs": [{"id": p.id, "scene": p.scene, "path": p.path,
                          "fail": _injected(fail_rules, p, p.attempts)} for p in batch_pts],
                "n_gpus": n_gpus if scheduler is None else 0, "fake_gpus": fake, "cores": cores_each,
                "attempt": max(p.attempts for p in batch_pts)}

    def finish(results):
        """Book a batch's results; returns the points to retry (world by world)."""
        retry = []
        for r in results:
            p = by_id[r["id"]]
            if r["status"] == "complete":
                p.row["status"], p.row["error"] = "complete", ""
                _fill_result(p.row, r["summary"])
                if bar is not None:
                    bar.update(1)
            elif p.attempts <= retries:
                p.row["error"] = r.get("error", "")
                retry.append(p)
            else:
                p.row["status"], p.row["error"] = "failed", r.get("error", "")
                p.row["device"] = r.get("device", p.row["device"])
                if bar is not None:
                    bar.update(1)
        save()
        return retry

    try:
        if scheduler is None and n_local == 1:
            queue = plan_batches(pending, batch, 1)
            side = min(streams_per_gpu(), len(queue)) if (cuda and not fake) else 1
            if side > 1:  # batches side by side on the GPU, one stream each (warpmill.streams)
                from ..streams import run_side_by_side

                while queue:
                    specs, queue = [spec_of(b) for b in queue], []
                    for _spec, results in run_side_by_side(specs[0]["runs"][0]["scene"].run.device,
                                                           (lambda s=s: run_batch(s) for s in specs), side):
                        if isinstance(results, BaseException):
                            raise results
                        queue.extend([p] for p in finish(results))
            while queue:
                queue.extend([p] for p in finish(run_batch(spec_of(queue.pop(0)))))
        else:
            _execute_dask(pending, scheduler, n_local, batch, cuda, spec_of, finish)
    finally:
        if bar is not None:
            bar.close()
        save()


def _execute_dask(pending, scheduler, n_local, batch, cuda, spec_of, finish):
    import logging

    from distributed import Client, LocalCluster, as_completed

    cluster = None
    own_client = True
    if scheduler is None:
        kw = {"resources": {"GPU": 1}} if cuda else {}
        n = max(1, min(n_local, len(pending)))
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR, **kw)
        client = Client(cluster)
        gpu_resource = cuda
    elif isinstance(scheduler, Client):
        client, own_client = scheduler, False
    else:
        try:
            client = Client(scheduler, timeout=30)
        except OSError as e:
            raise SweepError(f"--scheduler {scheduler}: cannot connect: {e}") from None
    try:
        info = client.scheduler_info()["workers"]
        n_workers = max(1, len(info))
        if scheduler is not None:
            gpu_resource = cuda and any(w.get("resources", {}).get("GPU") for w in info.values())

        def submit(batch_pts, ac=None):
            fut = client.submit(run_batch, spec_of(batch_pts), pure=False, key=f"warpmill-batch-{uuid.uuid4().hex}",
                                resources={"GPU": 1} if gpu_resource else None)
            fut.warpmill_ids = [p.id for p in batch_pts]
            if ac is not None:
                ac.add(fut)
            return fut

        futs = [submit(b) for b in plan_batches(pending, batch, n_workers)]
        ac = as_completed(futs)
        try:
            for fut in ac:
                try:
                    results = fut.result()
                except Exception as e:  # noqa: BLE001  (a killed worker, a lost task, ...)
                    results = [{"id": i, "status": "failed", "error": _error_text(e), "summary": None}
                               for i in fut.warpmill_ids]
                for p in finish(results):  # a failed batch is retried world by world
                    submit([p], ac)
        finally:
            for f in futs:
                f.cancel()
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
