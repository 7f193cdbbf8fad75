"""Batches driven side by side by the members of one ``StreamShare`` (``warpmill.streams``)
give what each gives alone, take turns while they run, and a failing one leaves the others
to finish.  On the CPU a share has no streams, but its members hand the lock over at the
same points as on a GPU (reads of the state, a rebuild's row count, the sample thread);
the GPU's own check is in tests/test_cuda.py."""

import importlib
import threading

import numpy as np
import pytest

from helpers import scene
from warpmill.engine import Simulation
from warpmill.streams import StreamShare, quiet, run_side_by_side

run_mod = importlib.import_module("warpmill.run")

SHORT = {"mill.radius": 0.1, "media.diameter": 0.02, "time.settle": 0.01, "time.revolutions": 0.1,
         "time.steady_start_rev": 0.0, "time.sample_interval": 0.004, "run.events": True}


def _batches():
    return [[scene("2d", **{**SHORT, "mill.speed_percent_critical": p, "run.seed": k})
             for k, p in enumerate(speeds)] for speeds in ((50.0, 80.0), (65.0,), (30.0, 70.0, 90.0))]


def _job(scenes, tag, log):
    def job():
        sim = Simulation(scenes, threads=1)
        try:
            return run_mod.run(scenes, sim=sim, progress=lambda done, total: log.append(tag))
        finally:
            sim.close()
    job.tag = tag
    return job


def _in_time(fn, limit=300.0):
    """fn() on a thread, failing (not hanging) if it has not ended in ``limit`` s."""
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("out", fn()), daemon=True)
    t.start()
    t.join(limit)
    assert not t.is_alive(), "the members of the share never finished (a deadlock?)"
    return box["out"]


@pytest.mark.parametrize("lag", ["thread", "defer"])
def test_batches_side_by_side_give_what_each_gives_alone(monkeypatch, lag):
    monkeypatch.setattr(run_mod, "SAMPLE_LAG", lag)  # a GPU's ways: a sample thread's waits let go too
    log: list[str] = []
    alone = [_job(b, k, []) () for k, b in enumerate(_batches())]
    jobs = [_job(b, k, log) for k, b in enumerate(_batches())]
    out = _in_time(lambda: list(run_side_by_side("cpu", jobs, 2)))
    assert sorted(j.tag for j, _ in out) == [0, 1, 2]
    for job, res in out:
        assert not isinstance(res, BaseException), res
        ref = alone[job.tag]
        assert len(ref.series["time"]) > 10
        for k in run_mod.SERIES:
            np.testing.assert_array_equal(res.series[k], ref.series[k], err_msg=f"batch {job.tag}: {k}")
        for f in ref.events.dtype.names:
            np.testing.assert_array_equal(res.events[f], ref.events[f], err_msg=f"batch {job.tag}: {f}")
    # they took turns: the progress of batches 0 and 1 (the first two members) interleaves
    first = [t for t in log if t in (0, 1)]
    switches = sum(a != b for a, b in zip(first, first[1:]))
    assert switches >= 4, f"batches 0 and 1 ran one after the other ({switches} switches)"


def test_a_failing_member_leaves_the_others_to_finish():
    def bad():
        raise RuntimeError("injected")

    good = _job(_batches()[1], 1, [])
    out = _in_time(lambda: dict(run_side_by_side("cpu", [bad, good], 2)))
    assert isinstance(out[bad], RuntimeError)
    assert len(out[good].series["time"]) > 10


def test_a_share_hands_its_lock_over_only_at_waits():
    """Two members: the second cannot start until the first waits (``quiet``), and the
    first goes on only when the second waits in turn."""
    share = StreamShare("cpu")
    order = []

    def member(tag, rounds):
        with share.member():
            for k in range(rounds):
                order.append((tag, k))
                quiet("cpu")

    a = threading.Thread(target=member, args=("a", 3))
    b = threading.Thread(target=member, args=("b", 3))
    with share.lock:  # both start blocked at entry
        a.start()
        b.start()
        while len([t for t in threading.enumerate() if t in (a, b)]) < 2:
            pass
    a.join(30)
    b.join(30)
    assert not a.is_alive() and not b.is_alive()
    tags = [t for t, _ in order]
    assert sorted(tags) == ["a"] * 3 + ["b"] * 3
    assert sum(x != y for x, y in zip(tags, tags[1:])) >= 3, tags  # turns, not one after the other
    assert share.n_waits >= 6


@pytest.mark.parametrize("device", [None, "cpu"])
def test_outside_a_share_the_waits_do_nothing(device):
    quiet(device)  # no member: returns at once


@pytest.mark.parametrize("bad", ["0", "65", "six"])
def test_a_bad_streams_setting_stops_the_sweep_before_it_writes(tmp_path, monkeypatch, bad):
    from warpmill.sweep import run_sweep
    from warpmill.sweep.common import SweepError

    monkeypatch.setenv("WARPMILL_SWEEP_GPU_STREAMS", bad)
    with pytest.raises(SweepError, match="WARPMILL_SWEEP_GPU_STREAMS.*1 to 64"):
        run_sweep([scene("2d", **SHORT)], tmp_path / "sweep", workers=1, progress=False)
    assert not (tmp_path / "sweep").exists()
