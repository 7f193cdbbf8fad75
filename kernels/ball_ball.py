"""Ball-ball contacts through the Verlet list, and the O(N^2) oracle.

Three ways over one pair law (``pair_law``):

- full list (GPU): ball i's row holds all its partners; each pair is computed from both
  sides and thread i writes ball i only (no atomics, the result independent of the launch
  order).  Each side keeps its own copy of the pair's tangential history (in its row);
  the copies evolve as mirror images.
- full list split over lanes (``Features.row_lanes``): the same rows, L threads a row in a
  row pass before the step (``make_row_pass``), each writing its part of the PairSums (or,
  ``Features.lane_sum`` on a GPU, lane 0 the row's sum through warp shuffles).
- half list (CPU, ``Features.half_list``): row i holds the partners j > i; the pair pass
  computes each pair once and adds its force to both balls (``PairSums``, one part per
  CPU thread's range), so the law runs once a pair, as Newton's third law allows.

The pair's energies are booked half on each side; its collision event is tracked on the
i < j side only.
"""


import functools

import warp as wp

from warpmill.schema import KIND_BALL_BALL

from .contacts import PAIR_BALL_BALL, make_common
from .events import make_event_funcs
from .features import Features
from .launch_shape import kernel_options
from .types import make_types


@functools.cache
def make_pair_funcs(feat: Features):
    """row_entry: the physics and bookkeeping of one pair of a list row (``pair_law``,
    ``pair_touched``, ``pair_apart``, ``separation``), shared by the gather of a full list, its
    row pass over lanes and the pair pass of a half list."""
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    common = make_common(feat)
    min_image, contact_law, spin_cross = common.min_image, common.contact_law, common.spin_cross
    ev_f = make_event_funcs()

    @wp.func
    def pair_law(
        d: vec3,
        dist2: float_t,
        rsum: float_t,
        ri: float_t,
        rj: float_t,
        vi: vec3,
        wi: vec3,
        mi: float_t,
        vj: vec3,
        wj: vec3,
        mj: float_t,
        hist: vec3,
        mat: T.Material,
        dt: float_t,
    ):
        """Ball i touching ball j (``d`` = x_i - x_j, |d|^2 = ``dist2`` < ``rsum``^2): the law's
        output for ball i, its lever arm and ball j's (from each centre to the contact
        point), and the normal relative velocity."""
        half = float_t(0.5)
        dist = wp.sqrt(dist2)
        n = d * (float_t(1.0) / dist)  # one division, not three
        overlap = rsum - dist
        arm_i = -n * (ri - half * overlap)
        arm_j = n * (rj - half * overlap)
        v_rel = vi + spin_cross(wi, arm_i) - (vj + spin_cross(wj, arm_j))
        m_eff = mi * mj / (mi + mj)
        out = contact_law(n, overlap, v_rel, hist, m_eff, mat.k_n, mat.k_s, mat.damp_n, mat.damp_t, mat.mu,
                          mat.clip, dt)
        return out, arm_i, arm_j, wp.dot(v_rel, n), m_eff

    @wp.func
    def ended_spring(h: vec3, k_s: float_t) -> float_t:
        """Energy of a tangential spring whose contact ended [J] (lost)."""
        return float_t(0.5) * k_s * wp.dot(h, h)

    @wp.func
    def pair_touched(i: int, j: int, k: int, nlist: T.NeighborList, hist: vec3, diss_n: float_t, diss_t: float_t,
                     e_imp: float_t, t_now: wp.float64):
        """A touching pair at column k of ball i's row: keep its spring; its event (the i < j side)."""
        if wp.static(feat.friction):
            nlist.hist[i, k] = hist
        if wp.static(feat.events):
            if i < j:
                nlist.events[i, k] = ev_f.touch(nlist.events[i, k], False, t_now, wp.float64(e_imp),
                                                wp.float64(diss_n), wp.float64(diss_t))

    @wp.func
    def pair_apart(i: int, j: int, k: int, w: int, nlist: T.NeighborList, k_s: float_t, acc_out: T.Accumulators,
                   flag_slot: int, t_now: wp.float64) -> float_t:
        """A listed pair not touching: its spring's energy, lost [J] (the spring cleared), and
        its event ended (the i < j side)."""
        zero = float_t(0.0)
        leftover = zero
        if wp.static(feat.friction):
            leftover = ended_spring(nlist.hist[i, k], k_s)
            if leftover > zero:
                nlist.hist[i, k] = vec3(zero, zero, zero)
        if wp.static(feat.events):
            if i < j:
                ev = nlist.events[i, k]
                if ev.t0 >= wp.float64(0.0):  # written only when it ends: most listed pairs are apart and closed
                    nlist.events[i, k] = ev_f.close(ev, wp.float64(leftover), acc_out.ev_buf, acc_out.ev_count,
                                                    flag_slot, KIND_BALL_BALL, w, i, j, t_now)
        return leftover

    @wp.func
    def separation(xi: vec3, ri: float_t, j: int, period: float_t, model: T.Model, state_in: T.State):
        """(d = x_i - x_j at the nearest periodic image, |d|^2, r_j, r_i + r_j): the pair's test."""
        d = min_image(xi - state_in.x[j], period)
        rj = model.radius[j]
        return d, wp.dot(d, d), rj, ri + rj

    moment = common.moment

    @wp.func
    def row_entry(i: int, k: int, w: int, xi: vec3, vi: vec3, wi: vec3, ri: float_t, mi: float_t, period: float_t,
                  mat: T.Material, model: T.Model, state_in: T.State, nlist: T.NeighborList,
                  acc_out: T.Accumulators, flag_slot: int, t_now: wp.float64):
        """Column k of ball i's row, with its bookkeeping (spring, event): (j, touching, the force
        on ball i, its moment about ball i's centre, ball j's lever arm, and ball i's half of the
        energies: normal and tangential dissipation, elastic; apart: the lost spring's half)."""
        half = float_t(0.5)
        zero = float_t(0.0)
        zero3 = vec3(zero, zero, zero)
        j = nlist.nbr[i, k]
        d, dist2, rj, rsum = separation(xi, ri, j, period, model, state_in)
        touching = False
        force = zero3
        torque = zero3
        arm_j = zero3
        e = zero3
        if dist2 < rsum * rsum and dist2 > zero:
            out, arm_i, arm_j, vn, m_eff = pair_law(d, dist2, rsum, ri, rj, vi, wi, mi, state_in.vc[j],
                                                    state_in.wc[j], model.mass[j], nlist.hist[i, k], mat, model.dt)
            touching = True
            force = out.force
            torque = moment(arm_i, out.force)
            e = vec3(half * out.diss_n, half * out.diss_t, half * out.energy)
            pair_touched(i, j, k, nlist, out.hist, out.diss_n, out.diss_t, half * m_eff * vn * vn, t_now)
        else:
            leftover = pair_apart(i, j, k, w, nlist, mat.k_s, acc_out, flag_slot, t_now)
            e = vec3(zero, half * leftover, zero)
        return j, touching, force, torque, arm_j, e

    @wp.func
    def row_ball(i: int, model: T.Model, state_in: T.State):
        """Ball i as its row's pairs see it: (world, ball-ball material, position, contact
        velocity and spin, radius, mass, periodic length)."""
        w = model.ball_world[i]
        return (w, model.material[w * 2 + PAIR_BALL_BALL], state_in.x[i], state_in.vc[i], state_in.wc[i],
                model.radius[i], model.mass[i], model.world_length[w])

    return row_ball, row_entry


