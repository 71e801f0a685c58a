"""Quiet, offline-safe use of lerobot and Hugging Face ``datasets`` inside rc-offline."""

from __future__ import annotations

import logging
import os
from functools import cache


@cache
def quiet_lerobot() -> None:
    """Hide per-episode ``Map`` progress bars and the torchcodec fallback warning.

    The environment variable is what sticks: lerobot's ``SuppressProgressBars`` re-enables
    the bars on exit, which the variable overrides.
    """
    os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
    import datasets

    datasets.disable_progress_bars()
    datasets.logging.set_verbosity_error()
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
