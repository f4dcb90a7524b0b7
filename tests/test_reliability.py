"""Nothing silently wrong, nothing lost, no traceback for a user's mistake (issue 12).

One test (or a small group) per defect of the audit, named after what it guards, in the
order of the issue; docs/reliability.md lists them with their commands.
"""

from __future__ import annotations

import errno
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from finsim.controllers.inverse import SEARCHERS, ForwardModelError, make_searcher
from finsim.controllers.inverse.analytic import AnalyticThrustModel
from finsim import cli
from finsim import tank_data
from finsim.outdir import (LOCK_NAME, MARKER_NAME, OutputDirError, OutputInUseError, claim_output_dir,
                           claim_output_file)
from finsim.surrogate import CheckpointError, load
from finsim.surrogate import train as train_mod

DATA = Path(__file__).parent / "data" / "tank_example.csv"
GAIT = (20.0, 15.0, 1.25, 0.0)


def _csv_with_thrust_cell(tmp_path: Path, value: str) -> Path:
    lines = DATA.read_text().splitlines()
    cells = lines[5].split(",")
    cells[9] = value  # thrust_n of one sample
    lines[5] = ",".join(cells)
    path = tmp_path / "tank.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


# --- 1. silent garbage ------------------------------------------------------------------
def test_tank_data_refuses_an_implausible_thrust_cell(tmp_path):
    with pytest.raises(tank_data.TankDataError, match=r"thrust_n\[.*1e\+300 is not plausible"):
        tank_data.load(_csv_with_thrust_cell(tmp_path, "1e300"))


def test_train_on_absurd_data_exits_2_and_keeps_the_old_checkpoint(tmp_path, capsys):
    out = tmp_path / "model.pt"
    out.write_bytes(b"the previous checkpoint")
    code = cli.main(["train", "lstm", "--data", str(_csv_with_thrust_cell(tmp_path, "1e300")),
                     "--epochs", "1", "--out", str(out), "--no-progress"])
    assert code == 2 and "not plausible" in capsys.readouterr().err
    assert out.read_bytes() == b"the previous checkpoint"


def test_train_with_a_huge_learning_rate_refuses_to_save(tmp_path, capsys):
    out = tmp_path / "model.pt"
    out.write_bytes(b"the previous checkpoint")
    code = cli.main(["train", "dnn", "--data", str(DATA), "--epochs", "3", "--lr", "1e12",
                     "--out", str(out), "--no-progress"])
    assert code == 2 and "diverged" in capsys.readouterr().err
    assert out.read_bytes() == b"the previous checkpoint"
    assert not (tmp_path / "loss_model.png").exists()


@pytest.fixture(scope="module")
def dnn_ckpt():
    tank = tank_data.load(DATA)
    ckpt, _ = train_mod.train(tank, train_mod.TrainConfig(kind="dnn", epochs=2), progress=False)
    return ckpt


@pytest.mark.parametrize("where,value,match", [
    ("target_mean", float("nan"), r"target_mean = nan: must be finite"),
    ("target_std", float("inf"), r"target_std = inf: must be finite"),
    ("weight", float("nan"), r"weight '.*' has \d+ non-finite value"),
])
def test_load_refuses_non_finite_statistics_and_weights(dnn_ckpt, tmp_path, where, value, match):
    ckpt = {**dnn_ckpt, "normalisation": dict(dnn_ckpt["normalisation"]),
            "state_dict": {k: v.clone() for k, v in dnn_ckpt["state_dict"].items()}}
    if where == "weight":
        name = next(iter(ckpt["state_dict"]))
        ckpt["state_dict"][name].view(-1)[0] = value
    else:
        ckpt["normalisation"][where] = value
    path = tmp_path / "bad.pt"
    torch.save(ckpt, path)  # written past checkpoint.save, which validates
    with pytest.raises(CheckpointError, match=match):
        load(path)


# --- 2. NaN from the forward model --------------------------------------------------------
class _NaNAbove(AnalyticThrustModel):
    """The toy model, NaN where flap_freq_hz > limit (NaN everywhere with limit 0)."""

    def __init__(self, limit_hz: float):
        super().__init__()
        self.limit_hz = limit_hz

    def mean_thrust_n(self, gaits):
        t = np.array(super().mean_thrust_n(gaits), dtype=float)
        t[np.asarray(gaits)[:, 2] > self.limit_hz] = np.nan
        return t


def _searcher(name, model):
    if name == "pymoo-ps":
        pytest.importorskip("pymoo")
    return make_searcher(name, model)


