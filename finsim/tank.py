"""Virtual test tank: the paper's experiment on the blade-element fin model.

Step of the data flow: gait -> motor histories -> hydrodynamics -> **tank data** ->
surrogate training.

The paper's NRL tank data is not public; :func:`run_tank` makes a stand-in from
physics. For each gait (default: all 864 of :func:`finsim.gait.experimental_grid`):

1. motor histories (:mod:`finsim.motor`) over ``1 + n_cycles`` steady cycles at
   ``fine_samples_per_cycle`` (200) samples per cycle; the first cycle only settles
   the load-cell filter and is dropped;
2. blade-element thrust and power of the fin pair from the *true* histories
   (:func:`finsim.hydro.thrust_from_histories`), each cycle ``k`` scaled by a gain
   ``1 + g_k``, ``g_k ~ N(0, cycle_gain_std)`` (default 2 %): the cycle-to-cycle
   variation of a real tank (wake and flow unsteadiness), which the quasi-steady
   model lacks;
3. a load-cell model: first-order low-pass with cutoff ``load_cell_cutoff_hz``
   (15 Hz, time constant 10.6 ms; exact zero-order-hold discretisation), then resampled
   to 50 points per cycle (phases ``j / 50``) and white noise of
   ``load_cell_noise_n`` (0.01 N) added;
4. the recorded stroke and pitch angles: the true histories at the 50 phases plus
   white noise of ``angle_noise_deg`` (0.3 deg, encoder and sampling error);
5. power: the hydrodynamic power of step 2 (with the cycle gain, no sensor noise; a
   computed quantity, not a measurement), each of the 50 samples the trapezoid average
   over its 1/50-cycle bin of the fine samples. Single instantaneous samples would
   alias: the reversible added-mass power follows the servo's short acceleration
   spikes, and at 50 samples per cycle its sampled mean is not zero (up to -0.5 W);
   the bin average makes the recorded mean power the mean of the fine history.

Randomness comes only from ``np.random.default_rng(seed)``, drawn once for the whole
run in a fixed order (cycle gains, stroke noise, pitch noise, thrust noise), so the
chunking used for speed does not change the result.

The data and its files (``.npz`` schema 1, user CSV) are :mod:`finsim.tank_data`;
:class:`TankData`, :func:`save`, :func:`load` and :func:`write_csv` are re-exported here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Final

import numpy as np

from finsim import gait as gait_mod
from finsim import hydro
from finsim import motor as motor_mod
from finsim import paths
from finsim.checks import check_int, check_number_fields
# The data and its files, re-exported: finsim.tank is where callers get tank data.
from finsim.tank_data import (HISTORY_FIELDS, SAMPLES_PER_CYCLE, SCHEMA_VERSION, TankData,  # noqa: F401
                               TankDataError, load, save, write_csv)

_CHUNK_GAITS: Final = 48

@dataclasses.dataclass(frozen=True)
class TankConfig:
    """Settings of the virtual tank run (all recorded in the file's metadata)."""

    n_cycles: int = 5  # recorded cycles per gait (the paper: 5)
    fine_samples_per_cycle: int = 200  # samples per cycle of the true histories
    angle_noise_deg: float = 0.3  # std of the recorded stroke/pitch noise, deg
    load_cell_cutoff_hz: float = 15.0  # first-order low-pass cutoff of the load cell, Hz
    load_cell_noise_n: float = 0.01  # std of the load-cell noise, N
    cycle_gain_std: float = 0.02  # std of the per-cycle force gain (cycle-to-cycle variation)
    fin: hydro.FinGeometry = hydro.DEFAULT_FIN  # fin geometry (one fin of the pair)
    motor: motor_mod.MotorModel = motor_mod.DEFAULT_MOTOR  # motor model of both fins

    def __post_init__(self):
        for name in ("n_cycles", "fine_samples_per_cycle"):
            check_int(getattr(self, name), f"TankConfig.{name}", 1, allow_numpy=True)
        if self.fine_samples_per_cycle % SAMPLES_PER_CYCLE:
            raise ValueError(f"TankConfig.fine_samples_per_cycle = {self.fine_samples_per_cycle}: "
                             f"must be a multiple of {SAMPLES_PER_CYCLE}")
        check_number_fields(self, names=("angle_noise_deg", "load_cell_noise_n", "cycle_gain_std"))
        check_number_fields(self, positive=True, names=("load_cell_cutoff_hz",))

    def metadata(self) -> dict:
        return {
            "n_cycles": self.n_cycles,
            "samples_per_cycle": SAMPLES_PER_CYCLE,
            "fine_samples_per_cycle": self.fine_samples_per_cycle,
            "angle_noise_deg": self.angle_noise_deg,
            "load_cell_cutoff_hz": self.load_cell_cutoff_hz,
            "load_cell_noise_n": self.load_cell_noise_n,
            "cycle_gain_std": self.cycle_gain_std,
            "fin": dataclasses.asdict(self.fin),
            "motor": {"stroke": dataclasses.asdict(self.motor.stroke),
                      "pitch": dataclasses.asdict(self.motor.pitch)},
        }


# --------------------------------------------------------------------------- generation

def run_tank(gaits=None, seed: int = 0, config: TankConfig = TankConfig(),
             progress: bool = False) -> TankData:
    """Run the virtual tank (see the module docstring for the steps).

    Args:
      gaits: ``(n, 4)`` gaits; default all 864 experimental grid gaits.
      seed: seed of ``np.random.default_rng``.
      config: tank settings.
      progress: show a tqdm progress bar over chunks of gaits.

    Returns:
      :class:`TankData` with histories ``(n, config.n_cycles, 50)``.
    """
    g = gait_mod.experimental_grid() if gaits is None else gait_mod.check_gaits(gaits)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    n, nc, m = len(g), config.n_cycles, SAMPLES_PER_CYCLE
    fine = config.fine_samples_per_cycle
    rng = np.random.default_rng(int(seed))
    gains = 1.0 + config.cycle_gain_std * rng.standard_normal((n, nc))
    stroke_noise = config.angle_noise_deg * rng.standard_normal((n, nc, m))
    pitch_noise = config.angle_noise_deg * rng.standard_normal((n, nc, m))
    thrust_noise = config.load_cell_noise_n * rng.standard_normal((n, nc, m))

    out = {k: np.empty((n, nc, m)) for k in HISTORY_FIELDS}
    tau_s = 1.0 / (2.0 * np.pi * config.load_cell_cutoff_hz)
    starts = range(0, n, _CHUNK_GAITS)
    if progress:
        from tqdm import tqdm
        starts = tqdm(starts, desc="tank", unit="chunk", total=-(-n // _CHUNK_GAITS))
    step = fine // m
    for i0 in starts:
        sl = slice(i0, min(n, i0 + _CHUNK_GAITS))
        gc = g[sl]
        h = config.motor.histories(gc, samples_per_cycle=fine, n_cycles=nc + 1, start_cycle=-1.0)
        thrust, power = hydro.thrust_from_histories(h, config.fin)  # (k, (nc+1) fine)
        gain = np.concatenate([np.ones((len(gc), 1)), gains[sl]], axis=1)  # warm-up gain 1
        gain = np.repeat(gain, fine, axis=1)
        thrust = thrust * gain
        power = power * gain
        dt_s = 1.0 / (gc[:, 2] * fine)  # (k,) s
        filtered = _low_pass(thrust, dt_s, tau_s)
        rec = slice(fine, None, step)  # drop the warm-up cycle, keep phases j / 50
        shape = (len(gc), nc, m)
        out["thrust_n"][sl] = filtered[:, rec].reshape(shape) + thrust_noise[sl]
        out["power_w"][sl] = _bin_average(power, fine, step).reshape(shape)
        out["stroke_deg"][sl] = h.stroke_deg[:, rec].reshape(shape) + stroke_noise[sl]
        out["pitch_deg"][sl] = h.pitch_deg[:, rec].reshape(shape) + pitch_noise[sl]
    return TankData(gaits=g.copy(), seed=int(seed), metadata=config.metadata(), **out)


def _bin_average(x, fine, step):
    """Trapezoid average of ``x`` over the bin of width ``step`` centred on each kept sample.

    ``x`` is ``(k, (1 + n_cycles) * fine)`` with the warm-up cycle first; the result is
    ``(k, n_cycles * fine // step)`` at the samples ``fine, fine + step, ...``. The
    weights (1/2, 1, ..., 1, 1/2) / step sum to one and every fine sample of the record
    gets total weight 1/step, so the mean over cycles equals the mean of ``x``
    (periodic steady state).
    """
    n_keep = (x.shape[1] - fine) // step
    half = step // 2
    idx = fine + step * np.arange(n_keep)[:, None] + np.arange(-half, half + 1)[None, :]
    w = np.ones(2 * half + 1)
    w[[0, -1]] = 0.5
    w /= w.sum()
    idx = np.where(idx >= x.shape[1], idx - x.shape[1] + fine, idx)  # wrap (periodic)
    return np.einsum("kjw,w->kj", x[:, idx], w)


def _low_pass(x, dt_s, tau_s):
    """First-order low-pass ``tau y' = x - y`` (zero-order hold), rows ``(k, n_steps)``.

    Starts at ``y = x[:, 0]``; ``dt_s`` is ``(k,)``.
    """
    a = -np.expm1(-dt_s / tau_s)  # (k,) exact ZOH gain
    y = np.empty_like(x)
    yk = x[:, 0].copy()
    for j in range(x.shape[1]):
        yk += a * (x[:, j] - yk)
        y[:, j] = yk
    return y


# --------------------------------------------------------------------------- defaults

def default_path(seed: int = 0) -> Path:
    """``finsim.paths.cache_dir() / f"tank_v1_seed{seed}.npz"``."""
    return paths.cache_dir() / f"tank_v{SCHEMA_VERSION}_seed{seed}.npz"


def default_data(seed: int = 0, progress: bool = False) -> TankData:
    """The default tank data set (864 gaits, default settings), generated if missing.

    Raises:
      TankDataError: the cached file exists but is not valid, or was made with another
        seed (the message says to delete it to regenerate).
    """
    path = default_path(seed)
    if not path.exists():
        save(run_tank(seed=seed, progress=progress), path)
    data = load(path)
    if data.seed != seed or data.n_gaits != len(gait_mod.experimental_grid()):
        raise TankDataError(f"{path}: holds seed {data.seed} with {data.n_gaits} gaits, expected "
                            f"seed {seed} with 864; delete the file to regenerate it")
    return data


# --------------------------------------------------------------------------- figure

def plot_mean_thrust(data: TankData, path) -> Path:
    """Heatmaps of mean thrust vs stroke and pitch amplitude, one panel per frequency.

    Each cell shows the best offset's mean thrust (the maximum over the four offsets);
    unattainable gaits (outside the paper's lines) are hatched. Needs the full grid.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = data.gaits
    s_vals, p_vals = np.array(gait_mod.STROKE_AMPS_DEG), np.array(gait_mod.PITCH_AMPS_DEG)
    f_vals = np.array(gait_mod.FLAP_FREQS_HZ)
    mt = data.mean_thrust_n
    grid = np.full((len(f_vals), len(p_vals), len(s_vals)), np.nan)
    for i, row in enumerate(g):
        a = np.flatnonzero(np.isclose(s_vals, row[0]))
        b = np.flatnonzero(np.isclose(p_vals, row[1]))
        c = np.flatnonzero(np.isclose(f_vals, row[2]))
        if len(a) and len(b) and len(c):
            grid[c[0], b[0], a[0]] = np.nanmax([grid[c[0], b[0], a[0]], mt[i]])
    vmax = float(np.nanmax(np.abs(grid)))
    fig, axes = plt.subplots(2, 3, figsize=(11, 7), constrained_layout=True)
    for k, ax in enumerate(axes.ravel()):
        im = ax.imshow(grid[k], origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        ax.set_xticks(range(len(s_vals)), [f"{v:g}" for v in s_vals])
        ax.set_yticks(range(len(p_vals)), [f"{v:g}" for v in p_vals])
        ax.set_title(f"ff = {f_vals[k]:g} Hz")
        ax.set_xlabel("stroke amplitude (deg)")
        ax.set_ylabel("pitch amplitude (deg)")
        for b, pv in enumerate(p_vals):
            for a, sv in enumerate(s_vals):
                ok = gait_mod.is_attainable([sv, pv, f_vals[k], 0.0])[0]
                ax.text(a, b, f"{grid[k, b, a]:.2f}", ha="center", va="center", fontsize=7,
                        color="k" if ok else "0.45")
                if not ok:
                    ax.add_patch(plt.Rectangle((a - 0.5, b - 0.5), 1, 1, fill=False,
                                               hatch="///", edgecolor="0.5", linewidth=0))
    fig.colorbar(im, ax=axes, shrink=0.8, label="mean thrust, best offset (N)")
    fig.suptitle("Virtual tank: mean thrust of the fin pair (hatched: unattainable)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
