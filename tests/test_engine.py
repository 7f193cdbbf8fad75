"""Fast paths against slow oracles: hash grid vs brute-force lists, Verlet-list
forces vs the O(N^2) kernel, one thread vs two, float64 vs float32, a batch of
worlds vs single mills, overflow re-allocation, history across rebuilds."""

import numpy as np
import pytest
import warp as wp

from helpers import scene, untracked_touching_pairs
from warpmill.engine import Simulation
from warpmill.kernels.ball_ball import make_all_pairs_kernel

DIMS = ["2d", "slab", "3d"]


def _random_charge(dim, n, rng, box=0.11, thick=0.09):
    """Random (overlapping) balls in the middle of the mill, away from the liner."""
    r = box * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    x = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], 1)
    if dim == "slab":
        x[:, 2] = rng.uniform(0, thick, n)
    elif dim == "3d":
        x[:, 2] = rng.uniform(0.05, 0.35, n)
    return x


def _pair_sets(sim):
    ii, jj = sim.neighbor_pairs()
    rows = [set() for _ in range(sim.model.n_balls)]
    for i, j in zip(ii.tolist(), jj.tolist()):
        rows[i].add(j)
    return rows


@pytest.mark.parametrize("dim", DIMS)
def test_grid_list_equals_brute_force(dim):
    rng = np.random.default_rng(3)
    n = {"2d": 60, "slab": 250, "3d": 400}[dim]
    x = _random_charge(dim, n, rng)
    s = scene(dim)
    a = Simulation(s, positions=x, threads=1, neighbor="grid", nbr_capacity=2, overlaps="allow")
    b = Simulation(s, positions=x, threads=1, neighbor="brute", overlaps="allow")
    sa, sb = _pair_sets(a), _pair_sets(b)
    assert sa == sb
    assert sum(len(p) for p in sa) > n  # the charge is dense: many pairs
    assert a.nbr_cap >= max(len(p) for p in sa)  # grew from 2 without dropping any
    if dim == "slab":
        # pairs across the periodic boundary are found
        z = x[:, 2]
        across = [(i, j) for i, p in enumerate(sa) for j in p if abs(z[i] - z[j]) > 0.045]
        assert across


@pytest.mark.parametrize("dim", DIMS)
def test_list_forces_equal_all_pairs_oracle(dim):
    rng = np.random.default_rng(5)
    n = {"2d": 60, "slab": 250, "3d": 400}[dim]
    x = _random_charge(dim, n, rng)
    v = rng.normal(0, 0.5, (n, 3))
    w = rng.normal(0, 20, (n, 3))
    if dim == "2d":
        v[:, 2] = 0
        w[:, :2] = 0
    s = scene(dim, **{"mill.gravity": 0.0})
    sim = Simulation(s, positions=x, velocities=v, spins=w, threads=1, overlaps="allow")
    sim.step(1)
    f_list = sim.force.numpy().astype(np.float64)
    t_list = sim.torque.numpy().astype(np.float64)
    k = make_all_pairs_kernel(sim.features)
    fo = wp.zeros_like(sim.force)
    to = wp.zeros_like(sim.torque)
    x0 = wp.array(x, dtype=sim.vec3)
    wp.launch(k, dim=n, inputs=[sim.dmodel, x0, wp.array(v, dtype=sim.vec3), wp.array(w, dtype=sim.vec3), fo, to])
    f_or = fo.numpy().astype(np.float64)
    t_or = to.numpy().astype(np.float64)
    scale = np.abs(f_or).max()
    assert scale > 1.0
    np.testing.assert_allclose(f_list, f_or, atol=1e-5 * scale)
    np.testing.assert_allclose(t_list, t_or, atol=1e-5 * np.abs(t_or).max())


def _run_mill(dim, steps, **kw):
    s = scene(dim, **kw.pop("fields", {}))
    sim = Simulation(s, **kw)
    sim.set_omega(s.omega())
    sim.step(steps)
    return sim


@pytest.mark.parametrize("dim", ["2d", "3d"])
def test_two_threads_give_the_same_result(dim):
    a = _run_mill(dim, 600, threads=1)
    b = _run_mill(dim, 600, threads=2)
    assert b.threads == 2
    for u, v in zip(a.state_numpy(), b.state_numpy()):
        np.testing.assert_array_equal(u, v)
    np.testing.assert_array_equal(a.take_accumulators()[0], b.take_accumulators()[0])
    a.close()
    b.close()


