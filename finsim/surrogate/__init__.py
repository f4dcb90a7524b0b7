"""Gait-to-thrust forward models (the paper's LSTM and DNN), trained on tank data.

Step of the data flow: gait -> motor histories -> **surrogate** -> thrust.

* :func:`load_default` -> the shipped LSTM forward model
  (``finsim/checkpoints/lstm_default.pt``); :func:`load_default_dnn` the DNN.
* :func:`load` -> a forward model from any checkpoint file.
* :func:`resolve_forward_model` -> the forward model a name in a flag or a config
  file means (``lstm``, ``dnn``, ``analytic``, ``module:factory`` or a checkpoint path).
* Training ``finsim train lstm|dnn`` (:mod:`.train`), evaluation ``finsim evaluate``
  (:mod:`.evaluate`), ONNX export ``finsim export onnx`` (:mod:`.export`).

The returned objects follow :mod:`finsim.forward`: ``mean_thrust_n(gaits) -> (n,)``
and ``thrust_history_n(gaits) -> (n, 50)``, gaits ``(n, 4)`` in
``finsim.gait.COLUMNS`` order, either half of gait space.
"""

from __future__ import annotations

from pathlib import Path

from finsim.paths import CHECKPOINT_DIR
from finsim.surrogate.checkpoint import CheckpointError, DataMismatchWarning, check_data, read
from finsim.surrogate.infer import DNNForwardModel, LSTMForwardModel, from_checkpoint

DEFAULT_LSTM = CHECKPOINT_DIR / "lstm_default.pt"
DEFAULT_DNN = CHECKPOINT_DIR / "dnn_default.pt"
HOLDOUT_LSTM = CHECKPOINT_DIR / "lstm_holdout.pt"
HOLDOUT_DNN = CHECKPOINT_DIR / "dnn_holdout.pt"

__all__ = ["CheckpointError", "DataMismatchWarning", "DNNForwardModel", "LSTMForwardModel",
           "load", "load_default", "load_default_dnn", "resolve_forward_model", "DEFAULT_LSTM",
           "DEFAULT_DNN", "HOLDOUT_LSTM"]

# Names resolve_forward_model takes besides "module:factory" and a checkpoint path.
FORWARD_MODEL_NAMES = ("lstm", "default", "dnn", "analytic")


def load(path, kind: str | None = None, backend: str = "auto", data_sha256: str | None = None,
         warm_up: bool = True):
    """Forward model from a checkpoint file.

    Args:
      path: ``.pt`` checkpoint (see :mod:`finsim.surrogate.checkpoint`).
      kind: ``"lstm"``, ``"dnn"`` or None (either).
      backend: LSTM backend (``finsim.surrogate.infer.BACKENDS``).
      data_sha256: if given, warn (:class:`DataMismatchWarning`, both hashes named)
        when the checkpoint was trained on other data.
      warm_up: build the LSTM's lazily built parts now (ONNX export and sessions,
        kernel buffers; ``LSTMForwardModel.warm_up``), so the first call is as fast
        as the rest (issue 13: the first closed-loop cycle stalled 1-2 s on the export).

    Raises:
      FileNotFoundError, CheckpointError: see :func:`finsim.surrogate.checkpoint.read`.
    """
    ckpt = read(Path(path), kind=kind)
    if data_sha256 is not None:
        check_data(ckpt, data_sha256, path)
    model = from_checkpoint(ckpt, backend=backend)
    if warm_up and callable(getattr(model, "warm_up", None)):
        model.warm_up()
    return model


def load_default(backend: str = "auto") -> LSTMForwardModel:
    """The shipped default LSTM forward model (trained on the default tank data, seed 0)."""
    return load(DEFAULT_LSTM, kind="lstm", backend=backend)


def load_default_dnn() -> DNNForwardModel:
    """The shipped default DNN forward model."""
    return load(DEFAULT_DNN, kind="dnn")


def resolve_forward_model(spec: str, name: str = "forward model"):
    """The forward model ``spec`` names, as given in a flag or a config file.

    Args:
      spec: ``"lstm"`` or ``"default"`` (the shipped LSTM, :func:`load_default`),
        ``"dnn"`` (:func:`load_default_dnn`), ``"analytic"`` (the toy surface of
        :mod:`finsim.controllers.inverse.analytic`, for quick screening and tests),
        ``"module:factory"`` (a callable returning a forward model) or the path of a
        checkpoint file (:func:`load`).
      name: how the caller spells the setting (``"--model"``, ``"[run] forward_model"``),
        for the error message.

    Raises:
      ValueError: ``spec`` is none of these; the message names ``name``, the value and
        what is allowed.
    """
    if not isinstance(spec, str):
        raise ValueError(f"{name} = {spec!r}: must be a string")
    if spec in ("lstm", "default"):
        return load_default()
    if spec == "dnn":
        return load_default_dnn()
    if spec == "analytic":
        from finsim.controllers.inverse.analytic import AnalyticThrustModel

        return AnalyticThrustModel()
    if spec.count(":") == 1 and not Path(spec).is_file():
        import importlib

        module_name, _, attr = spec.partition(":")
        try:
            factory = getattr(importlib.import_module(module_name), attr, None)
        except ImportError as exc:
            raise ValueError(f"{name} = {spec!r}: cannot import {module_name!r}: {exc}") from None
        if not callable(factory):
            raise ValueError(f"{name} = {spec!r}: {module_name} has no function {attr!r}")
        return factory()
    if Path(spec).is_file():
        return load(spec)
    raise ValueError(f"{name} = {spec!r}: must be one of {list(FORWARD_MODEL_NAMES)}, "
                     "'module:factory' or an existing checkpoint file")
