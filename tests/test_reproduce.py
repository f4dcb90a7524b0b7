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
    for name in ("fig3_stroke_pitch.png", "fig4_lstm_thrust.png", "synthetic/fig5_synthetic.png",
                 "closed_loop/fig6_position_thrust.png", "closed_loop/fig7_losses_per_weight.png",
                 "tank_mean_thrust.png"):
        assert (out / name).stat().st_size > 0
    # provenance and the latency pass
    assert "Versions: finsim" in summary and "mujoco" in summary and "Commit:" in summary
    assert "`finsim reproduce --out" in summary and "--quick`" in summary
    assert "## Search latency" in summary and "| mc |" in summary


def test_reproduce_bad_size_fails_before_running(tmp_path):
    out = tmp_path / "never"
    assert main(["reproduce", "--out", str(out), "--targets", "0"]) == 2
    assert not out.exists()


def test_reproduction_is_deterministic_apart_from_the_timing_columns(tmp_path, monkeypatch):
    monkeypatch.setenv("FINSIM_NO_PROGRESS", "1")
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        assert main(["reproduce", "--out", str(out), "--quick", "--workers", "1",
                     "--plant", "point-mass"]) == 0

    def table(path):
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        drop = {i for i, c in enumerate(rows[0]) if c in ("search_ms", "median_ms", "max_ms")}
        return [[v for i, v in enumerate(r) if i not in drop] for r in rows]

    for rel in ("closed_loop/closed_loop.csv", "synthetic/synthetic.csv", "synthetic/summary.csv"):
        a, b = table(outs[0] / rel), table(outs[1] / rel)
        assert len(a) > 1 and a == b, rel


def test_reproduce_refuses_an_earlier_run_without_overwrite(tmp_path, monkeypatch):
    monkeypatch.setenv("FINSIM_NO_PROGRESS", "1")
    out = tmp_path / "r"
    args = ["reproduce", "--out", str(out), "--quick", "--workers", "1", "--plant", "point-mass",
            "--targets", "1"]
    assert main(args) == 0
    assert main(args) == 2  # results are never silently overwritten
    assert main(args + ["--overwrite"]) == 0
