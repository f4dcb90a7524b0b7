"""``finsim train lstm|dnn``: fit a forward model to tank data and write its checkpoint.

Step of the data flow: tank data -> **training** -> surrogate checkpoint.

Defaults follow the paper (Forward Model Performance): LSTM 150 epochs, DNN 500
epochs, z-scored inputs. Where the paper is silent (see ``docs/surrogate.md``):

* Adam, learning rate ``3e-3`` with a cosine decay to 1 % of it over the run, mini
  batches of 16, PyTorch's default initialisation; all from one ``seed`` (weights
  and shuffling), run inside ``torch.random.fork_rng`` so the global RNG is untouched.
* LSTM loss: mean squared error of the z-scored thrust history plus
  ``mean_weight`` (default 10) times that of its cycle mean, because the searchers use
  the mean; DNN loss: mean squared error of the z-scored mean thrust.
* The holdout variant (``--holdout``) trains without the paper's holdout gaits
  (ff = 1.25 Hz, offset 0, stroke or pitch amplitude 25 deg).

``--config FILE.toml`` supplies defaults for the flags (keys as the flags, ``_`` for
``-``; :mod:`finsim.cli.config`); a flag given on the command line wins.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Final

import numpy as np
import torch
from tqdm import tqdm

from finsim.checks import check_int, check_number_fields, is_number
from finsim.surrogate import checkpoint as ckpt_mod
from finsim.surrogate import data as data_mod
from finsim.surrogate.models import DNNThrust, LSTMThrust
from finsim.threads import torch_threads

DEFAULT_EPOCHS = {"lstm": 150, "dnn": 500}  # paper


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Training settings (stored in the checkpoint's ``training`` dict)."""

    kind: str  # "lstm" or "dnn"
    epochs: int  # passes over the training set
    seed: int = 0  # seeds the initial weights and the shuffling
    lr: float = 3e-3  # Adam learning rate at the start (cosine decay to lr_final_fraction * lr)
    lr_final_fraction: float = 0.01  # final learning rate / initial learning rate
    batch_size: int = 16  # samples per Adam step
    mean_weight: float = 10.0  # LSTM: weight of the cycle-mean error in the loss
    inputs: str = "tank"  # LSTM input histories: "tank" (measured, per cycle) or "motor" (model)
    holdout: bool = False  # leave out the paper's holdout gaits
    threads: int = 1  # torch CPU threads while training (2 threads on 2 shared cores ran 30x slower)

    def __post_init__(self):
        if self.kind not in DEFAULT_EPOCHS:
            raise ValueError(f"TrainConfig.kind = {self.kind!r}: must be one of {tuple(DEFAULT_EPOCHS)}")
        for name in ("epochs", "batch_size", "threads"):
            check_int(getattr(self, name), f"TrainConfig.{name}", 1, allow_numpy=True)
        check_number_fields(self, positive=True, names=("lr",))
        if not (is_number(self.lr_final_fraction) and 0 < self.lr_final_fraction <= 1):
            raise ValueError(f"TrainConfig.lr_final_fraction = {self.lr_final_fraction!r}: must be in (0, 1]")
        check_number_fields(self, names=("mean_weight",))
        if self.inputs not in data_mod.INPUT_SOURCES:
            raise ValueError(f"TrainConfig.inputs = {self.inputs!r}: must be one of {data_mod.INPUT_SOURCES}")


class TrainingDivergedError(ValueError):
    """Training ended with a non-finite or diverged model; nothing is saved (names the cause).

    A ``ValueError``: the usual cause is a setting (a huge ``--lr``) or absurd data, and
    the command line reports it, exit 2, leaving the previous checkpoint file as it was.
    """


# The z-scored targets have unit variance, so predicting their mean scores a loss of
# about 1 + mean_weight; a final loss ten times that is a fit that ran away.
DIVERGED_FACTOR: Final = 10.0


def check_converged(losses, ckpt: dict, config: TrainConfig) -> None:
    """Raise :class:`TrainingDivergedError` unless the fit is finite and not diverged."""
    limit = DIVERGED_FACTOR * (1.0 + (config.mean_weight if config.kind == "lstm" else 0.0))
    final = float(losses[-1]) if len(losses) else float("nan")
    if not np.isfinite(final) or final > limit:
        raise TrainingDivergedError(
            f"training {config.kind} diverged: final loss {final:.4g} (z-score units; limit "
            f"{limit:g}, {DIVERGED_FACTOR:g}x the loss of predicting the mean) with lr = "
            f"{config.lr:g}; lower --lr or check the tank data. Nothing was saved.")
    for name, tensor in ckpt["state_dict"].items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise TrainingDivergedError(f"training {config.kind}: weight {name!r} is not finite "
                                        f"(lr = {config.lr:g}); nothing was saved")