@functools.cache
def make_ball_ball(feat: Features):
    """ball_ball: ball i's contacts through a full list row (gather: each pair is computed
    from both sides, and thread i writes ball i only)."""
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    common = make_common(feat)
    Accum = common.Accum
    _row_ball, row_entry = make_pair_funcs(feat)

    @wp.func
    def ball_ball(
        i: int,
        w: int,
        xi: vec3,
        vi: vec3,
        wi: vec3,
        ri: float_t,
        mi: float_t,
        period: float_t,
        mat: T.Material,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        acc_out: T.Accumulators,
        flag_slot: int,
        t_now: wp.float64,
        acc: Accum,
    ) -> Accum:
        """Ball i's contacts with the balls of its list row (``vi``, ``wi``: its contact
        velocities; a partner's are ``state_in.vc``, ``state_in.wc``)."""
        count = wp.min(nlist.count[i], nlist.nbr.shape[1])
        for k in range(count):
            _j, touching, force, torque, _arm_j, e = row_entry(i, k, w, xi, vi, wi, ri, mi, period, mat, model,
                                                               state_in, nlist, acc_out, flag_slot, t_now)
            if touching:
                acc.force = acc.force + force
                acc.torque = acc.torque + torque
            acc.diss_n = acc.diss_n + e[0]
            acc.diss_t = acc.diss_t + e[1]
            acc.energy = acc.energy + e[2]
        return acc

    return ball_ball


