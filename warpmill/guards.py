"""Run guards: stop a run that has gone unphysical, with a message that names the cause.

Checked at every sample of a run (cheap: one pass over the state):

- finite state: no NaN or inf in positions or velocities;
- containment: every ball inside its mill (radius <= liner outer radius + d, and
  inside the end walls in 3D), so none has tunnelled through the liner;
- speed: no ball faster than ``SPEED_FACTOR`` x the fastest a ball can physically
  move in the mill, v_max = Omega R + sqrt(2 g 2R) (the liner's tip speed plus a
  free fall across the diameter);
- energy: the charge's kinetic energy no more than ``ENERGY_FACTOR`` x what it could
  hold moving at v_max as a whole.

A run that trips a guard raises ``InstabilityError``; the run loop closes its
file first, so every sample written until then stays readable.
"""

from __future__ import annotations

import math

import numpy as np

SPEED_FACTOR = 3.0
"""Margin of the speed guard over v_max: a physical run never comes near it (v_max already
bounds the tip speed plus a full fall), a blow-up passes it within a sample."""
ENERGY_FACTOR = 4.0
"""Margin of the energy guard over 1/2 M v_max^2, the most the charge could hold moving as a whole."""
SPEED_FLOOR = 1e-3
"""m/s added to v_max, so that a still mill without gravity (v_max = 0) still lets balls move slowly."""


class InstabilityError(RuntimeError):
    """The simulation left the physical regime; the message says why and what to do."""


def _advice(sim) -> str:
    s = sim.scenes[0]
    tc = s.contact_time()
    return (f"the time step dt = {sim.dt:.3g} s is {tc / sim.dt:.3g} steps per contact (t_c = {tc:.3g} s); "
            f"use time.dt <= t_c/10 = {tc / 10:.3g} s, or leave time.dt unset for t_c/{s.time.steps_per_contact:g}")


def limits(sim):
    """Per ball: the radius it must stay within, and the speed limit (cached on the sim:
    the mills and their drives do not change)."""
    cached = getattr(sim, "_guard_limits", None)
    if cached is None:
        m = sim.model
        outer = np.array([g.outer_radius for g in m.liners])[m.ball_world]
        g = -m.gravity[1]
        omega = np.abs(np.array([s.omega() for s in m.scenes]))
        v_max = omega * outer.max() + math.sqrt(2 * g * 2 * outer.max()) + SPEED_FLOOR
        cached = sim._guard_limits = (outer, outer + 2 * m.radius, v_max, SPEED_FACTOR * v_max[m.ball_world],
                                      ENERGY_FACTOR * 0.5 * sim.mass_world * v_max**2)
    return cached


def check(sim, state=None, t=None) -> None:
    """Raise InstabilityError when the state of ``sim`` is unphysical (``state``: a
    ``sim.state_numpy()`` already read; ``t``: the time it was read at, default now)."""
    m = sim.model
    x, v, _ = state if state is not None else sim.state_numpy()
    t = sim.time if t is None else t
    bad = ~(np.isfinite(x).all(1) & np.isfinite(v).all(1))
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise InstabilityError(f"t = {t:.4g} s: ball {i} has a non-finite position or velocity; " + _advice(sim))
    rho = np.hypot(x[:, 0], x[:, 1])
    outer, bound, v_max, lim, ke_max = limits(sim)
    out = rho > bound
    if m.features.endwalls:
        length = m.world_length[m.ball_world]
        out |= (x[:, 2] < -m.radius) | (x[:, 2] > length + m.radius)
    if out.any():
        i = int(np.nonzero(out)[0][0])
        raise InstabilityError(f"t = {t:.4g} s: ball {i} left the mill (at radius {rho[i]:.4g} m, liner radius "
                               f"{outer[i]:.4g} m); " + _advice(sim))
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))
    fast = speed > lim
    if fast.any():
        i = int(np.argmax(speed / lim))
        raise InstabilityError(f"t = {t:.4g} s: ball {i} moves at {speed[i]:.3g} m/s, over {SPEED_FACTOR:g} x the "
                               f"fastest physical speed in this mill ({v_max[m.ball_world[i]]:.3g} m/s); "
                               + _advice(sim))
    ke = np.bincount(m.ball_world, weights=0.5 * m.mass * speed**2, minlength=m.n_worlds)
    if (ke > ke_max).any():
        w = int(np.argmax(ke / ke_max))
        raise InstabilityError(f"t = {t:.4g} s: the kinetic energy of mill {w} grew to {ke[w]:.3g} J, over "
                               f"{ENERGY_FACTOR:g} x the most it can hold ({ke_max[w] / ENERGY_FACTOR:.3g} J); "
                               + _advice(sim))
