"""Argument helpers shared by the ``finsim`` subcommands.

Part of the CLI shell, not of the data flow: :func:`add_seed_argument`,
:func:`add_out_argument`, :func:`add_config_argument` add the common ``--seed``,
``--out`` and ``--config`` flags with the same names, types and help text in every
subcommand; :func:`add_searchers_argument`, :func:`add_plant_argument` and
:func:`parse_names` make ``--searchers`` and ``--plant`` read the same everywhere, and
:func:`parse_weights` ``--weights``.

Help text convention: every flag has help; a flag with a physical quantity says its
unit in the help (``"duration of the clip, s"``) and, where it has one, the unit is
also in the flag name (``--seconds``, ``--kp-n-per-m``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

# --------------------------------------------------------------------------- flags
def nonempty_path(text: str) -> Path:
    """argparse ``type`` of a path flag: ``""`` is refused (``Path("")`` would be ``.``)."""
    if not str(text).strip():
        raise argparse.ArgumentTypeError("must be a non-empty path (an empty one would mean "
                                         "the working folder)")
    return Path(text)


def add_seed_argument(parser: argparse.ArgumentParser, default: int = 0,
                      what: str = "the run") -> None:
    """Add ``--seed INT`` (``args.seed``): seed of every random draw in ``what``."""
    parser.add_argument("--seed", type=int, default=default,
                        help=f"seed of every random draw in {what} (integer >= 0); "
                             "same seed, same output")


def add_out_argument(parser: argparse.ArgumentParser, default: str | None,
                     what: str = "output folder") -> None:
    """Add ``--out PATH`` (``args.out``, a :class:`pathlib.Path` or None)."""
    parser.add_argument("--out", type=nonempty_path, default=None if default is None else Path(default),
                        help=f"{what} (created if missing)")


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--overwrite`` (``args.overwrite``): replace an earlier run's results in ``--out``.

    Without it a command refuses an ``--out`` folder that holds another run's results
    (:func:`finsim.outdir.claim_output_dir`).
    """
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the results of an earlier run in --out (default: refuse "
                             "a folder that holds them)")


def add_config_argument(parser: argparse.ArgumentParser, positional: bool = False,
                        what: str = "settings") -> None:
    """Add a TOML config: ``--config PATH`` or a positional ``CONFIG`` (``args.config``)."""
    help_text = f"TOML file with the {what} (see docs)"
    if positional:
        parser.add_argument("config", type=Path, metavar="CONFIG.toml", help=help_text)
    else:
        parser.add_argument("--config", type=Path, default=None, metavar="CONFIG.toml",
                            help=help_text + "; flags given on the command line win")


def add_searchers_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """Add ``--searchers NAMES`` (``args.searchers``: the comma-separated text, or None)."""
    parser.add_argument("--searchers", default=None, help=help_text)


def add_plant_argument(parser: argparse.ArgumentParser, default: str | None, help_text: str) -> None:
    """Add ``--plant NAME`` (``args.plant``), one of :data:`finsim.plant.PLANTS`."""
    from finsim.plant import PLANTS

    parser.add_argument("--plant", default=default, choices=PLANTS, help=help_text)


def add_workers_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """Add ``--workers N`` (``args.workers``; default 2, or 1 on a one-core machine)."""
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help=help_text)


WORKER_MEMORY_GB = 0.6  # resident memory of one closed-loop worker process (torch + MuJoCo), GB


def available_memory_gb() -> float | None:
    """Memory available to new processes, GB (Linux ``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024 ** 2  # kB -> GB
    except OSError:
        pass
    return None


def default_workers(memory_per_worker_gb: float = WORKER_MEMORY_GB) -> int:
    """Worker processes the machine can hold: its usable cores, and no more than its
    available memory over ``memory_per_worker_gb``; at least 1."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    mem = available_memory_gb()
    by_memory = cores if mem is None else int(mem // memory_per_worker_gb)
    return max(1, min(cores, by_memory))


def parse_names(text: str) -> tuple[str, ...]:
    """``"mc, gps"`` -> ``("mc", "gps")``: comma-separated names, blanks dropped."""
    return tuple(t.strip() for t in str(text).split(",") if t.strip())


def parse_weights(text: str, name: str = "--weights") -> tuple[float, ...]:
    """``"0.9, 1"`` -> ``(0.9, 1.0)``: comma-separated thrust weights ``w_t``, each in [0, 1].

    Raises:
      ValueError: naming ``name`` and the value: an empty list, a word that is not a
        number, or a weight outside [0, 1].
    """
    items = parse_names(text)
    if not items:
        raise ValueError(f"{name} {text!r}: expected comma-separated numbers in [0, 1]")
    weights = []
    for w in items:
        try:
            wt = float(w)
        except ValueError:
            raise ValueError(f"{name} {text!r}: {w!r} is not a number; expected comma-separated "
                             "numbers in [0, 1]") from None
        if not 0.0 <= wt <= 1.0:  # also rejects nan
            raise ValueError(f"{name} {text!r}: w_t = {wt:g} is outside [0, 1]")
        weights.append(wt)
    return tuple(weights)


def check_workers(workers: int) -> int:
    """``workers`` if >= 1, else ``ValueError`` naming ``--workers``."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers = {workers!r}: must be an integer >= 1")
    return workers


def add_tank_data_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--data PATH`` and ``--data-seed INT``: the tank data to train or evaluate on."""
    parser.add_argument("--data", type=Path, metavar="PATH",
                        help="tank data file, .npz or .csv (default: the virtual tank of --data-seed)")
    parser.add_argument("--data-seed", type=int,
                        help="seed of the default virtual tank data (integer >= 0, dimensionless)")
