"""Closed-loop throughput: physics steps per second and real-time factor, per plant and searcher.

    .venv/bin/python scripts/benchmark_closed_loop.py [--targets 10] [--repeats 3]
        [--searchers map,gps] [--plants point-mass,surrogate,blade-element]

One run = ``--targets`` targets x 15 cycles of one searcher at w_t = 0.95 with the
shipped LSTM, one worker, one torch thread; medians over ``--repeats`` runs (same seed).
The throughput includes everything a cycle does (Kalman filter, PID, inverse search,
physics). Also printed: the start-up (``load_default()`` with its warm-up, and each
searcher's construction: the map build or its load from the disk cache), the
same-run reference (plain ``nn.LSTM(6, 100)`` at batch 50, ``bench_reference.py``) and
the load average.
"""

from __future__ import annotations

from bench_reference import load_average, lstm_reference_ms  # noqa: I001  (first: pins thread pools)
import argparse
import sys
import time

import numpy as np



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=10, help="targets per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs per plant (median)")
    ap.add_argument("--searchers", default="map,gps", help="comma-separated searcher names")
    ap.add_argument("--plants", default="point-mass,surrogate,blade-element", help="comma-separated plants")
    args = ap.parse_args(argv)
    from finsim.threads import one_torch_thread

    one_torch_thread()
    from finsim.controllers.inverse import make_searcher
    from finsim import experiment as cl
    from finsim import surrogate

    load0 = load_average()
    t0 = time.perf_counter()
    fm = surrogate.load_default()
    load_s = time.perf_counter() - t0
    ref = lstm_reference_ms()
    rows = ["| plant | searcher | physics steps/s | real-time factor | median search (ms) | max search (ms) |",
            "|---|---|---|---|---|---|"]
    builds = []
    for name in args.searchers.split(","):
        t0 = time.perf_counter()
        s = make_searcher(name, fm)
        builds.append(f"{name} {time.perf_counter() - t0:.2f} s")
        for plant in args.plants.split(","):
            cfg = cl.ClosedLoopConfig(plant=plant, n_targets=args.targets, searchers=(name,), weights=(0.95,))
            runs = [cl.run_closed_loop(cfg, name, 0.95, forward_model=fm, searcher_obj=s)
                    for _ in range(args.repeats)]
            rows.append(f"| {plant} | {name} | {np.median([r.physics_steps_per_s for r in runs]):,.0f} | "
                        f"{np.median([r.real_time_factor for r in runs]):.1f} | "
                        f"{1e3 * np.median([r.median_search_s for r in runs]):.2f} | "
                        f"{1e3 * max(r.max_search_s for r in runs):.2f} |")
    ref2 = lstm_reference_ms()
    print(f"{args.targets} targets x 15 cycles, {args.repeats} runs (medians), one worker; load average "
          f"{load0} before, {load_average()} after")
    print(f"start-up: load_default() with warm-up {load_s:.2f} s; searchers built: {', '.join(builds)}")
    print(f"reference, same run: nn.LSTM(6, 100) at batch 50, one thread: median {ref[0]:.3f} ms "
          f"(p99 {ref[1]:.3f}) before, {ref2[0]:.3f} ms (p99 {ref2[1]:.3f}) after")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
