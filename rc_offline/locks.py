"""Lock-file helpers shared by the locks of datasets, run directories and runners."""

from __future__ import annotations

import os
from pathlib import Path


def lock_pid(path: Path) -> int:
    """The pid written in lock file ``path``; 0 when it is missing, empty or unreadable."""
    try:
        return int(Path(path).read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def pid_alive(pid: int) -> bool:
    """True if a process with ``pid`` exists (a lock naming a dead pid is stale)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True
