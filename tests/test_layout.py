"""The layers and the lint rules of pyproject.toml hold: a change that breaks one fails here, the chain named."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> str:
    """The console script of a test dependency, beside this interpreter or on PATH."""
    beside = Path(sys.executable).with_name(name)
    found = str(beside) if beside.is_file() else shutil.which(name)
    assert found, f"{name} is not installed: pip install -e '.[test]'"
    return found


def test_import_layers_hold():
    r = subprocess.run([_tool("lint-imports")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout


def test_ruff_is_clean():
    r = subprocess.run([_tool("ruff"), "check", "."], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


PACKAGES = ("velnet", "data_tools", "benchmarks")
MAX_MODULE_LINES = 420  # "about 400": a module past it is split along its seams


def _modules():
    """Every Python file of the packages (tests may reach into the module they test; library code may not)."""
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _private_imports(path: Path, root: Path = ROOT) -> list[str]:
    """'file:line name' of each private name (one leading underscore) that path takes from another module."""
    import ast

    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.ImportFrom):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id not in ("self", "cls"):
            names = [node.attr]
        out += [f"{path.relative_to(root)}:{node.lineno} {n}" for n in names
                if n.startswith("_") and not n.startswith("__")]
    return out


def test_no_private_name_is_imported_across_modules():
    found = [hit for p in _modules() for hit in _private_imports(p)]
    assert not found, "private names taken across modules (give them a public name and a home): " + ", ".join(found)


def test_the_private_import_check_sees_both_forms(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from velnet.model import _hidden\nimport velnet.model as m\nm._other(1)\nself._fine = 1\n")
    hits = _private_imports(bad, tmp_path)
    assert [h.split()[-1] for h in hits] == ["_hidden", "_other"]


def test_no_module_is_over_about_400_lines():
    long = {str(p.relative_to(ROOT)): n for p in _modules() if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them along their seams): {long}"


def _git(*args: str) -> subprocess.CompletedProcess:
    """A git command in the repository (its output as text)."""
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_every_committed_report_names_a_clean_ancestor_revision():
    import re

    import pytest

    if _git("rev-parse", "--is-inside-work-tree").stdout.strip() != "true":
        pytest.skip("not a git checkout: the reports' revisions cannot be looked up")
    if _git("rev-parse", "--is-shallow-repository").stdout.strip() == "true":
        pytest.skip("a shallow clone: the reports' revisions are not in its history")
    tracked = [ROOT / p for p in _git("ls-files", "reports").stdout.split() if p.endswith(".md")]
    revisions = {}
    for path in tracked:
        for rev in re.findall(r"git revision `([^`]+)`", path.read_text()):
            revisions.setdefault(rev, []).append(str(path.relative_to(ROOT)))
    assert revisions, "no committed report names its git revision"
    bad = {r: ps for r, ps in revisions.items() if not re.fullmatch(r"[0-9a-f]{7,40}", r)}
    assert not bad, f"reports made from a tree no one can check out (dirty or unknown): {bad}"
    not_ancestor = {r: ps for r, ps in revisions.items() if _git("merge-base", "--is-ancestor", r, "HEAD").returncode}
    assert not not_ancestor, f"reports made at revisions that are not ancestors of HEAD: {not_ancestor}"
