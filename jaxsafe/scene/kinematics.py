"""Forward kinematics of a scene's robot geoms and sites, and point Jacobians.

Two forward kinematics paths, tested equal to each other and to MuJoCo C:

* :func:`robot_kinematics` -- the fast one every distance query uses: only the
  robot bodies that carry pair geoms (and their ancestors) are computed, from a
  plan (:class:`KinematicsPlan`) built once at load time; the environment is
  static, its geom poses are taken at ``qpos0``.
* :func:`mjx_kinematics` -- ``mjx.kinematics`` on the whole model, for callers
  that want an ``mjx.Data``.

:func:`site_kinematics` gives a site's position and Jacobian on the fast path.
The motion bound the ASB uses is in :mod:`jaxsafe.scene.motion`.
"""

from __future__ import annotations

import copy
import functools
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from jaxsafe.distance._util import mat_mat, mat_vec
from jaxsafe.scene.pairs import HINGE, object_name

if TYPE_CHECKING:
  from jaxsafe.scene.model import Scene

__all__ = ["KinematicsPlan", "kinematics_plan", "RobotKinematics", "robot_kinematics",
           "site_kinematics", "robot_and_site_kinematics",
           "mjx_kinematics", "put_mjx_model", "cast_floats", "point_jacobian",
           "point_jacobian_of_geom"]


class KinematicsPlan(NamedTuple):
  """Static data of :func:`robot_kinematics` (numpy, from the model at ``qpos0``).

  Attributes:
    bodies: ``((body, parent, body_pos (3,), body_rot (3, 3), joints), ...)`` in
      tree order; ``joints`` is ``((k, type, jnt_pos, jnt_axis, qpos0), ...)``
      for the robot joints of the body (k: index among the robot joints).
    static_pose: ``{body: (xpos (3,), xmat (3, 3))}`` of the environment bodies
      that robot bodies hang from.
    geoms: ``((body, geom_pos (3,), geom_rot (3, 3)), ...)`` per robot geom.
    env_pose: (geom_xpos (ngeom, 3), geom_xmat (ngeom, 3, 3)) at ``qpos0``
      (used for the environment geoms).
    sites: ``{site: (body, site_pos (3,), moves (n,) bool)}`` for every site on
      a robot body (``moves[j]``: robot joint j moves it).
  """

  bodies: tuple
  static_pose: dict
  geoms: tuple
  env_pose: tuple
  sites: dict


def _quat_to_mat(quat):
  out = np.zeros(9)
  mujoco.mju_quat2Mat(out, np.asarray(quat, float))
  return out.reshape(3, 3)


def kinematics_plan(m: mujoco.MjModel, joint_ids, ancestor, robot_geoms) -> KinematicsPlan:
  """Builds the :class:`KinematicsPlan` of the robot geoms ``robot_geoms``.

  ``ancestor`` (nbody, n) bool: robot joint j moves body b (``pairs.joint_moves_body``).

  Raises:
    ValueError: a free joint inside the robot's kinematic tree.
  """
  is_robot = ancestor.any(axis=1)
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  J = mujoco.mjtObj.mjOBJ_JOINT
  sel = {int(j): k for k, j in enumerate(joint_ids)}
  needed = set()
  starts = [int(m.geom_bodyid[g]) for g in robot_geoms]
  starts += [int(m.jnt_bodyid[j]) for j in joint_ids]  # for anchors / axes
  robot_sites = [s for s in range(m.nsite) if is_robot[m.site_bodyid[s]]]
  starts += [int(m.site_bodyid[s]) for s in robot_sites]
  for b in starts:
    while is_robot[b]:
      needed.add(b)
      b = int(m.body_parentid[b])
  bodies = []
  static_pose = {}
  for b in sorted(needed):
    parent = int(m.body_parentid[b])
    if not is_robot[parent]:
      static_pose[parent] = (d.xpos[parent].copy(), d.xmat[parent].reshape(3, 3).copy())
    joints = []
    for jj in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
      t = int(m.jnt_type[jj])
      if jj in sel:
        joints.append((sel[jj], t, m.jnt_pos[jj].copy(), m.jnt_axis[jj].copy(),
                       float(m.qpos0[m.jnt_qposadr[jj]])))
      elif t == int(mujoco.mjtJoint.mjJNT_FREE):
        raise ValueError(f"free joint {object_name(m, J, jj)!r} inside the robot's kinematic"
                         " tree is not supported")
      # other joints are held at qpos0: identity transform
    bodies.append((b, parent, m.body_pos[b].copy(), _quat_to_mat(m.body_quat[b]), tuple(joints)))
  geoms = tuple((int(m.geom_bodyid[g]), m.geom_pos[g].copy(), _quat_to_mat(m.geom_quat[g]))
                for g in robot_geoms)
  env_pose = (d.geom_xpos.copy(), d.geom_xmat.reshape(-1, 3, 3).copy())
  sites = {s: (int(m.site_bodyid[s]), m.site_pos[s].copy(), ancestor[m.site_bodyid[s]].copy())
           for s in robot_sites}
  return KinematicsPlan(tuple(bodies), static_pose, geoms, env_pose, sites)


