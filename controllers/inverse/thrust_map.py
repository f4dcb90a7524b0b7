"""finsim's own searcher ("map"): a precomputed thrust map for warm starts, refined by a
batched multi-start pattern search.

Step of the data flow: thrust request -> **inverse model** -> next gait.

Why: GPS is local. From the current gait it can only walk downhill on the loss, so a
large thrust step or a high kinematic weight leaves it in a poorer local minimum, and
each poll costs a forward call. The forward model is fixed for the whole mission, so
finsim evaluates it once on a grid of the attainable positive half and reuses it.

Design:

1. **Thrust map** (once per forward model, one batched call, cached per model object):
   a grid with ``map_spacing_steps`` (default 1 step) along every normalised axis over
   ``LOWER..UPPER``, projected onto the domain and de-duplicated, so the attainability
   lines are on the map (about 7000 gaits at the default). It holds ``T`` and, when the
   model has power, ``P``.
2. **Warm starts** per request: the map's loss against the current gait and the target
   (cheap array arithmetic, no forward call) ranks the grid. Starts are the projected
   current gait, the ``n_starts`` best map points (at least ``2 * map_spacing`` apart
   so they are not one basin) and the ``n_nearest`` map points nearest in ``L_k``
   among those within ``thrust_tol_n`` of the target.
3. **Refinement: level-set Newton steps**, all starts in ONE batched call per
   iteration. Each live point ``z`` is evaluated together with its forward-difference
   neighbours ``z + h e_i`` (``h = fd_step_steps``, backward where the forward point
   would leave the domain), which gives ``T(z)`` and the gradient ``g``. The next point
   is the point of the linearised level set ``T(z) + g . (y - z) = T_target`` that is
   closest to the *current gait* ``z_c``::

       y = z_c + (T_target - T(z) - g . (z_c - z)) g / |g|^2

   projected onto the domain; coordinates the projection clips are then held and the
   step is re-solved on the free ones (one active-set pass). Why: with a loss
   ``w_t |dT| + w_k |dz|`` the optimum near a point where ``w_t |g| > w_k`` lies on the
   level set ``T = T_target`` at its point nearest the current gait; where
   ``w_t |g| < w_k`` it is the current gait itself, which is always a candidate. So the
   same step serves every weight, and converges quadratically in thrust where a
   pattern search halves a mesh. After the first call only the ``keep`` best starts
   continue; a start stops when its thrust is within ``tol_n`` of the target. The
   answer is the evaluated point of lowest loss. ``1 + max_iterations`` calls bound the
   worst-case time by design.

Domain: every point is projected (``finsim.gait.project_to_domain``).
"""

from __future__ import annotations

import weakref

import numpy as np

from controllers.inverse.base import Searcher, check_positive
from controllers.inverse.loss import Objective, has_power, project_z
from finsim import gait as gait_mod

_MAP_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def map_grid(spacing_steps: float) -> np.ndarray:
    """Normalised positive-half grid points projected onto the domain, ``(n, 4)``."""
    lo = gait_mod.to_normalised(gait_mod.LOWER)[0]
    hi = gait_mod.to_normalised(gait_mod.UPPER)[0]
    axes = []
    for a, b in zip(lo, hi):
        n = int(np.ceil((b - a) / spacing_steps - 1e-9)) + 1
        axes.append(np.linspace(a, b, n))
    mesh = np.meshgrid(*axes, indexing="ij")
    z = np.stack([m.ravel() for m in mesh], axis=1)
    z = project_z(z)
    return np.unique(np.round(z, 9), axis=0)


