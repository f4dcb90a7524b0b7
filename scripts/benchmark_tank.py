"""Benchmark: the full 864-gait virtual tank run (generation and file write).

Usage: python scripts/benchmark_tank.py [--repeats 3]
Prints the median wall time of ``run_tank`` + ``save`` over the repeats (the first,
untimed warm-up run builds the motor lookup table).
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from finsim import tank


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "tank.npz"
        tank.save(tank.run_tank(seed=0), out)  # warm-up: motor table, imports
        times = []
        for k in range(args.repeats):
            t0 = time.perf_counter()
            tank.save(tank.run_tank(seed=k), out)
            times.append(time.perf_counter() - t0)
    print(f"tank 864 gaits x 5 cycles: median {statistics.median(times):.2f} s over "
          f"{args.repeats} runs (min {min(times):.2f}, max {max(times):.2f})")


if __name__ == "__main__":
    main()
