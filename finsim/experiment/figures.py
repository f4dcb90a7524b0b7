"""The paper's Figure 3: sample stroke and pitch time histories of the motor model.

Step of the data flow: gait -> motor histories, drawn (the other figures live beside the
step they show: Figure 4 in :mod:`finsim.surrogate.evaluate`, Figure 5 in
:mod:`finsim.experiment.synthetic`, Figures 6 and 7 in :mod:`finsim.experiment.report`).

Each panel shows one gait over two cycles: the 16 set points per cycle the motors are
commanded (steps) and the angles the rate-limited servos achieve (lines), for the stroke
and the pitch. The second gait sits on the attainability lines at 1.75 Hz, where the
servos no longer reach the commanded amplitude (``docs/motor.md``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from finsim import motor as motor_mod
from finsim.plotting import save_png

FIGURE3_GAITS = ((40.0, 30.0, 1.0, 0.0625), (44.5, 29.5, 1.75, 0.0625))  # (s, p, ff, o)


def plot_figure3(path: str | Path, gaits=FIGURE3_GAITS, n_cycles: int = 2) -> Path:
    """Save Figure 3 (commanded and achieved stroke and pitch of ``gaits``) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = np.asarray(gaits, dtype=float)
    model = motor_mod.MotorModel()
    h = model.histories(g, samples_per_cycle=200, n_cycles=n_cycles)
    n_sp = motor_mod.SETPOINTS_PER_CYCLE
    fig, axes = plt.subplots(1, len(g), figsize=(5.2 * len(g), 3.6), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, gi, t, s, p in zip(axes, g, h.time_s, h.stroke_deg, h.pitch_deg):
        period = 1.0 / gi[2]
        k = np.arange(n_sp * n_cycles + 1)
        t_sp = k * period / n_sp
        s_cmd = motor_mod.stroke_commands_deg(gi[:1])[0]
        # the pitch schedule leads by the offset: set point j holds from (j/16 - o) cycles
        p_cmd = motor_mod.pitch_commands_deg(gi[1:2])[0]
        ax.step(t_sp, np.r_[np.tile(s_cmd, n_cycles), s_cmd[0]], where="post", color="C0",
                alpha=0.45, lw=1, label="stroke set points")
        ax.plot(t, s, color="C0", lw=1.8, label="stroke achieved")
        t_p = t_sp - gi[3] * period
        ax.step(t_p, np.r_[np.tile(p_cmd, n_cycles), p_cmd[0]], where="post", color="C1",
                alpha=0.45, lw=1, label="pitch set points")
        ax.plot(t, p, color="C1", lw=1.8, label="pitch achieved")
        amp = model.achieved_amplitude_deg(gi[None])[0]
        ax.set_title(f"gait ({gi[0]:g} deg, {gi[1]:g} deg, {gi[2]:g} Hz, {gi[3]:g} cycle): "
                     f"achieved {amp[0]:.0f} / {amp[1]:.0f} deg", fontsize=8)
        ax.set_xlim(0, n_cycles * period)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle("Sample stroke and pitch time histories (paper Fig. 3): 16 set points per "
                 "cycle, rate-limited servos", fontsize=9)
    return save_png(fig, path)
