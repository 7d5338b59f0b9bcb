"""Where things are: secrets (keys, password hashes) are never written into a Git work tree; the
commit an evaluation or benchmark ran is read from ``.git`` for its conditions."""

from __future__ import annotations

from pathlib import Path


def inside_git_tree(path: Path) -> Path | None:
    """The top of the Git work tree ``path`` lies in, or ``None``."""
    for parent in [path, *path.parents]:
        if (parent / ".git").exists():
            return parent
    return None


REPO_ROOT = Path(__file__).resolve().parents[1]


def git_commit(root: Path = REPO_ROOT) -> str:
    """The checked-out commit, read from ``.git`` itself: no git process (it may take the index lock)."""
    git = root / ".git"
    try:
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref: "):
            return head
        ref = head[5:]
        if (git / ref).exists():
            return (git / ref).read_text().strip()
        for line in (git / "packed-refs").read_text().splitlines():
            if line.endswith(" " + ref):
                return line.split()[0]
    except OSError:
        pass
    return "unknown"
