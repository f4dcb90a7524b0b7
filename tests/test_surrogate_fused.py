"""The fused C kernel for mean thrust (finsim.surrogate.fused) against the current paths.

Bound: 1e-6 N absolute plus 1e-6 relative on mean thrust. Both sides are float32
recurrences over 50 steps that differ in summation order (MKL's GEMM against the
kernel's FMA chain) and in tanh / sigmoid (torch's against a rational approximation
with max error 3.4e-7); float32 spacing at 1 N is 1.2e-7, and the two existing float32
paths (``"lean"`` and ``"torch"``) already differ by up to 5e-7 N on the 864-gait grid
(the kernel: 6.3e-7 N from torch there). Against ``"lean"`` the bound is doubled: both
sides carry their own deviation from the torch reference. A relative bound alone would
not do: mean thrust crosses zero inside the domain.
"""

from __future__ import annotations

import numpy as np
import pytest

from finsim import gait as gait_mod
from finsim.surrogate import fused, infer
from test_surrogate_infer import untrained_model

needs_kernel = pytest.mark.skipif(not fused.available(), reason="fused LSTM kernel not built "
                                  "(finsim/surrogate/_fused_lstm.c needs a C compiler at install)")
ATOL_N, RTOL = 1e-6, 1e-6
BATCHES = (1, 3, 4, 5, 8, 17, 50, 122)  # the searchers' sizes, and both sides of the 4-gait blocks


def _in_domain(n, rng):
    return gait_mod.project_to_domain(rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(n, 4)))


@pytest.fixture(scope="module")
def untrained():
    """An untrained LSTM (seeded) with non-trivial z-scores: test_surrogate_infer's model."""
    return untrained_model()


@pytest.fixture(scope="module")
def shipped():
    from finsim.surrogate import load_default

    return load_default().with_backend("torch")


@needs_kernel
@pytest.mark.parametrize("n", BATCHES)
def test_fused_equals_torch_and_lean_on_random_gaits(untrained, shipped, n):
    rng = np.random.default_rng(n)
    for model in (untrained, shipped):
        g = _in_domain(n, rng)
        f = model.with_backend("fused").mean_thrust_n(g)
        np.testing.assert_allclose(f, model.mean_thrust_n(g), atol=ATOL_N, rtol=RTOL)
        np.testing.assert_allclose(f, model.with_backend("lean").mean_thrust_n(g), atol=2 * ATOL_N, rtol=2 * RTOL)


@needs_kernel
def test_fused_equals_torch_on_the_experimental_grid(shipped):
    g = gait_mod.experimental_grid()  # (864, 4), positive half
    assert g.shape == (864, 4)
    f = shipped.with_backend("fused").mean_thrust_n(g)
    np.testing.assert_allclose(f, shipped.mean_thrust_n(g), atol=ATOL_N, rtol=RTOL)
    np.testing.assert_allclose(f, shipped.with_backend("lean").mean_thrust_n(g), atol=2 * ATOL_N, rtol=2 * RTOL)


@needs_kernel
def test_a_gait_gets_the_same_bits_in_any_batch(shipped):
    """Every gait's arithmetic is the same FMA chain whether it sits in a 4-gait block or alone."""
    g = _in_domain(13, np.random.default_rng(1))
    model = shipped.with_backend("fused")
    whole = model.mean_thrust_n(g)
    for i in range(len(g)):
        np.testing.assert_array_equal(model.mean_thrust_n(g[i:i + 1]), whole[i:i + 1])
    np.testing.assert_array_equal(model.mean_thrust_n(g[::-1]), whole[::-1])


@needs_kernel
def test_batch_invariance_the_memo_relies_on(shipped):
    """The searchers' thrust memo (``Searcher.memo``) reuses a gait's value from another
    batch, so every block size (the 4-, 3-, 2- and 1-gait blocks and the one-gait wide
    path) must give each gait the same bits: 40 gaits split into batches of 1..12 and
    at every offset within a block."""
    g = _in_domain(40, np.random.default_rng(11))
    model = shipped.with_backend("fused")
    assert model.batch_invariant
    whole = model.mean_thrust_n(g)
    for size in range(1, 13):
        for start in range(0, size):
            parts = [model.mean_thrust_n(g[i:i + size]) for i in range(start, len(g), size)]
            np.testing.assert_array_equal(np.concatenate([whole[:start]] + parts), whole)


@needs_kernel
@pytest.mark.skipif(fused.available() and not fused.preferred(),
                    reason="kernel built without AVX-512: auto does not use it")
