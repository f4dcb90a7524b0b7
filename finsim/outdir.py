"""The one result-folder policy of every command that writes results, and its lock.

Not a step of the data flow: the place where a command's outputs land. Every ``finsim``
subcommand that writes results claims its output before any long work starts:

* :func:`claim_output_dir` for a folder of results (``closed-loop``, ``synthetic``,
  ``sweep``, ``reproduce``): the folder must be
  new, empty, or hold results of an earlier finsim run of the same kind that the
  caller agrees to replace (``overwrite``) or continue (``resume``). A folder with
  files finsim did not write is refused even with ``overwrite``, so ``--out .`` never
  empties a working folder.
* :func:`claim_output_file` for a single output file (``tank``, ``train``, ``export``,
  ``render``): the file is replaced atomically by its writer, so an existing file is
  allowed; the claim checks that the path is not a folder and that its folder can be
  written, before the work starts.

Both hold a lock for as long as the ``with`` block runs: ``fcntl.flock`` on a lock file
(``.finsim.lock`` in the folder, ``.<file>.lock`` beside a file). The kernel drops the
lock when its holder dies, ``kill -9`` included, so a crash never leaves a folder
locked; a second run on the same output fails at once with :class:`OutputInUseError`
naming the holder's pid. Library functions (``run_grid``, ``run_synthetic``,
``run_sweep``) do not claim anything: a parent run that holds the claim on ``OUT``
writes into its sub-folders (``OUT/closed_loop``) by calling them directly.

A claimed folder gets a marker ``.finsim-run.json`` (the command that wrote it, its
pid, the start time, UTC); the marker is what tells "results of an earlier finsim run"
from "a user's folder".
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Final

LOCK_NAME: Final = ".finsim.lock"  # lock file inside a claimed folder
MARKER_NAME: Final = ".finsim-run.json"  # which command wrote a folder's results


class OutputDirError(ValueError):
    """An output path that a run may not use: names the path, the reason and the way out."""


class OutputInUseError(OutputDirError):
    """Another live run holds the lock on the output (names its pid and the lock file)."""


def _check_path(path, what: str) -> Path:
    if path is None or str(path).strip() == "":
        raise OutputDirError("the output path is empty; give a folder or file name")
    return Path(path)


@contextlib.contextmanager
def _lock(lock_path: Path, target: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``lock_path`` (created if missing)."""
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputDirError(f"cannot write in {str(lock_path.parent)!r}: "
                             f"{exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise OutputInUseError(
                f"{str(target)!r} is in use by another finsim run (pid {holder}, lock "
                f"file {str(lock_path)!r}); wait for it to finish or choose another output"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                os.unlink(lock_path)
    finally:
        os.close(fd)


def read_marker(folder: str | os.PathLike) -> dict | None:
    """The marker of a claimed folder (``{"command", "pid", "started_utc"}``), or None."""
    try:
        text = (Path(folder) / MARKER_NAME).read_text(encoding="utf-8")
        marker = json.loads(text)
    except (OSError, ValueError):
        return None
    return marker if isinstance(marker, dict) else None


def _entries(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.name not in (LOCK_NAME, MARKER_NAME))


def _check_earlier(folder: Path, entries: list[Path], marker: dict | None, overwrite: bool,
                   resume: bool, what: str) -> None:
    """The policy for a folder that is not empty (see :func:`claim_output_dir`)."""
    if resume:
        # resume never deletes; the command checks its own files. A folder without a
        # marker (a sweep made before finsim wrote markers) may be resumed too.
        earlier = what if marker is None else marker.get("command", "?")
        if earlier != what:
            raise OutputDirError(f"--resume: {str(folder)!r} holds results of {earlier!r}, "
                                 f"not of {what!r}")
        return
    if marker is None:
        raise OutputDirError(
            f"output folder {str(folder)!r} holds files finsim did not write "
            f"({', '.join(p.name for p in entries[:3])}{', ...' if len(entries) > 3 else ''}; "
            f"finsim marks its result folders with {MARKER_NAME}, which older versions did "
            "not write); remove them or choose a new or empty folder")
    if not overwrite:
        raise OutputDirError(
            f"output folder {str(folder)!r} holds the results of an earlier run "
            f"({marker.get('command', '?')}, started {marker.get('started_utc', '?')}); pass "
            "--overwrite to replace them" + (" or --resume to continue it" if what == "finsim sweep" else "")
            + ", or choose another --out")
    for p in entries:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _writable_folder(folder: Path, label: str) -> None:
    """Make ``folder`` (parents too) and check it is writable; ``OutputDirError`` naming ``label``."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputDirError(f"cannot create {label}: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputDirError(f"{label} is not writable")


@contextlib.contextmanager
def claim_output_dir(path: str | os.PathLike, overwrite: bool = False, resume: bool = False,
                     what: str = "results") -> Iterator[Path]:
    """Claim the results folder ``path`` for one run of ``what``; a context manager.

    Args:
      path: the folder (created with its parents if missing).
      overwrite: replace the results of an earlier finsim run in the folder: its files
        and sub-folders are deleted before the run starts.
      resume: continue an earlier run of the same ``what`` in the folder (its files stay;
        a folder without a marker, written before finsim had them, is accepted too).
      what: the command, e.g. ``"finsim closed-loop"``; names the run in messages and in
        the marker, and ``resume`` accepts only a folder this same ``what`` wrote.

    Yields the folder as a :class:`~pathlib.Path`, locked until the block ends.

    Raises:
      OutputDirError: the path is empty or a file, the folder cannot be created or
        written, it holds another run's results (without ``overwrite``/``resume``), or
        it holds files finsim did not write. Every message names the path and the way out.
      OutputInUseError: another live run holds the folder's lock.
    """
    folder = _check_path(path, what)
    if overwrite and resume:
        raise OutputDirError("--overwrite and --resume exclude each other")
    if folder.exists() and not folder.is_dir():
        raise OutputDirError(f"output folder {str(folder)!r} is a file, not a folder")
    _writable_folder(folder, f"output folder {str(folder)!r}")
    with _lock(folder / LOCK_NAME, folder, what):
        entries = _entries(folder)
        marker = read_marker(folder)
        if entries:
            _check_earlier(folder, entries, marker, overwrite, resume, what)
        if marker is None or not resume:
            started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            (folder / MARKER_NAME).write_text(
                json.dumps({"command": what, "pid": os.getpid(), "started_utc": started}) + "\n",
                encoding="utf-8")
        yield folder


@contextlib.contextmanager
def claim_output_file(path: str | os.PathLike, what: str = "output") -> Iterator[Path]:
    """Claim the single output file ``path`` for one run of ``what``; a context manager.

    The file may exist (its writer replaces it atomically, so a failed run leaves the
    old file); its folder is created if missing. Yields the path, locked (``.<file>.lock``)
    until the block ends.

    Raises:
      OutputDirError: the path is empty or a folder, or its folder cannot be created
        or written (names the path and the reason).
      OutputInUseError: another live run is writing the same file.
    """
    file = _check_path(path, what)
    if file.is_dir():
        raise OutputDirError(f"output file {str(file)!r} is a folder; give a file name")
    parent = file.parent
    if parent.exists() and not parent.is_dir():
        raise OutputDirError(f"{str(parent)!r} (the folder of {str(file)!r}) is a file")
    _writable_folder(parent, f"folder {str(parent)!r} of {str(file)!r}")
    with _lock(file.with_name(f".{file.name}.lock"), file, what):
        yield file
