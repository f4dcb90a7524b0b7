"""The CLI is consistent: every subcommand's --help works and every flag has help text.

Also the shared helpers of finsim.cliutil (TOML loading and validation errors).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util

import pytest

from finsim import cli, cliutil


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
    cliutil.add_out_argument(ref, "x")
    assert flags["--out"].type is ref._actions[-1].type
    if name == "render":
        assert flags["--seed"].type is int and flags["--config"].metavar == "CONFIG.toml"


def test_unknown_command_exits_2(capsys):
    assert cli.main(["no-such-command"]) == 2
    assert "unknown command 'no-such-command'" in capsys.readouterr().err


# ------------------------------------------------------------------- cliutil
def test_load_toml_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("a = 1\nb = = 2\n")
    with pytest.raises(ValueError, match=r"bad\.toml.*not valid TOML.*line 2"):
        cliutil.load_toml(bad)
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        cliutil.load_toml(tmp_path / "missing.toml")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'a = "\xe9"\n')
    with pytest.raises(ValueError, match="latin.toml"):
        cliutil.load_toml(latin)
    good = tmp_path / "good.toml"
    good.write_text('[pid]\nkp_n_per_m = 2.0\n')
    assert cliutil.load_toml(good) == {"pid": {"kp_n_per_m": 2.0}}


def test_validators_name_table_key_value_and_range():
    t = {"x_m": 3.0, "n": 2, "name": "gps", "flag": True, "lst": [1, 2]}
    assert cliutil.get_number(t, "x_m", "tab", minimum=0) == 3.0
    with pytest.raises(ValueError, match=r"'c.toml' \[tab\]: x_m = 3.0: must be <= 1"):
        cliutil.get_number(t, "x_m", "tab", source="c.toml", maximum=1)
    with pytest.raises(ValueError, match="flag = True: must be a finite number"):
        cliutil.get_number(t, "flag", "tab")
    with pytest.raises(ValueError, match="missing key 'y'"):
        cliutil.get_number(t, "y", "tab")
    assert cliutil.get_number(t, "y", "tab", default=1.5) == 1.5
    with pytest.raises(ValueError, match="x_m = 3.0: must be an integer"):
        cliutil.get_int(t, "x_m", "tab")
    with pytest.raises(ValueError, match=r"n = 2: must be >= 3"):
        cliutil.get_int(t, "n", "tab", minimum=3)
    with pytest.raises(ValueError, match=r"name = 'gps': must be one of \['mc'\]"):
        cliutil.get_str(t, "name", "tab", choices=["mc"])
    assert cliutil.get_list(t, "name", "tab") == ["gps"]
    with pytest.raises(ValueError, match="needs at least 3 entries"):
        cliutil.get_list(t, "lst", "tab", min_len=3)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['flag'"):
        cliutil.check_keys(t, ["x_m", "n", "name", "lst"], "tab")
    with pytest.raises(ValueError, match="must be a table"):
        cliutil.get_table({"run": 3}, "run")
    with pytest.raises(ValueError, match=r"--seed = -1: must be an integer >= 0"):
        cliutil.check_seed(-1)