@pytest.mark.parametrize("name", SEARCHERS)
def test_nan_forward_model_raises_forward_model_error_in_every_searcher(name):
    with pytest.raises(ForwardModelError, match=r"_NaNAbove\.mean_thrust_n returned \d+ non-finite"):
        _searcher(name, _NaNAbove(0.0)).search(0.5, GAIT, 0.9, 0.1, rng=np.random.default_rng(0))


@pytest.mark.parametrize("name", SEARCHERS)
def test_forward_model_nan_in_part_of_the_space_is_named_not_ignored(name):
    # NaN above 1.3 Hz: every searcher's start (1.25 Hz) is finite; any step into the
    # NaN region must raise, never rank a NaN loss.
    try:
        r = _searcher(name, _NaNAbove(1.3)).search(1.0, GAIT, 1.0, 0.0, rng=np.random.default_rng(0))
    except ForwardModelError as exc:
        assert "flap_freq_hz" in str(exc)
    else:
        assert math.isfinite(r.loss) and r.gait[2] <= 1.3


# --- 3. two sweeps into one --out, duplicate rows on resume --------------------------------------
SWEEP_TOML = '[run]\nforward_model = "analytic"\nplant = "point-mass"\nn_targets = 1\ncycles_per_target = 2\n' \
             '[grid]\nkp = [1.0]\nkd = [1.0]\nsearcher = ["mc"]\n'


def test_two_sweeps_cannot_write_one_folder(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SWEEP_TOML)
    out = tmp_path / "out"
    with claim_output_dir(out, what="finsim sweep"):  # a live sweep holds the folder
        assert cli.main(["sweep", str(cfg), "--out", str(out), "--workers", "1"]) == 2
    assert "in use by another finsim run" in capsys.readouterr().err
    assert not (out / "results.jsonl").exists()


def test_sweep_resume_keeps_one_row_per_point(tmp_path):
    from finsim.experiment.sweep import parse_config, point_id, run_sweep
    from finsim.experiment.sweep.report import summarise

    config = parse_config({"run": {"function": "math:fabs"}, "grid": {"kp": [1.0, 2.0]}}, source="t")
    out = tmp_path / "o"
    out.mkdir()
    row = {"id": point_id(config.points[0]), "status": "ok", **config.points[0], "overall_loss": 1.0}
    (out / "results.jsonl").write_text((json.dumps(row) + "\n") * 2)  # two runs wrote the point
    rows = run_sweep(config, out, resume=True, show_progress=False)
    ids = [r["id"] for r in rows]
    assert len(ids) == len(set(ids)) == 2
    table = summarise([r for r in rows if r["status"] == "ok"])
    assert [t["n_seeds"] for t in table] == [1]  # one seed, reported once


# --- 4. closed-loop and synthetic overwrite, stale per-run CSVs --------------------------
SYN = ["synthetic", "--model", "analytic", "--searchers", "mc", "--weights", "1.0", "--n-requests", "2"]


