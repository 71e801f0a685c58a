"""Gymnasium's MuJoCo v5 base models, as the robot cards name them.

This package holds the facts, as data (importing it imports no MuJoCo): the bases a
base-model card (:class:`rc_offline.cards.BaseModelCard`) may name with the XML each loads,
and what each ``*_v5.py`` env adds around its XML (:class:`BaseDynamics`). ``mjspec.py``
reads the XML inside the installed gymnasium package (never copied into this repository)
and checks a card against it when the card is loaded: the names its shifts use, the start
poses Gymnasium's reset draws, the limb geoms a size shift scales. Applying the shifts and
compiling the world's model is the world layer's (``rc_offline.envs.locomotion.model``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# The base models a base-model robot card may name, with the file each loads from the
# installed gymnasium package (gymnasium/envs/mujoco/assets/), the one its v5 env loads.
BASE_MODELS: dict[str, str] = {
    "HalfCheetah-v5": "half_cheetah.xml",
    "Hopper-v5": "hopper.xml",
    "Walker2d-v5": "walker2d_v5.xml",
    "Ant-v5": "ant.xml",
}


@dataclass(frozen=True)
class BaseDynamics:
    """What Gymnasium's ``*_v5.py`` env adds around the XML, at its constructor defaults:
    stepping, reset noise, observation layout, health (termination) and the x signal."""

    frame_skip: int
    reset_noise_scale: float
    qvel_noise: str  # 'uniform' in [-s, s] or 'normal' with std s (qpos noise is uniform)
    skip_qpos: int  # leading qpos left out of the observation (x; x and y for Ant)
    clip_qvel: float | None  # the observation clips qvel to +-this (Hopper, Walker2d)
    contact_forces: bool  # Ant: clipped cfrc_ext in obs and contact cost
    contact_force_range: tuple[float, float]
    health: str  # 'none', 'hopper', 'walker2d' or 'ant': which is_healthy
    healthy_z_range: tuple[float, float] = (-math.inf, math.inf)
    healthy_angle_range: tuple[float, float] = (-math.inf, math.inf)
    healthy_state_range: tuple[float, float] = (-math.inf, math.inf)
    x_body: int | None = None  # Ant: x from this body's xpos (main_body), else qpos[0]


BASE_DYNAMICS: dict[str, BaseDynamics] = {
    "HalfCheetah-v5": BaseDynamics(5, 0.1, "normal", 1, None, False, (-1.0, 1.0), "none"),
    "Hopper-v5": BaseDynamics(4, 5e-3, "uniform", 1, 10.0, False, (-1.0, 1.0), "hopper",
                              healthy_z_range=(0.7, math.inf), healthy_angle_range=(-0.2, 0.2),
                              healthy_state_range=(-100.0, 100.0)),
    "Walker2d-v5": BaseDynamics(4, 5e-3, "uniform", 1, 10.0, False, (-1.0, 1.0), "walker2d",
                                healthy_z_range=(0.8, 2.0), healthy_angle_range=(-1.0, 1.0)),
    "Ant-v5": BaseDynamics(5, 0.1, "normal", 2, None, True, (-1.0, 1.0), "ant",
                           healthy_z_range=(0.2, 1.0), x_body=1),
}
