"""Compile a base-model robot card: Gymnasium's v5 XML, shifted in a ``mujoco.MjSpec``.

An unshifted card compiles to the same ``MjModel``, array for array, as
``MjModel.from_xml_path`` on the XML inside the installed gymnasium package, which is what
``gymnasium.make(base)`` steps. Each shift edits only the spec elements it names; ODRL
(OffDynamicsRL/off-dynamics-rl, commit 34bba73, envs/mujoco/assets/) is what they match,
see :class:`rc_offline.cards.BaseModelCard`. The base models themselves (their XML, names,
:class:`~rc_offline.base_models.BaseDynamics`, the limbs a size shift scales) live in
:mod:`rc_offline.base_models`, beside the cards.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from rc_offline.base_models.mjspec import (
    LINE_GEOMS,
    actuators_by_name,
    bodies_by_name,
    body_anchor,
    compile_spec,
    geom_axis,
    limb_geoms,
    load_spec,
)
from rc_offline.cards import BaseModelCard
from rc_offline.errors import RcOfflineError


# -- shifts ----------------------------------------------------------------------------------
def build_locomotion_model(card: BaseModelCard) -> mujoco.MjModel:
    """The compiled model of ``card``: a fresh ``MjModel`` (safe to modify)."""
    spec = shifted_spec(card)
    try:
        return compile_spec(spec)
    except ValueError as err:  # MuJoCo refuses the shifted model, e.g. a mass scaled to ~0
        raise RcOfflineError(f"robot card {card.name!r}: the shifted {card.base} does not "
                             f"compile: {str(err).splitlines()[0]}") from None


def shifted_spec(card: BaseModelCard) -> mujoco.MjSpec:
    """Gymnasium's spec of ``card.base`` with the card's shifts applied; an unshifted card
    leaves it untouched, so it compiles bit for bit to Gymnasium's model."""
    spec = load_spec(card.base)
    if card.geom_size_scale:  # geometry first: the mass shift scales what it yields
        bodies = bodies_by_name(spec)
        frames = compile_spec(spec)
        for name, factor in card.geom_size_scale.items():
            length, radius = factor if isinstance(factor, tuple) else (factor, factor)
            scale_body(spec, frames, bodies[name], length, radius)
    if card.gravity_scale != 1.0:
        spec.option.gravity = spec.option.gravity * card.gravity_scale
    if card.friction_scale != 1.0:
        for geom in spec.geoms:
            if card.friction_floor or geom.parent != spec.worldbody:
                geom.friction = geom.friction * card.friction_scale
    for name, factor in card.joint_range_scale.items():
        joint = spec.joint(name)
        joint.range = joint.range * factor
    actuators = actuators_by_name(spec)
    for name, factor in card.actuator_gains.items():
        actuators[name].gear = actuators[name].gear * factor
    if card.mass_scale != 1.0:
        scale_mass(spec, card.mass_scale)
    return spec


def scale_mass(spec: mujoco.MjSpec, factor: float) -> None:
    """Every body's mass and inertia x ``factor``: geom densities and explicit masses, explicit
    body inertials, and a ``settotalmass`` (HalfCheetah's 14 kg) if the model has one."""
    for geom in spec.geoms:
        geom.density = geom.density * factor
        if not math.isnan(geom.mass):
            geom.mass = geom.mass * factor
    for body in spec.bodies:
        if body.explicitinertial:
            body.mass = body.mass * factor
            body.inertia = body.inertia * factor
            if not np.isnan(body.fullinertia).any():
                body.fullinertia = body.fullinertia * factor
    if spec.compiler.settotalmass > 0:
        spec.compiler.settotalmass = spec.compiler.settotalmass * factor


def scale_body(spec: mujoco.MjSpec, frames: mujoco.MjModel, body: mujoco.MjsBody,
               length: float, radius: float) -> None:
    """ODRL's morphology shift as one rule: the body's limb geoms (``limb_geoms`` of
    :mod:`rc_offline.base_models.mjspec`) are scaled about its anchor (``body_anchor``) --
    offset from the anchor and half-length x ``length``, radius x ``radius``; everything
    else on the body (other geoms such as the cheetah's head, and the child bodies with their
    joints) keeps its offset from the nearest of the anchor and the limb ends, so what was
    attached stays attached.

    Against ODRL's XMLs (commit 34bba73) this gives exactly: ``hopper_morph_foot_medium``
    (foot x 0.6: fromto -0.078..0.156 about the foot joint, radius 0.036),
    ``hopper_morph_torso_medium`` (torso [1.6, 2.0]: from the hip at z 1.05 up to 1.69,
    radius 0.1) and ``halfcheetah_morph_torso_medium`` (torso [0.5, 1.0]: fromto -0.25..0.25,
    head moved to x 0.35, thighs to x +-0.25; ``settotalmass`` keeps 14 kg, as in ODRL).

    ``frames`` is the compiled unshifted model: it gives every geom's frame in its body
    (fromto and axis-angle resolved), which the spec does not hold in one form.
    """
    anchor = body_anchor(spec, body)
    limbs = limb_geoms(spec, frames, body)
    limb_ids = {g.id for g in limbs}
    ends: list[tuple[np.ndarray, np.ndarray]] = [(anchor, anchor)]  # (before, after)
    for g in limbs:
        pos = frames.geom_pos[g.id]
        if frames.geom_type[g.id] in LINE_GEOMS:
            half = frames.geom_size[g.id, 1] * geom_axis(frames, g.id)
            ends += [(e, anchor + length * (e - anchor)) for e in (pos - half, pos + half)]
        _scale_geom(g, anchor, length, radius)
    for g in body.geoms:
        if g.id not in limb_ids:
            g.pos = g.pos + _moved(np.asarray(g.pos, float), ends)
    for child in body.bodies:
        child.pos = child.pos + _moved(np.asarray(child.pos, float), ends)


def _scale_geom(geom: mujoco.MjsGeom, anchor: np.ndarray, length: float, radius: float) -> None:
    if not np.isnan(geom.fromto[0]):  # a fromto capsule: scale its two ends
        ends = np.asarray(geom.fromto, float).reshape(2, 3)
        geom.fromto = (anchor + length * (ends - anchor)).ravel()
    else:
        geom.pos = anchor + length * (np.asarray(geom.pos, float) - anchor)
    size = np.array(geom.size, float)
    if int(geom.type) in LINE_GEOMS and np.isnan(geom.fromto[0]):
        size[1] *= length
    size[0] *= radius
    geom.size = size


def _moved(point: np.ndarray, ends: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """How far the reference point (anchor or limb end) nearest ``point`` moved."""
    before, after = min(ends, key=lambda e: float(np.linalg.norm(point - e[0])))
    return after - before
