"""The closed loop's target generator (finsim.experiment.targets) and its config fields."""

from __future__ import annotations

import numpy as np
import pytest

from finsim import experiment as cl
from finsim.experiment.targets import random_targets_m


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_walk_steps_stay_within_the_documented_bounds_and_range(seed):
    t = random_targets_m(np.random.default_rng(seed), 2000, 0.0, 10.0, step_min_m=0.25, step_max_m=1.0)
    steps = np.abs(np.diff(np.r_[0.0, t]))
    assert steps.min() >= 0.25 - 1e-12 and steps.max() <= 1.0 + 1e-12
    assert t.min() >= 0.0 and t.max() <= 10.0
    # a walk that bounces off both ends still covers the range
    assert t.min() < 1.0 and t.max() > 9.0


def test_walk_step_sizes_are_the_drawn_ones_with_the_sign_turned_at_the_bounds():
    # Same generator, same draws: sizes uniform in [min, max], then the signs.
    rng = np.random.default_rng(3)
    size = rng.uniform(0.25, 1.0, 50)
    t = random_targets_m(np.random.default_rng(3), 50, 0.0, 10.0)
    np.testing.assert_allclose(np.abs(np.diff(np.r_[0.0, t])), size, rtol=0, atol=1e-12)


def test_uniform_mode_is_independent_uniform_draws():
    t = random_targets_m(np.random.default_rng(5), 100, 0.0, 10.0, mode="uniform")
    np.testing.assert_array_equal(t, np.random.default_rng(5).uniform(0.0, 10.0, 100))


def test_config_targets_are_deterministic_and_default_to_the_walk():
    a, b = cl.ClosedLoopConfig(seed=4).targets_m(), cl.ClosedLoopConfig(seed=4).targets_m()
    np.testing.assert_array_equal(a, b)
    assert np.abs(np.diff(np.r_[0.0, a])).max() <= 1.0 + 1e-12
    u = cl.ClosedLoopConfig(seed=4, target_mode="uniform").targets_m()
    assert np.abs(np.diff(u)).mean() > 2.0  # the old experiment: jumps of ~3.3 m


@pytest.mark.parametrize("changes, match", [
    ({"target_mode": "steps"}, "target_mode = 'steps'"),
    ({"target_step_max_m": -1.0}, "target_step_max_m = -1.0"),
    ({"target_step_min_m": 2.0, "target_step_max_m": 1.0}, "target_step_min_m = 2.0"),
    ({"target_max_m": 1.5}, "narrower than twice target_step_max_m"),
    ({"target_min_m": 1.0}, "outside the target range"),
])
def test_bad_target_settings_are_named(changes, match):
    with pytest.raises(ValueError, match=match):
        cl.ClosedLoopConfig(**changes)


def test_searcher_options_reach_the_searcher_and_bad_ones_are_named():
    cfg = cl.config_from_dict({"searcher_options": {"mc": {"radius_steps_per_n": 30.0}}})
    assert cfg.options_for("mc") == {"radius_steps_per_n": 30.0} and cfg.options_for("gps") == {}
    from finsim.controllers.inverse import make_searcher
    from finsim.controllers.inverse.analytic import AnalyticThrustModel

    assert make_searcher("mc", AnalyticThrustModel(), **cfg.options_for("mc")).radius_steps_per_n == 30.0
    with pytest.raises(ValueError, match="unknown option 'radius'"):
        cl.ClosedLoopConfig(searcher_options=(("mc", "radius", 3.0),))
    with pytest.raises(ValueError, match="unknown searcher 'nope'"):
        cl.ClosedLoopConfig(searcher_options=(("nope", "mesh", 3.0),))
    with pytest.raises(ValueError, match="must be a finite number"):
        cl.ClosedLoopConfig(searcher_options=(("gps", "mesh", float("nan")),))


def test_pattern_start_reaches_hjps_and_gps_only_and_a_bad_one_is_named():
    cfg = cl.config_from_dict({"pattern_start": "current"})
    assert cfg.options_for("hjps") == {"start": "current"} == cfg.options_for("gps")
    assert cfg.options_for("mc") == {} and cfg.options_for("map") == {}
    assert cl.ClosedLoopConfig().options_for("gps") == {}  # "grid" is the searchers' default
    from finsim.controllers.inverse import make_searcher
    from finsim.controllers.inverse.analytic import AnalyticThrustModel

    s = make_searcher("gps", AnalyticThrustModel(), **cfg.options_for("gps"))
    assert s.start == "current" and s.grid is None
    with pytest.raises(ValueError, match=r"ClosedLoopConfig.pattern_start = 'local': unknown; choose from"):
        cl.ClosedLoopConfig(pattern_start="local")
    # the name-valued options have fields of their own; searcher_options says which
    for key, field in (("start", "pattern_start"), ("reversal", "reversal_pricing")):
        with pytest.raises(ValueError, match=f"gps.{key} = 'current': set {field} instead"):
            cl.config_from_dict({"searcher_options": {"gps": {key: "current"}}})