def test_synthetic_refuses_an_earlier_run_without_overwrite(tmp_path, capsys):
    out = tmp_path / "syn"
    assert cli.main(SYN + ["--out", str(out)]) == 0
    before = (out / "synthetic.csv").read_bytes()
    assert cli.main(SYN + ["--out", str(out), "--seed", "1"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "synthetic.csv").read_bytes() == before
    assert cli.main(SYN + ["--out", str(out), "--seed", "1", "--overwrite"]) == 0
    assert (out / "synthetic.csv").read_bytes() != before


CL = ["closed-loop", "--plant", "point-mass", "--searchers", "mc", "--targets", "1",
      "--cycles-per-target", "2", "--workers", "1"]


def test_closed_loop_overwrite_leaves_no_stale_per_run_csvs(tmp_path, capsys):
    out = tmp_path / "cl"
    assert cli.main(CL + ["--out", str(out), "--weights", "0.9"]) == 0
    assert (out / "closed_loop_mc_wt0.9.csv").exists()
    assert cli.main(CL + ["--out", str(out), "--weights", "1.0"]) == 2
    assert "earlier run" in capsys.readouterr().err
    assert cli.main(CL + ["--out", str(out), "--weights", "1.0", "--overwrite"]) == 0
    assert not (out / "closed_loop_mc_wt0.9.csv").exists()
    assert (out / "closed_loop_mc_wt1.csv").exists()


def test_result_folder_of_other_files_is_refused_even_with_overwrite(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match="holds files finsim did not write"):
        with claim_output_dir(tmp_path, overwrite=True, what="finsim synthetic"):
            pass
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_resume_accepts_only_a_folder_of_the_same_command(tmp_path):
    with claim_output_dir(tmp_path / "o", what="finsim closed-loop") as out:
        (out / "closed_loop.csv").write_text("x\n")
    with pytest.raises(OutputDirError, match="--resume: .* holds results of 'finsim closed-loop'"):
        with claim_output_dir(tmp_path / "o", resume=True, what="finsim sweep"):
            pass
    with claim_output_dir(tmp_path / "o", resume=True, what="finsim closed-loop") as out:
        assert (out / "closed_loop.csv").read_text() == "x\n"


def test_resume_accepts_a_sweep_folder_from_before_markers(tmp_path):
    (tmp_path / "results.jsonl").write_text('{"id": "a"}\n')
    with claim_output_dir(tmp_path, resume=True, what="finsim sweep"):
        pass
    assert (tmp_path / "results.jsonl").read_text() == '{"id": "a"}\n'
    assert json.loads((tmp_path / MARKER_NAME).read_text())["command"] == "finsim sweep"


def test_a_parent_claim_lets_library_calls_write_sub_folders(tmp_path):
    # reproduce holds OUT and writes OUT/closed_loop and OUT/synthetic through the library
    from finsim.experiment.synthetic import run_synthetic

    with claim_output_dir(tmp_path / "repro", what="finsim reproduce") as out:
        run_synthetic(AnalyticThrustModel(), ["mc"], [1.0], 0, 2, out / "synthetic", show_progress=False)
        assert (out / "synthetic" / "synthetic.csv").exists()
    assert json.loads((tmp_path / "repro" / MARKER_NAME).read_text())["command"] == "finsim reproduce"
    assert not (tmp_path / "repro" / LOCK_NAME).exists()


def test_lock_of_a_killed_run_does_not_block_the_next(tmp_path):
    import subprocess
    import sys

    code = ("import sys, os, signal; from finsim.outdir import claim_output_dir\n"
            "with claim_output_dir(sys.argv[1], what='finsim synthetic'):\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "o")])
    assert done.returncode == -9 and (tmp_path / "o" / LOCK_NAME).exists()
    with claim_output_dir(tmp_path / "o", overwrite=True, what="finsim synthetic"):
        pass


def test_one_output_file_cannot_be_written_by_two_runs(tmp_path):
    with claim_output_file(tmp_path / "a.npz", what="finsim tank"):
        with pytest.raises(OutputInUseError, match="pid"):
            with claim_output_file(tmp_path / "a.npz", what="finsim tank"):
                pass


# --- 5. render: ffmpeg failure, full disk --------------------------------------------------------
def _fake_writer(fail_on_send: bool):
    def write_frames(path, *a, **k):
        frame = yield
        while True:
            if fail_on_send and frame is not None:
                raise OSError(errno.ENOSPC, "No space left on device")
            frame = yield  # ffmpeg "failed": nothing reaches the file
    return write_frames


@pytest.mark.parametrize("fail_on_send", [False, True], ids=["ffmpeg-failed", "disk-full"])
def test_render_failure_raises_and_keeps_the_old_video(tmp_path, monkeypatch, fail_on_send):
    import imageio_ffmpeg

    from finsim.render import VideoWriteError, write_mp4

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", _fake_writer(fail_on_send))
    out = tmp_path / "run.mp4"
    out.write_bytes(b"the previous video")
    frames = [np.zeros((16, 16, 3), np.uint8)] * 3
    with pytest.raises(VideoWriteError, match="ffmpeg"):
        write_mp4(out, frames, 16, 16, 25.0, show_progress=False)
    assert out.read_bytes() == b"the previous video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mp4"]  # no partial file left


def test_render_failure_is_exit_2_not_wrote(tmp_path, monkeypatch, capsys):
    import finsim.cli.render as render_cli
    from finsim.render import VideoWriteError

    def fail(args):
        raise VideoWriteError("ffmpeg wrote no video for 'x.mp4'")

    monkeypatch.setattr(render_cli, "_render", fail)
    assert cli.main(["render", "--out", str(tmp_path / "x.mp4")]) == 2
    captured = capsys.readouterr()
    assert "wrote" not in captured.out and "ffmpeg wrote no video" in captured.err


# --- 6. loose types -------------------------------------------------------------------------------
def test_config_booleans_must_be_booleans():
    from finsim.experiment.config import ClosedLoopConfig, config_from_dict

    with pytest.raises(ValueError, match="kalman_uses_thrust = 'no': must be true or false"):
        ClosedLoopConfig(kalman_uses_thrust="no")
    with pytest.raises(ValueError, match="kalman_uses_thrust"):
        config_from_dict({"kalman_uses_thrust": 0})


def test_gains_and_limits_are_not_booleans():
    from finsim.controllers.pid import PIDConfig
    from finsim.experiment.sweep.engines import point_config

    with pytest.raises(ValueError, match="kp_n_per_m = True"):
        PIDConfig(kp_n_per_m=True)
    with pytest.raises(ValueError, match="output_max_n = True"):
        PIDConfig(output_max_n=True)
    with pytest.raises(ValueError, match="kp = True: must be a number"):
        point_config({"kp": True, "ki": 0.0, "kd": 1.0, "searcher": "gps", "w_t": 0.95, "seed": 0})


@pytest.mark.parametrize("bad", [True, np.bool_(True), "1.0", b"1"])
def test_search_refuses_a_thrust_that_is_not_a_number(bad):
    s = make_searcher("mc", AnalyticThrustModel())
    with pytest.raises(ValueError, match="target_thrust_n = .* is not a number"):
        s.search(bad, GAIT, 0.9, 0.1)


def test_searcher_options_are_not_booleans():
    with pytest.raises(ValueError, match="n_samples = True"):
        make_searcher("mc", AnalyticThrustModel(), n_samples=True)


def test_train_epochs_0_is_refused_not_the_default(capsys):
    assert cli.main(["train", "dnn", "--data", str(DATA), "--epochs", "0", "--no-progress"]) == 2
    assert "epochs = 0" in capsys.readouterr().err


def test_empty_out_is_refused_not_the_working_folder(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["synthetic", "--out", ""])
    assert exc.value.code == 2 and "non-empty path" in capsys.readouterr().err


def test_a_key_at_top_level_and_in_closed_loop_is_an_error():
    from finsim.experiment.config import config_from_dict

    with pytest.raises(ValueError, match=r"\['n_targets'\] set both at the top level and in \[closed_loop\]"):
        config_from_dict({"n_targets": 3, "closed_loop": {"n_targets": 5}})


# --- 8. tracebacks for user mistakes ------------------------------------------------------------------
@pytest.mark.parametrize("argv", [
    SYN + ["--out", "{file}"],
    CL + ["--out", "{file}"],
    ["tank", "--out", "{dir}"],
    ["export", "onnx", "--out", "{dir}"],
    ["render", "--out", "{dir}"],
    ["train", "dnn", "--data", str(DATA), "--epochs", "1", "--out", "{dir}"],
], ids=["synthetic", "closed-loop", "tank", "export", "render", "train"])
def test_an_out_that_is_the_wrong_kind_of_path_is_exit_2_before_work(tmp_path, monkeypatch, capsys, argv):
    import finsim.cli.tank as tank_cli

    monkeypatch.setattr(tank_cli, "run_tank", lambda **k: pytest.fail("tank ran before --out was checked"))
    file = tmp_path / "a_file"
    file.write_text("x")
    argv = [a.format(file=file, dir=tmp_path) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert str(tmp_path) in err and "Traceback" not in err


def test_os_errors_become_exit_2_naming_path_and_reason(monkeypatch, capsys):
    import finsim.cli.synthetic as syn_cli

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", "/results/synthetic.csv")

    monkeypatch.setattr(syn_cli, "run_synthetic", full)
    monkeypatch.setattr(syn_cli, "claim_output_dir", lambda *a, **k: _null_claim())
    assert cli.main(SYN) == 2
    assert "'/results/synthetic.csv': No space left on device" in capsys.readouterr().err


class _null_claim:
    def __enter__(self):
        return Path("unused")

    def __exit__(self, *exc):
        return False


def test_export_opset_0_is_exit_2(tmp_path, capsys):
    assert cli.main(["export", "onnx", "--out", str(tmp_path / "m.onnx"), "--opset", "0"]) == 2
    assert "--opset = 0" in capsys.readouterr().err


def test_render_width_30000_is_exit_2(tmp_path, capsys):
    assert cli.main(["render", "--out", str(tmp_path / "x.mp4"), "--width", "30000"]) == 2
    assert "--width = 30000" in capsys.readouterr().err


def test_a_diverging_plant_is_exit_2(monkeypatch, tmp_path, capsys):
    import finsim.cli.closed_loop as cl_cli

    def diverge(*a, **k):
        raise FloatingPointError("PointMassPlant: state diverged (x = inf, v = nan)")

    monkeypatch.setattr(cl_cli, "run_grid", diverge)
    assert cli.main(CL + ["--out", str(tmp_path / "o")]) == 2
    assert "PointMassPlant: state diverged" in capsys.readouterr().err


def test_targets_1e12_is_a_named_bound(tmp_path, capsys):
    assert cli.main(CL + ["--out", str(tmp_path / "o"), "--targets", str(10**12)]) == 2
    assert "n_targets = 1000000000000: at most 100,000" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_huge_tank_seed_is_a_named_bound(tmp_path, capsys):
    assert cli.main(["tank", "--out", str(tmp_path / "t.npz"), "--seed", str(2**70)]) == 2
    assert "--seed = 1180591620717411303424: must be an integer >= 0 and <= 4294967295" in capsys.readouterr().err


# --- 9. sweep config contract -------------------------------------------------------------------------
@pytest.mark.parametrize("extra,match", [
    ('[grid]\nkp = [1.0]\nsearcher = ["gps", "nope"]\n', "unknown searcher 'nope'"),
    ('bogus = 1\n[grid]\nkp = [1.0]\n', "unknown key 'bogus'"),
    ('pid = {output_max_n = 9.0}\n[grid]\nkp = [1.0]\n', r"output_max_n = 9.0 N is outside the searchers' range"),
    ('plant = "submarine"\n[grid]\nkp = [1.0]\n', "unknown plant"),
], ids=["unknown-searcher", "unknown-run-key", "pid-limit", "bad-run-value"])
def test_sweep_config_is_validated_whole_before_any_point_runs(tmp_path, capsys, extra, match):
    cfg = tmp_path / "s.toml"
    cfg.write_text('[run]\nforward_model = "analytic"\n' + extra)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(cfg), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "s.toml" in err and pytest.importorskip("re").search(match, err)
    assert not out.exists()


# --- 10. unbounded work ------------------------------------------------------------------------------
def test_render_fps_1e7_is_refused_before_rendering(tmp_path, capsys):
    assert cli.main(["render", "--out", str(tmp_path / "x.mp4"), "--fps", "1e7"]) == 2
    assert "at most 30,000 frames" in capsys.readouterr().err
    assert not (tmp_path / "x.mp4").exists()


# --- 11. messages that name something --------------------------------------------------------------------
def test_a_folder_given_as_config_file_is_named_as_a_folder(tmp_path, capsys):
    assert cli.main(["closed-loop", "--config", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_a_folder_given_as_tank_data_is_named_as_a_folder(tmp_path):
    with pytest.raises(IsADirectoryError, match="is a folder"):
        tank_data.load(tmp_path)


def test_synthetic_config_error_names_the_config_not_only_a_flag(tmp_path, capsys):
    cfg = tmp_path / "syn.toml"
    cfg.write_text('model = "analytic"\nsearchers = ["mc", "nope"]\n')
    assert cli.main(["synthetic", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "--config" in capsys.readouterr().err


def test_weights_that_are_not_numbers_name_the_flag(tmp_path, capsys):
    assert cli.main(CL + ["--out", str(tmp_path / "o"), "--weights", "abc"]) == 2
    assert "--weights 'abc'" in capsys.readouterr().err


@pytest.mark.parametrize("text, match", [("0.9,abc", r"'abc' is not a number"), ("1.5", r"w_t = 1\.5 is outside \[0, 1\]"),
                                         ("nan", r"w_t = nan is outside"), (" , ", r"expected comma-separated numbers")])
def test_closed_loop_and_synthetic_read_weights_alike(tmp_path, capsys, text, match):
    import re

    from finsim.cli.args import parse_weights

    assert parse_weights("0.9, 0.95,1") == (0.9, 0.95, 1.0)
    for argv, name in ((CL, "--weights"), (SYN, "weights (--weights or --config)")):
        out = tmp_path / argv[0]
        assert cli.main(argv + ["--out", str(out), "--weights", text]) == 2
        err = capsys.readouterr().err
        assert name in err and re.search(match, err), err
        assert not out.exists()  # refused before the output folder is claimed


@pytest.mark.parametrize("bad", [True, 2.5, "3", 10**12])
def test_api_counts_are_strict_integers_with_bounds(tmp_path, bad):
    from finsim.experiment.config import ClosedLoopConfig
    from finsim.experiment.grid import run_grid
    from finsim.experiment.synthetic import run_synthetic

    with pytest.raises(ValueError, match="n_requests = "):
        run_synthetic(AnalyticThrustModel(), ["mc"], [1.0], 0, bad, tmp_path / "s", show_progress=False)
    if bad != 10**12:  # a huge worker count is legal: the pool starts at most one process per run
        with pytest.raises(ValueError, match="workers = "):
            run_grid(ClosedLoopConfig(plant="point-mass"), tmp_path / "g", workers=bad, show_progress=False)
    assert not (tmp_path / "s").exists() and not (tmp_path / "g").exists()
