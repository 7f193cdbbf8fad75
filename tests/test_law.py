"""The contact law (``kernels/law.py``) against a numpy transcription of SPEC §1, one contact
at a time: normal spring-dashpot, tangential spring rotated onto the tangent plane with its
length kept, tangential dashpot, Coulomb cap with the spring reset to carry the capped force,
and the step's energies.  In float64 over random contacts that stick and slide, whose springs
lie in, near or far from the tangent plane."""

import numpy as np
import pytest
import warp as wp

from warpmill.kernels.law import make_law


def law_oracle(n, overlap, v_rel, hist, m_eff, k_n, k_s, damp_n, damp_t, mu, dt):
    """SPEC §1, written out from the formulas (float64, no clipping)."""
    vn = v_rel @ n
    c_n = damp_n * np.sqrt(m_eff)
    c_t = damp_t * np.sqrt(m_eff)
    f_n = k_n * overlap - c_n * vn
    diss_n = (f_n - k_n * overlap) * (-vn) * dt
    v_t = v_rel - vn * n
    h = hist - (hist @ n) * n  # onto the tangent plane ...
    if hist @ hist > 0 and h @ h > 0:
        h = h * np.linalg.norm(hist) / np.linalg.norm(h)  # ... with its length kept
    h_new = h + v_t * dt
    f_t = -k_s * h_new - c_t * v_t
    f_max = mu * max(f_n, 0.0)
    if np.linalg.norm(f_t) > f_max:
        f_t = f_t * f_max / np.linalg.norm(f_t)
        h_new = -f_t / k_s
    e_old, e_new = 0.5 * k_s * hist @ hist, 0.5 * k_s * h_new @ h_new
    diss_t = -(f_t @ v_t) * dt - (e_new - e_old)
    return f_n * n + f_t, h_new, diss_n, diss_t, 0.5 * k_n * overlap**2 + e_new


def _contacts(rng, dim, count):
    """Random contacts: unit normals, overlaps, velocities, springs of every kind."""
    n = rng.normal(size=(count, 3))
    if dim == 2:
        n[:, 2] = 0
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t = rng.normal(size=(count, 3))
    if dim == 2:
        t[:, 2] = 0
    t -= (t * n).sum(1, keepdims=True) * n
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    mag = 10.0 ** rng.uniform(-8, -4, count)  # the spring's length [m]
    tilt = rng.choice([0.0, 1e-7, 1e-5, 1e-3, 0.3, 1.2], count)  # its angle out of the tangent plane [rad]
    hist = mag[:, None] * (np.cos(tilt)[:, None] * t + np.sin(tilt)[:, None] * n)
    hist[::17] = 0.0
    v = rng.normal(0, 0.3, (count, 3)) * 10.0 ** rng.uniform(-4, 0, (count, 1))
    if dim == 2:
        v[:, 2] = 0
    overlap = 10.0 ** rng.uniform(-7, -4, count)
    return n, overlap, v, hist


@pytest.mark.parametrize("dim", [2, 3])
def test_law_follows_the_spec_formulas(dim):
    ContactOut, contact_law = make_law(wp.float64, True, False, dim)
    vec3 = wp.types.vector(3, dtype=wp.float64)
    k_n, k_s, zeta, mu, dt, m_eff = 4.0e5, 3.0e5, 0.28, 0.4, 5.8e-6, 2.04e-3
    damp_n, damp_t = float(2 * zeta * np.sqrt(k_n)), float(2 * zeta * np.sqrt(k_s))

    @wp.kernel(module="unique")
    def run(n: wp.array(dtype=vec3), overlap: wp.array(dtype=wp.float64), v: wp.array(dtype=vec3),
            hist: wp.array(dtype=vec3), out: wp.array(dtype=ContactOut)):
        i = wp.tid()
        o = contact_law(n[i], overlap[i], v[i], hist[i], wp.float64(m_eff), wp.float64(k_n), wp.float64(k_s),
                        wp.float64(damp_n), wp.float64(damp_t), wp.float64(mu), wp.float64(0.0), wp.float64(dt))
        out[i] = o

    rng = np.random.default_rng(2 + dim)
    count = 3000
    n, overlap, v, hist = _contacts(rng, dim, count)
    out = wp.zeros(count, dtype=ContactOut)
    wp.launch(run, dim=count, inputs=[wp.array(n, dtype=vec3), wp.array(overlap, dtype=wp.float64),
                                      wp.array(v, dtype=vec3), wp.array(hist, dtype=vec3), out])
    got = out.numpy()
    slid = 0
    for i in range(count):
        f, h, dn, dtg, e = law_oracle(n[i], overlap[i], v[i], hist[i], m_eff, k_n, k_s, damp_n, damp_t, mu, dt)
        slid += np.linalg.norm(f - (f @ n[i]) * n[i]) >= mu * (f @ n[i]) * (1 - 1e-9) > 0
        scale_f = np.linalg.norm(f) + 1e-30
        np.testing.assert_allclose(got["force"][i], f, atol=1e-12 * scale_f, err_msg=f"force {i}")
        np.testing.assert_allclose(got["hist"][i], h, atol=1e-12 * (np.linalg.norm(h) + 1e-30), err_msg=f"spring {i}")
        e_scale = abs(e) + abs(dn) + abs(dtg) + 0.5 * k_s * hist[i] @ hist[i] + 1e-300
        np.testing.assert_allclose([got["diss_n"][i], got["diss_t"][i], got["energy"][i]], [dn, dtg, e],
                                   atol=1e-11 * e_scale, err_msg=f"energies {i}")
    assert 0.1 * count < slid < 0.9 * count  # both sticking and sliding contacts were tried


def test_spring_keeps_its_length_through_a_slow_turn():
    """A sticking contact whose normal turns a little each step (10 rad in 10^5 steps, its
    spring loaded and the relative velocity zero): the spring follows the tangent plane and
    keeps its length, in float32 (to its rounding over the steps; the length rescale is
    skipped where the turn of one step is under it, ``ROTATION_EPS``) as in float64."""
    for float_t, tol in ((wp.float32, 1e-3), (wp.float64, 1e-9)):
        ContactOut, contact_law = make_law(float_t, True, False, 3)
        vec3 = wp.types.vector(3, dtype=float_t)
        steps = 100000

        @wp.kernel(module="unique")
        def turn(h0: vec3, out: wp.array(dtype=vec3)):
            h = h0
            for s in range(steps):
                a = float_t(s + 1) * float_t(1.0e-4)
                n = vec3(wp.cos(a), wp.sin(a), float_t(0.0))
                o = contact_law(n, float_t(1e-5), vec3(float_t(0.0), float_t(0.0), float_t(0.0)), h,
                                float_t(2e-3), float_t(4e5), float_t(3e5), float_t(0.0), float_t(0.0),
                                float_t(0.4), float_t(0.0), float_t(5.8e-6))
                h = o.hist
            out[0] = h

        out = wp.zeros(1, dtype=vec3)
        h0 = np.array([0.0, 0.6e-6, 0.8e-6])  # in the tangent plane of the first normal, (1, 0, 0)
        wp.launch(turn, dim=1, inputs=[vec3(*h0), out])
        h = out.numpy()[0].astype(np.float64)
        a = steps * 1e-4
        n_end = np.array([np.cos(a), np.sin(a), 0.0])
        assert abs(h @ n_end) < 1e-3 * np.linalg.norm(h0)
        assert abs(np.linalg.norm(h) / np.linalg.norm(h0) - 1) < tol
