"""Start points of the pattern searches (controllers/inverse/starts.py)."""

from __future__ import annotations

import numpy as np
import pytest

from finsim import gait as gait_mod
from finsim.controllers.inverse import make_searcher
from finsim.controllers.inverse.loss import Objective
from finsim.controllers.inverse.starts import StartGrid, check_start, grid_start, start_grid
from finsim.controllers.inverse.base import reversal_flip

from test_inverse import SurfaceModel


@pytest.fixture(scope="module")
def lstm():
    from finsim.surrogate import load_default

    return load_default()


def test_grid_is_the_projected_experimental_grid_in_both_halves_with_odd_thrust():
    model = SurfaceModel()
    grid = StartGrid(model)
    motor = gait_mod.from_normalised(grid.z)
    positive = motor[motor[:, 1] >= 0]
    expected = np.unique(np.round(gait_mod.project_motor(gait_mod.experimental_grid()), 12), axis=0)
    np.testing.assert_allclose(positive, expected, atol=1e-12)
    assert np.all(gait_mod.is_attainable(gait_mod.from_motor(motor)))
    # every command of non-zero pitch has its pitch flip, with the thrust negated (the
    # paper's symmetry); zero pitch appears once
    key = {tuple(np.round(m, 9)): t for m, t in zip(motor, grid.thrust_n)}
    assert len(key) == len(motor)
    for m, t in zip(positive, grid.thrust_n[motor[:, 1] >= 0]):
        if m[1] > 0:
            assert key[tuple(np.round(m * [1, -1, 1, 1], 9))] == -t
    # and the thrust is the model's own value
    np.testing.assert_array_equal(grid.thrust_n[motor[:, 1] >= 0], model.positive(positive))
    assert len(motor) == len(positive) + np.count_nonzero(positive[:, 1] > 0)


def test_grid_losses_are_the_objective_losses():
    model = SurfaceModel()
    grid = StartGrid(model)
    obj = Objective(model, -0.7, np.array([30.0, 20.0, 1.25, 0.0]), 0.9, 0.1)
    np.testing.assert_allclose(grid.losses(obj), obj.evaluate(grid.z), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("target_n, w_t", [(0.8, 0.95), (-0.8, 0.95), (1.2, 1.0), (0.3, 0.1)])
def test_grid_start_is_the_lowest_loss_candidate(target_n, w_t):
    model = SurfaceModel()
    grid = StartGrid(model)
    current = np.array([5.0, 25.0, 1.5, 0.0625])
    obj = Objective(model, target_n, current, w_t, 1.0 - w_t)
    flip = reversal_flip(obj)
    cands = [obj.z_start] + ([] if flip is None else [flip]) + list(grid.z)
    best = min(float(obj.evaluate(np.asarray(c)[None])[0]) for c in cands)
    fresh = Objective(model, target_n, current, w_t, 1.0 - w_t)
    grid_start(fresh, grid, reversal_flip(fresh))
    assert float(fresh.evaluate(fresh.z_start[None])[0]) == pytest.approx(best, abs=1e-12)


def test_heavy_kinematic_weight_keeps_the_current_gait():
    # At w_k = 0.9 any grid gait is a move of >= 1 step (0.9 of loss) against a thrust
    # error of at most 0.1 * 1.2 N: the start stays at the current command.
    model = SurfaceModel()
    current = np.array([23.0, 17.0, 1.3, 0.01])
    obj = Objective(model, 1.2, current, 0.1, 0.9)
    grid_start(obj, start_grid(model), reversal_flip(obj))
    np.testing.assert_array_equal(obj.z_start, gait_mod.to_normalised(current)[0])


def test_start_grid_is_built_once_per_model():
    model = SurfaceModel()
    assert start_grid(model) is start_grid(model)
    assert start_grid(SurfaceModel()) is not start_grid(model)


def test_unknown_start_is_named():
    with pytest.raises(ValueError, match=r"start = 'best': unknown; choose from \['grid', 'current'\]"):
        check_start("best")
    with pytest.raises(ValueError, match="start = 'nowhere'"):
        make_searcher("gps", SurfaceModel(), start="nowhere")


# Two stalls recorded in the closed loop on the shipped LSTM (seed 0, 2026-12-16), where
# a local start cannot leave a near-zero-thrust gait: HJPS at w_t = 1 on the zero-stroke
# line beyond the pitch servo's reach, GPS at w_t = 0.95 on a weak reverse gait.
STALLS = [
    ("hjps", np.array([0.0, 44.53125, 1.171875, -0.034375]), 1.2, 1.0),
    ("gps", np.array([-12.625, -23.0, 2.0, -0.05]), 1.2, 0.95),
    ("hjps", np.array([-3.75, -11.75, 1.390625, -0.125]), 1.2, 0.95),
]


@pytest.mark.parametrize("name, current, target_n, w_t", STALLS)
def test_recorded_stalls_are_left_with_the_grid_start(lstm, name, current, target_n, w_t):
    local = make_searcher(name, lstm, start="current").search(target_n, current, w_t, 1.0 - w_t)
    grid = make_searcher(name, lstm).search(target_n, current, w_t, 1.0 - w_t)
    assert abs(local.thrust_n) < 0.1  # the stall: a large request answered by ~no thrust
    assert grid.thrust_n > 0.6 and grid.loss < local.loss
    assert np.all(gait_mod.is_attainable(grid.gait[None]))


def test_grid_power_is_evaluated_at_its_first_use_and_a_failing_power_model_is_tolerated():
    model = SurfaceModel(with_power=True)
    grid = StartGrid(model)
    n_grid = len(model.batches)
    assert n_grid == 1  # thrust only: no power until a request weighs efficiency
    s = make_searcher("gps", model)
    s.search(0.8, np.array([30.0, 20.0, 1.25, 0.0]), 0.9, 0.1)
    assert not s.grid._power_tried  # w_e = 0: the power was never asked
    r = s.search(0.8, np.array([30.0, 20.0, 1.25, 0.0]), 0.8, 0.1, 0.1)
    assert s.grid.power_w is not None and s.grid.power_w.shape == s.grid.thrust_n.shape
    assert not s.grid.z.flags.writeable and not s.grid.thrust_n.flags.writeable
    assert np.isfinite(r.loss) and r.efficiency_loss > 0

    class BadPower(SurfaceModel):
        def mean_power_w(self, gaits):
            raise ValueError("no power model for these gaits")

    bad = StartGrid(BadPower())
    assert bad.power_w is None  # declared but unavailable: ranked without L_e, as the map does
    assert grid is not bad
