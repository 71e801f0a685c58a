"""Same seed, same machine, CPU => the same dataset, byte for byte; another seed differs.

(The transfer counterpart, identical metrics.csv for one seed and different ones for
another, is ``test_reliability_resume.py::test_same_seed_same_metrics_other_seed_differs``.)
Collection runs in separate processes, so hash randomisation (``PYTHONHASHSEED``) differs
between the two runs of one seed, as it does between two real invocations.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from test_reliability_support import snapshot


def _collect(out: Path, seed: int, hash_seed: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "rc_offline.cli", "collect", "--policy", "mixed",
            "--episodes", "4", "--batch", "4", "--seed", str(seed), "--out", str(out)]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONHASHSEED": hash_seed,
                                 "OMP_NUM_THREADS": "1"})


def test_collect_is_byte_identical_for_one_seed(tmp_path):
    # same directory name (the repo id local/NAME is in the card), different parents
    runs = {"a": (0, "1"), "b": (0, "2"), "other": (1, "1")}
    procs = {k: _collect(tmp_path / k / "ds", seed, hs) for k, (seed, hs) in runs.items()}
    for proc in procs.values():
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err[-2000:]

    def files(name: str) -> dict[str, tuple[int, str]]:
        root = tmp_path / name / "ds"
        return {str(Path(p).relative_to(root)): v for p, v in snapshot(root).items()}

    a, b, other = files("a"), files("b"), files("other")
    data = "data/chunk-000/file-000.parquet"
    assert data in a and a == b  # every file: data, episodes, info, stats, card, metadata
    assert other[data] != a[data]
    assert other["meta/rc_offline.json"] != a["meta/rc_offline.json"]  # seed and returns
