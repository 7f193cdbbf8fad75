"""Sweeps (warpmill.sweep, `warpmill sweep`): grid expansion and ids, Dask execution on a
LocalCluster, index, resume after a kill, retries of failing runs, batches equal to single
runs, worker-per-GPU pinning (with CPU workers standing in for GPUs)."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from warpmill import sweep
from warpmill.io import read_run
from warpmill.scene import SceneError, default_scene
from warpmill.sweep import expand_grid, run_id, run_sweep

TINY = ["time.revolutions=0.5", "time.settle=0.05", "time.steady_start_rev=0", "media.count=20",
        "time.steps_per_contact=10", "time.sample_interval=0.01"]  # few rows: RunWriter appends cost ~8 ms a row
ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def tiny(*extra):
    return default_scene().with_overrides(TINY + list(extra))


def cli(*args, timeout=120, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "warpmill.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env or ENV, **kw)


def index_rows(outdir):
    with open(os.path.join(outdir, "index.csv"), newline="") as f:
        return list(csv.DictReader(f))


# ----------------------------------------------------------------------------- grid
def test_expand_grid_product_order_and_stable_ids():
    grid = {"mill.speed_percent_critical": "60:80:10", "liner.profile": "45,90", "domain.dimension": ["2d", "slab"]}
    a = expand_grid(tiny(), grid, seeds=2)
    b = expand_grid(tiny(), grid, seeds=2)
    assert len(a) == 3 * 2 * 2 * 2
    ids = [run_id(s) for s in a]
    assert ids == [run_id(s) for s in b]  # stable
    assert len(set(ids)) == len(ids) and all(len(i) == 16 for i in ids)
    # the last axis varies fastest, seeds innermost
    assert [s.run.seed for s in a[:4]] == [0, 1, 0, 1]
    assert [s.domain.dimension for s in a[:4]] == ["2d", "2d", "slab", "slab"]
    assert [s.mill.speed_percent_critical for s in a[::8]] == [60.0, 70.0, 80.0]
    assert {s.liner.profile for s in a} == {"45", "90"}
    assert a[4].liner.dimensions() == (0.015, 0.020, 0.020, 90.0)  # a named profile refills its dimensions
    # the id is the hash of the canonical scene TOML: a reloaded scene has the same id
    s = a[5]
    assert run_id(type(s).from_dict(s.to_dict())) == run_id(s)
    assert run_id(s.with_overrides(["run.seed=7"])) != run_id(s)


def test_ranges_and_lists():
    assert sweep.parse_values("mill.speed_percent_critical", "10:100:10") == [float(x) for x in range(10, 101, 10)]
    assert sweep.parse_values("media.diameter", "0.01:0.03:0.005") == [0.01, 0.015, 0.02, 0.025, 0.03]
    assert sweep.parse_values("liner.count", "4:12:4") == [4, 8, 12]
    assert sweep.parse_values("liner.profile", "45,75,90") == ["45", "75", "90"]
    assert sweep.parse_values("run.device", "cuda:0,cuda:1") == ["cuda:0", "cuda:1"]
    assert sweep.parse_values("media.diameter", "[0.02, 0.03]") == [0.02, 0.03]
    assert sweep.parse_values("media.sizes", "[[0.02, 0.5], [0.03, 0.5]],[[0.03, 1.0]]") == [
        [[0.02, 0.5], [0.03, 0.5]], [[0.03, 1.0]]]
    assert sweep.parse_grid_arg("domain.dimension=2d,slab") == ("domain.dimension", ["2d", "slab"])
    with pytest.raises(SceneError, match=r"start:stop:step"):
        sweep.parse_values("mill.speed_percent_critical", "100:10:10")


@pytest.mark.parametrize("grid, match", [
    ({"mill.speedx": [1]}, r"grid key 'mill\.speedx': unknown setting.*allowed: mill\.radius"),
    ({"mill.speed_percent_critical": "100:500:100"}, r"mill\.speed_percent_critical.*\[0, 400\] % of critical"),
    ({"domain.dimension": "2d,4d"}, r"domain\.dimension.*'2d', 'slab', '3d'"),
    ({"media.diameter": [0.03, 0.5]}, r"media\.diameter.*\(0, 0\.2\) m"),
])
def test_bad_grid_raises_scene_error(grid, match):
    with pytest.raises(SceneError, match=match):
        expand_grid(tiny(), grid)


def test_bad_grid_cli_writes_nothing(tmp_path):
    out = tmp_path / "sw"
    p = cli("sweep", "--grid", "mill.speed_percent_critical=50,450", "--outdir", str(out), "--no-progress")
    assert p.returncode == 2
    assert "mill.speed_percent_critical" in p.stderr and "[0, 400]" in p.stderr
    assert not out.exists()


def test_sweep_file_and_dry_run(tmp_path):
    scene = tmp_path / "mill.toml"
    scene.write_text(tiny().to_toml())
    f = tmp_path / "study.toml"
    f.write_text('seeds = 2\n[base]\nscene = "mill.toml"\nmill.length = 0.2\n'
                 '[grid]\n"mill.speed_percent_critical" = "60:70:10"\nliner.profile = ["45", "90"]\n')
    base, grid, opts = sweep.load_sweep_file(f)
    assert base.mill.length == 0.2 and base.media.count == 20
    assert grid == {"mill.speed_percent_critical": "60:70:10", "liner.profile": ["45", "90"]}
    assert opts == {"seeds": 2}
    assert len(expand_grid(base, grid, opts["seeds"])) == 8
    out = tmp_path / "sw"
    p = cli("sweep", str(f), "--dry-run", "--outdir", str(out))
    assert p.returncode == 0, p.stderr
    assert "8 runs" in p.stdout and "dry run, nothing written" in p.stdout
    assert all(run_id(s) in p.stdout for s in expand_grid(base, grid, 2))
    assert not out.exists()


def test_plan_batches_groups_by_time_step_and_caps():
    scenes = expand_grid(tiny(), {"liner.profile": "45,75,90", "domain.dimension": "2d,slab"}, seeds=3)
    scenes += expand_grid(tiny("media.diameter=0.02"), {}, seeds=2)  # another time step
    pts = sweep.prepare(scenes, "/nonexistent")
    batches = sweep.plan_batches(pts, batch=4, n_workers=1)
    assert sorted(p.id for b in batches for p in b) == sorted(p.id for p in pts)
    for b in batches:
        assert len(b) <= 4
        assert len({sweep.batch_key(p.scene) for p in b}) == 1
    assert max(len(b) for b in batches) == 3  # 9 worlds of one key -> 3 batches of 3
    assert len(sweep.plan_batches(pts, batch=16, n_workers=8)) >= 8  # split to keep workers busy
    assert all(len(b) == 1 for b in sweep.plan_batches(pts, batch=1))


def test_plan_batches_balance_the_full_study_over_two_workers():
    """The reference study's ball-steps (balls x steps of each run, from its plan) are very
    uneven: the 10 mm runs at 10-40 % critical hold ~40 % of them.  Two workers that each take
    the next batch as they free up (the batches going out largest first) must end within
    a few per cent of each other, and no batch of several runs may exceed a sixth of the total."""
    from warpmill.plan import plan
    from warpmill.report.study import study_scenes

    pts = sweep.prepare(study_scenes(), "/nonexistent")
    cost = {p.id: p.n_balls * plan(p.scene).worlds[0].end_step for p in pts}
    total = sum(cost.values())
    batches = sweep.plan_batches(pts, batch=16, n_workers=2)
    assert sorted(p.id for b in batches for p in b) == sorted(cost)
    sizes = [sum(cost[p.id] for p in b) for b in batches]
    assert sizes == sorted(sizes, reverse=True)
    assert all(c <= total / 6 for b, c in zip(batches, sizes) if len(b) > 1)
    loads = [0, 0]
    for c in sizes:  # list scheduling, as the workers take them
        loads[loads.index(min(loads))] += c
    assert max(loads) <= 0.52 * total, [x / total for x in loads]
    one = sweep.plan_batches(pts, batch=256, n_workers=1)  # one worker (a GPU): one batch per key
    assert len(one) == len({sweep.batch_key(p.scene) for p in pts})


def test_local_workers_share_the_cores(monkeypatch):
    """A run that leaves its threads to the engine (run.threads = 0) gets one thread in a
    worker that has one core of its own (two workers on two cores), and the engine's choice
    where the worker has the machine."""
    from warpmill.sweep import worker

    seen = []

    class Stop(Exception):
        pass

    def fake(scenes, threads=None, **kw):
        seen.append(threads)
        raise Stop

    monkeypatch.setattr("warpmill.engine.Simulation", fake)
    runs = [{"id": "a", "scene": tiny(), "path": "/nonexistent/a.h5", "fail": None}]
    for cores in (1, None, 2):
        res = worker.run_batch({"runs": runs, "n_gpus": 0, "attempt": 1, "cores": cores})
        assert res[0]["status"] == "failed"
    assert seen == [1, None, None]
    pinned = [{**runs[0], "scene": tiny("run.threads=2")}]
    worker.run_batch({"runs": pinned, "n_gpus": 0, "attempt": 1, "cores": 1})
    assert seen[-1] is None  # a scene's own choice stands


def test_pick_device():
    assert sweep.pick_device("cpu", 3, 2, env={}) == "cpu"
    assert sweep.pick_device("cuda", 0, 2, env={}) == "cuda:0"
    assert sweep.pick_device("cuda", 3, 2, env={}) == "cuda:1"
    assert sweep.pick_device("cuda", "tcp://a:1", 2, env={}) == "cuda:0"
    assert sweep.pick_device("cuda:1", 0, 2, env={}) == "cuda:1"
    assert sweep.pick_device("cuda", 0, 2, env={"WARPMILL_DEVICE": "cuda:3"}) == "cuda:3"


# ----------------------------------------------------------------------------- running
def test_two_run_sweep_on_local_cluster(tmp_path):
    scenes = expand_grid(tiny(), {"mill.speed_percent_critical": [60, 70]})
    rows = run_sweep(scenes, tmp_path, workers=2, progress=False)
    assert rows.done == 2 and rows.failed == 0 and rows.skipped == 0
    files = sorted(os.listdir(tmp_path / "runs"))
    assert files == sorted(f"{run_id(s)}.h5" for s in scenes)
    idx = index_rows(tmp_path)
    assert [r["status"] for r in idx] == ["complete", "complete"]
    assert [float(r["mill.speed_percent_critical"]) for r in idx] == [60.0, 70.0]
    for r, s in zip(idx, scenes):
        assert r["id"] == run_id(s) and r["file"] == f"runs/{r['id']}.h5" and r["seed"] == "0"
        assert int(r["n_balls"]) == 20 and float(r["dt_s"]) == pytest.approx(s.time_step())
        for route in sweep.ROUTES:
            assert float(r[route + "_W"]) > 0 and float(r[route + "_W_per_m"]) > 0
        run = read_run(tmp_path / r["file"])
        assert run["status"] == "complete" and run["attrs"]["n_worlds"] == 1
        assert run["frames"]["positions"].shape[1:] == (20, 3)
        assert run["summary"]["id"] == r["id"]
        assert run["summary"]["power_torque_W"] == pytest.approx(float(r["power_torque_W"]), rel=1e-12)
    # again: both are skipped, the files are left alone
    mtimes = {f: os.stat(tmp_path / "runs" / f).st_mtime_ns for f in files}
    again = run_sweep(scenes, tmp_path, workers=2, progress=False)
    assert again.skipped == 2 and again.done == 0
    assert {f: os.stat(tmp_path / "runs" / f).st_mtime_ns for f in files} == mtimes
    assert [r["status"] for r in index_rows(tmp_path)] == ["complete", "complete"]


@pytest.mark.parametrize("workers", [1, 2])  # 1: in this process, without Dask; 2: a local Dask cluster
def test_failing_runs_are_retried_and_reported(tmp_path, monkeypatch, workers):
    scenes = expand_grid(tiny(), {"mill.speed_percent_critical": [50, 60, 70]})
    flaky = run_id(scenes[1])
    # 50 % always fails; the 60 % run fails on its first attempt only
    monkeypatch.setenv(sweep.FAIL_ENV, f"mill.speed_percent_critical=50; {flaky[:8]}@1")
    rows = run_sweep(scenes, tmp_path, workers=workers, batch=16, retries=2, progress=False)
    assert (rows.done, rows.failed) == (2, 1)
    idx = {r["mill.speed_percent_critical"]: r for r in index_rows(tmp_path)}
    bad, ok, good = idx["50.0"], idx["60.0"], idx["70.0"]
    assert bad["status"] == "failed" and bad["attempts"] == "3" and "injected failure" in bad["error"]
    assert ok["status"] == "complete" and ok["attempts"] == "2" and ok["error"] == ""
    assert good["status"] == "complete" and good["attempts"] == "1"
    assert not (tmp_path / "runs" / f"{bad['id']}.h5").exists()
    assert [f for f in os.listdir(tmp_path / "runs") if f.startswith(".")] == []  # no temporaries left


def test_fake_gpus_one_worker_per_device(tmp_path, monkeypatch):
    monkeypatch.setenv(sweep.FAKE_GPUS_ENV, "2")
    scenes = expand_grid(tiny('run.device="cuda"'), {"mill.speed_percent_critical": [60, 70, 80, 90]})
    rows = run_sweep(scenes, tmp_path, batch=1, progress=False)
    assert rows.done == 4
    devices = [r["device"] for r in index_rows(tmp_path)]
    assert set(devices) <= {"cuda:0", "cuda:1"}, devices
    run = read_run(tmp_path / rows[0]["file"])
    assert run["summary"]["device"] in ("cuda:0", "cuda:1")
    assert sweep.run_id(scenes[0]) == rows[0]["id"]  # the id is that of the unpinned scene


def _single_and_batch(tmp_path, scenes):
    one = []
    for k, s in enumerate(scenes):
        d = tmp_path / f"single{k}"
        d.mkdir()
        res = sweep.run_batch({"runs": [{"id": run_id(s), "scene": s, "path": str(d / "r.h5"), "fail": False}]})
        assert res[0]["status"] == "complete", res[0]["error"]
        one.append(read_run(d / "r.h5"))
    bdir = tmp_path / "batch"
    bdir.mkdir()
    spec = {"runs": [{"id": run_id(s), "scene": s, "path": str(bdir / f"{k}.h5"), "fail": False}
                     for k, s in enumerate(scenes)]}
    res = sweep.run_batch(spec)
    assert [r["status"] for r in res] == ["complete"] * len(scenes), [r["error"] for r in res]
    assert all(r["batch_size"] == len(scenes) for r in res)
    return one, [read_run(bdir / f"{k}.h5") for k in range(len(scenes))]


def test_batch_equals_single_runs(tmp_path):
    scenes = expand_grid(tiny('run.precision="float64"', "run.events=true"),
                         {"liner.profile": ["45", "90"]}, seeds=2)
    assert len({sweep.batch_key(s) for s in scenes}) == 1
    one, many = _single_and_batch(tmp_path, scenes)
    for a, b in zip(one, many):
        sa, sb = a["summary"], b["summary"]
        assert sb["batch_worlds"] == 4 and sa["n_balls"] == sb["n_balls"] == 20 and sa["steps"] == sb["steps"]
        # A batch rebuilds its list after any world's step that asks for it, so a world's neighbour order
        # and pair-sum cut change at other steps than alone: round-off (1e-16), grown by the charge's chaos
        # about x10 every 0.03 s. Measured on 2026-12-20 (the worst world): 8e-12 in kinetic energy at half
        # the run, 2e-7 at 80 %, 1.4e-2 at its end, 2.9e-3 in the mean torque power (impact-driven; 1e-5 in
        # the balance route). A world mixed up with another is O(1) from the start, and its powers 2-12 %
        # apart (another seed or lifter), so the first half is held to round-off and the means to 1 %.
        for route in sweep.ROUTES:
            for suffix in ("_W", "_W_per_m"):
                assert sb[route + suffix] == pytest.approx(sa[route + suffix], rel=1e-2), route
        for k in ("time", "power_torque", "kinetic_energy"):
            assert a["series"][k].shape == b["series"][k].shape
            early = slice(0, int(0.5 * len(a["series"][k])))
            np.testing.assert_allclose(b["series"][k][early], a["series"][k][early], rtol=1e-8, atol=1e-9)
        assert a["frames"]["positions"].shape == b["frames"]["positions"].shape
        early = slice(0, int(0.5 * len(a["frames"]["positions"])))
        np.testing.assert_allclose(b["frames"]["positions"][early], a["frames"]["positions"][early], atol=1e-9)
        r_mill = default_scene().mill.radius
        assert np.abs(b["frames"]["positions"][:, :, :2]).max() < r_mill  # the late frames: inside the mill
        np.testing.assert_allclose(a["model"]["radii"], b["model"]["radii"])
        # events: world-local numbering, same collisions
        ea, eb = a["events"], b["events"]
        assert sa["events"] == len(ea["t0"]) > 0 and sb["events"] == len(eb["t0"])
        assert len(eb["t0"]) == pytest.approx(len(ea["t0"]), rel=2e-2)
        assert (eb["world"] == 0).all() and eb["i"].max() < 20
        half = 0.5 * a["series"]["time"][-1]
        ea, eb = ({f: col[e["t1"] < half] for f, col in e.items()} for e in (ea, eb))  # ended in the first half
        assert len(ea["t0"]) == len(eb["t0"]) > 0
        key = lambda e: np.lexsort((e["j"], e["i"], e["kind"], np.round(e["t0"], 9)))  # noqa: E731
        oa, ob = key(ea), key(eb)
        for f in ("kind", "i", "j"):
            np.testing.assert_array_equal(ea[f][oa], eb[f][ob])
        np.testing.assert_allclose(eb["e_imp"][ob], ea["e_imp"][oa], rtol=1e-6, atol=1e-12)
    # different seeds fill different charges, the same seed fills the same one alone or in a batch
    assert not np.allclose(one[0]["frames"]["positions"][0], one[1]["frames"]["positions"][0])


def _complete_files(runs_dir):
    out = {}
    for f in os.listdir(runs_dir):
        if f.endswith(".h5") and not f.startswith("."):
            with h5py.File(runs_dir / f, "r") as h:
                status = h.attrs["status"]
            out[f] = (status, os.stat(runs_dir / f).st_mtime_ns)
    return out


def test_kill_and_resume(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", *[a for s in TINY for a in ("--set", s)], "--set", "time.revolutions=1",
            "--grid", "mill.speed_percent_critical=60:90:10", "--workers", "1", "--batch", "1",
            "--outdir", str(out), "--no-progress"]
    p = subprocess.Popen([sys.executable, "-m", "warpmill.cli", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=ENV, start_new_session=True)
    runs = out / "runs"
    t0 = time.time()
    try:
        while time.time() - t0 < 120:
            if runs.is_dir() and any(f.endswith(".h5") and not f.startswith(".") for f in os.listdir(runs)):
                break
            assert p.poll() is None, p.communicate()
            time.sleep(0.02)
        else:
            pytest.fail("no run finished in 120 s")
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the driver and its cluster's processes (its own session)
        p.wait()
    before = _complete_files(runs)
    assert 1 <= len(before) < 4
    assert all(status == "complete" for status, _ in before.values())  # nothing half-done looks finished
    done_before = {r["id"] for r in index_rows(out) if r["status"] == "complete"}
    assert done_before <= {f[:-3] for f in before}

    q = cli(*args)
    assert q.returncode == 0, q.stderr
    assert f"{len(before)} skipped" in q.stderr and f"{4 - len(before)} done" in q.stderr
    after = _complete_files(runs)
    assert len(after) == 4 and all(status == "complete" for status, _ in after.values())
    for f, (_, mtime) in before.items():
        assert after[f][1] == mtime  # the finished run was not run again
    idx = index_rows(out)
    assert [r["status"] for r in idx] == ["complete"] * 4
    assert [float(r["mill.speed_percent_critical"]) for r in idx] == [60.0, 70.0, 80.0, 90.0]
    assert not [f for f in os.listdir(runs) if f.startswith(".")]


def test_existing_scheduler_address(tmp_path):
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        scenes = expand_grid(tiny(), {}, seeds=2)
        rows = run_sweep(scenes, tmp_path, scheduler=cluster.scheduler_address, progress=False)
        assert rows.done == 2 and [r["status"] for r in rows] == ["complete", "complete"]
        assert [r["batch_size"] for r in rows] == [2, 2]  # two seeds of one mill: one batch of worlds
        assert len(cluster.scheduler_info["workers"]) == 1  # the cluster outlives the sweep
