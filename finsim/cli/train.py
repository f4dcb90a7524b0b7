"""``finsim train``: train the LSTM or DNN forward model (:mod:`finsim.surrogate.train`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from finsim.cli import args as args_mod
from finsim.cli import config as cliconfig
from finsim.progress import progress_enabled
from finsim.surrogate import checkpoint as ckpt_mod
from finsim.surrogate import data as data_mod
from finsim.outdir import claim_output_file
from finsim.paths import CHECKPOINT_DIR
from finsim.surrogate.train import DEFAULT_EPOCHS, TrainConfig, load_tank, plot_losses, train

# ``epochs`` None: the paper's count for the kind (DEFAULT_EPOCHS).
_TC = TrainConfig("lstm", 1)
CLI_DEFAULTS = {"data": None, "data_seed": 0, "epochs": None, "seed": _TC.seed, "lr": _TC.lr,
                "lr_final_fraction": _TC.lr_final_fraction, "batch_size": _TC.batch_size,
                "mean_weight": _TC.mean_weight, "inputs": _TC.inputs, "holdout": False, "out": None,
                "loss_png": None, "threads": _TC.threads, "no_progress": False}
del _TC


def _cli_getters():
    return {"data": cliconfig.path(), "data_seed": cliconfig.integer(minimum=0), "epochs": cliconfig.integer(minimum=1),
            "seed": cliconfig.integer(minimum=0), "lr": cliconfig.number(minimum=0, exclusive_minimum=True),
            "lr_final_fraction": cliconfig.number(minimum=0, maximum=1, exclusive_minimum=True),
            "batch_size": cliconfig.integer(minimum=1), "mean_weight": cliconfig.number(minimum=0),
            "inputs": cliconfig.string(choices=data_mod.INPUT_SOURCES), "holdout": cliconfig.boolean(),
            "out": cliconfig.path(), "loss_png": cliconfig.path(), "threads": cliconfig.integer(minimum=1),
            "no_progress": cliconfig.boolean()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=tuple(DEFAULT_EPOCHS), help="which model to train")
    args_mod.add_config_argument(parser, what="defaults for the flags below (keys as the flags, "
                                "_ for -, e.g. mean_weight = 5.0)")
    args_mod.add_tank_data_arguments(parser)
    parser.add_argument("--epochs", type=int,
                        help="passes over the training set, epochs (default: lstm 150, dnn 500, as the paper)")
    args_mod.add_seed_argument(parser, what="the initial weights and the shuffling")
    parser.add_argument("--lr", type=float,
                        help="initial Adam learning rate, dimensionless (the loss is in z-score units); "
                             "cosine decay to --lr-final-fraction of it")
    parser.add_argument("--lr-final-fraction", type=float,
                        help="final over initial learning rate, dimensionless, in (0, 1]")
    parser.add_argument("--batch-size", type=int, help="mini-batch size, samples per Adam step")
    parser.add_argument("--mean-weight", type=float,
                        help="LSTM loss: weight of the cycle-mean error beside the history error, "
                             "dimensionless (0: history only)")
    parser.add_argument("--inputs", choices=data_mod.INPUT_SOURCES,
                        help="LSTM input histories: the tank's measured angles, one sample per cycle, "
                             "or the motor model's")
    parser.add_argument("--holdout", action="store_true", help="train without the paper's holdout gaits")
    parser.add_argument("--out", type=args_mod.nonempty_path, metavar="PATH",
                        help="checkpoint file to write (default: results/checkpoints/<kind>_default.pt "
                             "or _holdout.pt under the current folder; never the shipped "
                             "finsim/checkpoints)")
    parser.add_argument("--loss-png", type=Path, metavar="PATH",
                        help="loss-curve PNG file (default: loss_<out stem>.png beside the checkpoint)")
    parser.add_argument("--threads", type=int, help="torch CPU threads while training, count")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    cliconfig.add_config_defaults(parser, CLI_DEFAULTS)


def options(args: argparse.Namespace) -> argparse.Namespace:
    """The run's options: flags, else ``--config`` keys, else :data:`CLI_DEFAULTS`."""
    return cliconfig.resolve(args, CLI_DEFAULTS, _cli_getters(), seeds=("seed", "data_seed"))


def train_config(opts: argparse.Namespace) -> TrainConfig:
    """The :class:`TrainConfig` of resolved options (see :func:`options`); validates them."""
    return TrainConfig(kind=opts.kind, epochs=DEFAULT_EPOCHS[opts.kind] if opts.epochs is None else opts.epochs, seed=opts.seed,
                       lr=opts.lr, lr_final_fraction=opts.lr_final_fraction,
                       batch_size=opts.batch_size, mean_weight=opts.mean_weight,
                       inputs=opts.inputs, holdout=opts.holdout, threads=opts.threads)


DEFAULT_OUT_DIR = Path("results") / "checkpoints"  # relative to the current folder


def checkpoint_out_path(out: Path | None, kind: str, holdout: bool) -> Path:
    """The checkpoint file ``finsim train`` writes: ``out``, else
    ``results/checkpoints/<kind>_<default|holdout>.pt``.

    Raises:
      ValueError: ``out`` is inside the package's shipped checkpoint folder (a training run
        must not replace the model every other command loads by default).
    """
    path = Path(out) if out else DEFAULT_OUT_DIR / f"{kind}_{'holdout' if holdout else 'default'}.pt"
    if path.resolve().parent == CHECKPOINT_DIR.resolve():
        raise ValueError(f"--out = {str(path)!r} is in the shipped checkpoint folder {CHECKPOINT_DIR}; "
                         "finsim train does not overwrite the shipped models: write elsewhere and "
                         "load it with --forward-model <path>")
    return path


def run(args: argparse.Namespace) -> int:
    args = options(args)
    config = train_config(args)  # validated before the tank data is loaded
    out = checkpoint_out_path(args.out, args.kind, args.holdout)  # checked before training
    show = progress_enabled(args.no_progress)
    png = Path(args.loss_png) if args.loss_png else out.with_name(f"loss_{out.stem}.png")
    with claim_output_file(out, what="finsim train"), claim_output_file(png, what="finsim train"):
        tank, description = load_tank(args.data, args.data_seed, progress=show)
        ckpt, losses = train(tank, config, description=description, progress=show)  # refuses a diverged fit
        ckpt_mod.save(out, ckpt)
        return _report(args, ckpt, losses, out, png)


def _report(args: argparse.Namespace, ckpt: dict, losses, out: Path, png: Path) -> int:
    plot_losses(losses, png, f"{args.kind} training loss ({ckpt['data']['train_gaits']} gaits)")
    m = ckpt["metrics"]
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB) and {png}")
    print(f"final loss {m['final_loss']:.4g}; mean average-thrust error on training gaits "
          f"{m['train_mean_abs_error_n']:.4f} N"
          + (f"; on held-out gaits {m['holdout_mean_abs_error_n']:.4f} N" if args.holdout else ""))
    return 0
