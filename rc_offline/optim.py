"""Adam stepped with explicit gradients, for learners that run thousands of small updates.

``torch.optim.Adam(fused=True)`` spends most of a small network's step in Python
bookkeeping (hooks, grouping tensors by device, collecting ``.grad``), ~0.6 ms per step on
this project's CPU, and a transfer run takes four per update (actor, critics, temperature,
domain classifiers); the classifiers' non-fused Adam cost ~2 ms. :class:`FusedAdam` calls the same
fused kernel directly on gradients from ``torch.autograd.grad``, so there is no ``.grad`` to
zero either. The arithmetic is the kernel's: results are bit-identical to
``torch.optim.Adam(fused=True)`` (tested), and the checkpoint layout is the one
``Optimizer.state_dict()`` has (``{index: {"step", "exp_avg", "exp_avg_sq"}}``), so
checkpoints written with ``torch.optim.Adam`` load.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
from torch import Tensor


class FusedAdam:
    """Adam (Kingma & Ba 2015, L2 ``weight_decay`` as ``torch.optim.Adam``) over fixed params."""

    def __init__(self, params: Iterable[Tensor], lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 0.0):
        self.params = list(params)
        self.lr, (self.beta1, self.beta2), self.eps = lr, betas, eps
        self.weight_decay = weight_decay
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        # float32 step counters on the parameters' device, as the fused torch.optim.Adam keeps
        self.step_count = [torch.zeros((), dtype=torch.float32, device=p.device)
                           for p in self.params]

    def step(self, grads: Sequence[Tensor]) -> None:
        """One Adam step with ``grads`` (one per parameter, same order); updates in place."""
        torch._foreach_add_(self.step_count, 1)
        torch._fused_adam_(self.params, self._laid_out(grads), self.exp_avg, self.exp_avg_sq, [],
                           self.step_count, lr=self.lr, beta1=self.beta1, beta2=self.beta2,
                           weight_decay=self.weight_decay, eps=self.eps, amsgrad=False,
                           maximize=False)

    def _laid_out(self, grads: Sequence[Tensor]) -> list[Tensor]:
        """The fused kernel walks gradient and parameter memory in the same order, so a
        gradient with other strides (e.g. through a transposed weight) is made contiguous."""
        return [g if g.stride() == p.stride() else g.contiguous()
                for g, p in zip(grads, self.params, strict=True)]

    def minimize(self, loss: Tensor, max_norm: float | None = None, groups: int = 1) -> None:
        """One step down ``loss``'s gradient, clipped to total norm ``max_norm`` if given, for
        each of ``groups`` independent learners stacked along the parameters' first axis."""
        grads = self._laid_out(torch.autograd.grad(loss, self.params))
        if max_norm is not None:
            clip_grad_norm_(grads, max_norm, groups)
        self.step(grads)

    def state_dict(self) -> dict[int, dict[str, Tensor]]:
        return {i: {"step": s, "exp_avg": m, "exp_avg_sq": v} for i, (s, m, v) in
                enumerate(zip(self.step_count, self.exp_avg, self.exp_avg_sq, strict=True))}

    def load_state_dict(self, state: dict[int, dict[str, Tensor]]) -> None:
        """Restore moments; parameters missing from ``state`` (never stepped) keep zeros."""
        with torch.no_grad():
            for i, entry in state.items():
                self.step_count[i].copy_(torch.as_tensor(entry["step"]).reshape(()))
                self.exp_avg[i].copy_(entry["exp_avg"])
                self.exp_avg_sq[i].copy_(entry["exp_avg_sq"])

    def step_state(self, prefix: str) -> dict[str, Tensor]:
        """The step counters as ``{prefix}{index}.step`` (the checkpoint layout; the moments
        are saved by the learner, which may hold several seeds in one parameter)."""
        return {f"{prefix}{i}.step": step for i, step in enumerate(self.step_count)}

    def load_step_state(self, state: dict[str, Tensor], prefix: str) -> None:
        """Inverse of :meth:`step_state`; a counter missing from ``state`` stays as it is."""
        with torch.no_grad():
            for i, step in enumerate(self.step_count):
                if f"{prefix}{i}.step" in state:
                    step.copy_(state[f"{prefix}{i}.step"].reshape(()))


def clip_grad_norm_(grads: Sequence[Tensor], max_norm: float, groups: int = 1) -> None:
    """Scale ``grads`` in place to a total L2 norm of at most ``max_norm`` — the rule of
    ``torch.nn.utils.clip_grad_norm_``, applied to explicit gradients. With ``groups`` > 1
    the first axis of every gradient holds that many stacked learners (seeds), each clipped
    by its own norm."""
    grads = list(grads)
    if groups == 1:
        total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
        torch._foreach_mul_(grads, (max_norm / (total + 1e-6)).clamp_max(1.0))
        return
    per_group = [torch.linalg.vector_norm(g.reshape(groups, -1), dim=1) for g in grads]
    total = torch.linalg.vector_norm(torch.stack(per_group), dim=0)  # (groups,)
    scale = (max_norm / (total + 1e-6)).clamp_max(1.0)
    for g in grads:
        g.view(groups, -1).mul_(scale[:, None])
