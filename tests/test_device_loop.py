"""The device's own loop over pairs of steps (``Simulation(device_loop=True)``,
kernels/loop.py): the host looks at the flags only when the loop stops.  Its oracle is the
launch-a-step run that looks at the flags every two steps with the same lowered trigger: the
same steps, the same rebuilds, bit for bit (on the CPU the loop's condition is read on the
host; on a GPU it runs as one graph, tests/test_cuda.py)."""

import numpy as np
import pytest

from helpers import assert_same_run, scene
from warpmill.engine import Simulation
from warpmill.flags import LOOP_STEPS, iteration_steps


def _oracle_like(sim, b):
    """Make ``b`` look at its flags as the device loop of ``sim`` does: every 2 steps, its trigger."""
    b.check_every, b.trigger = sim.check_every, sim.trigger


@pytest.mark.parametrize("dim,pair_list,loop_steps", [("2d", "full", 2), ("slab", "full", 8), ("slab", "lanes", 4),
                                                       ("2d", "half", 8), ("3d", "lanes", None)])
def test_device_loop_equals_looks_every_iteration(dim, pair_list, loop_steps):
    """Iterations of 2, 4 or 8 steps (None: the default for the scene's K)."""
    s = scene(dim, **{"run.events": True})
    a = Simulation(s, threads=1, pair_list=pair_list, device_loop=True, loop_steps=loop_steps)
    b = Simulation(s, threads=1, pair_list=pair_list, lazy_flags=True, graphs=False, steps_per_launch=1,
                   neighbor="grid")  # the loop's build (the host's default for a small mill tests every pair)
    assert a.check_every == a.loop_steps == (loop_steps or iteration_steps(b.check_every))
    assert a.trigger == pytest.approx(0.5 * a.model.skin - a.loop_steps / b.check_every * (0.5 * b.model.skin - b.trigger))
    _oracle_like(a, b)
    for sim in (a, b):
        sim.step(1000)  # settling: the list is rebuilt many times
        sim.set_omega(s.omega())
        if sim is b:
            _oracle_like(a, b)
        sim.step(600)
        sim.step(8)
    assert a.n_rebuilds == b.n_rebuilds > 3
    assert a.launch_counts["step"] == b.launch_counts["step"] == 1608
    if pair_list == "half":  # the half list's pair order is the host's: the loop stops to rebuild
        assert a.loop_rebuilds == 0 and a.loop_stops >= a.n_rebuilds
    else:  # the loop rebuilds itself: it stops once a call (and for a rare drain or growth)
        assert a.loop_rebuilds > 3 and a.loop_stops < a.n_rebuilds
    assert_same_run(a, b)


def grow_and_retire(device: str, pair_list: str):
    """The loop's own rebuild with rows too short: two worlds placed on a sparse grid (no ball
    within reach of another, so rows of 2 suffice at the start) fall into a heap, a rebuild in
    the loop overflows, the loop stops, the host grows the rows and rebuilds from the list still
    current; with events, liner slot growth (1 slot) and a world retired mid-run.  Returns the
    device loop and its oracle after the same steps."""
    grid = np.array([(x, y, 0.0) for x in np.arange(-1.5, 2) * 0.07 for y in np.arange(-1.5, 2) * 0.07 - 0.04])
    scenes = [scene("2d", **{"run.events": True, "run.seed": k, "mill.speed_percent_critical": 60 + 10 * k,
                             "run.device": device}) for k in range(2)]
    kw = dict(positions=[grid, grid + [0.003, 0.0, 0.0]], threads=1, pair_list=pair_list, nbr_capacity=2,
              liner_slots=1, neighbor="grid")
    a = Simulation(scenes, device_loop=True, **kw)
    b = Simulation(scenes, lazy_flags=True, graphs=False, steps_per_launch=1, **kw)
    assert a.rebuild_in_loop and a.nbr_cap == 2
    _oracle_like(a, b)
    for sim in (a, b):
        sim.step(8000)  # 0.24 s: the balls land and heap
        sim.set_omega([s.omega() for s in scenes])
        if sim is b:
            _oracle_like(a, b)
        sim.step(2000)
        sim.set_active_worlds(1)
        sim.step(2000)
    assert a.nbr_cap == b.nbr_cap > 2 and a.n_slots == b.n_slots > 1
    assert a.n_rebuilds == b.n_rebuilds and a.loop_rebuilds > 50
    return a, b


