"""A base model's ``MjSpec``: its XML inside the installed gymnasium package, the compiled
unshifted model, the names a card's shifts may use, the limb geoms a size shift scales, and
a base-model card checked against all of it when it is loaded (this module imports MuJoCo;
:mod:`rc_offline.base_models` itself does not)."""

from __future__ import annotations

import warnings
from functools import cache
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from rc_offline.base_models import BASE_DYNAMICS, BASE_MODELS
from rc_offline.errors import suggest

if TYPE_CHECKING:
    from rc_offline.cards import BaseModelCard


# -- the XML ---------------------------------------------------------------------------------
def base_xml(base: str) -> Path:
    """The XML of ``base`` inside the installed gymnasium package, found from its install
    record: neither importing gymnasium nor asking the import system, whose finders include
    the hook that registers rc-offline's ids once gymnasium is imported (``rc_offline``)."""
    try:
        root = Path(distribution("gymnasium").locate_file("gymnasium"))
    except PackageNotFoundError:
        raise RuntimeError("gymnasium is not installed; base-model robots load its XML") \
            from None
    return root / "envs" / "mujoco" / "assets" / BASE_MODELS[base]


def load_spec(base: str) -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(base_xml(base)))


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """``spec.compile()``, without the deprecation warning of HalfCheetah's ``settotalmass``
    (kept: it is what makes the compiled cheetah Gymnasium's)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*settotalmass.*")
        return spec.compile()


@cache
def reference_model(base: str) -> mujoco.MjModel:
    """The unshifted compiled model of ``base`` (shared: read it, never write it)."""
    return compile_spec(load_spec(base))


# -- names -----------------------------------------------------------------------------------
def actuator_name(actuator: mujoco.MjsActuator) -> str:
    """An actuator's name, or for an unnamed one (Hopper, Walker2d, Ant) its joint's."""
    return actuator.name or actuator.target


def body_name(body: mujoco.MjsBody) -> str:
    """A body's name, or for an unnamed one (Ant's lower legs) its first joint's."""
    if body.name or not body.joints:
        return body.name
    return body.joints[0].name


def bodies_by_name(spec: mujoco.MjSpec) -> dict[str, mujoco.MjsBody]:
    return {body_name(b): b for b in spec.bodies if b != spec.worldbody and body_name(b)}


def actuators_by_name(spec: mujoco.MjSpec) -> dict[str, mujoco.MjsActuator]:
    return {actuator_name(a): a for a in spec.actuators}


_SCALAR_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


@cache
def model_names(base: str) -> dict[str, list[str]]:
    """Names each name -> factor field accepts: joints (with a range), bodies, actuators."""
    spec, model = load_spec(base), reference_model(base)
    ranged = [model.joint(i).name for i in range(model.njnt)
              if model.jnt_limited[i] and model.jnt_type[i] in _SCALAR_JOINTS]
    return {"joints": ranged, "all_joints": [j.name for j in spec.joints],
            "bodies": list(bodies_by_name(spec)),
            "actuators": list(actuators_by_name(spec))}


# -- the limbs a size shift scales -------------------------------------------------------------
LINE_GEOMS = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))


def body_anchor(spec: mujoco.MjSpec, body: mujoco.MjsBody) -> np.ndarray:
    """The fixed point of a body's scaling, in its frame: the trunk (a child of the world)
    grows from where its legs attach (the mean of its child bodies' positions), a limb from
    the hinge it turns about; a body with neither from its origin."""
    if body.parent == spec.worldbody and body.bodies:
        return np.mean([np.asarray(c.pos, float) for c in body.bodies], axis=0)
    for joint in body.joints:
        if joint.type in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_BALL):
            return np.asarray(joint.pos, float)
    return np.zeros(3)


def geom_axis(model: mujoco.MjModel, gid: int) -> np.ndarray:
    axis = np.zeros(3)
    mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), model.geom_quat[gid])
    return axis


