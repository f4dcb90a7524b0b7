"""GPS with the speculative poll against GPS without it: the same gaits, fewer calls.

The speculative poll (``finsim.controllers.inverse.pattern``) evaluates the refined-mesh poll
together with Algorithm 2's first steps and forgets it when Algorithm 2 moves, so the
search is the same as without it for a forward model whose value for a gait does not
depend on its batch. Both paths run here on the same chained requests (signed, with
reversals) and must give identical gaits, losses and evaluation counts.
"""

from __future__ import annotations

import numpy as np
import pytest

from finsim.controllers.inverse import make_searcher
from finsim.experiment import synthetic
from test_inverse import SurfaceModel


def _chain(searcher, requests, w_t):
    cur, out = synthetic.INITIAL_GAIT.copy(), []
    for t in requests:
        r = searcher.search(float(t), cur, w_t, 1 - w_t)
        out.append(r)
        cur = r.gait
    return out


@pytest.mark.parametrize("w_t", [0.9, 0.95, 1.0])
@pytest.mark.parametrize("lo_n", [0.2, -1.2])
def test_speculative_poll_gives_the_same_gps_answers(w_t, lo_n):
    requests = synthetic.synthetic_requests(0.6, 40, np.random.default_rng(3), lo_n, 1.2)
    ref = _chain(make_searcher("gps", SurfaceModel(), speculative_poll=False), requests, w_t)
    new = _chain(make_searcher("gps", SurfaceModel(), speculative_poll=True), requests, w_t)
    for a, b in zip(ref, new):
        np.testing.assert_array_equal(a.gait, b.gait)
        assert a.loss == b.loss and a.n_evals == b.n_evals and a.n_iterations == b.n_iterations
        assert b.n_calls <= a.n_calls
    assert sum(b.n_calls for b in new) < sum(a.n_calls for a in ref)


def test_speculative_poll_with_the_lstm_on_signed_requests():
    from finsim.surrogate import load_default

    model = load_default()
    requests = synthetic.synthetic_requests(0.5, 30, np.random.default_rng(5), -1.2, 1.2)
    for w_t in (0.9, 0.95):
        ref = _chain(make_searcher("gps", model, speculative_poll=False), requests, w_t)
        new = _chain(make_searcher("gps", model, speculative_poll=True), requests, w_t)
        for a, b in zip(ref, new):
            np.testing.assert_array_equal(a.gait, b.gait)
            assert a.loss == b.loss and a.n_evals == b.n_evals


def test_tight_budget_turns_speculation_off_and_keeps_the_answer():
    requests = synthetic.synthetic_requests(0.6, 20, np.random.default_rng(9), -1.2, 1.2)
    for budget in (12, 20, 30):
        ref = _chain(make_searcher("gps", SurfaceModel(), speculative_poll=False, max_evals=budget), requests, 0.95)
        new = _chain(make_searcher("gps", SurfaceModel(), speculative_poll=True, max_evals=budget), requests, 0.95)
        for a, b in zip(ref, new):
            np.testing.assert_array_equal(a.gait, b.gait)
            assert a.n_evals == b.n_evals
