"""Pattern searches: Hooke-Jeeves (HJPS) and the paper's generalized pattern search (GPS).

Step of the data flow: thrust request -> **inverse model** -> next gait.

Both work in normalised motor space (``finsim.gait.to_motor``, ``to_normalised``: one
unit = one equivalent step size, so the mesh is in step sizes; one box for both thrust
signs), start at Algorithm 1's initial solution (option ``start``: by default the
lowest-loss of the projected current motor command, its pitch flip on a reversal and the
paper's experimental gaits, :mod:`finsim.controllers.inverse.starts`), and follow the
paper's outline (Algorithm 1; Hooke and Jeeves 1961):

* **poll**: the ``2 * 4`` mesh neighbours ``x +- m e_i`` are evaluated in ONE batched
  call (a *complete* poll: the best neighbour is taken, so the result does not depend
  on the order of the axes);
* **pattern move** (HJPS's search step): after a successful poll from ``x_prev`` to
  ``x_new``, the point keeps moving by ``d = x_new - x_prev`` while the loss improves.
  The line ``x + d, x + 2d, ...`` is evaluated ``line_batch`` points per call (default
  4) and the walk stops at the first point that does not improve, which gives the same
  answer as one-at-a-time evaluation;
* **mesh refinement**: when poll (and, for GPS, search upon failure) fails, ``m /= d_m``
  until ``m < p``; defaults ``m = 3``, ``p = 0.375``, ``d_m = 2`` (3, 1.5, 0.75, 0.375).

GPS adds the paper's Algorithm 2, **search upon failure**: after a failed poll, for each
axis ``k`` the neighbour with the smaller loss gives the direction ``u_k`` (a mesh step)
and the increase ``i_k >= 0`` (a neighbour that projects back onto the current point,
a bound in the way, is not a direction; an axis with two such is left out). The axes are sorted by ``i_k``; ``v`` starts as the sum
of all ``u_k`` and the search moves along ``v`` while the loss improves; on failure the
component with the highest ``i_k`` is dropped, until a move succeeds or ``v`` spans one
axis (which the poll has tried). The three candidate first steps (4, 3 and 2 axes) are
evaluated in one batched call; the first one that improves, in the paper's order, is
taken and walked like a pattern move.

Domain: every point is projected (``finsim.gait.project_motor``), so a mesh step
across a bound or an attainability line lands on it; the walks use iterated projection
``y_{k+1} = P(y_k + d)``, exactly what a sequential walk would evaluate. Evaluated
points are cached within one search (keyed by rounded normalised coordinates), so a
point is never evaluated twice.

Speed: the optional C extension ``_pattern`` (``controllers/inverse/_pattern.c``) runs this
loop (poll, walks, Algorithm 2, the speculative poll, the Objective's cache and losses)
with the same arithmetic in the same order and calls the forward model back with the
batches the Python path sends; gaits, losses, ``n_evals``, ``n_calls`` and the cache are
the same (``tests/test_inverse_pattern_kernel.py``). Used with ``w_e = 0`` (the kernel has
no power term) and ``line_batch <= 64``; option ``kernel`` (None: when built; False: the
Python path; True: required).
"""

from __future__ import annotations

import numpy as np

from finsim import gait as gait_mod
from finsim.controllers.inverse.base import Searcher, check_positive, choose_start, reversal_flip
from finsim.controllers.inverse.loss import Objective, project_z
from finsim.controllers.inverse.starts import check_start, grid_start, start_grid

try:  # the optional compiled loop (controllers/inverse/_pattern.c)
    from finsim.controllers.inverse import _pattern
except ImportError:
    _pattern = None

_IMPROVE = 1e-12  # a move must lower the loss by more than this

# Poll directions, (8, 4): +e0, -e0, +e1, -e1, ...
POLL_DIRECTIONS = np.repeat(np.eye(4), 2, axis=0) * np.tile([1.0, -1.0], 4)[:, None]

# What the compiled loop reads of the domain (finsim.gait._project's constants), float64:
# step sizes, motor bounds, stroke line (intercept deg, slope deg/Hz), pitch line.
_KERNEL_DOMAIN = np.ascontiguousarray(np.concatenate([
    np.asarray(gait_mod.STEP_SIZES, dtype=float), gait_mod.MOTOR_LOWER, gait_mod.MOTOR_UPPER,
    np.asarray(gait_mod.STROKE_LINE_DEG + gait_mod.PITCH_LINE_DEG, dtype=float)]))
