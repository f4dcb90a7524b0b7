"""Benchmark the MuJoCo environment: physics steps per second and real-time factor.

Runs ``--cycles`` flapping cycles of random attainable gaits (seeded) through
:class:`finsim.plant.mujoco_vehicle.UUVEnv` for each plant, ``--repeats`` times, and prints the median
physics steps per second and real-time factor (simulated time / wall time), with the
cycle kernel (``finsim/plant/_cycle.c``, when built) and with the Python loops it
replaces (``UUVEnv.cycle_kernel = False``), interleaved repeat by repeat, plus the raw
``mujoco.mj_step`` rate of the same model (``nstep``, no Python per step) for
reference. The surrogate plant uses a constant-thrust stand-in forward model, so the
figure is the environment's own cost (the forward model's cost is the closed loop's,
measured there). Also printed: the same-run reference (plain ``nn.LSTM(6, 100)`` at
batch 50, ``bench_reference.py``) and the load average.

Usage: ``python scripts/benchmark_physics.py [--cycles 200] [--repeats 5] [--dt 0.002]``
"""

from __future__ import annotations

from bench_reference import load_average, lstm_reference_ms  # noqa: I001  (first: pins thread pools)
import argparse
import statistics
import time

import mujoco
import numpy as np
from tqdm import tqdm

from finsim import gait as gait_mod
from finsim.plant.mujoco_vehicle import EnvConfig, UUVEnv


class ConstantThrust:
    """Stand-in forward model: a flat 0.5 N thrust history (50 samples)."""

    def thrust_history_n(self, gaits):
        return np.full((np.atleast_2d(gaits).shape[0], 50), 0.5)


def random_gaits(n: int, rng: np.random.Generator) -> np.ndarray:
    g = rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(n, 4))
    return gait_mod.project_to_domain(g)


def bench_env(plant: str, model: str, dt: float, cycles: int, repeats: int, seed: int):
    """{kernel: (median steps/s, median real-time factor)}, kernel in (True, False) when built."""
    env = UUVEnv(EnvConfig(plant=plant, model=model, physics_dt_s=dt, position_noise_m=0.01),
                 forward_model=ConstantThrust(), rng=np.random.default_rng(seed))
    gaits = random_gaits(cycles, np.random.default_rng(seed))
    env.step(gaits[0])  # warm up (motor table, hydro import)
    kernels = (True, False) if env.cycle_kernel else (False,)
    rates = {k: [] for k in kernels}
    rtfs = {k: [] for k in kernels}
    for _ in tqdm(range(repeats), desc=f"{plant}/{model}", leave=False):
        for k in kernels:  # interleaved: both paths see the same load
            env.cycle_kernel = k
            env.reset()
            steps = 0
            t0 = time.perf_counter()
            for g in gaits:
                steps += env.step(g).n_physics_steps
            wall = time.perf_counter() - t0
            rates[k].append(steps / wall)
            rtfs[k].append(env.time_s / wall)
    return {k: (statistics.median(rates[k]), statistics.median(rtfs[k])) for k in kernels}


def bench_mj_step(model: str, dt: float, n: int, repeats: int) -> float:
    env = UUVEnv(EnvConfig(plant="blade-element", model=model, physics_dt_s=dt))
    m, d = env._m, env._d
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=n)
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=200, help="cycles per repeat")
    p.add_argument("--repeats", type=int, default=5, help="repeats (median reported)")
    p.add_argument("--dt", type=float, default=0.002, help="physics timestep, s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--models", default="surge,free", help="comma-separated vehicle models")
    args = p.parse_args(argv)
    from finsim.threads import one_torch_thread

    one_torch_thread()
    load0 = load_average()
    ref = lstm_reference_ms()
    lines = ["| model | plant | steps loop | physics steps/s | real-time factor |", "|---|---|---|---|---|"]
    for model in args.models.split(","):
        for plant in ("surrogate", "blade-element"):
            for k, (rate, rtf) in bench_env(plant, model, args.dt, args.cycles, args.repeats, args.seed).items():
                lines.append(f"| {model} | {plant} | {'C kernel' if k else 'Python'} | {rate:,.0f} | {rtf:,.0f} |")
        raw = bench_mj_step(model, args.dt, 100_000, args.repeats)
        lines.append(f"| {model} | raw mj_step, nstep (reference) | - | {raw:,.0f} | {raw * args.dt:,.0f} |")
    print(f"cycles={args.cycles} repeats={args.repeats} dt={args.dt} s (medians); load average {load0} "
          f"before, {load_average()} after")
    print(f"reference, same run: nn.LSTM(6, 100) at batch 50, one thread: median {ref[0]:.3f} ms (p99 {ref[1]:.3f})")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
