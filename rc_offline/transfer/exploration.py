"""Compensation-driven exploration (SPEC §3, paper V6 and §3.3 "changing theta").

A large |Δr| marks state-actions where source and target disagree, so the entropy bonus is
raised there: each sample gets its own temperature

    alpha(s, a) = alpha * (1 + theta * |Δr(s, a)| / scale),

with ``scale`` a running mean of |Δr| (theta is unit-free). theta itself is adapted from
whether exploration pays off on the target: after each evaluation, if the target return
improved on the previous one, theta grows by ``up``, otherwise it shrinks by ``down``, and it
stays in [0, theta_max]. theta0 = 0 stays 0 forever and :meth:`ThetaController.alpha_scale`
then returns None, so SAC runs its plain (scalar alpha) path bit for bit.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


class ThetaController:
    """theta of compensation-driven exploration, its |Δr| scale and its adaptation rule."""

    def __init__(self, theta0: float, *, up: float = 1.25, down: float = 0.8,
                 theta_max: float = 10.0, scale_momentum: float = 0.99, adapt: bool = True):
        if theta0 < 0 or theta_max < 0:
            raise ValueError("theta0 and theta_max must be >= 0")
        if not (up >= 1.0 and 0.0 < down <= 1.0):
            raise ValueError("need up >= 1 and 0 < down <= 1")
        self.theta = min(float(theta0), float(theta_max))
        self.up, self.down, self.theta_max = float(up), float(down), float(theta_max)
        self.scale_momentum, self.adapt = float(scale_momentum), bool(adapt)
        self.scale = 1.0  # running mean of |Δr|; starts at 1 so the first batch is not blown up
        self.last_return: float | None = None  # target return at the previous observation
        self.increases = self.decreases = 0

    @property
    def active(self) -> bool:
        return self.theta > 0.0

    def alpha_scale(self, delta: Tensor) -> Tensor | None:
        """Per-sample multiplier 1 + theta |Δr| / scale of SAC's alpha, or None at theta = 0.

        Updates the running |Δr| scale (with the batch mean) before normalising.
        """
        if not self.active:
            return None
        magnitude = delta.detach().abs()
        m = self.scale_momentum
        self.scale = m * self.scale + (1.0 - m) * float(magnitude.mean())
        return 1.0 + self.theta * magnitude / max(self.scale, 1e-6)

    def observe(self, eval_return: float) -> float:
        """Adapt theta from a new target return; returns theta after the update.

        The first observation only sets the reference. Non-finite returns are ignored.
        """
        if not math.isfinite(eval_return):
            return self.theta
        if self.adapt and self.active and self.last_return is not None:
            if eval_return > self.last_return:  # exploration paid off: explore more
                self.theta = min(self.theta * self.up, self.theta_max)
                self.increases += 1
            else:
                self.theta *= self.down
                self.decreases += 1
        self.last_return = float(eval_return)
        return self.theta

    # -- checkpoints: plain JSON -------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"theta": self.theta, "scale": self.scale, "last_return": self.last_return,
                "increases": self.increases, "decreases": self.decreases}

    def load_state_dict(self, state: dict) -> None:
        self.theta, self.scale = float(state["theta"]), float(state["scale"])
        last = state["last_return"]
        self.last_return = None if last is None else float(last)
        self.increases, self.decreases = int(state["increases"]), int(state["decreases"])

    def state_tensor(self) -> Tensor:
        """The state as one float64 tensor (for a safetensors checkpoint); NaN = no return."""
        last = math.nan if self.last_return is None else self.last_return
        return torch.tensor([self.theta, self.scale, last, self.increases, self.decreases],
                            dtype=torch.float64)

    def load_state_tensor(self, t: Tensor) -> None:
        theta, scale, last, inc, dec = t.tolist()
        self.load_state_dict({"theta": theta, "scale": scale,
                              "last_return": None if math.isnan(last) else last,
                              "increases": inc, "decreases": dec})


def pad_alpha_scale(scale: Tensor | None, size: int) -> Tensor | None:
    """A multiplier for the first ``len(scale)`` samples of a batch of ``size``; the rest
    (true-reward target samples, uncompensated samples) keep plain alpha (1)."""
    if scale is None:
        return None
    out = torch.ones(size, device=scale.device, dtype=scale.dtype)
    out[: scale.numel()] = scale
    return out


__all__ = ["ThetaController", "pad_alpha_scale"]