_KERNEL_MAX_LINE = 64  # the compiled walk's buffer (line_batch beyond it: the Python path)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.allclose(a, b, atol=1e-12, rtol=0)`` for finite points, without its overhead."""
    return float(np.max(np.abs(a - b))) <= 1e-12


def _can_improve(obj: Objective, z: np.ndarray, fx: float) -> np.ndarray:
    """``(k,)`` bool: whether points ``z`` ``(k, 4)`` could improve on ``fx`` at all.

    False where the kinematic floor ``w_k L_k`` (:meth:`Objective.loss_floor`, an exact
    lower bound of the loss) already reaches ``fx - _IMPROVE``: such a point is a
    non-improving point whatever the forward model says, so it need not be evaluated.
    Only where the answer depends on improvement alone (HJPS's poll, the walks, the
    first steps of Algorithm 2), never where a loss value is used (GPS's poll).
    """
    if obj.w_k == 0.0:  # no bound but 0: nothing to skip unless the loss is exactly 0
        return np.ones(len(z), dtype=bool)
    return ~(obj.loss_floor(z) >= fx - _IMPROVE)


def walk(obj: Objective, x: np.ndarray, fx: float, d: np.ndarray, line_batch: int):
    """Move from ``x`` by ``d`` (iterated projection) while the loss improves.

    Evaluates up to ``line_batch`` points per call, none past the first point whose
    kinematic floor rules out an improvement (the walk would stop there). Returns
    ``(x, fx, n_steps)``.
    """
    n_steps = 0
    while not obj.exhausted:
        pts = []
        y = x
        for _ in range(line_batch):
            y = project_z(y + d)[0]
            if _same(y, pts[-1] if pts else x):
                break
            pts.append(y)
        if not pts:
            break
        ok = _can_improve(obj, np.asarray(pts), fx)
        if not ok.all():
            first_out = int(np.argmin(ok))
            pts = pts[:first_out]  # the walk stops at pts[first_out] at the latest
            if not pts:
                break
        pts = np.asarray(pts)
        # Already-evaluated points at the head of the line are read first (no call): the
        # batch then holds only new points, and none past a cached point that fails.
        cached = obj.is_cached(pts)
        head = len(pts) if cached.all() else int(np.argmin(cached))
        f = obj.evaluate(pts[:head]) if head else np.zeros(0)
        if head < len(pts) and all(fi < fx - _IMPROVE for fi in f):
            f = np.concatenate([f, obj.evaluate(pts[head:])])
        advanced = 0
        for yi, fi in zip(pts, f):
            if fi < fx - _IMPROVE:
                x, fx = yi, fi
                advanced += 1
            else:
                break
        n_steps += advanced
        if advanced < len(pts) or len(pts) < line_batch or not ok.all():
            break
    return x, fx, n_steps


