"""The CLI's sharp edges (issue 11), one test each: --version, help defaults that are
true and said once, train never writes into the package, tank --out suffix, the render
backend the machine has, a Ray connection failure as a one-line exit 2, the render
progress total, sweep --workers by memory and cores."""

from __future__ import annotations

import re
import sys
import types

import pytest

from finsim import __version__, cli, glbackend
from finsim.cli import args as cli_args
from finsim.experiment.config import DEFAULT_SEARCHERS
from finsim.paths import CHECKPOINT_DIR


def help_text(name: str, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    return re.sub(r"\s+", " ", capsys.readouterr().out)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"finsim {__version__}"


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_help_states_each_default_once_and_never_none(name, capsys):
    text = help_text(name, capsys)
    assert "(default: None)" not in text
    assert not re.search(r"\(default:[^)]*\)\s*\(default:", text), text


def test_closed_loop_help_names_the_searchers_it_runs(capsys):
    assert f"(default: {','.join(DEFAULT_SEARCHERS)})" in help_text("closed-loop", capsys)


# ------------------------------------------------------------------ train
def test_train_default_out_is_outside_the_package(tmp_path, monkeypatch):
    from finsim.cli.train import checkpoint_out_path

    monkeypatch.chdir(tmp_path)
    out = checkpoint_out_path(None, "lstm", holdout=False)
    assert out == tmp_path.joinpath("results", "checkpoints", "lstm_default.pt").relative_to(tmp_path)
    assert CHECKPOINT_DIR.resolve() not in out.resolve().parents
    assert checkpoint_out_path(None, "dnn", holdout=True).name == "dnn_holdout.pt"


def test_train_refuses_to_overwrite_a_shipped_checkpoint(capsys):
    target = CHECKPOINT_DIR / "lstm_default.pt"
    before = target.read_bytes()
    code = cli.main(["train", "lstm", "--epochs", "1", "--out", str(target), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err
    assert "does not overwrite the shipped models" in err and "Traceback" not in err
    assert target.read_bytes() == before


# ------------------------------------------------------------------ tank
def test_tank_out_adds_or_checks_the_suffix(tmp_path):
    from finsim.cli.tank import tank_out_path

    assert tank_out_path(tmp_path / "x") == tmp_path / "x.npz"
    assert tank_out_path(tmp_path / "x.npz") == tmp_path / "x.npz"
    with pytest.raises(ValueError, match=r"writes \.npz tank data.*t\.npz"):
        tank_out_path(tmp_path / "t.csv")


def test_tank_out_csv_is_exit_2_before_the_tank_runs(tmp_path, capsys, monkeypatch):
    import finsim.cli.tank as tank_cli

    monkeypatch.setattr(tank_cli, "run_tank", lambda **kw: pytest.fail("the tank ran"))
    assert cli.main(["tank", "--out", str(tmp_path / "t.csv")]) == 2
    assert not (tmp_path / "t.csv").exists()
    assert "writes .npz" in capsys.readouterr().err


# ------------------------------------------------------------------ render backend
@pytest.mark.parametrize("libs, expected", [({"OSMesa", "EGL"}, "osmesa"), ({"EGL"}, "egl"),
                                            (set(), "osmesa")])
def test_render_default_backend_is_the_one_the_machine_has(libs, expected, monkeypatch):
    for var in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(glbackend.ctypes.util, "find_library",
                        lambda name: f"lib{name}.so" if name in libs else None)
    assert glbackend.default_backend() == expected


def test_user_backend_choice_wins(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setattr(glbackend.ctypes.util, "find_library", lambda name: "lib.so")
    assert glbackend.default_backend() == "egl"


# ------------------------------------------------------------------ sweep
def test_ray_connection_failure_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    fake = types.ModuleType("ray")
    fake.is_initialized = lambda: False

    def init(**kwargs):
        raise ConnectionError("Could not find any running Ray instance.\nPlease specify ...")

    fake.init = init
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setenv("FINSIM_NO_PROGRESS", "1")
    config = tmp_path / "sweep.toml"
    config.write_text('[run]\nn_targets = 1\ncycles_per_target = 1\n[grid]\nkp = [1.0]\n'
                      'ki = [0.0]\nkd = [1.0]\nsearcher = ["gps"]\nw_t = [0.95]\nseed = [0]\n')
    code = cli.main(["sweep", str(config), "--out", str(tmp_path / "out"), "--ray-address", "auto"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "cannot connect to Ray" in err and "Traceback" not in err


def test_sweep_workers_default_fits_memory_and_cores(monkeypatch):
    monkeypatch.setattr(cli_args.os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    monkeypatch.setattr(cli_args, "available_memory_gb", lambda: 2.0)
    assert cli_args.default_workers(0.6) == 3  # 2.0 GB // 0.6 GB
    monkeypatch.setattr(cli_args, "available_memory_gb", lambda: 64.0)
    assert cli_args.default_workers(0.6) == 8  # the cores
    monkeypatch.setattr(cli_args, "available_memory_gb", lambda: 0.1)
    assert cli_args.default_workers(0.6) == 1


# ------------------------------------------------------------------ render progress
class FakeBar:
    def __init__(self, total=None, **kwargs):
        self.total, self.n, self.closed = total, 0.0, False

    def update(self, k):
        self.n += k

    def refresh(self):
        pass

    def close(self):
        self.closed = True


@pytest.mark.parametrize("seconds", [2.0, 1000.0])  # stops at the time, or runs out of cycles
def test_render_recording_progress_ends_at_its_total(seconds, monkeypatch):
    from finsim import render
    from finsim.experiment.config import ClosedLoopConfig
    from finsim.surrogate import resolve_forward_model

    bars = []
    monkeypatch.setattr(render, "progress", lambda **kw: bars.append(FakeBar(**kw)) or bars[-1])
    config = ClosedLoopConfig(plant="point-mass", searchers=("gps",), weights=(0.95,),
                              n_targets=1, cycles_per_target=4)
    render.record_run(config, "gps", 0.95, seconds, forward_model=resolve_forward_model("analytic"))
    (bar,) = bars
    assert bar.closed and bar.n == pytest.approx(bar.total) and bar.n > 0


def test_a_seed_in_the_closed_loop_config_is_kept_unless_the_flag_is_given(tmp_path):
    import argparse

    from finsim.cli import closed_loop as cli_cl

    cfg_file = tmp_path / "cl.toml"
    cfg_file.write_text("seed = 7\n")
    parser = argparse.ArgumentParser()
    cli_cl.add_arguments(parser)
    assert cli_cl.config_from_args(parser.parse_args(["--config", str(cfg_file)])).seed == 7
    assert cli_cl.config_from_args(parser.parse_args(["--config", str(cfg_file), "--seed", "3"])).seed == 3
    assert cli_cl.config_from_args(parser.parse_args([])).seed == 0


def test_render_still_needs_a_png_name_before_anything_runs(tmp_path, capsys):
    from finsim.cli import main

    assert main(["render", "--out", str(tmp_path / "v.mp4"), "--still", str(tmp_path / "s.txt")]) == 2
    assert "--still" in capsys.readouterr().err and not (tmp_path / "v.mp4").exists()


def test_sweep_bad_workers_is_refused_before_the_folder_is_claimed(tmp_path, capsys):
    from pathlib import Path

    from finsim.cli import main

    config = Path(__file__).resolve().parents[1] / "configs" / "sweep_example.toml"
    out = tmp_path / "sw"
    assert main(["sweep", str(config), "--workers", "0", "--overwrite", "--out", str(out)]) == 2
    assert "--workers = 0" in capsys.readouterr().err
    assert not out.exists()  # nothing claimed, nothing emptied


def test_a_searcher_option_error_leaves_no_header_only_csv(tmp_path, capsys):
    """A bad option value reaches the searcher's constructor inside the run: exit 2, the
    option named, and no CSV of a run that never made a cycle."""
    from finsim.cli import main

    cfg = tmp_path / "bad.toml"
    cfg.write_text("[searcher_options.gps]\nprecision = 5\n")  # > mesh: the searcher refuses it
    out = tmp_path / "run"
    code = main(["closed-loop", "--config", str(cfg), "--searchers", "gps", "--weights", "0.95",
                 "--targets", "1", "--cycles-per-target", "2", "--workers", "1", "--out", str(out)])
    assert code == 2
    assert "precision = 5.0" in capsys.readouterr().err
    assert not list(out.glob("*.csv"))


def test_boolean_searcher_options_take_true_or_false_in_the_config():
    from finsim.controllers.inverse import boolean_options
    from finsim.experiment.config import ClosedLoopConfig

    assert {"speculative_poll", "kernel"} <= boolean_options("gps")
    cfg = ClosedLoopConfig(searcher_options=(("gps", "speculative_poll", True), ("gps", "kernel", False),
                                             ("gps", "mesh", 2)))
    assert cfg.options_for("gps") == {"speculative_poll": True, "kernel": False, "mesh": 2.0}
    with pytest.raises(ValueError, match=r"gps.speculative_poll = 1: must be true or false"):
        ClosedLoopConfig(searcher_options=(("gps", "speculative_poll", 1),))
    with pytest.raises(ValueError, match="must be a finite number"):
        ClosedLoopConfig(searcher_options=(("gps", "mesh", True),))
