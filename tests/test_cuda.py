"""The CUDA path gives the CPU's answers (skipped without a CUDA device)."""

import numpy as np
import pytest
import warp as wp

from helpers import analytic_contact_time, scene, sphere_mass, untracked_touching_pairs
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


def test_cuda_head_on_restitution():
    e = 0.4
    s = scene("3d", **{"run.device": "cuda:0", "mill.gravity": 0.0, "liner.kind": "plain",
                       "materials.ball_ball.friction": 0.0, "time.steps_per_contact": 1000.0})
    r = 0.015
    sim = Simulation(s, positions=[[-r - 0.002, 0, 0.2], [r + 0.002, 0, 0.2]],
                     velocities=[[1.0, 0, 0], [-1.0, 0, 0]])
    steps = 0
    while True:
        sim.step(50)
        steps += 50
        x, v, _ = sim.state_numpy()
        if v[0, 0] < 0 and x[1, 0] - x[0, 0] > 2 * r + 0.002:  # bounced and apart
            break
        assert steps < 100000
    assert v[0, 0] / 1.0 == pytest.approx(-e, rel=5e-3)
    assert analytic_contact_time(4e5, sphere_mass(0.03) / 2, e) > 0


def test_cuda_reference_mill_power_matches_cpu():
    res = {}
    for dev in ("cpu", "cuda:0"):
        res[dev] = run(scene("2d", **{"run.device": dev})).steady[0]
    for key in ("power_torque", "power_balance", "power_dissipation"):
        a, b = res["cpu"][key], res["cuda:0"][key]
        tol = 3 * np.hypot(res["cpu"][key + "_stderr"], res["cuda:0"][key + "_stderr"]) + 0.02 * a
        assert abs(a - b) < tol, (key, a, b)


@pytest.mark.parametrize("dim", ["2d", "3d"])
def test_cuda_lazy_rebuild_check_misses_no_contact(dim):
    """On the GPU the host looks at the rebuild flag every K steps with a lowered
    trigger; at every look the Verlet list must still hold every touching pair."""
    s = scene(dim, **{"run.device": "cuda:0", "mill.speed_percent_critical": 90.0})
    sim = Simulation(s)
    assert sim.check_every > 1
    sim.set_omega(s.omega())
    for _ in range(30):
        sim.step(sim.check_every * 7)
        assert not untracked_touching_pairs(sim).any()
