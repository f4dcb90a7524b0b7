"""Inverse searchers on an analytic forward model with a known thrust surface."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from finsim.controllers.inverse import SEARCHERS, make_searcher
from finsim.controllers.inverse.loss import Objective
from finsim.controllers.inverse.monte_carlo import uniform_ball
from finsim import gait as gait_mod


class SurfaceModel:
    """T = 0.8 f^2 sin(s) sin(2p) (1 + 0.5 cos(2 pi (o - 0.03))) / 1.5 on the positive half,
    the paper's symmetry for the negative half; counts calls and batch sizes."""

    def __init__(self, with_power: bool = False):
        self.batches: list[int] = []
        if with_power:
            self.mean_power_w = self._power

    @staticmethod
    def positive(pos):
        s, p = np.radians(pos[:, 0]), np.radians(pos[:, 1])
        f, o = pos[:, 2], pos[:, 3]
        return 0.8 * f**2 * np.sin(s) * np.sin(2 * p) * (1 + 0.5 * np.cos(2 * np.pi * (o - 0.03))) / 1.5

    def mean_thrust_n(self, gaits):
        g = gait_mod.check_gaits(gaits, attainable=True)  # searchers must never ask outside
        pos, sign = gait_mod.fold(g)
        self.batches.append(len(g))
        return sign * self.positive(pos)

    def _power(self, gaits):
        pos, _ = gait_mod.fold(gait_mod.check_gaits(gaits))
        return 0.3 * pos[:, 2] ** 3 * ((pos[:, 0] / 55) ** 2 + 0.3 * (pos[:, 1] / 55) ** 2) + 0.01


MODEL = SurfaceModel()
FAST = ("mc", "hjps", "gps", "map")
_SEARCHERS: dict = {}


def searcher(name, model=MODEL, **opts):
    key = (name, id(model), tuple(sorted(opts.items())))
    if key not in _SEARCHERS:
        _SEARCHERS[key] = make_searcher(name, model, **opts)
    return _SEARCHERS[key]


def true_thrust(g):
    pos, sign = gait_mod.fold(np.atleast_2d(g))
    return float(sign[0] * SurfaceModel.positive(pos)[0])


