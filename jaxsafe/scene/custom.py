"""The ``<custom><numeric name="jaxsafe/...">`` values of an MJCF model.

jaxsafe/v_max [rad/s], jaxsafe/a_max [rad/s^2], jaxsafe/envelope [rad] (one
value, one per robot joint, or one per hinge/slide joint of the model),
jaxsafe/clearance [m] (e_c, Sect. 5.1.2), jaxsafe/self_clearance [m] (the
self pairs' clearance), jaxsafe/self_collision (0 or 1) and jaxsafe/tau_max
[N m or N] (the joints' torque limits, read by ``jaxsafe.dynamics.limits``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from jaxsafe.limits import JointLimits
from jaxsafe.scene.pairs import HINGE, SLIDE

__all__ = ["KNOWN_NUMERICS", "custom_numeric", "check_numeric_names", "self_collision_switch",
           "self_clearance", "limits_from_model"]

# The <numeric name="jaxsafe/..."> values read here; any other jaxsafe/ name is a
# typo that would silently leave its default (a zero clearance: F_O at the surface).
KNOWN_NUMERICS = ("jaxsafe/v_max", "jaxsafe/a_max", "jaxsafe/envelope", "jaxsafe/clearance",
                  "jaxsafe/self_clearance", "jaxsafe/self_collision", "jaxsafe/tau_max")


def custom_numeric(m, key):
  """The values of ``<numeric name=key>`` (float array), or None."""
  i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, key)
  if i < 0:
    return None
  adr, size = m.numeric_adr[i], m.numeric_size[i]
  return np.asarray(m.numeric_data[adr:adr + size], float)


def check_numeric_names(m) -> None:
  """ValueError naming the tag of a ``<numeric name="jaxsafe/...">`` that jaxsafe does not read."""
  for i in range(m.nnumeric):
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_NUMERIC, i) or ""
    if name.startswith("jaxsafe/") and name not in KNOWN_NUMERICS:
      raise ValueError(f"Scene.from_mjcf: unknown <numeric name={name!r}> (a typo would leave "
                       f"its default silently); the jaxsafe numerics are {KNOWN_NUMERICS}")


def self_collision_switch(m, self_collision):
  """The argument if given, else ``<numeric name="jaxsafe/self_collision">`` (0/1), else on."""
  if self_collision is not None:
    if not isinstance(self_collision, (bool, np.bool_)):
      raise ValueError(f"Scene.from_mjcf: self_collision must be True, False or None, got "
                       f"{self_collision!r}")
    return bool(self_collision)
  value = custom_numeric(m, "jaxsafe/self_collision")
  if value is None:
    return True
  if value.size != 1 or value[0] not in (0.0, 1.0):
    raise ValueError(f"<numeric name='jaxsafe/self_collision'> must be 0 or 1, got {value}")
  return bool(value[0])


def self_clearance(m):
  value = custom_numeric(m, "jaxsafe/self_clearance")
  if value is not None and (value.size != 1 or not value[0] >= 0):
    raise ValueError(f"<numeric name='jaxsafe/self_clearance'> must be one value >= 0 [m], got {value}")
  return 0.0 if value is None else float(value[0])


def limits_from_model(m, joint_ids, names):
  """(JointLimits or None, why not, clearance) from jnt_range and the jaxsafe numerics."""
  numeric = lambda key: custom_numeric(m, key)

  n = len(joint_ids)
  all_ids = [j for j in range(m.njnt) if m.jnt_type[j] in (HINGE, SLIDE)]

  def per_joint(key, value):
    if value.size == 1:
      return np.full(n, value[0])
    if value.size == n:
      return value
    if value.size == len(all_ids):
      return value[[all_ids.index(j) for j in joint_ids]]
    raise ValueError(f"<numeric name={key!r}> has {value.size} values; expected 1, {n} "
                     f"(robot joints) or {len(all_ids)} (hinge/slide joints of the model)")

  clearance = numeric("jaxsafe/clearance")
  if clearance is not None and (clearance.size != 1 or not clearance[0] >= 0):
    raise ValueError(f"<numeric name='jaxsafe/clearance'> must be one value >= 0 [m], got {clearance}")
  clearance = float(clearance[0]) if clearance is not None else 0.0

  v_max, a_max = numeric("jaxsafe/v_max"), numeric("jaxsafe/a_max")
  missing = [k for k, v in (("jaxsafe/v_max", v_max), ("jaxsafe/a_max", a_max)) if v is None]
  # MuJoCo leaves a joint with range min > max unlimited: say "inverted", not "no range"
  inverted = [f"{names[k]} [{m.jnt_range[j, 0]:g}, {m.jnt_range[j, 1]:g}]"
              for k, j in enumerate(joint_ids)
              if not m.jnt_limited[j] and m.jnt_range[j, 0] > m.jnt_range[j, 1]]
  unlimited = [names[k] for k, j in enumerate(joint_ids)
               if not m.jnt_limited[j] and not m.jnt_range[j, 0] > m.jnt_range[j, 1]]
  if missing or unlimited or inverted:
    why = []
    if missing:
      why.append("the model has no " + " and no ".join(f"<numeric name={k!r}>" for k in missing))
    if unlimited:
      why.append(f"joints {unlimited} have no range")
    if inverted:
      why.append(f"joints {inverted} have an inverted range (min > max)")
    return None, "scene.limits unavailable: " + "; ".join(why) + \
        " (build jaxsafe.limits.JointLimits.create(...) yourself)", clearance
  env = numeric("jaxsafe/envelope")
  limits = JointLimits.create(
      q_min=m.jnt_range[joint_ids, 0], q_max=m.jnt_range[joint_ids, 1],
      v_max=per_joint("jaxsafe/v_max", v_max), a_max=per_joint("jaxsafe/a_max", a_max),
      envelope=0.0 if env is None else per_joint("jaxsafe/envelope", env), names=names)
  return limits, None, clearance