def _is_limb(model: mujoco.MjModel, gid: int, anchor: np.ndarray) -> bool:
    """A capsule or cylinder whose axis passes within its radius of the anchor, or a sphere
    holding the anchor: the part of the body that the scaling stretches."""
    pos, radius = model.geom_pos[gid], model.geom_size[gid, 0]
    if model.geom_type[gid] in LINE_GEOMS:
        offset = anchor - pos
        off_axis = offset - np.dot(offset, geom_axis(model, gid)) * geom_axis(model, gid)
        return bool(np.linalg.norm(off_axis) <= radius + 1e-9)
    if int(model.geom_type[gid]) == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return bool(np.linalg.norm(anchor - pos) <= radius + 1e-9)
    return False


def limb_geoms(spec: mujoco.MjSpec, frames: mujoco.MjModel,
               body: mujoco.MjsBody) -> list[mujoco.MjsGeom]:
    """The geoms of ``body`` a size shift scales (``frames``: the compiled unshifted model,
    which gives every geom's frame in its body); a ValueError naming the body if it has
    none."""
    anchor = body_anchor(spec, body)
    geoms = list(body.geoms)
    limbs = [g for g in geoms if _is_limb(frames, g.id, anchor)]
    if not limbs:
        raise ValueError(f"body {body_name(body)!r} has no capsule, cylinder or sphere through "
                         f"its anchor to scale (geoms: {[g.name for g in geoms]})")
    return limbs


# -- a card checked against its base -----------------------------------------------------------
def check_card(card: BaseModelCard) -> None:
    """Every name a card's mappings use exists in its base, no joint range is cut so far that
    a start pose Gymnasium's reset can draw falls outside it, at least one actuator works,
    and every body a size shift names has limbs to scale; a ValueError naming the field
    otherwise."""
    names = model_names(card.base)
    _check_names("joint_range_scale", card.joint_range_scale, names["joints"], card.base,
                 names["all_joints"], "joint")
    _check_names("geom_size_scale", card.geom_size_scale, names["bodies"], card.base, [],
                 "body")
    _check_names("actuator_gains", card.actuator_gains, names["actuators"], card.base, [],
                 "actuator")
    gains = [card.actuator_gains.get(a, 1.0) for a in names["actuators"]]
    if not any(gains):
        raise ValueError("field 'actuator_gains' must leave at least one actuator working")
    for joint, factor in card.joint_range_scale.items():
        _check_start_pose(card.base, joint, factor)
    if card.geom_size_scale:
        spec = load_spec(card.base)
        frames, bodies = compile_spec(spec), bodies_by_name(spec)
        for name in card.geom_size_scale:
            try:
                limb_geoms(spec, frames, bodies[name])
            except ValueError as err:
                raise ValueError(f"field 'geom_size_scale': {err}") from None


def _check_names(field: str, mapping: dict, known: list[str], base: str, unranged: list[str],
                 what: str) -> None:
    for name in mapping:
        if name in known:
            continue
        if name in unranged:
            raise ValueError(f"field {field!r}: joint {name!r} of {base} has no range to "
                             f"scale (unlimited or free); ranged joints: {', '.join(known)}")
        raise ValueError(f"field {field!r}: unknown {what} {name!r} of {base} "
                         f"({suggest(str(name), known)})")


def _check_start_pose(base: str, joint: str, factor: float) -> None:
    """The scaled range must hold every start pose the unshifted one holds: qpos0 +- the
    reset noise, as far as it lies inside the unshifted range (Hopper's knees start at their
    0 limit; Ant's ankles start outside theirs, so any factor passes there)."""
    model = reference_model(base)
    j = model.joint(joint)
    q0 = float(model.qpos0[j.qposadr[0]])
    noise = BASE_DYNAMICS[base].reset_noise_scale
    lo, hi = (float(v) for v in model.jnt_range[j.id])
    need_lo, need_hi = max(lo, q0 - noise), min(hi, q0 + noise)
    if need_lo > need_hi:
        return
    new_lo, new_hi = lo * factor, hi * factor
    if new_lo > need_lo or new_hi < need_hi:
        raise ValueError(
            f"field 'joint_range_scale': {joint!r} x {factor:g} gives range "
            f"[{new_lo:.4g}, {new_hi:.4g}], which leaves out start poses in "
            f"[{need_lo:.4g}, {need_hi:.4g}] that Gymnasium's reset draws (qpos0 {q0:g} "
            f"+- noise {noise:g}, within the range [{lo:.4g}, {hi:.4g}]); use a larger factor")
