"""Which bodies are the robot, and which geom pairs to check (environment and self).

Robot vs environment. The robot joints are the hinge/slide joints named in
``joints`` (default: all of them; a ball joint moving robot bodies is then
refused, not held). Robot bodies are the bodies in the kinematic subtree of a
robot joint; everything else -- the world body, fixed bodies, bodies moved only
by other joints -- is environment. Other joints are held at ``qpos0``.

Pairs follow MuJoCo's rules (``mj_collision``): a geom pair is checked if its
``contype``/``conaffinity`` bits match, its bodies are not in an ``<exclude>``,
and the bodies are not welded together (same ``body_weldid``); MuJoCo's
parent-child filter (skipping a body and its parent unless one is welded to the
world; disabled by ``<flag filterparent="disable"/>``) is applied too -- for
robot-environment pairs it can only matter for the robot's root link mounted on
a moving environment body. Explicit ``<pair>`` elements are always kept (their
geoms need no matching bits). Visual geoms (``contype = conaffinity = 0``) are
ignored unless named in a ``<pair>``. Environment-environment pairs are never
returned.

Self pairs (robot geom, robot geom) follow the same rules (:func:`find_self_pairs`):
matching bits, no ``<exclude>``, not welded together, the parent filter --
here it matters: a link and its parent touch at the joint and MuJoCo skips
them -- and every explicit ``<pair>``. A robot-robot pair on two bodies that no
robot joint moves relative to each other (same set of moving joints) is a
constant distance and skipped too (held joints are fixed).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe.distance.geometry import MeshHull, geom_distance

__all__ = ["HINGE", "SLIDE", "object_name", "robot_joint_ids", "check_joint_equalities",
           "joint_moves_body",
           "find_pairs", "find_self_pairs", "pair_type_groups"]

HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
BALL = int(mujoco.mjtJoint.mjJNT_BALL)
_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
_MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
# geom types no jaxsafe kernel evaluates (a mesh is its convex hull, as in MuJoCo)
_NO_DATA = {int(mujoco.mjtGeom.mjGEOM_HFIELD), int(mujoco.mjtGeom.mjGEOM_SDF)}


def object_name(m: mujoco.MjModel, objtype, i: int) -> str:
  """The MJCF name of object ``i``, or ``<type i>`` for an unnamed one."""
  n = mujoco.mj_id2name(m, objtype, i)
  return n if n else f"<{mujoco.mjtObj(objtype).name[6:].lower()} {i}>"


def robot_joint_ids(m: mujoco.MjModel, joints) -> np.ndarray:
  """Sorted MuJoCo ids of the robot joints (default: every hinge and slide joint).

  Raises:
    ValueError: an unknown, duplicated or non hinge/slide joint, or none at all.
  """
  J = mujoco.mjtObj.mjOBJ_JOINT
  if joints is None:
    joint_ids = [j for j in range(m.njnt) if m.jnt_type[j] in (HINGE, SLIDE)]
    if not joint_ids:
      raise ValueError("the model has no hinge or slide joint to use as robot joints")
    # the default means "the whole robot": a ball joint that moves robot bodies
    # would be held at qpos0 without a word (joints=[...] holds it on purpose)
    moved = joint_moves_body(m, np.asarray(joint_ids, int)).any(axis=1)
    held = [object_name(m, J, j) for j in range(m.njnt)
            if m.jnt_type[j] == BALL and moved[m.jnt_bodyid[j]]]
    if held:
      raise ValueError(
          f"ball joint(s) {held} move robot bodies, and robot joints must be hinge or slide: "
          "replace each by hinges, weld its body, or name the robot joints with joints=[...] "
          "to hold it at qpos0 on purpose")
    return np.asarray(joint_ids, int)
  if isinstance(joints, (str, bytes)) or not all(isinstance(name, str) for name in joints):
    raise ValueError(f"joints must be a list of joint names, got {joints!r}")
  if not len(joints):
    raise ValueError("joints is empty: name at least one robot joint (or None for every hinge "
                     "and slide joint)")
  joint_ids = []
  for name in joints:
    j = mujoco.mj_name2id(m, J, name)
    if j < 0:
      raise ValueError(f"joint {name!r} is not in the model")
    if m.jnt_type[j] not in (HINGE, SLIDE):
      raise ValueError(f"joint {name!r} has type {mujoco.mjtJoint(m.jnt_type[j]).name};"
                       " robot joints must be hinge or slide")
    joint_ids.append(j)
  if len(set(joint_ids)) != len(joint_ids):
    raise ValueError(f"joints {list(joints)} contain duplicates")
  return np.asarray(sorted(joint_ids), int)


def check_joint_equalities(m: mujoco.MjModel, joint_ids) -> None:
  """Refuses an active ``<equality joint=...>`` coupling that involves a robot joint.

  The stop (32) moves every robot joint on its own; a coupled joint would follow
  its leader in MuJoCo but not in the check, so such a model is refused by
  name. A coupling between two held joints (not robot joints, both fixed at
  ``qpos0``) is kept: e.g. a gripper's fingers, held by naming the arm joints
  with ``joints=[...]``.

  Raises:
    ValueError: naming the equality and its joints.
  """
  robot = set(int(j) for j in joint_ids)
  J = mujoco.mjtObj.mjOBJ_JOINT
  for i in range(m.neq):
    if m.eq_type[i] != int(mujoco.mjtEq.mjEQ_JOINT) or not m.eq_active0[i]:
      continue
    j1, j2 = int(m.eq_obj1id[i]), int(m.eq_obj2id[i])
    if j1 in robot or (j2 >= 0 and j2 in robot):
      names = [object_name(m, J, j) for j in (j1, j2) if j >= 0]
      raise ValueError(
          f"equality {object_name(m, mujoco.mjtObj.mjOBJ_EQUALITY, i)!r} couples joint(s) "
          f"{', '.join(repr(n) for n in names)}, and robot joints must move independently in the "
          "stop: name the robot joints with joints=[...] so that the coupled joints are held at "
          "qpos0, or remove the coupling")


def joint_moves_body(m: mujoco.MjModel, joint_ids: np.ndarray) -> np.ndarray:
  """(nbody, n) bool: robot joint k moves body b (b is in the subtree of its body).

  A body is a robot body iff some robot joint moves it (``.any(axis=1)``).
  """
  parent = m.body_parentid

  def ancestors(b):
    out = [b]
    while b != 0:
      b = parent[b]
      out.append(b)
    return out

  jbody = m.jnt_bodyid[joint_ids]
  ancestor = np.zeros((m.nbody, len(joint_ids)), bool)
  for b in range(1, m.nbody):
    anc = set(ancestors(b))
    for k, jb in enumerate(jbody):
      if jb in anc:
        ancestor[b, k] = True
  return ancestor


def _mujoco_filter(m: mujoco.MjModel):
  """``collides(ga, gb)``: MuJoCo's broad-phase rules for a geom pair (``mj_collision``).

  Bits (``contype``/``conaffinity``), ``<exclude>``, welded bodies
  (``body_weldid``) and the parent-child filter (``filterparent``, on unless
  disabled): MuJoCo skips two bodies when one's weld root is the other's
  parent's weld root, unless one is welded to the world.
  """
  body = m.geom_bodyid
  exclude = set(int(s) for s in m.exclude_signature)
  filterparent = not (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT))
  weld = m.body_weldid
  parent = m.body_parentid

  def collides(ga, gb):
    ba, bb = int(body[ga]), int(body[gb])
    if not ((m.geom_contype[ga] & m.geom_conaffinity[gb]) or
            (m.geom_contype[gb] & m.geom_conaffinity[ga])):
      return False
    b1, b2 = min(ba, bb), max(ba, bb)
    if ((b1 << 16) + b2) in exclude:
      return False
    w1, w2 = weld[ba], weld[bb]
    if w1 == w2:
      return False
    if filterparent and w1 != 0 and w2 != 0 and (
        w1 == weld[parent[w2]] or w2 == weld[parent[w1]]):
      return False
    return True

  return collides


def find_pairs(m: mujoco.MjModel, is_robot: np.ndarray) -> np.ndarray:
  """(P, 2) sorted (robot geom, env geom) pairs by MuJoCo's rules (module docstring)."""
  found = []
  seen = set()
  body = m.geom_bodyid

  def add(ga, gb):
    key = (int(ga), int(gb))
    if key not in seen:
      seen.add(key)
      found.append(key)

  # explicit <pair>: always kept
  for i in range(m.npair):
    g1, g2 = int(m.pair_geom1[i]), int(m.pair_geom2[i])
    r1, r2 = is_robot[body[g1]], is_robot[body[g2]]
    if r1 and not r2:
      add(g1, g2)
    elif r2 and not r1:
      add(g2, g1)
  collides = _mujoco_filter(m)
  robot_geoms = [g for g in range(m.ngeom) if is_robot[body[g]]]
  env_geoms = [g for g in range(m.ngeom) if not is_robot[body[g]]]
  for ga in robot_geoms:
    for gb in env_geoms:
      if collides(ga, gb):
        add(ga, gb)
  return np.asarray(sorted(found), dtype=int).reshape(-1, 2)


