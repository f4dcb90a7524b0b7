"""Latency of each inverse searcher per call, with the shipped LSTM on one core.

Usage::

    python scripts/benchmark_inverse.py [--model lstm|dnn|analytic|PATH] [--per-set 20]
                                        [--repeats 3] [--searchers mc,hjps,gps,map,...]
                                        [--requests paper,signed] [--sweeps 3]

Requests, two kinds (``--requests``):

* ``paper``: the first ``--per-set`` requests of each of the 10 synthetic data sets of
  ``finsim synthetic`` (seed 0), 0.2..1.2 N;
* ``signed``: closed-loop-like requests, the same step law over -1.2..1.2 N
  (``synthetic.synthetic_requests(..., lo_n=-1.2)``), so a chain reverses the thrust
  often (about one request in five), as the PID's braking cycles do; each reversal
  asks for the pitch flip (``finsim.controllers.inverse.base.choose_start``).

Each for w_t in {0.9, 0.95, 1.0}, each searcher chaining its own answers as the next
current gait (as onboard), with its thrust memo (``Searcher.memo``, batch-invariant
models) emptied at the start of each chain and restored before each repeat of a call, so
a repeat finds only what the chain's earlier calls memoised.

Timing. Every call is timed ``--repeats`` times in a row on the same inputs
(deterministic: same rng seed), and the whole sequence of calls is run ``--sweeps`` times
(default 3); a call's time is the minimum over all its repeats in all sweeps (as
``timeit`` takes the minimum: other processes only ever add time). Why sweeps: this
machine (a shared VM) has slow stretches of tens of milliseconds, 30-50 % slower, at
random; the repeats of one call, a few milliseconds apart, fall in the same stretch, so
the worst of 600 calls timed that way measures the machine's worst stretch rather than
the call. Sweeps seconds apart decorrelate them: in three sweeps of the map searcher's
600 signed calls the ten slowest calls of each sweep had at most 3 in common with the
ten slowest of another. The table gives the median, p99 and worst over calls of those
per-call times, the same of the first sweep alone (its repeats only: the old, in-sequence
reading), the mean / max forward calls and evaluated gaits per search (the load-independent
cost) and the searcher's construction time (the map build, or its load from the disk
cache). The answers of every sweep must be the first sweep's (a determinism check; a
difference is reported). One torch thread. Reference in the same run: plain
``nn.LSTM(6, 100)`` at batch 50 (``bench_reference.py``); the load average is printed
before and after.
"""

from __future__ import annotations

from bench_reference import load_average, lstm_reference_ms, stats_ms  # noqa: I001  (first: pins thread pools)
import argparse
import time

import numpy as np

from finsim.experiment import synthetic
from finsim.progress import progress
from finsim.surrogate import resolve_forward_model
from finsim.threads import one_torch_thread

RANGES = {"paper": (synthetic.REQUEST_MIN_N, synthetic.REQUEST_MAX_N), "signed": (-1.2, 1.2)}


def main(argv=None) -> int:
    from finsim.controllers.inverse import SEARCHERS, make_searcher

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="lstm", help="lstm | dnn | analytic | checkpoint PATH")
    p.add_argument("--per-set", type=int, default=20, help="requests per data set")
    p.add_argument("--repeats", type=int, default=5, help="timings per call (minimum taken)")
    p.add_argument("--searchers", default=",".join(SEARCHERS), help="comma-separated names")
    p.add_argument("--requests", default="paper,signed", help="comma-separated: paper, signed")
    p.add_argument("--sweeps", type=int, default=3,
                   help="runs of the whole call sequence (a call's time: its minimum over all)")
    args = p.parse_args(argv)
    if args.sweeps < 1 or args.repeats < 1:
        p.error(f"--sweeps = {args.sweeps}, --repeats = {args.repeats}: each must be >= 1")
    one_torch_thread()
    load0 = load_average()
    model = resolve_forward_model(args.model, "--model")
    ref = lstm_reference_ms()
    names = [n.strip() for n in args.searchers.split(",") if n.strip()]
    kinds = [k.strip() for k in args.requests.split(",") if k.strip()]
    lines = ["| requests | searcher | median ms | p99 ms | worst ms | median ms, first sweep | "
             "p99 ms, first sweep | worst ms, first sweep | mean calls | max calls | max gaits | reversals | build s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    bar = progress(total=len(names) * len(kinds) * 3 * 10 * args.per_set * args.sweeps, desc="benchmark", unit="call")
    for kind in kinds:
        lo, hi = RANGES[kind]
        sets = [(dt, synthetic.synthetic_requests(dt, args.per_set, np.random.default_rng([0, k]), lo, hi))
                for k, dt in enumerate(synthetic.DT_MAX_N)]
        for name in names:
            t0 = time.perf_counter()
            s = make_searcher(name, model)
            build_s = time.perf_counter() - t0
            sweeps, answers = [], None
            for _ in range(args.sweeps):
                times, calls, evals, gaits, n_rev = [], [], [], [], 0
                for wt in synthetic.THRUST_WEIGHTS:
                    for k, (_, reqs) in enumerate(sets):
                        cur = synthetic.INITIAL_GAIT.copy()
                        if getattr(s, "memo", None) is not None:
                            s.memo.clear()  # a chain is a new mission: nothing memoised yet
                        for i, target in enumerate(reqs):
                            n_rev += int(np.sign(target) != np.sign(cur[1]))
                            ts = []
                            # every repeat starts from the memo the chain had before this call
                            # (else repeats 2.. would find every gait memoised)
                            memo0 = None if getattr(s, "memo", None) is None else dict(s.memo)
                            for _ in range(args.repeats):
                                rng = np.random.default_rng([k, i])
                                if memo0 is not None:
                                    s.memo.clear()
                                    s.memo.update(memo0)
                                t1 = time.perf_counter()
                                r = s.search(float(target), cur, wt, 1 - wt, rng=rng)
                                ts.append(time.perf_counter() - t1)
                            times.append(1e3 * min(ts))
                            calls.append(r.n_calls)
                            evals.append(r.n_evals)
                            gaits.append(r.gait.tobytes())
                            cur = r.gait
                            bar.update(1)
                if answers is None:
                    answers = gaits
                elif gaits != answers:
                    print(f"warning: {name} on {kind} requests answered differently in a later sweep "
                          f"({sum(a != b for a, b in zip(answers, gaits))} of {len(gaits)} calls): not deterministic")
                sweeps.append(times)
            first = stats_ms(sweeps[0])
            med, p99, worst = stats_ms(list(np.min(np.array(sweeps), axis=0)))
            lines.append(f"| {kind} | {name} | {med:.3f} | {p99:.3f} | {worst:.3f} | {first[0]:.3f} | {first[1]:.3f} | "
                         f"{first[2]:.3f} | {np.mean(calls):.2f} | {np.max(calls)} | {np.max(evals)} | {n_rev} | "
                         f"{build_s:.2f} |")
    bar.close()
    ref2 = lstm_reference_ms()
    print(f"model: {args.model}; {len(times)} calls per searcher and request kind; {args.sweeps} sweeps of "
          f"{args.repeats} repeats each (minimum); load average {load0} before, {load_average()} after")
    print(f"reference, same run: nn.LSTM(6, 100) at batch 50, one thread: median {ref[0]:.3f} ms "
          f"(p99 {ref[1]:.3f}) before, {ref2[0]:.3f} ms (p99 {ref2[1]:.3f}) after")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
