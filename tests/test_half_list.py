"""The half list (CPU default: each pair listed and computed once, its force added to both
balls) and the full list split over lanes (a row pass, L threads a row) against the full
list gathered in the step (the GPU's way: each pair computed from both sides), which is
their oracle: the same pairs, the same forces and springs, the same run."""

import numpy as np
import pytest

from helpers import scene
from warpmill.engine import Simulation
from warpmill.state import balanced_parts, pair_order, pair_parts

DIMS = ["2d", "slab", "3d"]
F64 = {"run.precision": "float64", "run.events": True}


def _turned(dim, pair_list, steps):
    s = scene(dim, **F64)
    sim = Simulation(s, threads=1, pair_list=pair_list)
    sim.step(steps // 2)
    sim.set_omega(s.omega())
    sim.step(steps - steps // 2)
    return sim


@pytest.mark.parametrize("dim", DIMS)
def test_half_list_rows_hold_each_full_list_pair_once(dim):
    half, full = _turned(dim, "half", 400), _turned(dim, "full", 400)
    lst = half.lists[half.nlist]
    nb, cnt = lst.nbr.numpy(), np.minimum(lst.count.numpy(), half.nbr_cap)
    rows = [(i, int(j)) for i in range(len(cnt)) for j in nb[i, :cnt[i]]]
    assert rows and all(j > i for i, j in rows)  # a row holds its partners j > i only
    full_pairs = set(zip(*(a.tolist() for a in full.neighbor_pairs())))
    assert set(rows) | {(j, i) for i, j in rows} == full_pairs
    assert 2 * len(rows) == len(full_pairs)


@pytest.mark.parametrize("other", ["half", "lanes"])
@pytest.mark.parametrize("dim", DIMS)
def test_half_and_full_lists_run_alike(dim, other):
    """Float64, a turning mill with lifters, friction and events: positions, springs, energies
    and collision events of the half list (or of the full list's rows split over lanes,
    ``pair_list="lanes"``) and the full list agree to round-off (only the order of the sums
    differs)."""
    steps = 3000
    half, full = _turned(dim, other, steps), _turned(dim, "full", steps)
    if other == "lanes":
        assert half.launch_counts["rows"] == steps and half.features.row_lanes > 1
    for a, b in zip(half.state_numpy(), full.state_numpy()):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.abs(b).max()))
    sh, sf = half.pair_springs(), full.pair_springs()
    touching = {p for p, h in sf.items() if np.any(h != 0)}
    assert len(touching) >= 6  # lasting contacts with springs (each pair in both orders)
    assert {p for p, h in sh.items() if np.any(h != 0)} == touching
    for p in touching:
        np.testing.assert_allclose(sh[p], sf[p], rtol=1e-6, atol=1e-15)
    acc_h, acc_f = half.take_accumulators(), full.take_accumulators()
    for a, b in zip(acc_h, acc_f):
        np.testing.assert_allclose(a, b, rtol=1e-7)
    ev_h, ev_f = half.take_events(close_open=True), full.take_events(close_open=True)
    assert len(ev_h) == len(ev_f) > 0
    key = ["kind", "i", "j", "t0"]
    ev_h, ev_f = np.sort(ev_h, order=key), np.sort(ev_f, order=key)
    for f in ("kind", "i", "j"):
        np.testing.assert_array_equal(ev_h[f], ev_f[f])
    for f in ("e_imp", "dn", "dt"):
        np.testing.assert_allclose(ev_h[f], ev_f[f], rtol=1e-6, atol=1e-15)


def test_pair_parts_are_the_halves_of_each_world():
    """Part of a ball = which half of its world its index lies in (the first, larger half 0),
    so a world sums its pairs as it does alone; the pair pass runs part 0 then part 1; a batch
    of one-ball worlds has no part 1 (and is then never split over two threads)."""
    bw = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2])
    np.testing.assert_array_equal(pair_parts(bw), [0, 0, 1, 0, 1, 0, 0, 1, 1])
    order, n0 = pair_order(pair_parts(bw), 9)
    np.testing.assert_array_equal(order, [0, 1, 3, 5, 6, 2, 4, 7, 8])
    assert n0 == 5
    order, n0 = pair_order(pair_parts(bw), 5)  # worlds 0 and 1 active
    np.testing.assert_array_equal(order, [0, 1, 3, 2, 4])
    assert n0 == 3
    _, n0 = pair_order(pair_parts(np.arange(4)), 4)
    assert n0 == 4


