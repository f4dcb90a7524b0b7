"""Forward-model classes: gait -> thrust with the trained LSTM or DNN.

Step of the data flow: gait -> motor histories -> **surrogate** -> thrust.

:class:`LSTMForwardModel` and :class:`DNNForwardModel` implement
:class:`finsim.forward.SymmetricForwardModel`: the base validates gaits (``ValueError``
naming gait and bound) and applies the negative-thrust symmetry, so the networks see
positive-half gaits only. Each call evaluates all ``n`` gaits in one batch.

LSTM backends (``backend=``):

* ``"torch"``: the plain ``nn.LSTM`` module on z-scored ``(n, 50, 6)`` inputs;
  the reference.
* ``"lean"``: the same network as a hand-rolled recurrence in torch with
  preallocated buffers (see :class:`LeanLSTM`): the z-score is folded into the
  weights; the two angle columns, the 4 static kinematics (constant over the cycle)
  and the bias ride along in the one recurrent matrix product per step (no separate
  input projection or bias add); the gate order is permuted so one ``sigmoid_``
  covers i, f and o; buffers are reused between calls of the same batch size. Equal to ``"torch"``
  within 1e-5 N (``tests/test_surrogate_infer.py``).
* ``"onnx"``: onnxruntime (optional extra ``onnx``); the fastest at small batches,
  where per-step overheads dominate the lean path. Mean thrust runs a folded graph
  (:class:`FoldedMeanLSTM`: z-scores in the weights, time-major input, cycle mean
  before the head) through IOBinding on per-batch-size numpy buffers; histories run
  the exported :class:`RawLSTM` graph.
* ``"fused"``: mean thrust through the fused C kernel of :mod:`finsim.surrogate.fused`
  (optional: built at install when a C compiler is there); thrust histories go to
  ``"lean"``.
* ``"auto"`` (default): ``"fused"`` for mean thrust when the kernel is built for
  AVX-512 (``fused.preferred()``); otherwise
  (and for histories) ``"onnx"`` for batches below ``ONNX_BELOW`` when onnxruntime is
  installed, else ``"lean"``. The choices come from ``scripts/benchmark_forward.py``
  (``docs/benchmarks.md``).

The motor histories come from :data:`finsim.motor.DEFAULT_MOTOR` through
:class:`MotorAngles50`, a 50-sample resampling of the motor model's own lookup table
(equal to ``MotorModel.histories(..., samples_per_cycle=50)`` within 1e-9 deg) that
skips the rates and accelerations the network does not use.
"""

from __future__ import annotations

import io
import warnings
from typing import Final

import numpy as np
import torch

from finsim import gait as gait_mod
from finsim import motor as motor_mod
from finsim.forward import HISTORY_SAMPLES, SymmetricForwardModel
from finsim.surrogate import checkpoint as ckpt_mod
from finsim.surrogate import fused as fused_mod
from finsim.surrogate.data import ZScore
from finsim.surrogate.models import DNNThrust, LSTMThrust
from finsim.threads import torch_threads

BACKENDS: Final = ("auto", "lean", "torch", "onnx", "fused")
ONNX_BELOW: Final = 100  # "auto" uses onnxruntime for batches smaller than this (folded graph: equal to lean near 100)


def onnxruntime_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


