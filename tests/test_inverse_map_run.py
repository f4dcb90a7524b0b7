"""The ``map`` searcher's compiled run (``_map_starts.run``) against its Python statements.

After the warm starts, a search of the map searcher runs in one C call: the Newton
refinement, the Objective's cache and terms, the direct kernel call with the thrust memo,
the check against the start and the result's terms. It repeats the Python path's statements
in order, so every ``SearchResult`` field must be the same bits, and the memo must end the
same (``ThrustMapSearcher.fused_run = False`` takes the Python path).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from finsim import gait as gait_mod
from finsim.controllers.inverse import make_searcher, thrust_map
from finsim.experiment import synthetic

REF = Path(__file__).parent / "data" / "map_reference.npz"


@pytest.fixture(scope="module")
def lstm():
    from finsim.surrogate import load_default

    m = load_default()
    if m.kernel_spec is None or thrust_map._map_starts is None:
        pytest.skip("the fused LSTM kernel or the map kernels are not built here")
    return m


def _same(a, b):
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            assert x.tobytes() == y.tobytes(), (field.name, x, y)
        else:
            assert type(x) is type(y), (field.name, x, y)
            assert x == y or (x != x and y != y), (field.name, x, y)
            if isinstance(x, float):
                assert np.float64(x).tobytes() == np.float64(y).tobytes(), field.name  # -0.0


def _pair(lstm, **opts):
    fast, slow = make_searcher("map", lstm, **opts), make_searcher("map", lstm, **opts)
    slow.fused_run = False
    return fast, slow


def _counting(monkeypatch):
    calls = []
    run = thrust_map._map_starts.run

    def counting(*args):
        out = run(*args)
        calls.append(out is not None)
        return out

    monkeypatch.setattr(thrust_map._map_starts, "run", counting)
    return calls


def test_compiled_run_gives_every_field_of_the_python_path_on_the_recorded_requests(lstm, monkeypatch):
    """The 1200 recorded requests in order, each searcher with its own memo (so calls are
    saved as in a mission): all fields, and the memos, equal; the compiled run answered all."""
    calls = _counting(monkeypatch)
    ref = dict(np.load(REF))
    fast, slow = _pair(lstm)
    for t, c, w in zip(ref["target_n"], ref["current"], ref["w_t"]):
        _same(fast.search(float(t), c, w, 1 - w), slow.search(float(t), c, w, 1 - w))
    assert list(fast.memo.items()) == list(slow.memo.items())
    assert len(calls) == 1200 and all(calls)


@pytest.mark.parametrize("opts", [
    {"max_evals": 1}, {"max_evals": 7}, {"max_evals": 12},  # the budget runs out in calls 1, 2 or 3
    {"keep": 1}, {"keep": 4, "max_iterations": 5}, {"max_iterations": 1},
    {"step_scales": ()}, {"step_scales": (0.5, 1.5, 2.0)}, {"tol_n": 0.05},
    {"n_starts": 0, "n_nearest": 0}, {"n_starts": 6, "n_nearest": 3, "thrust_tol_n": 0.1},
    {"reversal": "free-turn"},
])
def test_compiled_run_gives_the_python_answers_for_other_options(lstm, opts, monkeypatch):
    """Chained signed requests at four weights (reversals among them), random current gaits
    off the chain too, for budgets that run out mid-search and other start and step counts."""
    calls = _counting(monkeypatch)
    fast, slow = _pair(lstm, **opts)
    rng = np.random.default_rng(3)
    for w_t in (0.5, 0.9, 0.95, 1.0):
        cur = synthetic.INITIAL_GAIT.copy()
        for t in synthetic.synthetic_requests(0.6, 12, np.random.default_rng([5, int(100 * w_t)]), -1.2, 1.2):
            a, b = fast.search(float(t), cur, w_t, 1 - w_t), slow.search(float(t), cur, w_t, 1 - w_t)
            _same(a, b)
            cur = a.gait
        g = gait_mod.from_motor(gait_mod.project_motor(rng.uniform([0, -35, 0.6, -0.4], [45, 35, 1.9, 0.4])[None]))[0]
        _same(fast.search(0.3, g, w_t, 1 - w_t), slow.search(0.3, g, w_t, 1 - w_t))
    assert list(fast.memo.items()) == list(slow.memo.items())
    assert len(calls) == 52 and all(calls)  # the compiled run answered every search


def test_compiled_run_only_where_it_applies(lstm, monkeypatch):
    """Without the memo (no direct kernel call) or with kernel=False, the Python path runs."""
    calls = _counting(monkeypatch)
    s = make_searcher("map", lstm)
    s.memo = None
    s.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    make_searcher("map", lstm, kernel=False).search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    assert calls == []
    make_searcher("map", lstm).search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    assert calls == [True]


def test_compiled_run_raises_the_models_error_for_a_non_finite_thrust(lstm):
    """A model whose kernel answers NaN: the model's named error, as on the Python path."""
    from test_inverse_pattern_kernel import nan_kernel_model

    s = make_searcher("map", nan_kernel_model(lstm))
    assert s.memo == {}
    for fused in (True, False):
        s.fused_run = fused
        with pytest.raises(ValueError, match="mean_thrust_n"):
            s.search(0.8, synthetic.INITIAL_GAIT, 0.9, 0.1)


def test_compiled_run_with_a_cache_beyond_its_first_capacity_and_huge_counts(lstm, monkeypatch):
    """Review cases: a search that makes more cache entries than the run's first capacity
    (1024; it grows, it does not hand over to the Python path after its calls were memoised,
    which had reported fewer forward calls), and counts beyond 32 bits (an OverflowError)."""
    calls = _counting(monkeypatch)
    opts = {"max_evals": 10 ** 6, "max_iterations": 50, "keep": 8, "n_starts": 6, "n_nearest": 7, "tol_n": 0.0}
    fast, slow = _pair(lstm, **opts)
    a, b = fast.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1), slow.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    _same(a, b)
    assert a.n_evals > 1024 and calls == [True]
    fast, slow = _pair(lstm, keep=2 ** 31, max_iterations=2 ** 40)
    _same(fast.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1), slow.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1))


def test_compiled_run_needs_the_pattern_extension(lstm, monkeypatch):
    """Without _pattern (an optional build) the run's direct call is missing: the Python path."""
    from finsim.controllers.inverse import loss as loss_mod

    calls = _counting(monkeypatch)
    s = make_searcher("map", lstm)
    monkeypatch.setattr(loss_mod, "_objective_kernel", None)
    r = s.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    assert calls == [] and r.n_calls >= 1
