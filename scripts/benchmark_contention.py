"""The closed loop alone and beside CPU-bound competitors: how much slower under load.

    .venv/bin/python scripts/benchmark_contention.py [--competitors 2] [--targets 5]
        [--repeats 3] [--searcher map] [--plant surrogate]

One run = ``--targets`` targets x 15 cycles of ``--searcher`` at w_t = 0.95 with the
shipped LSTM, one worker, in this process. The runs alternate: alone, then with
``--competitors`` processes running ``python -c "while True: pass"`` (started before
the run, ended by their pid after it), ``--repeats`` pairs; the slowdown is the ratio of
the median wall times (with / alone), beside the same ratio for the reference (plain
``nn.LSTM(6, 100)`` at batch 50, one thread: what any one-thread job would suffer). A
closed loop whose thread pools spin or oversubscribe would slow down far more than the
reference; issue 13 asks for at most 2.5x with two competitors on two cores.
"""

from __future__ import annotations

from bench_reference import load_average, lstm_reference_ms  # noqa: I001  (first: pins thread pools)
import argparse
import subprocess
import sys
import time

import numpy as np


SPIN = "while True: pass"


def start_competitors(n: int) -> list[subprocess.Popen]:
    procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(n)]
    time.sleep(0.5)  # let them reach their loops
    return procs


def stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:  # only the processes this script started, by their pid
        p.terminate()
    for p in procs:
        p.wait(timeout=10)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--competitors", type=int, default=2, help="CPU-bound competitor processes")
    ap.add_argument("--targets", type=int, default=5, help="targets per run")
    ap.add_argument("--repeats", type=int, default=3, help="pairs of runs (alone, loaded)")
    ap.add_argument("--searcher", default="map")
    ap.add_argument("--plant", default="surrogate")
    args = ap.parse_args(argv)
    from finsim.threads import one_torch_thread

    one_torch_thread()
    from finsim.controllers.inverse import make_searcher
    from finsim import experiment as cl
    from finsim import surrogate

    fm = surrogate.load_default()
    s = make_searcher(args.searcher, fm)
    cfg = cl.ClosedLoopConfig(plant=args.plant, n_targets=args.targets, searchers=(args.searcher,),
                              weights=(0.95,))
    cl.run_closed_loop(cfg, args.searcher, 0.95, forward_model=fm, searcher_obj=s)  # warm
    load0 = load_average()
    wall = {"alone": [], "loaded": []}
    ref = {"alone": [], "loaded": []}
    search = {"alone": [], "loaded": []}
    for _ in range(args.repeats):
        for mode in ("alone", "loaded"):
            procs = start_competitors(args.competitors) if mode == "loaded" else []
            try:
                ref[mode].append(lstm_reference_ms(100)[0])
                t0 = time.perf_counter()
                r = cl.run_closed_loop(cfg, args.searcher, 0.95, forward_model=fm, searcher_obj=s)
                wall[mode].append(time.perf_counter() - t0)
                search[mode].append(1e3 * r.median_search_s)
            finally:
                stop(procs)
    a, b = np.median(wall["alone"]), np.median(wall["loaded"])
    ra, rb = np.median(ref["alone"]), np.median(ref["loaded"])
    print(f"closed loop {args.plant}/{args.searcher}, {args.targets} targets x 15 cycles, one worker; "
          f"{args.competitors} competitors; {args.repeats} pairs (medians); load average {load0} before, "
          f"{load_average()} after")
    print("| | wall s (closed loop) | median search ms | reference ms (nn.LSTM batch 50) |")
    print("|---|---|---|---|")
    print(f"| alone | {a:.2f} | {np.median(search['alone']):.2f} | {ra:.3f} |")
    print(f"| beside {args.competitors} competitors | {b:.2f} | {np.median(search['loaded']):.2f} | {rb:.3f} |")
    print(f"| slowdown | {b / a:.2f}x | {np.median(search['loaded']) / np.median(search['alone']):.2f}x | "
          f"{rb / ra:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