class MotorAngles50:
    """Stroke and pitch angle histories at the 50 surrogate samples, for positive gaits.

    Built from the motor model's lookup table (:meth:`finsim.motor.MotorModel.table`): the stroke
    table is resampled once at phases ``j / 50``; the pitch, whose phase is shifted
    by the offset, is interpolated per call exactly as the motor model does
    (bilinear in amplitude and frequency, linear in phase).
    """

    def __init__(self, motor: motor_mod.MotorModel = motor_mod.DEFAULT_MOTOR):
        stroke, pitch = motor.table("stroke"), motor.table("pitch")
        amps, freqs, sx = stroke.amps_deg, stroke.freqs_hz, stroke.angle_deg
        px = pitch.angle_deg
        n_ph = motor_mod.TABLE_PHASES
        p = (np.arange(HISTORY_SAMPLES) / HISTORY_SAMPLES % 1.0) * n_ph
        k0 = p.astype(int) % n_ph
        wp = p - np.floor(p)
        self._s50 = sx[..., k0] * (1 - wp) + sx[..., (k0 + 1) % n_ph] * wp  # (amps, freqs, 50)
        self._p = px  # (amps, freqs, TABLE_PHASES)
        self._amp0, self._f0 = amps[0], freqs[0]
        self._na, self._nf = len(amps), len(freqs)
        self._phase = np.arange(HISTORY_SAMPLES) / HISTORY_SAMPLES
        # contiguous (amps * freqs, L) copies of both tables, for the batched gathers
        self._s50_rows = np.ascontiguousarray(self._s50.reshape(self._na * self._nf, -1))
        self._p_rows = np.ascontiguousarray(self._p.reshape(self._na * self._nf, -1))

    def _amp_corner(self, amp):
        ia = np.clip((amp - self._amp0) / motor_mod.TABLE_AMP_STEP_DEG, 0, self._na - 1 - 1e-9)
        i0 = ia.astype(int)
        return i0, (ia - i0)[:, None]

    def _bilinear(self, rows, i0, j0, wa, wf):
        """Bilinear blend of table rows ``t[i, j]`` stored as ``rows[i * n_freqs + j]``.

        One-axis takes from the flattened table are cheaper than 2-D fancy indexing;
        the arithmetic is that of the 2-D form, term for term (same bits).
        """
        nf = self._nf
        k = i0 * nf + j0
        return ((1 - wa) * ((1 - wf) * rows.take(k, 0) + wf * rows.take(k + 1, 0))
                + wa * ((1 - wf) * rows.take(k + nf, 0) + wf * rows.take(k + nf + 1, 0)))

    def __call__(self, gaits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(stroke_deg, pitch_deg)``, each ``(n, 50)``, for positive-half gaits ``(n, 4)``."""
        g = gaits
        if len(g) == 1:
            return self._one(g[0])
        jf = np.clip((g[:, 2] - self._f0) / motor_mod.TABLE_FREQ_STEP_HZ, 0, self._nf - 1 - 1e-9)
        j0 = jf.astype(int)
        wf = (jf - j0)[:, None]
        i0, wa = self._amp_corner(g[:, 0])
        stroke = self._bilinear(self._s50_rows, i0, j0, wa, wf)
        i0, wa = self._amp_corner(g[:, 1])
        rows = self._bilinear(self._p_rows, i0, j0, wa, wf)  # (n, TABLE_PHASES)
        n_ph = motor_mod.TABLE_PHASES
        p = ((self._phase[None, :] + g[:, 3:4]) % 1.0) * n_ph
        k0 = p.astype(int) % n_ph
        wp = p - np.floor(p)
        base = np.arange(len(g))[:, None] * n_ph  # row offsets into rows.ravel()
        flat = rows.ravel()
        pitch = flat.take(k0 + base) * (1 - wp) + flat.take((k0 + 1) % n_ph + base) * wp
        return stroke, pitch

    def _one(self, row):
        """One gait with scalar index arithmetic (the batch-1 hot path: fewer array ops)."""
        stroke_amp, pitch_amp, ff, offset = (float(v) for v in row)
        step_a, step_f = motor_mod.TABLE_AMP_STEP_DEG, motor_mod.TABLE_FREQ_STEP_HZ
        jf = min(max((ff - self._f0) / step_f, 0.0), self._nf - 1 - 1e-9)
        j0 = int(jf)
        wf = jf - j0
        out = []
        for amp, table in ((stroke_amp, self._s50), (pitch_amp, self._p)):
            ia = min(max((amp - self._amp0) / step_a, 0.0), self._na - 1 - 1e-9)
            i0 = int(ia)
            wa = ia - i0
            out.append((1 - wa) * ((1 - wf) * table[i0, j0] + wf * table[i0, j0 + 1])
                       + wa * ((1 - wf) * table[i0 + 1, j0] + wf * table[i0 + 1, j0 + 1]))
        stroke, rows = out
        n_ph = motor_mod.TABLE_PHASES
        p = ((self._phase + offset) % 1.0) * n_ph
        k0 = p.astype(int) % n_ph
        wp = p - np.floor(p)
        pitch = rows[k0] * (1 - wp) + rows[(k0 + 1) % n_ph] * wp
        return stroke[None, :], pitch[None, :]


class LeanLSTM:
    """The trained LSTM + head + z-scores as one lean recurrence (float32, no autograd).

    ``__call__(static, stroke, pitch, mean_only)`` takes raw gaits ``(n, 4)`` and raw
    angle histories ``(n, 50)`` deg and returns thrust in N: ``(n,)`` cycle means or
    ``(n, 50)`` histories. Buffers are kept per batch size (the last few sizes).
    """

    def __init__(self, module: LSTMThrust, zscore: ZScore):
        hs = module.hidden_size
        lstm = module.lstm
        w_ih = lstm.weight_ih_l0.detach().double()  # (4H, 6), gate rows i, f, g, o
        w_hh = lstm.weight_hh_l0.detach().double()  # (4H, H)
        b = (lstm.bias_ih_l0 + lstm.bias_hh_l0).detach().double()
        perm = torch.cat([torch.arange(0, 2 * hs), torch.arange(3 * hs, 4 * hs), torch.arange(2 * hs, 3 * hs)])
        w_ih, w_hh, b = w_ih[perm], w_hh[perm], b[perm]  # gate rows i, f, o, g
        mu = torch.tensor(zscore.input_mean)
        sd = torch.tensor(zscore.input_std)
        w_in = w_ih / sd  # z-score folded in: W z(x) = (W / sd) x - (W / sd) mu
        bias = b - w_in @ mu  # (4H,)
        # One matrix for everything: rows [W_hh^T; W_angles^T; W_static^T; bias], so that
        # gates_t = [h_{t-1}, stroke_t, pitch_t, static, 1] @ w_aug needs no separate add.
        self.w_aug = torch.cat([w_hh.T, w_in[:, 4:6].T, w_in[:, :4].T, bias[None, :]], 0).float().contiguous()
        w_head = module.head.weight.detach().double().reshape(-1)  # (H,)
        self.w_head = (w_head * zscore.target_std).float().contiguous()
        self.b_head = float(module.head.bias.detach().double() * zscore.target_std + zscore.target_mean)
        self.hidden = hs
        self._buffers: dict[int, tuple] = {}

    def _get_buffers(self, n: int):
        buf = self._buffers.get(n)
        if buf is None:
            hs = self.hidden
            # (steps + 1, n, H + 7): [h_{t-1}, stroke_t, pitch_t, 4 static kinematics, 1]
            z = torch.zeros(HISTORY_SAMPLES + 1, n, hs + 7)
            z[:, :, hs + 6] = 1.0
            gates = torch.empty(n, 4 * hs)
            c = torch.empty(n, hs)
            tc = torch.empty(n, hs)
            views = (gates[:, :3 * hs], gates[:, 3 * hs:], gates[:, :hs], gates[:, hs:2 * hs],
                     gates[:, 2 * hs:3 * hs], gates[:, 3 * hs:])
            steps = [(z[t], z[t + 1, :, :hs]) for t in range(HISTORY_SAMPLES)]
            buf = (z, gates, c, tc, views, steps)
            if len(self._buffers) >= 4:
                self._buffers.pop(next(iter(self._buffers)))
            self._buffers[n] = buf
        return buf

    def __call__(self, static: np.ndarray, stroke: np.ndarray, pitch: np.ndarray, mean_only: bool):
        n = static.shape[0]
        hs = self.hidden
        z, gates, c, tc, (sig, tnh, i, f, o, g), steps = self._get_buffers(n)
        with torch.inference_mode():
            ang = np.stack([stroke, pitch], axis=-1).astype(np.float32).transpose(1, 0, 2)  # (50, n, 2)
            z[:HISTORY_SAMPLES, :, hs:hs + 2].copy_(torch.from_numpy(ang))
            z[:HISTORY_SAMPLES, :, hs + 2:hs + 6].copy_(torch.from_numpy(static.astype(np.float32)))
            c.zero_()
            w = self.w_aug
            for zt, h_out in steps:
                torch.mm(zt, w, out=gates)
                sig.sigmoid_()
                tnh.tanh_()
                c.mul_(f).addcmul_(i, g)
                torch.tanh(c, out=tc)
                torch.mul(o, tc, out=h_out)
            h = z[1:, :, :hs]  # (50, n, H)
            if mean_only:
                return (h.mean(0) @ self.w_head + self.b_head).numpy().astype(float)
            return (h @ self.w_head + self.b_head).T.numpy().astype(float)


class RawLSTM(torch.nn.Module):
    """The LSTM with its z-scores: raw ``static (n, 4)``, ``angles (n, 50, 2)`` deg -> thrust ``(n, 50)`` N.

    This is the graph exported to ONNX (``finsim export onnx``), so an embedded
    target needs no normalisation code.
    """

    def __init__(self, module: LSTMThrust, zscore: ZScore):
        super().__init__()
        self.net = module
        self.register_buffer("mu", torch.tensor(zscore.input_mean, dtype=torch.float32))
        self.register_buffer("sd", torch.tensor(zscore.input_std, dtype=torch.float32))
        self.t_mean = float(zscore.target_mean)
        self.t_std = float(zscore.target_std)

    def forward(self, static: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
        steps = angles.shape[1]
        x = torch.cat([static.unsqueeze(1).expand(-1, steps, -1), angles], dim=2)  # (n, steps, 6)
        return self.net((x - self.mu) / self.sd) * self.t_std + self.t_mean  # (n, steps)


class FoldedMeanLSTM(torch.nn.Module):
    """The LSTM for onnxruntime's mean-thrust path: raw time-major ``x (50, n, 6)`` -> ``(n,)`` N.

    The z-scores are folded into the input weights and bias, the target scale into the
    head, and the cycle mean is taken before the (linear) head, so the exported graph is
    one ``LSTM`` node, a ``ReduceMean`` and a ``Gemm``, with no transposes (time-major
    input) and no normalisation nodes. Used inside :class:`LSTMForwardModel` only; the
    portable export stays :class:`RawLSTM`.
    """

    def __init__(self, module: LSTMThrust, zscore: ZScore):
        super().__init__()
        src = module.lstm
        self.lstm = torch.nn.LSTM(src.input_size, src.hidden_size)  # time-major
        self.head = torch.nn.Linear(src.hidden_size, 1)
        mu = torch.tensor(zscore.input_mean, dtype=torch.float64)
        sd = torch.tensor(zscore.input_std, dtype=torch.float64)
        w_in = src.weight_ih_l0.detach().double() / sd  # W z(x) = (W / sd) x - (W / sd) mu
        with torch.no_grad():
            self.lstm.weight_ih_l0.copy_(w_in.float())
            self.lstm.weight_hh_l0.copy_(src.weight_hh_l0.detach())
            self.lstm.bias_ih_l0.copy_((src.bias_ih_l0.detach().double() - w_in @ mu).float())
            self.lstm.bias_hh_l0.copy_(src.bias_hh_l0.detach())
            self.head.weight.copy_((module.head.weight.detach().double() * zscore.target_std).float())
            self.head.bias.copy_((module.head.bias.detach().double() * zscore.target_std
                                  + zscore.target_mean).float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.lstm(x)  # (steps, n, H)
        return self.head(h.mean(0)).squeeze(-1)  # (n,)


def folded_mean_onnx_bytes(folded: FoldedMeanLSTM, opset: int = 17) -> bytes:
    """Serialise :class:`FoldedMeanLSTM` (input ``x`` (50, batch, 6); output ``mean_thrust_n``)."""
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(folded.eval(), (torch.zeros(HISTORY_SAMPLES, 2, 6),), buf, input_names=["x"],
                          output_names=["mean_thrust_n"], opset_version=opset, dynamo=False,
                          dynamic_axes={"x": {1: "batch"}, "mean_thrust_n": {0: "batch"}})
    return buf.getvalue()


_ONNX_BYTES: dict[tuple, bytes] = {}  # (graph, LSTMForwardModel.network_fingerprint()) -> exported ONNX


def onnx_bytes(raw: RawLSTM, opset: int = 17) -> bytes:
    """Serialise :class:`RawLSTM` to ONNX (inputs ``static``, ``angles``; output ``thrust_n``)."""
    buf = io.BytesIO()
    example = (torch.zeros(2, 4), torch.zeros(2, HISTORY_SAMPLES, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(raw.eval(), example, buf, input_names=["static", "angles"],
                          output_names=["thrust_n"], opset_version=opset, dynamo=False,
                          dynamic_axes={"static": {0: "batch"}, "angles": {0: "batch"},
                                        "thrust_n": {0: "batch"}})
    return buf.getvalue()


class _FastFold:
    """Fast path of the base validation for the common case (all gaits positive, in bounds).

    Returns exactly what ``SymmetricForwardModel._fold`` returns for such gaits and
    defers every other case (reverse gaits, errors) to the base.
    """

    def _fold(self, gaits):
        if type(gaits) is np.ndarray and gaits.ndim == 2 and gaits.shape[1] == 4 and gaits.dtype == np.float64:
            if np.all((gaits >= gait_mod.LOWER) & (gaits <= gait_mod.UPPER)):  # False on NaN
                return gaits.copy(), np.ones(len(gaits))
        return super()._fold(gaits)


class LSTMForwardModel(_FastFold, SymmetricForwardModel):
    """The paper's LSTM forward model: thrust history from motor angle histories.

    Args:
      module: a trained :class:`LSTMThrust`.
      zscore: its input and target statistics.
      backend: one of ``BACKENDS`` (see the module docstring).
      motor: the motor model that makes the input histories.
      info: the checkpoint's metadata (``data``, ``training``, ``metrics``), if any.
      threads: torch CPU threads during a call (restored after), or None to leave
        torch's setting alone. Default 1: the batches are small, and on the 2 shared
        cores of the development machine torch's default of 2 threads made a batch-50
        call 6x slower (453 against 78 us per gait, load average ~4).
        onnxruntime sessions get this many intra-op threads (1 when None), spinning off.

    ``mean_thrust_n(gaits) -> (n,)`` N is the mean of the 50-sample history;
    ``thrust_history_n(gaits) -> (n, 50)`` N at phases ``j / 50``.
    """

    def __init__(self, module: LSTMThrust, zscore: ZScore, backend: str = "auto",
                 motor: motor_mod.MotorModel = motor_mod.DEFAULT_MOTOR, info: dict | None = None,
                 threads: int | None = 1):
        if backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r}: must be one of {BACKENDS}")
        if backend == "onnx" and not onnxruntime_available():
            raise ValueError("backend = 'onnx' needs onnxruntime (pip install 'finsim[onnx]')")
        if backend == "fused" and not fused_mod.available():
            raise ValueError("backend = 'fused' needs the compiled kernel finsim.surrogate._fused_lstm "
                             "(reinstall finsim where a C compiler is available)")
        self.module = module.eval()
        self.zscore = zscore
        self.backend = backend
        self.info = info or {}
        self.angles = MotorAngles50(motor)
        self.lean = LeanLSTM(self.module, zscore)
        self.raw = RawLSTM(self.module, zscore).eval()
        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads = {threads!r}: must be an integer >= 1 or None")
        self.threads = None if threads is None else int(threads)
        self._ort = None
        self._fingerprint = None
        self._network_fingerprint = None
        self._ort_mean = None  # (session, {batch: (x, out, io_binding)}) of FoldedMeanLSTM
        self._use_onnx_below = ONNX_BELOW if (backend == "auto" and onnxruntime_available()) else 0
        use_fused = backend == "fused" or (backend == "auto" and fused_mod.preferred())
        self._fused = fused_mod.FusedMeanLSTM(self.module, zscore, self.angles) if use_fused else None
        self._kernel_spec = None

    @property
    def batch_invariant(self) -> bool:
        """True when ``mean_thrust_n`` gives a gait the same bits in any batch (the fused
        kernel's path: each gait's arithmetic is its own, in every block size;
        ``tests/test_surrogate_fused.py``). The searchers then memoise thrusts across
        searches (:class:`finsim.controllers.inverse.loss.Objective`, ``memo``). False for
        a subclass that changes the mean path (``mean_thrust_n``, ``_positive_mean_thrust_n``
        or ``_run``): its values are its own, which nothing here can vouch for."""
        return self._fused is not None and self.backend in ("auto", "fused") and self._own_mean_path()

    def _own_mean_path(self) -> bool:
        cls = type(self)
        return (cls.mean_thrust_n is SymmetricForwardModel.mean_thrust_n
                and cls._positive_mean_thrust_n is LSTMForwardModel._positive_mean_thrust_n
                and cls._run is LSTMForwardModel._run and cls._fold is _FastFold._fold)

    @property
    def kernel_spec(self):
        """The fused kernel for a direct call from the compiled searchers
        (:meth:`finsim.surrogate.fused.FusedMeanLSTM.c_spec`), or None off its path (and
        for a subclass that changes the mean path, see :attr:`batch_invariant`)."""
        if not self.batch_invariant:
            return None
        if self._kernel_spec is None:
            self._kernel_spec = self._fused.c_spec()
        return self._kernel_spec

    # -- backends ---------------------------------------------------------------
    def _new_session(self, model_bytes: bytes):
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = self.threads or 1
        so.inter_op_num_threads = 1
        # no busy-waiting between and after runs: spinning threads take cores that other jobs on
        # the same 2 cores (or a searcher's own workers) need, and the loop slows under contention
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        so.add_session_config_entry("session.inter_op.allow_spinning", "0")
        return ort.InferenceSession(model_bytes, so, providers=["CPUExecutionProvider"])

    def _session(self):
        """onnxruntime session of the exported :class:`RawLSTM` (thrust histories)."""
        if self._ort is None:
            key = ("raw", self.network_fingerprint())
            if key not in _ONNX_BYTES:  # torch.onnx.export takes ~1-2 s: once per process and network
                _ONNX_BYTES[key] = onnx_bytes(self.raw)
            self._ort = self._new_session(_ONNX_BYTES[key])
        return self._ort

    def fingerprint(self) -> str:
        """sha256 of what the answers depend on: weights, z-scores, motor table, backend.

        Two models with the same fingerprint give the same thrust for every gait, so it
        keys caches of derived data (the exported ONNX graph, the ``map`` searcher's
        thrust map on disk, :mod:`finsim.controllers.inverse.thrust_map`).
        """
        if self._fingerprint is None:
            import hashlib

            h = hashlib.sha256(f"LSTMForwardModel/{self.backend}/fused={self._fused is not None}".encode())
            h.update(self.network_fingerprint().encode())
            h.update(np.ascontiguousarray(self.angles._s50, dtype=np.float64).tobytes())
            h.update(np.ascontiguousarray(self.angles._p, dtype=np.float64).tobytes())
            self._fingerprint = h.hexdigest()
        return self._fingerprint

    def network_fingerprint(self) -> str:
        """sha256 of the network and its z-scores only: what an exported graph depends on.

        Keys the ONNX export (:data:`_ONNX_BYTES`), so models that differ only in their
        backend share one export (``torch.onnx.export`` takes ~1-2 s).
        """
        if self._network_fingerprint is None:
            import hashlib

            h = hashlib.sha256(b"LSTMForwardModel/network")
            for name, t in sorted(self.module.state_dict().items()):
                h.update(name.encode())
                h.update(t.detach().cpu().numpy().astype(np.float32).tobytes())
            for v in (self.zscore.input_mean, self.zscore.input_std, self.zscore.target_mean,
                      self.zscore.target_std):
                h.update(np.asarray(v, dtype=np.float64).tobytes())
            self._network_fingerprint = h.hexdigest()
        return self._network_fingerprint

    def warm_up(self) -> "LSTMForwardModel":
        """Build every lazily built part now (ONNX sessions, kernel buffers); returns self.

        The first ``thrust_history_n`` call would otherwise export the network to ONNX
        (~1-2 s) and the first call of each path would allocate its buffers: a stall of
        the first closed-loop cycle. :func:`finsim.surrogate.load` calls it (issue 13).
        """
        g = np.array([[25.0, 25.0, 1.25, 0.0]])
        self.thrust_history_n(g)
        for n in (1, 2, 3, 4, 8, 9):
            self.mean_thrust_n(np.repeat(g, n, axis=0))
        return self

    def _onnx_mean(self, gaits: np.ndarray, stroke: np.ndarray, pitch: np.ndarray) -> np.ndarray:
        """Mean thrust ``(n,)`` N through the :class:`FoldedMeanLSTM` session.

        The input and output arrays are bound once per batch size (IOBinding on numpy
        buffers, the last few sizes kept), so a call only fills ``x`` and runs: about
        10 us less per call than ``run()`` with a feed dict on the exported graph.
        """
        import onnxruntime as ort

        if self._ort_mean is None:
            self._ort_mean = (self._new_session(folded_mean_onnx_bytes(FoldedMeanLSTM(self.module, self.zscore))),
                              {})
        sess, bound = self._ort_mean
        n = len(gaits)
        entry = bound.get(n)
        if entry is None:
            x = np.empty((HISTORY_SAMPLES, n, 6), dtype=np.float32)  # (steps, n, features)
            out = np.empty(n, dtype=np.float32)
            binding = sess.io_binding()
            binding.bind_ortvalue_input("x", ort.OrtValue.ortvalue_from_numpy(x))
            binding.bind_ortvalue_output("mean_thrust_n", ort.OrtValue.ortvalue_from_numpy(out))
            if len(bound) >= 8:
                bound.pop(next(iter(bound)))
            entry = bound[n] = (x, out, binding)
        x, out, binding = entry
        x[:, :, :4] = gaits  # static kinematics, constant over the cycle
        x[:, :, 4] = stroke.T
        x[:, :, 5] = pitch.T
        sess.run_with_iobinding(binding)
        return out.astype(float)

    def _run(self, gaits: np.ndarray, mean_only: bool, backend: str | None = None):
        backend = backend or self.backend
        if len(gaits) == 0:
            return np.zeros(0) if mean_only else np.zeros((0, HISTORY_SAMPLES))
        if mean_only and self._fused is not None and backend in ("auto", "fused"):
            return self._fused.mean_thrust_n(gaits)  # MotorAngles50's arithmetic and the network, in C
        # MotorAngles50's arithmetic: in C when the kernel is built (bit-identical, tested)
        stroke, pitch = self.angles(gaits) if self._fused is None else self._fused.motor_angles(gaits)
        if backend == "fused":
            backend = "lean"  # histories: the kernel computes cycle means only
        if backend == "auto":
            backend = "onnx" if len(gaits) < self._use_onnx_below else "lean"
        if backend == "lean":
            with torch_threads(self.threads):
                return self.lean(gaits, stroke, pitch, mean_only)
        if backend == "onnx" and mean_only:
            return self._onnx_mean(gaits, stroke, pitch)
        if backend == "onnx":
            ang = np.stack([stroke, pitch], axis=-1).astype(np.float32)
            out = self._session().run(None, {"static": gaits.astype(np.float32), "angles": ang})[0]
        else:
            with torch_threads(self.threads), torch.inference_mode():
                out = self.raw(torch.from_numpy(gaits.astype(np.float32)),
                               torch.from_numpy(np.stack([stroke, pitch], -1).astype(np.float32))).numpy()
        out = out.astype(float)
        return out.mean(axis=1) if mean_only else out

    def _positive_thrust_history_n(self, gaits):
        return self._run(gaits, mean_only=False)

    def _positive_mean_thrust_n(self, gaits):
        return self._run(gaits, mean_only=True)

    def with_backend(self, backend: str) -> "LSTMForwardModel":
        """The same network with another backend (shares the weights)."""
        return LSTMForwardModel(self.module, self.zscore, backend=backend, info=self.info, threads=self.threads)


class DNNForwardModel(_FastFold, SymmetricForwardModel):
    """The paper's DNN baseline: static kinematics -> mean thrust.

    The DNN predicts no time history; ``thrust_history_n`` returns the mean repeated
    over the 50 samples (a flat history with the right mean), so the protocol holds.
    """

    def __init__(self, module: DNNThrust, zscore: ZScore, info: dict | None = None):
        self.module = module.eval()
        self.zscore = zscore
        self.info = info or {}
        net = self.module.net
        self._layers = [(m.weight.detach().double().T.numpy().copy(), m.bias.detach().double().numpy().copy())
                        for m in net if isinstance(m, torch.nn.Linear)]

    def _positive_mean_thrust_n(self, gaits):
        x = self.zscore.inputs(gaits)  # (n, 4)
        for k, (w, b) in enumerate(self._layers):
            x = x @ w + b
            if k < len(self._layers) - 1:
                np.maximum(x, 0.0, out=x)
        return self.zscore.thrust_n(x[:, 0])

    def _positive_thrust_history_n(self, gaits):
        return np.repeat(self._positive_mean_thrust_n(gaits)[:, None], HISTORY_SAMPLES, axis=1)


def from_checkpoint(ckpt: dict, backend: str = "auto"):
    """A forward model from a validated checkpoint dict."""
    module = ckpt_mod.module_of(ckpt)
    kind = ckpt["kind"]
    n_features = ckpt["architecture"]["n_features"] if kind == "lstm" else ckpt["architecture"]["n_inputs"]
    z = ZScore.from_dict(ckpt["normalisation"], int(n_features))
    info = {k: ckpt[k] for k in ("data", "training", "metrics")}
    if kind == "lstm":
        return LSTMForwardModel(module, z, backend=backend, info=info)
    return DNNForwardModel(module, z, info=info)
