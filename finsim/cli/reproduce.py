"""``finsim reproduce``: every table and figure in one folder (:mod:`finsim.experiment.reproduce`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from finsim.checks import check_seed
from finsim.cli import args as args_mod
from finsim.experiment.config import DEFAULT_SEARCHERS, DEFAULT_WEIGHTS, ClosedLoopConfig
from finsim.outdir import claim_output_dir
from finsim.threads import one_torch_thread


def add_arguments(parser: argparse.ArgumentParser) -> None:
    args_mod.add_seed_argument(parser, what="the tank noise, the synthetic requests and the closed loop")
    args_mod.add_out_argument(parser, "results", what="results folder")
    args_mod.add_workers_argument(parser, "worker processes for the closed-loop runs")
    args_mod.add_plant_argument(parser, "surrogate", "closed-loop plant")
    args_mod.add_searchers_argument(parser, "comma-separated searchers for the closed loop and the "
                                    "synthetic benchmark (default mc,hjps,gps,map; the peers run in "
                                    "`finsim synthetic`)")
    parser.add_argument("--targets", type=int, default=None, help="closed-loop targets (paper: 100)")
    parser.add_argument("--cycles-per-target", type=int, default=None,
                        help="closed-loop flapping cycles per target (paper: 15)")
    parser.add_argument("--synthetic-requests", type=int, default=None,
                        help="requests per synthetic data set (paper: 100)")
    args_mod.add_overwrite_argument(parser)
    parser.add_argument("--quick", action="store_true",
                        help="tiny sizes for a smoke test (not the paper's experiment)")


def run(args: argparse.Namespace) -> int:
    from finsim.experiment.reproduce import reproduce

    seed = check_seed(args.seed)
    args_mod.check_workers(args.workers)
    n_targets = args.targets if args.targets is not None else (2 if args.quick else 100)
    cycles = args.cycles_per_target if args.cycles_per_target is not None else (3 if args.quick else 15)
    n_requests = (args.synthetic_requests if args.synthetic_requests is not None
                  else (5 if args.quick else 100))
    searchers = (args_mod.parse_names(args.searchers)
                 if args.searchers else (("mc", "gps") if args.quick else DEFAULT_SEARCHERS))
    weights = (1.0,) if args.quick else DEFAULT_WEIGHTS
    # Validate the closed-loop configuration before anything runs.
    config = ClosedLoopConfig(seed=seed, n_targets=n_targets, cycles_per_target=cycles,
                              searchers=searchers, weights=weights, plant=args.plant)
    if n_requests < 1:
        raise ValueError(f"--synthetic-requests = {n_requests}: must be >= 1")
    one_torch_thread()  # one core per process, as onboard; see docs/benchmarks.md
    command = " ".join(
        ["finsim reproduce", f"--out {args.out}", f"--seed {seed}", f"--workers {args.workers}",
         f"--plant {args.plant}"]
        + ([f"--searchers {','.join(searchers)}"] if args.searchers else [])
        + ([f"--targets {args.targets}"] if args.targets is not None else [])
        + ([f"--cycles-per-target {args.cycles_per_target}"] if args.cycles_per_target is not None else [])
        + ([f"--synthetic-requests {args.synthetic_requests}"] if args.synthetic_requests is not None else [])
        + (["--quick"] if args.quick else []))
    with claim_output_dir(args.out, overwrite=args.overwrite, what="finsim reproduce") as out:
        res = reproduce(config, Path(out), args.workers, n_requests, quick=args.quick,
                        out_label=args.out, command=command)
    steps, wall_cl, sim = res["physics_steps"], res["closed_loop_wall_s"], res["sim_time_s"]
    print(res["timing_md"])
    print(f"closed loop: {steps:,} physics steps, {steps / wall_cl:,.0f} steps/s, "
          f"real-time factor {sim / wall_cl:.1f}")
    print(f"wrote {res['summary_path']}")
    return 0
