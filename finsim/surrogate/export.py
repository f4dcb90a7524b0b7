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
"""

from __future__ import annotations

import argparse
from pathlib import Path

from finsim.surrogate import DEFAULT_LSTM, load
from finsim.surrogate.infer import onnx_bytes


def export_onnx(checkpoint, out, opset: int = 17) -> Path:
    """Export the LSTM checkpoint ``checkpoint`` to ONNX file ``out``; returns ``out``."""
    model = load(checkpoint, kind="lstm", backend="torch")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(onnx_bytes(model.raw, opset=opset))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=("onnx",), help="export format")
    parser.add_argument("--out", required=True, help="output file, e.g. lstm.onnx")
    parser.add_argument("--checkpoint", default=str(DEFAULT_LSTM), help="LSTM checkpoint to export")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset version")


def run(args: argparse.Namespace) -> int:
    out = export_onnx(args.checkpoint, args.out, opset=args.opset)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB): inputs static (batch, 4), "
          "angles (batch, 50, 2) deg; output thrust_n (batch, 50) N")
    return 0
