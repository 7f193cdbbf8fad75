"""The CUDA path gives the CPU's answers (skipped without a CUDA device)."""

import warnings

import numpy as np
import pytest
import warp as wp

from helpers import (analytic_contact_time, head_on_impact, scene, sphere_mass, untracked_touching_pairs,
                     watch_late_looks)
from warpmill.engine import Simulation
from warpmill.run import run

wp.init()
pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device"),
]


@pytest.mark.parametrize("dim", ["2d", "slab", "3d"])
def test_cpu_and_cuda_agree_on_one_seed(dim):
    out = []
    for dev in ("cpu", "cuda:0"):
        s = scene(dim, **{"run.device": dev})
        sim = Simulation(s, threads=1)
        sim.set_omega(s.omega())
        sim.step(800)
        out.append((sim.state_numpy()[0], sim.take_accumulators(), sum(sim.energies())))
    (xa, acc_a, ea), (xb, acc_b, eb) = out
    assert np.abs(xa - xb).max() < 1e-4
    np.testing.assert_allclose(ea, eb, rtol=1e-3)
    np.testing.assert_allclose(acc_a[1] + acc_a[2], acc_b[1] + acc_b[2], rtol=2e-2)


@pytest.mark.parametrize("dim", ["2d", "slab", "3d"])
def test_cuda_row_pass_over_lanes_equals_the_gather(dim):
    """On the GPU, in graphs: the full list's rows split over lanes (``pair_list="lanes"``) give
    the gather's run to round-off (float64; only the order of the sums differs)."""
    out = []
    for pl in ("full", "lanes"):
        s = scene(dim, **{"run.device": "cuda:0", "run.precision": "float64", "run.events": True})
        sim = Simulation(s, pair_list=pl)
        sim.step(1500)
        sim.set_omega(s.omega())
        sim.step(1500)
        out.append((sim.state_numpy(), sim.take_accumulators(), sim.take_events(close_open=True), sim.graph_replays))
    (sa, aa, ea, ga), (sb, ab, eb, gb) = out
    assert ga > 0 and gb > 0
    for a, b in zip(sa, sb):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.abs(a).max()))
    for a, b in zip(aa, ab):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-15)
    assert len(ea) == len(eb) > 0


@pytest.mark.parametrize("pair_list", ["full", "lanes"])
def test_cuda_device_loop_equals_looks_every_iteration(pair_list):
    """On the GPU the device loop runs as one graph with a conditional node: the same steps and
    rebuilds as launches that look at the flags after every iteration of its loop
    (``loop_steps`` steps) with its trigger, bit for bit."""
    from helpers import assert_same_run

    s = scene("slab", **{"run.device": "cuda:0", "run.events": True})
    a = Simulation(s, pair_list=pair_list, device_loop=True)
    b = Simulation(s, pair_list=pair_list, graphs=False)
    for sim in (a, b):
        b.check_every, b.trigger = a.check_every, a.trigger
        sim.step(1000)
        sim.set_omega(s.omega())
        b.check_every, b.trigger = a.check_every, a.trigger
        sim.step(1200)
    assert a.graph_replays > 0 and a.n_rebuilds == b.n_rebuilds > 3
    assert a.rebuild_in_loop and a.loop_rebuilds > 3 and a.loop_stops < a.n_rebuilds  # rebuilt in the graph
    assert_same_run(a, b)


def test_cuda_device_loop_without_its_rebuild_when_that_cannot_be_captured(monkeypatch):
    """A driver that cannot capture the loop's rebuild branch: a warning, then the loop as
    before (the host rebuilds at each stop), the same run as its oracle."""
    from helpers import assert_same_run

    real = wp.capture_if

    def refused(condition, *args, **kwargs):  # as Warp refuses a branch where the driver has none
        if condition.device.is_capturing:
            raise RuntimeError("no conditional branch in a graph here")
        return real(condition, *args, **kwargs)

    monkeypatch.setattr(wp, "capture_if", refused)
    s = scene("slab", **{"run.device": "cuda:0", "run.events": True})
    a = Simulation(s, device_loop=True)
    b = Simulation(s, graphs=False)
    b.check_every, b.trigger = a.check_every, a.trigger
    with pytest.warns(RuntimeWarning, match="the loop's own rebuild is off"):
        a.step(1000)
    b.step(1000)
    for sim in (a, b):  # the turning mill: more rebuilds than the settling charge's two
        sim.set_omega(s.omega())
        b.check_every, b.trigger = a.check_every, a.trigger
        sim.step(1200)
    assert not a.rebuild_in_loop and a.graph_replays > 0 and a.loop_rebuilds == 0
    assert a.n_rebuilds == b.n_rebuilds > 3
    assert_same_run(a, b)


