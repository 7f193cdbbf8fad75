"""The periodic slab's image along z: the kernels' min_image against numpy's rounding, and
positions given outside [0, T) wrapped on input (the kernels take |z_i - z_j| < T)."""

import numpy as np
import pytest
import warp as wp

from helpers import scene
from warpmill.engine import Simulation
from warpmill.kernels.contacts import make_min_image
from warpmill.model import wrap_axial


@pytest.mark.parametrize("float_t", [wp.float32, wp.float64])
def test_min_image_is_the_nearest_image(float_t):
    vec3 = wp.types.vector(3, dtype=float_t)
    min_image = make_min_image(float_t, True)

    @wp.kernel(module="unique")
    def images(d: wp.array(dtype=vec3), period: float_t, out: wp.array(dtype=vec3)):
        i = wp.tid()
        out[i] = min_image(d[i], period)

    period = 0.2
    rng = np.random.default_rng(7)
    z = rng.uniform(0.0, period, (2, 4000))
    d = np.zeros((4000, 3))
    d[:, 0], d[:, 1] = rng.normal(size=(2, 4000))
    d[:, 2] = z[0] - z[1]  # two wrapped positions: |dz| < T
    d[:8, 2] = [0.0, 0.099, -0.099, 0.101, -0.101, 0.1999, -0.1999, 0.05]
    dt = np.float32 if float_t == wp.float32 else np.float64
    d = d.astype(dt)
    out = wp.zeros(len(d), dtype=vec3)
    wp.launch(images, dim=len(d), inputs=[wp.array(d, dtype=vec3), float_t(period), out])
    got = out.numpy()
    want = d[:, 2].astype(np.float64) - period * np.round(d[:, 2].astype(np.float64) / period)
    np.testing.assert_array_equal(got[:, :2], d[:, :2])
    tol = 2e-7 if float_t == wp.float32 else 1e-15
    np.testing.assert_allclose(got[:, 2], want, atol=tol * period)
    assert np.all(np.abs(got[:, 2]) <= 0.5 * period * (1 + tol))


def test_wrap_axial_keeps_x_y_and_wraps_z_into_the_period():
    x = np.array([[0.1, 0.2, -1e-18], [0.0, 0.0, 0.2], [1.0, 2.0, -0.05], [0.0, 0.0, 0.61], [0.0, 0.0, 0.05]])
    w = wrap_axial(x, 0.2)
    np.testing.assert_array_equal(w[:, :2], x[:, :2])
    np.testing.assert_allclose(w[:, 2], [0.0, 0.0, 0.15, 0.01, 0.05], atol=1e-15)
    assert np.all((w[:, 2] >= 0) & (w[:, 2] < 0.2))
    assert x[2, 2] == -0.05  # the caller's array is left as it was


def test_slab_positions_at_other_images_give_the_same_forces():
    """A slab's balls given at z + k T (k = -2 .. 3) are the same charge: the same pairs and
    the same forces after a step as given inside [0, T)."""
    s = scene("slab", **{"mill.gravity": 0.0})
    period = s.slab_thickness()
    rng = np.random.default_rng(5)
    n = 250
    r = 0.11 * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    x = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, period, n)], 1)
    v = rng.normal(0, 0.5, (n, 3))
    shifted = x.copy()
    shifted[:, 2] += period * rng.integers(-2, 4, n)
    sims = [Simulation(s, positions=p, velocities=v, threads=1, overlaps="allow") for p in (x, shifted)]
    for sim in sims:
        sim.step(1)
    pairs = [set(zip(*(q.tolist() for q in sim.neighbor_pairs()))) for sim in sims]
    assert pairs[0] == pairs[1] and len(pairs[0]) > n
    f0, f1 = (sim.force.numpy().astype(np.float64) for sim in sims)
    assert np.abs(f0).max() > 1.0
    np.testing.assert_allclose(f1, f0, atol=1e-5 * np.abs(f0).max())
    z = sims[1].state_numpy()[0][:, 2]
    assert np.all((z >= 0) & (z <= period))
