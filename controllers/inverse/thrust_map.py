"""finsim's own searcher ("map"): a precomputed thrust map for warm starts and gradients,
refined by batched level-set Newton steps on the real forward model.

Step of the data flow: thrust request -> **inverse model** -> next gait.

Why: GPS is local, and with the LSTM the cost of a search is the number of gaits it
evaluates (about 70 us each) plus about 0.25 ms per forward call. GPS evaluates 8
gaits per poll and refines a mesh by halving. The forward model does not change
during a mission, so finsim evaluates it once on a grid and reuses it twice: to
choose warm starts and to know the thrust gradient everywhere without evaluating it.

Design:

1. **Thrust map** (once per forward model: cached on the model object, and on disk
   keyed by the model's fingerprint, :func:`thrust_map`): the regular
   grid of the normalised motor box ``MOTOR_LOWER..MOTOR_UPPER`` (both thrust signs,
   ``finsim.gait.to_motor``) with ``map_spacing_steps`` (default 1 step) along every
   axis (12 x 23 x 11 x 9 = 27 324 nodes). Only in-domain gaits are evaluated: each
   node is projected onto the domain (an unattainable node lands on an attainability
   line, the high-thrust edge) and takes its projection's thrust, which is what the
   saturating motors would realise; a node of negative pitch takes minus the thrust of
   its positive twin (the paper's symmetry), so only the 10 530 distinct positive-half
   gaits are evaluated, in batched calls of at most 4096. The gradient field ``dT/dz`` (N per
   step) is the central difference of the node values (``np.gradient``).
2. **Warm starts** per request, without a forward call: the map's in-domain points are
   ranked by the full loss against the current gait and the target (equal losses: the
   lower map index first, the same on every CPU); the starts are the
   projected current gait, the ``n_starts`` best map points (at least
   ``2 * map_spacing`` apart, so not one basin) and the ``n_nearest`` points nearest in
   ``L_k`` among those within ``thrust_tol_n`` of the target. A map point's thrust is
   the forward model's own value, so it enters the search's cache without a call.
3. **Refinement by level-set Newton steps**, every live start in ONE batched call per
   iteration. From a point ``z`` with thrust ``T`` and gradient ``g`` the next point is
   the point of the linearised level set ``T + g . (y - z) = T_target`` nearest the
   *current gait* ``z_c``::

       y = z_c + (T_target - T - g . (z_c - z)) g / |g|^2

   projected onto the domain; coordinates the projection clips are held and the step is
   re-solved on the free ones (one active-set pass). Why this step: for the loss
   ``w_t |dT| + w_k |dz|`` the local optimum lies on the level set at its point nearest
   the current gait where ``w_t |g| > w_k``, and is the current gait itself otherwise
   (always a candidate), so one step serves every weight. ``g`` at a new point is the
   map's gradient there (multilinear interpolation) corrected along the step ``s`` by
   the secant condition ``g . s = T(y) - T(z)`` (a rank-one, Broyden-type update), so
   each iteration costs one gait per start and the thrust error falls superlinearly.
   The first step of the current gait's start uses the map's interpolated thrust, so
   the start and all first steps share the first call. After the first call the
   ``keep`` best starts continue; a start stops within ``tol_n`` of the target. The
   answer is the evaluated point of lowest loss. With only two refinement calls the
   Newton iterates are not always converged, so each refinement call also evaluates
   the scaled steps ``z + a (y - z)`` for ``a`` in ``step_scales`` (0.5, 1.5): a
   one-call line search that brought the mean losses of 3 calls to within 2 % of 6
   calls (``docs/benchmarks.md``). The steps of all starts are computed
   together (:meth:`ThrustMapSearcher.newton_steps`, vectorised numpy).
4. **Bounded cost**: at most ``max_iterations`` forward calls (default 3) and
   ``4 + 2 (n_starts + n_nearest) + keep (1 + len(step_scales)) (max_iterations - 1)``
   gaits (default 20) per search, whatever the request. On a reversal the pitch flip of the current command
   (:func:`finsim.controllers.inverse.base.reversal_flip`) is one more start, evaluated with its
   first Newton step in the first call, so the base's separate
   :func:`~finsim.controllers.inverse.base.choose_start` call is not made
   (:meth:`ThrustMapSearcher.choose_start` is a no-op). Why 3: with the LSTM a call costs ~40 us plus ~33 us per
   gait, so three calls of a dozen gaits leave room for the searcher's own numpy work
   within 1 ms (issue 13; ``docs/benchmarks.md`` has the losses before and after).

Domain: every evaluated point is projected (``finsim.gait.project_motor``).

Speed: the optional C extension ``_map_starts`` (``controllers/inverse/_map_starts.c``)
runs the warm starts, the interpolation, the Newton steps and the scaled steps with the
numpy paths' arithmetic in the same order (bit-identical answers,
``tests/test_inverse_map_parity.py``); the numpy paths stay for installs without it. Its
warm starts visit only the boxes of the map (:meth:`ThrustMap.blocks`) whose lower bound of
the loss can still rank (a few hundred of the ~20 000 points, not the whole thrust band of
the ranked losses), and between two forward calls ``_run`` makes one kernel call
(``start_points``, ``refine``) instead of some 10 to 30 numpy calls. With the fused LSTM
and the thrust memo, everything after the warm starts is one call (``_map_starts.run``,
:meth:`ThrustMapSearcher._search_compiled`): the refinement, the Objective's cache and
terms, the direct kernel call and the result's terms, the same statements
(``tests/test_inverse_map_run.py``: every result field and the memo equal).
One caveat: the warm starts' ``L_k`` reproduces the bits of numpy's ``z @ z_c`` under
OpenBLAS (numpy's wheels); under another BLAS the two paths may round ``L_k`` apart in the
last bit and order exact ties differently, so the starts (valid either way) and with them
the answers may differ. Nothing checks that at run time; ``kernel=False`` takes numpy's.
"""

