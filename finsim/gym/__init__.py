"""Gymnasium environments of finsim: ``import finsim.gym`` registers them.

Step of the data flow: the whole loop, for a policy (as :mod:`finsim.suite`, which these
wrap). Ids:

* ``finsim/UUVReach-v0``: the action is the next gait (:class:`finsim.gym.uuv.UUVGymEnv`
  with ``task="reach"``);
* ``finsim/UUVThrust-v0``: the action is a thrust request, the inverse model inside
  (``task="thrust"``), so a policy can replace the PID.

>>> import gymnasium
>>> import finsim.gym
>>> env = gymnasium.make("finsim/UUVReach-v0", episode_cycles=3)
>>> obs, info = env.reset(seed=0)
>>> obs.shape
(10,)

Needs the ``gym`` extra (``pip install finsim[gym]``).
"""

from __future__ import annotations

import gymnasium

from finsim.gym.uuv import UUVGymEnv

__all__ = ["UUVGymEnv", "ENV_IDS"]

ENV_IDS = {"finsim/UUVReach-v0": "reach", "finsim/UUVThrust-v0": "thrust"}

for _env_id, _task in ENV_IDS.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(id=_env_id, entry_point="finsim.gym.uuv:UUVGymEnv",
                           kwargs={"task": _task})
