"""The git revision a result was computed at, and the uncommitted changes it was computed with: a report names
both, so no number is ever attributed to a tree that cannot be checked out."""

from __future__ import annotations

import subprocess
from pathlib import Path


def git_changes() -> list[str]:
    """The tracked files with uncommitted changes in velnet's tree (empty where clean or not a git checkout)."""
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [line[3:].strip() for line in out.splitlines() if line.strip()]


def git_revision() -> str:
    """The current git commit (with +dirty when the tree has changes: git_changes names them), or 'unknown'."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).parent, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (rev + ("+dirty" if git_changes() else "")) or "unknown"


def revision_text(meta: dict) -> str:
    """A result's revision for a report: `abc1234`, or `abc1234+dirty` with the files it changed (or 'not recorded')."""
    rev = str(meta.get("git_revision", "?"))
    if not rev.endswith("+dirty"):
        return f"`{rev}`"
    changed = meta.get("git_changes") or []
    return f"`{rev}`, uncommitted changes to " + (", ".join(f"`{c}`" for c in changed) if changed else "files not recorded")
