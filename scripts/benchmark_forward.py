"""Benchmark the LSTM forward model: microseconds per gait of ``mean_thrust_n``.

Runs every backend (the model's torch ``nn.LSTM`` path, the lean recurrence,
onnxruntime, the fused C kernel and ``auto``) at the batch sizes the searchers use
(1, 8, 17, 50, 122) on one core (``torch.set_num_threads(1)``, one-thread BLAS and
onnxruntime) and reports the median and the 99th percentile per gait over repeated
calls. The time is the whole ``mean_thrust_n`` call: validation, symmetry fold, motor
histories and network. Reference, in the same run: a plain ``torch.nn.LSTM(6, 100)``
forward at batch 50 (the recurrence alone, no inputs, head or fold). At each batch size
the paths are called in turn, one call each per round, so that every one of them sees
the same load on a shared machine.
Budget (issue 13): <= 40 us per gait at batch 50, <= 100 us at batch 1, and at most
0.75x the plain ``nn.LSTM`` at batch 50.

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
from finsim.surrogate import DEFAULT_LSTM, load  # noqa: E402
from finsim.surrogate import fused  # noqa: E402
from finsim.surrogate.infer import MotorAngles50, onnxruntime_available  # noqa: E402
from finsim.threads import one_torch_thread  # noqa: E402

BATCHES = (1, 8, 17, 50, 122)
ANGLES = "motor angles (`MotorAngles50`, numpy)"
REF = "plain `torch.nn.LSTM(6, 100)` forward (reference)"
SECTION = "## Forward models (LSTM inference)"
READING = """Reading. `auto` now sends every mean-thrust call to the fused C kernel
(`finsim/surrogate/fused.py`, `_fused_lstm.c`) when it is built, and otherwise keeps
the earlier choice (onnx below batch 100, lean above); thrust histories are unchanged.
One call is one pass in C: MotorAngles50's interpolation (the same float64 arithmetic,
bit for bit), the input projection (static kinematics x W once per gait, the two angle
columns per step as the accumulators' start value), then per step the recurrent product
with the 80 gate columns of 4 gaits held in 20 AVX-512 registers through all K = 100
terms (each 32 kB weight block stays in L1 while every gait uses it), and one pass of
gates and cell update per gait; the head is applied to the mean hidden state. float32,
one thread, the GIL released; buffers are kept per batch size, so a call allocates only
its (n,) result.

Where the time goes (kernel alone, minimum over repeated calls, load 1-3): at batch 50
~33 us per gait, of which the recurrent product ~28 (4.0 MFLOP per gait at ~145
GFLOP/s; a register-only FMA loop reaches 166-187 GFLOP/s on this core) and gates, cell
update and input projection ~5. At batch 1 ~62 us: W_hh (160 kB) does not fit the
48 kB L1, so every step streams it from L2 (~1.25 us a step); a lone gait therefore uses
one 25-register row over all 400 columns, which the prefetcher streams best (66 -> 62
us). The Python part (validation, fold) adds ~5 us at batch 1 and < 1 us per gait at 50.

Steps, each measured against the one before (kernel alone, minimum, same loads): the
first version (448 columns padded to 16-unit blocks [i f o g], gates on registers,
`vdivps`) ran 42-45 us per gait at batch 50 and 80-85 at batch 1; rcp14 + one Newton
step for the reciprocal in tanh: 38 and 65; the unpadded 400-column layout in 80-column
blocks kept in L1: 33 at 50; MotorAngles50 in C: 1.5-1.8 us at batch 1 against ~20 for
numpy (the motor row above); remainders of 2 and 3 gaits in the L1 blocks instead of
lone rows: whole call 35.2 -> 33.4 at 50. Not tried: numba (its loops would
need a vectorised tanh, i.e. SVML, another package, and give no hold on register
blocking; the C file needs only the compiler that setuptools already drives).

Accuracy: tanh is Eigen's rational approximation (max error 3.4e-7), sigmoid(x) =
0.5 tanh(x / 2) + 0.5 with the 1/2 folded exactly into the i, f, o weights. On the
864-gait grid the kernel is within 6.3e-7 N of the torch reference (the lean path:
5.0e-7); `tests/test_surrogate_fused.py` holds it to 1e-6 N + 1e-6 relative, and HJPS
and GPS take the same gaits as before with losses within 1e-6.

Build: `pyproject.toml` declares the extension (optional, `-O3 -march=native`: it is
built where it runs; setuptools calls the `ext-modules` table experimental). Without a
C compiler the install still succeeds, the kernel's tests skip with the reason and
`auto` falls back. Built without AVX-512 the kernel is correct but slow (its 64-byte
vectors spill: 200 us per gait at batch 50 built for x86-64-v2, 400 for v3, in
development runs), so `auto` uses it only when the module says `SIMD == "avx512"`; an
AVX2 variant with 8-wide blocks is not written. onnxruntime sessions now run with spinning off and one intra-op
thread unless `threads` asks for more. The machine was shared with other jobs (load
average in the header line), which inflates medians and most p99s; the paths are
called in turn within each batch size, so they are comparable within a column."""
DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def _stats_us_per_gait(times, n) -> tuple[float, float]:
    t = np.asarray(times) * 1e6 / n
    return float(np.median(t)), float(np.percentile(t, 99))


def interleaved_us_per_gait(fns: dict, n: int, min_time_s: float = 1.5, min_reps: int = 200) -> dict:
    """``{name: (median, p99)}`` us per gait of each ``fns[name]()`` (a call on ``n`` gaits).

    One repetition calls every function once, in turn, so that a change of load on the
    shared machine (other jobs starting or stopping) falls on all of them alike; the
    first round is a warm-up (buffers, onnx sessions).
    """
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    start = time.perf_counter()
    while len(times[next(iter(fns))]) < min_reps or time.perf_counter() - start < min_time_s:
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: _stats_us_per_gait(t, n) for name, t in times.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="update the section in docs/benchmarks.md")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    one_torch_thread()
    rng = np.random.default_rng(args.seed)
    model = load(DEFAULT_LSTM, kind="lstm", backend="torch")
    load_start = os.getloadavg()[0]
    backends = (["torch", "lean"] + (["onnx"] if onnxruntime_available() else [])
                + (["fused"] if fused.available() else []) + ["auto"])
    gaits = {n: gait_mod.project_to_domain(rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(n, 4)))
             for n in BATCHES}
    # the reference: a plain nn.LSTM(6, 100), time-major (50 steps, batch 50, 6), one thread
    ref_lstm = torch.nn.LSTM(6, 100).eval()
    x50 = torch.randn(50, 50, 6)
    rows = {}
    for n in BATCHES:
        g = gaits[n]
        fns = {b: (lambda m=model.with_backend(b): m.mean_thrust_n(g)) for b in backends}
        fns[ANGLES] = lambda a=MotorAngles50(): a(g)
        if n == 50:
            fns[REF] = lambda: ref_lstm(x50)
        with torch.inference_mode():
            for name, stats in interleaved_us_per_gait(fns, n).items():
                rows[(name, n)] = stats
    auto50, ref50 = rows[("auto", 50)], rows[(REF, 50)]
    names = backends + [ANGLES, REF]
    lines = ["| path | " + " | ".join(f"batch {n}" for n in BATCHES) + " |",
             "|---|" + "---:|" * len(BATCHES)]
    for b in names:
        label = f"`mean_thrust_n`, backend `{b}`" if b in backends else b
        cells = [f"{rows[(b, n)][0]:.1f} ({rows[(b, n)][1]:.1f})" if (b, n) in rows else "" for n in BATCHES]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append(f"| ratio `auto` / reference | | | | {auto50[0] / ref50[0]:.2f} ({auto50[1] / ref50[1]:.2f}) | |")
    table = "\n".join(lines)
    cpu = platform.processor() or platform.machine()
    env = (f"{cpu}, torch {torch.__version__}, 1 thread, fused kernel "
           f"{'built' if fused.available() else 'not built'}; median (p99) of repeated calls, us per gait; "
           f"load average {load_start:.1f} on 2 cores at the start")
    print(env)
    print(table)
    at1, at50 = rows[("auto", 1)][0], rows[("auto", 50)][0]
    print(f"targets: batch 50 <= 40 us: {at50:.1f} ({'met' if at50 <= 40 else 'NOT met'}); "
          f"batch 1 <= 100 us: {at1:.1f} ({'met' if at1 <= 100 else 'NOT met'}); "
          f"<= 0.75x plain nn.LSTM at 50: {auto50[0] / ref50[0]:.2f}x "
          f"({'met' if auto50[0] <= 0.75 * ref50[0] else 'NOT met'})")
    if args.write:
        body = (f"{SECTION}\n\n`python scripts/benchmark_forward.py --write` ({env}). Whole "
                "`mean_thrust_n` call: validation, symmetry fold, motor histories, network. "
                "Budget: <= 40 us/gait at batch 50, <= 100 us at batch 1, <= 0.75x a plain "
                "`nn.LSTM(6, 100)` at batch 50 in the same run. The motor row is the "
                "numpy input-history part alone (the fused path computes it in C).\n\n" + table + "\n\n" + READING + "\n")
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