def _axis_angle_matrix(axis, angle):
  """Rotation matrix about a unit ``axis`` (numpy) by ``angle`` (Rodrigues:
  ``I + sin K + (1 - cos) K^2``, K the cross-product matrix of the constant axis)."""
  x, y, z = (float(v) for v in axis)
  K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
  s, c = jnp.sin(angle), jnp.cos(angle)
  dt = jnp.result_type(angle)
  return (jnp.asarray(np.eye(3), dt) + s * jnp.asarray(K, dt)
          + (1 - c) * jnp.asarray(K @ K, dt))


def _as_float(q):
  q = jnp.asarray(q)
  if not jnp.issubdtype(q.dtype, jnp.floating):
    q = q.astype(jnp.result_type(float))
  return q


def _body_poses(scene: Scene, q):
  """World poses of the plan's robot bodies, and the robot joints' anchors and axes."""
  dt = q.dtype
  plan = scene.kinematics_plan
  pos, rot = {}, {}
  anchors = [None] * scene.n
  axes = [None] * scene.n
  for b, parent, bpos, brot, joints in plan.bodies:
    if parent in pos:
      pp, rp = pos[parent], rot[parent]
    else:
      pp, rp = (jnp.asarray(x, dt) for x in plan.static_pose[parent])
    p = pp + mat_vec(rp, jnp.asarray(bpos, dt))
    r = mat_mat(rp, jnp.asarray(brot, dt))
    for k, jtype, jpos, jaxis, q0 in joints:
      angle = q[k] - q0
      anchor = p + mat_vec(r, jnp.asarray(jpos, dt))
      axis_w = mat_vec(r, jnp.asarray(jaxis, dt))
      anchors[k], axes[k] = anchor, axis_w
      if jtype == HINGE:
        r = mat_mat(r, _axis_angle_matrix(jaxis, angle))
        p = anchor - mat_vec(r, jnp.asarray(jpos, dt))
      else:
        p = p + axis_w * angle
    pos[b], rot[b] = p, r
  zero = jnp.zeros(3, dt)
  anchors = jnp.stack([a if a is not None else zero for a in anchors])
  axes = jnp.stack([a if a is not None else zero for a in axes])
  return pos, rot, anchors, axes


class RobotKinematics(NamedTuple):
  """The robot geoms' poses and the robot joints' world axes at one configuration
  (unpacks as ``gpos, gmat, anchors, axes``)."""

  geom_pos: jax.Array      # (G, 3) of scene.robot_geoms
  geom_mat: jax.Array      # (G, 3, 3)
  joint_anchor: jax.Array  # (n, 3) a point of each joint's axis
  joint_axis: jax.Array    # (n, 3) unit axis (hinge) or direction (slide)


def robot_kinematics(scene: Scene, q) -> RobotKinematics:
  """Fast forward kinematics of the robot geoms only (same maths as ``mjx.kinematics``).

  Args:
    scene: the scene (static).
    q: (n,) robot joint positions [rad or m].

  Returns:
    :class:`RobotKinematics` for ``scene.robot_geoms`` and the robot joints, in
    the dtype of ``q``.
  """
  q = _as_float(q)
  return _geom_kinematics(scene, *_body_poses(scene, q), q.dtype)


def _geom_kinematics(scene, pos, rot, anchors, axes, dt) -> RobotKinematics:
  plan = scene.kinematics_plan
  if not plan.geoms:
    return RobotKinematics(jnp.zeros((0, 3), dt), jnp.zeros((0, 3, 3), dt), anchors, axes)
  # each geom's body pose gathered from one stack, then one batched product
  bodies = list(pos)
  slot = np.array([bodies.index(b) for b, _, _ in plan.geoms])
  bpos = jnp.stack([pos[b] for b in bodies])[slot]
  brot = jnp.stack([rot[b] for b in bodies])[slot]
  gpos = bpos + mat_vec(brot, jnp.asarray(np.stack([gp for _, gp, _ in plan.geoms]), dt))
  gmat = mat_mat(brot, jnp.asarray(np.stack([gr for _, _, gr in plan.geoms]), dt))
  return RobotKinematics(gpos, gmat, anchors, axes)


def _site_at(scene, site, pos, rot, anchors, axes, dt):
  sites = scene.kinematics_plan.sites
  if site not in sites:
    raise ValueError(f"site {object_name(scene.mj_model, mujoco.mjtObj.mjOBJ_SITE, site)!r} "
                     "is not on a body that the robot joints move")
  body, site_pos, moves = sites[site]
  point = pos[body] + mat_vec(rot[body], jnp.asarray(site_pos, dt))
  return point, _masked_point_jacobian(scene, anchors, axes, point, jnp.asarray(moves))


