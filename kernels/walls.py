"""Ball-liner contacts: the shell, the end walls, lifter faces and their convex corners.

Liner elements live in the rotating liner frame: the shell circle (element id
0), end walls (ids 1, 2), then per world the lifter faces / polyline edges
(segments, ids 3 + k) and their convex corners (points, ids 3 + n_seg + k);
see ``warpmill/schema.py``.  A ball keeps up to ``slots`` liner contacts with
their histories, keyed by element id (``WallContacts``).  The liner is a partner
of infinite mass (m* = m_i) moving at omega x q at the contact point q.

A ball near the liner tests only the faces and corners of its angular sector of the liner
frame (``Model.sec_seg`` / ``sec_pt``, built by ``warpmill.model.liner_sectors`` with the
margin that no face within a ball radius can escape), in the order of their ids, so the
sum of its liner forces is the same as over all of them.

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

from warpmill.schema import CORNER_TOL, ENDWALL0_ID, ENDWALL1_ID, FIRST_ELEMENT_ID, SHELL_ID

from .contacts import make_common
from .events import make_event_funcs
from .features import Features
from .types import make_types


@functools.cache
def make_liner_rotation(feat: Features):
    """(liner_rotation, set_rotation): the cosine and sine of a world's liner angle at a step,
    and the kernel that writes them into a State (``State.liner_cs``) for its step."""
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)

    @wp.func
    def liner_rotation(model: T.Model, w: int, step_index: int) -> vec3:
        """(cos theta, sin theta, 0) of world w's liner angle theta = theta0 + omega dt step,
        summed in float64 and wrapped into [0, 2 pi) before the cast to the scene's type."""
        omega64 = model.world_omega[w]
        theta64 = model.world_theta0[w] + omega64 * wp.float64(model.dt) * wp.float64(step_index)
        two_pi = wp.float64(6.283185307179586)
        theta = float_t(theta64 - two_pi * wp.floor(theta64 / two_pi))
        return vec3(wp.cos(theta), wp.sin(theta), float_t(0.0))

    @wp.kernel(module="unique")
    def set_rotation(model: T.Model, state: T.State):
        w = wp.tid()
        state.liner_cs[w] = liner_rotation(model, w, state.clock[0])

    return liner_rotation, set_rotation