ROW_LANES = 4
"""Lanes per ball of the row pass (``make_row_pass``): lane l takes columns l, l + L, ... of
the ball's full-list row."""

LANE_VALUE_CUDA = r"""
#if defined(__CUDA_ARCH__)
    // the 4 consecutive threads of a row share a warp (blocks hold whole warps of 32, and a
    // row's lanes start at a multiple of 4): the mask names exactly them
    const unsigned mask = 0xFu << ((threadIdx.x & 31u) & ~3u);
    auto out = v;
    out[0] = __shfl_sync(mask, v[0], src, 4);
    out[1] = __shfl_sync(mask, v[1], src, 4);
    out[2] = __shfl_sync(mask, v[2], src, 4);
    return out;
#else
    return v;  // never used: the CPU has no warps and builds no lane sum (Simulation masks it)
#endif
"""


@functools.cache
def make_lane_value(vec3):
    """``lane_value(v, src)``: lane ``src``'s value of ``v`` among the 4 threads of a row
    (a warp shuffle, CUDA); every lane of the row must call it."""
    assert ROW_LANES == 4, "the shuffle's mask and width are written for 4 lanes"

    @wp.func_native(LANE_VALUE_CUDA)
    def lane_value(v: vec3, src: int) -> vec3: ...

    return lane_value


@functools.cache
def make_row_pass(feat: Features):
    """The row pass of a full list split over lanes (``Features.row_lanes`` = L): thread
    (i, l) computes the pairs in columns l, l + L, ... of ball i's row, as the gather of
    ``make_ball_ball`` does (each pair from both sides, writes to ball i only), and writes
    their sums in part l of the PairSums; the step kernel adds the L parts.  L threads share
    a row, so the chain of dependent loads of one thread is L times shorter (a GPU's step
    of a few thousand balls is bound by that chain, not by the card)."""
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    row_ball, row_entry = make_pair_funcs(feat)
    lanes = feat.row_lanes
    lane_value = make_lane_value(vec3) if feat.lane_sum else None

    @wp.kernel(**kernel_options("rows", feat.register_caps))
    def rows(
        offset: int,
        flag_slot: int,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        acc_out: T.Accumulators,
        sums: T.PairSums,
    ):
        tid = wp.tid()
        i = offset + tid // lanes
        lane = tid % lanes
        zero = float_t(0.0)
        t_now = wp.float64(model.dt) * wp.float64(state_in.clock[0])
        w, mat, xi, vi, wi, ri, mi, period = row_ball(i, model, state_in)
        f_i = vec3(zero, zero, zero)
        t_i = vec3(zero, zero, zero)
        e_i = vec3(zero, zero, zero)
        count = wp.min(nlist.count[i], nlist.nbr.shape[1])
        for k in range(lane, count, lanes):
            _j, touching, force, torque, _arm_j, e = row_entry(i, k, w, xi, vi, wi, ri, mi, period, mat, model,
                                                               state_in, nlist, acc_out, flag_slot, t_now)
            if touching:
                f_i = f_i + force
                t_i = t_i + torque
            e_i = e_i + e
        if wp.static(feat.lane_sum):
            # lane 0 adds the 4 lanes' sums in lane order, as the step adds 4 parts: the same
            # additions in the same order, so the same bits, from a quarter of the traffic
            f1 = lane_value(f_i, 1)
            f2 = lane_value(f_i, 2)
            f3 = lane_value(f_i, 3)
            t1 = lane_value(t_i, 1)
            t2 = lane_value(t_i, 2)
            t3 = lane_value(t_i, 3)
            e1 = lane_value(e_i, 1)
            e2 = lane_value(e_i, 2)
            e3 = lane_value(e_i, 3)
            if lane == 0:
                sums.force[0, i] = f_i + f1 + f2 + f3
                sums.torque[0, i] = t_i + t1 + t2 + t3
                sums.energy[0, i] = e_i + e1 + e2 + e3
        else:
            sums.force[lane, i] = f_i
            sums.torque[lane, i] = t_i
            sums.energy[lane, i] = e_i

    return rows


def make_pair_kernel(feat: Features):
    """The pair pass kernel of a half list (``make_pair_pass``)."""
    return make_pair_pass(feat)[0]