def test_balanced_parts_cut_each_world_where_its_pairs_halve():
    """After a rebuild each world's parts are cut where its listed pairs split in two: the
    first ball whose world's rows before it hold half the pairs or more starts part 1 (the
    world's first ball always in part 0); a world with no pairs keeps the halves; balls past
    the active ones keep the halves."""
    bw = np.array([0, 0, 0, 0, 1, 1, 1, 2, 3, 3, 3, 3])
    counts = np.array([3, 1, 1, 1, 0, 0, 0, 5, 1, 1, 1, 1])
    # world 0: rows before = 0, 3, 4, 5 of 6; world 1: no pairs (halves of 3); world 2: one
    # ball; world 3 retired (not active): halves of 4
    np.testing.assert_array_equal(balanced_parts(bw, counts, 8), [0, 1, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1])
    counts[:4] = [1, 1, 1, 3]  # the pairs at the end: the cut moves up (rows before 0, 1, 2, 3 of 6)
    np.testing.assert_array_equal(balanced_parts(bw, counts, 8)[:4], [0, 0, 0, 1])


def _row_weights(x, radius, nbr, counts, period=None):
    """The oracle of a row's weight: its listed pairs, plus TOUCH_WEIGHT for each touching now
    (numpy, float64; ``period``: the periodic length along z of each ball's world, or None)."""
    from warpmill.kernels.neighbors import TOUCH_WEIGHT

    x = np.asarray(x, dtype=np.float64)
    out = np.array(counts, dtype=np.int64)
    for i in range(len(counts)):
        j = np.asarray(nbr[i, : counts[i]])
        d = x[i] - x[j]
        if period is not None:
            d[:, 2] -= period[i] * np.floor(d[:, 2] / period[i] + 0.5)
        out[i] += TOUCH_WEIGHT * int(np.sum((d * d).sum(1) < (radius[i] + radius[j]) ** 2))
    return out


@pytest.mark.parametrize("n_active", [12, 8, 1])
def test_pair_split_on_the_device_equals_the_host_rules(n_active):
    """The parts, the pair pass's order and their meeting point that a rebuild computes on the
    device (``pair_split``) are those of ``balanced_parts`` and ``pair_order`` with the rows
    weighed by the oracle (listed pairs, touching ones TOUCH_WEIGHT times): worlds with pairs,
    without, of one ball, periodic or not, and balls past the active ones left as they were."""
    import warp as wp

    from warpmill.kernels.neighbors import make_pair_split

    rng = np.random.default_rng(n_active)
    bw = np.array([0, 0, 0, 0, 1, 1, 1, 2, 3, 3, 3, 3], dtype=np.int32)
    n, cap = len(bw), 4
    period = np.full(n, 0.05)
    touched = 0
    for trial in range(20):
        periodic = trial % 2
        x = rng.uniform(0.0, 0.05, (n, 3))
        radius = rng.uniform(0.006, 0.016, n)
        nbr = np.zeros((n, cap), dtype=np.int32)
        counts = np.zeros(n, dtype=np.int32)
        for i in range(n):  # a half list's rows: partners j > i of the same world
            later = np.flatnonzero((bw == bw[i]) & (np.arange(n) > i))
            pick = rng.permutation(later)[: rng.integers(0, min(cap, len(later)) + 1)]
            counts[i] = len(pick)
            nbr[i, : len(pick)] = pick
        if trial % 3 == 0:
            counts[4:7] = 0  # world 1 without pairs
        stale = rng.integers(0, 2, n).astype(np.int32)
        parts, order = wp.array(stale, dtype=wp.int32), wp.zeros(n_active, dtype=wp.int32)
        meet, weight = wp.zeros(1, dtype=wp.int32), wp.zeros(n, dtype=wp.int32)
        wp.launch(make_pair_split(wp.float64, bool(periodic)), dim=1, inputs=[
            n_active, wp.array(bw, dtype=wp.int32), wp.array(counts, dtype=wp.int32), wp.array(nbr, dtype=wp.int32),
            wp.array(x, dtype=wp.vec3d), wp.array(radius, dtype=wp.float64), wp.array(period, dtype=wp.float64),
            weight, parts, order, meet])
        weights = _row_weights(x, radius, nbr, counts, period if periodic else None)
        touched += int(weights.sum() > counts.sum())
        want = balanced_parts(bw, weights, n_active)
        want_order, want_at = pair_order(want, n_active)
        np.testing.assert_array_equal(parts.numpy()[:n_active], want[:n_active])
        np.testing.assert_array_equal(parts.numpy()[n_active:], stale[n_active:])
        np.testing.assert_array_equal(order.numpy(), want_order)
        assert int(meet.numpy()[0]) == want_at
    assert touched >= 15  # most trials hold touching pairs, which weigh more


