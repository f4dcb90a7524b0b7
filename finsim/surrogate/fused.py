"""Fused LSTM cell kernel for the mean-thrust path (optional C extension, one thread).

Step of the data flow: motor histories -> **surrogate** -> thrust (cycle mean).

:class:`FusedMeanLSTM` holds the trained LSTM, its z-scores and its head repacked for
``finsim/surrogate/_fused_lstm.c``, a small C extension built at install when a C
compiler is there (``pyproject.toml``, ``[[tool.setuptools.ext-modules]]``, optional).
Without it :func:`available` is False and :mod:`finsim.surrogate.infer` keeps its
torch / onnxruntime paths; nothing else changes. ``"auto"`` uses the kernel only where
it was compiled for AVX-512 (:func:`preferred`).

What the kernel does per call (float32, one thread, the GIL released, no allocation
inside; the work buffer is kept per batch size here):

* input projection: ``base = bias + static @ W_static`` once per gait (the 4 static
  kinematics are constant over the cycle, z-scores folded into the weights), and per
  step ``stroke_t W_stroke + pitch_t W_pitch`` as the start value of the gate
  accumulators;
* per step and per block of 4 gaits x 80 gate columns, the 20 vectors of gate
  pre-activations stay in registers through the K = 100 recurrent product
  ``h @ W_hh^T`` (the block's weights stay in L1 while all gaits use them); then per
  gait one pass computes the gates, the cell update, ``h_t`` and its running sum;
* after 50 steps the head is applied to the mean hidden state (the head is linear, so
  mean-then-head equals head-then-mean).

Answers equal the ``"lean"`` and ``"torch"`` paths within float32 rounding (different
summation order, and tanh / sigmoid from a rational approximation with max error
3.4e-7): ``tests/test_surrogate_fused.py`` checks the bound on random gaits and on the
864-gait grid. Speed: ``scripts/benchmark_forward.py`` (``docs/benchmarks.md``).
"""

from __future__ import annotations

import numpy as np
import torch

from finsim import motor as motor_mod
from finsim.forward import HISTORY_SAMPLES
from finsim.surrogate.data import ZScore
from finsim.surrogate.models import LSTMThrust

try:
    from finsim.surrogate import _fused_lstm
except ImportError:  # not built (no C compiler at install): the callers fall back
    _fused_lstm = None

LANES = 16  # float32 lanes of one 512-bit vector
BLOCK_COLUMNS = 5 * LANES  # gate columns the kernel keeps in registers per gait (must match _fused_lstm.c)


def available() -> bool:
    """True when the compiled kernel is importable."""
    return _fused_lstm is not None


def preferred() -> bool:
    """True when the kernel is built and was compiled for AVX-512: what ``"auto"`` uses.

    Built for a CPU without AVX-512 (the generic vector code), the kernel is correct but
    its 64-byte vectors spill on 16 registers: 200-400 us per gait at batch 50 on this
    project's machine (x86-64-v2 / v3 builds), slower than the torch and onnx paths.
    """
    return available() and getattr(_fused_lstm, "SIMD", "") == "avx512"


