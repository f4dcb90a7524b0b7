"""Peer optimisers on the same loss: SciPy Nelder-Mead and Powell, pymoo PatternSearch.

Step of the data flow: thrust request -> **inverse model** -> next gait.

They minimise the same :class:`~finsim.controllers.inverse.loss.Objective` in normalised
motor space, from the projected current motor command, under the same evaluation budget
``max_evals`` (default 200 distinct gaits, above GPS's worst case on the synthetic
benchmark). They are generic optimisers without a domain of this shape, so finsim
evaluates the loss at the projection ``P(z)`` of their point and adds the penalty
``penalty * ||z - P(z)||`` (default 1 per step outside), which draws them back; the
answer is ``P(z_best)``. These optimisers ask for one point at a time, so each
evaluation is one forward call (pymoo asks for small batches); that is their nature
and part of the comparison. Their simplex / direction / step scales are set to
``initial_step`` (default 1 step) because SciPy's defaults (5 % of ``x0``) are
meaningless in these coordinates.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from finsim.controllers.inverse.base import Searcher, check_positive
from finsim.controllers.inverse.loss import Objective, project_z
from finsim import gait as gait_mod


class _Budget(Exception):
    """Raised inside an optimiser's callback when the evaluation budget is used up."""


class _PenalisedLoss:
    """Scalar / batched loss at the projection, with an outside penalty; tracks the best."""

    def __init__(self, obj: Objective, penalty: float):
        self.obj = obj
        self.penalty = penalty
        self.best_z = obj.z_start.copy()
        self.best_f = float(obj.evaluate(obj.z_start[None])[0])

    def batch(self, z) -> np.ndarray:
        z = np.atleast_2d(np.asarray(z, dtype=float))
        if self.obj.exhausted:
            raise _Budget
        p = project_z(z)
        f = self.obj.evaluate(p)
        j = int(np.argmin(f))
        if f[j] < self.best_f:
            self.best_f, self.best_z = float(f[j]), p[j].copy()
        return f + self.penalty * np.linalg.norm(z - p, axis=1)

    def __call__(self, z) -> float:
        return float(self.batch(z)[0])


class ScipySearcher(Searcher):
    """``scipy.optimize.minimize`` with ``method`` "Nelder-Mead" or "Powell".

    Options: ``initial_step`` (1 step), ``penalty`` (1 per step), ``max_evals`` (200).
    """

    def __init__(self, forward_model, method: str = "Nelder-Mead", initial_step: float = 1.0,
                 penalty: float = 1.0, max_evals: int = 200, **common):
        super().__init__(forward_model, max_evals=max_evals, **common)
        if method not in ("Nelder-Mead", "Powell"):
            raise ValueError(f"method = {method!r}; allowed 'Nelder-Mead', 'Powell'")
        self.method = method
        self.name = "nelder-mead" if method == "Nelder-Mead" else "powell"
        self.initial_step = check_positive("initial_step", initial_step)
        self.penalty = check_positive("penalty", penalty, allow_zero=True)

    def _run(self, obj: Objective, rng: np.random.Generator):
        fun = _PenalisedLoss(obj, self.penalty)
        x0 = obj.z_start
        opts: dict = {"maxfev": self.max_evals}
        if self.method == "Nelder-Mead":
            opts["initial_simplex"] = np.vstack([x0, x0 + self.initial_step * np.eye(4)])
            opts.update(xatol=1e-3, fatol=1e-5)
        else:
            opts["direc"] = self.initial_step * np.eye(4)
            opts.update(xtol=1e-3, ftol=1e-5)
        n_iter = 0
        try:
            res = scipy.optimize.minimize(fun, x0, method=self.method, options=opts)
            n_iter = int(getattr(res, "nit", 0))
        except _Budget:
            pass
        return fun.best_z, n_iter


def _seeded_pattern_search_class():
    """pymoo's PatternSearch whose exploration uses the algorithm's seeded generator.

    pymoo 0.6.2 calls ``exploration_move`` without ``random_state``, so the axis order is
    drawn from an unseeded generator and the same seed gives different answers. This
    subclass repeats ``PatternSearch._next`` (adapted from pymoo 0.6.2), only
    passing ``random_state=self.random_state``.
    """
    from pymoo.algorithms.soo.nonconvex import pattern as pm

    class SeededPatternSearch(pm.PatternSearch):
        def _next(self):
            has_improved = pm.is_better(self._explr, self._center)
            if not has_improved:
                self.n_not_improved += 1
                self._rho = self.init_rho**self.n_not_improved
                self._explr = yield from pm.exploration_move(
                    self.problem, self._center, self._sign, self._delta, self._rho,
                    random_state=self.random_state)
            else:
                self._direction = self._explr.X - self._center.X
                self._center = self._explr
                self._trial = yield pm.pattern_move(self.problem, self._center,
                                                    self._direction, self.step_size)
                self._sign = pm.calc_sign(self._direction)
                self._explr = yield from pm.exploration_move(
                    self.problem, self._trial, self._sign, self._delta, self._rho,
                    random_state=self.random_state)
            self.pop = pm.Population.create(self._center, self._explr)

    return SeededPatternSearch


class PymooPatternSearcher(Searcher):
    """pymoo's ``PatternSearch`` (Hooke-Jeeves) on the box of normalised motor space.

    Options: ``initial_step`` (1 step; pymoo's ``init_delta`` is a fraction of the box,
    set from it), ``penalty`` (1), ``max_evals`` (200). Needs the ``peers`` extra.
    """

    name = "pymoo-ps"

    def __init__(self, forward_model, initial_step: float = 1.0, penalty: float = 1.0,
                 max_evals: int = 200, **common):
        super().__init__(forward_model, max_evals=max_evals, **common)
        self.initial_step = check_positive("initial_step", initial_step)
        self.penalty = check_positive("penalty", penalty, allow_zero=True)
        import pymoo  # noqa: F401  (fail at construction, not in the first search)

    def _run(self, obj: Objective, rng: np.random.Generator):
        from pymoo.core.problem import Problem
        from pymoo.optimize import minimize

        _SeededPatternSearch = _seeded_pattern_search_class()
        fun = _PenalisedLoss(obj, self.penalty)
        lo = gait_mod.to_normalised(gait_mod.MOTOR_LOWER)[0]
        hi = gait_mod.to_normalised(gait_mod.MOTOR_UPPER)[0]

        class _P(Problem):
            def __init__(self):
                super().__init__(n_var=4, n_obj=1, xl=lo, xu=hi)

            def _evaluate(self, x, out, *args, **kwargs):
                try:
                    out["F"] = fun.batch(x)[:, None]
                except _Budget:
                    out["F"] = np.full((len(np.atleast_2d(x)), 1), np.inf)

        algo = _SeededPatternSearch(x0=obj.z_start.copy(),
                             init_delta=float(self.initial_step / np.max(hi - lo)))
        seed = int(rng.integers(0, 2**31 - 1))
        res = minimize(_P(), algo, termination=("n_evals", self.max_evals), seed=seed,
                       verbose=False)
        return fun.best_z, int(getattr(res.algorithm, "n_iter", 0) or 0)
