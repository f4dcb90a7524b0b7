"""Record the ``map`` searcher's answers on fixed requests, for the parity test.

Usage::

    python scripts/record_map_reference.py [--out tests/data/map_reference.npz]

Requests: the chains of ``scripts/benchmark_inverse.py`` (``paper`` and ``signed``,
the first 20 requests of each of the 10 synthetic data sets, w_t in {0.9, 0.95, 1.0},
each chain's current gait the previous answer), 1200 searches with the shipped LSTM.
Stored per request: the target (N), the current gait ``(4,)``, ``w_t``, and the answer:
gait ``(4,)``, thrust (N), loss, ``L_t`` (N), ``L_k``, start loss, evaluated gaits and
forward calls. ``tests/test_inverse_map_parity.py`` replays the requests and compares.
Run it with the code whose answers are the reference (e.g. before a speed-up).

``--replay`` keeps the requests of an existing file (its targets, current gaits and
weights) and records the current code's answers to them: for a deliberate change of the
answers (the tie rule of the warm starts, issue 13: 8 of the 1200 answers changed), so
that the requests the other 1192 answers belong to stay the same.
"""

from __future__ import annotations

import argparse

import numpy as np

import finsim  # noqa: F401  (first: pins the native thread pools)
from finsim.experiment import synthetic
from finsim.threads import one_torch_thread

RANGES = {"paper": (synthetic.REQUEST_MIN_N, synthetic.REQUEST_MAX_N), "signed": (-1.2, 1.2)}


def requests(searcher, per_set: int = 20):
    """Yield ``(target_n, current_gait (4,), w_t, result)`` along the benchmark's chains."""
    for lo, hi in RANGES.values():
        sets = [synthetic.synthetic_requests(dt, per_set, np.random.default_rng([0, k]), lo, hi)
                for k, dt in enumerate(synthetic.DT_MAX_N)]
        for wt in synthetic.THRUST_WEIGHTS:
            for reqs in sets:
                cur = synthetic.INITIAL_GAIT.copy()
                for target in reqs:
                    r = searcher.search(float(target), cur, wt, 1 - wt)
                    yield float(target), cur.copy(), float(wt), r
                    cur = r.gait


def main(argv=None) -> int:
    from finsim.controllers.inverse import make_searcher
    from finsim.surrogate import resolve_forward_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="tests/data/map_reference.npz")
    ap.add_argument("--replay", action="store_true",
                    help="keep the requests already in --out, record the answers to them")
    args = ap.parse_args(argv)
    one_torch_thread()
    s = make_searcher("map", resolve_forward_model("lstm", "--model"))
    if args.replay:
        s.memo = None  # as the original recording: no thrust memo (its n_calls are without it)
        try:
            with np.load(args.out) as old:
                reqs = list(zip(old["target_n"].tolist(), old["current"], old["w_t"].tolist()))
        except (OSError, KeyError, ValueError) as exc:
            ap.error(f"--replay: cannot read the requests (target_n, current, w_t) of {args.out}: {exc}")
        rows = [(t, c.copy(), w, s.search(t, c, w, 1 - w)) for t, c, w in reqs]
    else:
        rows = list(requests(s))
    np.savez_compressed(
        args.out,
        target_n=np.array([r[0] for r in rows]), current=np.array([r[1] for r in rows]),
        w_t=np.array([r[2] for r in rows]), gait=np.array([r[3].gait for r in rows]),
        thrust_n=np.array([r[3].thrust_n for r in rows]), loss=np.array([r[3].loss for r in rows]),
        thrust_loss_n=np.array([r[3].thrust_loss_n for r in rows]),
        kinematic_loss=np.array([r[3].kinematic_loss for r in rows]),
        start_loss=np.array([r[3].start_loss for r in rows]),
        n_evals=np.array([r[3].n_evals for r in rows]), n_calls=np.array([r[3].n_calls for r in rows]))
    print(f"wrote {args.out}: {len(rows)} requests")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