def _engine_weights(sim):
    """The oracle's weights of a simulation's current rows and positions."""
    lst = sim.lists[sim.nlist]
    period = sim.model.world_length[sim.model.ball_world] if sim.features.periodic else None
    return _row_weights(sim.state_numpy()[0], sim.model.radius, lst.nbr.numpy(), lst.count.numpy(), period)


def test_a_rebuild_sets_the_parts_of_its_rows():
    """After each rebuild, and when a world retires, the engine's parts, order and meeting
    point are the host's rules applied to the rows and positions (a batch of three worlds)."""
    sim = Simulation([scene("2d")] * 3, threads=1)
    for k in range(4):
        sim.step(400)
        if k == 2:
            sim.set_active_worlds(2)
        else:
            sim.build_neighbors()
        want = balanced_parts(sim.model.ball_world, _engine_weights(sim), sim.n_active)
        order, at = pair_order(want, sim.n_active)
        np.testing.assert_array_equal(sim.dmodel.pair_part.numpy()[: sim.n_active], want[: sim.n_active])
        np.testing.assert_array_equal(sim.pair_order.numpy(), order)
        assert sim.pair_at == at


def test_a_settling_bed_splits_its_pairs_evenly_between_the_parts():
    """In a settling slab (more pairs at the bottom of the bed, where the first balls lie) the
    two parts' listed pairs after a rebuild differ by at most one row's worth, not by the
    skew of the halves by index."""
    s = scene("slab")
    sim = Simulation(s, threads=1)
    sim.step(4000)
    sim.build_neighbors()
    weights = _engine_weights(sim)[: sim.n_active]
    parts = sim.dmodel.pair_part.numpy()[: sim.n_active]
    p0, p1 = weights[parts == 0].sum(), weights[parts == 1].sum()
    assert abs(p0 - p1) <= weights.max()
    halves = pair_parts(sim.model.ball_world)[: sim.n_active]
    h0, h1 = weights[halves == 0].sum(), weights[halves == 1].sum()
    assert abs(h0 - h1) > weights.max()  # the halves by index were skewed (what the cut mends)


def test_batch_of_one_ball_worlds_on_two_threads():
    """Every ball in part 0: the pair pass must not be split (two threads would write one
    part); one and two threads agree bit for bit."""
    s = scene("2d", **{"media.count": 1})
    out = []
    for threads in (1, 2):
        sim = Simulation([s] * 3, threads=threads)
        sim.step(500)
        out.append(sim.state_numpy()[0])
    np.testing.assert_array_equal(out[0], out[1])


def test_pair_pass_writes_only_the_part_of_the_balls_it_runs():
    """What makes two threads safe: the pair pass over one part's balls writes the sums of that
    part only (and every pair's force lands on both balls: with the other part's pairs not
    run, the part's forces still sum to zero over the balls, Newton's third law)."""
    import warp as wp

    s = scene("slab", **{"run.precision": "float64"})
    sim = Simulation(s, threads=1, pair_list="half")
    sim.step(3000)  # a settling charge with many contacts
    n, n0 = sim.n_active, sim.pair_at
    for part, (off, cnt) in enumerate(((0, n0), (n0, n - n0))):
        for arr in (sim.sums.force, sim.sums.torque, sim.sums.energy):
            arr.zero_()
        wp.launch(sim.k_pairs, dim=cnt, device=sim.device,
                  inputs=[off, sim.pair_order, 0, sim.dmodel, sim.state, sim.lists[sim.nlist], sim.acc,
                          sim.sums])
        f, other = sim.sums.force.numpy(), 1 - part
        assert np.abs(f[part]).max() > 0 and not np.any(f[other])
        assert not np.any(sim.sums.torque.numpy()[other]) and not np.any(sim.sums.energy.numpy()[other])
        np.testing.assert_allclose(f[part].sum(axis=0), 0.0, atol=1e-9 * np.abs(f[part]).max())


