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


# Options a --config TOML may set (keys as the flags); the flag wins. ``out`` has no
# default: it must come from the flag or the file.
CLI_DEFAULTS = {"out": None, "checkpoint": DEFAULT_LSTM, "opset": 17}


def _cli_getters():
    from finsim import cliconfig as cc

    return {"out": cc.path(), "checkpoint": cc.path(), "opset": cc.integer(minimum=1)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from finsim import cliconfig, cliutil

    parser.add_argument("format", choices=("onnx",), help="export format")
    cliutil.add_config_argument(parser, what="defaults for the flags below (keys out, checkpoint, opset)")
    cliutil.add_out_argument(parser, None, what="ONNX file to write, e.g. lstm.onnx, required here "
                             "or in --config")
    parser.add_argument("--checkpoint", type=Path, metavar="PATH", help="LSTM checkpoint file to export")
    parser.add_argument("--opset", type=int,
                        help="ONNX opset version, a dimensionless integer (which ones work is torch's call)")
    cliconfig.add_config_defaults(parser, CLI_DEFAULTS)


def options(args: argparse.Namespace) -> argparse.Namespace:
    """The run's options: flags, else ``--config`` keys, else :data:`CLI_DEFAULTS`."""
    from finsim import cliconfig

    opts = cliconfig.resolve(args, CLI_DEFAULTS, _cli_getters())
    if opts.out is None:
        raise ValueError("--out is required (the ONNX file to write), on the command line "
                         "or as out = \"...\" in --config")
    return opts


def run(args: argparse.Namespace) -> int:
    args = options(args)
    out = export_onnx(args.checkpoint, args.out, opset=args.opset)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB): inputs static (batch, 4), "
          "angles (batch, 50, 2) deg; output thrust_n (batch, 50) N")
    return 0