def find_self_pairs(m: mujoco.MjModel, ancestor: np.ndarray) -> np.ndarray:
  """(S, 2) sorted (robot geom, robot geom) pairs, lower geom id first (module docstring).

  Args:
    m: the model.
    ancestor: (nbody, n) bool, robot joint k moves body b (:func:`joint_moves_body`).
  """
  body = m.geom_bodyid
  is_robot = ancestor.any(axis=1)
  # bodies moved by the same robot joints never move relative to each other
  movable = lambda ga, gb: bool(np.any(ancestor[body[ga]] != ancestor[body[gb]]))
  found = set()
  for i in range(m.npair):  # explicit <pair>: always kept
    g1, g2 = sorted((int(m.pair_geom1[i]), int(m.pair_geom2[i])))
    if is_robot[body[g1]] and is_robot[body[g2]] and movable(g1, g2):
      found.add((g1, g2))
  collides = _mujoco_filter(m)
  robot_geoms = [g for g in range(m.ngeom) if is_robot[body[g]]]
  for i, ga in enumerate(robot_geoms):
    for gb in robot_geoms[i + 1:]:
      if body[ga] != body[gb] and collides(ga, gb) and movable(ga, gb):
        found.add((ga, gb))
  return np.asarray(sorted(found), dtype=int).reshape(-1, 2)


