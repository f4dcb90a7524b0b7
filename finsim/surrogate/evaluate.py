"""``finsim evaluate``: the forward models beside the paper's numbers.

Step of the data flow: tank data + surrogate checkpoints -> **accuracy table**.

Metric (paper, Forward Model Performance): the *mean average-thrust error*, the mean
over gaits of ``|predicted mean thrust - measured mean thrust|`` in N, the measured
mean being over all cycles and samples of the gait. Predictions go through the
forward-model classes, i.e. with motor-model input histories, as the searchers use
them.

Rows:
  * LSTM and DNN trained and evaluated on all 864 gaits (shipped defaults), over all
    gaits and over the physically unattainable ones (``finsim.gait.is_attainable``);
  * the holdout experiment: models trained without the gaits with ff = 1.25 Hz, or
    offset 0, or stroke or pitch amplitude 25 deg, evaluated on those gaits, in
    total and per subset (shipped ``lstm_holdout.pt`` / ``dnn_holdout.pt``; trained
    on the spot when missing or made from other data, which takes a few minutes;
    ``finsim evaluate --seed`` seeds that training, and is the command's only random
    draw).

The table is printed and, unless ``--no-write``, written into ``<--out>/surrogate.md``
(default ``results/evaluate/``; ``--out docs`` refreshes this project's docs page) between the ``<!-- evaluate:begin -->`` and ``<!-- evaluate:end -->``
markers, with the Figure-4-like PNG ``<--out>/img/surrogate_histories.png`` (predicted
against tank thrust histories of held-out, i.e. interpolated, gaits). ``--config`` takes
a TOML file of defaults for the flags (:mod:`finsim.cli.config`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from finsim import gait as gait_mod
from finsim.plotting import save_png
from finsim.surrogate import DEFAULT_DNN, DEFAULT_LSTM, HOLDOUT_DNN, HOLDOUT_LSTM, load
from finsim.surrogate import checkpoint as ckpt_mod
from finsim.surrogate import data as data_mod

# Lee et al., Forward Model Performance (N).
PAPER = {
    ("LSTM", "all gaits"): 0.0174,
    ("DNN", "all gaits"): 0.0364,
    ("DNN", "unattainable gaits"): 0.0915,
    ("LSTM holdout", "all held out"): 0.0344,
    ("LSTM holdout", "offset_cycles = 0"): 0.0374,
}
BEGIN, END = "<!-- evaluate:begin -->", "<!-- evaluate:end -->"


def mean_abs_error_n(model, gaits, measured_n) -> float:
    """Mean over gaits of ``|model.mean_thrust_n - measured|``, N (nan for no gaits)."""
    if len(gaits) == 0:
        return float("nan")
    return float(np.mean(np.abs(model.mean_thrust_n(gaits) - measured_n)))


def _holdout_model(path: Path, kind: str, tank, sha: str, progress: bool, train_missing: bool):
    """The holdout model of ``kind``: the shipped file if it fits the data, else trained now."""
    if path.is_file():
        ckpt = ckpt_mod.read(path, kind=kind)
        if ckpt["data"]["sha256"] == sha and ckpt["data"]["train_gaits"] == "holdout excluded":
            return load(path, kind=kind), f"{path.name}"
    if not train_missing:
        raise FileNotFoundError(f"holdout checkpoint {path}: missing or not a holdout model of this data "
                                f"(run 'finsim train {kind} --holdout' or allow training)")
    from finsim.surrogate import infer, train

    print(f"finsim evaluate: training the {kind} holdout model ({path.name} missing or made from other data)")
    cfg = train.TrainConfig(kind=kind, epochs=train.DEFAULT_EPOCHS[kind], holdout=True)
    ckpt, _ = train.train(tank, cfg, description="trained by finsim evaluate", progress=progress)
    return infer.from_checkpoint(ckpt), "trained now"


def evaluate(tank, lstm_path=DEFAULT_LSTM, dnn_path=DEFAULT_DNN, holdout_lstm_path=HOLDOUT_LSTM,
             holdout_dnn_path=HOLDOUT_DNN, progress: bool = True, train_missing: bool = True) -> dict:
    """All rows of the table: ``{(model, subset): (error_n, n_gaits)}`` plus ``"models"``.

    A checkpoint trained on other data than ``tank`` gives a
    :class:`~finsim.surrogate.checkpoint.DataMismatchWarning` naming both hashes.
    A holdout checkpoint that is missing or of other data is trained on the spot
    (``train_missing=True``, minutes) or raises ``FileNotFoundError``.
    """
    data_mod.check_tank(tank)
    sha = data_mod.tank_hash(tank)
    g = np.asarray(tank.gaits, float)
    measured = data_mod.mean_thrust_n(tank)
    unatt = ~gait_mod.is_attainable(g)
    rows: dict = {}
    sources = {}
    for name, path, kind in (("LSTM", lstm_path, "lstm"), ("DNN", dnn_path, "dnn")):
        model = load(path, kind=kind, data_sha256=sha)
        sources[name] = Path(path).name
        rows[(name, "all gaits")] = (mean_abs_error_n(model, g, measured), len(g))
        rows[(name, "attainable gaits")] = (mean_abs_error_n(model, g[~unatt], measured[~unatt]), int((~unatt).sum()))
        rows[(name, "unattainable gaits")] = (mean_abs_error_n(model, g[unatt], measured[unatt]), int(unatt.sum()))
    masks = data_mod.holdout_masks(g)
    order = ["all held out"] + [label for _, _, label in data_mod.HOLDOUT_RULES]
    holdout_models = {}
    for name, path, kind in (("LSTM holdout", holdout_lstm_path, "lstm"), ("DNN holdout", holdout_dnn_path, "dnn")):
        model, src = _holdout_model(Path(path), kind, tank, sha, progress, train_missing)
        holdout_models[name] = model
        sources[name] = src
        for label in order:
            m = masks[label]
            rows[(name, label)] = (mean_abs_error_n(model, g[m], measured[m]), int(m.sum()))
    return {"rows": rows, "sources": sources, "sha256": sha, "holdout_models": holdout_models,
            "mean_abs_thrust_n": float(np.mean(np.abs(measured)))}


def format_table(result: dict) -> str:
    """Markdown table of :func:`evaluate`'s rows beside the paper."""
    lines = ["| model | gaits | n | finsim (N) | paper (N) |", "|---|---|---:|---:|---:|"]
    for (name, subset), (err, n) in result["rows"].items():
        paper = PAPER.get((name, subset))
        lines.append(f"| {name} | {subset} | {n} | {err:.4f} | {'' if paper is None else f'{paper:.4f}'} |")
    lines.append("")
    lines.append(f"Models: {', '.join(f'{k}: {v}' for k, v in result['sources'].items())}; tank data sha256 "
                 f"`{result['sha256'][:16]}...`; mean |measured mean thrust| over all gaits "
                 f"{result['mean_abs_thrust_n']:.3f} N.")
    return "\n".join(lines)