def test_auto_uses_the_kernel_for_means_and_lean_or_onnx_for_histories(shipped):
    auto = shipped.with_backend("auto")
    assert auto._fused is not None
    fz = shipped.with_backend("fused")
    for n in (1, 50, 122):
        g = _in_domain(n, np.random.default_rng(40 + n))
        np.testing.assert_array_equal(auto.mean_thrust_n(g), fz.mean_thrust_n(g))
    g = _in_domain(7, np.random.default_rng(3))
    np.testing.assert_array_equal(fz.thrust_history_n(g), shipped.with_backend("lean").thrust_history_n(g))


@needs_kernel
def test_kernel_rejects_mismatched_histories(shipped):
    g = _in_domain(3, np.random.default_rng(0))
    s, p = shipped.angles(g)
    kernel = fused.FusedMeanLSTM(shipped.module, shipped.zscore)
    with pytest.raises(ValueError, match="need \\(3, 50\\)"):
        kernel(g, s[:2], p)


def test_without_the_kernel_auto_falls_back_to_the_current_paths(untrained, monkeypatch):
    monkeypatch.setattr(fused, "_fused_lstm", None)
    assert not fused.available() and not fused.preferred()
    auto = untrained.with_backend("auto")
    assert auto._fused is None
    small = "onnx" if infer.onnxruntime_available() else "lean"
    for n, ref in ((1, small), (17, small), (infer.ONNX_BELOW + 3, "lean")):
        g = _in_domain(n, np.random.default_rng(60 + n))
        np.testing.assert_array_equal(auto.mean_thrust_n(g), untrained.with_backend(ref).mean_thrust_n(g))
    with pytest.raises(ValueError, match="backend = 'fused' needs the compiled kernel"):
        untrained.with_backend("fused")
    with pytest.raises(RuntimeError, match="not built"):
        fused.FusedMeanLSTM(untrained.module, untrained.zscore)


@needs_kernel
def test_kernel_motor_angles_are_motor_angles50_bit_for_bit(shipped):
    rng = np.random.default_rng(7)
    g = np.concatenate([_in_domain(60, rng), gait_mod.experimental_grid()[::5], [gait_mod.UPPER, gait_mod.LOWER],
                        [[0.0, 0.0, 0.75, -0.0625], [55.0, 55.0, 2.0, 0.125]]])
    g = g[g[:, 0] >= 0]  # positive half, as the kernel receives them
    kernel = fused.FusedMeanLSTM(shipped.module, shipped.zscore, shipped.angles)
    s, p = kernel.motor_angles(g)
    s_ref, p_ref = shipped.angles(g)
    np.testing.assert_array_equal(s, s_ref)
    np.testing.assert_array_equal(p, p_ref)
    for i in range(0, len(g), 9):  # MotorAngles50's single-gait path too
        s1, p1 = shipped.angles(g[i:i + 1])
        np.testing.assert_array_equal(kernel.motor_angles(g[i:i + 1])[0], s1)
        np.testing.assert_array_equal(kernel.motor_angles(g[i:i + 1])[1], p1)
    np.testing.assert_array_equal(kernel.mean_thrust_n(g), kernel(g, s_ref, p_ref))


@needs_kernel
@pytest.mark.parametrize("name", ["hjps", "gps"])
def test_searchers_give_the_same_gaits_and_losses_with_the_kernel(shipped, monkeypatch, name):
    """End to end: the pattern searches take the same steps; losses move by float32 rounding only.

    Bound 1e-6 absolute plus 1e-6 relative on the loss: the loss carries the thrust's own
    rounding (~4e-7 N, see the module docstring), which a relative bound alone would
    magnify where the thrust loss is small. (Swapping the existing torch and lean/onnx
    paths moves these losses by up to 4e-7 too.) MC and map pick among near-ties and can
    pick another gait on any float change, so they are not compared gait for gait.
    """
    from finsim.controllers.inverse import make_searcher

    with_kernel = shipped.with_backend("fused")
    monkeypatch.setattr(fused, "available", lambda: False)
    current = shipped.with_backend("auto")  # the paths auto chose before the kernel
    assert current._fused is None
    rng = np.random.default_rng(11)
    for _ in range(6):
        target = rng.uniform(-0.8, 0.8)
        start = _in_domain(1, rng)[0]
        a = make_searcher(name, current).search(target, start, 0.95, 0.05)
        b = make_searcher(name, with_kernel).search(target, start, 0.95, 0.05)
        np.testing.assert_array_equal(b.gait, a.gait)
        np.testing.assert_allclose(b.loss, a.loss, rtol=1e-6, atol=1e-6)
