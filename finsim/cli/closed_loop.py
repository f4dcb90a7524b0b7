"""``finsim closed-loop``: PID position control over random targets (:mod:`finsim.experiment`)."""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any

from finsim.cli import args as args_mod
from finsim.experiment.config import DEFAULT_SEARCHERS, ClosedLoopConfig, load_config
from finsim.experiment.grid import run_grid
from finsim.experiment.report import write_outputs
from finsim.outdir import claim_output_dir
from finsim.threads import one_torch_thread


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # default None: a seed in --config is kept unless the flag is given (ClosedLoopConfig: 0)
    args_mod.add_seed_argument(parser, default=None, what="the targets, the sensor noise and the searchers")
    args_mod.add_out_argument(parser, "results/closed_loop", what="output folder for CSVs, table, PNGs")
    args_mod.add_config_argument(parser, what="closed-loop settings ([pid], [kalman], [vehicle] tables)")
    args_mod.add_searchers_argument(parser, f"comma-separated searcher names (default: {','.join(DEFAULT_SEARCHERS)})")
    parser.add_argument("--weights", default=None,
                        help="comma-separated thrust weights w_t in [0, 1], dimensionless (w_k = 1 - w_t)")
    args_mod.add_plant_argument(parser, None, "plant: MuJoCo with surrogate thrust, MuJoCo with "
                                "blade-element forces, or a point mass (default: surrogate)")
    parser.add_argument("--targets", type=int, default=None, help="number of random targets (paper: 100)")
    parser.add_argument("--cycles-per-target", type=int, default=None,
                        help="flapping cycles per target (paper: 15)")
    args_mod.add_workers_argument(parser, "worker processes for the searcher x weight runs")
    args_mod.add_overwrite_argument(parser)


def config_from_args(args: argparse.Namespace) -> ClosedLoopConfig:
    """``--config`` first, then the flags given on the command line."""
    base = ClosedLoopConfig(searchers=DEFAULT_SEARCHERS) if args.config is None else load_config(args.config)
    changes: dict[str, Any] = {}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.searchers is not None:
        changes["searchers"] = args_mod.parse_names(args.searchers)
    if args.weights is not None:
        changes["weights"] = args_mod.parse_weights(args.weights)
    if args.plant is not None:
        changes["plant"] = args.plant
    if args.targets is not None:
        changes["n_targets"] = args.targets
    if args.cycles_per_target is not None:
        changes["cycles_per_target"] = args.cycles_per_target
    return dataclasses.replace(base, **changes)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)  # validated before anything runs
    args_mod.check_workers(args.workers)
    with claim_output_dir(args.out, overwrite=args.overwrite, what="finsim closed-loop") as out:
        one_torch_thread()
        t0 = time.perf_counter()
        summaries = run_grid(config, out, workers=args.workers)
        md = write_outputs(config, summaries, out)
        wall = time.perf_counter() - t0
    print(md)
    steps = sum(r.physics_steps for r in summaries)
    sim = sum(r.sim_time_s for r in summaries)
    print(f"closed loop: {len(summaries)} runs, {steps:,} physics steps, {sim:.0f} s simulated, "
          f"{wall:.1f} s wall with {args.workers} worker(s): {steps / wall:,.0f} physics steps/s, "
          f"real-time factor {sim / wall:.1f}")
    print(f"wrote {out / 'closed_loop.csv'}, {out / 'closed_loop_summary.md'}, "
          f"{out / 'fig6_position_thrust.png'}, {out / 'fig7_losses_per_weight.png'}")
    return 0
