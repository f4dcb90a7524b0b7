"""The two gait-to-thrust networks of the paper (Lee et al., Forward Model section).

Step of the data flow: motor histories -> **surrogate** -> thrust.

* :class:`LSTMThrust`: one LSTM layer of 100 hidden units over the 50 samples of a
  flapping cycle. Per-step input (6 features, z-scored): the 4 static kinematics
  (constant over the cycle) and the stroke and pitch angles at that sample; a linear
  head maps each hidden state to the (z-scored) thrust at that sample.
* :class:`DNNThrust`: 3 dense layers of 100 ReLU units, the 4 z-scored static
  kinematics -> the (z-scored) cycle-mean thrust.

Both work in z-score units; :mod:`finsim.surrogate.data` holds the statistics and
:mod:`finsim.surrogate.infer` turns outputs back into newtons. The architecture dict
(:func:`architecture`) is what a checkpoint stores so that it can rebuild the module
without the training code.

Choices where the paper is silent (documented in ``docs/surrogate.md``):
  * the paper gives layer sizes but no activation for the DNN: ReLU;
  * the targets are z-scored too (training-set mean and standard deviation), so one
    learning rate suits both models; the inverse transform is exact.
"""

from __future__ import annotations

from typing import Final

import torch
from torch import nn

N_STATIC: Final = 4  # static kinematics (finsim.gait.COLUMNS)
N_ANGLES: Final = 2  # stroke_deg, pitch_deg
N_LSTM_FEATURES: Final = N_STATIC + N_ANGLES
LSTM_HIDDEN: Final = 100  # paper: 100 hidden units
DNN_HIDDEN: Final = (100, 100, 100)  # paper: 3 layers x 100

KINDS: Final = ("lstm", "dnn")


class LSTMThrust(nn.Module):
    """LSTM thrust-history model: ``(batch, steps, 6)`` z-scored -> ``(batch, steps)``."""

    def __init__(self, n_features: int = N_LSTM_FEATURES, hidden_size: int = LSTM_HIDDEN):
        super().__init__()
        if n_features != N_LSTM_FEATURES:
            raise ValueError(f"n_features = {n_features}: the LSTM takes {N_LSTM_FEATURES} "
                             "per-step features (4 static kinematics, stroke, pitch)")
        if hidden_size < 1:
            raise ValueError(f"hidden_size = {hidden_size}: must be >= 1")
        self.n_features = n_features
        self.hidden_size = hidden_size
        self.lstm = nn.LSTM(n_features, hidden_size, num_layers=1, batch_first=True)
        self.head = nn.Linear(hidden_size, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.lstm(x)  # (batch, steps, hidden)
        return self.head(h).squeeze(-1)  # (batch, steps)

    def architecture(self) -> dict:
        return {"kind": "lstm", "n_features": self.n_features, "hidden_size": self.hidden_size}


class DNNThrust(nn.Module):
    """Dense mean-thrust model: ``(batch, 4)`` z-scored -> ``(batch,)``."""

    def __init__(self, n_inputs: int = N_STATIC, hidden_sizes=DNN_HIDDEN):
        super().__init__()
        hidden_sizes = tuple(int(h) for h in hidden_sizes)
        if n_inputs != N_STATIC:
            raise ValueError(f"n_inputs = {n_inputs}: the DNN takes the {N_STATIC} static kinematics")
        if not hidden_sizes or min(hidden_sizes) < 1:
            raise ValueError(f"hidden_sizes = {hidden_sizes}: need at least one layer, each >= 1 unit")
        self.n_inputs = n_inputs
        self.hidden_sizes = hidden_sizes
        layers: list[nn.Module] = []
        width = n_inputs
        for h in hidden_sizes:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)  # (batch,)

    def architecture(self) -> dict:
        return {"kind": "dnn", "n_inputs": self.n_inputs, "hidden_sizes": list(self.hidden_sizes)}


def build(arch: dict) -> nn.Module:
    """Rebuild a module from its architecture dict (as stored in a checkpoint).

    Raises:
      ValueError: unknown ``kind`` or a bad size (the message names the field).
    """
    kind = arch.get("kind")
    if kind == "lstm":
        return LSTMThrust(int(arch["n_features"]), int(arch["hidden_size"]))
    if kind == "dnn":
        return DNNThrust(int(arch["n_inputs"]), arch["hidden_sizes"])
    raise ValueError(f"architecture kind = {kind!r}: must be one of {KINDS}")