@functools.cache
def make_ball_liner(feat: Features):
    float_t = feat.float_t
    vec3 = feat.vec3
    T = make_types(feat)
    common = make_common(feat)
    Accum, add, contact_law, spin_cross = common.Accum, common.add, common.contact_law, common.spin_cross
    ev_f = make_event_funcs()

    @wp.func
    def sector_of(px: float_t, py: float_t, n_sec: int) -> int:
        """The sector of a centre (px, py) in the liner frame, from its pseudo-angle in [0, 4)
        (``warpmill.model.sector_of``, which the sectors were built for)."""
        zero = float_t(0.0)
        ax = wp.abs(px)
        ay = wp.abs(py)
        t = zero
        if ax + ay > zero:
            t = ay / (ax + ay)
        p = t
        if py >= zero:
            if px < zero:
                p = float_t(2.0) - t
        else:
            if px < zero:
                p = float_t(2.0) + t
            else:
                p = float_t(4.0) - t
        return wp.clamp(int(p * (float_t(n_sec) * float_t(0.25))), 0, n_sec - 1)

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
        pt_seg: wp.array(dtype=int),
        j0: int,
        j1: int,
    ) -> bool:
        """Whether (px, py) lies in the Voronoi region of corner p: beyond p's end of every
        segment that ends at p (t <= 0 where p is its start, t >= 1 where p is its end).
        Exactly the complement of those segments' own test 0 < t < 1.  The segments are the
        corner's list ``pt_seg[j0:j1]`` (``warpmill.model.corner_segments``, two for a
        lifter's corner), not all of the world's: a thread's chain stays short on a GPU."""
        zero = float_t(0.0)
        one = float_t(1.0)
        tol = float_t(CORNER_TOL)  # endpoints coincide within 1e-4 of the segment's length
        inside = int(1)
        for jj in range(j0, j1):
            j = pt_seg[jj]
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
        mat: T.Material,
        dt: float_t,
        walls: T.WallContacts,
        acc_out: T.Accumulators,
        flag_slot: int,
        acc: Accum,
        touched: int,
        t_now: wp.float64,
    ):
        """One contact of ball i with liner element ``elem`` at point q (lab frame); returns
        (acc, touched) with the bit of the slot it used set in ``touched``."""
        zero = float_t(0.0)
        arm = q - xi
        v_wall = vec3(-omega * q[1], omega * q[0], zero)
        v_rel = vi + spin_cross(wi, arm) - v_wall
        hist = vec3(zero, zero, zero)
        slot = int(-1)
        fresh = False
        if wp.static(feat.liner_slots):
            free = int(-1)
            for k in range(walls.wall_id.shape[1]):
                idk = walls.wall_id[i, k]
                if idk == elem:
                    slot = k
                if idk < 0 and free < 0:
                    free = k
            if slot >= 0:
                if wp.static(feat.friction):
                    hist = walls.wall_hist[i, slot]
            elif free >= 0:
                slot = free
                fresh = True
                walls.wall_id[i, slot] = elem
            else:
                acc_out.overflow[flag_slot] = 1  # contact still computed, without history
        out = contact_law(n, overlap, v_rel, hist, mi, mat.k_n, mat.k_s, mat.damp_n, mat.damp_t, mat.mu,
                          mat.clip, dt)
        if wp.static(feat.liner_slots):
            if slot >= 0:
                if wp.static(feat.friction):
                    walls.wall_hist[i, slot] = out.hist
                touched = touched | (1 << slot)
                if wp.static(feat.events):
                    vn = wp.dot(v_rel, n)
                    walls.events[i, slot] = ev_f.touch(walls.events[i, slot], fresh, t_now,
                                                       wp.float64(float_t(0.5) * mi * vn * vn),
                                                       wp.float64(out.diss_n), wp.float64(out.diss_t))
        acc = add(acc, out, arm, float_t(1.0))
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
        cs: vec3,
        omega: float_t,
        mat: T.Material,
        model: T.Model,
        walls: T.WallContacts,
        acc_out: T.Accumulators,
        flag_slot: int,
        t_now: wp.float64,
        acc: Accum,
    ) -> Accum:
        """Ball i's contacts with its world's liner at angle theta (``cs`` = (cos theta,
        sin theta, 0), ``State.liner_cs``), turning at ``omega``.

        The candidate elements (shell, end walls, the faces and corners of the ball's sector)
        are visited in one loop with one call of ``liner_contact``, in the order of their ids:
        one inlined copy of the contact code instead of five keeps the kernel small."""
        zero = float_t(0.0)
        one = float_t(1.0)
        dt = model.dt
        touched = int(0)
        rho = wp.sqrt(xi[0] * xi[0] + xi[1] * xi[1])
        n_shell = int(0)
        if wp.static(feat.shell):
            n_shell = 1
        n_walls = n_shell
        if wp.static(feat.endwalls):
            n_walls = n_shell + 2
        length = model.world_length[w]
        c = one
        s = zero
        px = zero
        py = zero
        seg_first = int(0)
        n_seg = int(0)
        pt_first = int(0)
        n_pt = int(0)
        n_seg_all = int(0)
        if wp.static(feat.segments):
            if rho > model.world_inner_r[w] - ri:
                c = cs[0]
                s = cs[1]
                # ball centre in the liner frame: rotate by -theta
                px = c * xi[0] + s * xi[1]
                py = -s * xi[0] + c * xi[1]
                # only the faces and corners listed in the ball centre's sector
                n_sec = model.sectors
                sec = w * n_sec + sector_of(px, py, n_sec)
                seg_first = model.sec_seg_start[sec]
                n_seg = model.sec_seg_start[sec + 1] - seg_first
                pt_first = model.sec_pt_start[sec]
                n_pt = model.sec_pt_start[sec + 1] - pt_first
                n_seg_all = model.seg_start[model.seg_start.shape[0] - 1]
        for cand in range(n_walls + n_seg + n_pt):
            hit = False
            elem = int(0)
            q = vec3(zero, zero, zero)
            n = vec3(zero, zero, zero)
            overlap = zero
            if cand < n_shell:
                if wp.static(feat.shell):
                    big_r = model.world_shell_r[w]
                    overlap = ri - (big_r - rho)
                    if overlap > zero and rho > zero:
                        inv_rho = one / rho
                        n = vec3(-xi[0] * inv_rho, -xi[1] * inv_rho, zero)
                        q = vec3(-n[0] * big_r, -n[1] * big_r, xi[2])
                        elem = SHELL_ID
                        hit = True
            elif cand < n_walls:
                if wp.static(feat.endwalls):
                    if cand == n_shell:
                        if xi[2] < ri:
                            q = vec3(xi[0], xi[1], zero)
                            n = vec3(zero, zero, one)
                            overlap = ri - xi[2]
                            elem = ENDWALL0_ID
                            hit = True
                    else:
                        if xi[2] > length - ri:
                            q = vec3(xi[0], xi[1], length)
                            n = vec3(zero, zero, -one)
                            overlap = ri - (length - xi[2])
                            elem = ENDWALL1_ID
                            hit = True
            else:
                if wp.static(feat.segments):
                    if cand < n_walls + n_seg:
                        k = model.sec_seg[seg_first + cand - n_walls]
                        a = model.seg_a[k]
                        b = model.seg_b[k]
                        t = seg_param(px, py, a, b)
                        if t > zero and t < one:
                            qx = a[0] + t * (b[0] - a[0])
                            qy = a[1] + t * (b[1] - a[1])
                            dx = px - qx
                            dy = py - qy
                            dist2 = dx * dx + dy * dy
                            dist = ri  # apart: no square root (most candidates)
                            if dist2 < ri * ri:
                                dist = wp.sqrt(dist2)
                            overlap = ri - dist
                            if overlap > zero and dist > zero:
                                n = vec3(c * dx - s * dy, s * dx + c * dy, zero) * (one / dist)
                                q = vec3(c * qx - s * qy, s * qx + c * qy, xi[2])
                                elem = FIRST_ELEMENT_ID + k
                                hit = True
                    else:
                        k = model.sec_pt[pt_first + cand - n_walls - n_seg]
                        p = model.pts[k]
                        dx = px - p[0]
                        dy = py - p[1]
                        dist2 = dx * dx + dy * dy
                        dist = ri  # apart: no square root (most candidates)
                        if dist2 < ri * ri:
                            dist = wp.sqrt(dist2)
                        overlap = ri - dist
                        if overlap > zero and dist > zero:
                            # the segments' loop is run only for a corner the ball overlaps (rare)
                            if in_corner_region(px, py, p, model.seg_a, model.seg_b, model.pt_seg,
                                                model.pt_seg_start[k], model.pt_seg_start[k + 1]):
                                n = vec3(c * dx - s * dy, s * dx + c * dy, zero) * (one / dist)
                                q = vec3(c * p[0] - s * p[1], s * p[0] + c * p[1], xi[2])
                                elem = FIRST_ELEMENT_ID + n_seg_all + k
                                hit = True
            if hit:
                acc, touched = liner_contact(i, elem, q, n, overlap, omega, xi, vi, wi, mi, mat, dt, walls, acc_out,
                                             flag_slot, acc, touched, t_now)
        if wp.static(feat.liner_slots):
            # contacts that ended this step free their slot; their spring energy is lost.  The
            # slots held before this step are ``held``'s bits, those touched now ``touched``'s
            held = walls.held[i]
            ended = held - (held & touched)
            if ended != 0:
                for k in range(walls.wall_id.shape[1]):
                    elem = walls.wall_id[i, k]
                    if elem >= 0 and (ended & (1 << k)) != 0:
                        leftover = zero
                        if wp.static(feat.friction):
                            h = walls.wall_hist[i, k]
                            leftover = float_t(0.5) * mat.k_s * wp.dot(h, h)
                            acc.diss_t = acc.diss_t + leftover
                            walls.wall_hist[i, k] = vec3(zero, zero, zero)
                        if wp.static(feat.events):
                            walls.events[i, k] = ev_f.close(walls.events[i, k], wp.float64(leftover),
                                                            acc_out.ev_buf, acc_out.ev_count, flag_slot,
                                                            ev_f.liner_kind(elem), w, i, elem, t_now)
                        walls.wall_id[i, k] = -1
            walls.held[i] = touched
        return acc

    return ball_liner
