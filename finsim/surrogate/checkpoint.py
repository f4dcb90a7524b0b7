"""Self-describing forward-model checkpoints.

A checkpoint is one ``torch.save`` of a plain dict (tensors, dicts, lists, str, int,
float, bool only), loaded with ``torch.load(path, weights_only=True)`` so no code in
the file runs. Keys:

=================  ==========================================================
key                content
=================  ==========================================================
``format``         ``"finsim.surrogate"``
``version``        format version (int, currently 1)
``kind``           ``"lstm"`` or ``"dnn"``
``architecture``   dict for :func:`finsim.surrogate.models.build`
``state_dict``     the module's weights (float32 tensors)
``normalisation``  ``input_mean``, ``input_std`` (float64 tensors, feature units),
                   ``target_mean``, ``target_std`` (float, N)
``data``           ``sha256`` of the arrays trained on
                   (:func:`finsim.surrogate.data.tank_hash`), ``tank_sha256`` (the
                   tank's own hash), ``description``, ``n_gaits``, ``train_gaits``
                   (``"all"`` or ``"holdout excluded"``), ``inputs``
``training``       the training configuration (epochs, seed, lr, batch size, ...)
``metrics``        e.g. ``mean_abs_error_n`` on the training gaits, final loss
=================  ==========================================================
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path
from typing import Final

import torch

from finsim.checks import input_file
from finsim.surrogate import models

FORMAT: Final = "finsim.surrogate"
VERSION: Final = 1
REQUIRED_KEYS: Final = ("format", "version", "kind", "architecture", "state_dict",
                        "normalisation", "data", "training", "metrics")


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used; the message names the file and the problem."""


class DataMismatchWarning(UserWarning):
    """A model is evaluated on other data than it was trained on."""


def save(path, checkpoint: dict) -> Path:
    """Write ``checkpoint`` (validated first) to ``path``; returns the path.

    Atomic: the bytes go to a temporary file beside ``path``, are fsynced, and replace
    ``path`` in one step, so an interrupted ``finsim train`` never leaves a truncated
    checkpoint where a working one was (the shipped defaults are overwritten in place).
    """
    path = Path(path)
    validate(checkpoint, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(checkpoint, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read(path, kind: str | None = None) -> dict:
    """Load and validate a checkpoint file.

    Args:
      path: the ``.pt`` file.
      kind: expected model kind (``"lstm"``/``"dnn"``) or None for either.

    Raises:
      FileNotFoundError: no such file.
      CheckpointError: unreadable bytes, a missing key, another architecture or
        weights that do not fit the stated architecture.
    """
    path = input_file(path, "checkpoint", "a checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - corrupt bytes fail in many ways (zip, unpickler, storage)

        raise CheckpointError(f"checkpoint {path}: not a readable torch checkpoint "
                              f"({type(exc).__name__}: {exc})") from exc
    validate(ckpt, path, kind)
    return ckpt


def validate(ckpt, path, kind: str | None = None) -> None:
    """Raise :class:`CheckpointError` unless ``ckpt`` is a complete checkpoint dict."""
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"checkpoint {path}: expected a dict, got {type(ckpt).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"checkpoint {path}: missing key(s) {missing}")
    if ckpt["format"] != FORMAT:
        raise CheckpointError(f"checkpoint {path}: format = {ckpt['format']!r}, expected {FORMAT!r}")
    if ckpt["version"] != VERSION:
        raise CheckpointError(f"checkpoint {path}: version = {ckpt['version']!r}, this finsim reads {VERSION}")
    if ckpt["kind"] not in models.KINDS:
        raise CheckpointError(f"checkpoint {path}: kind = {ckpt['kind']!r}, must be one of {models.KINDS}")
    if kind is not None and ckpt["kind"] != kind:
        raise CheckpointError(f"checkpoint {path}: holds a {ckpt['kind']} model, expected {kind}")
    arch = ckpt["architecture"]
    if not isinstance(arch, dict) or arch.get("kind") != ckpt["kind"]:
        raise CheckpointError(f"checkpoint {path}: architecture {arch!r} does not match kind {ckpt['kind']!r}")
    if not isinstance(ckpt["data"], dict) or "sha256" not in ckpt["data"]:
        raise CheckpointError(f"checkpoint {path}: data: missing key 'sha256'")
    try:
        module = _build_quietly(arch)
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path}: architecture {arch!r}: {exc}") from exc
    try:
        module.load_state_dict(ckpt["state_dict"], strict=True)
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint {path}: state_dict does not fit architecture {arch}: "
                              f"{str(exc).splitlines()[0]}") from exc
    for name, tensor in ckpt["state_dict"].items():
        if torch.is_tensor(tensor) and tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            n_bad = int((~torch.isfinite(tensor)).sum())
            raise CheckpointError(f"checkpoint {path}: weight {name!r} has {n_bad} non-finite "
                                  f"value(s) of {tensor.numel()}; the model would predict NaN")
    n_features = arch["n_features"] if ckpt["kind"] == "lstm" else arch["n_inputs"]
    from finsim.surrogate.data import ZScore

    try:
        ZScore.from_dict(ckpt["normalisation"], int(n_features))
    except (ValueError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path}: {exc}") from exc


def _build_quietly(arch: dict) -> torch.nn.Module:
    """Build a module without touching the global torch RNG (its weights get replaced)."""
    with torch.random.fork_rng(devices=[]):
        return models.build(arch)


def module_of(ckpt: dict) -> torch.nn.Module:
    """The module of a validated checkpoint, in eval mode."""
    module = _build_quietly(ckpt["architecture"])
    module.load_state_dict(ckpt["state_dict"], strict=True)
    return module.eval()


def check_data(ckpt: dict, data_sha256: str, path="checkpoint") -> bool:
    """Warn (:class:`DataMismatchWarning`) when ``ckpt`` was trained on other data.

    Returns True when the hashes agree.
    """
    trained = ckpt["data"]["sha256"]
    if trained != data_sha256:
        warnings.warn(f"{path}: trained on data sha256 {trained}, evaluated on data sha256 "
                      f"{data_sha256}; the metrics are not the model's in-sample figures",
                      DataMismatchWarning, stacklevel=2)
        return False
    return True
