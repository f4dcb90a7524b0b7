"""Fit the servo limits of finsim.motor to the paper's attainability lines.

The paper's lines (stroke <= 97 - 30 ff, pitch <= 75 - 26 ff) say where the motors
stop realising the commanded amplitude. For candidate (max_vel, max_acc) pairs this
script finds, at each frequency, the commanded amplitude at which the achieved
amplitude first falls below ``--ratio`` (default 95 %) of the command, and keeps the
pair whose threshold curve is closest (RMS, deg) to the line over 0.75..2 Hz.

    python scripts/fit_motor.py            # prints the fit and the markdown table
"""

import argparse

import numpy as np

from finsim import gait, motor

FREQS_HZ = np.linspace(0.75, 2.0, 6)
AMPS_DEG = np.arange(5.0, 90.0, 0.5)


def threshold_curve(axis: str, limits: motor.ServoLimits, ratio: float) -> np.ndarray:
    """Commanded amplitude (deg) at which achieved/commanded first drops below ratio."""
    A, F = np.meshgrid(AMPS_DEG, FREQS_HZ, indexing="ij")
    a, f = A.ravel(), F.ravel()
    cmd = motor.stroke_commands_deg(a) if axis == "stroke" else motor.pitch_commands_deg(a)
    x, _ = motor.simulate_servo(cmd, f, limits, samples_per_cycle=256)
    achieved = (np.ptp(x, axis=1) / 2).reshape(A.shape)
    short = achieved < ratio * A
    out = np.full(len(FREQS_HZ), AMPS_DEG[-1])
    for j in range(len(FREQS_HZ)):
        idx = np.flatnonzero(short[:, j])
        if len(idx):
            out[j] = AMPS_DEG[idx[0]]
    return out


def fit(axis: str, line, ratio: float):
    target = line[0] - line[1] * FREQS_HZ
    best = None
    for vmax in np.arange(100.0, 700.0, 10.0):
        for amax in (1500.0, 3000.0, 6000.0, 12000.0, 20000.0, 40000.0):
            lim = motor.ServoLimits(vmax, amax)
            curve = threshold_curve(axis, lim, ratio)
            rms = float(np.sqrt(np.mean((curve - target) ** 2)))
            if best is None or rms < best[0]:
                best = (rms, lim, curve)
    return best, target


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ratio", type=float, default=0.95, help="achieved/commanded amplitude that counts as falling short")
    args = p.parse_args()
    for axis, line in (("stroke", gait.STROKE_LINE_DEG), ("pitch", gait.PITCH_LINE_DEG)):
        (rms, lim, curve), target = fit(axis, line, args.ratio)
        print(f"\n{axis}: max_vel_deg_s={lim.max_vel_deg_s:g} max_acc_deg_s2={lim.max_acc_deg_s2:g} "
              f"RMS {rms:.2f} deg")
        print("| ff (Hz) | paper line (deg) | model: amplitude where achieved < "
              f"{args.ratio:.0%} of command (deg) |")
        print("|---|---|---|")
        for f, t, c in zip(FREQS_HZ, target, curve):
            print(f"| {f:.2f} | {t:.1f} | {c:.1f} |")


if __name__ == "__main__":
    main()
