"""The README's "Use it from Python" snippets run as they stand, in order."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def snippets() -> list[str]:
    text = README.read_text()
    section = text.split("## Use it from Python", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_use_it_from_python_snippets_run(capsys):
    pytest.importorskip("dm_control", reason="the suite needs dm_control")
    pytest.importorskip("gymnasium", reason="the Gymnasium snippet needs the 'gym' extra")
    blocks = snippets()
    assert len(blocks) == 4  # suite, Gymnasium, forward model, searcher
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)
    thrust = namespace["model"].mean_thrust_n(namespace["gaits"])
    assert thrust[0] > 0 and thrust[1] == pytest.approx(-thrust[0])
    assert namespace["time_step"].last() and namespace["result"].gait.shape == (4,)
