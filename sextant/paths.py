"""Where files may go: secrets (keys, password hashes) are never written into a Git work tree."""

from __future__ import annotations

from pathlib import Path


def inside_git_tree(path: Path) -> Path | None:
    """The top of the Git work tree ``path`` lies in, or ``None``."""
    for parent in [path, *path.parents]:
        if (parent / ".git").exists():
            return parent
    return None
