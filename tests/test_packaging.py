"""The wheel's layout as pyproject.toml declares it: every package of the tree listed,
no top-level name but finsim, the MJCF models as package data, one version source."""

from __future__ import annotations

import tomllib

import pytest
from pathlib import Path

import finsim
from finsim import paths

REPO = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


def tree_packages() -> set[str]:
    """Every folder with an __init__.py, named as the wheel installs it."""
    found = set()
    for root, prefix in ((REPO / "finsim", "finsim"), (REPO / "controllers", "finsim.controllers")):
        for init in root.rglob("__init__.py"):
            rel = init.parent.relative_to(root).parts
            found.add(".".join((prefix, *rel)))
    return found


def test_every_package_of_the_tree_is_in_the_wheel_list():
    listed = set(SETUPTOOLS["packages"])
    assert tree_packages() <= listed, sorted(tree_packages() - listed)


def test_the_wheel_installs_no_top_level_name_but_finsim():
    assert all(p == "finsim" or p.startswith("finsim.") for p in SETUPTOOLS["packages"])
    assert SETUPTOOLS["package-dir"] == {"finsim.controllers": "controllers", "finsim.models": "models"}


def test_every_model_file_is_package_data():
    patterns = SETUPTOOLS["package-data"]["finsim.models.mjcf"]
    mjcf = REPO / "models" / "mjcf"
    shipped = {p.name for pat in patterns for p in mjcf.glob(pat)}
    assert shipped == {p.name for p in mjcf.iterdir() if p.is_file()}
    assert (paths.MJCF_DIR / "scene.xml").is_file()


def test_controllers_are_finsim_controllers():
    import finsim.controllers.inverse as inverse

    assert Path(inverse.__file__).resolve().parent.parent.name == "controllers"


def test_one_version_source_and_a_license():
    assert "version" not in PYPROJECT["project"] and "version" in PYPROJECT["project"]["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "finsim.__version__"}
    assert PYPROJECT["project"]["license"] == "Apache-2.0"
    assert "Apache License" in (REPO / "LICENSE").read_text()
    assert finsim.__version__.count(".") == 2


def test_source_checkout_imports_its_own_controllers():
    """finsim.controllers of a checkout comes from the controllers/ beside that finsim/."""
    import finsim.controllers

    repo = Path(finsim.__file__).resolve().parent.parent
    if not (repo / "controllers" / "__init__.py").is_file():
        pytest.skip("an installed finsim: controllers ship inside the package")
    assert Path(finsim.controllers.__file__).resolve() == repo / "controllers" / "__init__.py"


def test_an_installed_finsim_ignores_a_foreign_top_level_controllers(tmp_path):
    """In site-packages a top-level ``controllers`` of another package is not finsim's."""
    import shutil
    import subprocess
    import sys

    site = tmp_path / "site"
    pkg = site / "finsim"
    (pkg / "controllers").mkdir(parents=True)
    for name in ("__init__.py", "threads.py"):
        shutil.copy(REPO / "finsim" / name, pkg / name)
    (pkg / "controllers" / "__init__.py").write_text("WHO = 'finsim'\n")
    (site / "controllers").mkdir()
    (site / "controllers" / "__init__.py").write_text("WHO = 'foreign'\n")
    code = "import finsim, finsim.controllers as c; print(finsim.__file__); print(c.WHO)"
    out = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}, cwd=tmp_path,
                         check=True).stdout.split()
    assert out == [str(pkg / "__init__.py"), "finsim"]
