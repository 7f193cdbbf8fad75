"""Steps replayed as a recorded graph against the same steps launched one by one.

A graph holds the ``check_every`` steps between two flag checks (CUDA graph on a
GPU, Warp's CPU graph on the CPU).  The slow, obvious oracle is the same schedule
launched step by step from Python (lazy flags, graphs off, ``steps_per_launch=1``): both must give
bit-identical states, accumulators and events, including across list rebuilds,
liner-slot growth, step counts that are not a multiple of the graph, and a change
of speed.
"""

import numpy as np
import pytest

import warpmill.engine
from helpers import assert_same_run, scene
from warpmill.engine import Simulation

DIMS = ["2d", "slab", "3d"]


def _pair(dim, pair_list=None, **fields):
    s = scene(dim, **{"run.events": True, **fields})
    a = Simulation(s, threads=1, graphs=True, pair_list=pair_list)
    b = Simulation(s, threads=1, graphs=False, lazy_flags=True, steps_per_launch=1, pair_list=pair_list)
    assert a.graphs and not b.graphs and a.check_every == b.check_every >= 2
    return s, a, b


@pytest.mark.parametrize("dim", DIMS)
def test_graph_replay_equals_step_by_step(dim):
    s, a, b = _pair(dim)
    for sim in (a, b):
        sim.step(1001)  # settling, not a multiple of the graph
        sim.set_omega(s.omega())
        sim.step(2 * sim.check_every + 3)
        sim.step(1500)
    assert a.graph_replays > 100 and b.graph_replays == 0
    assert a.n_rebuilds == b.n_rebuilds > 1
    assert_same_run(a, b)


def test_graph_replay_of_the_row_pass_equals_step_by_step():
    """A full list split over lanes (``pair_list="lanes"``): the graph holds the row pass
    before each step, as the launches one by one do."""
    s, a, b = _pair("slab", pair_list="lanes")
    for sim in (a, b):
        sim.step(801)
        sim.set_omega(s.omega())
        sim.step(900)
    assert a.graph_replays > 50 and a.launch_counts["rows"] == b.launch_counts["rows"] == 1701
    assert a.n_rebuilds == b.n_rebuilds > 1
    assert_same_run(a, b)


def test_graphs_cover_chunks_that_do_not_fit_the_check_interval():
    """A run steps in chunks to its next sample or frame, which rarely divide the flag-check
    interval K: each chunk still runs as graphs (of the steps to the next check, any length;
    odd ones end on the other State), bit-identical to step-by-step, with the step clock
    the kernels read (kept in the State) equal to the host's step count."""
    s, a, b = _pair("2d")
    k = a.check_every
    assert k >= 3
    for sim in (a, b):
        sim.set_omega(s.omega())
        sim.step(1)
        for n in (k + 1, 2 * k - 1, 7, 1, k, 3 * k + 2) * 8:
            sim.step(n)
        assert int(sim.state.clock.numpy()[0]) == sim.step_index
    assert a.step_index - a.graph_steps == 1  # only the first step (it loads the kernels)
    assert_same_run(a, b)


def test_graph_survives_slot_growth():
    s = scene("2d")
    a = Simulation(s, threads=1, graphs=True, liner_slots=1)
    b = Simulation(s, threads=1, graphs=False, lazy_flags=True, liner_slots=1, steps_per_launch=1)
    for sim in (a, b):
        sim.set_omega(s.omega())
        sim.step(6000)
    assert a.n_slot_overflows > 0 and a.n_slots == b.n_slots > 1
    assert_same_run(a, b)


def test_cpu_defaults_by_size(monkeypatch):
    """The CPU looks at the flags after every step by default (no lowered trigger), one thread
    or two, and runs no graphs unless asked; a launch of one thread makes SMALL_MILL_STEPS
    steps below SMALL_MILL_BALLS balls and STEPS_PER_LAUNCH at or above it (two threads:
    STEPS_PER_LAUNCH); graphs=True brings the lazy flags with it."""
    from warpmill.kernels.two_threads import STEPS_PER_LAUNCH

    s = scene("2d")
    n = Simulation(s, threads=1).model.n_balls
    monkeypatch.setattr(warpmill.engine, "SMALL_MILL_BALLS", n + 1)
    below = Simulation(s, threads=1)
    assert not below.graphs and not below.lazy_flags and below.check_every == 1
    assert below.steps_per_launch == warpmill.engine.SMALL_MILL_STEPS > STEPS_PER_LAUNCH
    two = Simulation(s, threads=2)
    assert not two.graphs and not two.lazy_flags and two.steps_per_launch == STEPS_PER_LAUNCH
    monkeypatch.setattr(warpmill.engine, "SMALL_MILL_BALLS", n)
    at = Simulation(s, threads=1)
    assert not at.graphs and not at.lazy_flags and at.steps_per_launch == STEPS_PER_LAUNCH
    g = Simulation(s, threads=1, graphs=True)
    assert g.graphs and g.lazy_flags and g.check_every > 1
    with pytest.raises(ValueError, match="lazy_flags"):
        Simulation(s, threads=1, graphs=True, lazy_flags=False)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="steps_per_launch"):
            Simulation(s, threads=1, steps_per_launch=bad)


def test_failed_capture_falls_back_to_plain_launches(monkeypatch):
    """Where graph capture fails (a device or driver without it), the simulation says so once
    and steps launch by launch, with the same result as without graphs."""
    import warp as wp

    s = scene("2d")
    ref = Simulation(s, threads=1, graphs=False, lazy_flags=True, steps_per_launch=1)

    class NoCapture:
        def __init__(self, *a, **k):
            raise RuntimeError("no graph capture here")

    monkeypatch.setattr(wp, "ScopedCapture", NoCapture)
    sim = Simulation(s, threads=1, graphs=True)
    with pytest.warns(RuntimeWarning, match="graph capture failed"):
        sim.step(500)
    assert not sim.graphs and sim.graph_replays == 0
    ref.step(500)
    for u, v in zip(sim.state_numpy(), ref.state_numpy()):
        np.testing.assert_array_equal(u, v)