class FusedMeanLSTM:
    """Cycle-mean thrust of the trained LSTM through the fused C kernel.

    Args:
      module: a trained :class:`LSTMThrust`.
      zscore: its input (6 features) and target statistics.

      angles: the :class:`finsim.surrogate.infer.MotorAngles50` whose tables
        :meth:`mean_thrust_n` and :meth:`motor_angles` read (its arithmetic, in C), or
        None to use ``__call__`` only.

    ``__call__(gaits, stroke, pitch) -> (n,)`` N takes positive-half gaits ``(n, 4)``
    and their motor angle histories ``(n, 50)`` deg (float64, as ``MotorAngles50``
    returns them); ``mean_thrust_n(gaits)`` makes the histories itself.

    Buffers are reused between calls of the same batch size and the kernel runs with the
    GIL released, so one instance must not be called from two threads at once (like the
    lean and onnx paths' buffers): give each thread its own model.

    Raises:
      RuntimeError: the extension is not built (check :func:`available` first).
    """

    def __init__(self, module: LSTMThrust, zscore: ZScore, angles=None):
        if _fused_lstm is None:
            raise RuntimeError("the fused LSTM kernel is not built (finsim/surrogate/_fused_lstm.c); "
                               "reinstall finsim with a C compiler, or use backend 'lean' or 'onnx'")
        lstm = module.lstm
        hs = lstm.hidden_size
        gp = -(-4 * hs // BLOCK_COLUMNS) * BLOCK_COLUMNS  # columns, whole blocks (zero beyond 4 H)
        w_ih = lstm.weight_ih_l0.detach().double()  # (4H, 6), gate rows i, f, g, o
        w_hh = lstm.weight_hh_l0.detach().double()  # (4H, H)
        b = (lstm.bias_ih_l0 + lstm.bias_hh_l0).detach().double()
        sd = torch.tensor(zscore.input_std)
        mu = torch.tensor(zscore.input_mean)
        w_in = w_ih / sd  # z-score folded in: W z(x) = (W / sd) x - (W / sd) mu
        bias = b - w_in @ mu  # (4H,)
        # the kernel's gate order is i, f, o, g (torch's: i, f, g, o); i, f and o are scaled by
        # 1/2 (exact) because the kernel takes sigmoid(x) as 0.5 tanh(x / 2) + 0.5
        order = torch.cat([torch.arange(0, 2 * hs), torch.arange(3 * hs, 4 * hs), torch.arange(2 * hs, 3 * hs)])
        scale = torch.cat([torch.full((3 * hs,), 0.5, dtype=torch.float64), torch.ones(hs, dtype=torch.float64)])

        def packed(w):  # (4H, m) torch rows -> (m, GP) float32 columns
            out = torch.zeros(w.shape[1], gp, dtype=torch.float64)
            out[:, :4 * hs] = (w[order] * scale[:, None]).T
            return np.ascontiguousarray(out.float().numpy())

        self.w_hh = packed(w_hh)  # (H, GP): row k multiplies h[k]
        self.w_static = packed(w_in[:, :4])  # (4, GP)
        self.w_angles = packed(w_in[:, 4:6])  # (2, GP): stroke, pitch
        self.bias = packed(bias[:, None])[0]  # (GP,)
        w_head = module.head.weight.detach().double().reshape(-1) * zscore.target_std
        self.w_head = np.ascontiguousarray(w_head.float().numpy())  # (H,)
        self.b_head = float(module.head.bias.detach().double() * zscore.target_std + zscore.target_mean)
        self.hidden, self.columns = hs, gp
        self._work_per_gait = 2 * gp + 4 * (-(-hs // LANES) * LANES)  # floats: base, gates, h x 2, c, sum h
        self._work: dict[int, np.ndarray] = {}
        self._angles = None
        if angles is not None:
            # MotorAngles50's tables and grid; motor_angles() repeats its arithmetic term for term
            self._angles = (np.ascontiguousarray(angles._s50_rows, dtype=np.float64),
                            np.ascontiguousarray(angles._p_rows, dtype=np.float64),
                            int(angles._na), int(angles._nf), int(angles._p_rows.shape[1]),
                            float(angles._amp0), float(angles._f0),
                            float(motor_mod.TABLE_AMP_STEP_DEG), float(motor_mod.TABLE_FREQ_STEP_HZ))

    def c_spec(self):
        """What ``controllers/inverse/_pattern.c`` needs to call this kernel directly (its
        capsule, the weights, the motor tables), or None without the motor tables or the
        capsule. The arrays are this object's own, so the tuple must not outlive it."""
        api = getattr(_fused_lstm, "_C_API", None)
        if self._angles is None or api is None:
            return None
        s50, prow, na, nf, nph, amp0, f0, step_a, step_f = self._angles
        return (api, self.hidden, self.columns, self.w_hh, self.w_angles, self.w_static, self.bias,
                self.w_head, self.b_head, s50, prow, na, nf, nph, amp0, f0, step_a, step_f)

    def _work_for(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Scratch for batch size ``n``: the kernel's (base, gate pre-activations, two h
        buffers, c, sum of h) and the stroke and pitch histories ``(n, 50)``."""
        w = self._work.get(n)
        if w is None:
            w = (np.empty(n * self._work_per_gait + LANES, dtype=np.float32),
                 np.empty((n, HISTORY_SAMPLES)), np.empty((n, HISTORY_SAMPLES)))
            if len(self._work) >= 8:
                self._work.pop(next(iter(self._work)))
            self._work[n] = w
        return w

    def __call__(self, gaits: np.ndarray, stroke: np.ndarray, pitch: np.ndarray) -> np.ndarray:
        n = len(gaits)
        if stroke.shape != (n, HISTORY_SAMPLES) or pitch.shape != (n, HISTORY_SAMPLES):
            raise ValueError(f"stroke {stroke.shape}, pitch {pitch.shape}: need ({n}, {HISTORY_SAMPLES}) each")
        out = np.empty(n)
        _fused_lstm.lstm_mean(n, self.hidden, self.columns, self.w_hh, self.w_angles, self.w_static,
                              self.bias, self.w_head, self.b_head,
                              np.ascontiguousarray(gaits, dtype=np.float64),
                              np.ascontiguousarray(stroke, dtype=np.float64),
                              np.ascontiguousarray(pitch, dtype=np.float64), self._work_for(n)[0], out)
        return out

    def motor_angles(self, gaits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(stroke_deg, pitch_deg)``, each ``(n, 50)``: ``MotorAngles50(gaits)`` computed in C (same bits)."""
        g = np.ascontiguousarray(gaits, dtype=np.float64)
        stroke, pitch = np.empty((len(g), HISTORY_SAMPLES)), np.empty((len(g), HISTORY_SAMPLES))
        self._angles_into(g, stroke, pitch)
        return stroke, pitch

    def _angles_into(self, g, stroke, pitch):
        if self._angles is None:
            raise ValueError("no motor tables: construct FusedMeanLSTM with angles=MotorAngles50(...)")
        s50, prow, na, nf, nph, amp0, f0, step_a, step_f = self._angles
        _fused_lstm.motor_angles(len(g), g, s50, prow, na, nf, nph, amp0, f0, step_a, step_f, stroke, pitch)

    def mean_thrust_n(self, gaits: np.ndarray) -> np.ndarray:
        """Cycle-mean thrust ``(n,)`` N of positive-half, validated gaits ``(n, 4)``: angles and network in C."""
        g = np.ascontiguousarray(gaits, dtype=np.float64)
        n = len(g)
        work, stroke, pitch = self._work_for(n)
        self._angles_into(g, stroke, pitch)
        out = np.empty(n)
        _fused_lstm.lstm_mean(n, self.hidden, self.columns, self.w_hh, self.w_angles, self.w_static,
                              self.bias, self.w_head, self.b_head, g, stroke, pitch, work, out)
        return out
