"""``finsim synthetic``: the inverse-model benchmark on synthetic requests (:mod:`finsim.experiment.synthetic`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from finsim.checks import check_seed
from finsim.cli import args as args_mod
from finsim.cli import config as cliconfig
from finsim.outdir import claim_output_dir
from finsim.experiment.synthetic import THRUST_WEIGHTS, format_summary, run_synthetic
from finsim.surrogate import resolve_forward_model
from finsim.threads import set_torch_threads


def cli_defaults() -> dict:
    """Options a ``--config`` TOML may set (keys as the flags, ``_`` for ``-``); the flag wins.

    In the file ``searchers`` and ``weights`` may be TOML lists (``weights = [0.9, 1.0]``)
    or the comma-separated strings the flags take.
    """
    from finsim.controllers.inverse import SEARCHERS

    return {"model": "lstm", "searchers": ",".join(SEARCHERS),
            "weights": ",".join(str(w) for w in THRUST_WEIGHTS), "n_requests": 100,
            "threads": 1, "seed": 0, "out": Path("results/synthetic")}


def _cli_getters():
    return {"model": cliconfig.string(), "searchers": cliconfig.comma_list(str, "searcher names"),
            "weights": cliconfig.comma_list(float, "numbers in [0, 1]"),
            "n_requests": cliconfig.integer(minimum=1), "threads": cliconfig.integer(minimum=1),
            "seed": cliconfig.integer(minimum=0), "out": cliconfig.path()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from finsim.controllers.inverse import SEARCHERS

    args_mod.add_config_argument(parser, what="defaults for the flags below (keys as the flags, "
                                "_ for -; searchers and weights may be lists)")
    parser.add_argument("--model",
                        help="forward model: lstm | dnn | analytic (toy surface) | checkpoint PATH")
    parser.add_argument("--searchers",
                        help=f"comma-separated searcher names, from {', '.join(SEARCHERS)}")
    parser.add_argument("--weights",
                        help="comma-separated thrust weights w_t in [0, 1], dimensionless; w_k = 1 - w_t")
    parser.add_argument("--n-requests", type=int,
                        help="requests per data set, count (paper: 100)")
    parser.add_argument("--threads", type=int,
                        help="torch CPU threads for the forward model, count (1: one core, as onboard)")
    args_mod.add_seed_argument(parser, what="the request sequences and the Monte Carlo samples")
    args_mod.add_out_argument(parser, default="results/synthetic",
                             what="output folder for synthetic.csv, summary.csv and fig5_synthetic.png")
    args_mod.add_overwrite_argument(parser)
    cliconfig.add_config_defaults(parser, cli_defaults())


def options(args: argparse.Namespace) -> argparse.Namespace:
    """The run's options: flags, else ``--config`` keys, else :func:`cli_defaults`."""
    return cliconfig.resolve(args, cli_defaults(), _cli_getters())


def _parse_list(text: str, name: str) -> list[str]:
    items = list(args_mod.parse_names(text))
    if not items:
        raise ValueError(f"{name} = {text!r}: expected a comma-separated list")
    return items


def run(args: argparse.Namespace) -> int:
    from finsim.controllers.inverse import SEARCHERS

    args = options(args)
    seed = check_seed(args.seed)
    names = _parse_list(args.searchers, "searchers (--searchers or --config)")
    for n in names:
        if n not in SEARCHERS:
            raise ValueError(f"searchers (--searchers or --config): unknown searcher {n!r}; choose from {', '.join(SEARCHERS)}")
    weights = list(args_mod.parse_weights(args.weights, "weights (--weights or --config)"))
    if args.n_requests < 1:
        raise ValueError(f"--n-requests = {args.n_requests}; expected >= 1")
    if args.threads < 1:
        raise ValueError(f"--threads = {args.threads}; expected >= 1")
    if args.model != "analytic":
        set_torch_threads(args.threads)
    model = resolve_forward_model(args.model, "--model")  # before the claim: --overwrite empties --out
    with claim_output_dir(args.out, overwrite=args.overwrite, what="finsim synthetic") as out:
        rows, summary = run_synthetic(model, names, weights, seed, args.n_requests, out)
    print(f"model: {args.model}; {len(rows)} requests; CSV {out / 'synthetic.csv'}; figure {out / 'fig5_synthetic.png'}")
    print(format_summary(summary))
    return 0
