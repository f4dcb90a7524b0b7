"""``finsim export onnx``: write a forward model as ONNX (:mod:`finsim.surrogate.export`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from finsim.cli import args as args_mod
from finsim.cli import config as cliconfig
from finsim.outdir import claim_output_file
from finsim.surrogate import DEFAULT_LSTM
from finsim.surrogate.export import export_onnx

# Options a --config TOML may set (keys as the flags); the flag wins. ``out`` has no
# default: it must come from the flag or the file.
CLI_DEFAULTS = {"out": None, "checkpoint": DEFAULT_LSTM, "opset": 17}


def _cli_getters():
    return {"out": cliconfig.path(), "checkpoint": cliconfig.path(), "opset": cliconfig.integer(minimum=1)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=("onnx",), help="export format")
    args_mod.add_config_argument(parser, what="defaults for the flags below (keys out, checkpoint, opset)")
    args_mod.add_out_argument(parser, None, what="ONNX file to write, e.g. lstm.onnx, required here "
                             "or in --config")
    parser.add_argument("--checkpoint", type=Path, metavar="PATH", help="LSTM checkpoint file to export")
    parser.add_argument("--opset", type=int,
                        help="ONNX opset version, a dimensionless integer (which ones work is torch's call)")
    cliconfig.add_config_defaults(parser, CLI_DEFAULTS)


def options(args: argparse.Namespace) -> argparse.Namespace:
    """The run's options: flags, else ``--config`` keys, else :data:`CLI_DEFAULTS`."""
    opts = cliconfig.resolve(args, CLI_DEFAULTS, _cli_getters())
    if opts.out is None:
        raise ValueError("--out is required (the ONNX file to write), on the command line "
                         "or as out = \"...\" in --config")
    return opts


def run(args: argparse.Namespace) -> int:
    args = options(args)
    with claim_output_file(args.out, what="finsim export"):
        out = export_onnx(args.checkpoint, args.out, opset=args.opset)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB): inputs static (batch, 4), "
          "angles (batch, 50, 2) deg; output thrust_n (batch, 50) N")
    return 0