from __future__ import annotations

import numpy as np

from finsim import gait as gait_mod
from finsim.controllers.inverse.base import Searcher, check_positive, reversal_flip
from finsim.controllers.inverse.loss import Objective, SearchResult, gait_of, project_z
from finsim.controllers.inverse.map_table import ThrustMap, cache_dir, grid_axes, thrust_map  # noqa: F401

try:  # the optional one-pass warm-start kernel (controllers/inverse/_map_starts.c)
    from finsim.controllers.inverse import _map_starts
except ImportError:  # not built (no C compiler at install): the numpy passes run instead
    _map_starts = None

_TOP = 64  # map points ranked for the separated starts


class ThrustMapSearcher(Searcher):
    """Thrust-map warm starts + batched level-set Newton refinement ("map").

    Options: ``map_spacing_steps`` (1.0), ``n_starts`` (3), ``n_nearest`` (1),
    ``thrust_tol_n`` (0.02 N, for the nearest thrust-matching starts), ``keep`` (2),
    ``max_iterations`` (3, forward calls per search), ``step_scales`` ((0.5, 1.5),
    scaled Newton steps evaluated beside each refinement), ``tol_n`` (1e-4 N), ``kernel``
    (None: the compiled kernels ``_map_starts`` for the warm starts, the interpolation and
    the Newton steps when they are built; False: the numpy paths; True: the kernels or
    ``ValueError``; the answers are the same bits either way), plus the common options of
    :class:`~finsim.controllers.inverse.base.Searcher`. The map is built at construction
    (cached per forward model).

    Raises:
      ValueError: a bad option, or ``kernel=True`` without the compiled kernel.
    """

    name = "map"

    def __init__(self, forward_model, map_spacing_steps: float = 1.0, n_starts: int = 3,
                 n_nearest: int = 1, thrust_tol_n: float = 0.02, keep: int = 2,
                 max_iterations: int = 3, tol_n: float = 1e-4,
                 step_scales: tuple = (0.5, 1.5), kernel: bool | None = None, **common):
        super().__init__(forward_model, **common)
        self.map_spacing_steps = check_positive("map_spacing_steps", map_spacing_steps)
        self.n_starts = check_positive("n_starts", n_starts, integer=True, allow_zero=True)
        self.n_nearest = check_positive("n_nearest", n_nearest, integer=True, allow_zero=True)
        self.thrust_tol_n = check_positive("thrust_tol_n", thrust_tol_n)
        self.keep = check_positive("keep", keep, integer=True)
        self.max_iterations = check_positive("max_iterations", max_iterations, integer=True)
        self.tol_n = check_positive("tol_n", tol_n, allow_zero=True)
        self.step_scales = tuple(check_positive("step_scales", a) for a in step_scales)
        self.map = thrust_map(forward_model, self.map_spacing_steps)
        self._buffers = None  # warm_starts' work arrays over the map's points, made on first use
        # the compiled kernels when built (kernel=False: the numpy paths, for comparison)
        if kernel is not None and not isinstance(kernel, bool):
            raise ValueError(f"kernel = {kernel!r}: must be True, False or None (auto)")
        self.kernel = _map_starts is not None if kernel is None else kernel
        if self.kernel and _map_starts is None:
            raise ValueError("kernel=True needs the compiled finsim.controllers.inverse._map_starts "
                             "(built at install with a C compiler); it is not there")
        m = len(self.map.thrust_n) if self.kernel else 0
        # the kernel's outputs (this searcher's scratch): chosen indices, and the points
        # within thrust_tol_n with their L_k
        self._kernel_out = (np.empty(self.n_starts, dtype=np.int64), np.empty(m, dtype=np.int64), np.empty(m))
        # what the kernel reads: the map sorted by thrust, each sorted point's map index
        self._kernel_map = ((*self.map.sorted_by_thrust(), *self.map.in_map_order(), *self.map.blocks())
                            if self.kernel else None)
        # the domain as the kernel's projection takes it: motor bounds, step sizes, the two lines
        self._kernel_scales = np.asarray(self.step_scales, dtype=np.float64)
        self._kernel_domain = (np.ascontiguousarray(gait_mod.MOTOR_LOWER, dtype=np.float64),
                               np.ascontiguousarray(gait_mod.MOTOR_UPPER, dtype=np.float64),
                               np.ascontiguousarray(gait_mod.STEP_SIZES, dtype=np.float64),
                               np.array([*gait_mod.STROKE_LINE_DEG, *gait_mod.PITCH_LINE_DEG], dtype=np.float64))
        # what the fused kernels of _run read (_start_points, _refine): the map's node values
        # and, in one float64 array, the grid, the domain and the step scales (the layout of
        # ctx_from in _map_starts.c; the integers are small, exact in float64)
        values, lo, h, i_max, strides, offsets, corner = self.map._kernel_grid
        self._kernel_values = values
        self._kernel_ctx = np.concatenate([lo, h, i_max, strides, offsets, corner.reshape(-1),
                                           *self._kernel_domain, self._kernel_scales]).astype(np.float64)

    def warm_starts(self, obj: Objective) -> tuple[np.ndarray, np.ndarray]:
        """Map starts ``(s, 4)`` and their thrust ``(s,)`` (N) for one request.

        With the kernel: one visit of the map sorted by thrust (``_map_starts.choose``),
        the same starts as the numpy passes (:meth:`_warm_starts_numpy`, taken for
        ``w_e > 0``). Equal losses (common on the grid: points at equal distance from the
        current gait) rank by the lower map index first, in both paths: finsim's rule, so
        the starts are the same on every CPU (numpy's ``argpartition`` alone picks tied
        points differently with and without AVX-512). Both write into work arrays kept
        by the searcher (allocated once: a fresh 200 kB temporary per pass cost more than
        the arithmetic), so one searcher object must not search from two threads at once.
        """
        mp = self.map
        if self.kernel and not (obj.w_e > 0.0 and mp.power_w is not None):
            zc = obj.z_current
            out, near_idx, near_lk = self._kernel_out
            n, n_near, near_full = _map_starts.choose(
                *self._kernel_map, float(obj.target_n), float(zc[0]), float(zc[1]), float(zc[2]),
                float(zc[3]), float(zc @ zc), obj.w_t, obj.w_k, _TOP, self.n_starts,
                (2.0 * self.map_spacing_steps) ** 2, self.thrust_tol_n, self.n_nearest, out, near_idx, near_lk)
            chosen = out[:n].tolist()
            if self.n_nearest and n_near:
                if near_full:  # (more nearest points asked than the kernel ranks) the run, ordered here
                    lk_near = near_lk[:n_near]
                    nearest = near_idx[:n_near][np.argsort(lk_near, kind="stable")[: self.n_nearest]].tolist()
                else:
                    nearest = near_idx[:n_near].tolist()
                for i in nearest:
                    if i not in chosen:
                        chosen.append(i)
            idx = np.asarray(chosen, dtype=int)
            return mp.z[idx], mp.thrust_n[idx]
        return self._warm_starts_numpy(obj)

    def _warm_starts_numpy(self, obj: Objective) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`warm_starts` in numpy passes (the path without the kernel, and for ``w_e > 0``)."""
        mp = self.map
        buf = self._buffers
        if buf is None:
            m = len(mp.thrust_n)
            buf = self._buffers = (np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m, dtype=bool))
        lt, lk, approx, tmp, near_mask = buf
        np.subtract(obj.target_n, mp.thrust_n, out=lt)
        np.abs(lt, out=lt)  # L_t of every map point, N
        # |z - z_c|^2 = |z|^2 - 2 z . z_c + |z_c|^2 (one matrix-vector product)
        zc = obj.z_current
        np.matmul(mp.z, zc, out=lk)
        np.multiply(2.0, lk, out=lk)
        np.subtract(mp.z_sq, lk, out=lk)
        np.add(lk, float(zc @ zc), out=lk)
        np.maximum(lk, 0.0, out=lk)
        np.sqrt(lk, out=lk)  # L_k of every map point, steps
        np.multiply(obj.w_t, lt, out=approx)
        np.add(approx, np.multiply(obj.w_k, lk, out=tmp), out=approx)  # w_t L_t + w_k L_k
        if obj.w_e > 0.0 and mp.power_w is not None:
            approx = approx + obj.w_e * obj.efficiency_loss(mp.thrust_n, mp.power_w)
        min_sep2 = (2.0 * self.map_spacing_steps) ** 2
        # the best few dozen by the map's loss, in ascending (loss, map index) order: an
        # argpartition for the boundary value, then the points below it and the first equal
        # ones by index (numpy's selection alone picks and orders tied points differently on
        # different CPUs: its AVX-512 path unlike its generic one)
        top = min(len(approx), _TOP)
        thr = approx[np.argpartition(approx, top - 1)[top - 1]]
        below = np.flatnonzero(approx < thr)
        cand = np.concatenate([below, np.flatnonzero(approx == thr)[: top - len(below)]])
        cand = cand[np.argsort(approx[cand], kind="stable")]
        # at least 2 map spacings apart: ((a + b) + c) + d of the squared differences, the
        # order of np.sum over 4 values, in Python floats (a few rows are looked at)
        chosen: list[int] = []
        chosen_z: list[list[float]] = []
        n_starts = self.n_starts
        if n_starts:
            for i, (a0, a1, a2, a3) in zip(cand.tolist(), mp.z[cand].tolist()):
                for b0, b1, b2, b3 in chosen_z:
                    d0, d1, d2, d3 = a0 - b0, a1 - b1, a2 - b2, a3 - b3
                    if d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 < min_sep2:
                        break
                else:
                    chosen.append(i)
                    chosen_z.append((a0, a1, a2, a3))
                    if len(chosen) >= n_starts:
                        break
        if self.n_nearest:
            np.less_equal(lt, self.thrust_tol_n, out=near_mask)
            near = np.flatnonzero(near_mask)
            if len(near):
                # ascending (L_k, map index): near is in index order and the sort is stable
                for i in near[np.argsort(lk[near], kind="stable")[: self.n_nearest]].tolist():
                    if i not in chosen:
                        chosen.append(i)
        idx = np.asarray(chosen, dtype=int)
        return mp.z[idx], mp.thrust_n[idx]

    def _scaled_steps(self, cur_z: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        """``project_z(cur + a (nxt - cur))`` for each ``a`` in ``step_scales``, stacked: ``(len(scales) k, 4)``."""
        if self.kernel:
            cur = np.ascontiguousarray(cur_z, dtype=np.float64)
            k = cur.shape[0]
            out = np.empty((len(self.step_scales) * k, 4))
            if _map_starts.scaled(cur, np.ascontiguousarray(nxt, dtype=np.float64), self._kernel_scales,
                                  *self._kernel_domain, k, out):
                return out
        step = nxt - cur_z
        return project_z(np.vstack([cur_z + a * step for a in self.step_scales]))

    def _interpolate(self, z) -> tuple[np.ndarray, np.ndarray]:
        """The map's interpolation ``(k,)``, ``(k, 4)`` at ``z`` ``(k, 4)``: by the kernel when it is used."""
        return self.map.interpolate_kernel(z) if self.kernel else self.map.interpolate(z)

    def newton_steps(self, obj: Objective, z, thrust_n, grad) -> np.ndarray:
        """Points of the linearised level sets nearest the current gait, projected, ``(k, 4)``.

        One per start: ``z``, ``grad`` ``(k, 4)``, thrust ``(k,)`` N. With the kernel, the
        same statements in C (bit-identical); a non-finite point takes the numpy path,
        which raises naming it.
        """
        if self.kernel:
            z = np.ascontiguousarray(z, dtype=np.float64)
            k = z.shape[0]
            out = np.empty((k, 4))
            if _map_starts.newton(z, np.ascontiguousarray(thrust_n, dtype=np.float64),
                                  np.ascontiguousarray(grad, dtype=np.float64),
                                  np.ascontiguousarray(obj.z_current, dtype=np.float64), float(obj.target_n),
                                  *self._kernel_domain, k, out):
                return out
        return self._newton_steps_numpy(obj, z, thrust_n, grad)

    def _newton_steps_numpy(self, obj: Objective, z, thrust_n, grad) -> np.ndarray:
        """:meth:`newton_steps` in numpy (the path without the kernel)."""
        zc = obj.z_current
        z = np.asarray(z, dtype=float)
        g = np.asarray(grad, dtype=float)
        t = np.asarray(thrust_n, dtype=float)
        gg = np.einsum("ij,ij->i", g, g)
        flat = gg <= 1e-18
        r = (obj.target_n - t - np.einsum("ij,ij->i", g, zc - z)) / np.where(flat, 1.0, gg)
        y = zc + r[:, None] * g
        py = project_z(y)
        held = np.abs(py - y) > 1e-9
        n_held = np.count_nonzero(held, axis=1)
        part = (n_held > 0) & (n_held < 4) & ~flat  # some coordinates clipped, not all
        if part.any():  # one active-set pass: hold the clipped coordinates, re-solve on the rest
            gf = np.where(held[part], 0.0, g[part])
            gff = np.einsum("ij,ij->i", gf, gf)
            ok = gff > 1e-18
            base = np.where(held[part], py[part], zc)
            r2 = (obj.target_n - t[part] - np.einsum("ij,ij->i", g[part], base - z[part])) / np.where(ok, gff, 1.0)
            py2 = project_z(base + r2[:, None] * gf)
            sub = py[part]
            sub[ok] = py2[ok]
            py[part] = sub
        if flat.any():
            py[flat] = z[flat]
        return py

    def choose_start(self, obj: Objective) -> None:
        """Nothing: a reversal's pitch flip is one of the starts of the first call (``_run``)."""

    def _start_points(self, obj: Objective, own: np.ndarray, z_map: np.ndarray, t_map: np.ndarray) -> np.ndarray:
        """The first call's points ``(2 n, 4)``: the ``n`` starts (``own`` rows, then the map's)
        and the first Newton step of each.

        One interpolation for all starts (row by row the same arithmetic as one per group);
        the map points keep their own thrust (N), the others take the interpolated one. With
        the kernel one C call (``_map_starts.start_points``, the same statements); a
        non-finite point takes the numpy statements, which raise naming it.
        """
        if self.kernel:
            out = np.empty((2 * (len(own) + len(z_map)), 4))
            if _map_starts.start_points(self._kernel_values, self._kernel_ctx, np.ascontiguousarray(own),
                                        np.ascontiguousarray(z_map), np.ascontiguousarray(t_map),
                                        np.ascontiguousarray(obj.z_current), float(obj.target_n), out):
                return out
        starts = np.vstack([own, z_map])
        t_est, grads = self._interpolate(starts)
        thrust_est = np.concatenate([t_est[:len(own)], t_map])
        return np.vstack([starts, self.newton_steps(obj, starts, thrust_est, grads)])

    def _refine(self, obj: Objective, prev_z, prev_t, cur_z, cur_t):
        """One refinement step of the live starts: ``(prev_z, prev_t, cand)`` or None when none is live.

        The live starts are those still farther than ``tol_n`` from the target that moved in
        their last step; ``prev_z`` ``(kl, 4)``, ``prev_t`` ``(kl,)`` are their current points
        and thrusts (N), ``cand`` ``(kl (1 + len(step_scales)), 4)`` their Newton steps (the
        first ``kl`` rows) and the scaled steps. The gradient is the map's at the current
        point corrected along the last step by the secant condition ``g . s = T(z1) - T(z0)``.
        With the kernel one C call (``_map_starts.refine``, the same statements); a
        non-finite point takes the numpy statements, which raise naming it.
        """
        if self.kernel:
            cur_t = np.ascontiguousarray(cur_t)
            k = len(cur_t)
            cand = np.empty(((1 + len(self.step_scales)) * k, 4))
            live_z, live_t = np.empty((k, 4)), np.empty(k)
            kl = _map_starts.refine(self._kernel_values, self._kernel_ctx, np.ascontiguousarray(prev_z),
                                    np.ascontiguousarray(prev_t), np.ascontiguousarray(cur_z), cur_t,
                                    np.ascontiguousarray(obj.z_current), float(obj.target_n), self.tol_n,
                                    cand, live_z, live_t)
            if kl == 0:
                return None
            if kl > 0:
                return live_z[:kl], live_t[:kl], cand[:(1 + len(self.step_scales)) * kl]
        live = np.abs(obj.target_n - cur_t) > self.tol_n
        live &= np.any(np.abs(cur_z - prev_z) > 1e-12, axis=1)
        if not live.any():
            return None
        prev_z, prev_t, cur_z, cur_t = prev_z[live], prev_t[live], cur_z[live], cur_t[live]
        _, g = self._interpolate(cur_z)
        s = cur_z - prev_z
        ss = np.einsum("ij,ij->i", s, s)
        sec = ss > 1e-18  # secant correction: g . s = T(z1) - T(z0)
        corr = ((cur_t - prev_t) - np.einsum("ij,ij->i", g, s)) / np.where(sec, ss, 1.0)
        g = g + np.where(sec, corr, 0.0)[:, None] * s
        nxt = self.newton_steps(obj, cur_z, cur_t, g)
        cand = np.vstack([nxt, self._scaled_steps(cur_z, nxt)]) if self.step_scales else nxt
        return cur_z, cur_t, cand

    #: whether a search may run in one compiled call (``_map_starts.run``) where it can; tests
    #: switch it off to compare with the Python statements
    fused_run = True

    def _search(self, obj: Objective, rng: np.random.Generator) -> SearchResult:
        """:meth:`Searcher._search`, in one compiled call after the warm starts where it can
        (:meth:`_search_compiled`), else in Python; the same answer either way."""
        out = self._search_compiled(obj) if self.fused_run else None
        return super()._search(obj, rng) if out is None else out

    def _search_compiled(self, obj: Objective) -> SearchResult | None:
        """The search after the warm starts by ``_map_starts.run``: :meth:`_run`, the base's
        check against the start and :meth:`Objective.result` in C, with the Objective's cache
        and terms and the direct kernel call with the searcher's memo (its statements, in
        order: every field of the result is the Python path's). None where it does not
        apply (no kernel, ``w_e > 0``, no direct kernel call: not the fused LSTM with a
        memo) or where the Python path must run (a non-finite point: it raises naming it).
        Why: the Python path's glue between its C calls (about 15 calls into C and numpy
        per search, each touching caches the LSTM has just evicted) cost about 0.2 ms of the
        worst ~0.9 ms search (issue 13)."""
        if not self.kernel or obj.w_e != 0.0:
            return None
        gbuf, tbuf, _, direct = obj.kernel_io()
        if not direct:
            return None
        z_map, t_map = self.warm_starts(obj)
        flip = reversal_flip(obj)
        own = obj.z_start[None] if flip is None else np.vstack([obj.z_start, flip])
        out = _map_starts.run(self._kernel_values, self._kernel_ctx, np.ascontiguousarray(own, dtype=np.float64),
                              np.ascontiguousarray(z_map, dtype=np.float64), np.ascontiguousarray(t_map, dtype=np.float64),
                              np.ascontiguousarray(obj.z_current, dtype=np.float64), float(obj.target_n), obj.w_t,
                              obj.w_k, min(self.keep, 2 ** 62), min(self.max_iterations, 2 ** 62), self.tol_n,
                              min(obj.max_evals, 2 ** 62),
                              gbuf, tbuf, *direct)
        if out is None:
            return None
        z0, z1, z2, z3, loss, thrust, lt, lk, s_loss, s_thrust, s_lt, s_lk, n_iter, n_evals, n_calls = out
        obj.n_evals, obj.n_calls = n_evals, n_calls
        z_best = np.array([[z0, z1, z2, z3]])
        if loss > s_loss:  # Searcher._search: never worse than the start
            z_best, loss, thrust, lt, lk = obj.z_start[None], s_loss, s_thrust, s_lt, s_lk
        return SearchResult(gait=gait_of(z_best), thrust_n=thrust, loss=loss, thrust_loss_n=lt,
                            kinematic_loss=lk, efficiency_loss=0.0, n_evals=n_evals, n_calls=n_calls,
                            start_loss=s_loss, searcher=self.name, n_iterations=n_iter)

    def _run(self, obj: Objective, rng: np.random.Generator):
        z_map, t_map = self.warm_starts(obj)
        flip = reversal_flip(obj)
        # a reversal: the pitch flip is a start too, in the same call
        own = obj.z_start[None] if flip is None else np.vstack([obj.z_start, flip])
        if obj.w_e == 0.0:
            obj.seed(z_map, t_map)  # the model's own values: no forward call needed
        # Call 1: the start (and its flip), the map starts and the first Newton step of every start.
        pts = self._start_points(obj, own, z_map, t_map)
        n = len(pts) // 2
        starts, steps = pts[:n], pts[n:]
        loss, thrust, _, _, _ = obj.terms(pts)
        thrust_s = thrust[:n]
        loss_y, thrust_y = loss[n:], thrust[n:]
        j = int(np.argmin(loss))
        best_z, best_f = pts[j].copy(), float(loss[j])
        # Continue from the keep best first steps.
        order = np.argsort(loss_y, kind="stable")[: self.keep]
        prev_z, prev_t = starts[order], thrust_s[order]
        cur_z, cur_t = steps[order], thrust_y[order]
        n_iter = 1
        while n_iter < self.max_iterations and len(cur_z) and not obj.exhausted:
            step = self._refine(obj, prev_z, prev_t, cur_z, cur_t)
            if step is None:
                break
            prev_z, prev_t, cand = step
            loss_a, thrust_a, _, _, _ = obj.terms(cand)  # ONE call for every live start
            n_iter += 1
            k = int(np.argmin(loss_a))
            if loss_a[k] < best_f:
                best_f, best_z = float(loss_a[k]), cand[k].copy()
            cur_z, cur_t = cand[:len(prev_z)], thrust_a[:len(prev_z)]
        return best_z, n_iter
