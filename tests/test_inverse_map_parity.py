"""The ``map`` searcher's answers on recorded requests: the same as before its speed-ups.

``tests/data/map_reference.npz`` was recorded by ``scripts/record_map_reference.py``
with the code before the speed-ups (base ``ac42456``): 1200 requests along the chains of
``scripts/benchmark_inverse.py`` (both request kinds, three weights). Replaying them must
give the same gaits and losses (1e-6 relative; bit-identical with the same backend) and
the same evaluation counts.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest

REF = Path(__file__).parent / "data" / "map_reference.npz"


def _kernel_built() -> bool:
    from finsim.controllers.inverse import thrust_map

    return thrust_map._map_starts is not None


@functools.cache
def _replayed(path: str):
    """The recorded requests and the answers of the searcher with ``path``: "default" (the
    compiled kernels when built) or "numpy" (``kernel=False``: the numpy statements), both
    without the thrust memo the recording did not have, or "memo" (the default path with
    ``Searcher.memo``: fewer calls, the rest the same)."""
    from finsim.controllers.inverse import make_searcher
    from finsim.surrogate import resolve_forward_model

    ref = dict(np.load(REF))
    opts = {"kernel": False} if path == "numpy" else {}
    s = make_searcher("map", resolve_forward_model("lstm", "--model"), **opts)
    if path != "memo":
        s.memo = None
    out = [s.search(float(t), c, w, 1 - w) for t, c, w in zip(ref["target_n"], ref["current"], ref["w_t"])]
    return ref, out


@pytest.fixture(scope="module", params=["default", "numpy", "memo"])
def replay(request):
    """The recorded requests replayed (see :func:`_replayed`)."""
    return (*_replayed(request.param), request.param)


def test_kernel_answers_are_the_numpy_answers_field_for_field():
    """The compiled path (pruned warm starts, fused refinement) against the numpy statements
    (``kernel=False``) on the 1200 recorded requests: every SearchResult field equal, bit for
    bit, whatever the forward model's backend (both paths ask it the same gaits)."""
    if not _kernel_built():
        pytest.skip("the warm-start kernel finsim.controllers.inverse._map_starts is not built")
    _, fast = _replayed("default")
    _, slow = _replayed("numpy")
    assert len(fast) == len(slow) == 1200
    for i, (a, b) in enumerate(zip(fast, slow)):
        for field in dataclasses.fields(a):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if isinstance(x, np.ndarray):
                assert x.tobytes() == y.tobytes(), (i, field.name, x, y)
            else:
                assert type(x) is type(y) and (x == y or (x != x and y != y)), (i, field.name, x, y)
                if isinstance(x, float):
                    assert np.float64(x).tobytes() == np.float64(y).tobytes(), (i, field.name)  # -0.0


def test_map_answers_match_the_recorded_ones(replay):
    ref, out, kind = replay
    gait = np.array([r.gait for r in out])
    np.testing.assert_allclose(gait, ref["gait"], rtol=1e-6, atol=1e-9)
    for name in ("loss", "thrust_n", "thrust_loss_n", "kinematic_loss", "start_loss"):
        np.testing.assert_allclose([getattr(r, name) for r in out], ref[name], rtol=1e-6, atol=1e-9,
                                   err_msg=name)
    np.testing.assert_array_equal([r.n_evals for r in out], ref["n_evals"])
    if kind == "memo":
        assert np.all(np.array([r.n_calls for r in out]) <= ref["n_calls"])
    else:
        np.testing.assert_array_equal([r.n_calls for r in out], ref["n_calls"])
    assert max(r.n_calls for r in out) <= 3


def test_map_answers_bit_identical_with_the_fused_kernel(replay):
    from finsim.surrogate import fused

    if not fused.preferred():
        pytest.skip("recorded with the fused LSTM kernel; another backend rounds differently")
    ref, out, _ = replay
    np.testing.assert_array_equal(np.array([r.gait for r in out]), ref["gait"])
    np.testing.assert_array_equal([r.loss for r in out], ref["loss"])


def test_project_z_is_the_gait_functions_composed():
    from finsim import gait as gait_mod
    from finsim.controllers.inverse.loss import project_z

    z = np.random.default_rng(3).uniform(-20, 40, size=(500, 4))
    old = gait_mod.to_normalised(gait_mod.project_motor(gait_mod.from_normalised(z)))
    np.testing.assert_array_equal(project_z(z), old)
    bad = z[:2].copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="is not finite"):
        project_z(bad)


