"""Combining the compensation terms (paper Algorithm 1) and compensation-driven exploration."""

from __future__ import annotations

from typing import Any


def combined_reward(r_src: Any, delta_dyn: Any = None, delta_task: Any = None,
                    w_dyn: float = 1.0, w_task: float = 1.0) -> Any:
    """r~ = r_src + w_dyn Δr_dyn + w_task Δr_task; a term given as None counts as 0."""
    out = r_src
    if delta_dyn is not None and w_dyn != 0.0:
        out = out + w_dyn * delta_dyn
    if delta_task is not None and w_task != 0.0:
        out = out + w_task * delta_task
    return out


def alpha_scale(delta_r: Any, theta: float, scale: float = 1.0) -> Any:
    """Per-sample multiplier of SAC's alpha: 1 + theta |Δr| / scale (SPEC §3, paper V6).

    theta = 0 gives exactly 1 everywhere, i.e. plain SAC. ``scale`` normalises |Δr| (e.g. its
    running mean), so theta is unit-free.
    """
    if scale <= 0:
        raise ValueError(f"alpha_scale: scale must be > 0, got {scale}")
    return 1.0 + theta * abs(delta_r) / scale
