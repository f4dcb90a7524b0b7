"""Requests that reverse the thrust direction (the closed loop's braking cycles).

Reversals are priced and searched in motor space (``finsim.gait.to_motor``): the reverse
gait ``(-s, -p, f, -o)`` is the command ``(s, -p, f, o)``, so the cheapest reversal is a
pitch flip. The surface of ``test_inverse.SurfaceModel`` has no thrust along either
amplitude axis alone, like the real fin, and is odd in the pitch amplitude.
"""

from __future__ import annotations

import numpy as np
import pytest

from finsim.controllers.inverse import make_searcher
from finsim.controllers.inverse.loss import Objective
from finsim import gait as gait_mod
from test_inverse import SurfaceModel, true_thrust

CURRENT = np.array([40.0, 30.0, 1.25, 0.0625])  # a forward gait, thrust ~ +0.69 N
FULL = np.array([46.0, 34.0, 1.5, 0.0625])  # thrust ~ +1.19 N, the PID's saturated request
STEPS = gait_mod.STEP_SIZES


def test_start_gaits_give_the_documented_thrust():
    assert true_thrust(CURRENT) == pytest.approx(0.69, abs=0.01)
    assert true_thrust(FULL) == pytest.approx(1.19, abs=0.01)


def test_pitch_flip_costs_twice_the_pitch_amplitude_in_steps():
    # Closed form: the mirror of (s, p, f, o) is the command (s, -p, f, o), L_k = 2 p / s_p.
    rev = gait_mod.mirror(CURRENT)
    assert gait_mod.kinematic_loss(CURRENT, rev)[0] == pytest.approx(2 * 30.0 / STEPS[1], rel=1e-12)
    # The paper-space distance (through the zero-amplitude corner) would be larger.
    paper = np.linalg.norm((rev[0] - CURRENT) / STEPS)
    assert paper == pytest.approx(np.sqrt(16.0**2 + 12.0**2 + 5.0**2), rel=1e-12)
    assert gait_mod.kinematic_loss(CURRENT, rev)[0] < paper


def test_objective_prices_the_reversal_as_the_pitch_flip():
    t0 = true_thrust(CURRENT)
    obj = Objective(SurfaceModel(), -t0, CURRENT, 0.95, 0.05)
    # Every search starts at the current command itself: no corner, no fold.
    np.testing.assert_allclose(obj.z_start, CURRENT / STEPS)
    flip = gait_mod.to_normalised(gait_mod.to_motor(gait_mod.mirror(CURRENT)))
    loss, thrust, lt, lk, _ = obj.terms(flip)
    assert thrust[0] == pytest.approx(-t0, rel=1e-12)  # the paper's -T symmetry
    assert lt[0] == pytest.approx(0.0, abs=1e-12)
    assert lk[0] == pytest.approx(12.0, rel=1e-12)
    assert loss[0] == pytest.approx(0.05 * 12.0, rel=1e-12)
    r = obj.result(flip[0], "test")
    np.testing.assert_allclose(r.gait, gait_mod.mirror(CURRENT)[0])


@pytest.mark.parametrize("name", ["mc", "hjps", "gps", "map"])
@pytest.mark.parametrize("target_n", [-0.4, -0.8, -1.2])
def test_thrust_only_reversal_reaches_the_target(name, target_n):
    s = make_searcher(name, SurfaceModel())
    r = s.search(target_n, CURRENT, 1.0, 0.0, rng=np.random.default_rng(0))
    assert r.gait[0] <= 0 and r.gait[1] <= 0
    # MC samples a ball of 10 d_t steps around the current command: the pitch flip is
    # 12 steps long, so few of its 50 samples land near the target (no local refinement).
    tol = 0.25 if name == "mc" else 0.01
    assert abs(true_thrust(r.gait) - target_n) < tol


# Powell is left out: its first line minimisation runs along the stroke axis and stops
# at stroke 0 (zero thrust, lower loss), where no pitch move has thrust: a property of
# the peer method, reported in docs/benchmarks.md, not of the motor-space objective.
@pytest.mark.parametrize("name", ["mc", "hjps", "gps", "map", "nelder-mead"])
@pytest.mark.parametrize("w_t", [0.9, 0.95])
def test_weighted_full_reversal_leaves_no_stall(name, w_t):
    # +1.2 N -> -1.2 N: the answer must reverse the thrust (the old rule answered ~0 N).
    opts = {"max_evals": 100} if name == "nelder-mead" else {}
    s = make_searcher(name, SurfaceModel(), **opts)
    r = s.search(-1.2, FULL, w_t, 1.0 - w_t, rng=np.random.default_rng(1))
    assert r.thrust_n < -0.9
    assert r.gait[0] <= 0 and r.gait[1] <= 0
    assert r.thrust_n == pytest.approx(true_thrust(r.gait), abs=1e-12)
    # Never dearer than the plain pitch flip of the current gait, which gives -1.19 N.
    flip = gait_mod.mirror(FULL)
    flip_loss = w_t * abs(-1.2 - true_thrust(flip)) + (1 - w_t) * gait_mod.kinematic_loss(FULL, flip)[0]
    assert r.loss <= flip_loss + 0.3


