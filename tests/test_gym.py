"""The Gymnasium environments (finsim.gym): registration, check_env, the action map onto
valid gaits, rgb_array frames. Skipped only when the 'gym' extra is not installed."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="needs gymnasium (extra 'gym')")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import finsim.gym  # noqa: E402
from finsim import gait as gait_mod  # noqa: E402
from finsim.gym.uuv import motor_command  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("env_id", sorted(finsim.gym.ENV_IDS))
def test_make_and_check_env_pass(env_id):
    env = gymnasium.make(env_id, episode_cycles=3)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()


def test_episode_ends_by_truncation_after_episode_cycles():
    env = gymnasium.make("finsim/UUVReach-v0", episode_cycles=3)
    env.reset(seed=1)
    flags = [env.step(env.action_space.sample())[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_same_seed_same_observations():
    def run(seed):
        env = gymnasium.make("finsim/UUVReach-v0", episode_cycles=3)
        env.action_space.seed(5)
        obs = [env.reset(seed=seed)[0]]
        obs += [env.step(env.action_space.sample())[0] for _ in range(2)]
        return np.array(obs)

    np.testing.assert_array_equal(run(2), run(2))


def test_box_action_maps_onto_valid_gaits_only():
    rng = np.random.default_rng(0)
    corners = np.array(np.meshgrid(*[(-1.0, 1.0)] * 4)).reshape(4, -1).T
    actions = np.vstack([corners, rng.uniform(-1, 1, (200, 4)), [[-1.0, 0.0, 0.5, -0.2]]])
    env = gymnasium.make("finsim/UUVReach-v0", episode_cycles=2).unwrapped
    for a in actions:
        np.testing.assert_allclose(env.action_to_suite(a), motor_command(a))
        motor = gait_mod.project_motor(motor_command(a))
        gait_mod.check_gaits(gait_mod.from_motor(motor), attainable=True)
    np.testing.assert_allclose(motor_command(-np.ones(4)), gait_mod.MOTOR_LOWER)
    np.testing.assert_allclose(motor_command(np.ones(4)), gait_mod.MOTOR_UPPER)


def test_bad_render_mode_is_a_named_error():
    with pytest.raises(ValueError, match="render_mode"):
        finsim.gym.UUVGymEnv(render_mode="human")


def _gl_backend():
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    if ctypes.util.find_library("EGL"):
        return "egl"
    return None


@pytest.mark.render
@pytest.mark.skipif(_gl_backend() is None, reason="no OpenGL backend: install libosmesa6 or EGL")
def test_rgb_array_returns_frames():
    # A fresh process: MuJoCo fixes its GL backend at import (finsim.glbackend).
    code = ("import gymnasium, finsim.gym\n"
            "env = gymnasium.make('finsim/UUVReach-v0', render_mode='rgb_array', width=96,"
            " height=64, episode_cycles=2)\n"
            "env.reset(seed=0); env.step(env.action_space.sample()); f = env.render()\n"
            "assert f.shape == (64, 96, 3) and f.dtype.name == 'uint8' and f.std() > 1, f.shape\n"
            "env.close(); print('ok')\n")
    env = dict(os.environ, MUJOCO_GL=_gl_backend(), PYOPENGL_PLATFORM=_gl_backend(),
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]
