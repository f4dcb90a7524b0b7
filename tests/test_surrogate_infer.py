"""Inference paths of the LSTM forward model: lean recurrence, onnxruntime, motor angles, defaults."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from finsim import gait as gait_mod
from finsim.forward import SymmetricForwardModel
from finsim.motor import DEFAULT_MOTOR
from finsim.surrogate import data as data_mod
from finsim.surrogate import infer
from finsim.surrogate.models import LSTMThrust


def _random_gaits(n, rng):
    return rng.uniform(gait_mod.LOWER, gait_mod.UPPER, size=(n, 4))


def untrained_model():
    """An untrained LSTM (seeded) with non-trivial z-scores: parity does not need training."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(3)
        module = LSTMThrust()
    z = data_mod.ZScore(np.array([27.0, 27.0, 1.4, 0.03, 0.5, -0.2]), np.array([18.0, 18.0, 0.4, 0.07, 25.0, 20.0]),
                        0.35, 0.6)
    return infer.LSTMForwardModel(module, z, backend="torch")


@pytest.fixture(scope="module")
def model():
    return untrained_model()


def test_motor_angles_equal_the_motor_model():
    rng = np.random.default_rng(0)
    g = _random_gaits(40, rng)
    g = np.concatenate([g, gait_mod.experimental_grid()[::11], [gait_mod.UPPER, gait_mod.LOWER]])
    s, p = infer.MotorAngles50()(g)
    h = DEFAULT_MOTOR.histories(g, samples_per_cycle=50)
    np.testing.assert_allclose(s, h.stroke_deg, atol=1e-9)
    np.testing.assert_allclose(p, h.pitch_deg, atol=1e-9)
    for i in range(0, len(g), 7):  # the single-gait path
        s1, p1 = infer.MotorAngles50()(g[i:i + 1])
        np.testing.assert_allclose(s1, h.stroke_deg[i:i + 1], atol=1e-9)
        np.testing.assert_allclose(p1, h.pitch_deg[i:i + 1], atol=1e-9)


@pytest.mark.parametrize("n", [1, 7, 50])
def test_lean_path_equals_nn_lstm(model, n):
    g = _random_gaits(n, np.random.default_rng(n))
    ref = model.thrust_history_n(g)
    lean = model.with_backend("lean")
    np.testing.assert_allclose(lean.thrust_history_n(g), ref, atol=1e-5, rtol=0)
    np.testing.assert_allclose(lean.mean_thrust_n(g), ref.mean(axis=1), atol=1e-5, rtol=0)
    # a second call with another batch size reuses nothing stale
    g2 = _random_gaits(n + 1, np.random.default_rng(100 + n))
    np.testing.assert_allclose(lean.mean_thrust_n(g2), model.mean_thrust_n(g2), atol=1e-5, rtol=0)


