"""``--config`` defaults for a subcommand's own flags: TOML first, command line wins.

Part of the CLI shell; built on :mod:`finsim.checks`, used by
``finsim tank``, ``train``, ``evaluate``, ``export`` and ``synthetic``, whose config file
is one flat TOML table with a key per flag (the flag's name without ``--`` and with
``_`` for ``-``)::

    # finsim train lstm --config train.toml
    epochs = 200
    lr = 1e-3
    mean_weight = 5.0
    out = "results/lstm_lr1e-3.pt"

Precedence, per option: the flag on the command line, else the config file's key, else
the built-in default. Relative paths in the file are taken from the current folder, as
on the command line. An unknown key or a value of the wrong type or range is a
``ValueError`` naming the file, the key, the value and what is allowed.

How it works: :func:`add_config_defaults` makes the named options' argparse default
``SUPPRESS``, so an option is in the parsed namespace only when it was given, and writes
the built-in default into the option's help. :func:`resolve` then merges the three
sources into a complete :class:`argparse.Namespace`.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from finsim import checks

# (table, key, source) -> the validated value
Getter = Callable[[Mapping[str, Any], str, Any], Any]


# ------------------------------------------------------------------------ validators
def number(minimum: float | None = None, maximum: float | None = None,
           exclusive_minimum: bool = False) -> Getter:
    """A finite number within ``[minimum, maximum]`` (``> minimum`` if exclusive)."""
    return lambda t, k, src: checks.get_number(t, k, "", source=src, minimum=minimum,
                                                maximum=maximum, exclusive_minimum=exclusive_minimum)


def integer(minimum: int | None = None, maximum: int | None = None) -> Getter:
    """An integer within ``[minimum, maximum]``."""
    return lambda t, k, src: checks.get_int(t, k, "", source=src, minimum=minimum, maximum=maximum)


def string(choices=None) -> Getter:
    """A string, one of ``choices`` when given."""
    return lambda t, k, src: checks.get_str(t, k, "", source=src, choices=choices)


def path() -> Getter:
    """A non-empty string, returned as :class:`pathlib.Path`."""
    def get(t, k, src):
        value = checks.get_str(t, k, "", source=src)
        if not value:
            raise ValueError(f"{_where(src)}: {k} = {value!r}: must be a non-empty path")
        return Path(value)
    return get


def boolean() -> Getter:
    """``true`` or ``false``."""
    def get(t, k, src):
        value = t[k]
        if not isinstance(value, bool):
            raise ValueError(f"{_where(src)}: {k} = {value!r}: must be true or false")
        return value
    return get


def comma_list(item: Callable[[Any], Any] = str, what: str = "strings") -> Getter:
    """A TOML list (or a comma-separated string, as on the command line), returned as the
    comma-separated string the flag takes; each entry must pass ``item`` (e.g. ``float``)."""
    def get(t, k, src):
        value = t[k]
        items = value if isinstance(value, list) else str(value).split(",") if isinstance(value, str) else None
        if not items or isinstance(value, bool):
            raise ValueError(f"{_where(src)}: {k} = {value!r}: must be a non-empty list of {what}")
        out = []
        for v in items:
            if isinstance(v, bool) or isinstance(v, (list, dict)):
                raise ValueError(f"{_where(src)}: {k} = {value!r}: entry {v!r} is not one of {what}")
            try:
                item(v.strip() if isinstance(v, str) else v)
            except (TypeError, ValueError):
                raise ValueError(f"{_where(src)}: {k} = {value!r}: entry {v!r} is not one of {what}") from None
            out.append(str(v).strip())
        return ",".join(out)
    return get


def _where(source) -> str:
    return repr(str(source)) if source is not None else "config"


# ---------------------------------------------------------------------- the merge
def add_config_defaults(parser: argparse.ArgumentParser, defaults: Mapping[str, Any]) -> None:
    """Let ``--config`` supply the options named in ``defaults`` (``dest -> built-in default``).

    Each such option is left out of the parsed namespace unless given on the command
    line, and its help gets ``(default: X)`` (unless ``X`` is None or the option is an
    on/off flag). Call after the options have been added.
    """
    found = set()
    for action in parser._actions:
        if action.dest not in defaults or not action.option_strings:
            continue
        found.add(action.dest)
        action.default = argparse.SUPPRESS
        d = defaults[action.dest]
        if d is not None and action.nargs != 0:
            action.help = f"{action.help} (default: {d})"
    missing = sorted(set(defaults) - found)
    if missing:
        raise ValueError(f"add_config_defaults: no option for {missing}")


def resolve(args: argparse.Namespace, defaults: Mapping[str, Any],
            getters: Mapping[str, Getter], seeds: tuple[str, ...] = ()) -> argparse.Namespace:
    """A complete namespace: ``args``' flags, else ``args.config``'s keys, else ``defaults``.

    ``getters`` names the keys allowed in the file and validates each (see
    :func:`number`, :func:`integer`, ...). Works on a namespace from a parser without
    :func:`add_config_defaults` too (every option then counts as given). Each option
    named in ``seeds`` must end up an integer >= 0 (``checks.check_seed``).

    Raises:
      FileNotFoundError: the config file does not exist.
      ValueError: the file is not TOML, has an unknown key or a bad value.
    """
    values = dict(defaults)
    source: str | os.PathLike | None = getattr(args, "config", None)
    if source is not None:
        table = checks.load_toml(source)
        checks.check_keys(table, getters, "", source)
        for key in table:
            values[key] = getters[key](table, key, source)
    values.update(vars(args))  # what the command line gave
    for name in seeds:
        checks.check_seed(values[name], "--" + name.replace("_", "-"))
    return argparse.Namespace(**values)
