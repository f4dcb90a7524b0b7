"""HJPS / GPS: the compiled loop against the Python loop, and the searchers' thrust memo.

The compiled loop (``controllers/inverse/_pattern.c``) repeats the Python loop's
arithmetic in its order, so both must give the same bits: gaits, losses, evaluation and
call counts, iterations, and the Objective's cache afterwards. The thrust memo
(``Searcher.memo``) answers gaits its model has already computed: same losses and
``n_evals``, fewer forward calls.
"""

from __future__ import annotations

import numpy as np
import pytest

from finsim import gait as gait_mod
from finsim.controllers.inverse import loss as loss_mod
from finsim.controllers.inverse import make_searcher, pattern
from finsim.experiment import synthetic
from test_inverse import SurfaceModel

needs_kernel = pytest.mark.skipif(pattern._pattern is None, reason="controllers/inverse/_pattern.c not built")


class InvariantSurface(SurfaceModel):
    """SurfaceModel (elementwise numpy: a gait's value never depends on its batch), declared so."""

    batch_invariant = True


def _fields(r):
    return (r.gait.tobytes(), r.thrust_n, r.loss, r.thrust_loss_n, r.kinematic_loss, r.efficiency_loss,
            r.n_evals, r.n_calls, r.start_loss, r.n_iterations)


def _requests(n=25):
    return [synthetic.synthetic_requests(dt, n, np.random.default_rng([7, k]), -1.2, 1.2)
            for k, dt in enumerate((0.3, 1.2))]


def _chains(searcher, weights=(0.5, 0.9, 0.95, 1.0)):
    out = []
    for w_t in weights:
        for reqs in _requests():
            cur = synthetic.INITIAL_GAIT.copy()
            for t in reqs:
                r = searcher.search(float(t), cur, w_t, 1 - w_t)
                out.append(r)
                cur = r.gait
    return out


@pytest.fixture(scope="module")
def lstm():
    from finsim.surrogate import load_default

    return load_default()


OPTIONS = [
    ("gps", {}),
    ("gps", {"speculative_poll": True}),
    ("hjps", {}),
    ("gps", {"max_evals": 30, "speculative_poll": True}),
    ("hjps", {"max_evals": 20}),
    ("gps", {"start": "current"}),
    ("gps", {"reversal": "free-turn", "line_batch": 1}),
    ("hjps", {"mesh": 2.0, "precision": 0.1, "mesh_divider": 3.0}),
]


@needs_kernel
@pytest.mark.parametrize("name,opts", OPTIONS)
def test_compiled_loop_gives_the_python_loops_answers_with_the_lstm(lstm, name, opts):
    fast = _chains(make_searcher(name, lstm, kernel=True, **opts))
    slow = _chains(make_searcher(name, lstm, kernel=False, **opts))
    assert len(fast) == 200
    for a, b in zip(fast, slow):
        assert _fields(a) == _fields(b)


@needs_kernel
@pytest.mark.parametrize("name", ["gps", "hjps"])
def test_compiled_loop_leaves_the_objective_as_the_python_loop_does(name):
    """The cache (keys and thrusts, after the speculative poll's forgetting), n_evals and
    n_calls after _run, on a model without a memo (SurfaceModel declares no invariance)."""
    fast = make_searcher(name, SurfaceModel(), kernel=True, speculative_poll=True)
    slow = make_searcher(name, SurfaceModel(), kernel=False, speculative_poll=True)
    assert fast.memo is None and slow.memo is None
    for w_t in (0.0, 0.9, 1.0):
        for reqs in _requests(15):
            cur = synthetic.INITIAL_GAIT.copy()
            for t in reqs:
                objs = []
                for s in (fast, slow):
                    obj = s.objective(float(t), cur, w_t, 1 - w_t)
                    s.choose_start(obj)
                    z, n_iter = s._run(obj, np.random.default_rng(0))
                    objs.append((obj, z, n_iter))
                (of, zf, itf), (os_, zs, its) = objs
                np.testing.assert_array_equal(zf, zs)
                assert itf == its and of.n_evals == os_.n_evals and of.n_calls == os_.n_calls
                assert of._cache.keys() == os_._cache.keys()
                assert all(of._cache[k][0] == os_._cache[k][0] for k in of._cache)
                cur = slow.search(float(t), cur, w_t, 1 - w_t).gait


@needs_kernel
def test_compiled_loop_raises_the_python_loops_error_for_a_non_finite_thrust():
    class Broken(SurfaceModel):
        def mean_thrust_n(self, gaits):
            out = super().mean_thrust_n(gaits)
            if len(self.batches) > 2:
                out[0] = np.nan
            return out

    msgs = []
    for kernel in (True, False):
        s = make_searcher("gps", Broken(), kernel=kernel, start="current")
        with pytest.raises(ValueError) as exc:
            s.search(0.8, synthetic.INITIAL_GAIT, 0.9, 0.1)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1] and "mean_thrust_n" in msgs[0]