def train(tank, config: TrainConfig, description: str = "", progress: bool = True):
    """Train one model on ``tank`` and return ``(checkpoint, loss_per_epoch)``.

    The checkpoint dict is ready for :func:`finsim.surrogate.checkpoint.save`; its
    ``metrics`` hold the mean absolute average-thrust error (N) on the training gaits
    and, for a holdout run, on the held-out gaits, both through the forward model
    (motor-model histories, as the searchers use it).

    Raises:
      TrainingDivergedError: the loss or a weight is not finite, the final loss is above
        :data:`DIVERGED_FACTOR` times that of predicting the mean, or the model predicts
        a non-finite thrust.
    """
    from finsim.surrogate import infer

    data_mod.check_tank(tank)
    gaits = np.asarray(tank.gaits, float)
    held = data_mod.holdout_mask(gaits) if config.holdout else np.zeros(len(gaits), bool)
    train_idx = np.flatnonzero(~held)
    if len(train_idx) == 0:
        raise ValueError("training set is empty: every gait is in the holdout set")
    if config.kind == "lstm":
        x, y = data_mod.lstm_dataset(tank, train_idx, inputs=config.inputs)
    else:
        x, y = data_mod.dnn_dataset(tank, train_idx)
    z = data_mod.ZScore.fit(x, y)
    xt = torch.tensor(z.inputs(x), dtype=torch.float32)
    yt = torch.tensor(z.targets(y), dtype=torch.float32)
    with torch_threads(config.threads), torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        module = LSTMThrust() if config.kind == "lstm" else DNNThrust()
        gen = torch.Generator().manual_seed(config.seed)
        losses = _fit(module, xt, yt, config, gen, progress)
    module.eval()
    ckpt = {
        "format": ckpt_mod.FORMAT, "version": ckpt_mod.VERSION, "kind": config.kind,
        "architecture": module.architecture(),
        "state_dict": {k: v.detach().clone() for k, v in module.state_dict().items()},
        "normalisation": z.to_dict(),
        "data": {"sha256": data_mod.tank_hash(tank), "tank_sha256": data_mod.full_tank_hash(tank) or "",
                 "description": description,
                 "n_gaits": int(len(gaits)), "n_train_gaits": int(len(train_idx)),
                 "train_gaits": "holdout excluded" if config.holdout else "all",
                 "inputs": config.inputs if config.kind == "lstm" else "static kinematics"},
        "training": {k: (v if not isinstance(v, np.generic) else v.item())
                     for k, v in dataclasses.asdict(config).items()},
        "metrics": {"final_loss": float(losses[-1]), "loss_per_epoch": [float(v) for v in losses]},
    }
    check_converged(losses, ckpt, config)
    model = infer.from_checkpoint(ckpt, backend="lean")
    err = np.abs(model.mean_thrust_n(gaits) - data_mod.mean_thrust_n(tank))
    if not np.all(np.isfinite(err)):
        raise TrainingDivergedError(f"training {config.kind}: the trained model predicts non-finite "
                                    f"thrust for {int((~np.isfinite(err)).sum())} gait(s); nothing was saved")
    ckpt["metrics"]["train_mean_abs_error_n"] = float(err[~held].mean())
    if config.holdout:
        ckpt["metrics"]["holdout_mean_abs_error_n"] = float(err[held].mean())
    return ckpt, losses


def _fit(module, x, y, config: TrainConfig, gen: torch.Generator, progress: bool) -> list[float]:
    opt = torch.optim.Adam(module.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=config.epochs, eta_min=config.lr * config.lr_final_fraction)
    n = len(x)
    losses = []
    bar = tqdm(range(config.epochs), desc=f"train {config.kind}", disable=not progress, unit="epoch")
    module.train()
    for _ in bar:
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for start in range(0, n, config.batch_size):
            idx = perm[start:start + config.batch_size]
            pred = module(x[idx])
            loss = torch.mean((pred - y[idx]) ** 2)
            if config.kind == "lstm" and config.mean_weight > 0:
                loss = loss + config.mean_weight * torch.mean((pred.mean(1) - y[idx].mean(1)) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        losses.append(total / n)
        bar.set_postfix(loss=f"{losses[-1]:.4g}")
    return losses


def plot_losses(losses, path, title: str) -> Path:
    """Write the loss-per-epoch curve (log scale) to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.semilogy(np.arange(1, len(losses) + 1), losses)
    ax.set_xlabel("epoch")
    ax.set_ylabel("training loss (z-score units$^2$)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def load_tank(path: str | Path | None, seed: int = 0, progress: bool = False):
    """Tank data from ``path`` or, without one, the default virtual tank data (``seed``;
    generated with a progress bar if ``progress`` when it is not cached yet, about a minute)."""
    from finsim import tank

    if path:
        return tank.load(path), f"tank file {path}"
    return tank.default_data(seed=seed, progress=progress), f"finsim default virtual tank data, seed {seed}"


# Options a --config TOML may set (keys as the flags, ``_`` for ``-``); the flag wins.
