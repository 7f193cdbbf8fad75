"""The device's own loop over pairs of steps (``Simulation(device_loop=True)``,
kernels/loop.py): the host looks at the flags only when the loop stops.  Its oracle is the
launch-a-step run that looks at the flags every two steps with the same lowered trigger: the
same steps, the same rebuilds, bit for bit (on the CPU the loop's condition is read on the
host; on a GPU it runs as one graph, tests/test_cuda.py)."""

import numpy as np
import pytest

from helpers import assert_same_run, scene
from warpmill.engine import Simulation


def _oracle_like(sim, b):
    """Make ``b`` look at its flags as the device loop of ``sim`` does: every 2 steps, its trigger."""
    b.check_every, b.trigger = sim.check_every, sim.trigger


@pytest.mark.parametrize("dim,pair_list", [("2d", "full"), ("slab", "full"), ("slab", "lanes"), ("2d", "half")])
def test_device_loop_equals_looks_every_two_steps(dim, pair_list):
    s = scene(dim, **{"run.events": True})
    a = Simulation(s, threads=1, pair_list=pair_list, device_loop=True)
    b = Simulation(s, threads=1, pair_list=pair_list, lazy_flags=True, graphs=False, steps_per_launch=1)
    assert a.check_every == 2 and a.trigger < 0.5 * a.model.skin
    _oracle_like(a, b)
    for sim in (a, b):
        sim.step(1000)  # settling: the list is rebuilt many times
        sim.set_omega(s.omega())
        if sim is b:
            _oracle_like(a, b)
        sim.step(600)
        sim.step(2)
    assert a.n_rebuilds == b.n_rebuilds > 3
    assert a.launch_counts["step"] == b.launch_counts["step"] == 1602
    assert_same_run(a, b)


def test_device_loop_makes_the_steps_asked_for():
    """Odd counts end with one plain step; the loop stops where it is told, rebuilds or not."""
    s = scene("2d")
    sim = Simulation(s, threads=1, device_loop=True)
    ref = Simulation(s, threads=1, pair_list="half", steps_per_launch=1)
    for n in (1, 2, 7, 30, 3):
        sim.step(n)
        ref.step(n)
    assert sim.step_index == ref.step_index == 43
    np.testing.assert_allclose(sim.state_numpy()[0], ref.state_numpy()[0], rtol=0, atol=1e-6)


def test_device_loop_refuses_two_threads_and_the_pipeline():
    s = scene("2d")
    with pytest.raises(ValueError, match="device_loop=True runs on one thread"):
        Simulation(s, threads=2, device_loop=True)
    with pytest.raises(ValueError, match="no pipelined look"):
        Simulation(s, threads=1, lazy_flags=True, pipeline=True, device_loop=True)
