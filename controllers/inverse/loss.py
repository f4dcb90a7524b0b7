"""Inverse-model loss and the per-search objective every searcher minimises.

Step of the data flow: thrust request -> **inverse model** -> next gait.

The loss of a proposed gait ``y`` given the current gait ``x`` (paper Eq. 1-3):

    L = w_t * L_t + w_k * L_k + w_e * L_e
    L_t = |T_target - T_pred(y)|              (N)
    L_k = || (y - x) / s ||_2                 (step sizes, ``finsim.gait.kinematic_loss``)
    L_e = efficiency loss (below)             (dimensionless)

Efficiency loss (the paper defines propulsive efficiency ``eta = T U / P`` but sets
``w_e = 0`` because it has no flow-speed data; finsim's choice, documented in
``docs/inverse.md``):

* with a flow speed ``U > 0`` (option ``flow_speed_m_s``): ``L_e = 1 - clip(eta, 0, 1)``
  with ``eta = T_pred U / P_pred``;
* at ``U = 0`` (the paper's tank, the default) ``eta`` is identically zero and useless,
  so ``L_e = P_pred / P_scale`` (option ``power_scale_w``, default 1 W): the power the
  gait costs, in units of ``P_scale``. Lower is better; at a fixed thrust it ranks
  gaits by thrust per watt.

A non-zero ``w_e`` needs a forward model with ``mean_power_w``; otherwise
:class:`Objective` raises ``ValueError`` saying so.

Search space (finsim's choice, ``docs/inverse.md``): every search runs in the
normalised *motor space* (``finsim.gait.to_motor``): stroke amplitude ``>= 0``, signed
pitch amplitude, frequency, offset, all in step sizes. A reverse gait of the paper,
``(-s, -p, f, -o)``, is the motor command ``(s, -p, f, o)`` that the plants execute (fin
turned, pitch history negated), so both halves form one connected box in which the pitch
sign carries the thrust sign. The forward model is still asked for positive-half gaits
only and the paper's symmetry gives the thrust of the other half: ``T(s, -p, f, o) =
-T(s, p, f, o)`` in motor coordinates. ``L_k`` is measured in motor space from the
actual current gait, so a reversal costs the pitch flip. ``z_start`` begins as the
projected current motor command, whatever the sign of the request; a searcher may move it
before it searches (``base.choose_start``: the pitch flip on a reversal; the pattern
searches' ``starts.grid_start``), by loss.
:meth:`Objective.result` returns the answer in the paper's notation.

Domain: searchers *project* candidates (``finsim.gait.project_motor``: clip to the
bounds, then clip each amplitude to its attainability line at the candidate's
frequency) rather than reject them, so every evaluated and every returned gait is inside
the bounds and attainable. A current gait outside the domain is allowed: the search
starts from its projection, while ``L_k`` is always measured from the actual current
gait.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Final

import numpy as np

from finsim import gait as gait_mod
from finsim.controllers.inverse.checks import (  # noqa: F401  (the searchers import them from here too)
    MAX_TARGET_N,
    REVERSAL_PRICINGS,
    ForwardModelError,
    check_choice,
    check_current_gait,
    check_reversal,
    check_target,
    check_weights,
    has_power,
    non_finite_error,
)

try:  # the optional compiled terms (controllers/inverse/_pattern.c)
    from finsim.controllers.inverse import _pattern as _objective_kernel
except ImportError:
    _objective_kernel = None
_KERNEL_ROWS: Final = 256  # rows per terms() call the compiled path takes (more: numpy)
# the positive-half bounds the direct kernel call takes a gait within (else mean_thrust_n)
_KERNEL_BOUNDS: Final = np.ascontiguousarray(np.concatenate([gait_mod.LOWER, gait_mod.UPPER]), dtype=float)
MEMO_SIZE: Final = 4096  # gaits a searcher's thrust memo keeps (Objective, memo)
_KEY_DECIMALS: Final = 9  # rounding of normalised coordinates for the evaluation cache


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """The answer of one inverse search.

    Losses are those of ``gait`` against the actual current gait and the actual target.
    """

    gait: np.ndarray  # (4,) proposed gait, finsim.gait.COLUMNS order, in the domain of its half
    thrust_n: float  # forward-model mean thrust of ``gait``, N (signed)
    loss: float  # overall loss L = w_t L_t + w_k L_k + w_e L_e
    thrust_loss_n: float  # L_t = |T_target - thrust_n|, N
    kinematic_loss: float  # L_k from the current gait, step sizes
    efficiency_loss: float  # L_e (0.0 when w_e = 0 and no power was evaluated)
    n_evals: int  # distinct gaits evaluated by the forward model
    n_calls: int  # batched forward-model calls (mean_thrust_n and mean_power_w)
    start_loss: float  # loss of the search's start (Objective.z_start: see the module docstring)
    searcher: str  # name of the searcher that produced it
    n_iterations: int = 0  # searcher-specific iteration count (polls, generations, ...)


_STEPS: Final = np.asarray(gait_mod.STEP_SIZES, dtype=float)  # (4,) step sizes of the normalisation


def project_z(z) -> np.ndarray:
    """Project normalised motor-space points ``(k, 4)`` onto the domain (bounds + lines).

    ``to_normalised(project_motor(from_normalised(z)))`` with the same arithmetic, without
    the wrappers' checks but the finiteness one (a NaN raises as ``as_gaits`` does).
    """
    g = gait_mod._project(np.atleast_2d(np.asarray(z, dtype=float)) * _STEPS,
                          gait_mod.MOTOR_LOWER, gait_mod.MOTOR_UPPER)
    if not np.isfinite(g).all():
        gait_mod.as_gaits(g)  # raises naming the row and column
    return g / _STEPS


_STEPS_F: Final = tuple(float(v) for v in _STEPS)
_LO_F: Final = tuple(float(v) for v in gait_mod.MOTOR_LOWER)
_HI_F: Final = tuple(float(v) for v in gait_mod.MOTOR_UPPER)


def project_z_row(z) -> np.ndarray:
    """:func:`project_z` of one finite normalised point ``(4,)``, in Python floats: the same
    IEEE operations in the same order (clip as max then min, then the two lines), so the
    same bits; ``(4,)``. A non-finite point takes :func:`project_z` (which raises)."""
    z0, z1, z2, z3 = (float(v) for v in z)
    if not math.isfinite(z0 + z1 + z2 + z3):
        return project_z(np.asarray(z, dtype=float))[0]
    out = []
    for v, st, lo, hi in zip((z0, z1, z2, z3), _STEPS_F, _LO_F, _HI_F):
        g = v * st
        g = g if g > lo else lo
        out.append(g if g < hi else hi)
    g0, g1, ff, g3 = out
    s_max = gait_mod.STROKE_LINE_DEG[0] - gait_mod.STROKE_LINE_DEG[1] * ff
    g0 = g0 if g0 < s_max else s_max
    p_max = gait_mod.PITCH_LINE_DEG[0] - gait_mod.PITCH_LINE_DEG[1] * ff
    g1 = g1 if g1 > -p_max else -p_max
    g1 = g1 if g1 < p_max else p_max
    return np.array([g0 / _STEPS_F[0], g1 / _STEPS_F[1], ff / _STEPS_F[2], g3 / _STEPS_F[3]])


def trim_memo(memo: dict) -> None:
    """Drop the oldest half of a thrust memo beyond ``MEMO_SIZE // 2`` (insertion order):
    bounded memory; a kept value never changes."""
    for k in list(itertools.islice(memo, len(memo) - MEMO_SIZE // 2)):
        del memo[k]


def motor_to_positive(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positive-half gaits ``(k, 4)`` and thrust signs ``(k,)`` of motor commands ``(k, 4)``.

    ``(s, p, f, o) -> (s, |p|, f, o)``: the gait the forward model is asked for; its
    thrust times the sign is the thrust of the command.
    """
    m = np.atleast_2d(np.asarray(m, dtype=float))
    sign = gait_mod.motor_sign(m)
    pos = m.copy()
    pos[:, 1] = np.abs(m[:, 1])
    return pos, sign


