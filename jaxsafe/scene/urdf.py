"""URDF robots: MuJoCo compiles the URDF, jaxsafe adds what MuJoCo's URDF compiler drops.

MuJoCo reads a URDF's links, joints, joint ``<limit lower upper>`` (its
``jnt_range``), ``<limit effort>`` (its ``actuatorfrcrange``) and collision
geometry (meshes become mesh geoms). It has no joint velocity limit, so a
URDF's ``<limit velocity>`` is lost; a URDF has no acceleration limit at all.
:func:`load_urdf` reads the joints' ``<limit>`` from the URDF XML itself,
sets ``actuatorfrcrange = [-effort, effort]`` on each joint with an effort
(what MuJoCo 3.x does itself; set here so the torque limits do not depend on
the version) and checks the compiled model against the XML (:func:`check_against_model`).
Obstacles come from an MJCF file or string, the URDF robot attached to its
world at the origin (``MjSpec.attach``): its geoms, assets, options,
``<contact><exclude>`` (which may name the URDF's links) and ``<custom>``
numerics are the model's.
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

__all__ = ["urdf_joints", "load_urdf", "check_against_model", "urdf_velocity_limits"]

# URDF joint types MuJoCo compiles to a hinge or a slide
_MOVING = {"revolute": "hinge", "continuous": "hinge", "prismatic": "slide"}
_EMPTY_PREFIX = "Attaching a spec with an empty prefix"


def urdf_joints(path: str) -> dict[str, dict]:
  """``{joint name: {"type", "lower", "upper", "velocity", "effort"}}`` of the URDF's moving
  joints (revolute, continuous, prismatic); an attribute the ``<limit>`` lacks is None.

  Raises:
    ValueError: the file is not URDF XML (a ``<robot>`` root), or a limit attribute is not
      a number (naming the joint).
  """
  try:
    root = ET.parse(path).getroot()
  except ET.ParseError as e:
    raise ValueError(f"URDF {path!r} is not well-formed XML ({e})") from e
  if root.tag != "robot":
    raise ValueError(f"URDF {path!r}: the root element is <{root.tag}>, a URDF's is <robot>")
  out = {}
  for joint in root.iter("joint"):
    kind = joint.get("type")
    if kind not in _MOVING or joint.get("name") is None:
      continue
    limit = joint.find("limit")
    values = {}
    for key in ("lower", "upper", "velocity", "effort"):
      text = None if limit is None else limit.get(key)
      try:
        values[key] = None if text is None else float(text)
      except ValueError:
        raise ValueError(f"URDF {path!r}: joint {joint.get('name')!r} has <limit {key}="
                         f"{text!r}>, not a number") from None
    out[joint.get("name")] = {"type": kind, **values}
  return out


def _quiet_attach_warning(message):
  if not message.startswith(_EMPTY_PREFIX):
    warnings.warn(message, stacklevel=3)


def load_urdf(path: str, obstacles=None, assets=None) -> tuple[mujoco.MjModel, dict]:
  """(compiled model, :func:`urdf_joints`) of a URDF, with the obstacles attached.

  Args:
    path: the ``.urdf`` file (meshes resolve relative to it, as MuJoCo reads them).
    obstacles: None, an MJCF file path or an MJCF string (``<mujoco>...``): its
      worldbody is attached at the world origin under the same names (no prefix,
      so its ``<exclude>`` may name the URDF's links).
    assets: assets dict for an obstacles string.

  Raises:
    ValueError: a missing file, bad XML, or MuJoCo's compile error.
  """
  path = os.fspath(path)
  if not os.path.isfile(path):
    raise ValueError(f"URDF file {path!r} does not exist")
  joints = urdf_joints(path)
  try:
    spec = mujoco.MjSpec.from_file(path)
  except ValueError as e:
    raise ValueError(f"MuJoCo cannot read the URDF {path!r}: {e}") from e
  for name, j in joints.items():
    if j["effort"] is not None and j["effort"] > 0:
      js = spec.joint(name)
      if js is not None:
        js.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        js.actfrcrange = [-j["effort"], j["effort"]]
  if obstacles is not None:
    text = os.fspath(obstacles) if isinstance(obstacles, os.PathLike) else obstacles
    if not isinstance(text, str):
      raise ValueError(f"obstacles must be an MJCF file path or string, got {type(obstacles).__name__}")
    try:
      if text.lstrip().startswith("<"):
        child = mujoco.MjSpec.from_string(text, assets=assets or {})
      elif os.path.isfile(text):
        child = mujoco.MjSpec.from_file(text)
      else:
        raise ValueError(f"obstacles file {text!r} does not exist")
    except ValueError as e:
      raise ValueError(f"obstacles: {e}") from e
    for key in ("jaxsafe/v_max", "jaxsafe/a_max"):
      if child.numeric(key) is not None:
        raise ValueError(f"obstacles: <numeric name={key!r}> is not read from the obstacles of a "
                         "URDF robot: the velocities come from the URDF or v_max=, the "
                         "accelerations from a_max= (Scene.from_urdf)")
  # MuJoCo warns that an empty prefix may prevent saving the model: jaxsafe never saves it
  previous = mujoco.get_mju_user_warning()
  mujoco.set_mju_user_warning(_quiet_attach_warning)
  try:
    with warnings.catch_warnings():
      warnings.filterwarnings("ignore", message=_EMPTY_PREFIX)
      if obstacles is not None:
        # the obstacles' spec is the parent: attached the other way, MuJoCo 3.17 reads a
        # child body's euler in the parent's angle unit (the URDF's radians, not MJCF's degrees)
        child.attach(spec, frame=child.worldbody.add_frame(), prefix="")
        spec = child
      m = spec.compile()
  except ValueError as e:
    raise ValueError(f"MuJoCo cannot compile the URDF {path!r}"
                     f"{' with the obstacles' if obstacles is not None else ''}: {e}") from e
  finally:
    mujoco.set_mju_user_warning(previous)
  return m, joints


def check_against_model(m: mujoco.MjModel, joints: dict, joint_ids, names, source="") -> None:
  """Refuses a compiled model whose robot joints disagree with the URDF's ``<limit>``.

  Each robot joint must be a URDF moving joint of the same kind; a revolute or
  prismatic joint's ``lower``/``upper`` must be its ``jnt_range`` (a range
  MuJoCo did not read would leave limits unchecked), an ``effort`` its
  ``actuatorfrcrange``.

  Raises:
    ValueError: naming the joint and both values.
  """
  J = mujoco.mjtJoint
  kind = {int(J.mjJNT_HINGE): "hinge", int(J.mjJNT_SLIDE): "slide"}
  for j, name in zip(joint_ids, names):
    u = joints.get(name)
    if u is None:
      raise ValueError(f"{source}joint {name!r} of the compiled model is not a moving joint of "
                       f"the URDF (its moving joints: {sorted(joints)})")
    if _MOVING[u["type"]] != kind.get(int(m.jnt_type[j])):
      raise ValueError(f"{source}joint {name!r} is {u['type']} in the URDF but compiled as "
                       f"{mujoco.mjtJoint(m.jnt_type[j]).name}")
    if u["type"] != "continuous" and u["lower"] is not None and u["upper"] is not None:
      want = np.array([u["lower"], u["upper"]])
      if not (m.jnt_limited[j] and np.allclose(m.jnt_range[j], want, rtol=1e-9, atol=1e-12)):
        raise ValueError(f"{source}joint {name!r}: the URDF's <limit lower upper> is "
                         f"{want.tolist()}, the compiled range {m.jnt_range[j].tolist()} "
                         f"(limited: {bool(m.jnt_limited[j])})")
    if u["effort"] is not None and u["effort"] > 0:
      want = np.array([-u["effort"], u["effort"]])
      if not (m.jnt_actfrclimited[j] and np.allclose(m.jnt_actfrcrange[j], want, rtol=1e-9)):
        raise ValueError(f"{source}joint {name!r}: the URDF's effort {u['effort']:g} is not the "
                         f"compiled actuatorfrcrange {m.jnt_actfrcrange[j].tolist()}")


def urdf_velocity_limits(joints: dict, names) -> tuple[np.ndarray, list[str]]:
  """((n,) URDF ``<limit velocity>`` of the robot joints, NaN where none, the names of
  those without one). A velocity of 0 counts as none (URDFs write 0 for "unknown";
  a joint that may not move has no place among the robot joints)."""
  v = np.array([joints[n]["velocity"] if joints[n]["velocity"] is not None else np.nan
                for n in names], float)
  v[~((v > 0) & np.isfinite(v))] = np.nan
  missing = [n for n, x in zip(names, v) if not np.isfinite(x)]
  return v, missing


def _per_joint(name, value, names):
  arr = np.asarray(value, float).reshape(-1) if value is not None else None
  if arr is None:
    return None
  if arr.size not in (1, len(names)):
    raise ValueError(f"Scene.from_urdf: {name} has {arr.size} values; give one or "
                     f"{len(names)} (one per robot joint {tuple(names)})")
  return np.broadcast_to(arr, (len(names),)).copy()


def urdf_limits(m, joints, joint_ids, names, a_max=None, v_max=None, envelope=None):
  """(JointLimits or None, why not) of a URDF robot (``Scene.from_urdf``'s docstring)."""
  from jaxsafe.limits import JointLimits
  from jaxsafe.scene.custom import custom_numeric
  for key, value in (("a_max", a_max), ("v_max", v_max), ("envelope", envelope)):
    if value is not None and (isinstance(value, (str, bytes, bool))
                              or np.asarray(value).dtype.kind not in "biuf"):
      raise ValueError(f"Scene.from_urdf: {key} must be real numbers, got {value!r}")
  a = _per_joint("a_max", a_max, names)
  v = _per_joint("v_max", v_max, names)
  if v is None:
    v, no_velocity = urdf_velocity_limits(joints, names)
  else:
    no_velocity = []
  if envelope is None:
    env = custom_numeric(m, "jaxsafe/envelope")
    envelope = 0.0 if env is None else env
  env = _per_joint("envelope", envelope, names)
  why = []
  if no_velocity:
    why.append(f"the URDF gives no velocity limit for joints {no_velocity} (<limit velocity> "
               "missing or 0): pass v_max= to Scene.from_urdf")
  if a is None:
    why.append("a URDF has no acceleration limits: pass a_max= to Scene.from_urdf")
  unlimited = [n for n, j in zip(names, joint_ids) if not m.jnt_limited[j]]
  if unlimited:
    why.append(f"joints {unlimited} have no range (give them <limit lower upper>, not "
               "type continuous)")
  if why:
    return None, "scene.limits unavailable: " + "; ".join(why)
  limits = JointLimits.create(q_min=m.jnt_range[joint_ids, 0], q_max=m.jnt_range[joint_ids, 1],
                              v_max=v, a_max=a, envelope=env, names=tuple(names))
  return limits, None