@pytest.mark.parametrize("pair_list", ["full", "lanes"])
def test_cuda_device_loop_rebuild_grows_rows_and_retires_worlds(pair_list):
    """The loop's own rebuild in the GPU's graph (hash grid, rows, copy back in a conditional
    branch), through row growth, slot growth and a retired world: the oracle's run bit for bit."""
    from helpers import assert_same_run
    from test_device_loop import grow_and_retire

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback from the graph
        a, b = grow_and_retire("cuda:0", pair_list)
    assert a.graph_replays > 0 and a.loop_stops < a.loop_rebuilds
    assert_same_run(a, b)


def test_cuda_engine_defaults_from_the_environment(monkeypatch):
    from warpmill.gpu_defaults import GPU_ENGINE_ENV

    monkeypatch.delenv(GPU_ENGINE_ENV, raising=False)
    plain = Simulation(scene("2d", **{"run.device": "cuda:0"}))  # the GPU's own defaults
    assert plain.pair_list == "lanes" and plain.device_loop and plain.rebuild_in_loop
    assert plain.list_layout == "rows"

    monkeypatch.setenv(GPU_ENGINE_ENV, "pair_list=lanes,device_loop=1,list_layout=columns")
    sim = Simulation(scene("2d", **{"run.device": "cuda:0"}))
    assert sim.features.row_lanes > 1 and sim.device_loop and sim.list_layout == "columns"
    sim.step(50)
    assert sim.step_index == 50


@pytest.mark.parametrize("dim,pair_list", [("2d", "full"), ("2d", "lanes"), ("3d", "lanes")])
def test_cuda_register_caps_give_the_uncapped_run(dim, pair_list):
    """The step and row pass compiled under register caps (``kernels/launch_shape.py``: what does
    not fit spills to local memory) run the same arithmetic: the same
    state, accumulators and rebuilds bit for bit as Warp's own shape, through a turning mill."""
    out = []
    for caps in (False, True):
        s = scene(dim, **{"run.device": "cuda:0", "mill.speed_percent_critical": 80.0})
        sim = Simulation(s, pair_list=pair_list, register_caps=caps)
        assert sim.features.register_caps == caps
        sim.step(1000)
        sim.set_omega(s.omega())
        sim.step(2000)
        out.append((sim.state_numpy(), sim.take_accumulators(), sim.n_rebuilds))
    (sa, aa, ra), (sb, ab, rb) = out
    assert ra == rb > 1
    for a, b in zip(sa + aa, sb + ab):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dim,caps,events,blocks", [("2d", False, True, ""), ("slab", False, False, "rows=32,step=64"),
                                                    ("3d", False, False, ""), ("3d", True, True, "rows=32,step=256")])
def test_cuda_lane_sum_gives_the_lane_parts_run(dim, caps, events, blocks, monkeypatch):
    """The row pass's lanes added up through warp shuffles (``Features.lane_sum``, one part of
    the PairSums) give the run of the 4 parts the step adds, bit for bit: the same additions in
    the same order, through a turning mill with rebuilds (and blocks of 32 and 64 threads, a
    row's 4 lanes still in one warp)."""
    from helpers import assert_same_run
    from warpmill.kernels.launch_shape import CAPPED_BLOCKS, launch_blocks

    monkeypatch.delenv("WARPMILL_GPU_ENGINE", raising=False)
    sims = []
    for lane_sum, blocks_of in ((False, ""), (True, blocks)):
        monkeypatch.setenv("WARPMILL_CUDA_BLOCKS", blocks_of)
        s = scene(dim, **{"run.device": "cuda:0", "mill.speed_percent_critical": 80.0, "run.events": events})
        sim = Simulation(s, pair_list="lanes", register_caps=caps, lane_sum=lane_sum)
        assert sim.features.lane_sum == lane_sum and sim.sums.force.shape[0] == (1 if lane_sum else 4)
        sim.step(1000)
        sim.set_omega(s.omega())
        sim.step(2000)
        sims.append(sim)
    assert sims[1].launch_blocks == {**(CAPPED_BLOCKS if caps else {}), **launch_blocks(blocks)}
    assert sims[0].n_rebuilds > 1
    assert_same_run(*sims)


@pytest.mark.parametrize("dim,pair_list,caps", [("2d", "full", True), ("2d", "lanes", False), ("slab", "lanes", False),
                                               ("3d", "lanes", True)])
