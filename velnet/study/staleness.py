"""Whether a committed report is older than the code it reads.

A report folder's READMEs name the experiments they were made from (`results/<exp>.json`) and the git revision
they were made at. The code an experiment reads is its module and every velnet or data_tools module it imports,
transitively, with the study runner's (which renders, trains and predicts for it); read from the source, not
from a running interpreter, so a lazy import inside a function counts.
A report is stale where git shows a commit after its revision that changed one of those files; reports/README.md
lists each folder with what changed since, so nobody quotes a number the code would no longer give.
"""

from __future__ import annotations

import ast
import functools
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

from ..experiments import MODULES

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("velnet", "data_tools")


def module_file(module: str) -> Path | None:
    """The source file of a velnet or data_tools module ('velnet.model'), or None where there is none."""
    p = ROOT.joinpath(*module.split("."))
    if (p / "__init__.py").is_file():
        return p / "__init__.py"
    return p.with_suffix(".py") if p.with_suffix(".py").is_file() else None


@functools.cache
def _imports(path: Path, module: str) -> frozenset[str]:
    """The velnet / data_tools modules one source file imports, relative imports resolved (parsed once a process:
    every report folder's closure walks the same modules)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(parts + ([node.module] if node.module else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        found |= {n for n in names if n.split(".")[0] in PACKAGES and module_file(n) is not None}
    return frozenset(found)


def code_files(module: str) -> list[str]:
    """Repository-relative source files of a module and of everything it imports from velnet and data_tools."""
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        if m in seen or module_file(m) is None:
            continue
        seen.add(m)
        todo += sorted(_imports(module_file(m), m) - seen)
    return sorted({module_file(m).relative_to(ROOT).as_posix() for m in seen})


def changed_since(revision: str, files: list[str]) -> list[tuple[str, str, int]] | None:
    """(file, latest commit, its time in s since the epoch) for each of files whose content a commit after
    `revision` changed; None where git cannot tell. Two git calls, whatever the number of files."""
    rev = revision.removesuffix("+dirty")
    try:
        names = subprocess.run(["git", "diff", "--name-only", f"{rev}..HEAD", "--", *files], capture_output=True,
                               text=True, cwd=ROOT, timeout=30)
        if names.returncode != 0:
            return None
        log = subprocess.run(["git", "log", "--format=%x00%h %ct", "--name-only", f"{rev}..HEAD", "--", *files],
                             capture_output=True, text=True, cwd=ROOT, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    latest: dict[str, tuple[str, int]] = {}
    for entry in log.stdout.split("\0")[1:]:  # newest first: a file's first entry is its latest change
        head, *paths = [line for line in entry.splitlines() if line.strip()]
        commit, when = head.split()
        for path in paths:
            latest.setdefault(path.strip(), (commit, int(when)))
    return [(f, *latest.get(f, ("?", 0))) for f in names.stdout.split()]


@dataclass(frozen=True)
class FolderAge:
    """A report folder: the revision it names, the experiments it was made from, the code changed since."""

    folder: str
    revision: str
    experiments: tuple[str, ...]
    changed: tuple[tuple[str, str], ...] | None


def folder_age(folder: Path) -> FolderAge:
    """Read a report folder's READMEs for its revision and experiments, and ask git what changed since."""
    text = "\n".join(p.read_text() for p in sorted(folder.rglob("README.md")))
    revs = re.findall(r"git revision `([^`]+)`", text)
    exps = tuple(dict.fromkeys(e for e in re.findall(r"results/(\w+)\.json", text) if e in MODULES))
    if not revs or not exps:
        return FolderAge(folder.name, revs[0] if revs else "?", exps, None)
    # the experiment's own modules, and the study's machinery that rendered, trained and ran the models it read
    files = sorted({f for m in (*(f"velnet.experiments.{MODULES[e]}" for e in exps), "velnet.study.runner")
                    for f in code_files(m)})
    changed = changed_since(revs[0], files)
    if changed is None:
        return FolderAge(folder.name, revs[0], exps, None)
    # the most recent change first: what moved last is what a reader of an old number asks about
    return FolderAge(folder.name, revs[0], exps,
                     tuple((f, c) for f, c, _ in sorted(changed, key=lambda fct: (-fct[2], fct[0]))))


def age_cell(age: FolderAge, most: int = 3) -> str:
    """'current' or 'code changed since: N files, latest at abc1234 (...)' for one folder; 'not known' where git or the
    README cannot say."""
    if age.changed is None:
        return "not known (no revision or experiment named, or no git history)"
    if not age.changed:
        return "current: no code it reads changed since"
    latest = age.changed[0][1]  # folder_age sorts the most recent first
    shown = ", ".join(f"`{f}`" for f, _ in age.changed[:most])
    more = f" and {len(age.changed) - most} more" if len(age.changed) > most else ""
    return f"**code changed since**: {shown}{more}, latest at `{latest}`; its numbers are its revision's"

