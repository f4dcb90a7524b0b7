"""``finsim synthetic``: request sequences and a small end-to-end run on the toy model."""

from __future__ import annotations

import argparse
import csv

import numpy as np
import pytest

from finsim.cli import synthetic as synthetic_cli
from finsim.experiment import synthetic
from finsim.surrogate import resolve_forward_model


def test_requests_stay_in_range_with_bounded_steps():
    for dt in synthetic.DT_MAX_N:
        r = synthetic.synthetic_requests(dt, 100, np.random.default_rng(3))
        assert r.shape == (100,)
        assert r.min() >= synthetic.REQUEST_MIN_N and r.max() <= synthetic.REQUEST_MAX_N
        assert np.max(np.abs(np.diff(r))) <= dt + 1e-12


def test_reflection_keeps_large_steps_spread_over_the_range():
    r = synthetic.synthetic_requests(1.0, 2000, np.random.default_rng(0))
    # reflected steps keep the requests spread: both ends of the range are visited
    assert np.mean(r < 0.4) > 0.1 and np.mean(r > 1.0) > 0.1


def test_datasets_are_seeded_and_ten():
    a, b, c = synthetic.datasets(5), synthetic.datasets(5), synthetic.datasets(6)
    assert [d for d, _ in a] == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    for (_, x), (_, y), (_, z) in zip(a, b, c):
        np.testing.assert_array_equal(x, y)
        assert not np.array_equal(x, z)


@pytest.mark.parametrize("dt", [0.0, -0.1, 1.5, float("nan")])
def test_bad_dt_max_is_value_error(dt):
    with pytest.raises(ValueError, match="dt_max_n"):
        synthetic.synthetic_requests(dt, 10, np.random.default_rng(0))


def _args(tmp_path, **kw):
    parser = argparse.ArgumentParser()
    synthetic_cli.add_arguments(parser)
    argv = ["--model", "analytic", "--searchers", "mc,gps,map", "--n-requests", "3",
            "--out", str(tmp_path)]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return parser.parse_args(argv)


def test_run_writes_csv_figure_and_chains_gaits(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FINSIM_NO_PROGRESS", "1")
    assert synthetic_cli.run(_args(tmp_path)) == 0
    with open(tmp_path / "synthetic.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 3 * 10 * 3  # searchers x weights x data sets x requests
    assert list(rows[0]) == synthetic.CSV_COLUMNS
    assert (tmp_path / "fig5_synthetic.png").stat().st_size > 10_000
    assert "| gps |" in capsys.readouterr().out
    for r in rows:
        assert float(r["w_k"]) == pytest.approx(1 - float(r["w_t"]))
        assert float(r["loss"]) == pytest.approx(
            float(r["w_t"]) * float(r["thrust_loss_n"]) + float(r["w_k"]) * float(r["kinematic_loss"]))
    # the first request of a chain is measured from INITIAL_GAIT, the next from the answer
    first = [r for r in rows if r["request"] == "0" and r["searcher"] == "gps"][0]
    g0 = np.array([float(first[c]) for c in synthetic.gait_mod.COLUMNS])
    lk0 = synthetic.gait_mod.kinematic_loss(synthetic.INITIAL_GAIT, g0)[0]
    assert float(first["kinematic_loss"]) == pytest.approx(lk0)
    second = [r for r in rows if r["request"] == "1" and r["searcher"] == "gps"
              and r["dataset"] == first["dataset"] and r["w_t"] == first["w_t"]][0]
    g1 = np.array([float(second[c]) for c in synthetic.gait_mod.COLUMNS])
    assert float(second["kinematic_loss"]) == pytest.approx(
        synthetic.gait_mod.kinematic_loss(g0, g1)[0])


def test_run_rejects_bad_flags(tmp_path):
    with pytest.raises(ValueError, match="searcher"):
        synthetic_cli.run(_args(tmp_path, searchers="gps,anneal"))
    with pytest.raises(ValueError, match="weights"):
        synthetic_cli.run(_args(tmp_path, weights="1.5"))
    with pytest.raises(ValueError, match="--model"):
        resolve_forward_model(str(tmp_path / "missing.pt"), "--model")
