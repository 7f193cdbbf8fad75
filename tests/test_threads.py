"""One CPU thread against two, for every dimension, with collision events on,
through ``run()`` and through the CLI in a fresh process.

Every kernel is gather-only (thread i writes ball i only), so the split over two
threads must give bit-identical results.  The CLI case runs in a new process
because the crash it guards against happened at the first call of a kernel
(Warp's CPU JIT linking a kernel's code from two threads at once): inside this
test process the kernels may already have been called.
"""

import json

import numpy as np
import pytest

from helpers import scene
from warpmill.run import run

DIMS = ["2d", "slab", "3d"]
SHORT = {"time.settle": 0.02, "time.revolutions": 0.05, "time.steady_start_rev": 0.0,
         "time.steady_end_rev": 0.05, "time.sample_interval": 0.01, "run.events": True}


def _short(dim, threads):
    return scene(dim, **SHORT, **{"run.threads": threads})


def _sorted_events(ev):
    return np.sort(ev, order=["kind", "world", "i", "j", "t0"])


@pytest.mark.parametrize("dim", DIMS)
def test_run_one_and_two_threads_are_bit_identical(dim):
    one = run(_short(dim, 1))
    two = run(_short(dim, 2))
    assert one.summary["threads"] == 1 and two.summary["threads"] == 2
    assert len(one.series["time"]) >= 3
    for key, a in one.series.items():
        np.testing.assert_array_equal(a, two.series[key], err_msg=key)
    assert len(one.events) > 0
    ea, eb = _sorted_events(one.events), _sorted_events(two.events)
    for f in ea.dtype.names:
        np.testing.assert_array_equal(ea[f], eb[f], err_msg=f)


@pytest.mark.parametrize("dim", DIMS)
def test_cli_two_threads_runs_and_matches_one_thread(run_cli, dim, tmp_path):
    sets = [f"domain.dimension={dim}", "run.threads=2"]
    sets += [f"{k}={'true' if v is True else v}" for k, v in SHORT.items()]
    options = [a for s in sets for a in ("--set", s)]
    proc = run_cli("run", "--json", "--no-progress", "--out", tmp_path / "r.h5", *options)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    got = json.loads(proc.stdout)
    assert got["threads"] == 2
    ref = run(_short(dim, 1)).summary
    for key in ("power_torque_W", "power_balance_W", "power_dissipation_W", "steps", "events"):
        assert got[key] == ref[key], key
