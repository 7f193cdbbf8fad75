"""The fused time step: contacts of one ball, then its integration.

One launch per step advances a range of balls ``[offset, offset + dim)`` of all
worlds: ball-ball contacts through the Verlet list, ball-liner contacts in the
rotating liner frame, gravity, integration (state_in -> state_out), the
per-ball energy and torque accumulators, and the rebuild test of the Verlet
list.  The kernel is generated for the scene's ``Features``.
"""


import functools

import warp as wp

from .contacts import PAIR_BALL_BALL, PAIR_BALL_LINER, make_contact_funcs
from .events import Event, EventState
from .features import Features
from .integrate import make_integrator


@functools.cache
def make_step_kernel(feat: Features):
    float_t = feat.float_t
    vec3 = feat.vec3
    f = make_contact_funcs(feat)
    integrate, predict = make_integrator(feat)

    @wp.kernel(module="unique")
    def step(
        offset: int,
        flag_slot: int,
        step_index: int,
        dt: float_t,
        half_skin: float_t,
        gravity: vec3,
        # Model:
        radius: wp.array(dtype=float_t),
        mass: wp.array(dtype=float_t),
        inv_mass: wp.array(dtype=float_t),
        inv_inertia: wp.array(dtype=float_t),
        ball_world: wp.array(dtype=int),
        world_omega: wp.array(dtype=wp.float64),
        world_theta0: wp.array(dtype=wp.float64),
        world_shell_r: wp.array(dtype=float_t),
        world_inner_r: wp.array(dtype=float_t),
        world_length: wp.array(dtype=float_t),
        mat: wp.array2d(dtype=float_t),
        seg_a: wp.array(dtype=vec3),
        seg_b: wp.array(dtype=vec3),
        seg_start: wp.array(dtype=int),
        pts: wp.array(dtype=vec3),
        pt_start: wp.array(dtype=int),
        # Data in:
        x_in: wp.array(dtype=vec3),
        v_in: wp.array(dtype=vec3),
        w_in: wp.array(dtype=vec3),
        f_in: wp.array(dtype=vec3),
        t_in: wp.array(dtype=vec3),
        nbr: wp.array2d(dtype=int),
        nbr_count: wp.array(dtype=int),
        x_build: wp.array(dtype=vec3),
        # Data in/out:
        nbr_hist: wp.array2d(dtype=vec3),
        wall_id: wp.array2d(dtype=int),
        wall_hist: wp.array2d(dtype=vec3),
        acc_torque: wp.array(dtype=wp.float64),
        acc_diss_n: wp.array(dtype=wp.float64),
        acc_diss_t: wp.array(dtype=wp.float64),
        ev_nbr: wp.array2d(dtype=EventState),
        ev_wall: wp.array2d(dtype=EventState),
        ev_buf: wp.array2d(dtype=Event),
        ev_count: wp.array(dtype=int),
        # Data out:
        x_out: wp.array(dtype=vec3),
        v_out: wp.array(dtype=vec3),
        w_out: wp.array(dtype=vec3),
        f_out: wp.array(dtype=vec3),
        t_out: wp.array(dtype=vec3),
        elastic_out: wp.array(dtype=float_t),
        move_flag: wp.array(dtype=int),
        overflow: wp.array(dtype=int),
    ):
        i = wp.tid() + offset
        w = ball_world[i]
        xi = x_in[i]
        vi = v_in[i]
        wi = w_in[i]
        ri = radius[i]
        mi = mass[i]
        period = world_length[w]
        omega64 = world_omega[w]
        theta64 = world_theta0[w] + omega64 * wp.float64(dt) * wp.float64(step_index)
        two_pi = wp.float64(6.283185307179586)
        theta64 = theta64 - two_pi * wp.floor(theta64 / two_pi)
        theta = float_t(theta64)
        t_now = wp.float64(dt) * wp.float64(step_index)
        omega = float_t(omega64)

        # contact velocities: on-step prediction (verlet) or the stored ones
        vc = predict(vi, f_in[i], inv_mass[i], dt)
        wc = predict(wi, t_in[i], inv_inertia[i], dt)
        acc = f.new_accum(gravity * mi)
        bb = w * 2 + PAIR_BALL_BALL
        acc = f.ball_ball(
            i, xi, vc, wc, ri, mi, period, mat[bb, 0], mat[bb, 1], mat[bb, 2], mat[bb, 3], mat[bb, 4], dt,
            radius, mass, x_in, v_in, w_in, nbr, nbr_count, nbr_hist, acc,
            f_in, t_in, inv_mass, inv_inertia, w, t_now, ev_nbr, ev_buf, ev_count, flag_slot,
        )
        if wp.static(feat.shell or feat.segments or feat.endwalls):
            bl = w * 2 + PAIR_BALL_LINER
            acc = f.ball_liner(
                i, w, xi, vc, wc, ri, mi, theta, omega, mat[bl, 0], mat[bl, 1], mat[bl, 2], mat[bl, 3], mat[bl, 4], dt,
                world_shell_r, world_inner_r, world_length, seg_a, seg_b, seg_start, pts, pt_start,
                wall_id, wall_hist, overflow, flag_slot, acc, t_now, ev_wall, ev_buf, ev_count,
            )

        x_new, v_new, w_new = integrate(xi, vi, wi, acc.force, acc.torque, inv_mass[i], inv_inertia[i], dt, period)
        x_out[i] = x_new
        v_out[i] = v_new
        w_out[i] = w_new
        f_out[i] = acc.force
        t_out[i] = acc.torque
        elastic_out[i] = acc.energy
        acc_torque[i] = acc_torque[i] + wp.float64(acc.liner_torque) * wp.float64(dt)
        acc_diss_n[i] = acc_diss_n[i] + wp.float64(acc.diss_n)
        acc_diss_t[i] = acc_diss_t[i] + wp.float64(acc.diss_t)

        moved = f.min_image(x_new - x_build[i], period)
        if wp.dot(moved, moved) > half_skin * half_skin:
            move_flag[flag_slot] = 1

    return step