def test_objective_answers_a_row_as_a_fresh_objective_would():
    """terms() of a row answered in a batch: bit-identical to a fresh evaluation; forget drops it."""
    from finsim.controllers.inverse.loss import Objective, project_z
    from finsim.surrogate import resolve_forward_model

    fm = resolve_forward_model("lstm", "--model")
    cur = np.array([20.0, 25.0, 1.5, 0.1])
    z = project_z(np.random.default_rng(4).uniform(0, 12, size=(9, 4)))
    obj = Objective(fm, 0.4, cur, 0.9, 0.1)
    batch = obj.terms(z)
    calls = obj.n_calls
    for i in (0, 4, 8):
        fresh = Objective(fm, 0.4, cur, 0.9, 0.1)
        fresh.seed(z[i:i + 1], batch[1][i:i + 1])  # the batch's thrust: the row's arithmetic only
        want = fresh.terms(z[i:i + 1])
        got = obj.terms(z[i:i + 1])
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    assert obj.n_calls == calls  # answered without a forward call
    obj.forget(obj.keys(z[:1]))
    assert obj.n_evals == len(z) - 1
    obj.terms(z[:1])
    assert obj.n_evals == len(z) and obj.n_calls == calls + 1


def _starts_by_the_rule(s, lt, lk, approx):
    """The warm starts by their definition, by brute force: the map points in ascending
    (loss, map index) order (a full lexicographic sort), the greedy choice at least two map
    spacings apart, then the nearest thrust-matching points in ascending (L_k, map index)."""
    m = len(approx)
    order = np.lexsort((np.arange(m), approx))[:64]
    chosen = []
    for i in order.tolist():
        if len(chosen) >= s.n_starts:
            break
        d = s.map.z[chosen] - s.map.z[i]
        if not chosen or np.all(((d[:, 0] ** 2 + d[:, 1] ** 2) + d[:, 2] ** 2) + d[:, 3] ** 2
                                >= (2.0 * s.map_spacing_steps) ** 2):
            chosen.append(i)
    if s.n_nearest:
        near = np.flatnonzero(lt <= s.thrust_tol_n)
        for i in near[np.lexsort((near, lk[near]))][: s.n_nearest].tolist():
            if i not in chosen:
                chosen.append(i)
    return chosen


@pytest.mark.parametrize("opts", [{}, {"n_starts": 5, "n_nearest": 3, "thrust_tol_n": 0.1},
                                  {"n_starts": 1, "n_nearest": 0}, {"n_starts": 0, "n_nearest": 2},
                                  {"n_starts": 2, "n_nearest": 300, "thrust_tol_n": 0.1}])
def test_warm_start_kernel_chooses_what_the_numpy_passes_choose(opts, monkeypatch):
    """The pruned kernel and the numpy passes: the same starts, in the same order, and the
    starts of the tie rule's definition (:func:`_starts_by_the_rule`), on requests from
    random current gaits and from map points (many exact ties in the ranked losses and in
    L_k), for all three weights and other start counts, with the kernel's own nearest
    choice and its hand-over of the whole run (``near_full``: more nearest points asked
    than it ranks)."""
    if not _kernel_built():
        pytest.skip("the warm-start kernel finsim.controllers.inverse._map_starts is not built")
    from finsim.controllers.inverse import make_searcher, thrust_map
    from finsim.surrogate import resolve_forward_model

    s = make_searcher("map", resolve_forward_model("lstm", "--model"), **opts)
    assert s.kernel
    seen = []  # near_full of each kernel call
    choose = thrust_map._map_starts.choose

    def recording(*args):
        out = choose(*args)
        seen.append(out[2])
        return out

    monkeypatch.setattr(thrust_map._map_starts, "choose", recording)
    rng = np.random.default_rng(8)
    grid_points = s.map.z[rng.choice(len(s.map.z), 100)]  # current gaits on map points: many ties
    currents = np.vstack([rng.uniform([0, -35, 0.6, -0.4], [45, 35, 1.9, 0.4], size=(100, 4)),
                          grid_points * np.array([5.0, 5.0, 0.125, 0.025])])
    currents[:, 1] = np.where(currents[:, 1] < 0, np.minimum(currents[:, 1], -1e-3), currents[:, 1])
    from finsim import gait as gait_mod

    currents = gait_mod.from_motor(gait_mod.project_motor(currents))
    n_near = n_tied = 0
    for cur in currents:
        for wt in (0.9, 0.95, 1.0):
            # targets near 0 N too (the zero-thrust level set holds thousands of map points)
            # and at 0 N (a point and its pitch twin tie in L_t)
            u = rng.uniform()
            target = float(rng.uniform(-1.2, 1.2)) if u < 0.7 else float(rng.uniform(-0.01, 0.01)) if u < 0.9 else 0.0
            obj = s.objective(target, cur, wt, 1 - wt)
            z_k, t_k = s.warm_starts(obj)
            z_n, t_n = s._warm_starts_numpy(obj)
            np.testing.assert_array_equal(z_k, z_n)
            np.testing.assert_array_equal(t_k, t_n)
            lt, lk, approx = (b.copy() for b in s._buffers[:3])  # the numpy pass's L_t, L_k, loss
            np.testing.assert_array_equal(z_k, s.map.z[_starts_by_the_rule(s, lt, lk, approx)])
            ranked = np.sort(approx)[: max(s.n_starts, 1) + 1]
            n_tied += bool(np.any(ranked[1:] == ranked[:-1]))  # a tie where the greedy choice looks
            n_near += len(z_k) > min(s.n_starts, len(z_n))
    near_full = np.array(seen, dtype=bool)
    if s.n_starts > 1:
        assert n_tied > 5  # the tie rule was exercised in the ranked losses
    if s.n_nearest:
        assert n_near > 0  # the nearest thrust-matching start was exercised
        assert near_full.all() if s.n_nearest > 256 else not near_full.any()


