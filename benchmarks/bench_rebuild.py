"""What a Verlet-list rebuild costs on one CPU core, the hash grid against the build that tests
every pair of a world, for the study's 2D mills (1 and 12 worlds of each ball size), and what
``neighbor="auto"`` (``warpmill.model.neighbor_build``) picks:

    .venv/bin/python benchmarks/bench_rebuild.py [REPEATS]

Each batch is stepped 3 000 steps from its fill (a settling charge), then rebuilt REPEATS
times per build, the whole ``Simulation.build_neighbors`` timed (host and kernels).

2-core VM, 2026-12-22 (with the rebuild's launches recorded): 30 mm x1 (44 balls) grid 129 us,
every pair 31 us; x12 (528) 202 / 95; 20 mm x1 (98) 133 / 50; x12 (1 176) 319 / 307; 15 mm x1
(175) 148 / 92; x12 (2 100) 500 / 822; 10 mm x1 (394) 196 / 329; x12 (4 728) 992 / 3 780.
So the grid costs ~85 us whatever the mill plus ~180 ns a ball, every pair ~4 ns a pair
(``BUILD_COST_NS``).
"""

from __future__ import annotations

import sys
import time


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    repeats = int(argv[0]) if argv else 300
    from warpmill.engine import Simulation
    from warpmill.model import neighbor_build
    from warpmill.report.study import study_scenes

    for dia in (0.03, 0.02, 0.015, 0.01):
        s = [s for s in study_scenes() if s.domain.dimension == "2d" and s.media.diameter == dia
             and s.liner.profile == "45" and s.mill.speed_percent_critical == 75.0][0]
        for worlds in (1, 12):
            us = {}
            for build in ("grid", "brute"):
                sim = Simulation([s] * worlds, threads=1, neighbor=build)
                sim.step(3000)
                sim.build_neighbors()
                t0 = time.perf_counter()
                for _ in range(repeats):
                    sim.build_neighbors()
                us[build] = 1e6 * (time.perf_counter() - t0) / repeats
                sim.close()
            n = sim.model.n_balls
            print(f"2d {1000 * dia:.0f} mm x{worlds} ({n} balls): grid {us['grid']:.0f} us, every pair "
                  f"{us['brute']:.0f} us; auto: {neighbor_build(sim.model.ball_world, True)}", flush=True)


if __name__ == "__main__":
    main()
