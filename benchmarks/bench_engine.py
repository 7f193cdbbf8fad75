"""Engine speed on a settled, turning charge (see warpmill/bench.py); the same as ``warpmill bench``.

    python benchmarks/bench_engine.py [--device cpu|cuda:0] [--steps N] [--big]
                                      [--groups dims sizes batch precision features] [--out FILE.json]
"""

import sys

from warpmill.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