def test_kernel_option_without_the_kernel_is_a_named_error(monkeypatch):
    from finsim.controllers.inverse import make_searcher, thrust_map
    from finsim.surrogate import resolve_forward_model

    monkeypatch.setattr(thrust_map, "_map_starts", None)
    fm = resolve_forward_model("lstm", "--model")
    with pytest.raises(ValueError, match="kernel=True needs"):
        make_searcher("map", fm, kernel=True)
    assert not make_searcher("map", fm).kernel


def test_refinement_kernels_are_the_numpy_statements_bit_for_bit():
    """The kernel's interpolation and Newton steps against the numpy paths: random points
    inside and outside the box, clipped, partly clipped and flat steps, both thrust signs."""
    if not _kernel_built():
        pytest.skip("the warm-start kernel finsim.controllers.inverse._map_starts is not built")
    from finsim import gait as gait_mod
    from finsim.controllers.inverse import make_searcher
    from finsim.controllers.inverse.loss import project_z
    from finsim.surrogate import resolve_forward_model

    s = make_searcher("map", resolve_forward_model("lstm", "--model"))
    rng = np.random.default_rng(9)
    z = np.vstack([project_z(rng.uniform(-2, 14, size=(400, 4))), s.map.z[rng.choice(len(s.map.z), 100)]])
    t_k, g_k = s.map.interpolate_kernel(z)
    t_n, g_n = s.map.interpolate(z)
    np.testing.assert_array_equal(t_k, t_n)
    np.testing.assert_array_equal(g_k, g_n)
    g = g_n * rng.uniform(0.2, 5.0, size=(len(z), 1))
    g[::7] = 0.0  # flat: the step stays put
    g[::11, 1:] = 0.0
    motor = rng.uniform(gait_mod.MOTOR_LOWER, gait_mod.MOTOR_UPPER, size=(20, 4))
    currents = gait_mod.from_motor(gait_mod.project_motor(motor))
    for i, cur in enumerate(currents):
        obj = s.objective(float(rng.uniform(-1.3, 1.3)), cur, 0.95, 0.05)
        rows = slice(25 * i, 25 * i + 25)
        thrust = t_n[rows] + rng.normal(0, 0.3, 25)
        nxt = s.newton_steps(obj, z[rows], thrust, g[rows])
        np.testing.assert_array_equal(nxt, s._newton_steps_numpy(obj, z[rows], thrust, g[rows]))
        scaled = s._scaled_steps(z[rows], nxt)
        s.kernel = False
        try:
            np.testing.assert_array_equal(scaled, s._scaled_steps(z[rows], nxt))
        finally:
            s.kernel = True


_REPLAY_SCRIPT = """
import sys, numpy as np
from finsim.controllers.inverse import make_searcher
from finsim.surrogate import resolve_forward_model
ref = dict(np.load(sys.argv[1]))
rows = [int(i) for i in sys.argv[2].split(",")]
m = resolve_forward_model("lstm", "--model")
for opts in ({}, {"kernel": False}):
    s = make_searcher("map", m, **opts)
    s.memo = None
    for i in rows:
        r = s.search(float(ref["target_n"][i]), ref["current"][i], float(ref["w_t"][i]), 1 - float(ref["w_t"][i]))
        assert r.gait.tobytes() == ref["gait"][i].tobytes(), (opts, i, r.gait, ref["gait"][i])
print("same")
"""


def test_map_answers_do_not_depend_on_numpys_simd_dispatch():
    """The recorded answers again with numpy's AVX-512 (and AVX2) loops switched off
    (``NPY_DISABLE_CPU_FEATURES``), on both paths: among them the 8 requests with tied map
    losses whose answers, under numpy's ``argpartition`` order, had depended on them."""
    import os
    import subprocess
    import sys

    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    from finsim.surrogate import fused

    if not fused.preferred():
        pytest.skip("recorded with the fused LSTM kernel; another backend rounds differently")
    off = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    if not off:
        pytest.skip("numpy dispatches no SIMD loops beyond its baseline on this CPU")
    rows = [537, 720, 920, 1003, 1044, 1074, 1103, 1127, 340, 1061] + list(range(0, 1200, 40))
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(off))
    out = subprocess.run([sys.executable, "-c", _REPLAY_SCRIPT, str(REF), ",".join(map(str, rows))],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "same" in out.stdout, out.stderr[-2000:]
