"""Stability: a step above the limit is refused, or, when forced, watched and stopped
with a message naming the cause and the step to use, the data written until then intact."""

import numpy as np
import pytest

from helpers import scene
from warpmill.guards import InstabilityError
from warpmill.io import read_run
from warpmill.run import run
from warpmill.scene import SceneError


def test_unstable_step_refused_by_default():
    s = scene("2d")
    tc = s.contact_time()
    with pytest.raises(SceneError, match=r"time\.dt.*t_c/10"):
        scene("2d", **{"time.dt": tc / 2})


def test_forced_unstable_step_is_stopped_with_cause():
    s0 = scene("2d")
    tc = s0.contact_time()
    s = scene("2d", **{"time.dt": 1.5 * tc, "time.force_dt": True, "time.settle": 0.3})
    with pytest.raises(InstabilityError, match=r"time\.dt <= t_c/10"):
        run(s)


def test_forced_unstable_cli_keeps_the_file(run_cli, tmp_path):
    tc = scene("2d").contact_time()
    out = tmp_path / "u.h5"
    p = run_cli("run", "--no-progress", "--out", out, "--set", f"time.dt={1.5 * tc}", "--set", "time.force_dt=true",
                "--set", "time.settle=0.3")
    assert p.returncode == 3, p.stderr
    assert "unstable" in p.stderr and "t_c/10" in p.stderr
    data = read_run(out)
    assert data["status"] == "unstable"
    assert len(data["series"]["time"]) >= 1


def test_stable_forced_step_runs():
    """force_dt with a step that is merely coarse (t_c/8) still runs, watched, without tripping."""
    tc = scene("2d").contact_time()
    s = scene("2d", **{"time.dt": tc / 8, "time.force_dt": True, "time.revolutions": 1.0,
                       "time.steady_start_rev": 0.0, "time.settle": 0.2})
    res = run(s)
    assert np.isfinite(res.steady[0]["power_torque"])
