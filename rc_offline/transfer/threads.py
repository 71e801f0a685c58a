"""Torch threads against the machine's load, while a run goes on.

A process of stacked seeds may start with two torch threads on an idle machine (the runner's
choice, or ``--threads``). Two threads beside a process that keeps a core busy run 20-40x
slower than one (docs/BENCHMARKS.md, ``bench_sac.py --busy``), and a neighbour that starts
after the run did is not seen by the choice at start. :class:`NeighbourWatch` looks again
every few seconds: the machine's busy CPU time (``/proc/stat``) less this process's own
(``getrusage``) is what the others use, and the run keeps one thread per core they leave.
How many threads a run uses does not change what it computes (the V5a runs of
docs/BENCHMARKS.md give the same scores on one thread and on two).
``RC_OFFLINE_NEIGHBOUR_WATCH=off`` keeps the threads a run starts with (what the watch is
worth is measured by ``benchmarks/bench_seed_axis.py --neighbour-after``).
"""

from __future__ import annotations

import math
import os
import resource
import sys
import time
from pathlib import Path

import torch


def cpu_jiffies() -> tuple[int, int] | None:
    """The machine's (total, idle) CPU time so far, in jiffies summed over its cores; None
    where ``/proc/stat`` cannot be read."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    if len(fields) < 4:
        return None
    return sum(fields[:8]), fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait


def busy_between(first: tuple[int, int], second: tuple[int, int]) -> float:
    """Cores the machine kept busy between two :func:`cpu_jiffies` samples (0.0 if no time
    passed)."""
    (total0, idle0), (total1, idle1) = first, second
    if total1 <= total0:
        return 0.0
    return (os.cpu_count() or 1) * (1.0 - (idle1 - idle0) / (total1 - total0))


def cores_taken(busy: float, free_below: float = 0.5) -> int:
    """Whole cores counted as others' when they keep ``busy`` cores busy: the last one counts
    once its share is at least ``1 - free_below`` (half busy by default)."""
    return math.floor(busy + free_below)


def own_cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class NeighbourWatch:
    """Keeps torch's threads at most ``threads``, one per core other processes leave free
    (a core counts as theirs when they keep it at least half busy, and as free again when
    under a quarter), checked every ``every_s`` seconds by :meth:`check`. Does nothing for a
    single thread, or with ``RC_OFFLINE_NEIGHBOUR_WATCH=off``."""

    def __init__(self, threads: int, every_s: float = 10.0, log=None):
        self.threads, self.every_s = threads, every_s
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.cores = os.cpu_count() or 1
        watching = threads > 1 and os.environ.get("RC_OFFLINE_NEIGHBOUR_WATCH") != "off"
        self.last = self._sample() if watching else None

    @staticmethod
    def _sample() -> tuple[float, int, int, float] | None:
        jiffies = cpu_jiffies()
        return None if jiffies is None else (time.monotonic(), *jiffies, own_cpu_seconds())

    def others(self, since: tuple[float, int, int, float],
               now: tuple[float, int, int, float]) -> float:
        """Cores other processes kept busy between two samples."""
        (t0, *jiffies0, own0), (t1, *jiffies1, own1) = since, now
        if t1 <= t0:
            return 0.0
        return max(0.0, busy_between(jiffies0, jiffies1) - (own1 - own0) / (t1 - t0))

    def check(self) -> int:
        """Set the threads for the load since the last check (at most every ``every_s``);
        returns torch's thread count."""
        if self.last is None or time.monotonic() - self.last[0] < self.every_s:
            return torch.get_num_threads()
        now = self._sample()
        if now is None:
            return torch.get_num_threads()
        others, self.last = self.others(self.last, now), now
        current = torch.get_num_threads()
        # a core is theirs once they keep it half busy, and free again under a quarter busy,
        # so a neighbour near one half does not flip the threads at every check
        taken = cores_taken(others, 0.75 if current < self.threads else 0.5)
        wanted = max(1, min(self.threads, self.cores - taken))
        if wanted != current:
            self.log(f"other processes keep {others:.1f} of {self.cores} cores busy: "
                     f"{wanted} torch thread(s) now")
            torch.set_num_threads(wanted)
        return wanted
