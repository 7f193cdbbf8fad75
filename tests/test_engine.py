"""Fast paths against slow oracles: hash grid vs brute-force lists, Verlet-list
forces vs the O(N^2) kernel, one thread vs two, float64 vs float32, a batch of
worlds vs single mills, overflow re-allocation, history across rebuilds."""

import numpy as np
import pytest
import warp as wp

from helpers import liner_springs, scene, untracked_touching_pairs, watch_late_looks
from warpmill.engine import Simulation
from warpmill.kernels.ball_ball import make_all_pairs_kernel
from warpmill.schema import FIRST_ELEMENT_ID, SHELL_ID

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


@pytest.mark.parametrize("max_cells", [None, 6])
@pytest.mark.parametrize("pair_list", ["half", "full"])
@pytest.mark.parametrize("dim", DIMS)
def test_grid_list_equals_brute_force(dim, pair_list, max_cells, monkeypatch):
    """The hashed cell grid lists what testing every pair lists; with ``max_cells`` = 6 the
    grid is smaller than one ball's query box (its cells wrap onto themselves), so a query
    that visited a cell twice would list a pair twice (the row count below)."""
    import warpmill.model

    if max_cells:
        monkeypatch.setattr(warpmill.model, "MAX_GRID_CELLS", max_cells)
    rng = np.random.default_rng(3)
    n = {"2d": 60, "slab": 250, "3d": 400}[dim]
    x = _random_charge(dim, n, rng)
    s = scene(dim)
    a = Simulation(s, positions=x, threads=1, neighbor="grid", nbr_capacity=2, overlaps="allow", pair_list=pair_list)
    if max_cells:
        assert min(a.model.grid_dims[:2]) < 3 and np.prod(a.model.grid_dims) <= max_cells
    b = Simulation(s, positions=x, threads=1, neighbor="brute", overlaps="allow", pair_list=pair_list)
    sa, sb = _pair_sets(a), _pair_sets(b)
    assert sa == sb
    assert sum(len(p) for p in sa) > n  # the charge is dense: many pairs
    rows = a.lists[a.nlist].count.numpy()
    assert a.nbr_cap >= rows.max()  # grew from 2 without dropping any
    assert rows.sum() == sum(len(p) for p in sa) // (2 if pair_list == "half" else 1)  # a half list: once a pair
    if dim == "slab":
        # pairs across the periodic boundary are found
        z = x[:, 2]
        across = [(i, j) for i, p in enumerate(sa) for j in p if abs(z[i] - z[j]) > 0.045]
        assert across
    # rebuilt from other charges: cells empty now keep their start from the build before
    for _ in range(2):
        x2 = _random_charge(dim, n, rng)
        for sim in (a, b):
            sim.state.x.assign(x2.astype(sim.state.x.numpy().dtype))
            sim.build_neighbors()
        assert _pair_sets(a) == _pair_sets(b)


@pytest.mark.parametrize("pair_list", ["half", "full"])
@pytest.mark.parametrize("dim", ["2d", "slab"])
def test_grid_list_equals_brute_force_in_a_batch(dim, pair_list):
    """The build that tests every pair of a world scans only the ball's own world (balls are
    stored world by world): in a batch of worlds of different sizes it lists what the hash
    grid lists, and no pair crosses worlds (worlds overlap in space, each at its own place)."""
    rng = np.random.default_rng(11)
    sizes = {"2d": (30, 7, 45), "slab": (120, 40, 90)}[dim]
    xs = [_random_charge(dim, k, rng) for k in sizes]
    s = scene(dim)
    a = Simulation([s] * 3, positions=xs, threads=1, neighbor="grid", overlaps="allow", pair_list=pair_list)
    b = Simulation([s] * 3, positions=xs, threads=1, neighbor="brute", overlaps="allow", pair_list=pair_list)
    sa, sb = _pair_sets(a), _pair_sets(b)
    assert sa == sb
    bw = a.model.ball_world
    assert all(bw[j] == bw[i] for i, p in enumerate(sa) for j in p)
    assert all(any(sa[i] for i in np.flatnonzero(bw == k)) for k in range(3))  # every world has pairs