def pair_type_groups(m: mujoco.MjModel, pairs: np.ndarray, self_pairs: bool = False) -> tuple:
  """Pairs grouped by (geom type a, geom type b): ``((ta, tb, indices), ...)``.

  Each group is evaluated by one vmapped kernel (``jaxsafe.scene.clearance``).
  ``self_pairs``: both geoms are robot geoms (self pairs), else (robot, env).

  Raises:
    ValueError: naming the geom, for an hfield/sdf collision geom, a plane
      on the robot, or a pair of types that jaxsafe distances cannot evaluate.
  """
  G = mujoco.mjtObj.mjOBJ_GEOM
  for g in np.unique(pairs):
    if int(m.geom_type[g]) in _NO_DATA:
      raise ValueError(
          f"collision geom {object_name(m, G, g)!r} has type "
          f"{mujoco.mjtGeom(m.geom_type[g]).name[7:].lower()}, which jaxsafe scenes do not "
          "support (use sphere, capsule, box, cylinder, ellipsoid, plane or mesh geoms -- a "
          "mesh counts as its convex hull --, or make it visual with contype=conaffinity=0)")
  for ga in np.unique(pairs if self_pairs else pairs[:, 0]):
    if m.geom_type[ga] == _PLANE:
      raise ValueError(f"geom {object_name(m, G, ga)!r}: a plane cannot be a robot geom")
  groups = {}
  for p, (ga, gb) in enumerate(pairs):
    groups.setdefault((int(m.geom_type[ga]), int(m.geom_type[gb])), []).append(p)
  for (ta, tb), idx in groups.items():
    ga, gb = pairs[idx[0]]
    error = _kernel_error(ta, tb)
    if error is not None:
      tn = lambda t: mujoco.mjtGeom(t).name[7:].lower()
      raise ValueError(
          f"unsupported collision geoms: robot geom {object_name(m, G, ga)!r} ({tn(ta)}) and "
          f"{'robot' if self_pairs else 'environment'} geom {object_name(m, G, gb)!r} ({tn(tb)}) form a collision pair "
          f"({len(idx)} pair(s) of these types) that jaxsafe distances cannot evaluate: {error}")
  return tuple((ta, tb, np.asarray(idx)) for (ta, tb), idx in sorted(groups.items()))


@functools.lru_cache(maxsize=None)
def _kernel_error(type_a: int, type_b: int) -> str | None:
  """Why ``geom_distance`` cannot evaluate this pair of types (None: it can). The
  kernel table decides at trace time: traced once per type pair and process (a
  trace costs ~0.1 s; a scene load used to repeat it for every group)."""
  z3 = jnp.zeros(3)
  hull = lambda t: MeshHull(jnp.eye(4, 3), jnp.eye(3)) if t == _MESH else None
  try:
    jax.eval_shape(lambda: geom_distance(type_a, z3, z3, jnp.eye(3), type_b, z3, z3, jnp.eye(3),
                                         data_a=hull(type_a), data_b=hull(type_b)))
  except ValueError as e:
    return str(e)
  return None
