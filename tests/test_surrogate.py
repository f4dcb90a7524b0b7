"""Forward-model training, checkpoints and the forward-model protocol (tiny data, few epochs)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from finsim import gait as gait_mod
from finsim.surrogate import CheckpointError, DataMismatchWarning, load
from finsim.surrogate import checkpoint as ckpt_mod
from finsim.surrogate import data as data_mod
from finsim.surrogate import train as train_mod
from finsim.surrogate.models import LSTMThrust


def _small_gaits():
    g = gait_mod.experimental_grid()
    g = g[(g[:, 0] > 0) & (g[:, 1] > 0)]
    return g[::17]  # 37 gaits spread over the grid


@pytest.fixture(scope="module")
def tank():
    return data_mod.synthetic_tank(_small_gaits(), n_cycles=2, rng=np.random.default_rng(1))


@pytest.fixture(scope="module")
def lstm_ckpt(tank):
    ckpt, _ = train_mod.train(tank, train_mod.TrainConfig(kind="lstm", epochs=3), progress=False)
    return ckpt


@pytest.fixture(scope="module")
def dnn_ckpt(tank):
    ckpt, _ = train_mod.train(tank, train_mod.TrainConfig(kind="dnn", epochs=20), progress=False)
    return ckpt


@pytest.fixture()
def lstm_file(lstm_ckpt, tmp_path):
    return ckpt_mod.save(tmp_path / "lstm.pt", lstm_ckpt)


# -- training -------------------------------------------------------------------
@pytest.mark.parametrize("kind,epochs,inputs", [("lstm", 4, "motor"), ("lstm", 2, "tank"), ("dnn", 20, "motor")])
def test_few_epochs_lower_the_loss(tank, kind, epochs, inputs):
    cfg = train_mod.TrainConfig(kind=kind, epochs=epochs, inputs=inputs, batch_size=8)
    _, losses = train_mod.train(tank, cfg, progress=False)
    assert len(losses) == epochs
    assert losses[-1] < losses[0]


def test_training_is_deterministic_and_leaves_global_rng_alone(tank):
    cfg = train_mod.TrainConfig(kind="lstm", epochs=1, seed=5)
    state = torch.random.get_rng_state()
    a, _ = train_mod.train(tank, cfg, progress=False)
    assert torch.equal(torch.random.get_rng_state(), state)
    b, _ = train_mod.train(tank, cfg, progress=False)
    c, _ = train_mod.train(tank, train_mod.TrainConfig(kind="lstm", epochs=1, seed=6), progress=False)
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k])
    assert not torch.equal(a["state_dict"]["head.weight"], c["state_dict"]["head.weight"])


def test_checkpoint_describes_itself(lstm_ckpt, tank):
    assert lstm_ckpt["data"]["sha256"] == data_mod.tank_hash(tank)
    assert lstm_ckpt["architecture"] == {"kind": "lstm", "n_features": 6, "hidden_size": 100}
    assert lstm_ckpt["training"]["epochs"] == 3
    assert lstm_ckpt["metrics"]["train_mean_abs_error_n"] >= 0


@pytest.mark.parametrize("field,value,match", [
    ("kind", "cnn", "kind"), ("epochs", 0, "epochs"), ("lr", -1.0, "lr"),
    ("inputs", "video", "inputs"), ("batch_size", 0, "batch_size")])
def test_train_config_rejects_bad_values(field, value, match):
    kwargs = {"kind": "lstm", "epochs": 1, field: value}
    with pytest.raises(ValueError, match=match):
        train_mod.TrainConfig(**kwargs)


def test_holdout_training_excludes_holdout_gaits(tank):
    ckpt, _ = train_mod.train(tank, train_mod.TrainConfig(kind="dnn", epochs=2, holdout=True), progress=False)
    held = data_mod.holdout_mask(tank.gaits)
    assert ckpt["data"]["n_train_gaits"] == int((~held).sum())
    assert "holdout_mean_abs_error_n" in ckpt["metrics"]


# -- data -------------------------------------------------------------------------
def test_holdout_set_of_the_paper_grid():
    masks = data_mod.holdout_masks(gait_mod.experimental_grid())
    # kept: 5 stroke x 5 pitch x 5 freq x 3 offsets = 375 of 864
    assert masks["all held out"].sum() == 864 - 375
    assert masks["flap_freq_hz = 1.25"].sum() == 864 // 6
    assert masks["offset_cycles = 0"].sum() == 864 // 4
    assert masks["stroke_amp_deg = 25"].sum() == masks["pitch_amp_deg = 25"].sum() == 864 // 6


def test_zscore_round_trip_and_statistics():
    rng = np.random.default_rng(0)
    x = rng.normal([1.0, 2.0, 3.0, 4.0], [0.5, 1.0, 2.0, 0.0], size=(200, 4))
    y = rng.normal(0.3, 0.1, size=200)
    z = data_mod.ZScore.fit(x, y)
    zx = z.inputs(x)
    np.testing.assert_allclose(zx[:, :3].mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(zx[:, :3].std(0), 1, atol=1e-12)
    assert z.input_std[3] == 1.0  # zero spread keeps std 1
    np.testing.assert_allclose(z.thrust_n(z.targets(y)), y, atol=1e-12)
    back = data_mod.ZScore.from_dict(z.to_dict(), 4)
    np.testing.assert_array_equal(back.input_mean, z.input_mean)
    with pytest.raises(ValueError, match="input_std"):
        data_mod.ZScore.from_dict({**z.to_dict(), "input_std": torch.ones(3)}, 4)


def test_tank_hash_is_stable_and_sensitive(tank):
    h = data_mod.tank_hash(tank)
    assert h == data_mod.tank_hash(tank) and len(h) == 64
    other = data_mod.SyntheticTank(tank.gaits, tank.stroke_deg, tank.pitch_deg, tank.thrust_n + 1e-9)
    assert data_mod.tank_hash(other) != h


def test_tank_hash_ignores_fields_the_models_do_not_use(tank):
    import dataclasses

    @dataclasses.dataclass
    class WithPower:
        gaits: np.ndarray
        stroke_deg: np.ndarray
        pitch_deg: np.ndarray
        thrust_n: np.ndarray
        power_w: np.ndarray

    a = WithPower(tank.gaits, tank.stroke_deg, tank.pitch_deg, tank.thrust_n, np.zeros_like(tank.thrust_n))
    b = dataclasses.replace(a, power_w=np.ones_like(tank.thrust_n))
    assert data_mod.tank_hash(a) == data_mod.tank_hash(b) == data_mod.tank_hash(tank)


def test_lstm_dataset_layouts(tank):
    x, y = data_mod.lstm_dataset(tank, inputs="motor")
    assert x.shape == (len(tank.gaits), 50, 6) and y.shape == (len(tank.gaits), 50)
    np.testing.assert_allclose(y, tank.thrust_n.mean(axis=1))
    xt, yt = data_mod.lstm_dataset(tank, inputs="tank")
    assert xt.shape == (2 * len(tank.gaits), 50, 6)
    np.testing.assert_array_equal(xt[1, :, 4], tank.stroke_deg[0, 1])  # gait 0, cycle 1
    np.testing.assert_array_equal(xt[1, 0, :4], tank.gaits[0])
    with pytest.raises(ValueError, match="inputs"):
        data_mod.lstm_dataset(tank, inputs="guess")


# -- checkpoints --------------------------------------------------------------------
def test_checkpoint_round_trip_gives_same_predictions(lstm_ckpt, lstm_file, dnn_ckpt, tmp_path):
    from finsim.surrogate.infer import from_checkpoint

    g = _small_gaits()[:9]
    np.testing.assert_array_equal(load(lstm_file).thrust_history_n(g),
                                  from_checkpoint(lstm_ckpt).thrust_history_n(g))
    dnn_file = ckpt_mod.save(tmp_path / "dnn.pt", dnn_ckpt)
    np.testing.assert_array_equal(load(dnn_file, kind="dnn").mean_thrust_n(g),
                                  from_checkpoint(dnn_ckpt).mean_thrust_n(g))


def test_interrupted_save_keeps_the_old_checkpoint(lstm_ckpt, lstm_file, monkeypatch):
    before = lstm_file.read_bytes()

    def dies_half_way(obj, fh):
        fh.write(before[: len(before) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(ckpt_mod.torch, "save", dies_half_way)
    with pytest.raises(KeyboardInterrupt):
        ckpt_mod.save(lstm_file, lstm_ckpt)
    assert lstm_file.read_bytes() == before
    assert [p.name for p in lstm_file.parent.iterdir() if p.suffix == ".tmp"] == []


def test_corrupt_checkpoint_names_the_file(lstm_file):
    data = bytearray(lstm_file.read_bytes())
    lstm_file.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(CheckpointError, match=str(lstm_file.name)):
        load(lstm_file)
    lstm_file.write_bytes(b"this is not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        load(lstm_file)


def test_checkpoint_of_another_architecture(lstm_ckpt, lstm_file, tmp_path):
    with pytest.raises(CheckpointError, match="holds a lstm model, expected dnn"):
        load(lstm_file, kind="dnn")
    small = LSTMThrust(hidden_size=50)
    bad = {**lstm_ckpt, "state_dict": small.state_dict()}  # says 100 hidden units, has 50
    path = tmp_path / "bad.pt"
    torch.save(bad, path)
    with pytest.raises(CheckpointError, match="state_dict does not fit architecture"):
        load(path)


@pytest.mark.parametrize("key", ["normalisation", "state_dict", "data"])
def test_checkpoint_missing_key(lstm_ckpt, tmp_path, key):
    path = tmp_path / "missing.pt"
    torch.save({k: v for k, v in lstm_ckpt.items() if k != key}, path)
    with pytest.raises(CheckpointError, match=f"missing.pt: missing key\\(s\\) \\['{key}'\\]"):
        load(path)


def test_checkpoint_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load(tmp_path / "nope.pt")


def test_other_data_warns_with_both_hashes(lstm_ckpt, lstm_file):
    other = "0" * 64
    with pytest.warns(DataMismatchWarning, match=f"{lstm_ckpt['data']['sha256']}.*{other}"):
        load(lstm_file, data_sha256=other)


# -- the forward-model protocol -------------------------------------------------------------
@pytest.fixture(scope="module", params=["lstm", "dnn"])
def model(request, lstm_ckpt, dnn_ckpt):
    from finsim.surrogate.infer import from_checkpoint

    return from_checkpoint(lstm_ckpt if request.param == "lstm" else dnn_ckpt)


def test_protocol_shapes(model):
    g = _small_gaits()[:5]
    assert model.mean_thrust_n(g).shape == (5,)
    assert model.thrust_history_n(g).shape == (5, 50)
    assert model.mean_thrust_n(g[0]).shape == (1,)
    assert np.all(np.isfinite(model.thrust_history_n(g)))
    np.testing.assert_allclose(model.mean_thrust_n(g), model.thrust_history_n(g).mean(axis=1), atol=1e-6)


def test_symmetry_mirrored_gait_negates_thrust_exactly(model):
    g = _small_gaits()[:6]
    mixed = np.concatenate([g[:3], gait_mod.mirror(g[3:])])
    np.testing.assert_array_equal(model.mean_thrust_n(gait_mod.mirror(g)), -model.mean_thrust_n(g))
    np.testing.assert_array_equal(model.thrust_history_n(gait_mod.mirror(g)), -model.thrust_history_n(g))
    # a mixed batch: exact per-gait symmetry; only the batch composition differs, which
    # may change float32 rounding in the matrix products (hence 1e-6 N, not bitwise)
    expect = np.concatenate([model.mean_thrust_n(g[:3]), -model.mean_thrust_n(g[3:])])
    np.testing.assert_allclose(model.mean_thrust_n(mixed), expect, atol=1e-6, rtol=0)


@pytest.mark.parametrize("bad,match", [
    ([30.0, 30.0, 2.5, 0.0], r"gaits\[1\]: flap_freq_hz = 2.5"),
    ([60.0, 30.0, 1.0, 0.0], r"gaits\[1\]: stroke_amp_deg = 60"),
    ([30.0, 30.0, 1.0, 0.2], r"offset_cycles = 0.2 cycle is outside the gait bounds \[-0.0625, 0.125\]"),
    ([30.0, np.nan, 1.0, 0.0], r"gaits\[1\]: pitch_amp_deg = nan is not finite"),
    ([30.0, -30.0, 1.0, 0.0], r"gaits\[1\].*opposite signs"),
])
def test_bounds_and_nan_raise_naming_the_gait(model, bad, match):
    g = np.array([[30.0, 30.0, 1.0, 0.0], bad])
    with pytest.raises(ValueError, match=match):
        model.mean_thrust_n(g)
    with pytest.raises(ValueError, match=match):
        model.thrust_history_n(g)


def test_dnn_history_is_the_mean_repeated(dnn_ckpt):
    from finsim.surrogate.infer import from_checkpoint

    m = from_checkpoint(dnn_ckpt)
    g = _small_gaits()[:4]
    h = m.thrust_history_n(g)
    np.testing.assert_array_equal(h, np.repeat(m.mean_thrust_n(g)[:, None], 50, axis=1))


def test_dnn_numpy_path_equals_torch_module(dnn_ckpt):
    from finsim.surrogate.infer import from_checkpoint

    m = from_checkpoint(dnn_ckpt)
    g = _small_gaits()
    with torch.inference_mode():
        zt = m.module(torch.tensor(m.zscore.inputs(g), dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(m.mean_thrust_n(g), m.zscore.thrust_n(zt), atol=1e-5)


# -- evaluation -------------------------------------------------------------------------
def test_mean_abs_error_known_answer():
    from finsim.surrogate.evaluate import mean_abs_error_n

    class Constant:
        def mean_thrust_n(self, gaits):
            return np.full(len(gaits), 0.5)

    g = _small_gaits()[:4]
    measured = np.array([0.5, 0.7, 0.2, 0.5])
    assert mean_abs_error_n(Constant(), g, measured) == pytest.approx((0.2 + 0.3) / 4, abs=1e-15)
    assert np.isnan(mean_abs_error_n(Constant(), g[:0], measured[:0]))


def test_evaluate_rows_and_markdown_block(tank, lstm_ckpt, dnn_ckpt, tmp_path):
    from finsim.surrogate import evaluate as ev

    paths = {}
    for name, ckpt in (("lstm", lstm_ckpt), ("dnn", dnn_ckpt)):
        paths[name] = ckpt_mod.save(tmp_path / f"{name}.pt", ckpt)
    for name, kind in (("lstm_h", "lstm"), ("dnn_h", "dnn")):
        ckpt, _ = train_mod.train(tank, train_mod.TrainConfig(kind=kind, epochs=1, holdout=True), progress=False)
        paths[name] = ckpt_mod.save(tmp_path / f"{name}.pt", ckpt)
    res = ev.evaluate(tank, paths["lstm"], paths["dnn"], paths["lstm_h"], paths["dnn_h"], progress=False)
    rows = res["rows"]
    n = len(tank.gaits)
    assert rows[("LSTM", "all gaits")][1] == n
    n_att = rows[("DNN", "attainable gaits")][1]
    assert n_att + rows[("DNN", "unattainable gaits")][1] == n
    # the all-gaits error is the gait-weighted mean of the two subsets
    e_all = rows[("DNN", "all gaits")][0]
    e_a, e_u = rows[("DNN", "attainable gaits")][0], rows[("DNN", "unattainable gaits")][0]
    assert e_all == pytest.approx((n_att * e_a + (n - n_att) * e_u) / n, rel=1e-12)
    assert rows[("LSTM holdout", "all held out")][1] == int(data_mod.holdout_mask(tank.gaits).sum())
    assert res["sources"]["LSTM holdout"] == "lstm_h.pt"
    md = tmp_path / "s.md"
    md.write_text(f"# T\n\nintro\n\n{ev.BEGIN}\nPREVIOUS TABLE\n{ev.END}\n\ntail\n")
    ev.write_markdown(ev.format_table(res), md)
    text = md.read_text()
    assert "PREVIOUS TABLE" not in text and text.startswith("# T\n\nintro") and text.rstrip().endswith("tail")
    assert "| LSTM | all gaits |" in text and "0.0174" in text


def test_evaluate_warns_on_checkpoints_of_other_data(tank, lstm_file, dnn_ckpt, tmp_path):
    from finsim.surrogate import evaluate as ev

    dnn = ckpt_mod.save(tmp_path / "dnn.pt", dnn_ckpt)
    other = data_mod.SyntheticTank(tank.gaits, tank.stroke_deg, tank.pitch_deg, tank.thrust_n * 1.01)
    h = data_mod.tank_hash(other)
    with pytest.warns(DataMismatchWarning, match=h):
        with pytest.raises(FileNotFoundError, match="none.pt"):
            ev.evaluate(other, lstm_file, dnn, tmp_path / "none.pt", tmp_path / "none2.pt", progress=False,
                        train_missing=False)