def test_float64_agrees_with_float32():
    a = _run_mill("2d", 1500, threads=1)
    b = _run_mill("2d", 1500, threads=1, fields={"run.precision": "float64"})
    assert b.features.float64
    xa, xb = a.state_numpy()[0], b.state_numpy()[0]
    assert np.abs(xa - xb).max() < 1e-4  # m, after 1500 steps of a settling charge
    ea, eb = sum(a.energies()), sum(b.energies())
    np.testing.assert_allclose(ea, eb, rtol=1e-3)


def test_batch_of_worlds_matches_single_mills():
    s1 = scene("2d", **{"mill.speed_percent_critical": 60.0})
    s2 = scene("2d", **{"mill.speed_percent_critical": 90.0, "liner.profile": "90"})
    batch = Simulation([s1, s2], threads=1)
    batch.set_omega([s1.omega(), s2.omega()])
    batch.step(2000)
    xb = batch.state_numpy()[0]
    work_b = batch.take_accumulators()[0]
    off = 0
    for w, s in enumerate((s1, s2)):
        one = Simulation(s, threads=1)
        one.set_omega(s.omega())
        one.step(2000)
        x1 = one.state_numpy()[0]
        n = len(x1)
        assert np.abs(xb[off:off + n] - x1).max() < 1e-5
        np.testing.assert_allclose(work_b[w], one.take_accumulators()[0][0], rtol=1e-3)
        off += n
    assert batch.liner_angle()[1] / batch.liner_angle()[0] == pytest.approx(90.0 / 60.0 * (
        s1.critical_speed_rpm() / s2.critical_speed_rpm()), rel=1e-9)


def test_history_survives_rebuild():
    sim = _run_mill("2d", 3000, threads=1)

    def hist_by_pair():
        return {pair: h for pair, h in sim.pair_springs().items() if np.any(h != 0)}

    before = hist_by_pair()
    assert len(before) > 10  # lasting contacts with tangential springs
    sim.build_neighbors()
    after = hist_by_pair()
    assert before.keys() == after.keys()
    for key in before:
        np.testing.assert_array_equal(before[key], after[key])


def test_liner_slot_overflow_grows_and_keeps_contacts():
    sim = _run_mill("2d", 10, threads=1)
    # a ball wedged between shell and a lifter face touches two liner elements
    sim2 = Simulation(scene("2d"), positions=sim.model.x0, threads=1)
    sim2.wall_id = wp.full((sim2.model.n_balls, 1), -1, dtype=wp.int32)
    sim2.wall_hist = wp.zeros((sim2.model.n_balls, 1), dtype=sim2.vec3)
    sim2.n_slots = 1
    sim2._launches = {}
    sim2.set_omega(scene("2d").omega())
    sim2.step(20000)
    assert sim2.n_slots >= 2
    assert np.all(np.isfinite(sim2.state_numpy()[0]))


def test_fill_is_reproducible_from_the_seed_and_does_not_overlap():
    from warpmill.model import build_model

    for dim in ("2d", "3d"):
        a = build_model(scene(dim)).x0
        b = build_model(scene(dim)).x0
        c = build_model(scene(dim, **{"run.seed": 1})).x0
        np.testing.assert_array_equal(a, b)
        assert np.abs(a - c).max() > 1e-4
        d = np.linalg.norm(a[:, None, :] - a[None, :, :], axis=2)
        np.fill_diagonal(d, 1.0)
        assert d.min() > 0.03  # no two 30 mm balls overlap
        assert np.median(a[:, 1]) < 0.0  # in the lower part of the mill


@pytest.mark.parametrize("dim", ["2d", "3d"])
def test_lazy_rebuild_check_misses_no_contact(dim):
    """The GPU's scheme (flags read every K steps, trigger lowered to keep a margin),
    run here on the CPU: at every look the Verlet list still holds every touching pair,
    and the physics matches the every-step check."""
    s = scene(dim, **{"mill.speed_percent_critical": 90.0})
    lazy = Simulation(s, threads=1, lazy_flags=True)
    eager = Simulation(s, threads=1)
    assert lazy.check_every > 1 and eager.check_every == 1
    assert lazy.trigger < eager.trigger
    for sim in (lazy, eager):
        sim.set_omega(s.omega())
    for _ in range(20):
        lazy.step(lazy.check_every * 11)
        eager.step(lazy.check_every * 11)
        assert not untracked_touching_pairs(lazy).any()
    np.testing.assert_allclose(sum(lazy.energies()), sum(eager.energies()), rtol=0.05)
