"""The fused time step: contacts of one ball, then its integration.

One launch per step, ``step(model, state_in, nlist, walls, acc, state_out, sums)``
(the structs of ``types.py``), advances a range of balls ``[offset, offset + dim)`` of all
worlds: ball-ball contacts through the Verlet list (a full list's row gathered here;
a half list's pairs added up by the pair pass before, ``ball_ball.py``, read here from
``sums``), ball-liner contacts in the
rotating liner frame, gravity, integration (state_in -> state_out), the
per-ball energy and torque accumulators, and the rebuild test of the Verlet
list.  The kernel is generated for the scene's ``Features``.
"""


import functools

import warp as wp

from .contacts import PAIR_BALL_BALL, PAIR_BALL_LINER, make_contact_funcs
from .features import Features
from .integrate import make_integrator
from .launch_shape import kernel_options
from .types import make_types
from .walls import make_liner_rotation


@functools.cache
def make_step_kernel(feat: Features):
    """The step kernel for the scene's features."""
    return make_step_funcs(feat)[0]


@functools.cache
def make_step_funcs(feat: Features):
    """(step kernel, step_ball, liner pass): the kernel over a range of balls, the one-ball step
    it runs, and the liner pass that runs before it with ``Features.liner_pass``."""
    float_t = feat.float_t
    vec3 = feat.vec3
    integrate, predict = make_integrator(feat)
    f = make_contact_funcs(feat)
    liner_rotation, _set_rotation = make_liner_rotation(feat)

    T = make_types(feat)
    vec4 = wp.types.vector(4, dtype=float_t)

    @wp.func
    def near_liner(i: int, w: int, xi: vec3, ri: float_t, model: T.Model, walls: T.WallContacts) -> bool:
        """Whether ball i must visit its liner this step: it may touch the shell or a lifter
        (its centre beyond the lifter tops' or the shell's radius less its own, with a margin
        of 1e-6 of it for the round-off of the square root the contact test takes), an end
        wall, or it holds a liner contact from the last step (which ends now, freeing its slot).
        Every other ball has nothing to do there (``kernels/walls.py``), and most of a charge is
        such balls."""
        if wp.static(feat.endwalls):
            if xi[2] < ri or xi[2] > model.world_length[w] - ri:  # the end walls' own tests
                return True
        reach = model.world_inner_r[w]
        if wp.static(feat.shell):
            if model.world_shell_r[w] > float_t(0.0):
                reach = wp.min(reach, model.world_shell_r[w])
        reach = reach - ri
        rho2 = xi[0] * xi[0] + xi[1] * xi[1]
        if reach <= float_t(0.0) or rho2 >= reach * reach * float_t(1.0 - 2.0e-6):
            return True
        if wp.static(feat.liner_slots):
            if walls.held[i] != 0:
                return True
        return False

    @wp.func
    def row_forces(i: int, w: int, xi: vec3, vc: vec3, wc: vec3, ri: float_t, mi: float_t, period: float_t,
                   flag_slot: int, t_now: wp.float64, model: T.Model, state_in: T.State, nlist: T.NeighborList,
                   acc_out: T.Accumulators, sums: T.PairSums) -> f.Accum:
        """Gravity and ball i's ball-ball contacts (its contact velocities ``vc``, ``wc``)."""
        acc = f.new_accum(model.gravity * mi)
        if wp.static(feat.ball_ball and feat.half_list):
            # a half list's pair pass added this ball's pairs up in 2 parts, cleared here for
            # the next step
            zero3 = vec3(float_t(0.0), float_t(0.0), float_t(0.0))
            for part in range(2):
                acc.force = acc.force + sums.force[part, i]
                acc.torque = acc.torque + sums.torque[part, i]
                e = sums.energy[part, i]
                acc.diss_n = acc.diss_n + e[0]
                acc.diss_t = acc.diss_t + e[1]
                acc.energy = acc.energy + e[2]
                sums.force[part, i] = zero3
                sums.torque[part, i] = zero3
                sums.energy[part, i] = zero3
        if wp.static(feat.ball_ball and feat.row_lanes > 0):
            # a full list's row pass added this ball's row up in its lanes' parts (rewritten
            # every step): the parts added in lane order first, then to gravity, the order in
            # which a lane sum (``Features.lane_sum``: one part) adds them
            f_row = sums.force[0, i]
            t_row = sums.torque[0, i]
            e_row = sums.energy[0, i]
            for part in range(1, wp.static(feat.sum_parts)):
                f_row = f_row + sums.force[part, i]
                t_row = t_row + sums.torque[part, i]
                e_row = e_row + sums.energy[part, i]
            acc.force = acc.force + f_row
            acc.torque = acc.torque + t_row
            acc.diss_n = acc.diss_n + e_row[0]
            acc.diss_t = acc.diss_t + e_row[1]
            acc.energy = acc.energy + e_row[2]
        if wp.static(feat.ball_ball and not feat.half_list and feat.row_lanes == 0):
            acc = f.ball_ball(i, w, xi, vc, wc, ri, mi, period, model.material[w * 2 + PAIR_BALL_BALL], model,
                              state_in, nlist, acc_out, flag_slot, t_now, acc)
        return acc

    @wp.func
    def all_forces(i: int, flag_slot: int, t_now: wp.float64, model: T.Model, state_in: T.State,
                   nlist: T.NeighborList, walls: T.WallContacts, acc_out: T.Accumulators, sums: T.PairSums) -> f.Accum:
        """Ball i's forces: gravity, its ball-ball contacts and, near the liner, its liner contacts."""
        w = model.ball_world[i]
        xi = state_in.x[i]
        ri = model.radius[i]
        mi = model.mass[i]
        vc = state_in.vc[i]
        wc = state_in.wc[i]
        acc = row_forces(i, w, xi, vc, wc, ri, mi, model.world_length[w], flag_slot, t_now, model, state_in, nlist,
                         acc_out, sums)
        if wp.static(feat.liner):
            if near_liner(i, w, xi, ri, model, walls):
                acc = f.ball_liner(i, w, xi, vc, wc, ri, mi, state_in.liner_cs[w], float_t(model.world_omega[w]),
                                   model.material[w * 2 + PAIR_BALL_LINER], model, walls, acc_out, flag_slot, t_now,
                                   acc)
        return acc

    @wp.func
    def bulk_forces(i: int, step_index: int, flag_slot: int, t_now: wp.float64, model: T.Model, state_in: T.State,
                    nlist: T.NeighborList, walls: T.WallContacts, acc_out: T.Accumulators, sums: T.PairSums) -> f.Accum:
        """Ball i's forces in a step kernel after a liner pass: those the pass gave it this step
        (a ball near the liner), else gravity and its ball-ball contacts, without the liner's code."""
        if walls.pass_step[i] == step_index:
            acc = f.new_accum(walls.pass_force[i])
            acc.torque = walls.pass_torque[i]
            e = walls.pass_energy[i]
            acc.diss_n = e[0]
            acc.diss_t = e[1]
            acc.energy = e[2]
            acc.liner_torque = e[3]
            return acc
        w = model.ball_world[i]
        return row_forces(i, w, state_in.x[i], state_in.vc[i], state_in.wc[i], model.radius[i], model.mass[i],
                          model.world_length[w], flag_slot, t_now, model, state_in, nlist, acc_out, sums)

    @wp.func
    def step_ball(
        i: int,
        flag_slot: int,
        step_index: int,
        half_skin: float_t,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        walls: T.WallContacts,
        acc_out: T.Accumulators,
        state_out: T.State,
        sums: T.PairSums,
    ):
        """One step of ball i: its contacts, its integration, its accumulators and rebuild test."""
        dt = model.dt
        t_now = wp.float64(dt) * wp.float64(step_index)
        # the contacts see the contact velocities: the integrator's prediction, written by the last step
        if wp.static(feat.liner_pass):
            acc = bulk_forces(i, step_index, flag_slot, t_now, model, state_in, nlist, walls, acc_out, sums)
        else:
            acc = all_forces(i, flag_slot, t_now, model, state_in, nlist, walls, acc_out, sums)
        w = model.ball_world[i]
        period = model.world_length[w]
        x_new, v_new, w_new = integrate(state_in.x[i], state_in.v[i], state_in.w[i], acc.force, acc.torque,
                                        model.inv_mass[i], model.inv_inertia[i], dt, period)
        state_out.x[i] = x_new
        state_out.v[i] = v_new
        state_out.w[i] = w_new
        state_out.f[i] = acc.force
        state_out.t[i] = acc.torque
        state_out.vc[i] = predict(v_new, acc.force, model.inv_mass[i], dt)
        state_out.wc[i] = predict(w_new, acc.torque, model.inv_inertia[i], dt)
        acc_out.elastic[i] = acc.energy
        if i == 0:  # the step clock (ball 0 is always stepped)
            state_out.clock[0] = step_index + 1
        if wp.static(feat.segments):
            if i == 0 or model.ball_world[i - 1] != w:  # the world's first ball: its liner at the next step
                state_out.liner_cs[w] = liner_rotation(model, w, step_index + 1)
        # the float64 sums since the host's last read, each written only when the step adds to it
        # (adding zero leaves a sum as it is): most balls touch no liner, some touch nothing
        nil = float_t(0.0)
        if acc.liner_torque != nil:
            acc_out.torque[i] = acc_out.torque[i] + wp.float64(acc.liner_torque) * wp.float64(dt)
        if acc.diss_n != nil:
            acc_out.diss_n[i] = acc_out.diss_n[i] + wp.float64(acc.diss_n)
        if acc.diss_t != nil:
            acc_out.diss_t[i] = acc_out.diss_t[i] + wp.float64(acc.diss_t)

        moved = f.min_image(x_new - walls.x_build[i], period)
        if wp.dot(moved, moved) > half_skin * half_skin:
            acc_out.move_flag[flag_slot] = 1

    @wp.kernel(**kernel_options("bulk" if feat.liner_pass else "step", feat.register_caps))
    def step(
        offset: int,
        flag_slot: int,
        half_skin: float_t,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        walls: T.WallContacts,
        acc_out: T.Accumulators,
        state_out: T.State,
        sums: T.PairSums,
    ):
        step_ball(wp.tid() + offset, flag_slot, state_in.clock[0], half_skin, model, state_in, nlist, walls, acc_out,
                  state_out, sums)

    @wp.kernel(**kernel_options("liner", feat.register_caps))
    def liner_pass(
        offset: int,
        flag_slot: int,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        walls: T.WallContacts,
        acc_out: T.Accumulators,
        sums: T.PairSums,
    ):
        """The forces of the balls near the liner (``Features.liner_pass``), the fused step's
        ``all_forces``, handed to the step kernel with the step's index; the others return at once."""
        i = wp.tid() + offset
        w = model.ball_world[i]
        if near_liner(i, w, state_in.x[i], model.radius[i], model, walls):
            step_index = state_in.clock[0]
            acc = all_forces(i, flag_slot, wp.float64(model.dt) * wp.float64(step_index), model, state_in, nlist,
                             walls, acc_out, sums)
            walls.pass_force[i] = acc.force
            walls.pass_torque[i] = acc.torque
            walls.pass_energy[i] = vec4(acc.diss_n, acc.diss_t, acc.energy, acc.liner_torque)
            walls.pass_step[i] = step_index

    return step, step_ball, liner_pass


@functools.cache
def make_liner_pass(feat: Features):
    """The liner pass kernel of ``Features.liner_pass`` (None for a scene without a liner)."""
    return make_step_funcs(feat)[2] if feat.liner else None

