"""Ball-ball contacts through the Verlet list, and the O(N^2) oracle.

Each side of a pair keeps its own copy of the pair's tangential history (in its
list row); the copies evolve as mirror images.  The pair's energies are booked
half on each side; its collision event is tracked on the i < j side only.
"""


import functools

import warp as wp

from warpmill.schema import KIND_BALL_BALL

from .contacts import PAIR_BALL_BALL, make_common
from .events import make_event_funcs
from .features import Features
from .types import make_types


@functools.cache
def make_ball_ball(feat: Features):
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    Accum, _new_accum, add, min_image, contact_law = make_common(feat)
    ev_f = make_event_funcs()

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
        half = float_t(0.5)
        zero = float_t(0.0)
        dt = model.dt
        count = wp.min(nlist.count[i], nlist.nbr.shape[1])
        for k in range(count):
            j = nlist.nbr[i, k]
            d = min_image(xi - state_in.x[j], period)
            rj = model.radius[j]
            rsum = ri + rj
            dist2 = wp.dot(d, d)
            if dist2 < rsum * rsum and dist2 > zero:
                dist = wp.sqrt(dist2)
                n = d / dist
                overlap = rsum - dist
                arm_i = -n * (ri - half * overlap)
                arm_j = n * (rj - half * overlap)
                vj = state_in.vc[j]
                wj = state_in.wc[j]
                v_rel = vi + wp.cross(wi, arm_i) - (vj + wp.cross(wj, arm_j))
                mj = model.mass[j]
                m_eff = mi * mj / (mi + mj)
                out = contact_law(n, overlap, v_rel, nlist.hist[i, k], m_eff, mat.k_n, mat.k_s, mat.zeta, mat.mu,
                                  mat.clip, dt)
                acc = add(acc, out, arm_i, half)
                if wp.static(feat.friction):
                    nlist.hist[i, k] = out.hist
                if wp.static(feat.events):
                    if i < j:
                        vn = wp.dot(v_rel, n)
                        nlist.events[i, k] = ev_f.touch(nlist.events[i, k], False, t_now,
                                                        wp.float64(half * m_eff * vn * vn),
                                                        wp.float64(out.diss_n), wp.float64(out.diss_t))
            else:
                leftover = zero
                if wp.static(feat.friction):
                    h = nlist.hist[i, k]
                    h2 = wp.dot(h, h)
                    if h2 > zero:
                        # the spring's leftover energy is lost when the contact ends
                        leftover = half * mat.k_s * h2
                        acc.diss_t = acc.diss_t + half * leftover
                        nlist.hist[i, k] = vec3(zero, zero, zero)
                if wp.static(feat.events):
                    if i < j:
                        nlist.events[i, k] = ev_f.close(nlist.events[i, k], wp.float64(leftover), acc_out.ev_buf,
                                                        acc_out.ev_count, flag_slot, KIND_BALL_BALL, w, i, j, t_now)
        return acc

    return ball_ball


@functools.cache
def make_all_pairs_kernel(feat: Features):
    """O(N^2) ball-ball forces from zero history through the same law: the test oracle
    for the hash grid, the neighbour list and the split launches."""
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    _Accum, _new_accum, _add, min_image, contact_law = make_common(feat)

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
                d = min_image(xi - x_in[j], model.world_length[w])
                rsum = ri + model.radius[j]
                dist = wp.length(d)
                if dist < rsum and dist > zero:
                    n = d / dist
                    overlap = rsum - dist
                    arm_i = -n * (ri - half * overlap)
                    arm_j = n * (model.radius[j] - half * overlap)
                    v_rel = v_in[i] + wp.cross(w_in[i], arm_i) - (v_in[j] + wp.cross(w_in[j], arm_j))
                    m_eff = model.mass[i] * model.mass[j] / (model.mass[i] + model.mass[j])
                    out = contact_law(n, overlap, v_rel, vec3(zero, zero, zero), m_eff, mat.k_n, mat.k_s, mat.zeta,
                                      mat.mu, mat.clip, model.dt)
                    force = force + out.force
                    torque = torque + wp.cross(arm_i, out.force)
        f_out[i] = force
        t_out[i] = torque

    return all_pairs_forces
