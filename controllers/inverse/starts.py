"""Start points of the pattern searches: the current command, its pitch flip, the tank grid.

Step of the data flow: thrust request -> **inverse model** -> next gait.

The paper's Algorithm 1 opens with "set initial solution x_prev" and does not say which
point that is. Reading it as the current gait (``start = "current"``) makes HJPS and
GPS purely local, and in finsim's virtual tank that is a trap the closed loop cannot
leave (measured in ``docs/results.md``): thrust is not monotone in the pitch amplitude.
It peaks near 15-20 deg and turns negative beyond about 35-40 deg at small and middle
strokes, where the pitch servo can no longer follow its command (the attainability
line ``75 - 26 ff``); along the zero-stroke line it is zero for every pitch. A small
request is often answered by shrinking the stroke; when the next request is large, or of
the other sign, every one-axis mesh move from there either keeps the thrust near zero
or pushes it the wrong way, so no poll improves and Algorithm 2's sums of poll
directions do not either. The vehicle drifts away and the request stays saturated: an
absorbing stall (HJPS at ``w_t = 1`` sat on ``(0, 44.5 deg, 1.17 Hz)`` for 65 % of
the loop's cycles; GPS at ``w_t = 0.95`` on a 12.6 deg-stroke reverse gait).

finsim's choice (``start = "grid"``, the default of ``hjps`` and ``gps``): the initial
solution is the point of lowest loss (the paper's loss, ``L_k`` from the current
gait) among

* the projected current motor command,
* its pitch flip ``(s, -p, f, o)`` when the request reverses the thrust sign (the
  paper's own reverse gait, :func:`finsim.controllers.inverse.base.reversal_flip`), and
* the paper's 864 experimental gaits in both halves of motor space (projected onto the
  domain and de-duplicated: :class:`StartGrid`), the gaits the forward model was
  trained on.

The grid's thrusts are the forward model's own values, evaluated once per model (one
batched call at construction, kept per model object; its power only when a request with
``w_e > 0`` first needs it). A grid start enters the search's
evaluation cache with that value (:meth:`Objective.seed`), so it costs no evaluation:
the one call before the search evaluates only the current command and, on a reversal,
its flip (with ``w_e > 0`` the chosen grid point is evaluated in that call too). The
loss decides, so a heavy ``w_k`` still keeps the search at the current gait: a grid
point only wins where the current gait's thrust error costs more than the move. No
constant is added, and Algorithm 2, the mesh, the poll order and the step sizes are
unchanged; only the point the first poll is centred on changes.
"""

from __future__ import annotations

import weakref
from typing import Final

import numpy as np

from finsim import gait as gait_mod
from finsim.controllers.inverse.base import per_model
from finsim.controllers.inverse.loss import ForwardModelError, Objective, check_choice, has_power, non_finite_error

STARTS: Final = ("grid", "current")  # where a pattern search starts


def check_start(start, name: str = "start") -> str:
    """Validate a start rule (``STARTS``); returns it (``ValueError`` naming ``name`` if not)."""
    return check_choice(start, STARTS, name)


class StartGrid:
    """The paper's experimental gaits as normalised motor commands of both signs, with thrust.

    Attributes (read-only arrays, shared by every search on the model):
      z: ``(m, 4)`` distinct normalised motor commands in the domain (the 864 gaits
        projected, then their pitch flips; zero-pitch gaits once).
      thrust_n: ``(m,)`` signed thrust of each command, N (the forward model's value of
        its positive twin, negated for negative pitch: the paper's symmetry).
      power_w: ``(m,)`` power, W, or None (a model without ``mean_power_w``, or one whose
        ``mean_power_w`` raises ``ValueError``); evaluated at its first use, a request
        with ``w_e > 0``.
      z_sq: ``(m,)`` ``|z|^2``, for the kinematic loss by one matrix-vector product.
    """

    def __init__(self, forward_model):
        positive = gait_mod.project_motor(gait_mod.experimental_grid())
        self._positive = np.unique(np.round(positive, 12), axis=0)  # projection merges some
        self._flip = self._positive[:, 1] > 0.0
        self._model = weakref.ref(forward_model)  # the grid is cached per model: no cycle
        self._power_w: np.ndarray | None = None
        self._power_tried = False
        thrust = self._evaluate(forward_model, "mean_thrust_n")
        negative = self._positive[self._flip].copy()
        negative[:, 1] = -negative[:, 1]
        self.z = _frozen(gait_mod.to_normalised(np.vstack([self._positive, negative])))
        self.thrust_n = _frozen(np.concatenate([thrust, -thrust[self._flip]]))
        self.z_sq = _frozen(np.einsum("ij,ij->i", self.z, self.z))

    def _evaluate(self, forward_model, name: str) -> np.ndarray:
        """``forward_model.<name>`` on the positive grid gaits ``(g,)``, checked."""
        out = np.asarray(getattr(forward_model, name)(self._positive), dtype=float).reshape(-1)
        if out.shape[0] != len(self._positive):
            raise ValueError(f"forward_model.{name} returned {out.shape[0]} values for "
                             f"{len(self._positive)} gaits")
        if not np.all(np.isfinite(out)):  # a NaN start would steer every search (issue 12)
            raise non_finite_error(forward_model, name, self._positive, out, " of the start grid")
        return out

    @property
    def power_w(self) -> np.ndarray | None:
        if not self._power_tried:
            self._power_tried = True
            model = self._model()
            if model is not None and has_power(model):
                try:
                    power = self._evaluate(model, "mean_power_w")
                except ForwardModelError:
                    raise
                except ValueError:  # a model that declares power but cannot give it here
                    power = None
                if power is not None:
                    self._power_w = _frozen(np.concatenate([power, power[self._flip]]))
        return self._power_w

    def losses(self, obj: Objective) -> np.ndarray:
        """The loss ``(m,)`` of every grid command for the request of ``obj`` (no forward call
        unless ``w_e > 0`` asks for the grid's power the first time)."""
        zc = obj.z_current
        lk = np.sqrt(np.maximum(self.z_sq - 2.0 * (self.z @ zc) + float(zc @ zc), 0.0))
        loss = obj.w_t * np.abs(obj.target_n - self.thrust_n) + obj.w_k * lk
        if obj.w_e > 0.0 and self.power_w is not None:
            pos_thrust = gait_mod.motor_sign(self.z) * self.thrust_n
            loss = loss + obj.w_e * obj.efficiency_loss(pos_thrust, self.power_w)
        return loss


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def start_grid(forward_model) -> StartGrid:
    """The :class:`StartGrid` of ``forward_model``, built once per model object."""
    return per_model(forward_model, "start grid", lambda: StartGrid(forward_model))


def grid_start(obj: Objective, grid: StartGrid, flip: np.ndarray | None) -> None:
    """Move ``obj.z_start`` to the lowest-loss of the start, its ``flip`` (or None) and the grid.

    One forward call: the current start and the flip (and, with ``w_e > 0``, the best grid
    point, whose power the cache must hold); with ``w_e = 0`` the grid point's thrust is
    seeded from the table. Ties keep the earlier candidate (current, flip, grid), so a
    search at a grid gait that already is best stays where it is.
    """
    losses = grid.losses(obj)
    j = int(np.argmin(losses))
    z_grid = grid.z[j]
    cands = [obj.z_start] if flip is None else [obj.z_start, flip]
    if obj.w_e == 0.0:
        obj.seed(z_grid[None], grid.thrust_n[j:j + 1])
    cands.append(z_grid)
    f = obj.evaluate(np.vstack(cands))
    best = int(np.argmin(f))
    obj.z_start = np.array(cands[best], dtype=float)
