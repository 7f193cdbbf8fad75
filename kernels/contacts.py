"""Contacts of one ball, built on the one contact law of ``law.py``: what they add up to.

All contact work is gather-only: thread ``i`` computes the force on ball ``i``
from each partner and writes only ball ``i``'s data, so a launch can be split
over ball ranges (two CPU threads) without changing the result.

- ``ball_ball.py``: contacts with the balls of the Verlet list (and the O(N^2) oracle);
- ``walls.py``: contacts with the liner (shell, end walls, lifter faces and corners);
- this module: the accumulator both add into, the periodic image, and
  ``make_contact_funcs`` that puts them together for the step kernel.

The law is evaluated at the contact velocities of the State (``vc``, ``wc``), which
the integrator wrote at the end of the last step: the contacts need not know it.
"""


import functools
from typing import NamedTuple

import warp as wp

from .features import Features
from .law import make_law

PAIR_BALL_BALL = 0
PAIR_BALL_LINER = 1
"""Rows of a world's pair materials: model.material[2 w + pair]."""


class ContactFuncs(NamedTuple):
    Accum: type
    new_accum: object
    add: object
    min_image: object
    contact_law: object
    ball_ball: object
    ball_liner: object


class Common(NamedTuple):
    """What every contact builds on: the accumulator, the periodic image, the law, and the
    spin and moment products (``make_common``)."""

    Accum: type
    new_accum: object
    add: object
    min_image: object
    contact_law: object
    spin_cross: object
    moment: object


@functools.cache
def make_min_image(float_t, periodic: bool):
    """``min_image(d, period)``: the shortest periodic image of a separation along z (a slab's
    axis; ``periodic`` False: ``d`` as it is).

    For a separation of two positions of the slab, each wrapped into [0, period) (the
    integrator wraps them every step, ``warpmill.model.build_model`` on input), so that
    |d_z| < period: one period is added or taken away at most, by comparison, with no
    division (it runs on every listed pair of every step; the division and rounding it
    replaces cost nothing measurable, hidden behind the load of x_j: headline, frozen A/B
    median 1.000 over 6 rounds).  It gives what
    d_z - period round(d_z / period) gives for any |d_z| < 1.5 period (at an exact tie,
    |d_z| = period / 2, either sign)."""
    vec3 = wp.types.vector(3, dtype=float_t)

    @wp.func
    def min_image(d: vec3, period: float_t) -> vec3:
        """Shortest periodic image of a separation along z (|d_z| < 1.5 period)."""
        if wp.static(periodic):
            half = float_t(0.5) * period
            dz = d[2]
            if dz > half:
                dz = dz - period
            elif dz < -half:
                dz = dz + period
            return vec3(d[0], d[1], dz)
        return d

    return min_image


@functools.cache
def make_common(feat: Features) -> Common:
    """The ``Common`` functions for the scene's features."""
    float_t = feat.float_t
    vec3 = feat.vec3
    ContactOut, contact_law = make_law(float_t, feat.friction, feat.clip_normal, feat.dim)

    @wp.struct
    class Accum:
        """What the contacts of one ball add up to in one step."""

        force: vec3
        """Total force [N] (starts with gravity)."""
        torque: vec3
        """Torque about the ball's centre [N m]."""
        diss_n: float_t
        """Normal dissipation this step [J] (a ball-ball pair books half on each side)."""
        diss_t: float_t
        """Tangential dissipation this step [J]."""
        energy: float_t
        """Elastic energy in the contacts [J]."""
        liner_torque: float_t
        """Axial torque about the mill axis of the liner's forces on the ball [N m]."""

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

    @wp.func
    def spin_cross(w: vec3, a: vec3) -> vec3:
        """w x a, the velocity of a point at ``a`` from the centre of a ball spinning at w (2D:
        w along z and a in the plane, so two products instead of six)."""
        if wp.static(feat.dim == 2):
            return vec3(-w[2] * a[1], w[2] * a[0], float_t(0.0))
        return wp.cross(w, a)

    @wp.func
    def moment(a: vec3, f: vec3) -> vec3:
        """a x f, the torque of a force f acting at ``a`` from the centre (2D: both in the
        plane, the torque along z)."""
        if wp.static(feat.dim == 2):
            zero = float_t(0.0)
            return vec3(zero, zero, a[0] * f[1] - a[1] * f[0])
        return wp.cross(a, f)

    @wp.func
    def add(acc: Accum, out: ContactOut, arm: vec3, share: float_t) -> Accum:
        """Add a contact's force (acting at ``arm`` from the centre) and ``share`` of its
        energies (1 for a wall, 1/2 for each side of a ball-ball pair)."""
        acc.force = acc.force + out.force
        acc.torque = acc.torque + moment(arm, out.force)
        acc.diss_n = acc.diss_n + share * out.diss_n
        acc.diss_t = acc.diss_t + share * out.diss_t
        acc.energy = acc.energy + share * out.energy
        return acc

    min_image = make_min_image(float_t, feat.periodic)

    return Common(Accum, new_accum, add, min_image, contact_law, spin_cross, moment)


@functools.cache
def make_contact_funcs(feat: Features) -> ContactFuncs:
    """The contact functions of the step kernel."""
    from .ball_ball import make_ball_ball
    from .walls import make_ball_liner

    c = make_common(feat)
    return ContactFuncs(c.Accum, c.new_accum, c.add, c.min_image, c.contact_law, make_ball_ball(feat),
                        make_ball_liner(feat))
