"""A batch of mills retires each world at its own end: no step is spent on a finished mill,
and each world ends exactly where it ends alone (float64; the oracle: the same scene run
alone)."""

import numpy as np
import pytest

from helpers import scene
from warpmill.engine import Simulation

SMALL = {"mill.radius": 0.1, "media.diameter": 0.02, "run.precision": "float64"}


@pytest.mark.parametrize("threads", [1, 2])
def test_run_retires_finished_worlds_and_each_ends_as_alone(threads):
    """A batch of mills of different speeds, longest run first: each world stops being stepped
    at its own end (so no step is spent on a finished mill) and ends where it ends alone,
    with the same collision events."""
    from warpmill.run import run

    short = {"time.settle": 0.02, "time.revolutions": 0.1, "time.steady_start_rev": 0.0,
             "time.sample_interval": 0.005, "run.events": True}
    scenes = [scene("2d", **{**SMALL, **short, "mill.speed_percent_critical": p, "run.seed": k})
              for k, p in enumerate((50.0, 70.0, 90.0))]
    sim = Simulation(scenes, threads=threads)
    res = run(scenes, sim=sim)
    bw = sim.model.ball_world
    assert sim.n_active == int(np.sum(bw == 0))  # only the longest is stepped at the end
    x_batch = sim.state_numpy()[0]
    for w, s in enumerate(scenes):
        one = Simulation(s, threads=1)
        alone = run(s, sim=one)
        assert one.step_index < sim.step_index or w == 0
        np.testing.assert_allclose(x_batch[bw == w], one.state_numpy()[0], rtol=0, atol=1e-9, err_msg=f"world {w}")
        ev_b = res.events[res.events["world"] == w]
        assert len(ev_b) == len(alone.events) > 0
        np.testing.assert_allclose(np.sort(ev_b["e_imp"]), np.sort(alone.events["e_imp"]), rtol=1e-6)
        assert ev_b["t1"].max() <= one.time + 1e-12  # a retired world's open events end at its end
