"""The ``uuv`` suite tasks (:mod:`finsim.suite.uuv`) as a Gymnasium environment.

Step of the data flow: the whole loop, for a policy. One ``step`` is one flapping cycle.

Action (``Box(-1, 1)``, float32, mapped affinely onto the suite's action box, so every
action is run and the plant only sees valid gaits):

``task="reach"``: ``a (4,)`` -> motor command ``lo + (a + 1) / 2 (hi - lo)`` with
``lo, hi = finsim.gait.MOTOR_LOWER, MOTOR_UPPER``, then the attainability projection:

=====  ==========================  ====  ====  ====================  =====
index  name                        min   max   maps onto             unit
=====  ==========================  ====  ====  ====================  =====
0      stroke_amp_deg              -1    1     0 .. 55               deg
1      pitch_amp_deg (signed)      -1    1     -55 .. 55             deg
2      flap_freq_hz                -1    1     0.75 .. 2.0           Hz
3      offset_cycles               -1    1     -0.0625 .. 0.125      cycle
=====  ==========================  ====  ====  ====================  =====

``task="thrust"``: ``a (1,)`` -> thrust request ``1.2 a`` N.

Observation (``Box(-inf, inf, (10,))``, float64; the suite's observations in order):

=====  ======================  =====
index  name                    unit
=====  ======================  =====
0      position_m              m
1      velocity_m_s            m/s
2      estimate_position_m     m
3      estimate_velocity_m_s   m/s
4      target_m                m
5-8    gait_motor              deg, deg, Hz, cycle
9      thrust_n                N
=====  ======================  =====

Reward: the suite task's (1 within the hold radius of the target, Gaussian fall-off).
Episodes end by truncation after ``episode_cycles`` cycles (``terminated`` is never true).
``render_mode="rgb_array"`` returns ``(height, width, 3)`` uint8 frames of the scene's
``side`` camera through MuJoCo's headless backend (:mod:`finsim.glbackend`: OSMesa, else EGL).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from finsim import gait as gait_mod
from finsim.suite import load
from finsim.suite import uuv as suite_uuv


class UUVGymEnv(gymnasium.Env):
    """Gymnasium view of ``finsim.suite.load("uuv", task)``.

    Args:
      task: ``"reach"`` or ``"thrust"``.
      render_mode: ``None`` or ``"rgb_array"``.
      width, height: frame size for ``rgb_array``, px.
      **task_kwargs: fields of :class:`finsim.suite.uuv.TaskConfig` (and ``forward_model``).

    Raises:
      ValueError: unknown task or render mode, or a bad task keyword (named).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, task: str = "reach", render_mode: str | None = None,
                 width: int = 320, height: int = 240, **task_kwargs: Any):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: must be None or 'rgb_array'")
        if "random" in task_kwargs:
            raise ValueError("random: seed the environment with reset(seed=...)")
        self._env = load("uuv", task, task_kwargs=task_kwargs)
        self.task = task
        self.render_mode = render_mode
        self._size = (int(height), int(width))
        spec = self._env.action_spec()
        self._lo = np.asarray(spec.minimum, dtype=np.float64) * np.ones(spec.shape)
        self._hi = np.asarray(spec.maximum, dtype=np.float64) * np.ones(spec.shape)
        self.action_space = spaces.Box(-1.0, 1.0, shape=spec.shape, dtype=np.float32)
        n = sum(suite_uuv.OBSERVATIONS.values())
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)

    @property
    def dm_env(self):
        """The wrapped ``dm_control.rl.control.Environment``."""
        return self._env

    def action_to_suite(self, action) -> np.ndarray:
        """The suite action (motor command or thrust request) of a Box action."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self._lo.shape), -1.0, 1.0)
        return self._lo + 0.5 * (a + 1.0) * (self._hi - self._lo)

    @staticmethod
    def _flat(observation) -> np.ndarray:
        return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in observation.values()])

    def _info(self) -> dict:
        physics = self._env.physics
        return {"true_position_m": physics.hull_position_m(),
                "true_velocity_m_s": physics.hull_velocity_m_s(),
                "time_s": physics.plant.time_s}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.task.random.seed(seed)  # the task's RandomState: targets and noise
        ts = self._env.reset()
        return self._flat(ts.observation), self._info()

    def step(self, action):
        ts = self._env.step(self.action_to_suite(action))
        obs = self._flat(ts.observation)
        truncated = bool(ts.last())  # the suite ends episodes as a time limit (discount 1)
        return obs, float(ts.reward), False, truncated, self._info()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        h, w = self._size
        return self._env.physics.render(height=h, width=w, camera_id="side")

    def close(self):
        self._env.close()


def motor_command(action) -> np.ndarray:
    """The motor command ``(4,)`` a reach Box action ``(4,)`` in ``[-1, 1]`` maps onto."""
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(4), -1.0, 1.0)
    lo, hi = gait_mod.MOTOR_LOWER, gait_mod.MOTOR_UPPER
    return lo + 0.5 * (a + 1.0) * (hi - lo)
