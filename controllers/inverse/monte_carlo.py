"""Monte Carlo inverse search (paper, "Monte Carlo Approach").

Step of the data flow: thrust request -> **inverse model** -> next gait.

``n`` gaits are drawn uniformly (in volume) from a 4-ball around the current gait in the
normalised space, and the one with the lowest loss wins. The paper takes the radius
``a = d_t / 10`` with ``d_t = |T_target - T(current)|`` and does not give units.

Calibration (finsim's choice): in step-size units ``d_t / 10`` is tiny (a 0.3 N gap
would give a ball of 0.03 steps, which cannot reach the target). finsim keeps the
proportionality and sets ``a = radius_steps_per_n * d_t`` with
``radius_steps_per_n = 10`` steps per newton, plus a floor ``min_radius_steps = 0.5``.
Reason: the thrust surface of the two-fin vehicle rises from 0 to about 1.3 N across
roughly 8-11 steps of stroke or pitch amplitude, i.e. about 0.1-0.2 N per step, so a
gap of ``d_t`` needs a move of about 5-10 ``d_t`` steps; a radius of ``10 d_t`` contains
it along the steepest direction. (It is the paper's ``d_t / 10`` read with ``d_t`` in
centinewtons.) The floor keeps a useful ball when the current thrust is already close.

Samples outside the domain are projected onto it (``finsim.gait.project_motor``; the
ball lies in motor space, so a sample may reverse the pitch and with it the thrust).
The current gait (its projection) is always a candidate. Calls: one for the current
gait (its thrust sets the radius), one batched call for the ``n`` samples.
"""

from __future__ import annotations

import numpy as np

from finsim.controllers.inverse.base import Searcher, check_positive
from finsim.controllers.inverse.loss import Objective, project_z


def uniform_ball(rng: np.random.Generator, n: int, dim: int, radius: float) -> np.ndarray:
    """``n`` points uniform in volume in the ``dim``-ball of ``radius``, shape ``(n, dim)``."""
    v = rng.standard_normal((n, dim))
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)
    r = radius * rng.random(n) ** (1.0 / dim)
    return v * r[:, None]


class MonteCarloSearcher(Searcher):
    """Monte Carlo search ("mc").

    Options: ``n_samples`` (50), ``radius_steps_per_n`` (10 steps per N),
    ``min_radius_steps`` (0.5 steps), plus the common options of :class:`Searcher`.
    """

    name = "mc"

    def __init__(self, forward_model, n_samples: int = 50, radius_steps_per_n: float = 10.0,
                 min_radius_steps: float = 0.5, **common):
        super().__init__(forward_model, **common)
        self.n_samples = check_positive("n_samples", n_samples, integer=True)
        self.radius_steps_per_n = check_positive("radius_steps_per_n", radius_steps_per_n)
        self.min_radius_steps = check_positive("min_radius_steps", min_radius_steps,
                                               allow_zero=True)

    def radius_steps(self, thrust_gap_n: float) -> float:
        """Ball radius, steps, for a thrust gap ``d_t`` in N."""
        return max(self.radius_steps_per_n * abs(float(thrust_gap_n)), self.min_radius_steps)

    def _run(self, obj: Objective, rng: np.random.Generator):
        _, thrust, _, _, _ = obj.terms(obj.z_start[None])
        a = self.radius_steps(obj.target_n - thrust[0])
        z = project_z(obj.z_start + uniform_ball(rng, self.n_samples, 4, a))
        cand = np.vstack([obj.z_start[None], z])  # (n + 1, 4)
        loss = obj.evaluate(cand)
        return cand[int(np.argmin(loss))], 1
