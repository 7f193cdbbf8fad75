"""A GPU run processes each sample (its row, the guards, the file) while the device makes the
next steps (``warpmill.run.Lag``: deferred to the engine's ``overlap`` call, or on a second
thread).  The oracle is the same run with
every sample processed at once, as on the CPU: the series, the steady state, the events
and the files must be identical, a retiring batch included, and a guard that trips in a
lagged sample must still stop the run with its message and the rows before it written."""

import importlib

import numpy as np
import pytest

from helpers import scene
from warpmill.engine import Simulation
from warpmill.guards import InstabilityError
from warpmill.io import RunWriter, read_run
from warpmill.sweep.worker import WorldSplitter

run_mod = importlib.import_module("warpmill.run")  # the module (``warpmill.run`` is also the function)

SHORT = {"mill.radius": 0.1, "media.diameter": 0.02, "time.settle": 0.02, "time.revolutions": 0.2,
         "time.steady_start_rev": 0.0, "time.sample_interval": 0.004, "time.frame_interval": 0.01,
         "run.events": True}


def _batch_run(tmp_path, tag, mode, monkeypatch, device="cpu"):
    monkeypatch.setattr(run_mod, "SAMPLE_LAG", mode)
    scenes = [scene("2d", **{**SHORT, "mill.speed_percent_critical": p, "run.seed": k, "run.device": device})
              for k, p in enumerate((50.0, 80.0))]
    sim = Simulation(scenes, threads=1)
    paths = [tmp_path / f"{tag}{w}.h5" for w in range(len(scenes))]
    split = WorldSplitter(sim.model, scenes, paths, run_mod.SERIES)
    res = run_mod.run(scenes, writer=split, sim=sim)
    for w in range(len(scenes)):
        split.finish(w, {"n": w})
    return res, [read_run(p) for p in paths]


@pytest.mark.parametrize("mode", ["defer", "thread"])
def test_lagged_samples_give_the_same_run_and_files(tmp_path, monkeypatch, mode):
    assert_same_lagged_runs(tmp_path, monkeypatch, mode, "cpu")


def assert_same_lagged_runs(tmp_path, monkeypatch, mode, device):
    """A batch run with its samples processed at once, and with ``mode``: the same series,
    steady state, events and files."""
    a, files_a = _batch_run(tmp_path, "a", "now", monkeypatch, device)
    b, files_b = _batch_run(tmp_path, "b", mode, monkeypatch, device)
    assert len(a.series["time"]) > 20
    for k in run_mod.SERIES:
        np.testing.assert_array_equal(a.series[k], b.series[k], err_msg=k)
    for sa, sb in zip(a.steady, b.steady, strict=True):
        assert sa.keys() == sb.keys()
        for k in sa:
            np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)  # (NaN stderr equal NaN)
    for f in a.events.dtype.names:
        np.testing.assert_array_equal(a.events[f], b.events[f], err_msg=f)
    for fa, fb in zip(files_a, files_b):
        assert len(fa["frames"]["time"]) > 5 and len(fa["events"]["t0"]) > 0
        for group in ("series", "frames", "events"):
            assert fa[group].keys() == fb[group].keys()
            for k in fa[group]:
                np.testing.assert_array_equal(fa[group][k], fb[group][k], err_msg=f"{group}/{k}")


@pytest.mark.parametrize("mode", ["defer", "thread"])
def test_guard_in_a_lagged_sample_stops_the_run(tmp_path, monkeypatch, mode):
    monkeypatch.setattr(run_mod, "SAMPLE_LAG", mode)
    tc = scene("2d").contact_time()
    s = scene("2d", **{"time.dt": 1.5 * tc, "time.force_dt": True, "time.settle": 0.3})
    path = tmp_path / "u.h5"
    sim = Simulation(s)
    with pytest.raises(InstabilityError, match=r"time\.dt <= t_c/10"):
        with RunWriter(path, s.to_toml(), s.to_dict(), {"radii": sim.model.radius}, 1,
                       series_names=run_mod.SERIES) as w:
            run_mod.run(s, writer=w, sim=sim)
    data = read_run(path)
    assert data["status"] == "interrupted"
    t = data["series"]["time"]
    assert len(t) >= 1 and np.all(np.diff(t) > 0)
