"""Plants: the vehicle the closed loop drives, one flapping cycle per step.

Step of the data flow: thrust -> **vehicle** -> sensors. Every plant follows
:class:`finsim.plant.base.Plant` (``reset``, ``time_s``, ``position_m``,
``read_position_m``, ``step(gait) -> CycleObservation``, ``surge_parameters()``):

* :mod:`finsim.plant.mujoco_vehicle`: the MuJoCo vehicle (``UUVPhysics``, ``UUVEnv``),
  thrust from the surrogate's history or the blade-element forces of the fins' motion;
* :mod:`finsim.plant.point_mass`: a surge point mass, no MuJoCo.

:mod:`finsim.plant.mujoco_vehicle` is imported only by whoever needs it, so the
point-mass plant runs without loading MuJoCo.
"""

from __future__ import annotations

from typing import Final

from finsim.plant.base import (CycleObservation, Plant, PositionSensor, SurgeParameters,
                               check_whole_steps, steps_per_cycle, thrust_at_steps_n)
from finsim.plant.point_mass import PointMassPlant

# The closed loop's plant names: the two MuJoCo thrust sources and the point mass.
PLANTS: Final = ("surrogate", "blade-element", "point-mass")

__all__ = ["CycleObservation", "Plant", "PLANTS", "PointMassPlant", "PositionSensor",
           "SurgeParameters", "check_whole_steps", "steps_per_cycle", "thrust_at_steps_n"]
