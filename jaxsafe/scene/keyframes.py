"""The model's keyframes (``<keyframe><key>``) as robot e-states ``(q, qdot)``.

A key holds the whole model's ``qpos`` and ``qvel``; a scene's robot state is
``qpos`` at the robot joints' qpos addresses and ``qvel`` at their dof
addresses (the two differ once a ball or free joint comes first), exactly what
``mujoco.mj_resetDataKeyframe`` writes there. The scene holds every other joint
at ``qpos0`` whatever the key says (e.g. a gripper's fingers): the key places
the robot only.

A key whose robot ``q`` lies outside a limited joint's ``range`` is refused by
name: a slice or a candidate set centred there would start outside the
position limits, where nothing is safe.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["keyframe_names", "keyframe_state"]


def _key_label(m, k: int) -> str:
  name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY, k)
  return name if name else f"<key {k}>"


def keyframe_names(m: mujoco.MjModel) -> tuple[str, ...]:
  """The keys' names in model order (an unnamed key as ``<key i>``)."""
  return tuple(_key_label(m, k) for k in range(m.nkey))


def keyframe_state(m: mujoco.MjModel, joint_ids, joint_names, key) -> tuple[np.ndarray, np.ndarray]:
  """(q (n,), qdot (n,)) float64 of key ``key`` for the robot joints.

  Args:
    m: the model; joint_ids: (n,) robot joints; joint_names: their names.
    key: the key's name (an unnamed key by ``"<key i>"``) or its index.

  Raises:
    ValueError: an unknown key (naming it and listing the model's keys), or a
      key whose robot q is non-finite or outside a limited joint's range
      (naming the joints, values and ranges).
  """
  names = keyframe_names(m)
  if isinstance(key, (int, np.integer)) and not isinstance(key, (bool, np.bool_)):
    k = int(key)
    if not 0 <= k < m.nkey:
      raise ValueError(f"keyframe index {k} out of range: the model has {m.nkey} key(s) "
                       f"{list(names)}")
  elif isinstance(key, str):
    if key not in names:
      available = f"its keys are {list(names)}" if names else "it has no <keyframe> keys"
      raise ValueError(f"no keyframe named {key!r} in the model; {available}")
    k = names.index(key)
  else:
    raise ValueError(f"keyframe must be a key name (str) or index (int), got {key!r}")
  joint_ids = np.asarray(joint_ids, int)
  q = np.array(m.key_qpos[k, m.jnt_qposadr[joint_ids]], float)
  qdot = np.array(m.key_qvel[k, m.jnt_dofadr[joint_ids]], float)
  bad = []
  for i, j in enumerate(joint_ids):
    lo, hi = m.jnt_range[j]
    if not (np.isfinite(q[i]) and np.isfinite(qdot[i])):
      bad.append(f"{joint_names[i]} q = {q[i]:g}, qdot = {qdot[i]:g} (not finite)")
    elif m.jnt_limited[j] and not lo <= q[i] <= hi:
      bad.append(f"{joint_names[i]} q = {q[i]:.6g} outside its range [{lo:g}, {hi:g}]")
  if bad:
    raise ValueError(f"keyframe {names[k]!r} places the robot outside its joint limits: "
                     f"{'; '.join(bad)}. Nothing is safe there: fix the key's qpos")
  return q, qdot
