"""Worlds of one batch never touch each other, whatever their number.

The oracle is per-world brute force: every pair of balls of one world within
contact distance must be in the Verlet list, and no pair of the list may join
two worlds.  A batch also equals its worlds run one by one (float64, where the
summation order of a ball's forces is the only difference).
"""

import numpy as np
import pytest

import warpmill.model
from helpers import batch_scenes, turn_and_check_worlds_apart
from warpmill.engine import Simulation

@pytest.mark.parametrize("max_cells", [None, 64])
def test_many_worlds_never_meet(monkeypatch, max_cells):
    """40 worlds; with max_cells = 64 the hash grid wraps so all worlds share its buckets."""
    if max_cells:
        monkeypatch.setattr(warpmill.model, "MAX_GRID_CELLS", max_cells)
    scenes = batch_scenes(40)
    sim = Simulation(scenes, threads=1)
    if max_cells:
        assert np.prod(sim.model.grid_dims) <= max_cells
    touching = turn_and_check_worlds_apart(sim, scenes, 3000, 4, 1000)
    assert touching > 40 * 10  # many contacts were checked


def test_64_worlds_equal_64_single_runs():
    scenes = batch_scenes(64)
    batch = Simulation(scenes, threads=1)
    batch.set_omega([s.omega() for s in scenes])
    batch.step(5000)
    xb = batch.state_numpy()[0]
    work_b = batch.take_accumulators()[0]
    bw = batch.model.ball_world
    for w, s in enumerate(scenes):
        one = Simulation(s, threads=1)
        one.set_omega(s.omega())
        one.step(5000)
        x1 = one.state_numpy()[0]
        np.testing.assert_allclose(xb[bw == w], x1, rtol=0, atol=1e-9, err_msg=f"world {w}")
        np.testing.assert_allclose(work_b[w], one.take_accumulators()[0][0], rtol=1e-9, err_msg=f"world {w}")


def test_thousand_worlds_2000_steps_never_meet():
    scenes = batch_scenes(1000)
    sim = Simulation(scenes)
    touching = turn_and_check_worlds_apart(sim, scenes, 3000, 4, 500)
    assert touching > 1000 * 10
    x = sim.state_numpy()[0]
    assert np.all(np.hypot(x[:, 0], x[:, 1]) < 0.1)  # every ball stays inside its own shell