def test_torch_backend_equals_module_on_zscored_inputs(model):
    g = _random_gaits(5, np.random.default_rng(9))
    h = DEFAULT_MOTOR.histories(g, samples_per_cycle=50)
    x = model.zscore.inputs(data_mod.lstm_features(g, h.stroke_deg, h.pitch_deg))
    with torch.inference_mode():
        zt = model.module(torch.tensor(x, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(model.thrust_history_n(g), model.zscore.thrust_n(zt), atol=1e-5)


def test_onnxruntime_reproduces_torch(model):
    pytest.importorskip("onnxruntime", reason="onnxruntime not installed (extra 'onnx')")
    g = _random_gaits(33, np.random.default_rng(4))
    onnx = model.with_backend("onnx")
    np.testing.assert_allclose(onnx.thrust_history_n(g), model.thrust_history_n(g), atol=1e-5, rtol=0)
    np.testing.assert_allclose(onnx.mean_thrust_n(g[:1]), model.mean_thrust_n(g[:1]), atol=1e-5, rtol=0)


def test_export_command_writes_an_onnx_file_that_reproduces_torch(tmp_path, model):
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime not installed (extra 'onnx')")
    from finsim.surrogate import checkpoint as ckpt_mod
    from finsim.surrogate import export

    ckpt = {"format": ckpt_mod.FORMAT, "version": ckpt_mod.VERSION, "kind": "lstm",
            "architecture": model.module.architecture(), "state_dict": model.module.state_dict(),
            "normalisation": model.zscore.to_dict(), "data": {"sha256": "x"}, "training": {}, "metrics": {}}
    src = ckpt_mod.save(tmp_path / "m.pt", ckpt)
    out = export.export_onnx(src, tmp_path / "m.onnx")
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    g = _random_gaits(6, np.random.default_rng(5))
    h = DEFAULT_MOTOR.histories(g, samples_per_cycle=50)
    ang = np.stack([h.stroke_deg, h.pitch_deg], -1).astype(np.float32)
    y = sess.run(["thrust_n"], {"static": g.astype(np.float32), "angles": ang})[0]
    np.testing.assert_allclose(y, model.thrust_history_n(g), atol=1e-5, rtol=0)


def test_auto_backend_agrees_at_small_and_large_batches(model):
    auto = model.with_backend("auto")
    for n in (1, infer.ONNX_BELOW + 3):
        g = _random_gaits(n, np.random.default_rng(20 + n))
        np.testing.assert_allclose(auto.mean_thrust_n(g), model.mean_thrust_n(g), atol=1e-5, rtol=0)


def test_fast_fold_equals_the_base(model):
    rng = np.random.default_rng(2)
    g = np.concatenate([_random_gaits(10, rng), [gait_mod.LOWER, gait_mod.UPPER]])
    pos, sign = model._fold(g)
    bpos, bsign = SymmetricForwardModel._fold(model, g)
    np.testing.assert_array_equal(pos, bpos)
    np.testing.assert_array_equal(sign, bsign)
    assert pos is not g  # a copy: the caller's array is never handed on


def test_empty_batch(model):
    assert model.with_backend("lean").mean_thrust_n(np.zeros((0, 4))).shape == (0,)


def test_bad_backend_is_rejected(model):
    with pytest.raises(ValueError, match="backend = 'gpu'"):
        model.with_backend("gpu")


def test_load_default_predicts_finite_thrust():
    from finsim.surrogate import load_default, load_default_dnn

    m = load_default()
    g = np.array([[40.0, 32.0, 1.5, 0.0625], [0.0, 0.0, 1.0, 0.0], [-40.0, -32.0, 1.5, -0.0625]])
    t = m.mean_thrust_n(g)
    assert np.all(np.isfinite(t)) and t.shape == (3,)
    assert t[0] == -t[2]
    assert t[0] > 0.05  # a strong positive gait pushes forward
    assert load_default_dnn().mean_thrust_n(g[:1])[0] > 0.05


def test_onnx_sessions_do_not_spin_and_use_one_thread_unless_asked(model):
    pytest.importorskip("onnxruntime", reason="onnxruntime not installed (extra 'onnx')")
    for threads, expected in ((1, 1), (None, 1), (2, 2)):
        m = infer.LSTMForwardModel(model.module, model.zscore, backend="onnx", threads=threads)
        opts = m._session().get_session_options()
        assert opts.intra_op_num_threads == expected
        assert opts.inter_op_num_threads == 1
        assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"
        assert opts.get_session_config_entry("session.inter_op.allow_spinning") == "0"


@pytest.mark.parametrize("backend", ["lean", "torch"])
def test_a_call_runs_on_its_thread_count_and_restores_the_callers(model, backend, monkeypatch):
    seen = []
    if backend == "lean":
        lean = model.lean
        monkeypatch.setattr(model, "lean", lambda *a: (seen.append(torch.get_num_threads()), lean(*a))[1])
    else:
        raw = model.raw
        monkeypatch.setattr(model, "raw", lambda *a: (seen.append(torch.get_num_threads()), raw(*a))[1])
    prev = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        monkeypatch.setattr(model, "backend", backend)
        monkeypatch.setattr(model, "threads", 1)
        model.thrust_history_n(gait_mod.experimental_grid()[:3])
        assert seen == [1] and torch.get_num_threads() == 2
        monkeypatch.setattr(model, "threads", None)  # None: the caller's count, untouched
        model.thrust_history_n(gait_mod.experimental_grid()[:3])
        assert seen == [1, 2] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(prev)


def test_backends_share_one_onnx_export_but_not_a_fingerprint(monkeypatch):
    pytest.importorskip("onnxruntime")
    a = untrained_model()
    b = infer.LSTMForwardModel(a.module, a.zscore, backend="onnx")
    assert a.network_fingerprint() == b.network_fingerprint()
    assert a.fingerprint() != b.fingerprint()  # answers may round differently: other caches keep apart
    exports = []
    real = infer.onnx_bytes
    monkeypatch.setattr(infer, "onnx_bytes", lambda raw, *k: (exports.append(1), real(raw, *k))[1])
    monkeypatch.setattr(infer, "_ONNX_BYTES", {})
    a._session()
    b._session()
    assert exports == [1]
    # another network: its own export
    other = untrained_model()
    with torch.no_grad():
        next(other.module.parameters()).add_(1e-3)
    other._network_fingerprint = None
    assert other.network_fingerprint() != a.network_fingerprint()
