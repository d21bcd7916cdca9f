"""The README and docs/*.md: their Python examples run as written, every module they name exists, every
repository path they name exists, and the README stays a page (issue 23: <= ~200 lines)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "benchmarks" / "README.md"]
TEXT = {p: p.read_text() for p in PAGES}
SNIPPETS = [(p, code) for p in PAGES for code in re.findall(r"```python\n(.*?)```", TEXT[p], re.S)]
#: the repository's top-level entries a path in the docs may start with (install/, build/: made by set-up)
TOP = (
    "coop_dynamics/",
    "msg_adapters/",
    "config/",
    "test/",
    "testing/",
    "benchmarks/",
    "scripts/",
    "docs/",
    "launch/",
    "bags/",
    "requirements/",
    "coop_dynamics_interfaces/",
    ".ci/",
    "resource/",
)


def _name(p: Path) -> str:
    return str(p.relative_to(ROOT))


@pytest.mark.parametrize("page, code", SNIPPETS, ids=[f"{_name(p)}:{k}" for k, (p, _) in enumerate(SNIPPETS)])
def test_python_snippet_runs(page, code, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(code, _name(page), "exec"), {})
    assert capsys.readouterr().out.strip()  # each example prints what it computed


def test_the_readme_has_examples_and_fits_on_a_page():
    assert [c for p, c in SNIPPETS if p.name == "README.md" and p.parent == ROOT]
    assert len(TEXT[ROOT / "README.md"].splitlines()) <= 200


NAMES = sorted({(_name(p), d) for p in PAGES for d in re.findall(r"\bcoop_dynamics(?:\.[a-z_]+)+", TEXT[p])})


@pytest.mark.parametrize("page, dotted", NAMES, ids=[f"{p}:{d}" for p, d in NAMES])
def test_named_modules_exist(page, dotted):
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
    pytest.fail(f"{page}: {dotted}: no such module")


def _paths(page: Path) -> list[tuple[str, Path]]:
    """(as written, where it must be) of every repository path a page names: backticked paths from a top-level
    entry (or ``csrc/...``, the kernel's folder) and every relative markdown link."""
    text = TEXT[page]
    out = []
    for token in re.findall(r"`([^`\s]+)`", text):
        token = token.rstrip(".,;:")
        if re.search(r"[<>*{}$|]", token) or "://" in token:
            continue
        if token.startswith(TOP):
            out.append((token, ROOT / token))
        elif token.startswith("csrc/"):
            out.append((token, ROOT / "coop_dynamics" / "dynamics" / token))
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if "://" in target or target.startswith("#"):
            continue
        out.append((target, (page.parent / target.split("#")[0]).resolve()))
    return out


#: benchmarks/README.md is a dated log: its old runs name the modules of their day
PATHS = sorted(
    {(_name(p), w, str(t)) for p in PAGES if p.name != "README.md" or p.parent == ROOT for w, t in _paths(p)}
)


@pytest.mark.parametrize("page, written, target", PATHS, ids=[f"{p}:{w}" for p, w, _ in PATHS])
def test_named_paths_exist(page, written, target):
    path = Path(target)
    interface = any(path.with_name(path.name + ext).exists() for ext in (".srv", ".action", ".msg"))  # a type name
    assert path.exists() or interface, f"{page} names {written}: no such file or folder"