def test_kernel_option_is_checked(monkeypatch):
    with pytest.raises(ValueError, match="kernel = 'yes'"):
        make_searcher("gps", SurfaceModel(), kernel="yes")
    monkeypatch.setattr(pattern, "_pattern", None)
    with pytest.raises(ValueError, match="kernel=True needs"):
        make_searcher("gps", SurfaceModel(), kernel=True)
    assert make_searcher("gps", SurfaceModel()).kernel is False  # auto: the Python loop


@pytest.mark.parametrize("name", ["gps", "hjps", "mc", "map"])
def test_memo_keeps_answers_and_evaluations_and_saves_calls(name):
    with_memo = make_searcher(name, InvariantSurface())
    without = make_searcher(name, InvariantSurface())
    without.memo = None
    assert with_memo.memo == {}
    a, b = _chains(with_memo, (0.9, 1.0)), _chains(without, (0.9, 1.0))
    for ra, rb in zip(a, b):
        np.testing.assert_array_equal(ra.gait, rb.gait)
        assert (ra.loss, ra.thrust_n, ra.n_evals) == (rb.loss, rb.thrust_n, rb.n_evals)
        assert ra.n_calls <= rb.n_calls
    if name != "map":  # map's calls always hold new Newton steps: it saves gaits, not calls
        assert sum(r.n_calls for r in a) < sum(r.n_calls for r in b)
    # the model was asked fewer gaits in all: the memo answered the rest
    assert sum(with_memo.forward_model.batches) < sum(without.forward_model.batches)


def test_chained_searches_answer_their_current_gait_from_the_memo():
    """The current gait is the last answer: its evaluation (the start) needs no forward call
    when the round trip gait -> normalised motor command gives the evaluated bits again
    (the memo is keyed by the exact gait), which is most of the time; the value is the
    model's own either way."""
    model = InvariantSurface()
    s = make_searcher("gps", model, start="current")
    cur, hits = synthetic.INITIAL_GAIT.copy(), 0
    requests = _requests(40)[1]
    for t in requests:
        obj = s.objective(float(t), cur, 0.9, 0.1)
        gait = obj.z_start * np.asarray(gait_mod.STEP_SIZES)
        gait[1] = abs(gait[1])
        known = gait.tobytes() in s.memo
        loss = obj.evaluate(obj.z_start[None])[0]
        assert obj.n_calls == (0 if known else 1) and obj.n_evals == 1
        hits += known
        ref = loss_mod.Objective(SurfaceModel(), float(t), cur, 0.9, 0.1)
        assert ref.evaluate(ref.z_start[None])[0] == loss
        cur = s.search(float(t), cur, 0.9, 0.1).gait
    assert hits >= len(requests) // 2


def test_memo_is_bounded_and_stays_correct(monkeypatch):
    monkeypatch.setattr(loss_mod, "MEMO_SIZE", 64)
    s = make_searcher("gps", InvariantSurface())
    ref = make_searcher("gps", InvariantSurface())
    ref.memo = None
    for ra, rb in zip(_chains(s, (0.95,)), _chains(ref, (0.95,))):
        assert ra.loss == rb.loss
        assert len(s.memo) <= 64
    model = InvariantSurface()
    for gait_bytes, t in list(s.memo.items())[:20]:  # every kept value is the model's own
        g = np.frombuffer(gait_bytes).reshape(1, 4)
        assert model.mean_thrust_n(g)[0] == t


def test_memo_only_for_batch_invariant_models_and_without_power(lstm):
    assert lstm.batch_invariant is (lstm._fused is not None)
    assert make_searcher("gps", lstm.with_backend("lean")).memo is None
    assert make_searcher("gps", SurfaceModel()).memo is None
    s = make_searcher("gps", InvariantSurface())
    assert s.objective(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1).memo is s.memo
    powered = InvariantSurface(with_power=True)
    sp = make_searcher("gps", powered)
    assert sp.objective(0.5, synthetic.INITIAL_GAIT, 0.8, 0.1, 0.1).memo is None  # power is not memoised


