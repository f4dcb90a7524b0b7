"""Fused LSTM cell kernel for the mean-thrust path (optional C extension, one thread).

Step of the data flow: motor histories -> **surrogate** -> thrust (cycle mean).

:class:`FusedMeanLSTM` holds the trained LSTM, its z-scores and its head repacked for
``finsim/surrogate/_fused_lstm.c``, a small C extension built at install when a C
compiler is there (``pyproject.toml``, ``[[tool.setuptools.ext-modules]]``, optional).
Without it :func:`available` is False and :mod:`finsim.surrogate.infer` keeps its
torch / onnxruntime paths; nothing else changes.

What the kernel does per call (float32, one thread, the GIL released, no allocation
inside; the work buffer is kept per batch size here):

* input projection: ``base = bias + static @ W_static`` once per gait (the 4 static
  kinematics are constant over the cycle, z-scores folded into the weights), and per
  step ``stroke_t W_stroke + pitch_t W_pitch`` as the start value of the gate
  accumulators;
* per step and per block of 4 gaits x 16 hidden units, the 64 gate pre-activations
  (i, f, o, g) stay in registers through the K = 100 recurrent product ``h @ W_hh^T``,
  then the gates, the cell update, ``h_t`` and its running sum are computed on them;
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

from finsim.forward import HISTORY_SAMPLES
from finsim.surrogate.data import ZScore
from finsim.surrogate.models import LSTMThrust

try:
    from finsim.surrogate import _fused_lstm
except ImportError:  # not built (no C compiler at install): the callers fall back
    _fused_lstm = None

LANES = 16  # hidden units per column block (one 512-bit vector of float32)


def available() -> bool:
    """True when the compiled kernel is importable."""
    return _fused_lstm is not None


class FusedMeanLSTM:
    """Cycle-mean thrust of the trained LSTM through the fused C kernel.

    Args:
      module: a trained :class:`LSTMThrust`.
      zscore: its input (6 features) and target statistics.

    ``__call__(gaits, stroke, pitch) -> (n,)`` N takes positive-half gaits ``(n, 4)``
    and their motor angle histories ``(n, 50)`` deg (float64, as
    :class:`finsim.surrogate.infer.MotorAngles50` returns them).

    Raises:
      RuntimeError: the extension is not built (check :func:`available` first).
    """

    def __init__(self, module: LSTMThrust, zscore: ZScore):
        if _fused_lstm is None:
            raise RuntimeError("the fused LSTM kernel is not built (finsim/surrogate/_fused_lstm.c); "
                               "reinstall finsim with a C compiler, or use backend 'lean' or 'onnx'")
        lstm = module.lstm
        hs = lstm.hidden_size
        hp = -(-hs // LANES) * LANES  # hidden padded to whole vectors; padded units stay 0
        w_ih = lstm.weight_ih_l0.detach().double()  # (4H, 6), gate rows i, f, g, o
        w_hh = lstm.weight_hh_l0.detach().double()  # (4H, H)
        b = (lstm.bias_ih_l0 + lstm.bias_hh_l0).detach().double()
        sd = torch.tensor(zscore.input_std)
        mu = torch.tensor(zscore.input_mean)
        w_in = w_ih / sd  # z-score folded in: W z(x) = (W / sd) x - (W / sd) mu
        bias = b - w_in @ mu  # (4H,)
        # column index of gate row r (gate k = r // H in torch order i, f, g, o; unit u = r % H)
        # in the kernel's layout: block u // 16 of 64 columns [i | f | o | g], lane u % 16
        slot = {0: 0, 1: 1, 2: 3, 3: 2}  # torch gate -> position in the block
        rows = torch.arange(4 * hs)
        gate, unit = rows // hs, rows % hs
        col = (unit // LANES) * 4 * LANES + torch.tensor([slot[int(k)] for k in gate]) * LANES + unit % LANES

        def packed(w):  # (4H, m) torch rows -> (m, 4 HP) float32, zero in the padded columns
            out = torch.zeros(w.shape[1], 4 * hp, dtype=torch.float64)
            out[:, col] = w.T
            return np.ascontiguousarray(out.float().numpy())

        self.w_hh = packed(w_hh)  # (H, 4 HP): row k multiplies h[k]
        self.w_static = packed(w_in[:, :4])  # (4, 4 HP)
        self.w_angles = packed(w_in[:, 4:6])  # (2, 4 HP): stroke, pitch
        self.bias = packed(bias[:, None])[0]  # (4 HP,)
        w_head = torch.zeros(hp, dtype=torch.float64)
        w_head[:hs] = module.head.weight.detach().double().reshape(-1) * zscore.target_std
        self.w_head = w_head.float().numpy()  # (HP,)
        self.b_head = float(module.head.bias.detach().double() * zscore.target_std + zscore.target_mean)
        self.hidden, self.hidden_padded = hs, hp
        self._work: dict[int, np.ndarray] = {}

    def _work_for(self, n: int) -> np.ndarray:
        """The kernel's scratch (base, two h buffers, c, sum of h) for batch size ``n``."""
        w = self._work.get(n)
        if w is None:
            w = np.empty(n * 8 * self.hidden_padded, dtype=np.float32)
            if len(self._work) >= 8:
                self._work.pop(next(iter(self._work)))
            self._work[n] = w
        return w

    def __call__(self, gaits: np.ndarray, stroke: np.ndarray, pitch: np.ndarray) -> np.ndarray:
        n = len(gaits)
        if stroke.shape != (n, HISTORY_SAMPLES) or pitch.shape != (n, HISTORY_SAMPLES):
            raise ValueError(f"stroke {stroke.shape}, pitch {pitch.shape}: need ({n}, {HISTORY_SAMPLES}) each")
        out = np.empty(n)
        _fused_lstm.lstm_mean(n, self.hidden, self.hidden_padded, self.w_hh, self.w_angles, self.w_static,
                              self.bias, self.w_head, self.b_head,
                              np.ascontiguousarray(gaits, dtype=np.float64),
                              np.ascontiguousarray(stroke, dtype=np.float64),
                              np.ascontiguousarray(pitch, dtype=np.float64), self._work_for(n), out)
        return out
