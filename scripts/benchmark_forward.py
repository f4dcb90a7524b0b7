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
from finsim.threads import one_torch_thread  # noqa: E402

BATCHES = (1, 8, 50, 500)
SECTION = "## Forward models (LSTM inference)"
READING = """Reading. **Batch 1: met** (`auto` = `onnx`, ~131-135 us against 150). The onnx
mean-thrust path runs a folded graph (z-scores in the weights, time-major input, the
cycle mean before the head: one LSTM node, no transposes or normalisation nodes)
through IOBinding on numpy buffers bound once per batch size; in the same run that cut
the session call from ~112 to ~100 us at batch 1 and the whole call from ~158 to
~134 us (batch 8: ~82 to ~69 us per gait). Of the remaining ~134 us, onnxruntime is
~100 (50 steps at ~2 us), the motor angles ~20 and validation and copies ~15. Session
options made no difference: onnxruntime already defaults to ORT_ENABLE_ALL and
sequential execution, and one intra-op thread is set.

With the folded graph onnxruntime is also the faster path up to batch ~100 (equal to
lean there; lean wins at 200 and 500), so `auto` uses it below batch 100.

**Batch 50: not met** (~54-58 us minimum against 40, `onnx` a few us under `lean`). Per gait
and step the recurrence is one (batch x 107) @ (107 x 400) float32 product plus the
gate nonlinearities and the cell update. The product alone costs ~26 us per gait
(50 steps x 26 us / 50 gaits: 4.3 MFLOP per gait at ~165 GFLOP/s, about the AVX-512
float32 peak of one core of this Xeon), and the motor angles ~4 us, so 30 of the 40 us
go before any gate math. The gates and cell update cost ~30 us more as 6 torch ops per
step, and onnxruntime's fused LSTM kernel is no faster in total. Meeting 40 would need
the gate math at <= 10 us per gait: a compiled fused cell kernel (numba or a C
extension would add a build dependency; `torch.compile` took 48 s to compile and ran a
slower step). Lower precision (bf16/AMX) would break the 1e-5 parity. Tried and not
kept, measured in the same run: one sigmoid over all four gates (g rows scaled by 2,
tanh(a) = 2 sigmoid(2a) - 1) saved ~3 us per gait, inside the noise, and used up the
1e-5 parity margin (1.0e-5 at batch 50); a feature-major layout (contiguous gate
blocks) was no faster; numpy/OpenBLAS, `F.linear`, a transposed product and K = 128
padding were slower in earlier runs. Figures measured while other jobs ran (load
average in the header line) are inflated; the minimum in brackets is the better guide
to the cost on an idle core."""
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
    one_torch_thread()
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
