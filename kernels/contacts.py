"""Ball-ball and ball-liner contacts, built on the one contact law of ``law.py``.

All contact work is gather-only: thread ``i`` computes the force on ball ``i``
from each partner and writes only ball ``i``'s data, so a launch can be split
over ball ranges (two CPU threads) without changing the result.  Each side of a
ball-ball pair keeps its own copy of the pair's tangential history; the copies
evolve as mirror images.

Liner elements live in the rotating liner frame: the shell circle (element id
0), end walls (ids 1, 2), then per world the lifter faces / polyline edges
(segments, ids 3 + k) and their convex corners (points, ids 3 + n_seg + k).
A ball keeps up to ``n_slots`` liner contacts with their histories, keyed by
element id.

A ball touches a lifter (or a polyline's protruding vertex) at its closest
feature only: a segment when the ball centre projects strictly inside it, a
convex corner only when the centre lies in the corner's Voronoi region, i.e.
its projection falls outside both faces that meet there (beyond the corner's
end of each).  Without that rule a ball pressing on a face within about
sqrt(2 r delta) of a corner would feel the face and the corner at once (twice
the force, and a second impact event).  Both tests use the same segment
parameter (``seg_param``), so on the boundary between the two regions exactly
one of them fires.  The shell and a lifter face meeting at a foot form a
concave corner: a ball there touches both, as it physically does.
"""


import functools

import warp as wp

from .events import (KIND_BALL_BALL, KIND_BALL_ENDWALL, KIND_BALL_LIFTER, KIND_BALL_SHELL, Event,
                     EventState, make_event_funcs)
from .features import Features
from .integrate import make_integrator
from .law import make_law

SHELL_ID = 0
ENDWALL0_ID = 1
ENDWALL1_ID = 2
FIRST_ELEMENT_ID = 3
PAIR_BALL_BALL = 0
PAIR_BALL_LINER = 1