class ThrustMap:
    """Thrust (and power) of a forward model on :func:`map_grid`.

    Attributes: ``z`` ``(n, 4)`` normalised gaits, ``thrust_n`` ``(n,)``, ``power_w``
    ``(n,)`` or ``None``.
    """

    def __init__(self, forward_model, spacing_steps: float = 1.0):
        self.spacing_steps = float(spacing_steps)
        self.z = map_grid(self.spacing_steps)
        gaits = gait_mod.from_normalised(self.z)
        self.thrust_n = np.asarray(forward_model.mean_thrust_n(gaits), dtype=float).reshape(-1)
        if self.thrust_n.shape[0] != self.z.shape[0]:
            raise ValueError(
                f"forward_model.mean_thrust_n returned {self.thrust_n.shape[0]} values for "
                f"{self.z.shape[0]} gaits"
            )
        self.power_w = None
        if has_power(forward_model):
            try:
                self.power_w = np.asarray(forward_model.mean_power_w(gaits), dtype=float).reshape(-1)
            except ValueError:  # a model that declares power but cannot give it
                self.power_w = None


def thrust_map(forward_model, spacing_steps: float = 1.0) -> ThrustMap:
    """The cached :class:`ThrustMap` of ``forward_model`` (built on first use)."""
    try:
        per_model = _MAP_CACHE.setdefault(forward_model, {})
    except TypeError:  # not weak-referenceable: no sharing, build each time
        return ThrustMap(forward_model, spacing_steps)
    key = float(spacing_steps)
    if key not in per_model:
        per_model[key] = ThrustMap(forward_model, spacing_steps)
    return per_model[key]


