"""The contact law: linear spring-dashpot with a Coulomb slider (SPEC §1).

One pure ``wp.func`` serves ball-ball and ball-liner contacts alike (a liner is
a partner of infinite mass: the caller passes m* = m_i).

normal:      F_n = k_n delta + c_n v_app,     c_n = 2 zeta sqrt(m* k_n),
             zeta = -ln e / sqrt(pi^2 + ln^2 e)
tangential:  xi <- R(xi) + v_t dt              (incremental spring; R rotates the
                                                history onto the current tangent
                                                plane and keeps its length)
             F_t = -k_s xi - c_t v_t,         c_t = 2 zeta sqrt(m* k_s)
             |F_t| <= mu F_n: when it slides, F_t is capped at mu F_n and the
             spring is reset to carry the capped force (xi = -F_t / k_s).

Clipping (``clip_normal`` compiles it in; ``clip`` > 0 turns it on for the pair): F_n < 0 (attraction at the end of a damped
contact) is set to 0; when off, restitution of a head-on impact is exactly e.

Energy bookkeeping is exact per step so that the dissipation route to mill power
(SPEC §2) closes: the normal dashpot dissipates (F_n - k_n delta) v_app dt; the
tangential part dissipates the work of F_t on the sliding velocity minus what the
tangential spring stored in the step.
"""


import functools

import warp as wp


ROTATION_EPS = {wp.float32: 2.0**-24, wp.float64: 2.0**-53}
"""The spring's rotation restores its length only where (xi . n)^2 > eps |xi|^2: below, the
projection shortens it by a factor 1 - (xi . n)^2 / (2 |xi|^2) that differs from 1 by less than
the scalar's rounding, and the square root and division of the rescale are skipped (as LAMMPS's
granular history skips its frame update under a tolerance).  What a skipped rescale leaves off
(under half a unit in the last place a step) is booked as tangential dissipation, since the
energy balance takes the spring's energy before and after the step."""


@functools.cache
def make_law(float_t, friction: bool, clip_normal: bool, dim: int = 3):
    """Build the contact law for scalar type ``float_t`` (wp.float32 / wp.float64).

    ``friction`` False compiles out the tangential spring, dashpot and slider.  ``dim`` 2: the
    law's vectors lie in the plane, so it computes on their two components (its arguments
    and ``ContactOut`` stay 3-vectors with z = 0).
    Returns ``(ContactOut, contact_law)``.
    """
    vec3 = wp.types.vector(3, dtype=float_t)
    vec = wp.types.vector(dim, dtype=float_t)
    rotation_eps = float_t(ROTATION_EPS[float_t])

    @wp.struct
    class ContactOut:
        force: vec3
        """Force on the ball from its partner [N]."""
        hist: vec3
        """Updated tangential spring history xi [m]."""
        diss_n: float_t
        """Energy dissipated in the normal direction during this step [J]."""
        diss_t: float_t
        """Energy dissipated tangentially (dashpot and sliding) during this step [J]."""
        energy: float_t
        """Elastic energy stored in the contact after the step [J]."""

    @wp.func
    def law(
        n: vec,
        overlap: float_t,
        v_rel: vec,
        hist: vec,
        m_eff: float_t,
        k_n: float_t,
        k_s: float_t,
        damp_n: float_t,
        damp_t: float_t,
        mu: float_t,
        clip: float_t,
        dt: float_t,
    ):
        """n: unit normal from partner to ball; overlap > 0 [m]; v_rel: ball velocity
        relative to the partner at the contact point [m/s]; hist: xi [m]; damp_n, damp_t:
        2 zeta sqrt(k_n), 2 zeta sqrt(k_s) (``Material``)."""
        zero = float_t(0.0)
        half = float_t(0.5)
        vn = wp.dot(v_rel, n)
        v_app = -vn
        # one square root serves both dashpots: c = 2 zeta sqrt(m* k) = damp sqrt(m*)
        sqrt_m = wp.sqrt(m_eff)
        c_n = damp_n * sqrt_m
        f_n = k_n * overlap + c_n * v_app
        if wp.static(clip_normal):
            if clip > zero:
                f_n = wp.max(f_n, zero)
        diss_n = (f_n - k_n * overlap) * v_app * dt
        energy = half * k_n * overlap * overlap
        force = n * f_n
        hist_out = vec()
        diss_t = zero
        if wp.static(friction):
            v_t = v_rel - n * vn
            # rotate the spring onto the tangent plane, keeping its length (skipped while it is
            # zero); the length is restored only where the projection shortened it by more than
            # the scalar's rounding (ROTATION_EPS): a lasting contact's normal turns little a step
            h_len2 = wp.dot(hist, hist)
            h = hist
            if h_len2 > zero:
                h_n = wp.dot(hist, n)
                h = hist - n * h_n
                if h_n * h_n > rotation_eps * h_len2:
                    h_proj2 = wp.dot(h, h)
                    if h_proj2 > zero:
                        h = h * wp.sqrt(h_len2 / h_proj2)
            h_new = h + v_t * dt
            c_t = damp_t * sqrt_m
            f_t = -k_s * h_new - c_t * v_t
            f_max = zero
            if f_n > zero:
                f_max = mu * f_n
            ft2 = wp.dot(f_t, f_t)
            if ft2 > f_max * f_max:
                ft_len = wp.sqrt(ft2)
                if ft_len > zero:
                    f_t = f_t * (f_max / ft_len)
                if k_s > zero:
                    h_new = f_t * (float_t(-1.0) / k_s)
                else:
                    h_new = vec()
            e_old = half * k_s * h_len2
            e_new = half * k_s * wp.dot(h_new, h_new)
            diss_t = -wp.dot(f_t, v_t) * dt - (e_new - e_old)
            energy = energy + e_new
            hist_out = h_new
            force = force + f_t
        return force, hist_out, diss_n, diss_t, energy

    @wp.func
    def to_law(a: vec3) -> vec:
        if wp.static(dim == 2):
            return vec(a[0], a[1])
        else:
            return a

    @wp.func
    def from_law(a: vec) -> vec3:
        if wp.static(dim == 2):
            return vec3(a[0], a[1], float_t(0.0))
        else:
            return a

    @wp.func
    def contact_law(
        n: vec3,
        overlap: float_t,
        v_rel: vec3,
        hist: vec3,
        m_eff: float_t,
        k_n: float_t,
        k_s: float_t,
        damp_n: float_t,
        damp_t: float_t,
        mu: float_t,
        clip: float_t,
        dt: float_t,
    ) -> ContactOut:
        """``law`` on 3-vectors (see ``law``)."""
        force, h, diss_n, diss_t, energy = law(to_law(n), overlap, to_law(v_rel), to_law(hist), m_eff, k_n, k_s,
                                                damp_n, damp_t, mu, clip, dt)
        out = ContactOut()
        out.force = from_law(force)
        out.hist = from_law(h)
        out.diss_n = diss_n
        out.diss_t = diss_t
        out.energy = energy
        return out

    return ContactOut, contact_law