@pytest.mark.parametrize("pair_list", ["full", "lanes"])
def test_device_loop_rebuild_grows_rows_and_retires_worlds(pair_list):
    """``grow_and_retire`` on the CPU: the oracle's run bit for bit."""
    assert_same_run(*grow_and_retire("cpu", pair_list))


def test_device_loop_makes_the_steps_asked_for():
    """Odd counts end with one plain step; the loop stops where it is told, rebuilds or not."""
    s = scene("2d")
    sim = Simulation(s, threads=1, device_loop=True, loop_steps=8)
    ref = Simulation(s, threads=1, pair_list="half", steps_per_launch=1)
    for n in (1, 2, 7, 30, 3, 5, 4):
        sim.step(n)
        ref.step(n)
    assert sim.step_index == ref.step_index == 52
    np.testing.assert_allclose(sim.state_numpy()[0], ref.state_numpy()[0], rtol=0, atol=1e-6)


def test_loop_steps_are_the_most_the_lazy_interval_allows():
    """The iteration's travel lowers the trigger no more than the lazy flags' K does."""
    assert [iteration_steps(k) for k in (1, 2, 3, 4, 7, 8, 13, 64)] == [2, 2, 2, 4, 4, 8, 8, 8]
    assert LOOP_STEPS == (2, 4, 8)
    s = scene("2d")
    for bad in (3, 0, 16, True, "4"):
        with pytest.raises(ValueError, match=f"loop_steps = {bad!r}: allowed 2, 4, 8"):
            Simulation(s, threads=1, device_loop=True, loop_steps=bad)


def test_device_loop_refuses_two_threads_and_the_pipeline():
    s = scene("2d")
    with pytest.raises(ValueError, match="device_loop=True runs on one thread"):
        Simulation(s, threads=2, device_loop=True)
    with pytest.raises(ValueError, match="no pipelined look"):
        Simulation(s, threads=1, lazy_flags=True, pipeline=True, device_loop=True)


@pytest.mark.parametrize("dim,pair_list,threads", [("2d", "half", 1), ("slab", "half", 2), ("slab", "full", 1),
                                                    ("3d", "lanes", 1)])
def test_tables_stored_by_columns_run_as_by_rows(dim, pair_list, threads):
    """``list_layout="columns"`` stores the list rows and liner slots column by column (for a
    GPU's coalesced reads): the same run bit for bit, through row growth (a capacity of 2),
    slot growth (1 slot, in 3D), events and a world retired."""
    scenes = [scene(dim, **{"run.events": True, "run.seed": k, "mill.speed_percent_critical": 60 + 10 * k})
              for k in range(2)]
    sims = [Simulation(scenes, threads=threads, pair_list=pair_list, nbr_capacity=2, liner_slots=1, list_layout=lay)
            for lay in ("rows", "columns")]
    assert sims[1].threads == threads
    assert sims[1].lists[0].nbr.is_contiguous is False and sims[0].lists[0].nbr.is_contiguous
    for sim in sims:
        sim.step(1200)
        sim.set_omega([s.omega() for s in scenes])
        sim.step(300)
        sim.set_active_worlds(1)
        sim.step(300)
    a, b = sims
    assert a.nbr_cap == b.nbr_cap > 2 and a.n_slots == b.n_slots
    if dim == "3d":  # shell and end wall at once: the one slot grew
        assert b.n_slots > 1
    assert not b.lists[b.nlist].nbr.is_contiguous and not b.walls.wall_hist.is_contiguous
    assert a.pair_springs().keys() == b.pair_springs().keys()
    assert_same_run(a, b)
    with pytest.raises(ValueError, match="list_layout = 'diagonal': allowed 'rows', 'columns'"):
        Simulation(scenes[0], list_layout="diagonal")


