"""The closed-loop experiment: config validation, determinism, streaming CSV, summaries."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from finsim.controllers.pid import PIDConfig
from finsim import experiment as cl
from finsim.experiment.sweep import closed_loop_point
from finsim.forward import SymmetricForwardModel


class LinearForwardModel(SymmetricForwardModel):
    """Test forward model: T = 2.5 N (s + p) / 110 deg (ff / 2 Hz)^2, a ripple at 2/cycle.

    No saddle at zero amplitude (unlike a product of amplitudes), so every searcher can
    leave any gait; the ripple has zero mean, so the history's mean is the formula.
    """

    def _positive_thrust_history_n(self, g):
        mean = 2.5 * (g[:, 0] + g[:, 1]) / 110.0 * (g[:, 2] / 2.0) ** 2
        phase = np.arange(50) / 50.0
        return mean[:, None] * (1.0 + 0.3 * np.sin(4 * np.pi * phase))[None, :]


FM = LinearForwardModel()


def tiny(**kw) -> cl.ClosedLoopConfig:
    base = dict(plant="point-mass", n_targets=2, cycles_per_target=3, searchers=("mc",),
                weights=(0.95,), seed=7)
    base.update(kw)
    return cl.ClosedLoopConfig(**base)


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_csv_columns_and_same_seed_same_csv(tmp_path):
    cfg = tiny()
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    cl.run_closed_loop(cfg, "mc", 0.95, csv_path=a, forward_model=FM)
    cl.run_closed_loop(cfg, "mc", 0.95, csv_path=b, forward_model=FM)
    cl.run_closed_loop(dataclasses.replace(cfg, seed=8), "mc", 0.95, csv_path=c, forward_model=FM)
    ra, rb, rc = read_rows(a), read_rows(b), read_rows(c)
    assert tuple(ra[0]) == cl.CSV_COLUMNS
    assert len(ra) == 1 + 2 * 3
    # Every column but the wall-clock search time is bit-identical for the same seed.
    keep = [i for i, name in enumerate(cl.CSV_COLUMNS) if name != "search_ms"]
    assert [[r[i] for i in keep] for r in ra] == [[r[i] for i in keep] for r in rb]
    assert [r[2] for r in ra[1:]] != [r[2] for r in rc[1:]]  # another seed, other targets


def test_rows_are_flushed_as_they_are_made(tmp_path):
    path = tmp_path / "part.csv"
    calls = []

    def progress(n):
        calls.append(n)
        if len(calls) == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        cl.run_closed_loop(tiny(n_targets=5), "mc", 0.95, csv_path=path, forward_model=FM,
                           progress=progress)
    rows = read_rows(path)
    assert len(rows) == 1 + 4 and [int(r[0]) for r in rows[1:]] == [0, 1, 2, 3]


def test_row_bookkeeping_is_consistent(tmp_path):
    cfg = tiny(n_targets=3, cycles_per_target=4, searchers=("gps",), weights=(1.0,))
    rows = list(cl.iter_closed_loop(cfg, "gps", 1.0, forward_model=FM))
    targets = cfg.targets_m()
    for k, r in enumerate(rows):
        assert r["cycle"] == k and r["target_m"] == targets[k // 4]
        assert -1.2 <= r["thrust_request_n"] <= 1.2
        assert r["thrust_loss_n"] == pytest.approx(abs(r["thrust_request_n"] - r["thrust_pred_n"]))
        gait = [r[c] for c in ("stroke_amp_deg", "pitch_amp_deg", "flap_freq_hz", "offset_cycles")]
        # The point-mass plant applies the forward model's history: its mean is the prediction.
        assert r["thrust_applied_n"] == pytest.approx(float(FM.mean_thrust_n(np.array(gait))[0]), abs=1e-9)
        assert r["thrust_pred_n"] == pytest.approx(r["thrust_applied_n"], abs=1e-9)
    # Each cycle lasts round(1 / (ff dt)) physics steps of the gait chosen at its start.
    for r0, r1 in zip(rows, rows[1:]):
        n = round(1.0 / (r0["flap_freq_hz"] * cfg.physics_dt_s))
        assert r1["time_s"] - r0["time_s"] == pytest.approx(n * cfg.physics_dt_s)


def test_default_gains_reach_and_hold_targets():
    # 15 cycles per target, independent targets within 0.6 m of each other: reached and held.
    cfg = tiny(n_targets=3, cycles_per_target=15, target_min_m=0.4, target_max_m=1.0, target_mode="uniform",
               searchers=("gps",), weights=(1.0,))
    rows = list(cl.iter_closed_loop(cfg, "gps", 1.0, forward_model=FM))
    for t in range(3):
        last = rows[t * 15 + 10:(t + 1) * 15]
        assert max(abs(r["target_m"] - r["position_m"]) for r in last) < 0.1
    # The Kalman estimate tracks the truth better than the 2 cm sensor noise.
    err = np.array([r["estimate_m"] - r["position_m"] for r in rows[5:]])
    assert np.sqrt(np.mean(err**2)) < cfg.position_noise_m


@pytest.mark.parametrize("kw, match", [
    (dict(pid=None), "pid"),
    (dict(position_noise_m=-0.01), "position_noise_m"),
    (dict(searchers=("nope",)), "unknown searcher 'nope'"),
    (dict(plant="water-tunnel"), "unknown plant"),
    (dict(sensor_period_s=0.005, physics_dt_s=0.002), "not a whole number of physics steps"),
    (dict(weights=(1.5,)), "w_t"),
    (dict(n_targets=0), "n_targets"),
    (dict(target_min_m=5.0, target_max_m=1.0), "target_min_m"),
    (dict(initial_gait=(80.0, 10.0, 1.0, 0.0)), "initial_gait"),
])
def test_bad_config_raises(kw, match):
    with pytest.raises(ValueError, match=match):
        tiny(**kw)


def test_negative_gain_in_toml_raises_before_running(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("n_targets = 2\n[pid]\nkp_n_per_m = -1.0\n")
    with pytest.raises(ValueError, match="kp_n_per_m"):
        cl.load_config(bad)
    typo = tmp_path / "typo.toml"
    typo.write_text("[kalman]\nposition_noise = 0.1\n")
    with pytest.raises(ValueError, match="position_noise"):
        cl.load_config(typo)


def test_toml_round_trip(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('seed = 3\nplant = "point-mass"\nsearchers = ["gps", "mc"]\nweights = [1.0]\n'
                 "[pid]\nkp_n_per_m = 1.5\n[kalman]\nposition_noise_m = 0.05\n")
    cfg = cl.load_config(f)
    assert cfg.seed == 3 and cfg.searchers == ("gps", "mc") and cfg.weights == (1.0,)
    assert cfg.pid == dataclasses.replace(PIDConfig(), kp_n_per_m=1.5)
    assert cfg.kalman.position_noise_m == 0.05


def test_cli_bad_config_fails_before_writing_anything(tmp_path, capsys):
    from finsim.cli import main

    out = tmp_path / "never"
    code = main(["closed-loop", "--out", str(out), "--searchers", "gps,bogus", "--plant", "point-mass"])
    assert code == 2 and not out.exists()
    assert "bogus" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("sensor_period_s = 0.003\n")
    assert main(["closed-loop", "--out", str(out), "--config", str(bad)]) == 2 and not out.exists()


def test_table3_averages_over_weights_and_takes_worst_time():
    def s(searcher, w, lt, lk, tmax):
        return cl.RunSummary(searcher=searcher, w_t=w, plant="point-mass", n_cycles=10,
                             thrust_loss_n=lt, kinematic_loss=lk, overall_loss=w * lt + (1 - w) * lk,
                             max_search_s=tmax, median_search_s=tmax / 2, hold_error_m=0.1,
                             sim_time_s=10.0, wall_time_s=2.0, physics_steps=5000)

    t = cl.table3([s("gps", 0.9, 0.3, 4.0, 0.01), s("gps", 1.0, 0.1, 6.0, 0.02)])
    assert t["gps"]["thrust_loss_n"] == pytest.approx(0.2)
    assert t["gps"]["kinematic_loss"] == pytest.approx(5.0)
    assert t["gps"]["overall_loss"] == pytest.approx((0.9 * 0.3 + 0.1 * 4.0 + 0.1) / 2)
    assert t["gps"]["max_time_s"] == 0.02
    md = cl.table3_markdown([s("gps", 1.0, 0.1, 6.0, 0.02)])
    assert "(0.157)" in md and "(0.467)" in md


def test_grid_merges_runs_in_order_and_plots(tmp_path):
    cfg = tiny(searchers=("mc", "gps"), weights=(0.9, 1.0))
    summaries = cl.run_grid(cfg, tmp_path, workers=1, forward_model=FM, show_progress=False)
    assert [(r.searcher, r.w_t) for r in summaries] == [("mc", 0.9), ("mc", 1.0), ("gps", 0.9), ("gps", 1.0)]
    rows = read_rows(tmp_path / "closed_loop.csv")
    assert len(rows) == 1 + 4 * 6
    assert [(r[15], r[16]) for r in rows[1::6]] == [("mc", "0.9"), ("mc", "1.0"), ("gps", "0.9"), ("gps", "1.0")]
    cl.write_outputs(cfg, summaries, tmp_path)
    for name in ("fig6_position_thrust.png", "fig7_losses_per_weight.png", "closed_loop_summary.md"):
        assert (tmp_path / name).stat().st_size > 0
    assert summaries[0].physics_steps > 0 and summaries[0].sim_time_s > 0


def test_sweep_point_uses_the_gains(monkeypatch):
    from finsim.experiment import loop

    seen = {}
    real = loop.run_closed_loop

    def spy(config, searcher, w_t, **kw):
        seen.update(config=config, searcher=searcher, w_t=w_t)
        return real(config, searcher, w_t, **kw)

    monkeypatch.setattr(loop, "run_closed_loop", spy)
    point = {"kp": 1.0, "ki": 0.0, "kd": 2.0, "searcher": "gps", "w_t": 1.0, "seed": 1,
             "plant": "point-mass", "n_targets": 1, "cycles_per_target": 2, "forward_model": "analytic"}
    out = closed_loop_point(point)
    pid = seen["config"].pid
    assert (pid.kp_n_per_m, pid.ki_n_per_m_s, pid.kd_n_s_per_m) == (1.0, 0.0, 2.0)
    assert seen["searcher"] == "gps" and seen["w_t"] == 1.0 and seen["config"].seed == 1
    assert out["physics_steps"] > 0
    with pytest.raises(ValueError, match="unknown key"):
        closed_loop_point({**point, "kq": 1.0})


def test_sensor_noise_setting_reaches_the_kalman_filter():
    from finsim.experiment.config import config_from_dict

    cfg = config_from_dict({"position_noise_m": 0.2})
    assert cfg.kalman.position_noise_m == 0.2
    assert config_from_dict({"position_noise_m": 0.0}).kalman.position_noise_m == 1e-3
    # A deliberate mismatch stays as written.
    mis = config_from_dict({"position_noise_m": 0.2, "kalman": {"position_noise_m": 0.05}})
    assert (mis.position_noise_m, mis.kalman.position_noise_m) == (0.2, 0.05)


@pytest.mark.parametrize("bad", [{"weights": (0.95, 0.95)}, {"weights": (0.9, 0.9000001)},
                                 {"searchers": ("gps", "gps")}])
def test_repeated_runs_are_rejected_before_they_share_a_csv(bad):
    from finsim.experiment.config import ClosedLoopConfig

    with pytest.raises(ValueError, match="twice|equal"):
        ClosedLoopConfig(**bad)
