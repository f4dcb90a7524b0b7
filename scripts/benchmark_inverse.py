"""Latency of each inverse searcher per call, with the shipped LSTM on one core.

Usage::

    python scripts/benchmark_inverse.py [--model lstm|dnn|analytic|PATH] [--per-set 20]
                                        [--repeats 3] [--searchers mc,hjps,gps,map,...]

Requests: the first ``--per-set`` requests of each of the 10 synthetic data sets of
``finsim synthetic`` (seed 0), for w_t in {0.9, 0.95, 1.0}, each searcher chaining its
own answers as the next current gait (as onboard). Every call is timed ``--repeats``
times on the same inputs (deterministic: same rng seed) and the call's time is the
minimum of its repeats (as ``timeit`` does: the machine is shared, and other processes
only ever add time); the table gives the median and the worst over calls of those
per-call times, and the mean / max forward calls and evaluated gaits per search (the
load-independent cost). One torch thread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from finsim.experiment import synthetic
from finsim.progress import progress
from finsim.surrogate import resolve_forward_model
from finsim.threads import one_torch_thread


def main(argv=None) -> int:
    from finsim.controllers.inverse import SEARCHERS, make_searcher

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="lstm", help="lstm | dnn | analytic | checkpoint PATH")
    p.add_argument("--per-set", type=int, default=20, help="requests per data set")
    p.add_argument("--repeats", type=int, default=5, help="timings per call (minimum taken)")
    p.add_argument("--searchers", default=",".join(SEARCHERS), help="comma-separated names")
    args = p.parse_args(argv)
    if args.model != "analytic":
        one_torch_thread()
    model = resolve_forward_model(args.model, "--model")
    sets = synthetic.datasets(0, args.per_set)
    names = [n.strip() for n in args.searchers.split(",") if n.strip()]
    lines = ["| searcher | median ms per call | worst ms per call | mean calls | max calls | max gaits | build s |",
             "|---|---|---|---|---|---|---|"]
    bar = progress(total=len(names) * 3 * len(sets) * args.per_set, desc="benchmark", unit="call")
    for name in names:
        t0 = time.perf_counter()
        s = make_searcher(name, model)
        build_s = time.perf_counter() - t0
        times, calls, evals = [], [], []
        for wt in synthetic.THRUST_WEIGHTS:
            for k, (_, reqs) in enumerate(sets):
                cur = synthetic.INITIAL_GAIT.copy()
                for i, target in enumerate(reqs):
                    ts = []
                    for _ in range(args.repeats):
                        rng = np.random.default_rng([k, i])
                        t1 = time.perf_counter()
                        r = s.search(float(target), cur, wt, 1 - wt, rng=rng)
                        ts.append(time.perf_counter() - t1)
                    times.append(1e3 * min(ts))
                    calls.append(r.n_calls)
                    evals.append(r.n_evals)
                    cur = r.gait
                    bar.update(1)
        lines.append(f"| {name} | {np.median(times):.2f} | {np.max(times):.2f} | "
                     f"{np.mean(calls):.1f} | {np.max(calls)} | {np.max(evals)} | {build_s:.2f} |")
    bar.close()
    print(f"model: {args.model}; {len(times)} calls per searcher; {args.repeats} repeats each")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