def test_project_z_row_is_project_z_bit_for_bit():
    rng = np.random.default_rng(21)
    z = rng.uniform(-30, 45, size=(3000, 4)) * rng.choice([1.0, 0.01, 1e-9], size=(3000, 1))
    z[::7, 1] = 0.0
    z[::11, 0] = -0.0
    for row in z:
        assert loss_mod.project_z_row(row).tobytes() == loss_mod.project_z(row[None])[0].tobytes() or \
            np.array_equal(loss_mod.project_z_row(row), loss_mod.project_z(row[None])[0])  # +-0 only
    with pytest.raises(ValueError, match="not finite"):
        loss_mod.project_z_row(np.array([1.0, np.nan, 1.0, 0.0]))


@pytest.mark.parametrize("bad,match", [
    ([10.0, -5.0, 1.0, 0.0], "opposite signs"),
    ([10.0, 5.0, 0.0, 0.0], "must be > 0"),
    ([10.0, np.inf, 1.0, 0.0], "not finite"),
    ([1e308, 1e308, 1.0, 0.0], None),  # finite, whose sum overflows: the full check accepts it
])
def test_current_gait_fast_path_raises_what_the_full_check_raises(bad, match):
    g = np.array(bad)
    if match is None:
        np.testing.assert_array_equal(loss_mod.check_current_gait(g), g)
        return
    with pytest.raises(ValueError, match=match):
        loss_mod.check_current_gait(g)
    with pytest.raises(ValueError, match=match):
        loss_mod.check_current_gait(list(bad))  # the full path (not a float64 ndarray)


def test_a_subclass_that_changes_the_mean_path_gets_no_memo_and_its_own_values(lstm):
    """A subclass of the LSTM model with its own ``_positive_mean_thrust_n`` is not vouched
    for: no memo, no direct kernel call, so every searcher reports the subclass's thrust."""

    class Plus(type(lstm)):
        def _positive_mean_thrust_n(self, gaits):
            return super()._positive_mean_thrust_n(gaits) + 0.3

    plus = Plus(lstm.module, lstm.zscore)
    assert not plus.batch_invariant and plus.kernel_spec is None
    for name in ("gps", "mc", "map"):
        s = make_searcher(name, plus)
        assert s.memo is None
        r = s.search(0.8, synthetic.INITIAL_GAIT, 0.9, 0.1)
        assert r.thrust_n == pytest.approx(float(plus.mean_thrust_n(r.gait[None])[0]), abs=1e-12)


@pytest.mark.parametrize("bad", [[np.nan, 1.0, 6.0, 0.0], [1.0, np.nan, 6.0, 0.0], [1.0, 1.0, np.nan, 0.0],
                                 [1.0, 1.0, 6.0, np.nan], [40.0, 1.0, 6.0, 0.0]])
