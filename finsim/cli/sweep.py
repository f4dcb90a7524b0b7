"""``finsim sweep CONFIG.toml``: a controller-gain sweep (:mod:`finsim.experiment.sweep`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from finsim.cli import args as args_mod
from finsim.outdir import claim_output_dir
from finsim.experiment.sweep import (CONFIG_COPY, HEATMAP_PNG, RESULTS_FILE, load_config, plot_heatmap,
                                     point_id, run_sweep, summarise, write_summary)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    args_mod.add_config_argument(parser, positional=True,
                                what="sweep: [run], [grid] or [random], [plot]")
    args_mod.add_out_argument(parser, default="results/sweep",
                             what="folder for results.jsonl, summary.csv/.md and heatmap.png")
    parser.add_argument("--workers", type=int, default=args_mod.default_workers(),
                        help="runs at a time: local worker processes, or the CPUs of "
                             "--ray-address local (integer >= 1; 1 runs in-process); default: "
                             f"the usable cores, at most available memory / "
                             f"{args_mod.WORKER_MEMORY_GB:g} GB per worker "
                             f"(here %(default)s)")
    parser.add_argument("--ray-address", default=None, metavar="ADDR",
                        help="run on a Ray cluster: 'auto', HOST:PORT, or 'local' to start a "
                             "private local Ray (needs the 'ray' extra); default: local "
                             "processes")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep in --out, skipping points already in "
                             "results.jsonl")
    args_mod.add_overwrite_argument(parser)
    parser.add_argument("--dry-run", action="store_true",
                        help="print the number of points and the first few, run nothing")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if args.dry_run:
        print(f"{len(config.points)} point(s), run function {config.run_function}")
        for p in config.points[:5]:
            print(f"  {point_id(p)}  {json.dumps(p, sort_keys=True)}")
        return 0
    args_mod.check_workers(args.workers)  # before the claim: --overwrite empties the folder
    with claim_output_dir(args.out, overwrite=args.overwrite, resume=args.resume,
                          what="finsim sweep") as out:
        return _run_claimed(args, config, out)


def _run_claimed(args: argparse.Namespace, config, out: Path) -> int:
    try:
        rows = run_sweep(config, out, workers=args.workers, ray_address=args.ray_address,
                         resume=args.resume)
    except ImportError as exc:
        print(f"finsim sweep: {exc}", file=sys.stderr)
        return 3
    except ConnectionError as exc:  # Ray found no cluster at --ray-address: a user error
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        print(f"finsim sweep: error: cannot connect to Ray at --ray-address {args.ray_address!r}: "
              f"{first} (start one with 'ray start --head', or use --ray-address local)",
              file=sys.stderr)
        return 2
    out.joinpath(CONFIG_COPY).write_bytes(Path(args.config).read_bytes())
    wanted = {point_id(p) for p in config.points}
    rows = [r for r in rows if r["id"] in wanted]
    n_err = sum(r["status"] != "ok" for r in rows)
    table = summarise(rows, metric=config.plot_metric)
    if table:
        print(write_summary(table, out, metric=config.plot_metric))
        plot_heatmap(rows, config.plot_x, config.plot_y, out / HEATMAP_PNG, metric=config.plot_metric)
    print(f"{len(rows)} run(s) in {out / RESULTS_FILE}" + (f", {n_err} failed" if n_err else "")
          + (f"; heatmap {out / HEATMAP_PNG}" if table else ""))
    return 1 if n_err == len(rows) and rows else 0
