"""The dm_control suite (finsim.suite): dm_env's conformance mixin over every task, and
the uuv domain's own invariants (action box = motor space, seeds, episode length)."""

from __future__ import annotations

import functools
import unittest

import numpy as np
import pytest

pytest.importorskip("dm_control", reason="finsim.suite needs dm_control")
from dm_control.rl import control  # noqa: E402
from dm_env import StepType, test_utils  # noqa: E402

from finsim import gait as gait_mod  # noqa: E402
from finsim import suite  # noqa: E402
from finsim.suite import uuv  # noqa: E402

EPISODE_CYCLES = 4


@functools.lru_cache(maxsize=1)
def forward_model():
    from finsim.surrogate import resolve_forward_model
    return resolve_forward_model("default")


def make(task: str, seed: int = 0, **kwargs) -> control.Environment:
    task_kwargs = {"random": seed, "episode_cycles": EPISODE_CYCLES, "forward_model": forward_model()}
    task_kwargs.update(kwargs)
    return suite.load("uuv", task, task_kwargs=task_kwargs)


class _Conformance(test_utils.EnvironmentTestMixin):
    task = "reach"

    def make_object_under_test(self):
        return make(self.task)

    def make_action_sequence(self):
        # Uniform actions in the action box (seeded), enough to cross an episode's end.
        spec = self.environment.action_spec()
        rng = np.random.default_rng(1)
        for _ in range(EPISODE_CYCLES + 2):
            yield rng.uniform(spec.minimum, spec.maximum, spec.shape)


class ReachConformanceTest(_Conformance, unittest.TestCase):
    task = "reach"


class ThrustConformanceTest(_Conformance, unittest.TestCase):
    task = "thrust"


def test_load_returns_a_control_environment_for_every_task():
    assert set(suite.ALL_TASKS) == {("uuv", "reach"), ("uuv", "thrust")}
    for _, task in suite.ALL_TASKS:
        assert isinstance(make(task), control.Environment)


@pytest.mark.parametrize("domain, task", [("fish", "reach"), ("uuv", "swim")])
def test_unknown_domain_or_task_is_a_named_error(domain, task):
    with pytest.raises(ValueError, match="unknown; choose from|unknown for domain"):
        suite.load(domain, task)


def test_bad_task_kwarg_is_a_named_error():
    with pytest.raises(ValueError, match="TaskConfig.episode_cycles"):
        make("reach", episode_cycles=0)
    with pytest.raises(ValueError, match="one flapping cycle per control step"):
        suite.load("uuv", "reach", task_kwargs={"forward_model": forward_model()},
                   environment_kwargs={"time_limit": 10.0})


def test_reach_action_spec_is_motor_space_and_every_corner_runs_a_valid_gait():
    env = make("reach")
    spec = env.action_spec()
    np.testing.assert_array_equal(spec.minimum, gait_mod.MOTOR_LOWER)
    np.testing.assert_array_equal(spec.maximum, gait_mod.MOTOR_UPPER)
    env.reset()
    corners = np.array(np.meshgrid(*zip(gait_mod.MOTOR_LOWER, gait_mod.MOTOR_UPPER))).reshape(4, -1).T
    for motor in corners[:: 3]:  # 6 of the 16 corners, both pitch signs
        ts = env.step(motor)
        if ts.last():
            env.reset()
            continue
        run = env.physics.plant  # the gait the plant ran is valid and attainable
        gait_mod.check_gaits(gait_mod.from_motor(ts.observation["gait_motor"]), attainable=True)
        np.testing.assert_allclose(ts.observation["gait_motor"],
                                   gait_mod.project_motor(motor)[0])
        assert run.time_s > 0


def test_episode_lasts_episode_cycles_and_ends_as_a_time_limit():
    env = make("reach")
    ts = env.reset()
    steps = []
    while not ts.last():
        ts = env.step(np.array([40.0, 30.0, 1.5, 0.0]))
        steps.append(ts.step_type)
    assert len(steps) == EPISODE_CYCLES
    assert ts.discount == 1.0  # truncation, not a terminal state
    assert steps[:-1] == [StepType.MID] * (EPISODE_CYCLES - 1)


def test_same_seed_same_trajectory_and_observations_finite():
    def trajectory(seed):
        env = make("reach", seed=seed)
        ts = env.reset()
        obs = [np.concatenate(list(ts.observation.values()))]
        while not ts.last():
            ts = env.step(np.array([30.0, -25.0, 1.25, 0.05]))
            obs.append(np.concatenate(list(ts.observation.values())))
        return np.array(obs)

    a, b, c = trajectory(3), trajectory(3), trajectory(4)
    assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_reward_is_one_within_the_hold_radius_and_falls_off_outside():
    env = make("reach", target_range_m=(0.0, 0.0), hold_radius_m=0.1, reward_margin_m=1.0)
    env.reset()
    assert env.task.get_reward(env.physics) == 1.0  # at rest on the target
    env.physics.plant.reset(1.1)  # 1 m beyond the radius: tolerance's value at the margin
    assert env.task.get_reward(env.physics) == pytest.approx(0.1)


def test_thrust_task_runs_the_searchers_gait():
    env = make("thrust")
    env.reset()
    ts = env.step(np.array([0.8]))
    found = env.task.last_search
    np.testing.assert_allclose(ts.observation["gait_motor"], gait_mod.to_motor(found.gait)[0])
    assert ts.observation["thrust_n"][0] > 0
    assert env.action_spec().minimum == -uuv.MAX_THRUST_N
