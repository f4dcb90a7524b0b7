"""Closed-loop throughput: physics steps per second and real-time factor, per plant.

    .venv/bin/python scripts/benchmark_closed_loop.py [--targets 10] [--repeats 3]

One run = ``--targets`` targets x 15 cycles of the GPS searcher at w_t = 0.95 with the
shipped LSTM, one torch thread; medians over ``--repeats`` runs (same seed). The
throughput includes everything a cycle does (Kalman filter, PID, inverse search, physics).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=10, help="targets per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs per plant (median)")
    args = ap.parse_args()
    from finsim.threads import one_torch_thread

    one_torch_thread()
    from finsim import experiment as cl
    from finsim import surrogate

    fm = surrogate.load_default()
    print("| plant | physics steps/s | real-time factor | median search (ms) | max search (ms) |")
    print("|---|---|---|---|---|")
    for plant in ("point-mass", "surrogate", "blade-element"):
        cfg = cl.ClosedLoopConfig(plant=plant, n_targets=args.targets, searchers=("gps",), weights=(0.95,))
        runs = [cl.run_closed_loop(cfg, "gps", 0.95, forward_model=fm) for _ in range(args.repeats)]
        print(f"| {plant} | {np.median([r.physics_steps_per_s for r in runs]):,.0f} | "
              f"{np.median([r.real_time_factor for r in runs]):.1f} | "
              f"{1e3 * np.median([r.median_search_s for r in runs]):.2f} | "
              f"{1e3 * max(r.max_search_s for r in runs):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
