"""The liner pass (``Features.liner_pass``): the balls near the liner get their whole forces in a
pass of their own before the step, so a GPU's step kernel is built without the liner's code.
The step of every ball must be the fused step's, bit for bit; the CPU runs the pass when asked
(with a full list or lanes), which makes it testable here.  On a GPU: tests/test_cuda.py."""

import numpy as np
import pytest

from helpers import assert_same_run, scene
from warpmill.engine import Simulation


def _turned(dim, pair_list, liner_pass, **engine):
    s = scene(dim, **{"mill.speed_percent_critical": 80.0, "run.events": True})
    sim = Simulation(s, pair_list=pair_list, liner_pass=liner_pass, threads=1, **engine)
    assert sim.features.liner_pass == liner_pass
    sim.step(500)
    sim.set_omega(s.omega())
    sim.step(1000)
    return sim


@pytest.mark.parametrize("dim,pair_list,engine", [("2d", "full", {}), ("slab", "lanes", {}),
                                                  ("3d", "lanes", {"device_loop": True})])
def test_liner_pass_gives_the_fused_step(dim, pair_list, engine):
    """Through settling, the drive's start and rebuilds (with lifters, end walls in 3D, the
    periodic slab, collision events), the state, accumulators and events of the fused step."""
    a, b = (_turned(dim, pair_list, lp, **engine) for lp in (False, True))
    assert a.n_rebuilds > 1 and b.launch_counts["liner"] == b.launch_counts["step"] > 0
    marked = b.walls.pass_step.numpy()
    assert 0 < np.count_nonzero(marked == b.step_index - 1) < b.model.n_balls  # some balls, not all
    assert_same_run(a, b)


def test_liner_pass_marks_restart_with_the_clock():
    """Overlap relaxation steps and then sets the step count back to 0: the liner pass's marks
    of those steps are cleared, or a ball marked at step k then would take stale forces at the
    new step k."""
    s = scene("2d")
    plain = Simulation(s)
    x = plain.state_numpy()[0]
    r, big_r = 0.5 * s.media.diameter, max(g.outer_radius for g in plain.model.liners)
    a = np.radians(15.0)  # on the shell between two lifters (30 degrees apart, one at 6 o'clock)
    x[0] = (big_r - r) * np.array([np.sin(a), -np.cos(a), 0.0])
    x[1] = x[0] + np.array([0.0, r, 0.0])  # two balls overlapping by half a diameter
    sim = Simulation(s, positions=x, pair_list="full", liner_pass=True)
    assert sim.step_index == 0 and sim.launch_counts["liner"] > 0  # relaxed with the pass
    assert np.all(sim.walls.pass_step.numpy() == -1)
    sim.step(1)
    assert sim.walls.pass_step.numpy()[0] == 0  # the ball on the shell is the pass's at step 0


def test_liner_pass_off_by_default_on_the_cpu_and_with_a_half_list():
    s = scene("2d")
    assert not Simulation(s).features.liner_pass
    assert not Simulation(s, liner_pass=True).features.liner_pass  # the half list's launches have no place
    assert not Simulation(s, pair_list="full", liner_pass=True, compile_out=("liner",)).features.liner_pass
    assert Simulation(s, pair_list="full", liner_pass=True).walls.pass_step.shape == (Simulation(s).model.n_balls,)
    assert Simulation(s).walls.pass_step.shape == (1,)
