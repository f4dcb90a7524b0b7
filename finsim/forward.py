"""The forward-model protocol: gait -> thrust, as every searcher sees it.

Step of the data flow: motor histories -> **surrogate** -> thrust.

Any object with ``mean_thrust_n(gaits) -> (n,)`` is a forward model for the inverse
searchers; finsim's own models (:mod:`finsim.surrogate`) also give
``thrust_history_n(gaits) -> (n, 50)`` and may give ``mean_power_w(gaits) -> (n,)``.

:class:`SymmetricForwardModel` is the base the shipped models use. It validates the
gaits (``ValueError`` naming the gait and the bound), folds reverse gaits onto the
positive half with the paper's symmetry (``(-s, -p, f, -o)`` gives ``-T``), calls the
subclass once for the whole batch, and unfolds the result.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from finsim import gait as gait_mod

HISTORY_SAMPLES = 50  # thrust samples per cycle (the paper's LSTM resolution)


@runtime_checkable
class ForwardModel(Protocol):
    def mean_thrust_n(self, gaits) -> np.ndarray:
        """Mean thrust over one steady cycle, N, shape ``(n,)``, for gaits ``(n, 4)``."""
        ...


class SymmetricForwardModel:
    """Base class: subclasses implement the positive half only.

    Subclasses override ``_positive_thrust_history_n(pos_gaits) -> (n, 50)`` and may
    override ``_positive_mean_thrust_n`` (default: the mean of the history) and
    ``_positive_mean_power_w`` (default: not available).
    """

    has_power: bool = False

    def _positive_thrust_history_n(self, gaits: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _positive_mean_thrust_n(self, gaits: np.ndarray) -> np.ndarray:
        return self._positive_thrust_history_n(gaits).mean(axis=1)

    def _positive_mean_power_w(self, gaits: np.ndarray) -> np.ndarray:
        raise ValueError(f"{type(self).__name__} does not predict hydrodynamic power")

    def _fold(self, gaits):
        g = gait_mod.check_gaits(gaits)
        return gait_mod.fold(g)

    def mean_thrust_n(self, gaits) -> np.ndarray:
        pos, sign = self._fold(gaits)
        return sign * np.asarray(self._positive_mean_thrust_n(pos), dtype=float)

    def thrust_history_n(self, gaits) -> np.ndarray:
        pos, sign = self._fold(gaits)
        return sign[:, None] * np.asarray(self._positive_thrust_history_n(pos), dtype=float)

    def mean_power_w(self, gaits) -> np.ndarray:
        """Mean hydrodynamic power, W (>= 0 for either half: the mirror costs the same)."""
        pos, _ = self._fold(gaits)
        return np.asarray(self._positive_mean_power_w(pos), dtype=float)