def test_gpu_engine_defaults_from_the_environment(monkeypatch):
    """WARPMILL_GPU_ENGINE sets a GPU's engine defaults (the CPU ignores it); a bad entry names
    the variable, the key and the allowed values."""
    from warpmill.gpu_defaults import GPU_ENGINE_ENV, gpu_engine_defaults

    monkeypatch.delenv(GPU_ENGINE_ENV, raising=False)
    assert gpu_engine_defaults() == {}
    monkeypatch.setenv(GPU_ENGINE_ENV, " pair_list=lanes, device_loop=1 ,list_layout=columns, loop_steps=8")
    assert gpu_engine_defaults() == {"pair_list": "lanes", "device_loop": True, "list_layout": "columns",
                                     "loop_steps": 8}
    sim = Simulation(scene("2d"), threads=1)  # the CPU keeps its own defaults
    assert sim.half_list and not sim.device_loop and sim.list_layout == "rows"
    for bad, msg in (("pair_list=half", "pair_list = 'half'; allowed: full, lanes"),
                     ("device_loop=yes", "device_loop = 'yes'; allowed: 0, 1"),
                     ("loop_steps=3", "loop_steps = '3'; allowed: 2, 4, 8"),
                     ("threads=2", "'threads' is not an engine option")):
        monkeypatch.setenv(GPU_ENGINE_ENV, bad)
        with pytest.raises(ValueError, match=f"WARPMILL_GPU_ENGINE: {msg}"):
            gpu_engine_defaults()


def test_one_thread_options_take_one_thread_when_the_threads_are_auto():
    """A mill big enough for two CPU threads gets one with the device loop or the lanes when
    the threads are left to the engine (run.threads = 0), and an error only when two are asked."""
    import os

    from warpmill.engine import TWO_THREAD_MIN_BALLS

    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: the engine never picks two threads")
    s = scene("slab", **{"domain.slab_thickness": 0.2, "media.diameter": 0.01, "run.threads": 0})
    assert Simulation(s).threads == 2 and Simulation(s).model.n_balls >= TWO_THREAD_MIN_BALLS
    assert Simulation(s, device_loop=True).threads == 1
    assert Simulation(s, pair_list="lanes").threads == 1
    with pytest.raises(ValueError, match="pair_list = 'lanes' runs on one thread"):
        Simulation(s, pair_list="lanes", threads=2)


def test_gpu_pair_list_default_by_size():
    """A GPU lists the pairs of a 2D batch by lanes below GPU_LANES_MAX_BALLS balls and in full
    rows at or above it, a slab's or 3D mill's by lanes at any size; the environment's choice
    wins on both sides."""
    from warpmill.gpu_defaults import GPU_LANES_MAX_BALLS, gpu_pair_list

    assert gpu_pair_list(1, {}, 2) == gpu_pair_list(GPU_LANES_MAX_BALLS - 1, {}, 2) == "lanes"
    assert gpu_pair_list(GPU_LANES_MAX_BALLS, {}, 2) == gpu_pair_list(10**6, {}, 2) == "full"
    assert gpu_pair_list(1, {}, 3) == gpu_pair_list(GPU_LANES_MAX_BALLS, {}, 3) == gpu_pair_list(10**6, {}, 3) == "lanes"
    assert gpu_pair_list(10, {"pair_list": "full"}, 3) == "full"
    assert gpu_pair_list(10**6, {"pair_list": "lanes"}, 2) == "lanes"


@pytest.mark.parametrize("dim,pair_list", [("2d", "half"), ("3d", "full")])
def test_device_loop_of_eight_steps_keeps_its_margin(dim, pair_list):
    """An iteration of 8 steps looks at the flags after its last step only: at every look, no
    ball has moved half the skin since the list was built (the trigger is lowered by the
    iteration's travel) and the list holds every touching pair (a fast mill)."""
    from helpers import untracked_touching_pairs

    s = scene(dim, **{"mill.speed_percent_critical": 90.0})
    sim = Simulation(s, threads=1, pair_list=pair_list, device_loop=True, loop_steps=8)
    moves = []
    look = sim._check_flags

    def checked():
        x = sim.state_numpy()[0]
        moves.append(np.linalg.norm(x - sim.walls.x_build.numpy(), axis=1).max())
        assert moves[-1] <= 0.5 * sim.model.skin
        assert not untracked_touching_pairs(sim).any()
        look()

    sim._check_flags = checked
    sim.set_omega(s.omega())
    for _ in range(20):
        sim.step(8 * 13)
    assert sim.n_rebuilds > 3 and max(moves) > sim.trigger  # looks came after balls had crossed the trigger