class ThrustMapSearcher(Searcher):
    """Thrust-map warm starts + batched level-set Newton refinement ("map").

    Options: ``map_spacing_steps`` (1.0), ``n_starts`` (3), ``n_nearest`` (1),
    ``thrust_tol_n`` (0.02 N, for the nearest thrust-matching starts), ``keep`` (2),
    ``fd_step_steps`` (0.1 steps), ``max_iterations`` (4), ``tol_n`` (1e-4 N), plus the
    common options of :class:`~controllers.inverse.base.Searcher`.
    The map is built at construction (one batched call of about 10^4 gaits, cached
    per forward model).
    """

    name = "map"

    def __init__(self, forward_model, map_spacing_steps: float = 1.0, n_starts: int = 3,
                 n_nearest: int = 1, thrust_tol_n: float = 0.02, keep: int = 2,
                 fd_step_steps: float = 0.1, max_iterations: int = 4, tol_n: float = 1e-4,
                 **common):
        super().__init__(forward_model, **common)
        self.map_spacing_steps = check_positive("map_spacing_steps", map_spacing_steps)
        self.n_starts = check_positive("n_starts", n_starts, integer=True, allow_zero=True)
        self.n_nearest = check_positive("n_nearest", n_nearest, integer=True, allow_zero=True)
        self.thrust_tol_n = check_positive("thrust_tol_n", thrust_tol_n)
        self.keep = check_positive("keep", keep, integer=True)
        self.fd_step_steps = check_positive("fd_step_steps", fd_step_steps)
        self.max_iterations = check_positive("max_iterations", max_iterations, integer=True,
                                             allow_zero=True)
        self.tol_n = check_positive("tol_n", tol_n, allow_zero=True)
        self.map = thrust_map(forward_model, self.map_spacing_steps)

    def warm_starts(self, obj: Objective) -> np.ndarray:
        """Starts ``(s, 4)`` for one request; row 0 is the projected current gait."""
        mp = self.map
        lt = np.abs(obj.target_w - mp.thrust_n)
        lk = np.sqrt(np.sum((mp.z - obj.z_current) ** 2, axis=1))
        approx = obj.w_t * lt + obj.w_k * lk
        if obj.w_e > 0.0 and mp.power_w is not None:
            approx = approx + obj.w_e * obj.efficiency_loss(mp.thrust_n, mp.power_w)
        min_sep = 2.0 * self.map_spacing_steps
        chosen: list[np.ndarray] = []
        for i in np.argsort(approx, kind="stable"):
            if len(chosen) >= self.n_starts:
                break
            if all(np.linalg.norm(mp.z[i] - c) >= min_sep for c in chosen):
                chosen.append(mp.z[i])
        if self.n_nearest:
            near = np.flatnonzero(lt <= self.thrust_tol_n)
            for i in near[np.argsort(lk[near], kind="stable")][: self.n_nearest]:
                chosen.append(mp.z[i])
        starts = np.asarray([obj.z_start] + chosen)
        first = np.unique(np.round(starts, 9), axis=0, return_index=True)[1]
        return starts[np.sort(first)]

    def stencils(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Difference stencils of points ``z`` ``(s, 4)``.

        Returns ``points (s, 5, 4)`` (the point, then one neighbour per axis) and the
        signed steps ``(s, 4)``: ``+h`` where the forward neighbour is in the domain,
        else ``-h`` where the backward one is, else 0 (no gradient along that axis).
        """
        h = self.fd_step_steps
        s = len(z)
        eye = np.eye(4) * h
        fwd = z[:, None, :] + eye[None]  # (s, 4, 4)
        bwd = z[:, None, :] - eye[None]
        pf = project_z(fwd.reshape(-1, 4)).reshape(s, 4, 4)
        pb = project_z(bwd.reshape(-1, 4)).reshape(s, 4, 4)
        ok_f = np.all(np.abs(pf - fwd) < 1e-12, axis=2)  # (s, 4)
        ok_b = np.all(np.abs(pb - bwd) < 1e-12, axis=2)
        steps = np.where(ok_f, h, np.where(ok_b, -h, 0.0))
        nb = np.where(ok_f[..., None], pf, np.where(ok_b[..., None], pb, z[:, None, :]))
        return np.concatenate([z[:, None, :], nb], axis=1), steps

    def newton_step(self, obj: Objective, z, thrust_n, grad) -> np.ndarray:
        """Point of the linearised level set nearest the current gait, projected, ``(4,)``."""
        zc = obj.z_current
        g = np.asarray(grad, dtype=float)
        gg = float(g @ g)
        if gg <= 1e-18:
            return z.copy()
        y = zc + (obj.target_w - thrust_n - g @ (zc - z)) / gg * g
        py = project_z(y)[0]
        held = ~np.isclose(py, y, atol=1e-9, rtol=0)
        if held.any() and not held.all():
            gf = np.where(held, 0.0, g)
            gff = float(gf @ gf)
            if gff > 1e-18:
                base = np.where(held, py, zc)
                y2 = base + (obj.target_w - thrust_n - g @ (base - z)) / gff * gf
                py = project_z(y2)[0]
        return py

    def _run(self, obj: Objective, rng: np.random.Generator):
        pts = self.warm_starts(obj)  # (s, 4) current points of the live starts
        best_z, best_f = obj.z_start.copy(), float("inf")
        n_iter = 0
        while len(pts) and not obj.exhausted:
            stencil, steps = self.stencils(pts)  # (s, 5, 4), (s, 4)
            loss, thrust, _, _, _ = obj.terms(stencil.reshape(-1, 4))  # ONE call, all starts
            loss = loss.reshape(len(pts), 5)
            thrust = thrust.reshape(len(pts), 5)
            j = np.unravel_index(int(np.argmin(loss)), loss.shape)
            if loss[j] < best_f:
                best_f, best_z = float(loss[j]), stencil[j].copy()
            if n_iter >= self.max_iterations:
                break
            n_iter += 1
            order = np.argsort(loss[:, 0], kind="stable")
            if n_iter == 1:
                order = order[: self.keep]
            safe = np.where(steps != 0, steps, 1.0)
            grads = np.where(steps != 0, (thrust[:, 1:] - thrust[:, :1]) / safe, 0.0)
            nxt = []
            for i in order:
                if abs(obj.target_w - thrust[i, 0]) <= self.tol_n:
                    continue
                y = self.newton_step(obj, pts[i], thrust[i, 0], grads[i])
                if not np.allclose(y, pts[i], atol=1e-9, rtol=0):
                    nxt.append(y)
            pts = np.asarray(nxt).reshape(-1, 4)
        return best_z, n_iter
