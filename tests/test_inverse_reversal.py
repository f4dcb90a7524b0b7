"""Requests that reverse the thrust direction (the closed loop's braking cycles).

The surface of ``test_inverse.SurfaceModel`` has no thrust along either amplitude axis
alone, like the real fin; a search that started at the zero-amplitude corner would
see no change from any one-coordinate poll.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.inverse import make_searcher
from controllers.inverse.base import choose_start
from controllers.inverse.loss import Objective
from test_inverse import SurfaceModel, true_thrust

CURRENT = np.array([40.0, 30.0, 1.25, 0.0625])  # a forward gait, thrust ~ +1.2 N


@pytest.mark.parametrize("name", ["mc", "hjps", "gps", "map"])
@pytest.mark.parametrize("target_n", [-0.4, -0.8])
def test_thrust_only_reversal_reaches_the_target(name, target_n):
    s = make_searcher(name, SurfaceModel())
    r = s.search(target_n, CURRENT, 1.0, 0.0, rng=np.random.default_rng(0))
    assert r.gait[0] <= 0 and r.gait[1] <= 0
    tol = 0.05 if name == "mc" else 0.01
    assert abs(true_thrust(r.gait) - target_n) < tol


def test_reversal_starts_from_the_folded_current_gait_when_it_is_better():
    obj = Objective(SurfaceModel(), -0.8, CURRENT, 1.0, 0.0)
    corner = obj.z_start.copy()
    assert corner[0] == 0 and corner[1] == 0  # the projection of the mirrored gait
    choose_start(obj)
    # Thrust-only: the folded current gait (|T| ~ 1.2 N, loss ~0.4) beats the corner (0.8).
    np.testing.assert_allclose(obj.z_start, CURRENT / np.array([5.0, 5.0, 0.125, 0.025]))


def test_no_sign_change_keeps_the_start():
    obj = Objective(SurfaceModel(), 0.8, CURRENT, 0.95, 0.05)
    before = obj.z_start.copy()
    choose_start(obj)
    np.testing.assert_array_equal(obj.z_start, before)


def test_gps_leaves_the_zero_amplitude_corner_where_hjps_stays():
    # From the corner, -stroke and -pitch project back onto the corner (null moves) and
    # +stroke or +pitch alone give no thrust: HJPS's poll fails at every mesh size. GPS's
    # Algorithm 2 sums the real directions (+stroke, +pitch, ...) and finds thrust.
    corner = np.array([0.0, 0.0, 1.25, 0.0])
    model = SurfaceModel()
    hj = make_searcher("hjps", model).search(0.8, corner, 0.99, 0.01)
    gps = make_searcher("gps", model).search(0.8, corner, 0.99, 0.01)
    assert hj.gait[0] == 0 and hj.gait[1] == 0 and hj.thrust_n == 0
    assert gps.thrust_n > 0.4 and gps.loss < hj.loss
