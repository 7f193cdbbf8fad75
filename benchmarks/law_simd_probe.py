"""The contact law of kernels/law.py (3D, float32, friction, no clip) written branch-free over 8
pairs at a time in a native C++ loop that clang vectorises, against the Warp law one pair a thread
(a diagnostic for the CPU pair pass, one core):

    .venv/bin/python benchmarks/law_simd_probe.py [PAIRS]

Random touching contacts (springs near the tangent plane, one in 7 new); each writes the force,
the spring and the three energies; prints ns a pair of each and whether all agree bit for bit.
2-core VM, 2026-12-25, while the CI ran on the other core, 100 000 pairs: one 22.78 ns a pair,
native8 6.61, bit-equal in forces, springs and energies (the same IEEE operations in the same
order; selects replace the branches).  The same native loop with clang's vectoriser off
(``#pragma clang loop vectorize(disable) interleave(disable)``): 23.51 against 22.26, so the
gain is the 8-wide SIMD, not the branches' removal.  (``law_ilp_probe.py``: the Warp law
unrolled over 4 or 8 pairs is not vectorised and gains nothing.)  Inside the pair pass the law
is ~15 % of the pass on the study's calm 2d 10 mm bed (README, Speed), so the engine would gain
far less than this ratio."""
import sys, time
import numpy as np
import warp as wp
wp.init()
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent.parent))
from warpmill.kernels.law import make_law, ROTATION_EPS

W = 8
SNIP = r"""
    const int W = 8;
    float nx[W], ny[W], nz[W], o[W], vx[W], vy[W], vz[W], hx[W], hy[W], hz[W];
    float fx[W], fy[W], fz[W], gx[W], gy[W], gz[W], dn[W], dtt[W], en[W];
    int base = tid * W;
    for (int l = 0; l < W; ++l) {
        wp::vec3 a = n_in[base + l]; nx[l] = a[0]; ny[l] = a[1]; nz[l] = a[2];
        wp::vec3 b = v_in[base + l]; vx[l] = b[0]; vy[l] = b[1]; vz[l] = b[2];
        wp::vec3 c = h_in[base + l]; hx[l] = c[0]; hy[l] = c[1]; hz[l] = c[2];
        o[l] = ov[base + l];
    }
    const float sqrt_m = sqrtf(m_eff);
    const float c_n = damp_n * sqrt_m, c_t = damp_t * sqrt_m, eps = rot_eps, inv_ks = -1.0f / k_s;
    #pragma clang loop vectorize(enable)
    for (int l = 0; l < W; ++l) {
        float vn = vx[l] * nx[l] + vy[l] * ny[l] + vz[l] * nz[l];
        float v_app = -vn;
        float f_n = k_n * o[l] + c_n * v_app;
        dn[l] = (f_n - k_n * o[l]) * v_app * dt;
        float energy = 0.5f * k_n * o[l] * o[l];
        float tx = vx[l] - nx[l] * vn, ty = vy[l] - ny[l] * vn, tz = vz[l] - nz[l] * vn;
        float hl2 = hx[l] * hx[l] + hy[l] * hy[l] + hz[l] * hz[l];
        float hn = hx[l] * nx[l] + hy[l] * ny[l] + hz[l] * nz[l];
        float px = hx[l] - nx[l] * hn, py = hy[l] - ny[l] * hn, pz = hz[l] - nz[l] * hn;
        float pp = px * px + py * py + pz * pz;
        bool resc = (hn * hn > eps * hl2) && (pp > 0.0f);
        float s = resc ? sqrtf(hl2 / (resc ? pp : 1.0f)) : 1.0f;
        px *= s; py *= s; pz *= s;
        float nhx = px + tx * dt, nhy = py + ty * dt, nhz = pz + tz * dt;
        float ftx = -k_s * nhx - c_t * tx, fty = -k_s * nhy - c_t * ty, ftz = -k_s * nhz - c_t * tz;
        float f_max = f_n > 0.0f ? mu * f_n : 0.0f;
        float ft2 = ftx * ftx + fty * fty + ftz * ftz;
        bool slide = ft2 > f_max * f_max;
        float sc = slide ? f_max / sqrtf(slide ? ft2 : 1.0f) : 1.0f;
        ftx *= sc; fty *= sc; ftz *= sc;
        nhx = slide ? ftx * inv_ks : nhx; nhy = slide ? fty * inv_ks : nhy; nhz = slide ? ftz * inv_ks : nhz;
        float e_old = 0.5f * k_s * hl2, e_new = 0.5f * k_s * (nhx * nhx + nhy * nhy + nhz * nhz);
        dtt[l] = -(ftx * tx + fty * ty + ftz * tz) * dt - (e_new - e_old);
        en[l] = energy + e_new;
        fx[l] = nx[l] * f_n + ftx; fy[l] = ny[l] * f_n + fty; fz[l] = nz[l] * f_n + ftz;
        gx[l] = nhx; gy[l] = nhy; gz[l] = nhz;
    }
    for (int l = 0; l < W; ++l) {
        f_out[base + l] = wp::vec3(fx[l], fy[l], fz[l]);
        h_out[base + l] = wp::vec3(gx[l], gy[l], gz[l]);
        e_out[base + l] = wp::vec3(dn[l], dtt[l], en[l]);
    }
"""