@functools.cache
def make_pair_pass(feat: Features):
    """(pairs kernel, pair_ball): the pair pass of a half list (``Features.half_list``): each
    pair of ball i's row (j > i) computed once, its force added to ball i and, reversed, to
    ball j, in ball i's part of the PairSums.  It runs over ``order`` (the active balls, part
    0 then part 1); the step kernel then reads the sums."""
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    row_ball, row_entry = make_pair_funcs(feat)
    moment = make_common(feat).moment

    @wp.func
    def pair_ball(
        i: int,
        flag_slot: int,
        step_index: int,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        acc_out: T.Accumulators,
        sums: T.PairSums,
    ):
        """The pairs of ball i's row, each added to both balls."""
        part = model.pair_part[i]
        zero = float_t(0.0)
        t_now = wp.float64(model.dt) * wp.float64(step_index)
        w, mat, xi, vi, wi, ri, mi, period = row_ball(i, model, state_in)
        f_i = vec3(zero, zero, zero)
        t_i = vec3(zero, zero, zero)
        e_i = vec3(zero, zero, zero)
        count = wp.min(nlist.count[i], nlist.nbr.shape[1])
        for k in range(count):
            j, touching, force, torque, arm_j, e = row_entry(i, k, w, xi, vi, wi, ri, mi, period, mat, model,
                                                             state_in, nlist, acc_out, flag_slot, t_now)
            if touching:
                f_i = f_i + force
                t_i = t_i + torque
                e_i = e_i + e
                sums.force[part, j] = sums.force[part, j] - force
                sums.torque[part, j] = sums.torque[part, j] + moment(arm_j, -force)
                sums.energy[part, j] = sums.energy[part, j] + e
            elif e[1] > zero:  # a lost spring
                e_i = e_i + e
                sums.energy[part, j] = sums.energy[part, j] + e
        sums.force[part, i] = sums.force[part, i] + f_i
        sums.torque[part, i] = sums.torque[part, i] + t_i
        sums.energy[part, i] = sums.energy[part, i] + e_i

    @wp.kernel(module="unique")
    def pairs(
        offset: int,
        order: wp.array(dtype=int),
        flag_slot: int,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        acc_out: T.Accumulators,
        sums: T.PairSums,
    ):
        pair_ball(order[wp.tid() + offset], flag_slot, state_in.clock[0], model, state_in, nlist, acc_out, sums)

    return pairs, pair_ball


@functools.cache
def make_all_pairs_kernel(feat: Features):
    """O(N^2) ball-ball forces from zero history through the same law: the test oracle
    for the hash grid, the neighbour list and the split launches."""
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    contact_law = make_common(feat).contact_law

    @wp.func
    def nearest_image(d: vec3, period: float_t) -> vec3:
        """The shortest of the separations at images -1, 0, +1 along z (a slab), found by
        trying each: the oracle does not share the kernels' ``min_image``."""
        if wp.static(feat.periodic):
            best = d
            for k in range(-1, 2):
                e = vec3(d[0], d[1], d[2] + float_t(k) * period)
                if wp.abs(e[2]) < wp.abs(best[2]):
                    best = e
            return best
        return d

    @wp.kernel(module="unique")
    def all_pairs_forces(
        model: T.Model,
        x_in: wp.array(dtype=vec3),
        v_in: wp.array(dtype=vec3),
        w_in: wp.array(dtype=vec3),
        f_out: wp.array(dtype=vec3),
        t_out: wp.array(dtype=vec3),
    ):
        i = wp.tid()
        half = float_t(0.5)
        zero = float_t(0.0)
        w = model.ball_world[i]
        mat = model.material[w * 2 + PAIR_BALL_BALL]
        xi = x_in[i]
        ri = model.radius[i]
        force = vec3(zero, zero, zero)
        torque = vec3(zero, zero, zero)
        for j in range(x_in.shape[0]):
            if j != i and model.ball_world[j] == w:
                d = nearest_image(xi - x_in[j], model.world_length[w])
                rsum = ri + model.radius[j]
                dist = wp.length(d)
                if dist < rsum and dist > zero:
                    n = d / dist
                    overlap = rsum - dist
                    arm_i = -n * (ri - half * overlap)
                    arm_j = n * (model.radius[j] - half * overlap)
                    v_rel = v_in[i] + wp.cross(w_in[i], arm_i) - (v_in[j] + wp.cross(w_in[j], arm_j))
                    m_eff = model.mass[i] * model.mass[j] / (model.mass[i] + model.mass[j])
                    out = contact_law(n, overlap, v_rel, vec3(zero, zero, zero), m_eff, mat.k_n, mat.k_s,
                                      mat.damp_n, mat.damp_t, mat.mu, mat.clip, model.dt)
                    force = force + out.force
                    torque = torque + wp.cross(arm_i, out.force)
        f_out[i] = force
        t_out[i] = torque

    return all_pairs_forces