def test_list_build_is_chosen_by_its_cost():
    """"auto" takes the build that tests every pair of a world where that costs less than the
    hash grid (``BUILD_COST_NS``), on both sides of the threshold, and the grid on a GPU."""
    from warpmill.model import BUILD_COST_NS, neighbor_build

    c = BUILD_COST_NS
    # the largest single world whose pairs cost less than the grid: n^2 pair / 2 < fixed + n ball
    n = int(np.floor((c["grid_ball"] + np.sqrt(c["grid_ball"] ** 2 + 2 * c["pair"] * c["grid_fixed"])) / c["pair"]))
    assert neighbor_build(np.zeros(n, int), True) == "brute"
    assert neighbor_build(np.zeros(n + 1, int), True) == "grid"
    assert neighbor_build(np.zeros(n, int), False) == "grid"
    many = np.repeat(np.arange(200), n // 4)  # many small worlds: pairs grow with the worlds' size only
    assert neighbor_build(many, True) == "brute"
    assert Simulation(scene("2d"), threads=1).neighbor == "brute"  # the default mill: 44 balls
    with pytest.raises(ValueError, match="neighbor = 'fast'.*'auto', 'grid', 'brute'"):
        Simulation(scene("2d"), threads=1, neighbor="fast")


@pytest.mark.parametrize("pair_list", ["half", "full"])
@pytest.mark.parametrize("dim", DIMS)
def test_list_forces_equal_all_pairs_oracle(dim, pair_list):
    rng = np.random.default_rng(5)
    n = {"2d": 60, "slab": 250, "3d": 400}[dim]
    x = _random_charge(dim, n, rng)
    v = rng.normal(0, 0.5, (n, 3))
    w = rng.normal(0, 20, (n, 3))
    if dim == "2d":
        v[:, 2] = 0
        w[:, :2] = 0
    s = scene(dim, **{"mill.gravity": 0.0})
    sim = Simulation(s, positions=x, velocities=v, spins=w, threads=1, overlaps="allow", pair_list=pair_list)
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


@pytest.mark.parametrize("neighbor", ["grid", "brute"])
@pytest.mark.parametrize("pair_list", ["half", "full"])
@pytest.mark.parametrize("dim", DIMS)
def test_rebuild_carries_each_spring_by_partner(dim, pair_list, neighbor):
    """A rebuild gives each listed pair the spring its partner's entry held in the old row and
    a new pair none, whatever the old row's order: every old entry gets its own spring, each
    old row is shuffled (so the build's search through it cannot rely on the order of its own
    scan), and the balls move so that pairs enter and leave the list.  The oracle is the
    {(i, j): spring} of the old rows."""
    rng = np.random.default_rng(5)
    n = {"2d": 60, "slab": 250, "3d": 400}[dim]
    x = _random_charge(dim, n, rng)
    sim = Simulation(scene(dim), positions=x, threads=1, neighbor=neighbor, overlaps="allow", pair_list=pair_list)
    lst = sim.lists[sim.nlist]
    nbr, hist = lst.nbr.numpy(), lst.hist.numpy()
    count = np.minimum(lst.count.numpy(), nbr.shape[1])
    old = {}
    for i in range(n):
        c = count[i]
        order = rng.permutation(c)
        nbr[i, :c] = nbr[i, :c][order]
        hist[i, :c] = rng.uniform(-1e-5, 1e-5, (c, 3))
        old.update({(i, int(j)): hist[i, k].copy() for k, j in enumerate(nbr[i, :c])})
    lst.nbr.assign(nbr)
    lst.hist.assign(hist)
    moved = x + rng.normal(0.0, 0.002, x.shape) * (np.array([1, 1, 0]) if dim == "2d" else 1)
    if dim == "slab":
        moved[:, 2] %= sim.model.world_length[0]
    sim.state.x.assign(moved.astype(sim.state.x.numpy().dtype))
    sim.build_neighbors()
    lst = sim.lists[sim.nlist]
    nbr, hist = lst.nbr.numpy(), lst.hist.numpy()
    count = np.minimum(lst.count.numpy(), nbr.shape[1])
    kept = new = 0
    for i in range(n):
        for k in range(count[i]):
            want = old.get((i, int(nbr[i, k])))
            kept, new = kept + (want is not None), new + (want is None)
            np.testing.assert_array_equal(hist[i, k], np.zeros(3) if want is None else want, err_msg=f"{(i, nbr[i, k])}")
    assert kept > n and new > 0  # most pairs lasted, some are new


def _liner_overlaps(x, theta, radius, geometry, margin, corners):
    """{(ball, element id)} of the balls overlapping the shell, a lifter face (where the ball
    projects on it) or, with ``corners``, a lifter corner by more than ``margin`` [m]; the
    liner turned by theta."""
    c, s = np.cos(theta), np.sin(theta)
    p = np.stack([c * x[:, 0] + s * x[:, 1], -s * x[:, 0] + c * x[:, 1]], 1)
    rho = np.hypot(x[:, 0], x[:, 1])
    out = {(int(i), SHELL_ID) for i in np.flatnonzero(radius - (geometry.shell_radius - rho) > margin)}
    a, b = geometry.segments[:, 0], geometry.segments[:, 1]
    e = b - a
    t = np.einsum("nkd,kd->nk", p[:, None, :] - a[None], e) / np.einsum("kd,kd->k", e, e)
    dist = np.linalg.norm(p[:, None, :] - (a[None] + t[..., None] * e[None]), axis=2)
    hit = (t > 0) & (t < 1) & (radius[:, None] - dist > margin)
    out |= {(int(i), FIRST_ELEMENT_ID + int(k)) for i, k in zip(*np.nonzero(hit))}
    if corners:
        dist = np.linalg.norm(p[:, None, :] - geometry.points[None], axis=2)
        first = FIRST_ELEMENT_ID + len(geometry.segments)
        out |= {(int(i), first + int(k)) for i, k in zip(*np.nonzero(radius[:, None] - dist > margin))}
    return out


def test_held_bits_are_the_slots_in_use_and_the_slots_stop_at_their_limit():
    """``WallContacts.held`` (the bits a ball's liner visit leaves, which spare the other balls
    reading their slots) is, after every step, exactly the set of slots holding an element,
    in a turning mill with lifters that grows its slots from one; slots grow up to
    MAX_LINER_SLOTS and no further, and asking for more is refused by name."""
    from warpmill import state as st

    s = scene("2d")
    sim = Simulation(s, threads=1, liner_slots=1)
    sim.set_omega(s.omega())
    seen = 0
    for _ in range(40):
        sim.step(500)
        ids = sim.walls.wall_id.numpy()
        bits = (ids >= 0) * (1 << np.arange(ids.shape[1]))
        np.testing.assert_array_equal(sim.walls.held.numpy(), bits.sum(axis=1))
        seen += int((ids >= 0).sum())
    assert seen > 100 and sim.n_slots > 1  # contacts were held, and the slots grew
    sim.n_slots = 16
    sim._grow_slots()
    assert sim.n_slots == st.MAX_LINER_SLOTS == 31
    with pytest.raises(RuntimeError, match="more than 31 liner elements"):
        sim._grow_slots()
    for bad in (0, 32):
        with pytest.raises(ValueError, match="liner_slots = .*: allowed 1 to 31"):
            Simulation(s, liner_slots=bad)


def test_liner_slot_overflow_grows_and_keeps_contacts():
    """One liner slot per ball.  The first ball to meet a second liner element while its slot
    holds another (two at once, or handing over from one to the next: a slot is freed at the
    end of the step) overflows it.  Against the same mill with 4 slots, step by step: up to and
    including that step the runs are the same (the contact that found no slot is computed
    without history, as a fresh one is); after it the slots have grown and hold every contact
    they held with its spring; one step later the lost contact has a slot again and every
    other spring agrees.  Then every ball pressed against the shell and a lifter face at once
    keeps both in its slots, and the slots hold nothing else."""
    s = scene("2d")
    a = Simulation(s, threads=1, liner_slots=1, lazy_flags=False)  # flags looked at after every step
    b = Simulation(s, threads=1, liner_slots=4, lazy_flags=False)
    for sim in (a, b):
        sim.set_omega(s.omega())
    for _ in range(20000):
        before = liner_springs(a)
        a.step(1)
        b.step(1)
        if a.n_slots > 1:
            break
    assert a.n_slots == 2 and a.n_slot_overflows == 1 and b.n_slots == 4
    for u, v in zip(a.state_numpy(), b.state_numpy()):
        np.testing.assert_allclose(u, v, rtol=0, atol=1e-9)
    ka, kb = liner_springs(a), liner_springs(b)
    lost = set(kb) - set(ka)
    assert lost and set(ka) <= set(kb)
    assert any(np.any(ka[c] != 0) for c in ka)  # lasting contacts with springs are among them
    for c in ka:
        np.testing.assert_allclose(ka[c], kb[c], rtol=0, atol=1e-12)
    for i, e in lost:  # it found its ball's slot taken by another element
        assert any(j == i and f != e for j, f in before)
    a.step(1)
    b.step(1)
    ka, kb = liner_springs(a), liner_springs(b)
    assert set(ka) == set(kb)
    for c in set(ka) - lost:
        np.testing.assert_allclose(ka[c], kb[c], rtol=0, atol=1e-12)
    # two contacts at once: after a step the slots hold the contacts of the positions it
    # started from (pressed into the shell or a face by > 1 um), and no element the ball
    # no longer touches (a slot is freed when its contact ends)
    geometry, radius = s.geometry(), a.model.radius
    doubles = 0
    for _ in range(10000):
        x, theta = a.state_numpy()[0], a.liner_angle()[0]
        a.step(1)
        now = _liner_overlaps(x, theta, radius, geometry, 1e-6, corners=False)
        held = set(liner_springs(a))
        assert now <= held <= _liner_overlaps(x, theta, radius, geometry, -1e-6, corners=True)
        balls = [i for i, _ in now]
        doubles += len(balls) - len(set(balls))
        if doubles >= 50:
            break
    assert doubles >= 50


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


@pytest.mark.parametrize("dim", ["2d", "slab"])
def test_pipelined_flag_look_acts_one_interval_late_within_its_margin(dim):
    """The GPU's pipelined look (``Simulation.pipeline``: the flags of interval i are acted on
    while interval i + 1 runs), run here on the CPU: the trigger keeps a margin of two
    intervals, and at every late look, before it acts, no ball has moved half the skin since
    the list was built and the list holds every touching pair; a run of events and
    rebuilds matches the every-step check (and events all arrive)."""
    s = scene(dim, **{"mill.speed_percent_critical": 90.0, "run.events": True})
    pipe = Simulation(s, threads=1, lazy_flags=True, graphs=False, pipeline=True)
    lazy = Simulation(s, threads=1, lazy_flags=True, graphs=False, pipeline=False)
    eager = Simulation(s, threads=1, lazy_flags=False)
    v_b_dt = (0.5 * lazy.model.skin - lazy.trigger) / lazy.check_every
    assert pipe.trigger == pytest.approx(0.5 * pipe.model.skin - 2 * pipe.check_every * v_b_dt)
    assert pipe.check_every <= lazy.check_every // 2 + 1
    looks = watch_late_looks(pipe)
    for sim in (pipe, eager):
        sim.set_omega(s.omega())
        sim.step(3000)
    assert len(looks) > 3000 / pipe.check_every * 0.9 and pipe.n_rebuilds > 3
    assert max(looks) > pipe.trigger  # rebuilds were asked for, and acted on late
    np.testing.assert_allclose(sum(pipe.energies()), sum(eager.energies()), rtol=0.05)
    ev_p, ev_e = pipe.take_events(close_open=True), eager.take_events(close_open=True)
    assert abs(len(ev_p) - len(ev_e)) <= 0.05 * len(ev_e)
    with pytest.raises(ValueError, match="lazy_flags"):
        Simulation(s, threads=1, lazy_flags=False, pipeline=True)


@pytest.mark.parametrize("dim", ["2d", "3d"])
def test_lazy_rebuild_check_misses_no_contact(dim):
    """The GPU's scheme (flags read every K steps, trigger lowered to keep a margin),
    run here on the CPU: at every look the Verlet list still holds every touching pair,
    and the physics matches the every-step check."""
    s = scene(dim, **{"mill.speed_percent_critical": 90.0})
    lazy = Simulation(s, threads=1, lazy_flags=True, graphs=False)
    eager = Simulation(s, threads=1, lazy_flags=False)
    assert lazy.check_every > 1 and eager.check_every == 1
    assert lazy.trigger < eager.trigger
    for sim in (lazy, eager):
        sim.set_omega(s.omega())
    for _ in range(20):
        lazy.step(lazy.check_every * 11)
        eager.step(lazy.check_every * 11)
        assert not untracked_touching_pairs(lazy).any()
    np.testing.assert_allclose(sum(lazy.energies()), sum(eager.energies()), rtol=0.05)


def test_explicit_positions_of_a_batch_go_one_list_per_world():
    """A batch built from its own fill's positions, given back as one array per world, is the
    same model; a list of the wrong length, or a flat array for a batch, names the field."""
    from warpmill.model import build_model
    from warpmill.scene import default_scene

    scenes = [default_scene().with_overrides(['domain.dimension="2d"', "media.count=10", f"run.seed={k}",
                                              f"mill.speed_percent_critical={60 + 10 * k}"]) for k in range(3)]
    filled = build_model(scenes)
    per = [filled.x0[filled.ball_world == w] for w in range(3)]
    again = build_model(scenes, per)
    np.testing.assert_array_equal(again.x0, filled.x0)
    np.testing.assert_array_equal(again.ball_world, filled.ball_world)
    with pytest.raises(ValueError, match="positions: a batch of 3 worlds takes a list of 3 arrays"):
        build_model(scenes, per[:2])
    with pytest.raises(ValueError, match="positions: a batch of 3 worlds"):
        build_model(scenes, filled.x0)
    with pytest.raises(ValueError, match="diameters of world 1: 3 given for 10 positions"):
        build_model(scenes, per, [np.full(10, 0.03), np.full(3, 0.03), np.full(10, 0.03)])


@pytest.mark.parametrize("dim", DIMS)
def test_given_balls_outside_the_mill_or_not_finite_are_refused(dim):
    """Positions, diameters, velocities and spins given by the caller: a centre outside the
    liner's outer radius (or beyond an end wall, or off a 2D mill's plane), a non-finite value,
    a diameter <= 0 or rows that are not (x, y, z) each raise an error naming the field, the ball
    and the allowed range; the charge the fill made, given back, is accepted."""
    from warpmill.model import build_model

    s = scene(dim)
    m = build_model(s)
    x, d = m.x0.copy(), 2 * m.radius
    build_model(s, x, d)
    outer = s.geometry().outer_radius

    def moved(k, delta):
        y = x.copy()
        y[k] += delta
        return y

    rho = np.hypot(x[5, 0], x[5, 1])
    out = moved(5, [(outer - rho + 1e-6) * x[5, 0] / rho, (outer - rho + 1e-6) * x[5, 1] / rho, 0.0])
    with pytest.raises(ValueError, match=r"positions of world 0: ball 5 is at radius .* outside the liner \(its outer radius 0.2 m\)"):
        build_model(s, out)
    with pytest.raises(ValueError, match="positions of world 0: ball 2 has a non-finite coordinate"):
        build_model(s, moved(2, [np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"positions of world 0: shape \(\d+, 2\) is not one \(x, y, z\) row per ball"):
        build_model(s, x[:, :2])
    bad_d = d.copy()
    bad_d[7] = 0.0
    with pytest.raises(ValueError, match="diameters of world 0: ball 7 has diameter 0.0; must be finite and > 0"):
        build_model(s, x, bad_d)
    if dim == "3d":
        with pytest.raises(ValueError, match=r"ball 4 is at z = -0.001 m, outside the end walls; centres must have 0 <= z <= mill.length = 0.4 m"):
            build_model(s, moved(4, [0.0, 0.0, -0.001 - x[4, 2]]))
    if dim == "2d":
        with pytest.raises(ValueError, match="ball 3 is at z = 0.01 m; a 2D mill's discs lie in the plane z = 0"):
            build_model(s, moved(3, [0.0, 0.0, 0.01]))
    v = np.zeros_like(x)
    v[9, 1] = np.inf
    with pytest.raises(ValueError, match="velocities: ball 9 has a non-finite value"):
        Simulation(s, positions=x, velocities=v, threads=1, overlaps="allow")
    with pytest.raises(ValueError, match=r"spins: shape \(\d+, 2\) is not one"):
        Simulation(s, positions=x, spins=v[:, :2], threads=1, overlaps="allow")


def test_drive_and_step_arguments_are_checked():
    """The liner's speed and angle (one finite value, or one per world) and the number of steps
    (a whole number >= 0) are refused otherwise, with the field named; nothing is stepped."""
    sim = Simulation([scene("2d")] * 2, threads=1)
    x0 = sim.state_numpy()[0]
    with pytest.raises(ValueError, match="omega = nan: must be finite"):
        sim.set_omega(float("nan"))
    with pytest.raises(ValueError, match=r"omega: \(3,\) given; one value, or one per world \(2\)"):
        sim.set_omega([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="theta = inf: must be finite"):
        sim.set_liner_angle(float("inf"))
    for bad in (-1, 1.5, True, "10"):
        with pytest.raises(ValueError, match=f"n_steps = {bad!r}: must be a whole number >= 0"):
            sim.step(bad)
    assert sim.step_index == 0
    np.testing.assert_array_equal(sim.state_numpy()[0], x0)
    sim.set_omega(np.array([1.0, -2.0]))
    sim.step(np.int64(3))
    sim.step(0)
    assert sim.step_index == 3
    np.testing.assert_allclose(sim.liner_angle(), [3.0 * sim.dt, -6.0 * sim.dt])
