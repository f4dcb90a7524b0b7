"""``finsim evaluate``: the forward models beside the paper's numbers (:mod:`finsim.surrogate.evaluate`)."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from finsim.cli import args as args_mod
from finsim.cli import config as cliconfig
from finsim.progress import progress_enabled
from finsim.surrogate import DEFAULT_DNN, DEFAULT_LSTM, HOLDOUT_DNN, HOLDOUT_LSTM
from finsim.surrogate import checkpoint as ckpt_mod
from finsim.surrogate import data as data_mod
from finsim.surrogate.evaluate import evaluate, format_table, plot_histories, write_markdown

# Options a --config TOML may set (keys as the flags, ``_`` for ``-``); the flag wins.
CLI_DEFAULTS = {"data": None, "data_seed": 0, "seed": 0, "lstm": DEFAULT_LSTM, "dnn": DEFAULT_DNN,
                "holdout_lstm": HOLDOUT_LSTM, "holdout_dnn": HOLDOUT_DNN, "out": Path("results") / "evaluate",
                "no_write": False, "no_progress": False}


def _cli_getters():
    getters = {k: cliconfig.path() for k in ("data", "lstm", "dnn", "holdout_lstm", "holdout_dnn", "out")}
    return {**getters, "data_seed": cliconfig.integer(minimum=0), "seed": cliconfig.integer(minimum=0),
            "no_write": cliconfig.boolean(), "no_progress": cliconfig.boolean()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    args_mod.add_config_argument(parser, what="defaults for the flags below (keys as the flags, "
                                "_ for -, e.g. holdout_lstm = \"my.pt\")")
    args_mod.add_tank_data_arguments(parser)
    args_mod.add_seed_argument(parser, what="the holdout models trained on the spot (weights and "
                              "shuffling; used only when a holdout checkpoint is missing or of other data)")
    parser.add_argument("--lstm", type=Path, metavar="PATH", help="all-gaits LSTM checkpoint file")
    parser.add_argument("--dnn", type=Path, metavar="PATH", help="all-gaits DNN checkpoint file")
    parser.add_argument("--holdout-lstm", type=Path, metavar="PATH", help="holdout LSTM checkpoint file")
    parser.add_argument("--holdout-dnn", type=Path, metavar="PATH", help="holdout DNN checkpoint file")
    args_mod.add_out_argument(parser, None, what="folder for the table (surrogate.md, between the "
                             "evaluate markers) and the figure (img/surrogate_histories.png)")
    parser.add_argument("--no-write", action="store_true", help="print the table only, write nothing")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    cliconfig.add_config_defaults(parser, CLI_DEFAULTS)


def options(args: argparse.Namespace) -> argparse.Namespace:
    """The run's options: flags, else ``--config`` keys, else :data:`CLI_DEFAULTS`."""
    return cliconfig.resolve(args, CLI_DEFAULTS, _cli_getters(), seeds=("seed", "data_seed"))


def _holdout_checkpoint(path: Path, kind: str, tank, seed: int, folder: Path, progress: bool) -> Path:
    """``path`` if it is a holdout checkpoint of ``tank``, else one trained now (``seed``) in ``folder``.

    The same test as :func:`evaluate` makes; training here rather than inside it is what
    lets ``--seed`` reach the training.
    """
    if path.is_file():
        ckpt = ckpt_mod.read(path, kind=kind)
        if ckpt["data"]["sha256"] == data_mod.tank_hash(tank) and ckpt["data"]["train_gaits"] == "holdout excluded":
            return path
    from finsim.surrogate import train

    print(f"finsim evaluate: training the {kind} holdout model, seed {seed} "
          f"({path.name} missing or made from other data)")
    cfg = train.TrainConfig(kind=kind, epochs=train.DEFAULT_EPOCHS[kind], holdout=True, seed=seed)
    ckpt, _ = train.train(tank, cfg, description=f"trained by finsim evaluate, seed {seed}", progress=progress)
    return ckpt_mod.save(folder / f"{kind}_holdout_trained_now_seed{seed}.pt", ckpt)


def run(args: argparse.Namespace) -> int:
    import tempfile

    from finsim.surrogate.train import load_tank

    args = options(args)
    show = progress_enabled(args.no_progress)
    tank, description = load_tank(args.data, args.data_seed, progress=show)
    with tempfile.TemporaryDirectory(prefix="finsim_evaluate_") as tmp:
        holdout = [_holdout_checkpoint(Path(p), kind, tank, args.seed, Path(tmp), show)
                   for p, kind in ((args.holdout_lstm, "lstm"), (args.holdout_dnn, "dnn"))]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ckpt_mod.DataMismatchWarning)
            result = evaluate(tank, args.lstm, args.dnn, holdout[0], holdout[1], progress=show)
    for w in caught:
        print(f"warning: {w.message}")
    table = format_table(result)
    print(f"Forward models on {description}\n")
    print(table)
    if not args.no_write:
        out = Path(args.out)
        png = plot_histories(tank, result["holdout_models"]["LSTM holdout"], out / "img" / "surrogate_histories.png")
        md = write_markdown(table, out / "surrogate.md")
        print(f"\nwrote {md} and {png}")
    return 0
