"""The ``finsim`` command: one subcommand per job, the only place that parses arguments.

Each subcommand lives in its own module ``finsim/cli/<command>.py``, which parses its
flags into the typed configs of the library and calls library functions; it defines

* ``add_arguments(parser: argparse.ArgumentParser) -> None`` and
* ``run(args: argparse.Namespace) -> int`` (the exit code),

and is imported only when that subcommand runs, so ``finsim --help`` stays fast
and a missing optional extra only affects the command that needs it.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "tank": ("finsim.cli.tank", "run the virtual test tank over the 864-gait grid and write the data file"),
    "train": ("finsim.cli.train", "train the LSTM or DNN gait-to-thrust forward model"),
    "evaluate": ("finsim.cli.evaluate", "evaluate the forward models beside the paper's numbers"),
    "export": ("finsim.cli.export", "export a forward model (onnx)"),
    "synthetic": ("finsim.cli.synthetic", "inverse-model benchmark on the paper's synthetic thrust requests"),
    "closed-loop": ("finsim.cli.closed_loop", "PID position control over 100 random targets in MuJoCo"),
    "reproduce": ("finsim.cli.reproduce", "the main job: tank, forward models, synthetic and closed-loop results"),
    "render": ("finsim.cli.render", "render a closed-loop run to MP4 offscreen"),
    "sweep": ("finsim.cli.sweep", "controller-gain sweep, locally or on a Ray cluster"),
}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` only where it tells something true and new: not to a help
    text that already states its default, nor for a default of None or False (a flag left
    out, whose meaning the help text gives)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("(default" in text or "default:" in text or action.default in (None, False)
                or action.default is argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    from finsim import __version__

    parser = argparse.ArgumentParser(
        prog="finsim",
        description="Physics-in-the-loop simulator for a two-fin flapping-fin UUV.",
    )
    parser.add_argument("--version", action="version", version=f"finsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = build_parser()
    if argv and argv[0] == "--version":
        top.parse_args(argv[:1])  # prints "finsim <version>" and exits 0
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            top.print_usage(sys.stderr)
            print(f"finsim: unknown command {argv[0]!r}; choose from {', '.join(COMMANDS)}",
                  file=sys.stderr)
            return 2
        top.print_help()
        return 0
    name = argv[0]
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"finsim {name}", description=help_text,
                                     formatter_class=HelpFormatter)
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        print(f"finsim {name}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError) as exc:  # user errors: a message, not a traceback
        print(f"finsim {name}: error: {exc}", file=sys.stderr)
        return 2
    except ArithmeticError as exc:  # a diverged simulation (point mass), an overflow: settings, not a bug
        print(f"finsim {name}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"finsim {name}: error: out of memory; ask for less work (targets, cycles, frames)",
              file=sys.stderr)
        return 2
    except OSError as exc:  # a path the user named: a file where a folder was meant, read-only, full
        print(f"finsim {name}: error: {describe_os_error(exc)}", file=sys.stderr)
        return 2


def describe_os_error(exc: OSError) -> str:
    """``"<path>: <reason>"`` of an OSError (both paths of a rename), else its text."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    paths = [p for p in (exc.filename, exc.filename2) if p is not None]
    if not paths:
        return str(exc) or type(exc).__name__
    return f"{' -> '.join(repr(str(p)) for p in paths)}: {reason}"
