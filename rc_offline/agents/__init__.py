"""Learners: SAC (MaxEnt RL) and its losses. Tensor code only, no file I/O."""

from rc_offline.agents.sac import SAC, Batch, SACConfig, metrics_to_floats

__all__ = ["SAC", "Batch", "SACConfig", "metrics_to_floats"]
