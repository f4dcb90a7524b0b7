"""Benchmark the LSTM forward model: microseconds per gait of ``mean_thrust_n``.

Runs every backend (plain torch ``nn.LSTM``, the lean recurrence, onnxruntime, and
``auto``) at batch sizes 1, 8, 50 and 500 on one core (``torch.set_num_threads(1)``,
onnxruntime with one intra-op thread) and reports medians over repeated calls, with
the minimum in brackets (on a shared machine the minimum is the cost without
contention). The
time is the whole ``mean_thrust_n`` call: validation, symmetry fold, motor histories
and network. Budget (issue 3): <= 40 us per gait at batch 50, <= 150 us at batch 1.

Usage::

    python scripts/benchmark_forward.py            # print the table
    python scripts/benchmark_forward.py --write    # also update docs/benchmarks.md
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from finsim import gait as gait_mod  # noqa: E402
from finsim.motor import DEFAULT_MOTOR  # noqa: E402
from finsim.surrogate import DEFAULT_LSTM, load  # noqa: E402
from finsim.surrogate.infer import MotorAngles50, onnxruntime_available  # noqa: E402

BATCHES = (1, 8, 50, 500)
SECTION = "## Forward models (LSTM inference)"
READING = """Reading. Per gait and step the recurrence is one (batch x 107) @ (107 x 400) float32
product plus the gate nonlinearities and the cell update; at batch 50 the product alone
costs about 26 us per gait (50 steps x 26 us / 50 gaits, ~150 GFLOP/s on one core; in
exploratory runs numpy/OpenBLAS, `F.linear`, a transposed layout and K = 128 padding were
all slower) and the elementwise part about as much again. The lean path removes the
per-call overheads (input projection, bias add, z-scoring, `nn.LSTM` dispatch, the
motor model's rates and accelerations: motor angles cost ~4 us per gait at batch 50
against ~23 us for `MotorModel.histories`), but the 40 us per gait at batch 50 would need
a fused cell kernel (one compiled loop for the gates and the cell update). `torch.compile`
of the cell was tried in an exploratory run (48 s to compile, and a slower step from
per-call dispatch); numba or a C extension would add a build dependency, so they are not
used. **Budget status: not met at batch 50** (~60 us against 40; the matrix product
alone is 26), **borderline at batch 1** (`auto`, ~150-160 us against 150). At batch 1 the cost is per-step
overhead, not arithmetic, and onnxruntime's fused LSTM kernel wins, so `auto` uses it
below batch 16. Figures measured on the shared 2-core machine while other jobs ran
(load average in the header line) are inflated; the minimum in brackets is the better
guide to the cost on an idle core."""
DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def median_us_per_gait(fn, gaits, min_time_s: float = 0.6, min_reps: int = 15) -> tuple[float, float]:
    """``(median, min)`` us per gait of ``fn(gaits)``; the min shows the cost without contention."""
    fn(gaits)  # warm up (buffers, onnx session)
    times = []
    start = time.perf_counter()
    while len(times) < min_reps or time.perf_counter() - start < min_time_s:
        t0 = time.perf_counter()
        fn(gaits)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6 / len(gaits), float(np.min(times)) * 1e6 / len(gaits)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="update the section in docs/benchmarks.md")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    model = load(DEFAULT_LSTM, kind="lstm", backend="torch")
    load_start = os.getloadavg()[0]
    backends = ["torch", "lean"] + (["onnx"] if onnxruntime_available() else []) + ["auto"]
    rows = {}
    for n in BATCHES:
        g = gait_mod.project_to_domain(rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(n, 4)))
        for b in backends:
            rows[(b, n)] = median_us_per_gait(model.with_backend(b).mean_thrust_n, g)
        angles = MotorAngles50()
        rows[("motor angles (lean)", n)] = median_us_per_gait(angles, g)
        rows[("motor histories (MotorModel)", n)] = median_us_per_gait(
            lambda x: DEFAULT_MOTOR.histories(x, samples_per_cycle=50), g)
    names = backends + ["motor angles (lean)", "motor histories (MotorModel)"]
    lines = ["| path | " + " | ".join(f"batch {n}" for n in BATCHES) + " |",
             "|---|" + "---:|" * len(BATCHES)]
    for b in names:
        label = f"`mean_thrust_n`, backend `{b}`" if b in backends else b
        lines.append(f"| {label} | " + " | ".join(f"{rows[(b, n)][0]:.1f} ({rows[(b, n)][1]:.1f})"
                                                 for n in BATCHES) + " |")
    # the lean recurrence's per-step parts at batch 50, as a cost per gait (x 50 steps / 50 gaits)
    lean = model.lean
    n = 50
    z = torch.randn(n, lean.w_aug.shape[0])
    gates = torch.empty(n, lean.w_aug.shape[1])
    hs = lean.hidden
    c, tc, hout = torch.zeros(n, hs), torch.empty(n, hs), torch.empty(n, hs + 7)[:, :hs]

    def matmul(_):
        torch.mm(z, lean.w_aug, out=gates)

    def cell(_):
        gates[:, :3 * hs].sigmoid_()
        gates[:, 3 * hs:].tanh_()
        c.mul_(gates[:, hs:2 * hs]).addcmul_(gates[:, :hs], gates[:, 3 * hs:])
        torch.tanh(c, out=tc)
        torch.mul(gates[:, 2 * hs:3 * hs], tc, out=hout)

    with torch.inference_mode():
        parts = {name: median_us_per_gait(f, np.zeros((1, 4)), min_time_s=0.3) for name, f in
                 (("lean step: matrix product", matmul), ("lean step: gates and cell update", cell))}
    lines.append("")
    lines.append("| lean recurrence at batch 50, per gait (= one step's cost) | median (min) |")
    lines.append("|---|---:|")
    for name, (med, mn) in parts.items():
        lines.append(f"| {name} | {med:.1f} ({mn:.1f}) |")
    table = "\n".join(lines)
    env = (f"{platform.processor() or platform.machine()}, torch {torch.__version__}, 1 thread; "
           f"median (min) of repeated calls, us per gait; load average {load_start:.1f} on 2 cores at the start")
    print(env)
    print(table)
    if args.write:
        body = (f"{SECTION}\n\n`python scripts/benchmark_forward.py --write` ({env}). Whole "
                "`mean_thrust_n` call: validation, symmetry fold, motor histories, network. "
                "Budget: <= 40 us/gait at batch 50, <= 150 us at batch 1. The motor rows are "
                "the input-history part alone.\n\n" + table + "\n\n" + READING + "\n")
        text = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
        if SECTION in text:
            head, rest = text.split(SECTION, 1)
            nxt = rest.find("\n## ")
            text = head + body + (rest[nxt:] if nxt >= 0 else "")
        else:
            text = text.rstrip() + "\n\n" + body
        DOC.write_text(text)
        print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
