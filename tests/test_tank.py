"""Virtual tank: generation, deterministic file, loaders and their errors."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from finsim import gait, hydro, motor, tank

GAITS = np.array([[40.0, 32.0, 1.25, 0.0625], [25.0, 15.0, 1.5, 0.0], [55.0, 15.0, 1.0, 0.125]])
CFG = tank.TankConfig(n_cycles=2)


@pytest.fixture(scope="module")
def small():
    return tank.run_tank(gaits=GAITS, seed=0, config=CFG)


def test_shapes_and_mean_thrust(small):
    assert small.gaits.shape == (3, 4)
    for name in tank.HISTORY_FIELDS:
        assert getattr(small, name).shape == (3, 2, 50)
    np.testing.assert_allclose(small.mean_thrust_n, small.thrust_n.mean(axis=(1, 2)))
    assert np.all(small.mean_thrust_n > 0.1)


def test_noise_free_tank_reproduces_the_physics():
    # no noise, no cycle gain, a load cell far faster than the flapping: the recorded
    # histories are the motor histories and the blade-element thrust at phases j / 50
    cfg = tank.TankConfig(n_cycles=2, angle_noise_deg=0.0, load_cell_noise_n=0.0,
                          cycle_gain_std=0.0, load_cell_cutoff_hz=1e9)
    d = tank.run_tank(gaits=GAITS, seed=0, config=cfg)
    h = motor.DEFAULT_MOTOR.histories(GAITS, samples_per_cycle=50, n_cycles=2)
    thrust, power = hydro.thrust_from_histories(h)
    np.testing.assert_allclose(d.stroke_deg.reshape(3, -1), h.stroke_deg, atol=1e-9)
    np.testing.assert_allclose(d.pitch_deg.reshape(3, -1), h.pitch_deg, atol=1e-9)
    np.testing.assert_allclose(d.thrust_n.reshape(3, -1), thrust, rtol=1e-6, atol=1e-9)
    # power is bin-averaged: the mean equals the mean of the fine (200 per cycle) power
    fine = motor.DEFAULT_MOTOR.histories(GAITS, samples_per_cycle=200, n_cycles=2)
    np.testing.assert_allclose(d.power_w.mean(axis=(1, 2)),
                               hydro.thrust_from_histories(fine)[1].mean(1), rtol=1e-12)


def test_low_pass_step_response_closed_form():
    tau, dt = 0.01, 0.002
    x = np.ones((1, 50))
    x[0, 0] = 0.0
    y = tank._low_pass(x, np.array([dt]), tau)
    k = np.arange(1, 50)
    np.testing.assert_allclose(y[0, 1:], 1.0 - np.exp(-k * dt / tau), rtol=1e-12)


def test_file_round_trip(small, tmp_path):
    p = tank.save(small, tmp_path / "t.npz")
    d = tank.load(p)
    for name in ("gaits",) + tank.HISTORY_FIELDS:
        np.testing.assert_array_equal(getattr(d, name), getattr(small, name))
    assert d.seed == 0 and d.sha256() == small.sha256()
    assert d.metadata["fin"] == dataclasses.asdict(hydro.DEFAULT_FIN)
    assert d.metadata["load_cell_cutoff_hz"] == 15.0
    assert d.metadata["schema_version"] == tank.SCHEMA_VERSION
    assert d.source == str(p)


def test_same_seed_identical_file_other_seed_other_noise(small, tmp_path):
    a = tank.save(small, tmp_path / "a.npz")
    b = tank.save(tank.run_tank(gaits=GAITS, seed=0, config=CFG), tmp_path / "b.npz")
    assert a.read_bytes() == b.read_bytes()
    other = tank.run_tank(gaits=GAITS, seed=1, config=CFG)
    assert other.sha256() != small.sha256()
    # only the noise differs: the difference of two draws has std sqrt(2) * 0.3 deg
    # (300 samples: the std estimate is within 15 % at better than 4 sigma)
    diff_std = np.std(other.stroke_deg - small.stroke_deg)
    assert diff_std == pytest.approx(np.sqrt(2) * CFG.angle_noise_deg, rel=0.15)
    # cycle-to-cycle variation is small: per-cycle means within 10 % of the gait mean
    cyc = small.thrust_n.mean(axis=2)
    assert np.all(np.abs(cyc / small.mean_thrust_n[:, None] - 1) < 0.1)


def test_hash_depends_on_numbers_only(small):
    changed = dataclasses.replace(small, thrust_n=small.thrust_n.copy())
    assert changed.sha256() == small.sha256()
    changed.thrust_n[0, 0, 0] += 1e-12
    assert changed.sha256() != small.sha256()
    assert dataclasses.replace(small, source="x", metadata={}).sha256() == small.sha256()


def _arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("edit, match", [
    (lambda a: a.pop("thrust_n"), r"missing array 'thrust_n'"),
    (lambda a: a.update(pitch_deg=a["pitch_deg"][:, :, :40]), r"pitch_deg has shape \(3, 2, 40\)"),
    (lambda a: a.update(gaits=a["gaits"][:, :3]), r"gaits has dtype float64 shape \(3, 3\)"),
    (lambda a: a["stroke_deg"].__setitem__((1, 0, 7), np.nan), r"stroke_deg\[1, 0, 7\] = nan"),
    (lambda a: a.update(schema_version=np.array(2)), r"schema_version = 2"),
    (lambda a: a.update(metadata_json=np.array("{not json")), r"metadata_json"),
    (lambda a: a["gaits"].__setitem__((0, 2), 5.0), r"field gaits: .*flap_freq_hz = 5"),
])
def test_bad_npz_errors_name_file_and_field(small, tmp_path, edit, match):
    good = tank.save(small, tmp_path / "good.npz")
    arrays = _arrays(good)
    edit(arrays)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(tank.TankDataError, match=match) as info:
        tank.load(bad)
    assert str(bad) in str(info.value)


def test_unreadable_and_missing_files(tmp_path):
    p = tmp_path / "junk.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(tank.TankDataError, match="not a readable .npz"):
        tank.load(p)
    with pytest.raises(FileNotFoundError):
        tank.load(tmp_path / "none.npz")
    q = tmp_path / "data.txt"
    q.write_text("x")
    with pytest.raises(tank.TankDataError, match="unknown tank data format"):
        tank.load(q)


def test_csv_round_trip(small, tmp_path):
    p = tank.write_csv(small, tmp_path / "t.csv")
    d = tank.load(p)
    for name in ("gaits",) + tank.HISTORY_FIELDS:
        np.testing.assert_array_equal(getattr(d, name), getattr(small, name))
    assert d.sha256() == small.sha256()
    # rows in any order, power optional
    lines = p.read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h != "power_w"]
    body = [",".join(r.split(",")[i] for i in keep) for r in lines[1:]][::-1]
    q = tmp_path / "shuffled.csv"
    q.write_text("\n".join([",".join(header[i] for i in keep)] + body) + "\n")
    d2 = tank.load(q)
    assert d2.power_w is None
    np.testing.assert_array_equal(d2.thrust_n, small.thrust_n)


def _csv_lines(small, tmp_path):
    return tank.write_csv(small, tmp_path / "src.csv").read_text().splitlines()


def with_cell(lines, row, column, value):
    """CSV ``lines`` with the cell ``column`` of line index ``row`` set to ``value``."""
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(column)] = value
    return lines[:row] + [",".join(cells)] + lines[row + 1:]


def test_csv_errors_name_file_and_field(small, tmp_path):
    lines = _csv_lines(small, tmp_path)
    header = lines[0].split(",")

    def write(name, rows):
        p = tmp_path / name
        p.write_text("\n".join(rows) + "\n")
        return p

    # missing column
    j = header.index("pitch_amp_deg")
    rows = [",".join(c for i, c in enumerate(r.split(",")) if i != j) for r in lines]
    p = write("missing.csv", rows)
    with pytest.raises(tank.TankDataError, match=r"missing CSV column 'pitch_amp_deg'") as info:
        tank.load(p)
    assert str(p) in str(info.value)
    # inconsistent gait within a gait_id
    rows = with_cell(lines, 5, "flap_freq_hz", "1.5")
    with pytest.raises(tank.TankDataError, match=r"line 6, column 'flap_freq_hz' = 1.5 differs"):
        tank.load(write("inconsistent.csv", rows))
    # wrong sample count: drop one sample
    with pytest.raises(tank.TankDataError, match=r"cycle 0 has 49 samples .* expected 50"):
        tank.load(write("short.csv", lines[:10] + lines[11:]))
    # sample index out of range
    rows = with_cell(lines, 3, "sample", "50")
    with pytest.raises(tank.TankDataError, match=r"column 'sample' = 50; expected 0..49"):
        tank.load(write("range.csv", rows))
    # a non-number and an unknown column
    rows = with_cell(lines, 2, "thrust_n", "abc")
    with pytest.raises(tank.TankDataError, match=r"line 3, column 'thrust_n': 'abc' is not a number"):
        tank.load(write("nan.csv", rows))
    with pytest.raises(tank.TankDataError, match=r"unknown CSV column 'torque'"):
        tank.load(write("unknown.csv", [lines[0] + ",torque"] + [r + ",0" for r in lines[1:]]))
    # duplicate row
    with pytest.raises(tank.TankDataError, match=r"appears 2 times"):
        tank.load(write("dup.csv", lines + [lines[1]]))


def test_example_csv_loads():
    from pathlib import Path
    p = Path(__file__).parent / "data" / "tank_example.csv"
    d = tank.load(p)
    assert d.n_gaits == 2 and d.n_cycles == 2 and d.power_w is not None
    gait.check_gaits(d.gaits)


def test_default_data_refuses_a_foreign_cache_file(small, tmp_path, monkeypatch):
    monkeypatch.setenv("FINSIM_CACHE", str(tmp_path))
    assert tank.default_path(3) == tmp_path / "tank_v1_seed3.npz"
    tank.save(small, tank.default_path(0))  # 3 gaits, not the 864-gait set
    with pytest.raises(tank.TankDataError, match="delete the file to regenerate"):
        tank.default_data(0)


def test_config_and_seed_validation():
    with pytest.raises(ValueError, match="fine_samples_per_cycle"):
        tank.TankConfig(fine_samples_per_cycle=120)
    with pytest.raises(ValueError, match="load_cell_cutoff_hz"):
        tank.TankConfig(load_cell_cutoff_hz=0.0)
    with pytest.raises(ValueError, match="seed"):
        tank.run_tank(gaits=GAITS, seed=-1, config=CFG)


def test_cli_writes_file(tmp_path, monkeypatch):
    monkeypatch.setattr(tank, "run_tank", lambda seed, progress: tank.TankData(
        gaits=GAITS, stroke_deg=np.zeros((3, 1, 50)), pitch_deg=np.zeros((3, 1, 50)),
        thrust_n=np.ones((3, 1, 50)), power_w=np.ones((3, 1, 50)), seed=seed))
    from finsim import cli
    out = tmp_path / "cli.npz"
    assert cli.main(["tank", "--out", str(out), "--seed", "4", "--no-progress"]) == 0
    assert tank.load(out).seed == 4


def test_loader_robustness(tmp_path):
    """A .npy under a .npz name, a spreadsheet BOM, blank lines and a mistyped cycle."""
    p = tmp_path / "x.npz"
    with open(p, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(tank.TankDataError, match="single array"):
        tank.load(p)
    example = Path(__file__).parent / "data" / "tank_example.csv"
    text = example.read_text()
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    np.testing.assert_array_equal(tank.load(bom).thrust_n, tank.load(example).thrust_n)
    lines = text.splitlines()
    blank = tmp_path / "blank.csv"
    bad = with_cell(lines, 5, "gait_id", "x")
    blank.write_text("\n".join([bad[0], "", ""] + bad[1:]) + "\n")
    with pytest.raises(tank.TankDataError, match=r"line 8, column 'gait_id'"):  # 6 + 2 blank lines
        tank.load(blank)
    huge = tmp_path / "huge.csv"
    huge.write_text("\n".join(with_cell(lines, 1, "cycle", "100000000")) + "\n")
    with pytest.raises(tank.TankDataError, match=r"largest 'cycle' = 100000000 on line 2"):
        tank.load(huge)
