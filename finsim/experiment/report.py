"""Table 3 and Figures 6 and 7 of the closed-loop experiment, from its run summaries.

Figure numbers are the paper's: Figure 6 is the PID's position and thrust-request
histories, Figure 7 the thrust and kinematic losses per weight. Table 3 adds finsim's
tracking metrics (:mod:`finsim.experiment.tracking`) to the paper's losses and times.

Step of the data flow: after the loop; reads :class:`finsim.experiment.loop.RunSummary`
and the per-run CSVs, writes markdown tables and PNGs.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Final

import numpy as np

from finsim.experiment.config import ClosedLoopConfig
from finsim.experiment.grid import run_file_name
from finsim.experiment.loop import CSV_COLUMNS, RunSummary

FIGURE6: Final = "fig6_position_thrust.png"
FIGURE7: Final = "fig7_losses_per_weight.png"

# The paper's Table 3 (Raspberry Pi 4): per searcher, averaged over the three weights.
PAPER_TABLE3: Final = {
    "mc": {"thrust_loss_n": 0.219, "kinematic_loss": 4.693, "overall_loss": 0.484, "max_time_s": 0.300},
    "hjps": {"thrust_loss_n": 0.224, "kinematic_loss": 4.747, "overall_loss": 0.469, "max_time_s": 0.393},
    "gps": {"thrust_loss_n": 0.157, "kinematic_loss": 4.940, "overall_loss": 0.435, "max_time_s": 0.467},
}


def table3(summaries: Sequence[RunSummary]) -> dict[str, dict[str, float]]:
    """Per searcher: losses averaged over its weights, worst time per call (paper Table 3)."""
    out: dict[str, dict[str, float]] = {}
    for s in dict.fromkeys(r.searcher for r in summaries):
        rs = [r for r in summaries if r.searcher == s]
        out[s] = {
            "thrust_loss_n": float(np.mean([r.thrust_loss_n for r in rs])),
            "kinematic_loss": float(np.mean([r.kinematic_loss for r in rs])),
            "overall_loss": float(np.mean([r.overall_loss for r in rs])),
            "max_time_s": float(np.max([r.max_search_s for r in rs])),
            "hold_error_m": float(np.mean([r.hold_error_m for r in rs])),
            "final_error_median_m": float(np.mean([r.final_error_median_m for r in rs])),
            "hold_error_median_m": float(np.mean([r.hold_error_median_m for r in rs])),
            "stall_fraction": float(np.max([r.stall_fraction for r in rs])),
            "unanswered_fraction": float(np.max([r.unanswered_fraction for r in rs])),
        }
    return out


def table3_markdown(summaries: Sequence[RunSummary]) -> str:
    """Table 3 beside the paper's numbers (paper value in parentheses, Raspberry Pi 4 times)."""
    t = table3(summaries)
    names = list(t)
    rows = [("Thrust loss (N)", "thrust_loss_n", "{:.3f}"),
            ("Kinematic loss", "kinematic_loss", "{:.3f}"),
            ("Overall loss", "overall_loss", "{:.3f}"),
            ("Maximum time (s)", "max_time_s", "{:.4f}"),
            ("Final-cycle error, median (m)", "final_error_median_m", "{:.3f}"),
            ("Hold error, last 5 cycles, median (m)", "hold_error_median_m", "{:.3f}"),
            ("Stalled cycles, worst weight", "stall_fraction", "{:.1%}"),
            ("Unanswered large requests, worst weight", "unanswered_fraction", "{:.1%}")]
    lines = ["| | " + " | ".join(n.upper() for n in names) + " |",
             "|---|" + "---|" * len(names)]
    for label, key, fmt in rows:
        cells = []
        for n in names:
            cell = fmt.format(t[n][key])
            paper = PAPER_TABLE3.get(n, {}).get(key)
            if paper is not None:
                cell += f" ({paper:.3f})"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def per_weight_markdown(summaries: Sequence[RunSummary]) -> str:
    """One row per run: losses, tracking, stalls, times, physics throughput."""
    lines = ["| searcher | w_t | thrust loss (N) | kinematic loss | overall loss | final error "
             "median / p90 (m) | hold error median (m) | stalled / unanswered cycles | median time (ms) "
             "| max time (ms) | real-time factor |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in summaries:
        lines.append(f"| {r.searcher} | {r.w_t:g} | {r.thrust_loss_n:.3f} | {r.kinematic_loss:.3f} | "
                     f"{r.overall_loss:.3f} | {r.final_error_median_m:.3f} / {r.final_error_p90_m:.3f} | "
                     f"{r.hold_error_median_m:.3f} | {r.stall_fraction:.1%} / {r.unanswered_fraction:.1%} | "
                     f"{1e3 * r.median_search_s:.2f} | {1e3 * r.max_search_s:.2f} | "
                     f"{r.real_time_factor:.1f} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- figures
def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    for c in CSV_COLUMNS:
        vals = [r[c] for r in rows]
        cols[c] = np.array(vals) if c in ("searcher", "plant") else np.array(vals, dtype=float)
    return cols


def plot_figure6(csv_path: Path, png_path: Path, n_targets_shown: int = 6,
                 cycles_per_target: int = 15) -> None:
    """Paper Figure 6: position and target (left), thrust request and applied thrust (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = _read_csv(Path(csv_path))
    n = min(len(d["cycle"]), n_targets_shown * cycles_per_target)
    t = d["time_s"][:n]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    a.step(t, d["target_m"][:n], where="post", color="k", lw=1, label="target")
    a.plot(t, d["position_m"][:n], label="position")
    a.plot(t, d["estimate_m"][:n], ".", ms=3, label="Kalman estimate")
    a.set_xlabel("time (s)")
    a.set_ylabel("position (m)")
    a.legend(fontsize=8)
    b.step(t, d["thrust_request_n"][:n], where="post", label="PID request")
    b.step(t, d["thrust_applied_n"][:n], where="post", alpha=0.7, label="applied (cycle mean)")
    b.set_xlabel("time (s)")
    b.set_ylabel("thrust (N)")
    b.legend(fontsize=8)
    title = f"{d['searcher'][0]}, w_t = {d['w_t'][0]:g}, plant {d['plant'][0]}"
    fig.suptitle(f"Closed loop (paper Fig. 6): {title}", fontsize=10)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def plot_figure7(summaries: Sequence[RunSummary], png_path: Path) -> None:
    """Paper Figure 7: thrust loss (left) and kinematic loss (right) per weight and searcher."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for s in dict.fromkeys(r.searcher for r in summaries):
        rs = sorted((r for r in summaries if r.searcher == s), key=lambda r: r.w_t)
        w = [r.w_t for r in rs]
        a.plot(w, [r.thrust_loss_n for r in rs], "o-", label=s)
        b.plot(w, [r.kinematic_loss for r in rs], "o-", label=s)
    a.set_xlabel("thrust weight w_t")
    a.set_ylabel("mean thrust loss (N)")
    b.set_xlabel("thrust weight w_t")
    b.set_ylabel("mean kinematic loss")
    a.legend(fontsize=8)
    fig.suptitle("Inverse models on the closed-loop requests (paper Fig. 7)", fontsize=10)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def write_outputs(config: ClosedLoopConfig, summaries: Sequence[RunSummary], out_dir: Path,
                  sample: tuple[str, float] | None = None) -> str:
    """Figures 6 and 7 and ``closed_loop_summary.md``; returns the markdown."""
    out_dir = Path(out_dir)
    if sample is None:
        s = "gps" if "gps" in config.searchers else config.searchers[0]
        w = 0.95 if 0.95 in config.weights else config.weights[0]
        sample = (s, w)
    plot_figure6(out_dir / run_file_name(*sample), out_dir / FIGURE6,
                 cycles_per_target=config.cycles_per_target)
    plot_figure7(summaries, out_dir / FIGURE7)
    steps = sum(r.physics_steps for r in summaries)
    wall = sum(r.wall_time_s for r in summaries)
    sim = sum(r.sim_time_s for r in summaries)
    md = "\n".join([
        f"## Closed loop ({config.n_targets} targets x {config.cycles_per_target} cycles, "
        f"plant {config.plant}, seed {config.seed}, targets {config.target_mode})",
        "",
        "Table 3 (finsim, paper in parentheses; the paper's times are on a Raspberry Pi 4):",
        "",
        table3_markdown(summaries),
        "",
        "Per run:",
        "",
        per_weight_markdown(summaries),
        "",
        f"Physics: {steps:,} steps in {wall:.1f} s of run time (summed over runs): "
        f"{steps / wall:,.0f} physics steps/s, real-time factor {sim / wall:.1f} "
        "(simulated s per wall s, searcher time included).",
        "",
        f"Figures: {FIGURE6} (paper Figure 6: position, thrust request), {FIGURE7} "
        "(paper Figure 7: losses per weight).",
        "",
    ])
    (out_dir / "closed_loop_summary.md").write_text(md)
    return md
