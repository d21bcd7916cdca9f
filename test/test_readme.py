"""The README's Python examples run as written, and every module path it names exists."""
from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
SNIPPETS = re.findall(r"```python\n(.*?)```", README, re.S)


@pytest.mark.parametrize("code", SNIPPETS, ids=[f"snippet{k}" for k in range(len(SNIPPETS))])
def test_python_snippet_runs(code, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md", "exec"), {})
    assert capsys.readouterr().out.strip()  # each example prints what it computed


def test_the_readme_has_an_example():
    assert SNIPPETS


@pytest.mark.parametrize("dotted", sorted(set(re.findall(r"\bcoop_dynamics(?:\.[a-z_]+)+", README))))
def test_named_modules_exist(dotted):
    """``coop_dynamics.x.y`` or ``coop_dynamics.x.y.name``: the module (or its attribute) exists."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            module = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        obj = module
        for name in parts[cut:]:
            obj = getattr(obj, name)
        return
    pytest.fail(f"{dotted}: no such module")