@functools.cache
def make_contact_funcs(feat: Features):
    """Return a namespace of wp.funcs for the scene's contacts."""
    float_t = feat.float_t
    vec3 = feat.vec3
    ContactOut, contact_law = make_law(float_t, feat.friction, feat.clip_normal)
    closed_state, emit = make_event_funcs()
    _integrate, predict = make_integrator(feat)

    @wp.func
    def min_image(d: vec3, period: float_t) -> vec3:
        """Shortest periodic image of a separation along z."""
        if wp.static(feat.periodic):
            dz = d[2] - period * wp.floor(d[2] / period + float_t(0.5))
            return vec3(d[0], d[1], dz)
        return d

    @wp.struct
    class Accum:
        """What the contacts of one ball add up to in one step."""

        force: vec3
        torque: vec3
        diss_n: float_t
        diss_t: float_t
        energy: float_t
        liner_torque: float_t
        """Axial torque about the mill axis of the liner's forces on the ball [N m]."""

    @wp.func
    def ball_ball(
        i: int,
        xi: vec3,
        vi: vec3,
        wi: vec3,
        ri: float_t,
        mi: float_t,
        period: float_t,
        k_n: float_t,
        k_s: float_t,
        zeta: float_t,
        mu: float_t,
        clip: float_t,
        dt: float_t,
        # Model:
        radius: wp.array(dtype=float_t),
        mass: wp.array(dtype=float_t),
        # Data in:
        x_in: wp.array(dtype=vec3),
        v_in: wp.array(dtype=vec3),
        w_in: wp.array(dtype=vec3),
        nbr: wp.array2d(dtype=int),
        nbr_count: wp.array(dtype=int),
        # Data in/out:
        nbr_hist: wp.array2d(dtype=vec3),
        acc: Accum,
        # Verlet prediction:
        f_prev: wp.array(dtype=vec3),
        t_prev: wp.array(dtype=vec3),
        inv_mass: wp.array(dtype=float_t),
        inv_inertia: wp.array(dtype=float_t),
        # Events:
        w: int,
        t_now: wp.float64,
        ev_nbr: wp.array2d(dtype=EventState),
        ev_buf: wp.array2d(dtype=Event),
        ev_count: wp.array(dtype=int),
        flag_slot: int,
    ) -> Accum:
        half = float_t(0.5)
        zero = float_t(0.0)
        count = wp.min(nbr_count[i], nbr.shape[1])
        for k in range(count):
            j = nbr[i, k]
            d = min_image(xi - x_in[j], period)
            rj = radius[j]
            rsum = ri + rj
            dist2 = wp.dot(d, d)
            if dist2 < rsum * rsum and dist2 > zero:
                dist = wp.sqrt(dist2)
                n = d / dist
                overlap = rsum - dist
                arm_i = -n * (ri - half * overlap)
                arm_j = n * (rj - half * overlap)
                vj = predict(v_in[j], f_prev[j], inv_mass[j], dt)
                wj = predict(w_in[j], t_prev[j], inv_inertia[j], dt)
                v_rel = vi + wp.cross(wi, arm_i) - (vj + wp.cross(wj, arm_j))
                mj = mass[j]
                m_eff = mi * mj / (mi + mj)
                out = contact_law(n, overlap, v_rel, nbr_hist[i, k], m_eff, k_n, k_s, zeta, mu, clip, dt)
                acc.force = acc.force + out.force
                acc.torque = acc.torque + wp.cross(arm_i, out.force)
                acc.diss_n = acc.diss_n + half * out.diss_n
                acc.diss_t = acc.diss_t + half * out.diss_t
                acc.energy = acc.energy + half * out.energy
                if wp.static(feat.friction):
                    nbr_hist[i, k] = out.hist
                if wp.static(feat.events):
                    if i < j:
                        ev = ev_nbr[i, k]
                        if ev.t0 < wp.float64(0.0):
                            vn = wp.dot(v_rel, n)
                            ev.t0 = t_now
                            ev.e_imp = wp.float64(half * m_eff * vn * vn)
                        ev.dn = ev.dn + wp.float64(out.diss_n)
                        ev.dt = ev.dt + wp.float64(out.diss_t)
                        ev_nbr[i, k] = ev
            else:
                leftover = zero
                if wp.static(feat.friction):
                    h = nbr_hist[i, k]
                    h2 = wp.dot(h, h)
                    if h2 > zero:
                        # the spring's leftover energy is lost when the contact ends
                        leftover = half * k_s * h2
                        acc.diss_t = acc.diss_t + half * leftover
                        nbr_hist[i, k] = vec3(zero, zero, zero)
                if wp.static(feat.events):
                    if i < j:
                        ev = ev_nbr[i, k]
                        if ev.t0 >= wp.float64(0.0):
                            ev.dt = ev.dt + wp.float64(leftover)
                            emit(ev_buf, ev_count, flag_slot, KIND_BALL_BALL, w, i, j, ev, t_now)
                            ev_nbr[i, k] = closed_state()
        return acc

    @wp.func
    def seg_param(px: float_t, py: float_t, a: vec3, b: vec3) -> float_t:
        """Parameter t of the projection of (px, py) on the line a + t (b - a), liner frame."""
        ex = b[0] - a[0]
        ey = b[1] - a[1]
        return ((px - a[0]) * ex + (py - a[1]) * ey) / (ex * ex + ey * ey)

    @wp.func
    def in_corner_region(
        px: float_t,
        py: float_t,
        p: vec3,
        seg_a: wp.array(dtype=vec3),
        seg_b: wp.array(dtype=vec3),
        s0: int,
        s1: int,
    ) -> bool:
        """Whether (px, py) lies in the Voronoi region of corner p: beyond p's end of every
        segment of the world that ends at p (t <= 0 where p is its start, t >= 1 where p is
        its end).  Exactly the complement of those segments' own test 0 < t < 1."""
        zero = float_t(0.0)
        one = float_t(1.0)
        tol = float_t(1.0e-8)  # endpoints coincide within 1e-4 of the segment's length
        inside = int(1)
        for j in range(s0, s1):
            a = seg_a[j]
            b = seg_b[j]
            ex = b[0] - a[0]
            ey = b[1] - a[1]
            eps2 = tol * (ex * ex + ey * ey)
            dax = a[0] - p[0]
            day = a[1] - p[1]
            dbx = b[0] - p[0]
            dby = b[1] - p[1]
            if dax * dax + day * day <= eps2:
                if seg_param(px, py, a, b) > zero:
                    inside = 0
            if dbx * dbx + dby * dby <= eps2:
                if seg_param(px, py, a, b) < one:
                    inside = 0
        return inside == 1

    @wp.func
    def liner_contact(
        i: int,
        elem: int,
        q: vec3,
        n: vec3,
        overlap: float_t,
        omega: float_t,
        xi: vec3,
        vi: vec3,
        wi: vec3,
        mi: float_t,
        k_n: float_t,
        k_s: float_t,
        zeta: float_t,
        mu: float_t,
        clip: float_t,
        dt: float_t,
        wall_id: wp.array2d(dtype=int),
        wall_hist: wp.array2d(dtype=vec3),
        overflow: wp.array(dtype=int),
        flag_slot: int,
        acc: Accum,
        touched: int,
        t_now: wp.float64,
        ev_wall: wp.array2d(dtype=EventState),
    ):
        """One contact of ball i with liner element ``elem`` at point q (lab frame)."""
        zero = float_t(0.0)
        arm = q - xi
        v_wall = vec3(-omega * q[1], omega * q[0], zero)
        v_rel = vi + wp.cross(wi, arm) - v_wall
        hist = vec3(zero, zero, zero)
        slot = int(-1)
        fresh = False
        if wp.static(feat.liner_slots):
            free = int(-1)
            for k in range(wall_id.shape[1]):
                idk = wall_id[i, k]
                if idk == elem:
                    slot = k
                if idk < 0 and free < 0:
                    free = k
            if slot >= 0:
                if wp.static(feat.friction):
                    hist = wall_hist[i, slot]
            elif free >= 0:
                slot = free
                fresh = True
                wall_id[i, slot] = elem
            else:
                overflow[flag_slot] = 1  # contact still computed, without history
        out = contact_law(n, overlap, v_rel, hist, mi, k_n, k_s, zeta, mu, clip, dt)
        if wp.static(feat.liner_slots):
            if slot >= 0:
                if wp.static(feat.friction):
                    wall_hist[i, slot] = out.hist
                touched = touched | (1 << slot)
                if wp.static(feat.events):
                    ev = ev_wall[i, slot]
                    if fresh:
                        vn = wp.dot(v_rel, n)
                        ev.t0 = t_now
                        ev.e_imp = wp.float64(float_t(0.5) * mi * vn * vn)
                        ev.dn = wp.float64(0.0)
                        ev.dt = wp.float64(0.0)
                    ev.dn = ev.dn + wp.float64(out.diss_n)
                    ev.dt = ev.dt + wp.float64(out.diss_t)
                    ev_wall[i, slot] = ev
        acc.force = acc.force + out.force
        acc.torque = acc.torque + wp.cross(arm, out.force)
        acc.diss_n = acc.diss_n + out.diss_n
        acc.diss_t = acc.diss_t + out.diss_t
        acc.energy = acc.energy + out.energy
        acc.liner_torque = acc.liner_torque + (q[0] * out.force[1] - q[1] * out.force[0])
        return acc, touched

    @wp.func
    def ball_liner(
        i: int,
        w: int,
        xi: vec3,
        vi: vec3,
        wi: vec3,
        ri: float_t,
        mi: float_t,
        theta: float_t,
        omega: float_t,
        k_n: float_t,
        k_s: float_t,
        zeta: float_t,
        mu: float_t,
        clip: float_t,
        dt: float_t,
        # Model:
        world_shell_r: wp.array(dtype=float_t),
        world_inner_r: wp.array(dtype=float_t),
        world_length: wp.array(dtype=float_t),
        seg_a: wp.array(dtype=vec3),
        seg_b: wp.array(dtype=vec3),
        seg_start: wp.array(dtype=int),
        pts: wp.array(dtype=vec3),
        pt_start: wp.array(dtype=int),
        # Data in/out:
        wall_id: wp.array2d(dtype=int),
        wall_hist: wp.array2d(dtype=vec3),
        overflow: wp.array(dtype=int),
        flag_slot: int,
        acc: Accum,
        # Events:
        t_now: wp.float64,
        ev_wall: wp.array2d(dtype=EventState),
        ev_buf: wp.array2d(dtype=Event),
        ev_count: wp.array(dtype=int),
    ) -> Accum:
        zero = float_t(0.0)
        one = float_t(1.0)
        touched = int(0)
        rho2 = xi[0] * xi[0] + xi[1] * xi[1]
        rho = wp.sqrt(rho2)
        if wp.static(feat.shell):
            big_r = world_shell_r[w]
            overlap = ri - (big_r - rho)
            if overlap > zero and rho > zero:
                n = vec3(-xi[0] / rho, -xi[1] / rho, zero)
                q = vec3(-n[0] * big_r, -n[1] * big_r, xi[2])
                acc, touched = liner_contact(
                    i, SHELL_ID, q, n, overlap, omega, xi, vi, wi, mi, k_n, k_s, zeta, mu, clip, dt,
                    wall_id, wall_hist, overflow, flag_slot, acc, touched, t_now, ev_wall,
                )
        if wp.static(feat.endwalls):
            length = world_length[w]
            if xi[2] < ri:
                acc, touched = liner_contact(
                    i, ENDWALL0_ID, vec3(xi[0], xi[1], zero), vec3(zero, zero, one), ri - xi[2], omega,
                    xi, vi, wi, mi, k_n, k_s, zeta, mu, clip, dt, wall_id, wall_hist, overflow, flag_slot, acc, touched, t_now, ev_wall,
                )
            if xi[2] > length - ri:
                acc, touched = liner_contact(
                    i, ENDWALL1_ID, vec3(xi[0], xi[1], length), vec3(zero, zero, -one), ri - (length - xi[2]),
                    omega, xi, vi, wi, mi, k_n, k_s, zeta, mu, clip, dt, wall_id, wall_hist, overflow, flag_slot, acc, touched, t_now, ev_wall,
                )
        if wp.static(feat.segments):
            if rho > world_inner_r[w] - ri:
                c = wp.cos(theta)
                s = wp.sin(theta)
                # ball centre in the liner frame: rotate by -theta
                px = c * xi[0] + s * xi[1]
                py = -s * xi[0] + c * xi[1]
                s0 = seg_start[w]
                s1 = seg_start[w + 1]
                for k in range(s0, s1):
                    a = seg_a[k]
                    b = seg_b[k]
                    ex = b[0] - a[0]
                    ey = b[1] - a[1]
                    t = seg_param(px, py, a, b)
                    if t > zero and t < one:
                        qx = a[0] + t * ex
                        qy = a[1] + t * ey
                        dx = px - qx
                        dy = py - qy
                        dist = wp.sqrt(dx * dx + dy * dy)
                        overlap = ri - dist
                        if overlap > zero and dist > zero:
                            n = vec3(c * dx - s * dy, s * dx + c * dy, zero) / dist
                            q = vec3(c * qx - s * qy, s * qx + c * qy, xi[2])
                            acc, touched = liner_contact(
                                i, FIRST_ELEMENT_ID + k, q, n, overlap, omega, xi, vi, wi, mi, k_n, k_s, zeta,
                                mu, clip, dt, wall_id, wall_hist, overflow, flag_slot, acc, touched, t_now, ev_wall,
                            )
                p0 = pt_start[w]
                p1 = pt_start[w + 1]
                n_seg_all = seg_start[seg_start.shape[0] - 1]
                for k in range(p0, p1):
                    p = pts[k]
                    dx = px - p[0]
                    dy = py - p[1]
                    dist = wp.sqrt(dx * dx + dy * dy)
                    overlap = ri - dist
                    if overlap > zero and dist > zero:
                        # the segments' loop is run only for a corner the ball overlaps (rare)
                        if in_corner_region(px, py, p, seg_a, seg_b, s0, s1):
                            n = vec3(c * dx - s * dy, s * dx + c * dy, zero) / dist
                            q = vec3(c * p[0] - s * p[1], s * p[0] + c * p[1], xi[2])
                            acc, touched = liner_contact(
                                i, FIRST_ELEMENT_ID + n_seg_all + k, q, n, overlap, omega, xi, vi, wi, mi, k_n,
                                k_s, zeta, mu, clip, dt, wall_id, wall_hist, overflow, flag_slot, acc, touched,
                                t_now, ev_wall,
                            )
        if wp.static(feat.liner_slots):
            # contacts that ended this step free their slot; their spring energy is lost
            for k in range(wall_id.shape[1]):
                elem = wall_id[i, k]
                if elem >= 0 and (touched & (1 << k)) == 0:
                    leftover = zero
                    if wp.static(feat.friction):
                        h = wall_hist[i, k]
                        leftover = float_t(0.5) * k_s * wp.dot(h, h)
                        acc.diss_t = acc.diss_t + leftover
                        wall_hist[i, k] = vec3(zero, zero, zero)
                    if wp.static(feat.events):
                        ev = ev_wall[i, k]
                        ev.dt = ev.dt + wp.float64(leftover)
                        kind = KIND_BALL_LIFTER
                        if elem == SHELL_ID:
                            kind = KIND_BALL_SHELL
                        elif elem < FIRST_ELEMENT_ID:
                            kind = KIND_BALL_ENDWALL
                        emit(ev_buf, ev_count, flag_slot, kind, w, i, elem, ev, t_now)
                        ev_wall[i, k] = closed_state()
                    wall_id[i, k] = -1
        return acc

    @wp.func
    def new_accum(force: vec3) -> Accum:
        zero = float_t(0.0)
        a = Accum()
        a.force = force
        a.torque = vec3(zero, zero, zero)
        a.diss_n = zero
        a.diss_t = zero
        a.energy = zero
        a.liner_torque = zero
        return a

    class NS:
        pass

    ns = NS()
    ns.Accum = Accum
    ns.ContactOut = ContactOut
    ns.contact_law = contact_law
    ns.min_image = min_image
    ns.ball_ball = ball_ball
    ns.ball_liner = ball_liner
    ns.new_accum = new_accum
    return ns


