"""Time integration of translation and rotation.

Symplectic (semi-implicit) Euler, first order, symplectic for the conservative
part: v += F/m dt, x += v dt, omega += T/I dt.  Its stored velocity lags the
positions by half a step, and the dashpots see that lagged velocity.

"verlet": velocity Verlet (the same kick-drift update of positions, second
order for conservative forces) with the velocity-dependent contact forces
evaluated at the predicted on-step velocity v_n = v_{n-1/2} + a_{n-1} dt/2 (and
likewise for spins), which removes the half-step lag of the dashpots.  Spheres need no orientation: spin
enters only through contact-point velocities.  In 2D the z translation and the
x/y spins are held at zero (planar discs, I = m r^2 / 2).  In a slab the z
coordinate is wrapped into [0, T).
"""


import functools

import warp as wp

from .features import Features


@functools.cache
def make_integrator(feat: Features):
    float_t = feat.float_t
    vec3 = feat.vec3

    @wp.func
    def integrate(
        x: vec3, v: vec3, w: vec3, force: vec3, torque: vec3, inv_m: float_t, inv_i: float_t, dt: float_t,
        period: float_t,
    ):
        """Returns (x_new, v_new, w_new)."""
        zero = float_t(0.0)
        v_new = v + force * (inv_m * dt)
        w_new = w + torque * (inv_i * dt)
        if wp.static(feat.dim == 2):
            v_new = vec3(v_new[0], v_new[1], zero)
            w_new = vec3(zero, zero, w_new[2])
        x_new = x + v_new * dt
        if wp.static(feat.periodic):
            z = x_new[2] - period * wp.floor(x_new[2] / period)
            x_new = vec3(x_new[0], x_new[1], z)
        return x_new, v_new, w_new

    @wp.func
    def predict(v: vec3, f_prev: vec3, inv: float_t, dt: float_t) -> vec3:
        """On-step velocity for the contact law (verlet); the stored velocity otherwise."""
        if wp.static(feat.integrator == "verlet"):
            return v + f_prev * (inv * float_t(0.5) * dt)
        return v

    return integrate, predict