def test_gps_leaves_the_zero_amplitude_corner_where_hjps_stays():
    # From the corner, -stroke projects back onto the corner (a null move) and +stroke or
    # +-pitch alone give no thrust: HJPS's poll fails at every mesh size. GPS's
    # Algorithm 2 sums the real directions (+stroke, +pitch, ...) and finds thrust.
    # Both start at the corner itself (start="current"): only Algorithm 2 differs.
    corner = np.array([0.0, 0.0, 1.25, 0.0])
    model = SurfaceModel()
    hj = make_searcher("hjps", model, start="current").search(0.8, corner, 0.99, 0.01)
    gps = make_searcher("gps", model, start="current").search(0.8, corner, 0.99, 0.01)
    assert hj.gait[0] == 0 and hj.gait[1] == 0 and hj.thrust_n == 0
    assert gps.thrust_n > 0.4 and gps.loss < hj.loss
    # With finsim's default start (the grid among the candidates) HJPS leaves it too.
    hj_grid = make_searcher("hjps", model).search(0.8, corner, 0.99, 0.01)
    assert hj_grid.thrust_n > 0.4 and hj_grid.loss < hj.loss - 0.3


def test_reversal_start_is_the_pitch_flip_when_its_loss_is_lower():
    from finsim.controllers.inverse.base import choose_start

    obj = Objective(SurfaceModel(), -1.2, FULL, 0.95, 0.05)
    choose_start(obj)
    flip = gait_mod.to_normalised(gait_mod.to_motor(gait_mod.mirror(FULL)))[0]
    np.testing.assert_allclose(obj.z_start, flip)
    # A heavy kinematic weight prices the flip (2 p / s_p = 13.6 steps) out: no change.
    heavy = Objective(SurfaceModel(), -1.2, FULL, 0.1, 0.9)
    choose_start(heavy)
    np.testing.assert_allclose(heavy.z_start, FULL / STEPS)
    # Same sign as the command: nothing evaluated, nothing changed.
    same = Objective(SurfaceModel(), 0.5, FULL, 0.95, 0.05)
    choose_start(same)
    assert same.n_calls == 0


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["surrogate", "blade-element"])
@pytest.mark.parametrize("name", ["mc", "hjps", "gps", "map"])
def test_every_searcher_reverses_in_the_closed_loop_on_both_plants(plant, name):
    # Walk targets 0.66, 0.12, 1.05, 1.76 m (seed 3): the PID brakes and reverses; every
    # large request (|T| >= 0.6 N) is answered by a gait of the request's sign, and the
    # reverse requests reach the saturated -1.2 N region.
    from finsim import experiment as cl
    from finsim import surrogate

    cfg = cl.ClosedLoopConfig(n_targets=4, cycles_per_target=15, plant=plant, seed=3)
    rows = list(cl.iter_closed_loop(cfg, name, 0.95, forward_model=surrogate.load_default()))
    req = np.array([r["thrust_request_n"] for r in rows])
    pred = np.array([r["thrust_pred_n"] for r in rows])
    big = np.abs(req) >= 0.6
    assert (req <= -0.6).sum() >= 5 and (req >= 0.6).sum() >= 5
    np.testing.assert_array_equal(np.sign(pred[big]), np.sign(req[big]))
    assert pred.min() < -1.0


def test_free_turn_pricing_measures_l_k_from_the_flipped_command():
    # The paper's symmetry read literally: the exact mirror costs nothing in L_k.
    obj = Objective(SurfaceModel(), -true_thrust(FULL), FULL, 0.95, 0.05, reversal="free-turn")
    flip = gait_mod.to_normalised(gait_mod.to_motor(gait_mod.mirror(FULL)))
    _, _, lt, lk, _ = obj.terms(flip)
    assert lk[0] == 0.0 and lt[0] == pytest.approx(0.0, abs=1e-12)
    r = make_searcher("gps", SurfaceModel(), reversal="free-turn").search(-1.2, FULL, 0.95, 0.05)
    assert r.thrust_n < -1.1 and r.kinematic_loss < 3.0
    with pytest.raises(ValueError, match="reversal = 'free'"):
        make_searcher("gps", SurfaceModel(), reversal="free")


def test_map_makes_at_most_three_calls_on_signed_chains_with_reversals():
    # The own searcher's bound (issue 13): the reversal's pitch flip shares the first call.
    model = SurfaceModel()
    s = make_searcher("map", model)
    rng = np.random.default_rng(4)
    for w_t in (0.9, 0.95, 1.0):
        cur, n_rev = CURRENT.copy(), 0
        for target in rng.uniform(-1.2, 1.2, size=40):
            n_rev += np.sign(target) != np.sign(cur[1])
            model.batches.clear()
            r = s.search(float(target), cur, w_t, 1 - w_t)
            assert r.n_calls == len(model.batches) <= 3
            cur = r.gait
        assert n_rev >= 10  # the chain does reverse, often
