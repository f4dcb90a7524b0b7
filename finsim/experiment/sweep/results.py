"""The sweep's results file, ``results.jsonl``: one JSON row per finished run.

Part of the gain sweep (:mod:`finsim.experiment.sweep`). Rows are appended, flushed and
fsynced by the driver process only; a truncated last line (a kill mid-write) is cut
off on resume.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

class SweepFileError(ValueError):
    """A results file that cannot be read back (names the file and line)."""


def read_results(path: str | os.PathLike, repair: bool = False) -> list[dict[str, Any]]:
    """Rows of a results file (``[]`` if it does not exist).

    A last line without its newline is a write cut short by a kill: it is ignored and,
    with ``repair``, cut off the file so that appending starts on a clean line.

    Raises:
      SweepFileError: a complete line that is not a JSON object with an ``id``
        (names the file and the line number).
    """
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1  # everything after the last newline is a partial write
    if end < len(data) and repair:
        with path.open("r+b") as fh:
            fh.truncate(end)
            fh.flush()
            os.fsync(fh.fileno())
    rows = []
    for lineno, line in enumerate(data[:end].splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SweepFileError(f"results file {str(path)!r}, line {lineno}: not valid "
                                 f"JSON ({exc}); delete the line to run that point again") \
                from None
        if not isinstance(row, dict) or not isinstance(row.get("id"), str):
            raise SweepFileError(f"results file {str(path)!r}, line {lineno}: field 'id' "
                                 "is missing or not a string")
        rows.append(row)
    return rows


class ResultsWriter:
    """Appends rows to the results file, one line each, flushed and fsynced."""

    def __init__(self, path: Path):
        self.path = path
        self._fh = path.open("a", encoding="utf-8")

    def write(self, row: Mapping[str, Any]) -> None:
        self._fh.write(json.dumps(row, sort_keys=True, allow_nan=False) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
