"""Helpers of the reliability tests (no tests here): tree snapshots and one-line errors.

"Nothing lost" is checked by snapshotting every file (path, size, content hash) of the test's
temporary directory and of the repository's ``datasets/`` and ``runs/`` before and after a
failing command, and comparing.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REPO_DIRS = (REPO / "datasets", REPO / "runs")


def snapshot(*roots: Path, skip: tuple[str, ...] = ()) -> dict[str, tuple[int, str]]:
    """{path: (size, sha1)} of every file under ``roots``; directories as (-1, '').
    Files named in ``skip`` (e.g. a run's ``.lock``, which only says who writes) are left
    out."""
    out: dict[str, tuple[int, str]] = {}
    for root in roots:
        root = Path(root)
        if not root.exists():
            continue
        for p in sorted(root.rglob("*")):
            if p.name in skip:
                continue
            if p.is_dir():
                out[str(p)] = (-1, "")
            elif p.is_file():
                data = p.read_bytes()
                out[str(p)] = (len(data), hashlib.sha1(data).hexdigest())
    return out


def repo_snapshot() -> dict[str, int]:
    """What a stray write by rc-offline would change in the repository: every dataset file
    under ``datasets/`` (names and sizes) and the run folders directly under ``runs/``.

    Other engineers' runs and benchmarks write inside ``runs/`` and take locks at the same
    time, so run folders are compared by name only and dot-files (locks, partial writes) are
    left out.
    """
    out: dict[str, int] = {}
    datasets, runs = REPO_DIRS
    if datasets.exists():
        for p in sorted(datasets.rglob("*")):
            if not any(part.startswith(".") for part in p.relative_to(datasets).parts):
                out[str(p)] = p.stat().st_size if p.is_file() else -1
    if runs.exists():
        out.update({str(p): -1 for p in runs.iterdir() if not p.name.startswith(".")})
    return out


def one_line_error(err: str, *needles: str) -> str:
    """The CLI's stderr must be exactly one ``rc-offline CMD: error: ...`` line holding
    every needle; returns that line."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line, got:\n{err}"
    line = lines[0]
    assert line.startswith("rc-offline ") and ": error: " in line, line
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    return line
