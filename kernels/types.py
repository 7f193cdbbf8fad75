"""The data the kernels run on, as ``wp.struct``s: model, state, contacts, accumulators.

A launch reads like its physics: ``step(model, state_in, state_out, nlist, walls,
acc)``.  Structs are generated per ``Features`` (scalar type and vector type of
the scene's precision).  n = balls of all worlds, w = worlds, cap = Verlet-list
row capacity, slots = liner contacts a ball keeps.  Arrays of a feature the
scene does not need are allocated with shape (1,) or (1, 1) and never read.
"""


import functools
from typing import NamedTuple

import warp as wp

from .events import Event, EventState
from .features import Features


class Types(NamedTuple):
    Material: type
    Model: type
    State: type
    NeighborList: type
    WallContacts: type
    Accumulators: type
    PairSums: type


@functools.cache
def make_types(feat: Features) -> Types:
    float_t = feat.float_t
    vec3 = feat.vec3
    vec4 = wp.types.vector(4, dtype=float_t)

    @wp.struct
    class Material:
        """Contact parameters of one kind of pair (ball-ball or ball-liner) in one world."""

        k_n: float_t
        """Normal stiffness [N/m]."""
        k_s: float_t
        """Tangential stiffness [N/m]."""
        damp_n: float_t
        """2 zeta sqrt(k_n): the normal dashpot is c_n = damp_n sqrt(m*) [sqrt(kg)/s], zeta the
        damping ratio from the restitution (the square roots are taken once, on the host)."""
        damp_t: float_t
        """2 zeta sqrt(k_s): the tangential dashpot is c_t = damp_t sqrt(m*)."""
        mu: float_t
        """Coulomb friction coefficient [1] (1e30 for no sliding)."""
        clip: float_t
        """1: the normal force is clipped at zero; 0: not."""

    @wp.struct
    class Model:
        """What does not change while a batch steps (but for the liner's speed, set per world)."""

        dt: float_t
        """Time step [s]."""
        gravity: vec3
        """Gravity [m/s^2] (shared by the worlds of a batch)."""
        radius: wp.array(dtype=float_t)
        """Ball radii [m], (n,)."""
        mass: wp.array(dtype=float_t)
        """Ball masses [kg], (n,)."""
        inv_mass: wp.array(dtype=float_t)
        """1 / mass [1/kg], (n,)."""
        inv_inertia: wp.array(dtype=float_t)
        """1 / moment of inertia [1/(kg m^2)], (n,)."""
        ball_world: wp.array(dtype=int)
        """World of each ball, (n,)."""
        pair_part: wp.array(dtype=int)
        """Part of the half list's pair sums a ball's pairs go to: 0 in the first half of its
        world's balls, 1 in the second, (n,) (a world sums as it does alone; each CPU thread
        runs one part, a block of indices; ``warpmill.state.pair_parts``)."""
        world_omega: wp.array(dtype=wp.float64)
        """Liner angular velocity about +z [rad/s], (w,)."""
        world_theta0: wp.array(dtype=wp.float64)
        """Liner angle at step 0 [rad], (w,): angle = theta0 + omega dt step."""
        world_shell_r: wp.array(dtype=float_t)
        """Shell radius [m], (w,) (0: no shell)."""
        world_inner_r: wp.array(dtype=float_t)
        """Radius inside the lifter tops [m], (w,): balls nearer the axis meet no lifter."""
        world_length: wp.array(dtype=float_t)
        """Axial extent of the simulated charge [m], (w,): mill length (3d), period (slab), slice (2d)."""
        material: wp.array(dtype=Material)
        """Pair materials, (2 w,): row 2 w + PAIR_BALL_BALL / PAIR_BALL_LINER."""
        seg_a: wp.array(dtype=vec3)
        """First end of each lifter face / polyline edge in the liner frame [m], (segments,)."""
        seg_b: wp.array(dtype=vec3)
        """Second end [m], (segments,)."""
        seg_start: wp.array(dtype=int)
        """World w's segments are seg_start[w] .. seg_start[w + 1] - 1, (w + 1,)."""
        pts: wp.array(dtype=vec3)
        """Convex corners of the liner in the liner frame [m], (corners,)."""
        pt_start: wp.array(dtype=int)
        """World w's corners are pt_start[w] .. pt_start[w + 1] - 1, (w + 1,)."""
        sectors: int
        """Angular sectors of the liner frame (warpmill.model.liner_sectors)."""
        sec_seg_start: wp.array(dtype=int)
        """Sector q = w sectors + s lists segments sec_seg[sec_seg_start[q] : sec_seg_start[q + 1]], (w sectors + 1,)."""
        sec_seg: wp.array(dtype=int)
        """Segment indices a ball centre in the sector may touch, ascending."""
        sec_pt_start: wp.array(dtype=int)
        """Likewise for the convex corners, (w sectors + 1,)."""
        sec_pt: wp.array(dtype=int)
        """Corner indices a ball centre in the sector may touch, ascending."""
        pt_seg_start: wp.array(dtype=int)
        """Corner k's segments are pt_seg[pt_seg_start[k] : pt_seg_start[k + 1]], (corners + 1,)."""
        pt_seg: wp.array(dtype=int)
        """Segments with an end at a corner (``warpmill.model.corner_segments``)."""

    @wp.struct
    class State:
        """The balls at one step; a step reads one State and writes the other."""

        x: wp.array(dtype=vec3)
        """Positions [m], (n,)."""
        v: wp.array(dtype=vec3)
        """Velocities [m/s], (n,) (verlet: at the half step before x)."""
        w: wp.array(dtype=vec3)
        """Spins (angular velocities) [rad/s], (n,)."""
        f: wp.array(dtype=vec3)
        """Total force of the step that made this state [N], (n,): contacts and gravity."""
        t: wp.array(dtype=vec3)
        """Contact torque of that step [N m], (n,)."""
        vc: wp.array(dtype=vec3)
        """Velocity at which the next step evaluates the contact law [m/s], (n,): the
        integrator's prediction (verlet: v + f dt / 2m; symplectic Euler: v), written by the
        step that made this state, so a partner's is read, not recomputed, per pair."""
        wc: wp.array(dtype=vec3)
        """Spin at which the next step evaluates the contact law [rad/s], (n,)."""
        clock: wp.array(dtype=int)
        """The step index of this state, (1,): a step reads it from its state_in and writes
        it + 1 into its state_out (ball 0 does), so a recorded graph of steps needs no
        launch to advance it."""
        liner_cs: wp.array(dtype=vec3)
        """(cos, sin, 0) of each world's liner angle at this state's step, (w,): written for
        the next step by the world's first ball (``kernels/walls.py`` liner_rotation), so the
        balls near the liner share one cosine and sine a step instead of each computing them."""

    @wp.struct
    class NeighborList:
        """The Verlet list: for each ball, the balls of its world within cut-off at the last build."""

        nbr: wp.array2d(dtype=int)
        """Partner indices, (n, cap); in a half list only the partners j > i."""
        count: wp.array(dtype=int)
        """Partners found, (n,); may exceed cap, which the host sees and grows the rows."""
        hist: wp.array2d(dtype=vec3)
        """Tangential spring of each pair, ball i's side [m], (n, cap)."""
        events: wp.array2d(dtype=EventState)
        """Open collision event of each pair, (n, cap) (events only)."""

    @wp.struct
    class WallContacts:
        """The liner contacts each ball keeps, keyed by liner element, and the list's reference."""

        wall_id: wp.array2d(dtype=int)
        """Liner element of each slot, -1 when free, (n, slots)."""
        wall_hist: wp.array2d(dtype=vec3)
        """Tangential spring of each slot [m], (n, slots)."""
        events: wp.array2d(dtype=EventState)
        """Open collision event of each slot, (n, slots) (events only)."""
        x_build: wp.array(dtype=vec3)
        """Positions at the last list build [m], (n,): the rebuild test measures moves from them."""
        held: wp.array(dtype=int)
        """The slots each ball holds, one bit a slot (bit k: ``wall_id[i, k]`` >= 0), (n,): written
        by its liner visit, so a ball holding none (most) need not read its slots to know it."""
        pass_step: wp.array(dtype=int)
        """The step at which the liner pass (``Features.liner_pass``) last gave ball i its forces,
        (n,) (-1: never; (1,) without the pass): the step kernel takes them where it is this step."""
        pass_force: wp.array(dtype=vec3)
        """The liner pass's total force on ball i [N] (gravity, ball-ball and liner), (n,)."""
        pass_torque: wp.array(dtype=vec3)
        """The liner pass's torque about ball i's centre [N m], (n,)."""
        pass_energy: wp.array(dtype=vec4)
        """The liner pass's (normal and tangential dissipation, elastic energy [J], axial torque
        of the liner's forces [N m]) of ball i, (n,)."""

    @wp.struct
    class Accumulators:
        """What the host reads back: sums since its last read, flags, ended events."""

        torque: wp.array(dtype=wp.float64)
        """Axial torque impulse of the liner's forces on each ball [N m s], (n,)."""
        diss_n: wp.array(dtype=wp.float64)
        """Energy dissipated in the normal direction [J], (n,)."""
        diss_t: wp.array(dtype=wp.float64)
        """Energy dissipated in the tangential direction [J], (n,)."""
        elastic: wp.array(dtype=float_t)
        """Elastic energy in ball i's contacts at the last step [J], (n,)."""
        move_flag: wp.array(dtype=int)
        """Set when a ball moved past the rebuild trigger, (2,): one per CPU thread."""
        overflow: wp.array(dtype=int)
        """Set when a ball found no free liner slot, (2,)."""
        ev_buf: wp.array2d(dtype=Event)
        """Ended collision events, (2, capacity): one row per CPU thread."""
        ev_count: wp.array(dtype=int)
        """Events written per row, (2,)."""

    @wp.struct
    class PairSums:
        """What the pair pass of a half list adds up for each ball (``Features.half_list``), in
        two parts: part p holds the sums of the pairs whose lower ball i has
        ``Model.pair_part[i]`` = p.  A CPU thread runs the balls of one part, so two threads
        never write one element, and the sums, each in the order of i, added part 0 then
        part 1, do not depend on the number of threads.  The step reads them and sets them
        back to zero.  A full list's row pass over L lanes writes L parts (one with
        ``Features.lane_sum``), rewritten every step; ``Features.sum_parts`` is the count."""

        force: wp.array2d(dtype=vec3)
        """Contact force [N], (parts, n)."""
        torque: wp.array2d(dtype=vec3)
        """Contact torque about the ball's centre [N m], (parts, n)."""
        energy: wp.array2d(dtype=vec3)
        """(normal dissipation, tangential dissipation, elastic energy) [J], each pair half on
        each side, (parts, n)."""

    return Types(Material, Model, State, NeighborList, WallContacts, Accumulators, PairSums)