def test_cuda_liner_pass_gives_the_fused_step(dim, pair_list, caps, monkeypatch):
    """On the GPU, in the device loop's graphs: the balls near the liner given their forces by the
    liner pass, the rest by a step kernel without the liner's code, the fused step's run bit
    for bit (events on, capped and uncapped kernels)."""
    from helpers import assert_same_run

    monkeypatch.delenv("WARPMILL_GPU_ENGINE", raising=False)
    sims = []
    for lp in (False, True):
        s = scene(dim, **{"run.device": "cuda:0", "mill.speed_percent_critical": 80.0, "run.events": True})
        sim = Simulation(s, pair_list=pair_list, register_caps=caps, liner_pass=lp)
        assert sim.features.liner_pass == lp
        sim.step(1000)
        sim.set_omega(s.omega())
        sim.step(2000)
        sims.append(sim)
    assert sims[0].n_rebuilds > 1 and sims[1].graph_steps > 0
    assert_same_run(*sims)


def test_cuda_lane_sum_by_default_without_events(monkeypatch):
    """A GPU's row pass over lanes adds up through shuffles by default, not where events are logged."""
    monkeypatch.delenv("WARPMILL_GPU_ENGINE", raising=False)
    plain = Simulation(scene("3d", **{"run.device": "cuda:0"}))
    logged = Simulation(scene("3d", **{"run.device": "cuda:0", "run.events": True}))
    assert plain.pair_list == logged.pair_list == "lanes"
    assert plain.features.lane_sum and not logged.features.lane_sum


def test_cuda_register_caps_default_by_size(monkeypatch):
    """A GPU batch from GPU_CAPPED_MIN_BALLS balls up builds the capped kernels, below it not."""
    from warpmill.gpu_defaults import GPU_CAPPED_MIN_BALLS, GPU_ENGINE_ENV
    from warpmill.kernels.launch_shape import BLOCK_ENV, CAPPED_BLOCKS

    monkeypatch.delenv(GPU_ENGINE_ENV, raising=False)
    monkeypatch.delenv(BLOCK_ENV, raising=False)
    small = Simulation(scene("2d", **{"run.device": "cuda:0"}))
    assert small.model.n_balls < GPU_CAPPED_MIN_BALLS and not small.features.register_caps
    big = Simulation([scene("2d", **{"run.device": "cuda:0", "media.diameter": 0.01})] * 130)
    assert big.model.n_balls >= GPU_CAPPED_MIN_BALLS and big.features.register_caps
    assert small.launch_blocks == {} and big.launch_blocks == CAPPED_BLOCKS
    big.step(20)
    assert big.step_index == 20


def test_cuda_tables_stored_by_columns_run_as_by_rows():
    """On the GPU (full list, graphs): list rows and liner slots stored column by column give
    the row-major run bit for bit."""
    from helpers import assert_same_run

    s = scene("3d", **{"run.device": "cuda:0", "run.events": True})
    a, b = (Simulation(s, list_layout=lay, nbr_capacity=4, liner_slots=1) for lay in ("rows", "columns"))
    for sim in (a, b):
        sim.step(1000)
        sim.set_omega(s.omega())
        sim.step(1000)
    assert a.graph_replays > 0 and a.nbr_cap == b.nbr_cap > 4
    assert_same_run(a, b)


@pytest.mark.parametrize("e", [0.1, 0.4, 0.9])
def test_cuda_head_on_restitution_and_contact_time(e):
    """On the GPU: restitution e and contact time t_c = pi / (omega_n sqrt(1 - zeta^2)),
    omega_n = sqrt(k_n / m*), m* = m / 2, counted as the steps with the centres closer than d
    (the measurement of test_contact_physics.test_head_on_ball_ball, CPU and GPU)."""
    r = head_on_impact("cuda:0", "3d", e)
    assert r["restitution"] == pytest.approx(e, rel=5e-3)  # one impact: O(zeta omega_n dt)
    tc = analytic_contact_time(4e5, sphere_mass(0.03) / 2, e)
    assert r["steps"] * r["dt"] == pytest.approx(tc, abs=2 * r["dt"])


def test_cuda_reference_mill_power_matches_cpu():
    res = {}
    for dev in ("cpu", "cuda:0"):
        res[dev] = run(scene("2d", **{"run.device": dev})).steady[0]
    for key in ("power_torque", "power_balance", "power_dissipation"):
        a, b = res["cpu"][key], res["cuda:0"][key]
        tol = 3 * np.hypot(res["cpu"][key + "_stderr"], res["cuda:0"][key + "_stderr"]) + 0.02 * a
        assert abs(a - b) < tol, (key, a, b)