SMOOTH_SAMPLES = 5  # width of the smoothed overlay of Figure 4, samples of 50 per cycle


def smooth_cyclic(x, width: int) -> np.ndarray:
    """Circular moving average of a periodic history ``(m,)`` over ``width`` samples (odd)."""
    x = np.asarray(x, dtype=float)
    half = width // 2
    padded = np.concatenate([x[-half:], x, x[:half]]) if half else x
    return np.convolve(padded, np.ones(width) / width, mode="valid")


def plot_histories(tank, model, path, n_show: int = 4) -> Path:
    """The paper's Figure 4: holdout-LSTM against tank thrust histories of held-out gaits.

    Left: unseen stroke and pitch amplitude (25 deg); right: unseen flap frequency
    (1.25 Hz) and offset (0). Tank: cycle mean (thin line), the range over cycles (band)
    and a smoothed mean (thick line: circular moving average over ``SMOOTH_SAMPLES`` of
    the 50 samples, a tenth of a cycle). The sample-to-sample spikes are physical: the
    servos stop and start at each of the 16 set points per cycle, and the added mass of
    the fin turns each start into a force pulse, which the load cell's 15 Hz filter
    rounds but does not remove; the LSTM learns them.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = np.asarray(tank.gaits, float)
    att = gait_mod.is_attainable(g)
    strong = np.abs(data_mod.mean_thrust_n(tank)) > 0.2
    left = np.flatnonzero((g[:, 0] == 25) & (g[:, 1] == 25) & (g[:, 2] != 1.25) & (g[:, 3] != 0) & att & strong)
    right = np.flatnonzero((g[:, 2] == 1.25) & (g[:, 3] == 0) & (g[:, 0] != 25) & (g[:, 1] != 25) & att & strong)
    panels = [("unseen stroke and pitch amplitude (25 deg)", left[:: max(1, len(left) // 2)][:2]),
              ("unseen flap frequency (1.25 Hz) and offset (0)", right[:: max(1, len(right) // 2)][:2])]
    phase = np.arange(50) / 50
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, (title, idx) in zip(axes, panels):
        for k, i in enumerate(idx):
            color = f"C{k}"
            th = np.asarray(tank.thrust_n[i])  # (cycles, 50)
            ax.fill_between(phase, th.min(0), th.max(0), color=color, alpha=0.2, lw=0)
            mean = th.mean(0)
            ax.plot(phase, mean, color=color, lw=0.8, alpha=0.8,
                    label=f"tank {tuple(float(v) for v in g[i])}")
            ax.plot(phase, smooth_cyclic(mean, SMOOTH_SAMPLES), color=color, lw=2.4, alpha=0.6,
                    label="tank, smoothed")
            ax.plot(phase, model.thrust_history_n(g[i:i + 1])[0], color=color, lw=1.5, ls="--", label="LSTM")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("cycle phase")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("thrust (N)")
    fig.suptitle("LSTM thrust histories of held-out gaits (paper Fig. 4). Spikes: the servos stop "
                 "and start at 16 set points per cycle;\nthe fin's added mass turns each start into "
                 "a force pulse, seen through the load cell (thick: smoothed over 1/10 cycle)",
                 fontsize=8)
    return save_png(fig, path)


def write_markdown(table: str, path) -> Path:
    """Put ``table`` between the evaluate markers of ``path`` (appended if there are none)."""
    path = Path(path)
    text = path.read_text() if path.exists() else "# Forward models\n"
    block = f"{BEGIN}\n{table}\n{END}"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    path.write_text(text)
    return path