@functools.cache
def make_all_pairs_kernel(feat: Features):
    """O(N^2) ball-ball forces from zero history through the same law: the test oracle
    for the hash grid, the neighbour list and the split launches."""
    float_t = feat.float_t
    vec3 = feat.vec3
    f = make_contact_funcs(feat)

    @wp.kernel(module="unique")
    def all_pairs_forces(
        # Model:
        radius: wp.array(dtype=float_t),
        mass: wp.array(dtype=float_t),
        ball_world: wp.array(dtype=int),
        world_length: wp.array(dtype=float_t),
        mat: wp.array2d(dtype=float_t),
        dt: float_t,
        # Data in:
        x_in: wp.array(dtype=vec3),
        v_in: wp.array(dtype=vec3),
        w_in: wp.array(dtype=vec3),
        # Data out:
        f_out: wp.array(dtype=vec3),
        t_out: wp.array(dtype=vec3),
    ):
        i = wp.tid()
        half = float_t(0.5)
        zero = float_t(0.0)
        w = ball_world[i]
        row = w * 2 + PAIR_BALL_BALL
        xi = x_in[i]
        ri = radius[i]
        force = vec3(zero, zero, zero)
        torque = vec3(zero, zero, zero)
        for j in range(x_in.shape[0]):
            if j != i and ball_world[j] == w:
                d = f.min_image(xi - x_in[j], world_length[w])
                rsum = ri + radius[j]
                dist = wp.length(d)
                if dist < rsum and dist > zero:
                    n = d / dist
                    overlap = rsum - dist
                    arm_i = -n * (ri - half * overlap)
                    arm_j = n * (radius[j] - half * overlap)
                    v_rel = v_in[i] + wp.cross(w_in[i], arm_i) - (v_in[j] + wp.cross(w_in[j], arm_j))
                    m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
                    out = f.contact_law(
                        n, overlap, v_rel, vec3(zero, zero, zero), m_eff,
                        mat[row, 0], mat[row, 1], mat[row, 2], mat[row, 3], mat[row, 4], dt,
                    )
                    force = force + out.force
                    torque = torque + wp.cross(arm_i, out.force)
        f_out[i] = force
        t_out[i] = torque

    return all_pairs_forces
