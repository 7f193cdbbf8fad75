"""What a sample of a run needs from the device, summed there (``Simulation.sample_sums``).

A run samples the mill every ``time.sample_interval``: the liner's torque impulse and the
energy dissipated since the last sample, the charge's kinetic, potential and elastic energy,
its centre of mass, and the guards' tests of each ball (``warpmill/guards.py``).  Read ball by
ball, that is the whole state copied to the host and a dozen numpy passes over it, every
sample; here one launch sums it per chunk of balls and the host copies a few numbers per
chunk.  The chunks are runs of ``CHUNK`` balls of one world (a world's balls are stored
together); each thread adds its chunk in ball order in float64, and the host adds a world's
chunks in order, so the sums do not depend on the device or the number of threads.
"""


import functools

import warp as wp

from .features import Features
from .types import make_types

CHUNK = 256
"""Balls a thread sums (a chunk never spans two worlds)."""

SUMS = ("torque_impulse", "diss_n", "diss_t", "kinetic", "kinetic_translational", "potential", "elastic",
        "moment_x", "moment_y", "moment_z", "unphysical")
"""The columns of the kernel's output: the accumulators since the last sample (torque impulse
[N m s], normal and tangential dissipation [J]; set back to zero), the kinetic energy [J] (and
its translational part, which the energy guard bounds), the potential energy relative to y = 0
[J], the elastic energy [J], the mass moments m x [kg m], and the number of balls that fail a
guard's test (a non-finite position or velocity, outside the mill, too fast)."""


@functools.cache
def make_sample_kernel(feat: Features):
    T = make_types(feat)
    n_sums = len(SUMS)

    @wp.func
    def finite(a: wp.vec3d) -> bool:
        return wp.isfinite(a[0]) and wp.isfinite(a[1]) and wp.isfinite(a[2])

    @wp.kernel(module="unique")
    def sample_sums(
        chunk_start: wp.array(dtype=int),
        model: T.Model,
        s: T.State,
        acc: T.Accumulators,
        g: wp.vec3d,
        mass: wp.array(dtype=wp.float64),
        inertia: wp.array(dtype=wp.float64),
        bound: wp.array(dtype=wp.float64),
        speed_limit: wp.array(dtype=wp.float64),
        endwalls: int,
        out: wp.array2d(dtype=wp.float64),
    ):
        c = wp.tid()
        zero = wp.float64(0.0)
        half = wp.float64(0.5)
        imp = zero
        dn = zero
        dtn = zero
        ke = zero
        ke_t = zero
        pe = zero
        el = zero
        mx = zero
        my = zero
        mz = zero
        bad = int(0)
        for i in range(chunk_start[c], chunk_start[c + 1]):
            imp += acc.torque[i]
            dn += acc.diss_n[i]
            dtn += acc.diss_t[i]
            acc.torque[i] = zero
            acc.diss_n[i] = zero
            acc.diss_t[i] = zero
            xi = s.x[i]
            vi = s.v[i]
            wi = s.w[i]
            x = wp.vec3d(wp.float64(xi[0]), wp.float64(xi[1]), wp.float64(xi[2]))
            v = wp.vec3d(wp.float64(vi[0]), wp.float64(vi[1]), wp.float64(vi[2]))
            w = wp.vec3d(wp.float64(wi[0]), wp.float64(wi[1]), wp.float64(wi[2]))
            m = mass[i]
            vv = wp.dot(v, v)
            kt = half * m * vv
            ke_t += kt
            ke += kt + half * inertia[i] * wp.dot(w, w)
            pe -= m * wp.dot(x, g)
            el += wp.float64(acc.elastic[i])
            mx += m * x[0]
            my += m * x[1]
            mz += m * x[2]
            fail = not (finite(x) and finite(v))
            if wp.sqrt(x[0] * x[0] + x[1] * x[1]) > bound[i] or wp.sqrt(vv) > speed_limit[i]:
                fail = True
            if endwalls != 0:
                r = wp.float64(model.radius[i])
                length = wp.float64(model.world_length[model.ball_world[i]])
                if x[2] < -r or x[2] > length + r:
                    fail = True
            if fail:
                bad += 1
        out[c, 0] = imp
        out[c, 1] = dn
        out[c, 2] = dtn
        out[c, 3] = ke
        out[c, 4] = ke_t
        out[c, 5] = pe
        out[c, 6] = el
        out[c, 7] = mx
        out[c, 8] = my
        out[c, 9] = mz
        out[c, n_sums - 1] = wp.float64(bad)

    return sample_sums
