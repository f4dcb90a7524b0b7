"""Common machinery of the inverse searchers: option checks and the ``search`` entry point.

Step of the data flow: thrust request -> **inverse model** -> next gait.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from typing import Any

import numpy as np

from finsim.controllers.inverse.loss import Objective, SearchResult, check_reversal
from finsim import gait as gait_mod


def check_positive(name: str, value, integer: bool = False, allow_zero: bool = False):
    """Validate a searcher option; returns it as float (or int with ``integer=True``).

    Raises:
      ValueError: naming the option, the value and what is allowed.
    """
    what = "an integer" if integer else "a number"
    if isinstance(value, (bool, str, bytes)) or type(value).__name__ == "bool_":
        raise ValueError(f"{name} = {value!r} is not {what}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name} = {value!r} is not {what}") from exc
    ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if integer and ok:
        ok = float(v).is_integer()
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} = {value!r} is not allowed; expected {what} {bound}")
    return int(v) if integer else v


_PER_MODEL: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def per_model(forward_model, key, build: Callable[[], Any]):
    """``build()``'s result for ``(forward_model, key)``, made once per model object and key.

    Derived data of a forward model (the thrust map, the start grid) is kept while the
    model lives (a weak reference) and shared by every searcher on it; a model that is not
    weak-referenceable gets a fresh ``build()`` each time.
    """
    try:
        cache = _PER_MODEL.setdefault(forward_model, {})
    except TypeError:
        return build()
    if key not in cache:
        cache[key] = build()
    return cache[key]


def _batch_invariant(forward_model) -> bool:
    """Whether ``forward_model`` declares that it answers a gait the same in any batch."""
    return getattr(forward_model, "batch_invariant", False) is True


class Searcher:
    """Base of every searcher: ``search(target_thrust_n, current_gait, w_t, w_k, w_e, rng)``.

    Subclasses implement ``_run(objective, rng) -> (z_best (4,), n_iterations)`` in
    normalised motor space (see :class:`finsim.controllers.inverse.loss.Objective`: one box for
    both thrust signs, the pitch sign carrying the sign); the base validates the inputs
    and guarantees that the answer is never worse than the start (``obj.z_start`` after
    :meth:`choose_start`: the projected current motor command, its pitch flip, or for the
    pattern searches a grid gait), which is always evaluated.

    Common options (keyword arguments of ``make_searcher``):
      max_evals: evaluation budget per search (distinct gaits), int > 0.
      flow_speed_m_s: flow speed for the efficiency loss, m/s, >= 0 (default 0).
      power_scale_w: power scale of the efficiency loss at zero flow, W, > 0 (default 1).
      seed: seed of the generator used when ``search`` gets ``rng=None`` (default 0), so
        repeated calls with the same inputs give the same answer.
      reversal: ``"motor"`` (default) or ``"free-turn"``: how a change of thrust sign is
        priced (:class:`finsim.controllers.inverse.loss.Objective`).
    """

    name = "base"

    def __init__(self, forward_model, max_evals: int = 400, flow_speed_m_s: float = 0.0,
                 power_scale_w: float = 1.0, seed: int = 0, reversal: str = "motor"):
        if not callable(getattr(forward_model, "mean_thrust_n", None)):
            raise ValueError(
                f"forward_model: {type(forward_model).__name__} has no mean_thrust_n(gaits)"
            )
        self.forward_model = forward_model
        self.max_evals = check_positive("max_evals", max_evals, integer=True)
        self.flow_speed_m_s = check_positive("flow_speed_m_s", flow_speed_m_s, allow_zero=True)
        self.power_scale_w = check_positive("power_scale_w", power_scale_w)
        self.seed = check_positive("seed", seed, integer=True, allow_zero=True)
        self.reversal = check_reversal(reversal)
        # Thrusts this searcher's model has computed, kept across searches (Objective, memo):
        # the current gait is usually the last answer, so a search's first gaits are known.
        # Only where the model answers a gait the same in any batch (same bits: the fused
        # LSTM kernel computes each gait on its own), so the answers cannot change.
        self.memo = {} if _batch_invariant(forward_model) else None
        self._memo_model = forward_model  # the model whose values the memo holds

    def objective(self, target_thrust_n, current_gait, w_t, w_k, w_e=0.0) -> Objective:
        """The validated :class:`Objective` of one request (raises ``ValueError``)."""
        model = self.forward_model
        if model is not self._memo_model:  # another model: nothing memoised is its
            self.memo = {} if _batch_invariant(model) else None
            self._memo_model = model
        # used while the model stays batch-invariant (a backend changed since: not, until back)
        memo = self.memo if self.memo is not None and _batch_invariant(model) else None
        return Objective(model, target_thrust_n, current_gait, w_t, w_k, w_e,
                         flow_speed_m_s=self.flow_speed_m_s, power_scale_w=self.power_scale_w,
                         max_evals=self.max_evals, reversal=self.reversal, memo=memo)

    def search(self, target_thrust_n, current_gait, w_t, w_k, w_e=0.0,
               rng: np.random.Generator | None = None) -> SearchResult:
        """Find the next gait for a thrust request.

        Args:
          target_thrust_n: requested mean thrust, N, ``|T| <= 5``.
          current_gait: ``(4,)`` current gait (``finsim.gait.COLUMNS``), either half.
          w_t, w_k, w_e: weights of thrust, kinematic and efficiency loss, finite >= 0.
          rng: ``np.random.Generator`` for randomised searchers; ``None`` uses
            ``np.random.default_rng(seed)``.

        Returns:
          :class:`SearchResult`; its gait is inside the bounds and attainable.

        Raises:
          ValueError: bad target, weight, gait, or ``w_e > 0`` without a power model.
        """
        obj = self.objective(target_thrust_n, current_gait, w_t, w_k, w_e)
        if rng is None:
            rng = np.random.default_rng(self.seed)
        elif not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng = {rng!r} must be a numpy.random.Generator or None")
        return self._search(obj, rng)

    def _search(self, obj: Objective, rng: np.random.Generator) -> SearchResult:
        """:meth:`search` after its checks: the start, :meth:`_run`, the answer (never worse than the start)."""
        self.choose_start(obj)
        z_best, n_iter = self._run(obj, rng)
        z_best = np.asarray(z_best, dtype=float).reshape(4)
        f_start = obj.evaluate(obj.z_start[None])[0]  # every searcher has evaluated it
        if obj.evaluate(z_best[None])[0] > f_start:
            z_best = obj.z_start
        return obj.result(z_best, self.name, n_iter)

    def choose_start(self, obj: Objective) -> None:
        """Set ``obj.z_start`` before :meth:`_run`: by default :func:`choose_start`.

        A searcher that weighs the start candidates inside its own first batched call
        (``map``: the pitch flip is one of its starts) overrides this with a no-op.
        """
        choose_start(obj)

    def _run(self, obj: Objective, rng: np.random.Generator):
        raise NotImplementedError(f"{type(self).__name__} must implement _run")


def reversal_flip(obj: Objective) -> np.ndarray | None:
    """The pitch flip ``(s, -p, f, o)`` of the start when the request reverses it, else None.

    The condition of :func:`choose_start`: a non-zero request whose sign differs from the
    start's command sign, with a non-zero pitch.
    """
    z = obj.z_start
    if obj.target_n == 0.0 or np.sign(obj.target_n) == gait_mod.motor_sign(z[None])[0] or z[1] == 0.0:
        return None
    flip = z.copy()
    flip[1] = -z[1]
    return flip


def choose_start(obj: Objective) -> None:
    """Start a reversing search from the better of the current command and its pitch flip.

    A request whose sign differs from the current command's (the sign of its pitch
    amplitude, ``finsim.gait.motor_sign``) asks the fin to be turned round. The paper
    builds the reverse gait by its symmetry, ``(s, p, f, o) -> (-s, -p, f, -o)``,
    which in motor space is the pitch flip ``(s, -p, f, o)``: the same kinematics, the
    thrust negated. Both the current command and its flip are evaluated in one batched
    call and the search starts at the lower loss; the flip's kinematic cost
    ``2 |p| / s_pitch`` is in that loss, so with a heavy ``w_k`` the search still starts
    from the current command. Why it is needed (``docs/inverse.md``): from a strong
    forward gait, a one-axis descent towards negative thrust may shrink the stroke
    first and end near zero stroke, where no pitch move has thrust (a local minimum
    of ``L_t``); the flip starts the search on the far side. With the request's sign
    equal to the command's, or a zero request, nothing happens.
    """
    flip = reversal_flip(obj)
    if flip is None:
        return
    losses = obj.evaluate(np.vstack([obj.z_start, flip]))
    if losses[1] < losses[0]:
        obj.z_start = flip