@pytest.mark.parametrize("dim", ["2d", "slab"])
def test_two_threads_several_steps_a_launch_equal_one_thread(dim):
    """Two threads make up to STEPS_PER_LAUNCH steps a launch, meeting between steps, and stop
    after a step that asks for a rebuild or more liner slots: with the flags looked at after
    every step (lazy_flags off), that is one thread's schedule, so the runs are bit-identical
    (states, accumulators, events) through rebuilds, with far fewer launches than steps."""
    from helpers import assert_same_run
    from warpmill.kernels.two_threads import STEPS_PER_LAUNCH

    s = scene(dim, **{"run.events": True, "run.precision": "float64", "mill.speed_percent_critical": 90.0})
    one = Simulation(s, threads=1, lazy_flags=False, liner_slots=1)
    two = Simulation(s, threads=2, lazy_flags=False, liner_slots=1)
    assert two.k_thread is not None and two.steps_per_launch == STEPS_PER_LAUNCH > 1
    for sim in (one, two):
        sim.step(700)
        sim.set_omega(s.omega())
        sim.step(1301)
    launches = two.launch_counts["thread_step"] / 2
    assert two.n_rebuilds == one.n_rebuilds > 5 and two.n_slot_overflows == one.n_slot_overflows
    assert launches < 2001 / 2  # several steps a launch
    assert launches > 2001 / STEPS_PER_LAUNCH  # ... cut short where a step asked for a rebuild
    assert_same_run(one, two)


@pytest.mark.parametrize("dim, lazy", [("2d", False), ("slab", False), ("2d", True)])
def test_one_thread_several_steps_a_launch_equal_a_launch_a_step(dim, lazy):
    """One CPU thread runs the threads' kernel alone, up to steps_per_launch steps a launch,
    stopping after a step that asks for a rebuild or more liner slots (flags looked at after
    every step) or at the next look (lazy flags): bit-identical (states, accumulators,
    events, rebuilds, slot growth) to the pair pass and the step kernel launched once a step
    from Python, with far fewer launches."""
    from helpers import assert_same_run

    s = scene(dim, **{"run.events": True, "run.precision": "float64", "mill.speed_percent_critical": 90.0})
    solo = Simulation(s, threads=1, lazy_flags=lazy, graphs=False, liner_slots=1)
    ref = Simulation(s, threads=1, lazy_flags=lazy, graphs=False, liner_slots=1, steps_per_launch=1)
    assert solo.steps_per_launch > 1
    for sim in (solo, ref):
        sim.step(700)
        sim.set_omega(s.omega())
        sim.step(1301)
    assert solo.n_rebuilds == ref.n_rebuilds > 5 and solo.n_slot_overflows == ref.n_slot_overflows
    assert dim == "2d" or solo.n_slots > 1  # the slab's end walls overflow one slot: the launch stopped for it
    assert ref.launch_counts["solo_step"] == 0 and ref.launch_counts["step"] == 2001
    assert 2001 / solo.steps_per_launch < solo.launch_counts["solo_step"] < 2001 / 2
    assert_same_run(solo, ref)


def test_two_threads_balance_their_balls_by_the_work_inside_the_launch():
    """Both threads leave a launch together (they meet between steps), so the split of the balls
    is balanced by what each thread's balls took inside it (time-stamp cycles, the waits left
    out): a split put at an eighth of the balls moves most of the way to the middle at the
    next rebuild.  (A split balanced by the launches' wall times would not move.)"""
    s = scene("slab", **{"mill.speed_percent_critical": 90.0})
    sim = Simulation(s, threads=2, lazy_flags=False)
    sim.step(200)
    n = sim.n_active
    sim.split.at = n // 8
    sim._forget_launches()
    r0 = sim.n_rebuilds
    while sim.n_rebuilds == r0:
        sim.step(8)
    assert sim.split.at > n // 3, (sim.split.at, n)


def test_two_threads_that_lose_each_other_raise_instead_of_hanging(monkeypatch):
    """Two CPU threads meet inside one launch each (kernels/two_threads.py); when one never
    comes (here: its launch is dropped), the other gives up after the spin limit and the
    step raises, naming the cause."""
    from warpmill.kernels import two_threads

    monkeypatch.setattr(two_threads, "BARRIER_SPIN_LIMIT", 10_000_000)  # ~0.1 s instead of ~15 s
    sim = Simulation(scene("3d"), threads=2)
    sim.step(3)  # both threads: fine
    assert sim.launch_counts["thread_step"] >= 2  # (one launch of up to STEPS_PER_LAUNCH steps each)

    def alone(fn0, fn1, kernel, timed=False):
        fn0()  # the second thread's launch is lost

    monkeypatch.setattr(sim.split, "both", alone)
    with pytest.raises(RuntimeError, match="lost each other"):
        sim.step(1)
