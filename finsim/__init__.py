"""finsim: MuJoCo physics-in-the-loop simulator for a two-fin flapping-fin UUV.

Data flows one way, one module per step:
gait (:mod:`finsim.gait`) -> motor histories (:mod:`finsim.motor`) -> hydrodynamics
(:mod:`finsim.hydro`, :mod:`finsim.tank`) or surrogate (:mod:`finsim.surrogate`) ->
thrust -> plant (:mod:`finsim.plant`: the MuJoCo vehicle or a point mass) -> sensors ->
estimator and PID (:mod:`controllers`) -> thrust request -> inverse model
(:mod:`controllers.inverse`) -> next gait.

The experiments that run the loop are :mod:`finsim.experiment`; the ``finsim`` command is
:mod:`finsim.cli`. ``docs/architecture.md`` lists every module and what it may import.
"""

__version__ = "0.1.0"

from finsim.threads import pin_native_pools as _pin_native_pools  # noqa: E402

_pin_native_pools()  # one thread per native pool unless the environment asks (finsim/threads.py)
