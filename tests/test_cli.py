"""The CLI is consistent: every subcommand's --help works and every flag has help text.

Also the shared helpers: finsim.cli.args (flags) and finsim.checks (TOML loading and validation errors).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import re
from pathlib import Path

import pytest

from finsim import checks, cli
from finsim.cli import args as cli_args


def subcommand_module(name: str):
    module_name = cli.COMMANDS[name][0]
    try:
        spec = importlib.util.find_spec(module_name)
    except ModuleNotFoundError:
        spec = None
    if spec is None:
        pytest.skip(f"finsim {name}: module {module_name} does not exist yet")
    return importlib.import_module(module_name)


def subcommand_parser(name: str) -> argparse.ArgumentParser:
    module = subcommand_module(name)
    parser = argparse.ArgumentParser(prog=f"finsim {name}")
    module.add_arguments(parser)
    return parser


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_help_works(name, capsys):
    subcommand_module(name)
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: finsim {name}")
    assert cli.COMMANDS[name][1] in " ".join(out.split())  # the one-line help is shown


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_every_flag_has_help(name):
    parser = subcommand_parser(name)
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        flag = "/".join(action.option_strings) or action.dest
        assert action.help and action.help.strip(), f"finsim {name} {flag}: no help text"
        assert action.help != argparse.SUPPRESS or not action.option_strings


@pytest.mark.parametrize("name", ["render", "sweep"])
def test_common_flags_are_the_shared_ones(name):
    parser = subcommand_parser(name)
    flags = {s: a for a in parser._actions for s in a.option_strings}
    assert "--out" in flags
    ref = argparse.ArgumentParser()
    cli_args.add_out_argument(ref, "x")
    assert flags["--out"].type is ref._actions[-1].type
    if name == "render":
        assert flags["--seed"].type is int and flags["--config"].metavar == "CONFIG.toml"


def test_unknown_command_exits_2(capsys):
    assert cli.main(["no-such-command"]) == 2
    assert "unknown command 'no-such-command'" in capsys.readouterr().err


# ------------------------------------------------------------------- checks
def test_load_toml_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("a = 1\nb = = 2\n")
    with pytest.raises(ValueError, match=r"bad\.toml.*not valid TOML.*line 2"):
        checks.load_toml(bad)
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        checks.load_toml(tmp_path / "missing.toml")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'a = "\xe9"\n')
    with pytest.raises(ValueError, match="latin.toml"):
        checks.load_toml(latin)
    good = tmp_path / "good.toml"
    good.write_text('[pid]\nkp_n_per_m = 2.0\n')
    assert checks.load_toml(good) == {"pid": {"kp_n_per_m": 2.0}}


def test_validators_name_table_key_value_and_range():
    t = {"x_m": 3.0, "n": 2, "name": "gps", "flag": True, "lst": [1, 2]}
    assert checks.get_number(t, "x_m", "tab", minimum=0) == 3.0
    with pytest.raises(ValueError, match=r"'c.toml' \[tab\]: x_m = 3.0: must be <= 1"):
        checks.get_number(t, "x_m", "tab", source="c.toml", maximum=1)
    with pytest.raises(ValueError, match="flag = True: must be a finite number"):
        checks.get_number(t, "flag", "tab")
    with pytest.raises(ValueError, match="missing key 'y'"):
        checks.get_number(t, "y", "tab")
    assert checks.get_number(t, "y", "tab", default=1.5) == 1.5
    with pytest.raises(ValueError, match="x_m = 3.0: must be an integer"):
        checks.get_int(t, "x_m", "tab")
    with pytest.raises(ValueError, match=r"n = 2: must be >= 3"):
        checks.get_int(t, "n", "tab", minimum=3)
    with pytest.raises(ValueError, match=r"name = 'gps': must be one of \['mc'\]"):
        checks.get_str(t, "name", "tab", choices=["mc"])
    assert checks.get_list(t, "name", "tab") == ["gps"]
    with pytest.raises(ValueError, match="needs at least 3 entries"):
        checks.get_list(t, "lst", "tab", min_len=3)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['flag'"):
        checks.check_keys(t, ["x_m", "n", "name", "lst"], "tab")
    with pytest.raises(ValueError, match="must be a table"):
        checks.get_table({"run": 3}, "run")
    with pytest.raises(ValueError, match=r"--seed = -1: must be an integer >= 0"):
        checks.check_seed(-1)


# ------------------------------------------------------------- --config (TOML)
# (command, argv before --config, TOML text, options expected after the merge)
CONFIG_CASES = [
    ("tank", [], 'seed = 3\nplot = "t.png"\nno_progress = true\n',
     {"seed": 3, "plot": "t.png", "no_progress": True, "out": None}),
    ("train", ["dnn", "--lr", "0.01"],
     'epochs = 7\nlr = 0.5\nmean_weight = 2.5\nbatch_size = 4\ninputs = "motor"\nholdout = true\n'
     'out = "m.pt"\n',
     {"kind": "dnn", "epochs": 7, "lr": 0.01, "mean_weight": 2.5, "batch_size": 4, "inputs": "motor",
      "holdout": True, "out": "m.pt", "seed": 0, "threads": 1}),
    ("evaluate", ["--seed", "5"], 'seed = 2\ndata_seed = 4\nout = "ev"\nno_write = true\n'
     'holdout_lstm = "h.pt"\n',
     {"seed": 5, "data_seed": 4, "out": "ev", "no_write": True, "holdout_lstm": "h.pt"}),
    ("export", ["onnx"], 'out = "x.onnx"\nopset = 13\n', {"format": "onnx", "out": "x.onnx", "opset": 13}),
    ("synthetic", ["--n-requests", "3"],
     'model = "analytic"\nsearchers = ["mc", "gps"]\nweights = [1.0, 0.9]\nn_requests = 50\nseed = 9\n',
     {"model": "analytic", "searchers": "mc,gps", "weights": "1.0,0.9", "n_requests": 3, "seed": 9}),
]


def _options(name, argv, tmp_path=None, toml=None):
    module = subcommand_module(name)
    if toml is not None:
        path = tmp_path / f"{name}.toml"
        path.write_text(toml)
        argv = [*argv, "--config", str(path)]
    return module.options(subcommand_parser(name).parse_args(argv))


def _same(a, b):
    return str(a) == str(b) if isinstance(b, str) and a is not None else a == b


@pytest.mark.parametrize("name, argv, toml, expected", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_config_supplies_defaults_and_flags_win(name, argv, toml, expected, tmp_path):
    opts = _options(name, argv, tmp_path, toml)
    for key, want in expected.items():
        assert _same(getattr(opts, key), want), f"finsim {name}: {key} = {getattr(opts, key)!r}, want {want!r}"
    assert str(opts.config).endswith(f"{name}.toml")


def test_config_values_reach_the_run_settings(tmp_path):
    train = subcommand_module("train")
    opts = _options("train", ["lstm"], tmp_path, "lr = 1e-4\nlr_final_fraction = 0.5\nepochs = 3\nseed = 8\n")
    cfg = train.train_config(opts)
    assert (cfg.lr, cfg.lr_final_fraction, cfg.epochs, cfg.seed) == (1e-4, 0.5, 3, 8)
    assert train.train_config(_options("train", ["dnn"])).epochs == train.DEFAULT_EPOCHS["dnn"]


@pytest.mark.parametrize("name, argv", [(c[0], c[1]) for c in CONFIG_CASES], ids=[c[0] for c in CONFIG_CASES])
def test_config_unknown_key_is_a_clear_error(name, argv, tmp_path):
    with pytest.raises(ValueError, match=rf"{name}\.toml.*unknown key\(s\) \['no_such_key'\]; allowed: \["):
        _options(name, argv, tmp_path, "no_such_key = 1\n")


@pytest.mark.parametrize("name, toml, message", [
    ("tank", 'seed = "one"\n', r"tank\.toml'?: seed = 'one': must be an integer"),
    ("tank", "seed = -2\n", r"seed = -2: must be >= 0"),
    ("tank", 'no_progress = "yes"\n', r"no_progress = 'yes': must be true or false"),
    ("train", "lr = 0\n", r"train\.toml'?: lr = 0: must be > 0"),
    ("train", 'inputs = "camera"\n', r"inputs = 'camera': must be one of \['motor', 'tank'\]"),
    ("train", "epochs = 1.5\n", r"epochs = 1.5: must be an integer"),
    ("evaluate", "out = 3\n", r"out = 3: must be a string"),
    ("export", "opset = 0\n", r"opset = 0: must be >= 1"),
    ("synthetic", 'weights = ["x"]\n', r"weights = \['x'\]: entry 'x' is not one of numbers"),
    ("synthetic", "searchers = []\n", r"searchers = \[\]: must be a non-empty list"),
])
def test_config_wrong_type_names_file_key_value_and_allowed(name, toml, message, tmp_path):
    argv = {"train": ["lstm"], "export": ["onnx"]}.get(name, [])
    with pytest.raises(ValueError, match=message):
        _options(name, argv, tmp_path, toml)


def test_config_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        _options("tank", ["--config", str(tmp_path / "missing.toml")])
    with pytest.raises(ValueError, match=r"bad\.toml.*not valid TOML"):
        (tmp_path / "bad.toml").write_text("seed = = 1\n")
        _options("tank", ["--config", str(tmp_path / "bad.toml")])


def test_export_needs_out_from_flag_or_config(tmp_path):
    with pytest.raises(ValueError, match="--out is required"):
        _options("export", ["onnx"])
    assert str(_options("export", ["onnx", "--out", "a.onnx"]).out) == "a.onnx"


def test_run_uses_the_config(tmp_path, monkeypatch):
    """End to end through `finsim synthetic` (analytic model, 1 request per set: ~1 s)."""
    monkeypatch.setenv("FINSIM_NO_PROGRESS", "1")
    cfg = tmp_path / "syn.toml"
    cfg.write_text(f'model = "analytic"\nsearchers = ["gps"]\nweights = [1.0]\nn_requests = 1\n'
                   f'out = "{(tmp_path / "syn").as_posix()}"\n')
    assert cli.main(["synthetic", "--config", str(cfg)]) == 0
    lines = (tmp_path / "syn" / "synthetic.csv").read_text().splitlines()
    assert len(lines) == 1 + 10  # header + 10 data sets x 1 request
    cfg.write_text("n_requests = 0\n")
    assert cli.main(["synthetic", "--config", str(cfg)]) == 2  # a message, not a traceback


# ------------------------------------------------------------------ units in help
# A numeric flag's help names its unit: a physical unit after a comma or "in"/"per" or
# in parentheses ("duration, s", "(Hz)"), or says the value is dimensionless, a seed, or
# a count of something ("number of ...", "..., count", "epochs", "samples", ...). A
# string flag needs one only when it carries numbers (a range "[0, 1]", "weights",
# "numbers"); otherwise it is a name, a list of names or a path. On/off flags and
# choices need none.
UNITS = r"N|s|ms|Hz|deg|rad|m|m/s|px|1/s|W|kg|KiB|MiB|%"
UNIT_RE = re.compile(
    rf"(,\s+|\(\s*|\bin\s+|\bper\s+)({UNITS})(?![\w'])"
    r"|\bdimensionless\b|\bcount\b|\bnumber of\b|\bseed\b"
    r"|\b(epochs|samples|requests|cycles|targets|threads|processes|frames|points)\b")
NUMERIC_HINT_RE = re.compile(r"\[\s*-?\d|\bnumbers?\b|\bweights?\b|\bgains?\b")

# Flags of subcommands that still lack a unit (finsim.cli.closed_loop,
# finsim.cli.render): listed so that this test catches any new gap; remove an entry once
# its help says "dimensionless".
KNOWN_GAPS: set[tuple[str, str]] = set()


def _unit_problem(action: argparse.Action) -> str | None:
    if isinstance(action, argparse._HelpAction) or action.nargs == 0:
        return None  # on/off flag
    if action.choices is not None:
        return None
    text = f"{action.help} {action.metavar or ''}"
    if action.type in (int, float):
        return None if UNIT_RE.search(text) else "numeric flag without a unit"
    if action.type is Path:
        return None  # a path
    if NUMERIC_HINT_RE.search(text) and not UNIT_RE.search(text):
        return "numbers without a unit"
    return None  # a name, a list of names or a path


def test_unit_check_catches_missing_units():
    p = argparse.ArgumentParser()
    bad = [p.add_argument("--lr", type=float, help="initial Adam learning rate"),
           p.add_argument("--speed", type=float, help="vehicle speed in metres"),
           p.add_argument("--dt", type=float, help="time step, seconds"),
           p.add_argument("--weights", help="comma-separated weights in [0, 1]")]
    good = [p.add_argument("--t", type=float, help="duration, s"),
            p.add_argument("--k", type=float, help="gain, dimensionless"),
            p.add_argument("--f", type=float, help="flap frequency (Hz)"),
            p.add_argument("--v", type=float, help="speed in m/s"),
            p.add_argument("--n", type=int, help="number of targets"),
            p.add_argument("--x", type=Path, help="where"),
            p.add_argument("--name", help="searcher name"),
            p.add_argument("--w", help="comma-separated weights in [0, 1], dimensionless"),
            p.add_argument("--on", action="store_true", help="on")]
    assert [a.dest for a in bad if not _unit_problem(a)] == []
    assert [a.dest for a in good if _unit_problem(a)] == []


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_every_flag_help_says_its_unit(name):
    parser = subcommand_parser(name)
    problems = [f"{'/'.join(a.option_strings) or a.dest}: {why} ({a.help!r})"
                for a in parser._actions
                if (why := _unit_problem(a)) and (name, a.option_strings[0] if a.option_strings else a.dest)
                not in KNOWN_GAPS]
    assert not problems, f"finsim {name}:\n" + "\n".join(problems)


def test_evaluate_seed_reaches_the_holdout_training(tmp_path, monkeypatch, capsys):
    """A missing holdout checkpoint is trained with --seed; a fitting one is used as is."""
    import numpy as np

    from finsim import gait as gait_mod
    from finsim.surrogate import checkpoint as ckpt_mod
    from finsim.surrogate import data as data_mod
    from finsim.cli import evaluate as evaluate_cli
    from finsim.surrogate import train

    g = gait_mod.experimental_grid()
    tank = data_mod.synthetic_tank(g[(g[:, 0] > 0) & (g[:, 1] > 0)][::17], n_cycles=2,
                                   rng=np.random.default_rng(1))
    monkeypatch.setitem(train.DEFAULT_EPOCHS, "dnn", 2)
    made = evaluate_cli._holdout_checkpoint(tmp_path / "missing.pt", "dnn", tank, 7, tmp_path, False)
    ckpt = ckpt_mod.read(made, kind="dnn")
    assert ckpt["training"]["seed"] == 7 and ckpt["training"]["holdout"] is True
    assert "seed 7" in capsys.readouterr().out
    assert evaluate_cli._holdout_checkpoint(made, "dnn", tank, 8, tmp_path / "other", False) == made
