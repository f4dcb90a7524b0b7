"""``finsim tank``: run the virtual test tank and write the data file (:mod:`finsim.tank`)."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Final

from finsim import gait as gait_mod
from finsim.cli import args as args_mod
from finsim.cli import config as cliconfig
from finsim.outdir import claim_output_file
from finsim.progress import progress_enabled
from finsim.tank import SAMPLES_PER_CYCLE, default_path, plot_mean_thrust, run_tank, save

# Options a --config TOML may set (keys as the flags, ``_`` for ``-``); the flag wins.
CLI_DEFAULTS: Final = {"out": None, "seed": 0, "plot": None, "no_progress": False}


def _cli_getters():
    return {"out": cliconfig.path(), "seed": cliconfig.integer(minimum=0),
            "plot": cliconfig.path(), "no_progress": cliconfig.boolean()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    args_mod.add_config_argument(parser, what="defaults for the flags below (keys out, seed, "
                                "plot, no_progress)")
    args_mod.add_out_argument(parser, None, what="tank data file to write, .npz (added if the name has no "
                             "suffix; default: the cache file tank_v1_seed<SEED>.npz)")
    args_mod.add_seed_argument(parser, what="the tank's sensor noise and cycle-to-cycle gains")
    parser.add_argument("--plot", type=args_mod.nonempty_path, metavar="PATH",
                        help="also write the mean-thrust heatmap PNG to this file")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    cliconfig.add_config_defaults(parser, CLI_DEFAULTS)


def options(args: argparse.Namespace) -> argparse.Namespace:
    """The run's options: flags, else ``--config`` keys, else :data:`CLI_DEFAULTS`."""
    return cliconfig.resolve(args, CLI_DEFAULTS, _cli_getters(), seeds=("seed",))


def tank_out_path(out: Path) -> Path:
    """``--out`` as the file written: ``.npz`` added when it has no suffix.

    Raises:
      ValueError: a folder, or another suffix (``tank.load`` reads a file by its suffix, and ``.csv``
        is the user-data format, not what ``finsim tank`` writes).
    """
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"--out = {str(out)!r} is a folder; give the tank data file to write "
                         f"(e.g. {str(out / 'tank.npz')!r})")
    if out.suffix == "":
        return out.with_name(out.name + ".npz")
    if out.suffix.lower() != ".npz":
        raise ValueError(f"--out = {str(out)!r}: finsim tank writes .npz tank data (schema 1); "
                         f"give a .npz name (e.g. {out.with_suffix('.npz').name}) or none")
    return out


def run(args: argparse.Namespace) -> int:
    args = options(args)
    out = tank_out_path(args.out) if args.out is not None else default_path(args.seed)
    # --out and --plot are checked (and locked) before the tank runs, not after
    with claim_output_file(out, what="finsim tank"), contextlib.ExitStack() as stack:
        if args.plot is not None:
            stack.enter_context(claim_output_file(args.plot, what="finsim tank --plot"))
        data = run_tank(seed=args.seed, progress=progress_enabled(args.no_progress))
        save(data, out)
        return _report(args, data, out)


def _report(args: argparse.Namespace, data, out) -> int:
    mt = data.mean_thrust_n
    att = gait_mod.is_attainable(data.gaits)
    print(f"wrote {out}: {data.n_gaits} gaits x {data.n_cycles} cycles x {SAMPLES_PER_CYCLE} "
          f"samples, sha256 {data.sha256()[:12]}; mean thrust of attainable gaits "
          f"{mt[att].min():.3f}..{mt[att].max():.3f} N", file=sys.stdout)
    if args.plot is not None:
        print(f"wrote {plot_mean_thrust(data, args.plot)}")
    return 0
