"""finsim: MuJoCo physics-in-the-loop simulator for a two-fin flapping-fin UUV.

Data flows one way, one module per step:
gait (:mod:`finsim.gait`) -> motor histories (:mod:`finsim.motor`) -> hydrodynamics
(:mod:`finsim.hydro`, :mod:`finsim.tank`) or surrogate (:mod:`finsim.surrogate`) ->
thrust -> vehicle (:mod:`finsim.plant.mujoco_vehicle`) -> sensors -> estimator and PID
(:mod:`controllers`) -> thrust request -> inverse model (:mod:`controllers.inverse`)
-> next gait.
"""

__version__ = "0.1.0"
