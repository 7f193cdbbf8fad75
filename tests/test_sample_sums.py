"""A sample's per-world sums on the device (``Simulation.sample_sums``, kernels/sample.py)
against their slow, obvious oracle: the state and accumulators copied to the host and summed
there with numpy (``take_accumulators``, ``energies``, ``centre_of_mass``), and the guards'
tests of each ball (``warpmill.guards.check``)."""

import numpy as np
import pytest

from helpers import scene
from warpmill import guards
from warpmill.engine import Simulation
from warpmill.kernels.sample import CHUNK


def _oracle(sim):
    """What sample_sums must give, from host copies (the accumulators are then set back to zero)."""
    imp, dn, dtn = sim.take_accumulators()
    ke, pe, el = sim.energies()
    com = sim.centre_of_mass()
    return {"torque_impulse": imp, "diss_n": dn, "diss_t": dtn, "kinetic": ke, "potential": pe, "elastic": el,
            "moment_x": com[:, 0] * sim.mass_world, "moment_y": com[:, 1] * sim.mass_world,
            "moment_z": com[:, 2] * sim.mass_world}


@pytest.mark.parametrize("dim,precision", [("2d", "float32"), ("3d", "float32"), ("slab", "float64")])
def test_sample_sums_equal_the_host_sums(dim, precision):
    assert_sample_sums_equal_the_host_sums(dim, "cpu", precision)


def assert_sample_sums_equal_the_host_sums(dim, device, precision="float32"):
    """Worlds of more balls than a chunk (several chunks each) and of fewer, turning: every sum
    per world as the host computes it, the accumulators zeroed by either read."""
    size = {"2d": 0.01, "3d": 0.03, "slab": 0.02}[dim]
    scenes = [scene(dim, **{"media.diameter": size, "media.filling_percent": f, "run.seed": k,
                            "mill.speed_percent_critical": 60 + 10 * k, "run.device": device,
                            "run.precision": precision})
              for k, f in enumerate((30.0, 8.0, 30.0))]
    a, b = (Simulation(scenes, threads=1) for _ in range(2))
    counts = np.bincount(a.model.ball_world)
    assert counts.max() > CHUNK and counts.min() < CHUNK
    for sim in (a, b):
        sim.set_omega([s.omega() for s in scenes])
        sim.step(6000)  # the charge on the liner
    for _ in range(3):
        for sim in (a, b):
            sim.step(150)
        got, want = a.sample_sums(), _oracle(b)
        for name, ref in want.items():
            np.testing.assert_allclose(got[name], ref, rtol=1e-12, atol=1e-15 * max(1.0, np.abs(ref).max()),
                                       err_msg=name)
        assert np.all(got["torque_impulse"] != 0) and np.all(got["unphysical"] == 0)
    x, v, w = a.state_numpy()
    ke_t = np.bincount(a.model.ball_world, weights=0.5 * a.model.mass * (v * v).sum(1))
    np.testing.assert_allclose(a.sample_sums()["kinetic_translational"], ke_t, rtol=1e-12)
    assert np.all(a.sample_sums()["torque_impulse"] == 0)  # set back to zero by the read before


@pytest.mark.parametrize("break_it", ["nan", "outside", "fast"])
def test_sample_sums_count_the_balls_the_guards_stop(break_it):
    """A ball made non-finite, put outside the mill, or made too fast is counted in its own
    world (and the guards' full check, the oracle, raises for the same state)."""
    scenes = [scene("2d", **{"run.seed": k}) for k in range(3)]
    sim = Simulation(scenes, threads=1)
    sim.step(10)
    x, v, w = (a.numpy() for a in (sim.state.x, sim.state.v, sim.state.w))
    i = int(np.nonzero(sim.model.ball_world == 1)[0][3])
    if break_it == "nan":
        v[i, 0] = np.nan
    elif break_it == "outside":
        x[i, :2] = (0.0, -1.5 * sim.model.liners[1].outer_radius)
    else:
        v[i, 1] = 1.01 * guards.limits(sim)[3][i]
    for arr, host in ((sim.state.x, x), (sim.state.v, v)):
        arr.assign(host)
    assert list(sim.sample_sums()["unphysical"]) == [0, 1, 0]
    with pytest.raises(guards.InstabilityError, match=f"ball {i} "):
        guards.check(sim)
