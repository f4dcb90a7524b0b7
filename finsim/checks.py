"""The one validation vocabulary of finsim: config dataclasses and TOML tables.

Not a step of the data flow; every configuration checks its inputs with these, so an
error always reads ``<where>: <key> = <value>: must be <what is allowed>``:

* :func:`check_number_fields` for the numeric fields of a frozen config dataclass;
* :func:`check_int`, :func:`is_number` for single values;
* :func:`load_toml` reads a TOML config with errors that name the file (and the
  line, for a syntax error) instead of a ``tomllib`` traceback;
* :func:`check_keys`, :func:`get_table`, :func:`get_number`, :func:`get_int`,
  :func:`get_str`, :func:`get_list` validate one table of a config, each error naming
  the file, the table, the key, the value found and what is allowed;
* :func:`check_seed` for a seed given on the command line or in a file.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

_MISSING = object()


def is_number(v) -> bool:
    """A real number that is not a bool (numpy scalars included)."""
    import numpy as np

    return isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)


def check_int(v, name: str, minimum: int, allow_numpy: bool = False) -> None:
    """``v`` is an ``int`` (not a bool; a numpy integer too with ``allow_numpy``)
    ``>= minimum``, else ``ValueError`` naming ``name``."""
    import numpy as np

    kinds = (int, np.integer) if allow_numpy else int
    if isinstance(v, bool) or not isinstance(v, kinds) or v < minimum:
        raise ValueError(f"{name} = {v!r}: must be an integer >= {minimum}")


def check_number_fields(obj, positive: bool = False, names=None) -> None:
    """Every (or each named) field of dataclass ``obj`` is a finite number, ``>= 0``.

    With ``positive=True`` the fields must be ``> 0``.

    Raises:
      ValueError: ``"<Class>.<field> = <value>: must be a finite number >= 0"`` (or
        ``> 0``) for the first field that is not.
    """
    bound = "> 0" if positive else ">= 0"
    for name in names or [f.name for f in dataclasses.fields(obj)]:
        v = getattr(obj, name)
        ok = is_number(v) and math.isfinite(v) and (v > 0 if positive else v >= 0)
        if not ok:
            raise ValueError(f"{type(obj).__name__}.{name} = {v!r}: must be a finite number {bound}")


MAX_SEED = 2**32 - 1  # largest seed: every seed is stored and hashed as a 64-bit integer


def check_seed(seed: int, name: str = "--seed") -> int:
    """Return ``seed`` if it is an integer in ``0..MAX_SEED``, else raise ``ValueError`` naming ``name``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{name} = {seed!r}: must be an integer >= 0")
    if seed > MAX_SEED:
        raise ValueError(f"{name} = {seed!r}: must be an integer >= 0 and <= {MAX_SEED} (2**32 - 1)")
    return seed


# -------------------------------------------------------------------------- config
def input_file(path, what: str, expected: str) -> Path:
    """``path`` as a ``Path`` to an existing regular file that a loader will read.

    Raises:
      IsADirectoryError: a folder (``"<what> '<path>' is a folder, not <expected>"``).
      FileNotFoundError: nothing there, or something that is not a regular file.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{what} {str(path)!r} is a folder, not {expected}")
    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist"
                                + (" as a regular file" if path.exists() else ""))
    return path


def load_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file into a dict.

    Raises:
      FileNotFoundError: the file does not exist (message names it).
      ValueError: the file is not valid TOML (message names the file and the
        parser's line and column) or not UTF-8.
    """
    path = input_file(path, "config file", "a TOML file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"config file {str(path)!r} is not UTF-8 text: {exc}") from None


def _where(source: str | os.PathLike | None, table: str) -> str:
    src = f"{str(source)!r} " if source is not None else ""
    return f"{src}[{table}]" if table else (src.strip() or "config")


def check_keys(table: Mapping[str, Any], allowed: Iterable[str], table_name: str,
               source: str | os.PathLike | None = None) -> None:
    """Raise ``ValueError`` if ``table`` has a key not in ``allowed`` (catches typos)."""
    allowed = list(allowed)
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"{_where(source, table_name)}: unknown key(s) {unknown}; "
                         f"allowed: {sorted(allowed)}")


def get_table(config: Mapping[str, Any], name: str, source=None,
              required: bool = False) -> dict[str, Any]:
    """The sub-table ``config[name]`` (``{}`` when absent and not ``required``)."""
    if name not in config:
        if required:
            raise ValueError(f"{_where(source, '')}: missing table [{name}]")
        return {}
    value = config[name]
    if not isinstance(value, Mapping):
        raise ValueError(f"{_where(source, '')}: {name} must be a table [{name}], "
                         f"got {type(value).__name__} {value!r}")
    return dict(value)


def _default(default: Any, key: str, table_name: str, source) -> Any:
    """``default`` for a key the table lacks; ``ValueError`` if the key is required."""
    if default is _MISSING:
        raise ValueError(f"{_where(source, table_name)}: missing key {key!r}")
    return default


def get_number(table: Mapping[str, Any], key: str, table_name: str, default: Any = _MISSING,
               source=None, minimum: float | None = None, maximum: float | None = None,
               exclusive_minimum: bool = False) -> float:
    """A finite number ``table[key]`` within ``[minimum, maximum]``, as float.

    Raises ``ValueError`` naming the file, table, key, the value and the allowed range.
    """
    if key not in table:
        return _default(default, key, table_name, source)
    value = table[key]
    where = f"{_where(source, table_name)}: {key} = {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: must be a finite number")
    _check_range(float(value), where, minimum, maximum, exclusive_minimum)
    return float(value)


def get_int(table: Mapping[str, Any], key: str, table_name: str, default: Any = _MISSING,
            source=None, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer ``table[key]`` within ``[minimum, maximum]``."""
    if key not in table:
        return _default(default, key, table_name, source)
    value = table[key]
    where = f"{_where(source, table_name)}: {key} = {value!r}"
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{where}: must be an integer")
    _check_range(value, where, minimum, maximum, False)
    return int(value)


def get_str(table: Mapping[str, Any], key: str, table_name: str, default: Any = _MISSING,
            source=None, choices: Sequence[str] | None = None) -> str:
    """A string ``table[key]``, one of ``choices`` when given."""
    if key not in table:
        return _default(default, key, table_name, source)
    value = table[key]
    where = f"{_where(source, table_name)}: {key} = {value!r}"
    if not isinstance(value, str):
        raise ValueError(f"{where}: must be a string")
    if choices is not None and value not in choices:
        raise ValueError(f"{where}: must be one of {list(choices)}")
    return value


def get_list(table: Mapping[str, Any], key: str, table_name: str, default: Any = _MISSING,
             source=None, min_len: int = 1) -> list[Any]:
    """A list ``table[key]`` with at least ``min_len`` entries (a scalar becomes ``[x]``)."""
    if key not in table:
        return list(_default(default, key, table_name, source))
    value = table[key]
    if not isinstance(value, list):
        value = [value]
    if len(value) < min_len:
        raise ValueError(f"{_where(source, table_name)}: {key} = {value!r}: needs at least "
                         f"{min_len} entr{'y' if min_len == 1 else 'ies'}")
    return list(value)


def _check_range(value: float, where: str, minimum, maximum, exclusive_minimum: bool) -> None:
    if minimum is not None:
        if exclusive_minimum and not value > minimum:
            raise ValueError(f"{where}: must be > {minimum}")
        if not exclusive_minimum and not value >= minimum:
            raise ValueError(f"{where}: must be >= {minimum}")
    if maximum is not None and not value <= maximum:
        raise ValueError(f"{where}: must be <= {maximum}")
