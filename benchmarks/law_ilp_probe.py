"""What the contact law costs a pair on one CPU core when pairs come independent of each other,
against the pair pass where each ball's pairs follow one another (a diagnostic for the CPU
headline's pair pass: is it the law's arithmetic or its dependent chain?):

    .venv/bin/python benchmarks/law_ilp_probe.py [PAIRS] [ROUNDS]

The same ``kernels/law.py`` law (float32, friction, 3D) on PAIRS random touching contacts
(normals, overlaps, relative velocities and springs near the tangent plane), in arrays that
stream through the cache:

- ``one``: one pair a thread (Warp's CPU launch loops over threads one after another);
- ``four`` / ``eight``: 4 or 8 consecutive pairs a thread, their laws written one after
  another in the kernel (unrolled with ``wp.static``), so the compiler and the core may
  overlap independent pairs (instruction-level parallelism, or SIMD where it vectorises).

Prints nanoseconds a pair, best of ROUNDS, in one process.  Compare with the pair pass's cost
of the law on the settled headline charge (README: the whole pass 128-131 ns a ball, 58.5
without the law, ~1.5-2 touching pairs a ball).
"""


import sys
import time

import numpy as np
import warp as wp


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    n_pairs = int(argv[0]) if argv else 200_000
    rounds = int(argv[1]) if len(argv) > 1 else 7
    wp.init()
    from warpmill.kernels.law import make_law

    ft = wp.float32
    vec3 = wp.vec3
    _, contact_law = make_law(ft, True, False, 3)
    rng = np.random.default_rng(0)
    n = rng.normal(size=(n_pairs, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = rng.normal(size=(n_pairs, 3)) * 1e-5
    h -= n * np.sum(h * n, axis=1, keepdims=True) * 0.999  # near the tangent plane, as a lasting contact
    v = rng.normal(size=(n_pairs, 3)) * 0.05
    ov = rng.uniform(1e-6, 1e-4, n_pairs)
    arr = {k: wp.array(a.astype(np.float32), dtype=vec3) for k, a in (("n", n), ("h", h), ("v", v))}
    overlap = wp.array(ov.astype(np.float32), dtype=ft)
    f_out = wp.zeros(n_pairs, dtype=vec3)
    h_out = wp.zeros(n_pairs, dtype=vec3)
    # the reference mill's ball-ball constants: k_n 4e5 N/m, k_s 3e5 N/m, e = 0.4, mu = 0.4, 10 mm steel
    k_n, k_s, mu, dt = 4e5, 3e5, 0.4, 5.8e-6
    zeta = -np.log(0.4) / np.sqrt(np.pi**2 + np.log(0.4) ** 2)
    damp_n, damp_t = 2 * zeta * np.sqrt(k_n), 2 * zeta * np.sqrt(k_s)
    m_eff = 0.5 * 7800 * np.pi / 6 * 0.01**3

    def make(width):
        @wp.kernel(module="unique")
        def laws(n_in: wp.array(dtype=vec3), ov: wp.array(dtype=ft), v_in: wp.array(dtype=vec3),
                 h_in: wp.array(dtype=vec3), f_out: wp.array(dtype=vec3), h_out: wp.array(dtype=vec3),
                 m_eff: ft, k_n: ft, k_s: ft, damp_n: ft, damp_t: ft, mu: ft, dt: ft):
            base = wp.tid() * width
            for lane in range(wp.static(width)):
                p = base + lane
                out = contact_law(n_in[p], ov[p], v_in[p], h_in[p], m_eff, k_n, k_s, damp_n, damp_t, mu, ft(0.0), dt)
                f_out[p] = out.force
                h_out[p] = out.hist

        return laws

    consts = [ft(c) for c in (m_eff, k_n, k_s, damp_n, damp_t, mu, dt)]
    kernels = {w: make(w) for w in (1, 4, 8)}
    names = {1: "one", 4: "four", 8: "eight"}
    results = {}
    ref = None
    for w, k in kernels.items():
        inputs = [arr["n"], overlap, arr["v"], arr["h"], f_out, h_out] + consts
        wp.launch(k, dim=n_pairs // w, inputs=inputs)  # compile and warm
        f = f_out.numpy().copy()
        if ref is None:
            ref = f
        assert np.array_equal(f, ref), "the widths must give the same forces"
    for _ in range(rounds):
        for w, k in kernels.items():
            inputs = [arr["n"], overlap, arr["v"], arr["h"], f_out, h_out] + consts
            t0 = time.perf_counter()
            wp.launch(k, dim=n_pairs // w, inputs=inputs)
            wp.synchronize()
            ns = 1e9 * (time.perf_counter() - t0) / n_pairs
            results[w] = min(results.get(w, 1e9), ns)
    print(f"{n_pairs} pairs, best of {rounds}: " + ", ".join(f"{names[w]} {results[w]:.1f} ns a pair" for w in kernels)
          + " (the same forces at every width)")


if __name__ == "__main__":
    main()