@wp.func_native(SNIP)
def law8(n_in: wp.array(dtype=wp.vec3), ov: wp.array(dtype=float), v_in: wp.array(dtype=wp.vec3),
         h_in: wp.array(dtype=wp.vec3), f_out: wp.array(dtype=wp.vec3), h_out: wp.array(dtype=wp.vec3), e_out: wp.array(dtype=wp.vec3),
         m_eff: float, k_n: float, k_s: float, damp_n: float, damp_t: float, mu: float, dt: float, rot_eps: float,
         tid: int): ...

@wp.kernel
def native8(n_in: wp.array(dtype=wp.vec3), ov: wp.array(dtype=float), v_in: wp.array(dtype=wp.vec3),
            h_in: wp.array(dtype=wp.vec3), f_out: wp.array(dtype=wp.vec3), h_out: wp.array(dtype=wp.vec3), e_out: wp.array(dtype=wp.vec3),
            m_eff: float, k_n: float, k_s: float, damp_n: float, damp_t: float, mu: float, dt: float, rot_eps: float):
    law8(n_in, ov, v_in, h_in, f_out, h_out, e_out, m_eff, k_n, k_s, damp_n, damp_t, mu, dt, rot_eps, wp.tid())

_, contact_law = make_law(wp.float32, True, False, 3)

@wp.kernel
def one(n_in: wp.array(dtype=wp.vec3), ov: wp.array(dtype=float), v_in: wp.array(dtype=wp.vec3),
        h_in: wp.array(dtype=wp.vec3), f_out: wp.array(dtype=wp.vec3), h_out: wp.array(dtype=wp.vec3), e_out: wp.array(dtype=wp.vec3),
        m_eff: float, k_n: float, k_s: float, damp_n: float, damp_t: float, mu: float, dt: float, rot_eps: float):
    p = wp.tid()
    out = contact_law(n_in[p], ov[p], v_in[p], h_in[p], m_eff, k_n, k_s, damp_n, damp_t, mu, 0.0, dt)
    f_out[p] = out.force
    h_out[p] = out.hist
    e_out[p] = wp.vec3(out.diss_n, out.diss_t, out.energy)

n_pairs = int(sys.argv[1]) if len(sys.argv) > 1 else 200_000
rng = np.random.default_rng(0)
n = rng.normal(size=(n_pairs, 3)); n /= np.linalg.norm(n, axis=1, keepdims=True)
h = rng.normal(size=(n_pairs, 3)) * 1e-5; h -= n * np.sum(h * n, axis=1, keepdims=True) * 0.999
h[::7] = 0.0  # new contacts
v = rng.normal(size=(n_pairs, 3)) * 0.05
ov_np = rng.uniform(1e-6, 1e-4, n_pairs)
A = {k: wp.array(a.astype(np.float32), dtype=wp.vec3) for k, a in (("n", n), ("h", h), ("v", v))}
ov = wp.array(ov_np.astype(np.float32), dtype=float)
k_n, k_s, mu, dt = 4e5, 3e5, 0.4, 5.8e-6
zeta = -np.log(0.4) / np.sqrt(np.pi**2 + np.log(0.4) ** 2)
consts = [0.5 * 7800 * np.pi / 6 * 0.01**3, k_n, k_s, 2 * zeta * np.sqrt(k_n), 2 * zeta * np.sqrt(k_s), mu, dt, ROTATION_EPS[wp.float32]]
outs = {}
for name, k, dim in (("one", one, n_pairs), ("native8", native8, n_pairs // W)):
    f = wp.zeros(n_pairs, dtype=wp.vec3); g = wp.zeros(n_pairs, dtype=wp.vec3); e = wp.zeros(n_pairs, dtype=wp.vec3)
    ins = [A["n"], ov, A["v"], A["h"], f, g, e] + consts
    wp.launch(k, dim=dim, inputs=ins)
    best = 1e9
    for _ in range(9):
        t0 = time.perf_counter(); wp.launch(k, dim=dim, inputs=ins); wp.synchronize(); best = min(best, time.perf_counter() - t0)
    outs[name] = (f.numpy(), g.numpy(), e.numpy())
    print(f"{name}: {1e9 * best / n_pairs:.2f} ns a pair")
fa, ga, ea = outs["one"]; fb, gb, eb = outs["native8"]
print("max rel force diff", float(np.abs(fa - fb).max() / np.abs(fa).max()), "hist", float(np.abs(ga - gb).max() / np.abs(ga).max()),
      "bit-equal force, spring, energies", bool(np.array_equal(fa, fb)), bool(np.array_equal(ga, gb)),
      bool(np.array_equal(ea, eb)))
