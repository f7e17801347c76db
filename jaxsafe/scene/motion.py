"""The motion bound: how far any point of a robot geom can move per unit joint motion.

Data for the ASB's certified check (:mod:`jaxsafe.asb.certified`), static
(numpy, from the model): :func:`motion_bound` per robot geom and joint over all
configurations, :func:`pair_motion_bound` per pair (relative motion for self
pairs), :func:`plane_pair_factors`, which tighten it for pairs with an infinite
plane; and the local bound (:class:`LocalMotion`, :func:`local_motion`), which
tightens it near a known configuration: :func:`local_levers` (traced, from one
forward kinematics) and :func:`local_pair_motion`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe.distance._util import mat_vec, small_sum
from jaxsafe.scene.hulls import MESH, enclosing_capsule, geom_hull, geom_radius
from jaxsafe.scene.pairs import HINGE, SLIDE

__all__ = ["motion_bound", "pair_motion_bound", "plane_pair_factors", "LocalMotion",
           "local_motion", "local_levers", "local_pair_motion", "local_geom_motion",
           "pair_motion_of_rows", "local_rows",
           "rows_times"]


def motion_bound(m: mujoco.MjModel, joint_ids, robot_geoms, ancestor) -> tuple[np.ndarray, np.ndarray]:
  """(G, n) bound L[g, j] on the speed of any point of geom g per unit |qdot_j|, and the
  (n, 2) joint ranges it relies on.

  For a hinge j, a point P of geom g moves at ``|axis_j x (P - anchor_j)| <=
  |P - anchor_j|`` per rad. ``|P - anchor_j|`` is bounded over all
  configurations by the triangle inequality along the kinematic chain from the
  body of joint j to the body of g: the anchor's offset in its body, then for
  each body on the way its offset from its parent (``body_pos``) plus, for
  each of its hinge joints, twice the anchor offset ``|jnt_pos|`` (a rotation
  about an off-origin anchor moves the body origin by at most that much) and,
  for each slide joint, its largest displacement from ``qpos0``; finally
  ``|geom_pos| + geom_rbound`` (a mesh: its hull's largest vertex norm,
  ``hulls.geom_radius``). For a slide joint j the bound is 1.
  Joints not in the robot are held at qpos0 but treated the same way.

  The slide displacements come from the model's ``jnt_range``: the bound holds
  only while those joints stay in it. ``travel_range[k]`` is that range for
  each robot slide joint the bound relies on (``(-inf, inf)`` for the others);
  checks refuse limits that let a joint leave it
  (``jaxsafe.validation.limits_within_travel_range``).

  Args:
    m: the model; joint_ids: (n,) robot joints; robot_geoms: (G,) geom ids;
    ancestor: (nbody, n) bool, joint k moves body b.

  Returns:
    ``(L (G, n), travel_range (n, 2))``.

  Raises:
    ValueError: a joint without finite range between a robot joint and a geom
      (naming it).
  """
  n = len(joint_ids)
  L = np.zeros((len(robot_geoms), n))
  parent = m.body_parentid
  relied_on = set()   # slide joints whose range enters L
  unbounded = []

  def joint_extent(jj):
    if m.jnt_type[jj] == HINGE:
      return 2.0 * np.linalg.norm(m.jnt_pos[jj])
    if m.jnt_type[jj] == SLIDE:
      adr = m.jnt_qposadr[jj]
      if not m.jnt_limited[jj]:
        unbounded.append(jj)
        return np.inf
      relied_on.add(int(jj))
      lo, hi = m.jnt_range[jj]
      return max(abs(lo - m.qpos0[adr]), abs(hi - m.qpos0[adr]))
    # ball/free joints (held fixed at qpos0 for the robot, but be safe)
    if m.jnt_type[jj] == int(mujoco.mjtJoint.mjJNT_BALL):
      return 2.0 * np.linalg.norm(m.jnt_pos[jj])
    unbounded.append(jj)
    return np.inf

  def body_hop(b):
    """Bound on |origin(b) - origin(parent(b))| over configurations."""
    hop = np.linalg.norm(m.body_pos[b])
    for jj in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
      hop += joint_extent(jj)
    return hop

  for gi, g in enumerate(robot_geoms):
    b = m.geom_bodyid[g]
    tail = np.linalg.norm(m.geom_pos[g]) + geom_radius(m, g)
    for k, jj in enumerate(joint_ids):
      if not ancestor[b, k]:
        continue
      if m.jnt_type[jj] == SLIDE:
        L[gi, k] = 1.0
        continue
      jb = m.jnt_bodyid[jj]
      # anchor of jj to the origin of its body: its own offset plus the later
      # joints of the same body
      dist = np.linalg.norm(m.jnt_pos[jj])
      for kk in range(jj + 1, m.body_jntadr[jb] + m.body_jntnum[jb]):
        dist += joint_extent(kk)
      c = b
      while c != jb:
        dist += body_hop(c)
        c = parent[c]
      L[gi, k] = dist + tail
  if not np.all(np.isfinite(L)):
    names = sorted({mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(j)) or f"#{j}"
                    for j in unbounded})
    raise ValueError(f"joint(s) {names} (unlimited slide or free) lie between a robot joint and "
                     "a robot geom: the motion bound would be infinite; give them a range")
  travel_range = np.tile([-np.inf, np.inf], (n, 1))
  for k, jj in enumerate(joint_ids):
    if int(jj) in relied_on:
      travel_range[k] = m.jnt_range[jj]
  return L, travel_range


def pair_motion_bound(L: np.ndarray, geom_a: np.ndarray, geom_b: np.ndarray,
                      geom_ancestor: np.ndarray) -> np.ndarray:
  """(P, n) bound on how fast each pair's distance can change per unit |dq_j|.

  Environment pair (geom_b = -1): the environment is static and the distance
  is 1-Lipschitz in the motion of geom A, so row p is ``L[A]``.

  Self pair (A on body a, B on body b). Claim: over a monotone joint motion
  from q to q', ``|d(q') - d(q)| <= sum_j (L[A, j] [j moves a, not b]
  + L[B, j] [j moves b, not a]) |q'_j - q_j|``. Proof: a joint that moves both
  bodies sits on a common ancestor of a and b and moves both subtrees by the
  same rigid transform; the distance is invariant under a rigid motion of both
  geoms, so d(q') = d(q''), where q'' equals q' on the joints exclusive to a
  or b and q on the common ones. Going from q to q'', joints exclusive to b
  do not move A and joints exclusive to a do not move B, so A's points move
  at most ``sum_{j excl. a} L[A, j] |dq_j|`` and B's at most
  ``sum_{j excl. b} L[B, j] |dq_j|`` (``L`` bounds a point's speed over ALL
  configurations, :func:`motion_bound`, so it holds at q'' too). The
  distance of two sets changes by at most the sum of the largest
  displacements of their points (1-Lipschitz in each set). The bound is
  additive along a monotone motion, which the two-endpoint certificate needs.

  Args:
    L: (G, n) per-geom motion bound; geom_a, geom_b: (P,) indices into the
      robot geoms (geom_b -1 for environment pairs); geom_ancestor: (G, n)
      bool, joint j moves geom g.
  """
  mask_a, mask_b = pair_joint_masks(geom_a, geom_b, geom_ancestor)
  return L[geom_a] * mask_a + L[np.maximum(geom_b, 0)] * mask_b


def pair_joint_masks(geom_a: np.ndarray, geom_b: np.ndarray, geom_ancestor: np.ndarray):
  """(P, n) bool masks of the joints whose motion counts for geom A and for geom B.

  Environment pair: every joint that moves A, none for B. Self pair: the
  joints exclusive to A, and those exclusive to B (:func:`pair_motion_bound`).
  """
  geom_b = np.asarray(geom_b)
  is_self = (geom_b >= 0)[:, None]
  moves_a = geom_ancestor[geom_a]
  moves_b = geom_ancestor[np.maximum(geom_b, 0)]
  mask_a = np.where(is_self, moves_a & ~moves_b, moves_a)
  mask_b = is_self & moves_b & ~moves_a
  return mask_a, mask_b


def plane_pair_factors(m: mujoco.MjModel, joint_ids, ancestor, pairs, is_self) -> np.ndarray:
  """(P, n) factors in [0, 1] tightening ``pair_motion_bound`` for robot-plane pairs.

  Claim: for a robot geom A and an environment plane with unit normal nz
  (a half-space: d = min over points P of A of nz.(P - p0)), a hinge j whose
  world axis u is constant (no robot joint moves its body's parent, and it is
  the first robot joint of its body) changes d at most by
  ``|nz x u| L[A, j] |dq_j|``, a slide with constant axis by ``|nz . u| |dq_j|``.
  Proof: d is 1-Lipschitz in the normal displacement of A's points
  (|min f - min g| <= max |f - g|). A point P moves under hinge j with
  velocity u x (P - a_j) qdot_j, whose normal component is
  ``nz . (u x r) = r . (nz x u)``, at most ``|nz x u| |r|`` with
  ``|r| <= L[A, j]`` (:func:`motion_bound`); under a slide, ``(nz . u) qdot_j``.
  Summing over joints bounds the normal speed of every point, so the bound
  holds over any monotone motion (additive like L). E.g. an azimuth joint
  about the floor normal does not change a floor distance at all.

  Returns:
    ones, except those factors for (robot geom, plane) pairs.
  """
  n = len(joint_ids)
  out = np.ones((len(pairs), n))
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  plane = int(mujoco.mjtGeom.mjGEOM_PLANE)
  robot_set = set(int(j) for j in joint_ids)
  fixed_axis = np.zeros(n, bool)
  for k, jj in enumerate(joint_ids):
    jb = m.jnt_bodyid[jj]
    earlier = [j for j in range(m.body_jntadr[jb], jj) if j in robot_set]
    fixed_axis[k] = not ancestor[m.body_parentid[jb]].any() and not earlier
  for p, (ga, gb) in enumerate(pairs):
    if is_self[p] or m.geom_type[gb] != plane:
      continue
    nz = d.geom_xmat[gb].reshape(3, 3)[:, 2]
    for k, jj in enumerate(joint_ids):
      if not fixed_axis[k]:
        continue
      u = d.xaxis[jj]  # constant: equal to its value at qpos0
      if m.jnt_type[jj] == HINGE:
        out[p, k] = min(1.0, float(np.linalg.norm(np.cross(nz, u))))
      elif m.jnt_type[jj] == SLIDE:
        out[p, k] = min(1.0, abs(float(nz @ u)))
  return out


# --------------------------------------------------------------- local bound
class LocalMotion(NamedTuple):
  """Static data of the local motion bound (:func:`local_pair_motion`).

  Attributes:
    hinge: (n,) bool, robot joint j is a hinge.
    moves: (G, n) bool, robot joint j moves robot geom g.
    offsets: (G, 2, 3) two points in geom g's frame whose convex hull, dilated
      by ``radius``, contains the geom (a capsule's segment ends; a mesh's
      enclosing capsule's, ``hulls.enclosing_capsule``; else its centre twice).
    radius: (G,) that dilation [m] (capsule, sphere and enclosing-capsule
      radius, else ``geom_rbound``).
    growth: (G, n, n) ``growth[g, j, k] = L[g, k]`` where robot joint k moves g
      and lies after hinge j on g's chain (it can move g's points relative to
      j's axis), else 0.
    L: (G, n) :func:`motion_bound`.
    pair_geom: (P,) robot geom A of each pair.
    own: (Q,) the pairs whose row is not their geom's (self pairs and plane
      pairs with factors), then for those: own_geom_a, own_geom_b (0 for an
      environment pair), own_mask_a, own_mask_b (:func:`pair_joint_masks`),
      own_factor (:func:`plane_pair_factors`), own_Lp (their global rows);
      is_own (P,) bool and own_slot (P,) the position in ``own`` (0 elsewhere).
  """

  hinge: np.ndarray
  moves: np.ndarray
  offsets: np.ndarray
  radius: np.ndarray
  growth: np.ndarray
  L: np.ndarray
  pair_geom: np.ndarray
  own: np.ndarray
  own_geom_a: np.ndarray
  own_geom_b: np.ndarray
  own_mask_a: np.ndarray
  own_mask_b: np.ndarray
  own_factor: np.ndarray
  own_Lp: np.ndarray
  is_own: np.ndarray
  own_slot: np.ndarray


def downstream_joints(m: mujoco.MjModel, joint_ids, ancestor) -> np.ndarray:
  """(n, n) bool: robot joint k comes after robot joint j on a kinematic chain.

  k is on j's body after j (MuJoCo applies a body's joints in order), or on a
  body in the subtree of j's body. Joints before j move j's axis and anchor
  and the points after them rigidly together.
  """
  joint_ids = np.asarray(joint_ids)
  jbody = m.jnt_bodyid[joint_ids]
  n = len(joint_ids)
  down = np.zeros((n, n), bool)
  for j in range(n):
    for k in range(n):
      if k == j or not ancestor[jbody[k], j]:
        continue
      down[j, k] = jbody[k] != jbody[j] or joint_ids[k] > joint_ids[j]
  return down


def local_motion(m: mujoco.MjModel, joint_ids, robot_geoms, ancestor, L, geom_a, geom_b,
                 geom_ancestor, factor, Lp) -> LocalMotion:
  """The :class:`LocalMotion` of a scene (arguments as :func:`motion_bound` and
  :func:`pair_motion_bound`; ``factor`` from :func:`plane_pair_factors`; ``Lp``
  the scene's global rows, ``pair_motion_bound`` times ``factor``)."""
  capsule = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
  sphere = int(mujoco.mjtGeom.mjGEOM_SPHERE)
  G = len(robot_geoms)
  offsets = np.zeros((G, 2, 3))
  radius = np.zeros(G)
  for i, g in enumerate(robot_geoms):
    t = int(m.geom_type[g])
    if t == capsule:
      offsets[i, 0, 2], offsets[i, 1, 2] = -m.geom_size[g, 1], m.geom_size[g, 1]
      radius[i] = m.geom_size[g, 0]
    elif t == sphere:
      radius[i] = m.geom_size[g, 0]
    elif t == MESH:
      offsets[i, 0], offsets[i, 1], radius[i] = enclosing_capsule(geom_hull(m, g)[0])
    else:
      radius[i] = m.geom_rbound[g]
  hinge = m.jnt_type[np.asarray(joint_ids)] == HINGE
  down = downstream_joints(m, joint_ids, ancestor)
  growth = (hinge[None, :, None] & down[None] & geom_ancestor[:, None, :]) * L[:, None, :]
  geom_a, geom_b = np.asarray(geom_a), np.asarray(geom_b)
  mask_a, mask_b = pair_joint_masks(geom_a, geom_b, geom_ancestor)
  factor = np.asarray(factor, float)
  own = np.flatnonzero(np.any(Lp != L[geom_a], axis=1) | (geom_b >= 0))
  return LocalMotion(hinge, geom_ancestor.copy(), offsets, radius, growth, np.asarray(L, float),
                     geom_a, own, geom_a[own], np.maximum(geom_b[own], 0), mask_a[own],
                     mask_b[own], factor[own], Lp[own], np.isin(np.arange(len(geom_a)), own),
                     np.searchsorted(own, np.arange(len(geom_a))).clip(0, max(len(own) - 1, 0)))


def local_levers(plan: LocalMotion, gpos, gmat, anchors, axes):
  """(G, n) lever of each robot geom about each hinge at one configuration.

  ``lever[g, j]`` bounds the distance of every point of geom g from the axis
  line of hinge j: the larger distance of the two hull points
  (:class:`LocalMotion`) plus the dilation (the distance to a line is convex,
  so it is largest at a hull vertex). Rounding is covered by a pad of 64 ulp
  of the lengths involved (bounded by ``L``). Slide joints get 1 (a point moves by
  ``|dq_j|``); joints that do not move g get 0.

  Args:
    plan: the scene's :class:`LocalMotion` (static).
    gpos, gmat, anchors, axes: robot geom poses and joint anchors / axes
      (:func:`jaxsafe.scene.kinematics.robot_kinematics`).
  """
  dtype = gpos.dtype
  pts = gpos[:, None, :] + mat_vec(gmat[:, None], jnp.asarray(plan.offsets, dtype))
  rel = pts[:, :, None, :] - anchors[None, None, :, :]          # (G, 2, n, 3)
  hinge = jnp.cross(axes[None, None], rel)
  to_axis = jnp.sqrt(small_sum(hinge * hinge))  # (G, 2, n)
  # |rel| <= L[g, j] (the global bound is a distance from the anchor): a static pad
  pad = 64 * np.finfo(dtype).eps * (plan.L + plan.radius[:, None] + 1.0)
  lever = jnp.maximum(to_axis[:, 0], to_axis[:, 1]) + jnp.asarray(plan.radius[:, None] + pad, dtype)
  lever = jnp.where(jnp.asarray(plan.hinge)[None, :], lever, 1.0)
  return jnp.where(jnp.asarray(plan.moves), lever, 0.0)


def local_pair_motion(plan: LocalMotion, lever, dq):
  """(P,) bound on each pair's distance change over a monotone joint motion ``dq``.

  From a configuration where the levers are ``lever`` (:func:`local_levers`):
  joint j moves a point of geom g at most at ``lever[g, j] + sum_k
  growth[g, j, k] |dq_k|`` per unit ``|dqdot_j|`` along the motion (the joints
  before hinge j move its axis and g rigidly together, j turns g about the
  axis, and only the joints after it change the point's distance to the
  axis, each at most ``L[g, k]`` per unit). Per joint the smaller of that
  and the global bound (:func:`pair_motion_bound` times the plane factors:
  ``|nz x u|`` bounds the normal part of any motion perpendicular to ``u``,
  so it applies to the local lever too). Additive along the motion like the
  global bound, never above it, and monotone in ``|dq|``.

  Args:
    plan: :class:`LocalMotion` (static); lever: (G, n) at the start of the
    motion; dq: (n,) joint motion.
  """
  adq = jnp.abs(dq)
  return pair_motion_of_rows(plan, *local_rows(plan, lever, adq), adq)


def pair_motion_of_rows(plan: LocalMotion, rows_geom, rows_own, adq):
  """(P,) :func:`local_pair_motion` of the motion ``adq`` (n,) from the rows
  :func:`local_rows` gave for a reach ``>= adq`` (for callers that need the rows too)."""
  by_geom, own = rows_times(rows_geom.T, adq), rows_times(rows_own.T, adq)
  if plan.own.size == 0:
    return by_geom[plan.pair_geom]
  return jnp.where(plan.is_own, own[plan.own_slot], by_geom[plan.pair_geom])


def local_geom_motion(plan: LocalMotion, lever, dq):
  """:func:`local_pair_motion` before it is spread over the pairs: ``(by_geom (G,),
  own (Q,))``, the bound of the pairs that take their geom's row, and of the
  pairs ``plan.own`` with rows of their own (self and plane pairs)."""
  adq = jnp.abs(dq)
  rows_geom, rows_own = local_rows(plan, lever, adq)
  return rows_times(rows_geom.T, adq), rows_times(rows_own.T, adq)


def rows_times(rows_t, adq):
  """``rows_t.T @ adq`` for rows that differ per candidate, as n multiply-adds.

  Under ``vmap`` a matrix-vector product with per-lane rows is a batched dot
  (one small product per lane on CPU, 2 x the time of these fused vector
  operations in the certifier's proposal, measured at B = 512); n is static
  and small (the joints). ``rows_t``: (n, R), the rows transposed; adq: (n,).
  """
  acc = rows_t[0] * adq[0]
  for k in range(1, rows_t.shape[0]):
    acc = acc + rows_t[k] * adq[k]
  return acc


def local_rows(plan: LocalMotion, lever, reach):
  """Per-joint coefficients ``(rows_geom (G, n), rows_own (Q, n))`` of the local bound,
  valid for every monotone motion with ``|dq| <= reach`` (componentwise): the
  bound of such a motion is ``rows @ |dq|`` (the growth is evaluated at ``reach``)."""
  dtype = lever.dtype
  # growth @ reach as a product-sum (a small dot compiles to a kernel of its own).
  # A reduce, not written-out adds: fused into the gathers of the pair bounds,
  # XLA CPU would redo these rows for every pair (measured 2.3x slower steps)
  per_geom = lever + jnp.sum(jnp.asarray(plan.growth, dtype) * reach, axis=-1)   # (G, n)
  rows_geom = jnp.minimum(jnp.asarray(plan.L, dtype), per_geom)
  if plan.own.size == 0:
    return rows_geom, jnp.zeros((0, lever.shape[1]), dtype)
  rows = (per_geom[plan.own_geom_a] * jnp.asarray(plan.own_mask_a, dtype)
          + per_geom[plan.own_geom_b] * jnp.asarray(plan.own_mask_b, dtype))
  rows = rows * jnp.asarray(plan.own_factor, dtype)
  return rows_geom, jnp.minimum(jnp.asarray(plan.own_Lp, dtype), rows)