def site_kinematics(scene: Scene, site: int, q):
  """World position of a site on a robot body and its (3, n) linear Jacobian.

  The fast path of :func:`robot_kinematics` (same maths as ``mjx.kinematics``
  + ``mjx.jac``; tested against ``mujoco.mj_jacSite``).

  Args:
    scene: the scene (static).
    site: MuJoCo site id (static), on a body that a robot joint moves.
    q: (n,) robot joint positions [rad or m].

  Returns:
    (site_xpos (3,), jacobian (3, n)) in the dtype of ``q``; column j is the
    site's velocity per unit velocity of robot joint j.
  """
  q = _as_float(q)
  return _site_at(scene, site, *_body_poses(scene, q), q.dtype)


def robot_and_site_kinematics(scene: Scene, q, site: int):
  """:func:`robot_kinematics` and :func:`site_kinematics` from ONE pass over the bodies:
  ``(RobotKinematics, site_xpos (3,), site jacobian (3, n))`` (a controller step's needs)."""
  q = _as_float(q)
  poses = _body_poses(scene, q)
  return (_geom_kinematics(scene, *poses, q.dtype),
          *_site_at(scene, site, *poses, q.dtype))


def put_mjx_model(m: mujoco.MjModel):
  """mjx.put_model; if MJX's own collision table rejects a geom pair (jaxsafe only
  needs MJX kinematics), retries on a copy without contact bits."""
  try:
    return mjx.put_model(m)
  except NotImplementedError:
    m2 = copy.copy(m)
    m2.geom_contype[:] = 0
    m2.geom_conaffinity[:] = 0
    try:
      return mjx.put_model(m2)
    except NotImplementedError as e:
      raise ValueError(f"mujoco.mjx cannot load this model: {e}") from e


def cast_floats(tree, dtype):
  """The pytree (an ``mjx.Model`` or ``mjx.Data``) with its floating arrays in ``dtype``.

  ``mjx.put_model`` keeps MuJoCo's float64 arrays only under ``jax_enable_x64``;
  a float32 (or float64) run needs every float leaf in its own dtype.
  """
  def cast(x):
    if isinstance(x, (jax.Array, np.ndarray)) and jnp.issubdtype(x.dtype, jnp.floating):
      return jnp.asarray(x, dtype)
    return x
  return jax.tree_util.tree_map(cast, tree)


@functools.lru_cache(maxsize=None)
def _mjx_model_as(scene: Scene, dtype):
  return cast_floats(scene.mjx_model, dtype)


@functools.lru_cache(maxsize=None)
def _base_data(scene: Scene, dtype):
  return cast_floats(mjx.make_data(_mjx_model_as(scene, dtype)), dtype)


def mjx_kinematics(scene: Scene, q):
  """MJX forward kinematics (``mjx.kinematics``) at robot joints ``q``.

  Args:
    scene: the scene (static).
    q: (n,) robot joint positions [rad or m]; other joints at ``qpos0``.

  Returns:
    the ``mjx.Data`` with ``xpos``, ``xmat``, ``xanchor``, ``xaxis``,
    ``geom_xpos``, ``geom_xmat`` filled, in the dtype of ``q``.
  """
  q = _as_float(q)
  qpos = jnp.asarray(scene.mj_model.qpos0, q.dtype).at[scene.qpos_adr].set(q)
  d = _base_data(scene, q.dtype).replace(qpos=qpos)
  return mjx.kinematics(_mjx_model_as(scene, q.dtype), d)


def _masked_point_jacobian(scene: Scene, anchors, axes, point, moves):
  types = scene.mj_model.jnt_type[scene.joint_ids]
  hinge = jnp.cross(axes, point[None, :] - anchors)
  cols = jnp.where(jnp.asarray(types == HINGE)[:, None], hinge, axes)
  return jnp.where(moves[:, None], cols, 0.0).T


def point_jacobian(scene: Scene, anchors, axes, point, body_index):
  """(3, n) Jacobian of a world point rigidly attached to robot body ``body_index``.

  ``J[:, j] = axis_j x (point - anchor_j)`` for hinges, ``axis_j`` for
  slides, 0 for joints that do not move the body (world anchors and axes
  from :func:`robot_kinematics`).
  """
  moves = jnp.asarray(scene.joint_ancestor)[body_index]  # (n,)
  return _masked_point_jacobian(scene, anchors, axes, point, moves)


def point_jacobian_of_geom(scene: Scene, anchors, axes, point, geom_index):
  """(3, n) Jacobian of a world point rigidly attached to robot geom ``geom_index``
  (an index into ``scene.robot_geoms``), as :func:`point_jacobian`."""
  moves = jnp.asarray(scene.geom_joint_ancestor)[geom_index]  # (n,)
  return _masked_point_jacobian(scene, anchors, axes, point, moves)