def requests(n, seed):
    """Reachable targets in 0.2..1.2 N and in-domain current gaits."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        g = rng.uniform(gait_mod.LOWER, gait_mod.UPPER)
        g = gait_mod.project_to_domain(g)[0]
        out.append((rng.uniform(0.2, 1.2), g))
    return out


@pytest.mark.parametrize("name", ["gps", "map"])
def test_thrust_only_reaches_targets_within_0_01_n_on_average(name):
    s = searcher(name)
    errs = [s.search(t, g, 1.0, 0.0).thrust_loss_n for t, g in requests(40, 1)]
    assert np.mean(errs) < 0.01


@pytest.mark.parametrize("name", SEARCHERS)
def test_never_worse_than_staying(name):
    opts = {"max_evals": 60} if name in ("nelder-mead", "powell", "pymoo-ps") else {}
    s = searcher(name, **opts)
    for (t, g), wt in zip(requests(12, 2), np.tile([1.0, 0.95, 0.9, 0.5], 3)):
        r = s.search(t, g, wt, 1 - wt, rng=np.random.default_rng(0))
        stay = wt * abs(t - true_thrust(g))
        assert r.loss <= stay + 1e-12
        # the reported terms are those of the returned gait
        assert r.thrust_n == pytest.approx(true_thrust(r.gait), abs=1e-12)
        assert r.kinematic_loss == pytest.approx(gait_mod.kinematic_loss(g, r.gait)[0], abs=1e-9)
        assert r.loss == pytest.approx(wt * r.thrust_loss_n + (1 - wt) * r.kinematic_loss, abs=1e-9)


@pytest.mark.parametrize("name", FAST)
def test_raising_w_k_lowers_mean_kinematic_loss(name):
    s = searcher(name)
    reqs = requests(20, 3)
    lk = {wk: np.mean([s.search(t, g, 1 - wk, wk, rng=np.random.default_rng(1)).kinematic_loss
                       for t, g in reqs]) for wk in (0.0, 0.1)}
    assert lk[0.1] < lk[0.0]


@pytest.mark.parametrize("name", FAST)
def test_negative_targets_give_negative_thrust_gaits(name):
    s = searcher(name)
    for t, g in requests(8, 4):
        r = s.search(-t, gait_mod.mirror(g)[0], 1.0, 0.0)
        assert r.thrust_n < 0
        assert r.gait[0] <= 0 and r.gait[1] <= 0
        assert true_thrust(r.gait) == pytest.approx(r.thrust_n, abs=1e-12)


@pytest.mark.parametrize("name", ["hjps", "gps", "map"])
def test_mirror_symmetry_is_exact(name):
    s = searcher(name)
    for t, g in requests(5, 5):
        pos = s.search(t, g, 0.95, 0.05)
        neg = s.search(-t, gait_mod.mirror(g)[0], 0.95, 0.05)
        np.testing.assert_allclose(neg.gait, gait_mod.mirror(pos.gait)[0], atol=1e-12)
        assert neg.loss == pytest.approx(pos.loss, abs=1e-12)


def test_zero_target_keeps_the_current_half():
    r = searcher("gps").search(0.0, np.array([-30.0, -20.0, 1.0, -0.05]), 1.0, 0.0)
    assert r.gait[0] <= 0 and r.gait[1] <= 0
    assert r.thrust_loss_n < 0.01


def test_gps_search_upon_failure_escapes_where_hjps_is_stuck():
    # At w_k = 0.1 every single-axis step from this gait costs more kinematic loss than it
    # gains in thrust, so HJPS stays; the paper's Algorithm 2 moves along summed axes.
    # Both start at the current gait (start="current") so that only Algorithm 2 differs.
    cur = np.array([20.0, 20.0, 1.0, 0.0])
    hj = searcher("hjps", start="current").search(0.8, cur, 0.9, 0.1)
    gps = searcher("gps", start="current").search(0.8, cur, 0.9, 0.1)
    np.testing.assert_array_equal(hj.gait, cur)
    assert gps.loss < hj.loss - 0.05


def test_map_beats_gps_on_mean_loss():
    reqs = requests(30, 6)
    for wt in (0.9, 0.95, 1.0):
        gps = np.mean([searcher("gps").search(t, g, wt, 1 - wt).loss for t, g in reqs])
        mp = np.mean([searcher("map").search(t, g, wt, 1 - wt).loss for t, g in reqs])
        assert mp < gps


finite_gait = st.tuples(
    st.floats(-80, 80), st.floats(-80, 80), st.floats(0.3, 3.0), st.floats(-0.3, 0.3)
).filter(lambda g: not ((g[0] > 0 and g[1] < 0) or (g[0] < 0 and g[1] > 0)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(target=st.floats(-1.6, 1.6), g=finite_gait, wt=st.floats(0.0, 1.0),
       name=st.sampled_from(SEARCHERS))
def test_results_are_always_in_bounds_and_attainable(target, g, wt, name):
    opts = {"max_evals": 40} if name in ("nelder-mead", "powell", "pymoo-ps") else {}
    s = searcher(name, **opts)
    wt = max(wt, 1e-3)
    r = s.search(target, np.array(g), wt, 1 - wt, rng=np.random.default_rng(0))
    pos, _ = gait_mod.fold(r.gait)
    assert gait_mod.in_domain(pos)[0]
    gait_mod.check_gaits(r.gait, attainable=True)
    # L_k is measured from the actual current gait, even when it was outside the domain
    assert r.kinematic_loss == pytest.approx(gait_mod.kinematic_loss(np.array(g), r.gait)[0], abs=1e-9)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 5.5, -7.0, "x", None])
def test_bad_target_is_value_error(bad):
    with pytest.raises(ValueError, match="target_thrust_n"):
        searcher("gps").search(bad, np.array([25.0, 25.0, 1.25, 0.0]), 1.0, 0.0)


@pytest.mark.parametrize("w", [(-0.1, 0.0, 0.0), (1.0, -1.0, 0.0), (float("nan"), 0.0, 0.0),
                               (1.0, float("inf"), 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, -1.0)])
def test_bad_weights_are_value_errors(w):
    with pytest.raises(ValueError, match="w_"):
        searcher("mc").search(0.5, np.array([25.0, 25.0, 1.25, 0.0]), *w)


@pytest.mark.parametrize("g", [np.zeros(3), np.zeros((2, 4)), [25, 25, np.nan, 0],
                               [30, -20, 1.0, 0.0], [25, 25, 0.0, 0.0]])
def test_malformed_gait_is_value_error(g):
    with pytest.raises(ValueError, match="current_gait|gait"):
        searcher("hjps").search(0.5, g, 1.0, 0.0)


def test_efficiency_weight_without_power_is_value_error():
    with pytest.raises(ValueError, match="power"):
        searcher("gps").search(0.5, np.array([25.0, 25.0, 1.25, 0.0]), 1.0, 0.0, w_e=0.1)


def test_efficiency_weight_lowers_power_at_equal_accuracy():
    model = SurfaceModel(with_power=True)
    s = searcher("map", model)
    reqs = requests(15, 7)
    p0 = [model.mean_power_w(s.search(t, g, 1.0, 0.0).gait)[0] for t, g in reqs]
    res = [s.search(t, g, 1.0, 0.0, w_e=0.05) for t, g in reqs]
    p1 = [model.mean_power_w(r.gait)[0] for r in res]
    assert np.mean(p1) < np.mean(p0)
    for r in res:  # L_e at zero flow is power / 1 W
        assert r.efficiency_loss == pytest.approx(model.mean_power_w(r.gait)[0], rel=1e-12)


def test_efficiency_loss_closed_forms():
    obj = Objective(SurfaceModel(with_power=True), 0.5, [25, 25, 1.25, 0], 1.0, 0.0, 0.1,
                    flow_speed_m_s=0.5)
    np.testing.assert_allclose(obj.efficiency_loss([1.0, 1.0, 2.0], [1.0, 0.25, 0.5]),
                               [0.5, 0.0, 0.0])  # 1 - clip(T U / P, 0, 1)
    obj0 = Objective(SurfaceModel(with_power=True), 0.5, [25, 25, 1.25, 0], 1.0, 0.0, 0.1,
                     power_scale_w=2.0)
    np.testing.assert_allclose(obj0.efficiency_loss([1.0, 0.3], [1.0, 3.0]), [0.5, 1.5])


def test_unknown_name_and_bad_options_are_value_errors():
    with pytest.raises(ValueError, match="gps"):
        make_searcher("annealing", MODEL)
    for name, opts in [("hjps", {"mesh": -1.0}), ("gps", {"precision": 4.0}),
                       ("gps", {"mesh_divider": 1.0}), ("mc", {"n_samples": 0}),
                       ("mc", {"n_samples": 2.5}), ("map", {"keep": 0}),
                       ("gps", {"max_evals": float("nan")}), ("gps", {"mesh_size": 2.0}),
                       ("mc", {"method": "Powell"})]:
        with pytest.raises(ValueError, match=next(iter(opts))):
            make_searcher(name, MODEL, **opts)


@pytest.mark.parametrize("name", SEARCHERS)
def test_same_seed_same_result(name):
    opts = {"max_evals": 40} if name in ("nelder-mead", "powell", "pymoo-ps") else {}
    s = searcher(name, **opts)
    g = np.array([30.0, 20.0, 1.1, 0.02])
    a = s.search(0.7, g, 0.95, 0.05, rng=np.random.default_rng(42))
    b = s.search(0.7, g, 0.95, 0.05, rng=np.random.default_rng(42))
    c = s.search(0.7, g, 0.95, 0.05)
    d = s.search(0.7, g, 0.95, 0.05)
    np.testing.assert_array_equal(a.gait, b.gait)
    np.testing.assert_array_equal(c.gait, d.gait)


def test_monte_carlo_seeds_differ_and_ball_is_uniform_in_volume():
    s = searcher("mc")
    g = np.array([30.0, 20.0, 1.1, 0.02])
    a = s.search(0.7, g, 1.0, 0.0, rng=np.random.default_rng(1))
    b = s.search(0.7, g, 1.0, 0.0, rng=np.random.default_rng(2))
    assert not np.array_equal(a.gait, b.gait)
    pts = uniform_ball(np.random.default_rng(0), 40_000, 4, 2.0)
    r = np.linalg.norm(pts, axis=1)
    assert r.max() <= 2.0
    # uniform in a 4-ball: P(r < a/2) = (1/2)^4 = 0.0625 (std of the estimate 0.0012)
    assert np.mean(r < 1.0) == pytest.approx(0.0625, abs=0.005)
    assert s.radius_steps(0.3) == pytest.approx(3.0) and s.radius_steps(0.0) == pytest.approx(0.5)


def test_each_candidate_set_is_one_batched_call():
    # Current gait already on target, one mesh level: start + poll (1 + 8) in one call.
    model = SurfaceModel()
    cur = np.array([30.0, 25.0, 1.25, 0.0])
    t = true_thrust(cur)
    hj = make_searcher("hjps", model, mesh=1.0, precision=1.0, start="current").search(t, cur, 1.0, 0.0)
    assert model.batches == [9] and hj.n_calls == 1 and hj.n_evals == 9
    model.batches.clear()
    gps = make_searcher("gps", model, mesh=1.0, precision=1.0, start="current").search(t, cur, 1.0, 0.0)
    assert model.batches == [9, 3] and gps.n_calls == 2  # + the 3 summed directions
    model.batches.clear()
    # start="grid": the grid once per model (one call), then per search one call for the
    # current command (the grid start is seeded from the table) and one for the poll.
    hj = make_searcher("hjps", model, mesh=1.0, precision=1.0)
    assert model.batches == [len(hj.grid.z[hj.grid.z[:, 1] >= 0])]
    model.batches.clear()
    r = hj.search(t, cur, 1.0, 0.0)
    assert model.batches == [1, 8] and r.n_calls == 2 and r.n_evals == 9
    make_searcher("gps", model)  # the same model: its grid is not built again
    assert model.batches == [1, 8]
    model.batches.clear()
    mc = make_searcher("mc", model).search(0.9, cur, 1.0, 0.0)
    assert model.batches == [1, 50] and mc.n_calls == 2
    model.batches.clear()
    ms = make_searcher("map", model)
    n_build = len(model.batches)
    assert sum(model.batches) == ms.map.n_gaits and max(model.batches) <= 4096  # map, once
    r = ms.search(0.9, cur, 1.0, 0.0)
    search_batches = model.batches[n_build:]
    assert len(search_batches) == r.n_calls <= ms.max_iterations == 3
    per_start = 1 + len(ms.step_scales)  # the Newton step and its scaled copies
    assert all(b <= ms.keep * per_start for b in search_batches[1:])
    assert sum(search_batches) == r.n_evals <= (4 + 2 * (ms.n_starts + ms.n_nearest)
                                                + ms.keep * per_start * (ms.max_iterations - 1))
    model.batches.clear()
    r2 = make_searcher("map", model).search(0.9, cur, 1.0, 0.0)  # map cached per model
    assert len(model.batches) == r2.n_calls


def test_evaluated_points_are_cached_within_a_search():
    model = SurfaceModel()
    # without the speculative poll, whose forgotten points are evaluated but not counted
    s = make_searcher("gps", model, speculative_poll=False)
    model.batches.clear()  # the start grid's build
    r = s.search(1.0, np.array([20.0, 20.0, 1.0, 0.0]), 0.95, 0.05)
    assert sum(model.batches) == r.n_evals
    assert r.n_evals < 8 * r.n_iterations + 4 * r.n_calls  # far fewer than without the cache
    model.batches.clear()
    r2 = make_searcher("gps", model).search(1.0, np.array([20.0, 20.0, 1.0, 0.0]), 0.95, 0.05)
    assert r2.n_evals == r.n_evals and sum(model.batches) >= r2.n_evals and r2.n_calls <= r.n_calls


class LinearModel:
    """T = c . (s, p, f, o) on the positive half (mirror for the negative half)."""

    C = np.array([0.01, 0.008, 0.3, 0.5])

    def mean_thrust_n(self, gaits):
        g = gait_mod.check_gaits(gaits, attainable=True)
        pos, sign = gait_mod.fold(g)
        return sign * (pos @ self.C)


def test_map_interpolation_is_exact_for_a_linear_surface_away_from_the_lines():
    mp = make_searcher("map", LinearModel()).map
    rng = np.random.default_rng(0)
    # region whose grid cells and difference neighbours are all attainable
    z = rng.uniform([1.0, 1.0, 6.2, -2.5], [9.0, 7.0, 8.0, 5.0], size=(200, 4))
    thrust, grad = mp.interpolate(z)
    np.testing.assert_allclose(thrust, gait_mod.from_normalised(z) @ LinearModel.C, atol=1e-12)
    np.testing.assert_allclose(grad, np.broadcast_to(LinearModel.C * gait_mod.STEP_SIZES, grad.shape),
                               atol=1e-12)


def test_map_on_a_linear_surface_lands_on_the_nearest_level_set_point():
    # For a linear T and w_t |g| > w_k the optimum is the point of the level set nearest
    # the current gait: z_c + (T* - T(z_c)) g / |g|^2 (closed form, inside the domain).
    s = make_searcher("map", LinearModel())
    cur = np.array([20.0, 15.0, 0.9, 0.0])
    g = LinearModel.C * gait_mod.STEP_SIZES  # N per step
    target = float(cur @ LinearModel.C) + 0.1
    expect = gait_mod.from_normalised(gait_mod.to_normalised(cur)[0] + 0.1 * g / (g @ g))
    r = s.search(target, cur, 0.95, 0.05)
    np.testing.assert_allclose(r.gait, expect, atol=1e-9)
    assert r.thrust_loss_n < 1e-12


class FingerprintedLinear(LinearModel):
    """:class:`LinearModel` that names itself, so its map may be cached on disk."""

    def __init__(self):
        self.calls = 0

    def fingerprint(self):
        return "linear-test-surface"

    def mean_thrust_n(self, gaits):
        self.calls += 1
        return super().mean_thrust_n(gaits)


def test_map_disk_cache_gives_the_same_map_without_forward_calls(tmp_path, monkeypatch):
    from finsim.controllers.inverse.thrust_map import ThrustMap, thrust_map

    monkeypatch.setenv("FINSIM_CACHE_DIR", str(tmp_path))
    first = FingerprintedLinear()
    built = thrust_map(first)
    assert first.calls > 0 and not built.from_disk
    assert len(list((tmp_path / "maps").glob("map-*.npz"))) == 1
    second = FingerprintedLinear()
    loaded = thrust_map(second)
    assert second.calls == 0 and loaded.from_disk
    np.testing.assert_array_equal(loaded.grid_thrust_n, built.grid_thrust_n)
    np.testing.assert_array_equal(loaded.z, built.z)
    # another fingerprint, or the cache turned off: built again
    monkeypatch.setenv("FINSIM_CACHE_DIR", "")
    third = FingerprintedLinear()
    assert not ThrustMap(third).from_disk and third.calls > 0


def test_map_kernel_option_is_a_bool_or_none():
    with pytest.raises(ValueError, match=r"kernel = 'false': must be True, False or None"):
        make_searcher("map", SurfaceModel(), kernel="false")
    assert make_searcher("map", SurfaceModel(), kernel=False).kernel is False
