"""Smoke test of the main job at tiny sizes (`finsim reproduce --quick`)."""

from __future__ import annotations

import csv

from finsim.cli import main


def test_reproduce_quick_writes_every_result(tmp_path, monkeypatch):
    monkeypatch.setenv("FINSIM_NO_PROGRESS", "1")
    out = tmp_path / "results"
    assert main(["reproduce", "--out", str(out), "--quick", "--workers", "1", "--plant", "point-mass"]) == 0
    summary = (out / "summary.md").read_text()
    for heading in ("## Run time", "## Virtual tank", "## Forward models", "## Synthetic benchmark",
                    "## Closed loop"):
        assert heading in summary
    assert "(0.157)" in summary  # Table 3 beside the paper's GPS thrust loss
    with open(out / "closed_loop" / "closed_loop.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 1 + 2 * 1 * 2 * 3  # header + searchers x weights x targets x cycles
    for name in ("closed_loop/closed_loop_fig5.png", "closed_loop/closed_loop_fig6.png",
                 "synthetic/synthetic.png", "tank_mean_thrust.png"):
        assert (out / name).stat().st_size > 0


def test_reproduce_bad_size_fails_before_running(tmp_path):
    out = tmp_path / "never"
    assert main(["reproduce", "--out", str(out), "--targets", "0"]) == 2
    assert not out.exists()
