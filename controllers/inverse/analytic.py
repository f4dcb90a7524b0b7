"""A smooth analytic gait-to-thrust surface for developing and smoke-testing searchers.

Step of the data flow: gait -> **toy forward model** -> thrust. Not physics: a stand-in
with the shape of the real surface (thrust grows with frequency squared, with stroke and
with pitch up to about 45 deg, and depends weakly on the offset) and the paper's
negative-thrust symmetry. ``finsim synthetic --model analytic`` uses it; the shipped
LSTM (``finsim.surrogate``) is the default.

Positive half (angles in deg, ``f`` in Hz, offset ``o`` in cycles)::

    T = 0.8 f^2 sin(s) sin(2 p) (1 + 0.5 cos(2 pi (o - 0.03))) / 1.5      (N)
    P = 0.3 f^3 ((s / 55)^2 + 0.3 (p / 55)^2) + 0.01                      (W)

The attainable maximum is about 1.4 N (near 1.5-2 Hz on the attainability lines).
"""

from __future__ import annotations

import numpy as np

from finsim import gait as gait_mod


class AnalyticThrustModel:
    """Toy forward model with ``mean_thrust_n`` and ``mean_power_w``; counts calls.

    Args:
      with_power: give ``mean_power_w`` (``has_power``), default True.
    """

    def __init__(self, with_power: bool = True):
        self.has_power = bool(with_power)
        self.n_calls = 0  # number of mean_thrust_n calls
        self.n_gaits = 0  # gaits evaluated by mean_thrust_n

    @staticmethod
    def positive_thrust_n(pos: np.ndarray) -> np.ndarray:
        s, p, f, o = (np.radians(pos[:, 0]), np.radians(pos[:, 1]), pos[:, 2], pos[:, 3])
        return 0.8 * f**2 * np.sin(s) * np.sin(2 * p) * (1 + 0.5 * np.cos(2 * np.pi * (o - 0.03))) / 1.5

    def mean_thrust_n(self, gaits) -> np.ndarray:
        """Mean thrust, N, ``(n,)`` for gaits ``(n, 4)`` of either half (validated)."""
        g = gait_mod.check_gaits(gaits)
        pos, sign = gait_mod.fold(g)
        self.n_calls += 1
        self.n_gaits += len(g)
        return sign * self.positive_thrust_n(pos)

    def mean_power_w(self, gaits) -> np.ndarray:
        """Mean hydrodynamic power, W, ``(n,)`` (the same for a gait and its mirror)."""
        if not self.has_power:
            raise ValueError("AnalyticThrustModel(with_power=False) does not predict power")
        pos, _ = gait_mod.fold(gait_mod.check_gaits(gaits))
        s, p, f = pos[:, 0], pos[:, 1], pos[:, 2]
        return 0.3 * f**3 * ((s / 55) ** 2 + 0.3 * (p / 55) ** 2) + 0.01