@pytest.mark.parametrize("dim,loop", [("2d", False), ("3d", False), ("2d", True), ("3d", True)])
def test_cuda_lazy_rebuild_check_misses_no_contact(dim, loop):
    """On the GPU the rebuild flag is looked at every K steps (by the host, or after every
    iteration of the device loop, ``loop_steps`` steps, which rebuilds itself) with a lowered
    trigger; at every look the Verlet list must still hold every touching pair."""
    s = scene(dim, **{"run.device": "cuda:0", "mill.speed_percent_critical": 90.0})
    sim = Simulation(s, device_loop=loop)
    assert sim.device_loop == loop
    assert sim.check_every > 1
    sim.set_omega(s.omega())
    for _ in range(30):
        sim.step(sim.check_every * 7)
        assert not untracked_touching_pairs(sim).any()


def test_cuda_pipelined_flag_look_keeps_its_margin():
    """The pipelined look on the GPU (flags copied to pinned memory with an event, acted on one
    interval late): before every late look acts, no ball has moved half the skin since the
    list was built and the list holds every touching pair; events and energy match the
    plain look."""
    s = scene("2d", **{"run.device": "cuda:0", "mill.speed_percent_critical": 90.0, "run.events": True})
    pipe = Simulation(s, pipeline=True)
    plain = Simulation(s, pipeline=False)
    assert pipe.pipeline and not plain.pipeline and pipe.check_every < plain.check_every
    looks = watch_late_looks(pipe)
    for sim in (pipe, plain):
        sim.set_omega(s.omega())
        sim.step(3000)
    assert len(looks) > 100 and pipe.n_rebuilds > 3
    np.testing.assert_allclose(sum(pipe.energies()), sum(plain.energies()), rtol=0.05)
    ev_p, ev_q = pipe.take_events(close_open=True), plain.take_events(close_open=True)
    assert abs(len(ev_p) - len(ev_q)) <= 0.05 * len(ev_q)


def test_cuda_sweep_batches_side_by_side_give_what_they_give_one_after_another(tmp_path, monkeypatch):
    """A CUDA sweep on one GPU runs its batches side by side, one stream each
    (``warpmill.streams``): every world's series and summary must equal the same sweep run
    batch after batch (the batches are the same, and a GPU batch does not depend on the
    launch order or on what else runs on the card)."""
    from warpmill.io import read_run
    from warpmill.sweep import execute, run_sweep
    from warpmill.sweep.grid import run_id

    short = {"mill.radius": 0.1, "media.diameter": 0.02, "time.settle": 0.02, "time.revolutions": 0.2,
             "time.steady_start_rev": 0.0, "time.sample_interval": 0.004, "run.events": True,
             "run.device": "cuda"}
    scenes = [scene("2d", **{**short, "mill.speed_percent_critical": p, "run.seed": k})
              for k, p in enumerate((40.0, 55.0, 70.0, 85.0, 60.0, 75.0))]
    out = {}
    for side in (1, 3):
        monkeypatch.setattr(execute, "STREAMS_PER_GPU", side)
        d = tmp_path / f"side{side}"
        rows = run_sweep(scenes, d, workers=1, batch=2, progress=False)
        assert rows.done == len(scenes) and rows.failed == 0, [r["error"] for r in rows]
        out[side] = [read_run(d / "runs" / f"{run_id(s)}.h5") for s in scenes]
    for a, b in zip(out[1], out[3]):
        assert a["summary"]["batch_worlds"] == 2
        for k in a["series"]:
            np.testing.assert_array_equal(a["series"][k], b["series"][k], err_msg=k)
        for k in ("power_torque_W", "power_balance_W", "events"):
            assert a["summary"][k] == b["summary"][k], k


@pytest.mark.parametrize("dim", ["2d", "3d"])
def test_cuda_sample_sums_equal_the_host_sums(dim):
    from test_sample_sums import assert_sample_sums_equal_the_host_sums

    assert_sample_sums_equal_the_host_sums(dim, "cuda:0")


@pytest.mark.parametrize("mode", ["defer", "thread"])
def test_cuda_lagged_samples_give_the_same_run_and_files(tmp_path, monkeypatch, mode):
    """On the GPU the deferred job runs inside ``Simulation.step`` while the device loop runs."""
    from test_sample_lag import assert_same_lagged_runs

    assert_same_lagged_runs(tmp_path, monkeypatch, mode, "cuda:0")
