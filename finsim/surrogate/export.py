"""``finsim export onnx``: write the LSTM forward model as an ONNX file.

Step of the data flow: surrogate checkpoint -> **embedded model file**.

The exported graph is :class:`finsim.surrogate.infer.RawLSTM`: the z-scores are
inside, so an embedded target (the paper ran TensorFlow Lite on a Raspberry Pi 4)
feeds raw values:

==========  ==================  =====================================================
name        shape               content
==========  ==================  =====================================================
static      (batch, 4) float32  stroke_amp_deg, pitch_amp_deg, flap_freq_hz,
                                offset_cycles (positive half of gait space)
angles      (batch, 50, 2)      stroke and pitch angle, deg, at phases j / 50
                                (``finsim.motor.DEFAULT_MOTOR.histories``)
thrust_n    (batch, 50) float32 thrust history, N; its mean is the average thrust
==========  ==================  =====================================================

Negative gaits use the symmetry on the caller's side: ``T(-s, -p, f, -o) = -T(s, p, f, o)``.

CLI: ``finsim export onnx --out lstm.onnx [--checkpoint PATH] [--opset 17] [--config FILE]``;
the TOML file may set ``out``, ``checkpoint`` and ``opset``. There is no ``--seed``: an
export draws no random numbers (the weights come from the checkpoint and the trace
input is fixed), so the same checkpoint and opset always give the same graph.
"""

from __future__ import annotations

from pathlib import Path

from finsim.surrogate import load
from finsim.surrogate.infer import onnx_bytes


def check_opset(opset) -> int:
    """``opset`` if it is an integer this torch can export (``ValueError`` naming the range)."""
    try:
        from torch.onnx._constants import ONNX_MAX_OPSET, ONNX_MIN_OPSET
    except ImportError:  # a torch without the constants: let torch decide
        ONNX_MIN_OPSET, ONNX_MAX_OPSET = 1, 10**6
    if isinstance(opset, bool) or not isinstance(opset, int) or not ONNX_MIN_OPSET <= opset <= ONNX_MAX_OPSET:
        raise ValueError(f"--opset = {opset!r}: this torch exports ONNX opsets "
                         f"{ONNX_MIN_OPSET}..{ONNX_MAX_OPSET}")
    return opset


def export_onnx(checkpoint, out, opset: int = 17) -> Path:
    """Export the LSTM checkpoint ``checkpoint`` to ONNX file ``out``; returns ``out``.

    Raises:
      ValueError: an opset this torch cannot export (checked before anything is loaded).
    """
    check_opset(opset)
    model = load(checkpoint, kind="lstm", backend="torch", warm_up=False)  # export runs no search
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(onnx_bytes(model.raw, opset=opset))
    return out