def test_objective_refuses_a_point_outside_the_domain_with_the_memo(lstm, bad):
    """The Objective is public: a non-finite or out-of-bounds point asked with a memo (the
    direct kernel call) gets the model's named error, is not memoised, and never reaches
    the kernel's tables (z = 40 is 200 deg of stroke)."""
    s = make_searcher("gps", lstm)
    obj = s.objective(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    n = len(s.memo)
    with pytest.raises(ValueError):
        obj.evaluate(np.array([bad]))
    assert len(s.memo) == n


def test_huge_budget_runs_on_both_paths():
    a = make_searcher("gps", SurfaceModel(), max_evals=2**63, kernel=pattern._pattern is not None)
    b = make_searcher("gps", SurfaceModel(), max_evals=2**63, kernel=False)
    assert _fields(a.search(0.7, synthetic.INITIAL_GAIT, 0.9, 0.1)) == _fields(b.search(0.7, synthetic.INITIAL_GAIT, 0.9, 0.1))


def test_memo_follows_the_searchers_model(lstm):
    s = make_searcher("gps", lstm)
    s.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    assert s.memo
    s.forward_model = InvariantSurface()  # another model: nothing memoised is its own
    r = s.search(0.5, synthetic.INITIAL_GAIT, 0.9, 0.1)
    assert r.thrust_n == pytest.approx(float(s.forward_model.mean_thrust_n(r.gait[None])[0]), abs=1e-12)
    assert all(len(k) == 32 for k in s.memo) and len(s.memo) <= r.n_evals + 1


@pytest.mark.skipif(loss_mod._objective_kernel is None, reason="controllers/inverse/_pattern.c not built")
@pytest.mark.parametrize("memo", [False, True])
def test_compiled_terms_are_the_python_terms(memo):
    """Objective.terms by _pattern.terms against the Python statements: batches with repeated
    rows, rows cached in earlier batches, seeded rows, rows of both signs, and after forget."""
    rng = np.random.default_rng(5)

    class Plain:  # SurfaceModel's values without its attainability check (random points)
        batch_invariant = memo

        def __init__(self):
            self.batches = []

        def mean_thrust_n(self, gaits):
            pos, sign = gait_mod.fold(gait_mod.check_gaits(gaits))
            self.batches.append(len(pos))
            return sign * SurfaceModel.positive(pos)

    model = Plain()
    memo_a, memo_b = ({}, {}) if memo else (None, None)  # one each: a shared one would answer b
    for trial in range(40):
        t, w_t = float(rng.uniform(-1.2, 1.2)), float(rng.choice([0.0, 0.5, 0.95, 1.0]))
        cur = synthetic.INITIAL_GAIT if trial % 2 else np.array([-30.0, -20.0, 1.25, -0.05])
        a = loss_mod.Objective(model, t, cur, w_t, 1 - w_t, memo=memo_a, reversal=("motor", "free-turn")[trial % 2])
        b = loss_mod.Objective(model, t, cur, w_t, 1 - w_t, memo=memo_b, reversal=a.reversal)
        seed_z = loss_mod.project_z(rng.uniform(-8, 11, size=(3, 4)))
        a.seed(seed_z, [0.1, -0.2, 0.3])
        b.seed(seed_z, [0.1, -0.2, 0.3])
        for _ in range(4):
            z = loss_mod.project_z(rng.uniform(-8, 11, size=(int(rng.integers(1, 30)), 4)))
            z = np.vstack([z, z[: len(z) // 3], seed_z[:1]])  # repeats and a seeded row
            ra, rb = a._terms_kernel(z), b._terms_python(z)
            for x, y in zip(ra, rb):
                assert x.tobytes() == y.tobytes()
            assert (a.n_evals, a.n_calls) == (b.n_evals, b.n_calls)
            assert a._cache.keys() == b._cache.keys()
            assert all(a._cache[k][0] == b._cache[k][0] for k in a._cache)
        gone = list(a._cache)[:5]
        a.forget(gone)
        b.forget(gone)
        z = np.array(gone)
        assert a._terms_kernel(z)[0].tobytes() == b._terms_python(z)[0].tobytes()
        assert a.n_evals == b.n_evals


@pytest.mark.skipif(loss_mod._objective_kernel is None, reason="controllers/inverse/_pattern.c not built")
def test_direct_kernel_call_is_model_thrust(lstm):
    """With a memo and the fused kernel the compiled paths call the kernel themselves
    (``kernel_spec``): the same thrusts, memo entries and call counts as the Python
    ``model_thrust`` through the model."""
    if lstm.kernel_spec is None:
        pytest.skip("the fused kernel is not on the default path here")
    rng = np.random.default_rng(8)
    memo_a, memo_b = {}, {}
    for trial in range(20):
        t = float(rng.uniform(-1.2, 1.2))
        a = loss_mod.Objective(lstm, t, synthetic.INITIAL_GAIT, 0.9, 0.1, memo=memo_a)
        b = loss_mod.Objective(lstm, t, synthetic.INITIAL_GAIT, 0.9, 0.1, memo=memo_b)
        assert a.kernel_spec is not None
        b.kernel_spec = None  # b: the callback through model_thrust
        z = loss_mod.project_z(rng.uniform(-8, 11, size=(int(rng.integers(1, 25)), 4)))
        if trial % 3 == 0:
            z = np.vstack([z, loss_mod.project_z(rng.uniform(-8, 11, size=(3, 4)))])
        for x, y in zip(a._terms_kernel(z), b._terms_kernel(z)):
            assert x.tobytes() == y.tobytes()
        assert (a.n_evals, a.n_calls) == (b.n_evals, b.n_calls)
        assert list(memo_a.items()) == list(memo_b.items())


def nan_kernel_model(lstm):
    """A model whose direct kernel call answers NaN for every gait (its head's weights NaN),
    while its own mean_thrust_n is the LSTM's (so a thrust map of it can be built)."""
    spec = list(lstm.kernel_spec)
    spec[7] = np.full_like(spec[7], np.nan)  # w_head: every thrust NaN

    class Broken:
        batch_invariant = True
        kernel_spec = tuple(spec)
        mean_thrust_n = staticmethod(lstm.mean_thrust_n)
        fingerprint = None

    return Broken()


@pytest.mark.skipif(pattern._pattern is None, reason="controllers/inverse/_pattern.c not built")
def test_direct_kernel_call_raises_the_models_error_for_a_non_finite_thrust(lstm):
    if lstm.kernel_spec is None:
        pytest.skip("the fused kernel is not on the default path here")
    s = make_searcher("gps", nan_kernel_model(lstm), start="current")
    assert s.memo == {}
    with pytest.raises(ValueError, match="mean_thrust_n"):
        s.search(0.8, synthetic.INITIAL_GAIT, 0.9, 0.1)