class Objective:
    """The loss of one search, in normalised motor space, with an evaluation cache.

    Args:
      forward_model: object with ``mean_thrust_n(gaits (k, 4)) -> (k,)`` (N) and, for
        ``w_e > 0``, ``mean_power_w(gaits (k, 4)) -> (k,)`` (W).
      target_thrust_n: requested thrust, N, ``|T| <= MAX_TARGET_N``.
      current_gait: ``(4,)`` gait of either half (may be outside the domain).
      w_t, w_k, w_e: loss weights, finite and >= 0.
      flow_speed_m_s: flow speed for the propulsive efficiency, m/s (>= 0).
      power_scale_w: power scale of ``L_e`` at zero flow speed, W (> 0).
      max_evals: evaluation budget; :attr:`exhausted` turns true once reached.
      memo: a thrust memo shared across searches (a dict ``{positive-half gait (4,)
        float64 bytes: thrust N}``, the searcher's), or None. Only for a forward model whose value for a gait does
        not depend on the batch it comes in (``batch_invariant``), and only with
        ``w_e = 0``: a gait the model has already answered, in this search or an earlier
        one of the same searcher, is read from it instead of asked again. It still counts
        as an evaluation (``n_evals``, the budget): only ``n_calls`` and the model's work
        drop, the losses and answers are the same bits.
      reversal: how a change of thrust sign is priced: ``"motor"`` (default, finsim's
        choice: ``L_k`` between motor commands, so the pitch flip costs ``2 |p| / s_p``)
        or ``"free-turn"`` (the paper's symmetry read literally: the fin turns round for
        free, ``L_k`` is measured from the pitch-flipped current command; a sensitivity
        option, ``docs/inverse.md``).

    ``evaluate(z)`` takes normalised, already projected motor-space points ``(k, 4)``,
    evaluates the ones not in the cache in ONE batched ``mean_thrust_n`` call on their
    positive-half gaits (plus one ``mean_power_w`` call when ``w_e > 0``) and returns
    their losses ``(k,)``.

    Attributes used by the searchers: ``target_n`` (the target, N, signed: the motor box
    holds both signs), ``z_current`` (the actual current command, normalised, may be
    outside the domain) and ``z_start`` (its projection, which a searcher may move to a
    better start before it searches).
    """

    def __init__(self, forward_model, target_thrust_n, current_gait, w_t, w_k, w_e=0.0,
                 flow_speed_m_s: float = 0.0, power_scale_w: float = 1.0,
                 max_evals: int = 10_000, reversal: str = "motor", memo: dict | None = None):
        check_reversal(reversal)
        if not callable(getattr(forward_model, "mean_thrust_n", None)):
            raise ValueError(
                f"forward_model: {type(forward_model).__name__} has no mean_thrust_n(gaits)"
            )
        self.model = forward_model
        self.target_n = check_target(target_thrust_n)
        self.w_t, self.w_k, self.w_e = check_weights(w_t, w_k, w_e)
        self.current = check_current_gait(current_gait)
        if self.w_e > 0.0 and not has_power(forward_model):
            raise ValueError(
                f"w_e = {self.w_e:g} > 0 needs a forward model that predicts power "
                f"(mean_power_w); {type(forward_model).__name__} does not. Use w_e = 0."
            )
        self.flow_speed_m_s = float(flow_speed_m_s)
        self.power_scale_w = float(power_scale_w)
        self.max_evals = int(max_evals)
        # to_normalised(to_motor(current)) written out (the gait is checked above): a
        # reverse gait (-s, -p, f, -o) is the command (s, -p, f, o)
        motor = self.current.copy()
        if motor[0] < 0 or motor[1] < 0:
            motor[0], motor[3] = -self.current[0], -self.current[3]
        self.z_current = (motor + 0.0) / _STEPS
        self.reversal = reversal
        if (reversal == "free-turn" and self.target_n != 0.0
                and np.sign(self.target_n) != gait_mod.motor_sign(self.z_current[None])[0]):
            # The paper's implicit reading: turning the fin round costs nothing, so L_k is
            # measured from the current kinematics in the request's direction.
            self.z_current = self.z_current * np.array([1.0, -1.0, 1.0, 1.0])
        self.z_start = project_z_row(self.z_current)  # (4,) in the domain
        # key -> (thrust_n of the command (signed), power_w)
        self._cache: dict[tuple, tuple[float, float]] = {}
        # exact bytes of a (4,) float64 row -> (the five (k,) arrays of a terms() call, row):
        # terms() of a row it has already answered, without keys or lookups (see terms)
        self._rows: dict[bytes, tuple[tuple, int]] = {}
        self.n_evals = 0
        self.n_calls = 0
        self.memo = memo if self.w_e == 0.0 else None  # power is not memoised
        # with a memo the compiled paths call the fused kernel themselves (_pattern.c,
        # direct_thrust; a gait outside the bounds goes to mean_thrust_n, which raises)
        self.kernel_spec = getattr(forward_model, "kernel_spec", None) if self.memo is not None else None
        self._kio = None  # the compiled paths' buffers and callbacks (kernel_io), made at first use

    @property
    def exhausted(self) -> bool:
        """True once the evaluation budget ``max_evals`` is used up."""
        return self.n_evals >= self.max_evals

    @staticmethod
    def key(z_row) -> tuple:
        """Cache key of one normalised point ``(4,)``: its coordinates rounded to 1e-9."""
        return tuple((np.round(np.asarray(z_row, dtype=float), _KEY_DECIMALS) + 0.0).tolist())

    @staticmethod
    def keys(z) -> list[tuple]:
        """Cache keys of the rows of ``z`` ``(k, 4)``: :meth:`key` of each row, in one rounding."""
        rounded = np.round(np.asarray(z, dtype=float).reshape(-1, 4), _KEY_DECIMALS) + 0.0
        return list(map(tuple, rounded.tolist()))

    def _fill(self, z: np.ndarray, keys: list[tuple] | None = None) -> None:
        new_keys, new_idx = [], []
        seen = set()
        cache = self._cache
        for i, k in enumerate(self.keys(z) if keys is None else keys):
            if k not in cache and k not in seen:
                seen.add(k)
                new_keys.append(k)
                new_idx.append(i)
        if not new_idx:
            return
        n_new = len(new_idx)
        # motor_to_positive(from_normalised(rows)), written out: (s, |p|, f, o) and the sign of p
        gaits = np.asarray(z, dtype=float)[new_idx] * _STEPS
        sign = np.where(gaits[:, 1] < 0, -1.0, 1.0)
        gaits[:, 1] = np.abs(gaits[:, 1])
        if self.memo is not None:
            thrust = self.model_thrust(gaits)
        else:
            thrust = np.asarray(self.model.mean_thrust_n(gaits), dtype=float).reshape(-1)
            self.n_calls += 1
        if self.w_e > 0.0:
            power = np.asarray(self.model.mean_power_w(gaits), dtype=float).reshape(-1)
            self.n_calls += 1
        else:
            power = None
        for name, out in (("mean_thrust_n", thrust), ("mean_power_w", power)):
            if out is not None and out.shape[0] != n_new:
                raise ValueError(
                    f"forward_model.{name} returned {out.shape[0]} values for "
                    f"{n_new} gaits"
                )
        for name, out in (("mean_thrust_n", thrust), ("mean_power_w", power)):
            if out is not None and not np.isfinite(out).all():
                self._raise_non_finite(name, gaits, out)
        self.n_evals += n_new
        thrust = sign * thrust  # the paper's symmetry: T(s, -p, f, o) = -T(s, p, f, o)
        if power is None:
            nan = float("nan")
            for k, t in zip(new_keys, thrust.tolist()):
                cache[k] = (t, nan)
        else:
            for k, t, p in zip(new_keys, thrust.tolist(), power.tolist()):
                cache[k] = (t, p)

    def model_thrust(self, gaits: np.ndarray) -> np.ndarray:
        """Thrust ``(k,)`` N of positive-half gaits ``(k, 4)``: from the memo where it has
        them, the rest in one ``mean_thrust_n`` call (counted in ``n_calls``, checked,
        then memoised). Not counted in ``n_evals`` here (:meth:`_fill` counts)."""
        memo = self.memo
        if memo is None:
            thrust = np.asarray(self.model.mean_thrust_n(gaits), dtype=float).reshape(-1)
            self.n_calls += 1
            self._check_thrust(gaits, thrust)
            return thrust
        raw = np.ascontiguousarray(gaits, dtype=float).tobytes()
        keys = [raw[32 * i:32 * i + 32] for i in range(len(gaits))]
        vals = [memo.get(k) for k in keys]
        miss = [i for i, v in enumerate(vals) if v is None]
        if miss:
            sub = gaits if len(miss) == len(keys) else gaits[miss]
            out = np.asarray(self.model.mean_thrust_n(sub), dtype=float).reshape(-1)
            self.n_calls += 1
            self._check_thrust(sub, out)
            for i, t in zip(miss, out.tolist()):
                vals[i] = t
                memo[keys[i]] = t
            if len(memo) > MEMO_SIZE:
                trim_memo(memo)
            if len(miss) == len(keys):
                return out
        return np.array(vals, dtype=float)

    def _check_thrust(self, gaits: np.ndarray, out: np.ndarray) -> None:
        if out.shape[0] != len(gaits):
            raise ValueError(f"forward_model.mean_thrust_n returned {out.shape[0]} values for {len(gaits)} gaits")
        if not np.isfinite(out).all():
            self._raise_non_finite("mean_thrust_n", gaits, out)

    def _raise_non_finite(self, name: str, gaits: np.ndarray, out: np.ndarray) -> None:
        raise non_finite_error(self.model, name, gaits, out)

    def is_cached(self, z) -> np.ndarray:
        """``(k,)`` bool: which normalised points ``(k, 4)`` are already evaluated (free to ask)."""
        cache = self._cache
        return np.array([k in cache for k in self.keys(np.atleast_2d(z))], dtype=bool)

    def forget(self, keys) -> None:
        """Undo the evaluation of points by their cache keys (:meth:`keys`): drop them, uncount them.

        For speculative evaluation (``finsim.controllers.inverse.pattern``): points evaluated
        ahead of need and then not needed leave the cache and ``n_evals`` as if they had
        never been asked, so the budget and a later request of them are as without the
        speculation. The forward call stays counted in ``n_calls`` (it was made anyway).
        """
        self._rows.clear()  # a forgotten point may be evaluated again (in another batch)
        for k in keys:
            if self._cache.pop(k, None) is not None:
                self.n_evals -= 1

    def seed(self, z, thrust_n) -> None:
        """Enter known thrusts (N, signed) of normalised motor-space points ``(k, 4)`` in the cache.

        For values the same forward model already computed (a precomputed map); they do
        not count as evaluations or calls. Only for ``w_e = 0`` (no power is stored).
        """
        if self.w_e > 0.0:
            raise ValueError("Objective.seed: seeded points carry no power; not allowed with w_e > 0")
        thrust_n = np.asarray(thrust_n, dtype=float).reshape(-1)
        if not np.all(np.isfinite(thrust_n)):
            self._raise_non_finite("mean_thrust_n", gait_mod.from_normalised(np.atleast_2d(z)), thrust_n)
        for k, t in zip(self.keys(np.atleast_2d(z)), thrust_n):
            self._cache.setdefault(k, (float(t), float("nan")))

    def terms(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(loss, thrust_n, thrust_loss_n, kinematic_loss, efficiency_loss), each ``(k,)``.

        ``z``: normalised motor-space points ``(k, 4)`` inside the domain; thrust is
        the signed thrust of the command.
        """
        z = np.atleast_2d(np.asarray(z, dtype=float))
        if z.shape[0] == 1:  # a row already answered (the base's start and answer checks)
            hit = self._rows.get(np.ascontiguousarray(z).tobytes())
            if hit is not None:
                arrays, i = hit
                return tuple(a[i:i + 1].copy() for a in arrays)
        if _objective_kernel is not None and self.w_e == 0.0 and 0 < z.shape[0] <= _KERNEL_ROWS:
            out = self._terms_kernel(z)
        else:
            out = self._terms_python(z)
        # Remember each row's answer by its exact bits: a row's terms depend only on its
        # bits and its cache entry, which stays until forget() (which clears this too).
        # Elementwise arithmetic and the row-wise L_k sum give a row the same bits in
        # any batch (tests/test_inverse_map_parity.py).
        raw = np.ascontiguousarray(z).tobytes()
        rows = self._rows
        for i in range(z.shape[0]):
            rows[raw[32 * i:32 * i + 32]] = (out, i)
        return out

    def _terms_kernel(self, z: np.ndarray):
        """:meth:`_terms_python` for ``w_e = 0`` by ``_pattern.terms`` (the same statements in C)."""
        z = np.ascontiguousarray(z, dtype=float)
        n = z.shape[0]
        gbuf, tbuf, fill, direct = self.kernel_io()
        loss, thrust, lt, lk = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        n_new, n_calls = _objective_kernel.terms(
            z, self._cache, np.ascontiguousarray(self.z_current), _STEPS, self.target_n, self.w_t, self.w_k,
            fill, gbuf, tbuf, loss, thrust, lt, lk, *direct)
        self.n_evals += n_new
        self.n_calls += n_calls  # the direct kernel's calls (fill counts its own in n_calls)
        return (loss, thrust, lt, lk, np.zeros(n))

    def kernel_io(self) -> tuple:
        """What the compiled paths (``_pattern.run`` and ``terms``) share, made once per
        Objective: ``(gbuf (256, 4), tbuf (256,), fill, direct)``. ``fill(k)`` is
        :meth:`_fill`'s model call on the positive-half gaits ``gbuf[:k]`` (memo, forward
        call, checks) into ``tbuf[:k]``, returning the forward calls it made; ``direct`` the
        optional arguments of the direct kernel call (:meth:`_direct_args`)."""
        if self._kio is None:
            gbuf, tbuf = np.empty((_KERNEL_ROWS, 4)), np.empty(_KERNEL_ROWS)

            def fill(k: int) -> int:
                n0 = self.n_calls
                tbuf[:k] = self.model_thrust(gbuf[:k].copy())
                return self.n_calls - n0

            self._kio = (gbuf, tbuf, fill, self._direct_args(gbuf, tbuf))
        return self._kio

    def _direct_args(self, gbuf: np.ndarray, tbuf: np.ndarray) -> tuple:
        """The compiled paths' optional arguments for the direct kernel call: ``(spec, memo,
        err, trim, MEMO_SIZE, bounds)``, or ``()`` without it. ``err(n, kernel_ran)`` raises
        the error :meth:`model_thrust` raises for non-finite thrusts ``tbuf[:n]`` of
        ``gbuf[:n]`` (when the kernel ran), or, for a batch with a gait outside the bounds
        (which the kernel does not take), makes the model's own checked call on it into
        ``tbuf[:n]``. Also ``()`` without the compiled ``_pattern`` (the direct call is its
        code: the map searcher's compiled run reaches it through its capsule)."""
        if self.kernel_spec is None or self.memo is None or _objective_kernel is None:
            return ()

        def err(k: int, kernel_ran: int) -> None:
            gaits = gbuf[:k].copy()
            if kernel_ran:  # the kernel's thrusts tbuf[:k] are not finite: the model's error
                self._check_thrust(gaits, tbuf[:k].copy())
                return
            # a gait the kernel does not take (outside the bounds, non-finite): the model's
            # own checked call on the batch, as model_thrust makes it (it raises, or answers)
            out = np.asarray(self.model.mean_thrust_n(gaits), dtype=float).reshape(-1)
            self._check_thrust(gaits, out)
            tbuf[:k] = out

        return (self.kernel_spec, self.memo, err, lambda: trim_memo(self.memo), MEMO_SIZE, _KERNEL_BOUNDS)

    def _terms_python(self, z: np.ndarray):
        """(loss, thrust_n, thrust_loss_n, kinematic_loss, efficiency_loss) of rows ``z``."""
        keys = self.keys(z)
        self._fill(z, keys)
        cache = self._cache
        n = len(keys)
        thrust = np.fromiter((cache[k][0] for k in keys), dtype=float, count=n)
        lt = np.abs(self.target_n - thrust)
        lk = self._kinematic_loss(z)
        if self.w_e > 0:  # efficiency of the fin in its own direction
            power = np.fromiter((cache[k][1] for k in keys), dtype=float, count=n)
            le = self.efficiency_loss(gait_mod.motor_sign(z) * thrust, power)
            loss = self.w_t * lt + self.w_k * lk + self.w_e * le
        else:
            # + w_e * 0 left out: the sum is never -0.0 (both terms >= +0), so adding +0.0
            # would not change a bit
            le = np.zeros(n)
            loss = self.w_t * lt + self.w_k * lk
        return (loss, thrust, lt, lk, le)

    def _kinematic_loss(self, z: np.ndarray) -> np.ndarray:
        """``L_k`` of normalised motor-space points ``(k, 4)`` from the actual current gait, steps."""
        return np.sqrt(np.sum((z - self.z_current) ** 2, axis=1))

    def loss_floor(self, z) -> np.ndarray:
        """``w_k * L_k`` of normalised points ``(k, 4)``: a lower bound of their loss, no evaluation.

        ``L_t`` and ``L_e`` are never negative, and the loss is summed as
        ``(w_t L_t + w_k L_k) + w_e L_e`` from the same ``w_k L_k`` bits, so with
        IEEE rounding (monotone) ``evaluate(z) >= loss_floor(z)`` holds exactly, not
        just up to rounding: a point whose floor is at least ``f`` cannot score below
        ``f``, and a searcher that only asks "does it improve on f?" may skip it.
        """
        return self.w_k * self._kinematic_loss(np.atleast_2d(np.asarray(z, dtype=float)))

    def efficiency_loss(self, thrust_n, power_w) -> np.ndarray:
        """``L_e`` from thrust (N) and power (W), see the module docstring."""
        thrust_n = np.asarray(thrust_n, dtype=float)
        power_w = np.maximum(np.asarray(power_w, dtype=float), 0.0)
        if self.flow_speed_m_s > 0.0:
            eta = np.where(power_w > 0, thrust_n * self.flow_speed_m_s / np.maximum(power_w, 1e-12), 0.0)
            return 1.0 - np.clip(eta, 0.0, 1.0)
        return power_w / self.power_scale_w

    def evaluate(self, z) -> np.ndarray:
        """Overall losses ``(k,)`` of normalised positive-half points ``(k, 4)``."""
        return self.terms(z)[0]

    def result(self, z_best, searcher: str, n_iterations: int = 0) -> SearchResult:
        """Build the :class:`SearchResult` of ``z_best`` (normalised motor space).

        The gait is given in the paper's notation (``finsim.gait.from_motor``).
        """
        z_best = np.asarray(z_best, dtype=float).reshape(1, 4)
        loss, thrust, lt, lk, le = self.terms(z_best)
        start_loss = float(self.evaluate(self.z_start[None])[0])
        return SearchResult(
            gait=gait_of(z_best), thrust_n=float(thrust[0]), loss=float(loss[0]),
            thrust_loss_n=float(lt[0]), kinematic_loss=float(lk[0]),
            efficiency_loss=float(le[0]), n_evals=self.n_evals, n_calls=self.n_calls,
            start_loss=start_loss, searcher=searcher, n_iterations=int(n_iterations),
        )


def gait_of(z_best) -> np.ndarray:
    """The gait ``(4,)`` (paper's notation) of one normalised motor-space point ``(1, 4)``:
    ``from_motor(from_normalised(z))`` in Python floats (the same bits), or through those
    functions where they raise (a non-finite point, a negative stroke)."""
    st, pt, ft, ot = (z_best[0] * _STEPS).tolist()
    if math.isfinite(st + pt + ft + ot) and st >= -gait_mod._TOL:  # from_motor, in floats
        if pt < 0:
            st, ot = -st, -ot
        return np.array([st + 0.0, pt + 0.0, ft + 0.0, ot + 0.0])
    return gait_mod.from_motor(gait_mod.from_normalised(z_best))[0] + 0.0  # raises naming the stroke