class PatternSearcher(Searcher):
    """Hooke-Jeeves pattern search ("hjps"); with ``search_upon_failure`` the paper's GPS.

    Options: ``mesh`` (3 steps), ``precision`` (0.375 steps), ``mesh_divider`` (2),
    ``line_batch`` (4 points per pattern-move call), ``start`` (``"grid"``, finsim's
    choice: the best of the current command, its pitch flip on a reversal and the
    paper's experimental gaits, :mod:`finsim.controllers.inverse.starts`; or
    ``"current"``: the current command, or its flip on a reversal where that is
    better, the paper read as local), plus the common options (``max_evals`` default
    400). With ``start = "grid"`` the grid's thrusts are evaluated at construction (one
    batched call of the 708 distinct projected grid gaits, kept per forward model).
    ``kernel``: None (default) runs the loop compiled (``_pattern``) when it is built and
    the request allows (``w_e = 0``, ``line_batch <= 64``), False always in Python, True
    requires the compiled loop; the answers are the same.
    """

    name = "hjps"
    search_upon_failure = False

    def __init__(self, forward_model, mesh: float = 3.0, precision: float = 0.375,
                 mesh_divider: float = 2.0, line_batch: int = 4, speculative_poll: bool = False,
                 start: str = "grid", kernel: bool | None = None, **common):
        super().__init__(forward_model, **common)
        if kernel is not None and not isinstance(kernel, bool):
            raise ValueError(f"kernel = {kernel!r}: must be True, False or None (auto)")
        if kernel and _pattern is None:
            raise ValueError("kernel=True needs the compiled finsim.controllers.inverse._pattern "
                             "(controllers/inverse/_pattern.c); reinstall finsim with a C compiler")
        self.kernel = _pattern is not None if kernel is None else kernel
        self.start = check_start(start)
        self.grid = start_grid(forward_model) if self.start == "grid" else None
        if not isinstance(speculative_poll, bool):
            raise ValueError(f"speculative_poll = {speculative_poll!r}: must be True or False")
        self.speculative_poll = speculative_poll
        self.mesh = check_positive("mesh", mesh)
        self.precision = check_positive("precision", precision)
        self.mesh_divider = check_positive("mesh_divider", mesh_divider)
        if self.mesh_divider <= 1.0:
            raise ValueError(f"mesh_divider = {mesh_divider!r} is not allowed; expected > 1")
        if self.precision > self.mesh:
            raise ValueError(
                f"precision = {precision!r} is larger than mesh = {mesh!r}; expected precision <= mesh"
            )
        self.line_batch = check_positive("line_batch", line_batch, integer=True)

    def choose_start(self, obj: Objective) -> None:
        """The initial solution of Algorithm 1 (``start`` option; module ``starts``)."""
        if self.grid is None:
            choose_start(obj)
        else:
            grid_start(obj, self.grid, reversal_flip(obj))

    def _run(self, obj: Objective, rng: np.random.Generator):
        if self.kernel and obj.w_e == 0.0 and self.line_batch <= _KERNEL_MAX_LINE:
            return self._run_kernel(obj)
        return self._run_python(obj)

    def _run_kernel(self, obj: Objective):
        """:meth:`_run_python` by the compiled loop; the Objective's cache and counts are
        left as the Python path leaves them."""
        gbuf, tbuf, fill, direct = obj.kernel_io()
        cache = obj._cache
        cz = np.array(list(cache.keys()), dtype=float).reshape(-1, 4)
        ct = np.array([v[0] for v in cache.values()], dtype=float)
        x0, x1, x2, x3, n_iter, obj.n_evals, obj.n_calls, keys, thr = _pattern.run(
            np.ascontiguousarray(obj.z_start, dtype=float), np.ascontiguousarray(obj.z_current, dtype=float),
            _KERNEL_DOMAIN, obj.target_n, obj.w_t, obj.w_k, min(obj.max_evals, 2**62), obj.n_evals, obj.n_calls,
            self.mesh, self.precision, self.mesh_divider, self.line_batch,
            int(self.search_upon_failure), int(self.speculative_poll), cz, ct, fill, gbuf, tbuf, *direct)
        nan = float("nan")
        keys = np.frombuffer(keys).reshape(-1, 4).tolist()
        obj._cache = {tuple(k): (t, nan) for k, t in zip(keys, np.frombuffer(thr).tolist())}
        obj._rows.clear()
        return np.array([x0, x1, x2, x3]), n_iter

    def _run_python(self, obj: Objective):
        x = obj.z_start.copy()
        fx = None  # the start is evaluated in the same call as the first poll
        m = self.mesh
        n_iter = 0
        while m >= self.precision * (1.0 - 1e-9) and not obj.exhausted:
            n_iter += 1
            poll = project_z(x + m * POLL_DIRECTIONS)  # (8, 4)
            if fx is None:
                f = obj.evaluate(np.vstack([x[None], poll]))
                fx, fp = float(f[0]), f[1:]
            elif self.search_upon_failure:
                fp = obj.evaluate(poll)  # Algorithm 2 uses every poll loss: a complete poll
            else:
                fp = self._evaluate_if_can_improve(obj, poll, fx)
            j = int(np.argmin(fp))
            if fp[j] < fx - _IMPROVE:
                x_prev = x
                x, fx = poll[j], float(fp[j])
                x, fx, _ = walk(obj, x, fx, x - x_prev, self.line_batch)
                continue
            if self.search_upon_failure and not obj.exhausted:
                m_next = m / self.mesh_divider
                nxt = m_next >= self.precision * (1.0 - 1e-9)
                moved, x, fx = self._search_upon_failure(obj, x, fx, poll, fp, m_next if nxt else None)
                if moved:
                    continue
            m /= self.mesh_divider
        return x, n_iter

    @staticmethod
    def _evaluate_if_can_improve(obj: Objective, z: np.ndarray, fx: float) -> np.ndarray:
        """Losses of ``z`` ``(k, 4)``, with ``inf`` for points that cannot improve on ``fx``.

        Only for uses that ask which points improve (and the best of those): a skipped
        point is non-improving either way, so the outcome is that of a full evaluation.
        """
        ok = _can_improve(obj, z, fx)
        if ok.all():
            return obj.evaluate(z)
        f = np.full(len(z), np.inf)
        if ok.any():
            f[ok] = obj.evaluate(z[ok])
        return f

    def _search_upon_failure(self, obj: Objective, x, fx, poll, fp, m_next: float | None = None):
        """The paper's Algorithm 2 after a failed poll; returns ``(moved, x, fx)``.

        Speculative poll (``speculative_poll``, GPS): when Algorithm 2 fails the next step
        is the poll around the same ``x`` on the refined mesh ``m_next``, known now; its
        points join the call of Algorithm 2's first steps. If Algorithm 2 moves instead,
        the points evaluated only for that poll are forgotten (:meth:`Objective.forget`):
        cache and ``n_evals`` are then as without speculation. Speculation is used only
        while the budget cannot run out within this call and the next poll
        (``n_evals + 3 + 8 < max_evals``), so every ``exhausted`` check sees what it
        would without it. The answers are the same as without speculation for a forward
        model whose value for a gait does not depend on the batch it comes in
        (``tests/test_inverse_speculative.py`` checks the gaits on recorded requests).
        Off by default since the compiled loop and the thrust memo (issue 13): a forward
        call now costs ~10-20 us on top of its gaits, a gait ~35 us, and when Algorithm 2
        moves the speculation has paid for up to 8 gaits it forgets; on the 40 costliest
        signed requests GPS took 4.07 ms at worst without it, 4.56 ms with it
        (``docs/benchmarks.md``).
        """
        n_k = 4
        u = np.zeros((n_k, 4))
        inc = np.zeros(n_k)
        for k in range(n_k):
            a, b = 2 * k, 2 * k + 1
            # A neighbour that projects back onto x (a bound or line in the way) is no
            # direction: its "increase" of 0 would win and Algorithm 2 would sum null
            # moves (seen at the zero-amplitude corner, where -stroke and -pitch are null).
            null_a, null_b = _same(poll[a], x), _same(poll[b], x)
            if null_a and null_b:
                u[k], inc[k] = 0.0, np.inf
                continue
            best = b if null_a else a if null_b else (a if fp[a] <= fp[b] else b)
            u[k] = poll[best] - x  # projected mesh step along axis k
            inc[k] = fp[best] - fx
        order = np.argsort(inc, kind="stable")  # ascending increase
        # v_j = sum of the j + 1 smallest-increase directions, j = n_k - 1 .. 1
        vs = [u[order[: j + 1]].sum(axis=0) for j in range(n_k - 1, 0, -1)]
        first = project_z(x[None] + np.asarray(vs))  # (3, 4)
        spec_keys = []
        if (self.speculative_poll and m_next is not None
                and obj.n_evals + len(first) + len(POLL_DIRECTIONS) < obj.max_evals):
            spec = project_z(x + m_next * POLL_DIRECTIONS)  # the poll that follows a failure
            ok = _can_improve(obj, first, fx)  # the first steps evaluated without speculation
            taken = set(obj.keys(first[ok]))
            rows = []
            for row, k in zip(spec, obj.keys(spec)):
                if k not in taken and k not in obj._cache:
                    taken.add(k)
                    spec_keys.append(k)
                    rows.append(row)
            if rows:  # exact points (not their rounded keys), one call with the first steps
                obj.evaluate(np.vstack([first[ok], np.asarray(rows)]))
        f_first = self._evaluate_if_can_improve(obj, first, fx)
        for v, y, fy in zip(vs, first, f_first):
            if fy < fx - _IMPROVE:
                obj.forget(spec_keys)  # the refined poll is not next: as if never asked
                y, fy, _ = walk(obj, y, float(fy), v, self.line_batch)
                return True, y, fy
        return False, x, fx


class GeneralizedPatternSearcher(PatternSearcher):
    """The paper's GPS ("gps"): HJPS plus search upon poll failure (Algorithm 2)."""

    name = "gps"
    search_upon_failure = True
