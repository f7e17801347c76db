"""The motion bound: how far any point of a robot geom can move per unit joint motion.

Static model data for the ASB's certified check (:mod:`jaxsafe.asb.certified`):
:func:`motion_bound` per robot geom and joint, :func:`pair_motion_bound` per
pair (relative motion for self pairs) and :func:`plane_pair_factors`, which
tighten it for pairs with an infinite plane.
"""

from __future__ import annotations

import mujoco
import numpy as np

from jaxsafe.scene.pairs import HINGE, SLIDE

__all__ = ["motion_bound", "pair_motion_bound", "plane_pair_factors"]


def motion_bound(m: mujoco.MjModel, joint_ids, robot_geoms, ancestor) -> np.ndarray:
  """(G, n) bound L[g, j] on the speed of any point of geom g per unit |qdot_j|.

  For a hinge j, a point P of geom g moves at ``|axis_j x (P - anchor_j)| <=
  |P - anchor_j|`` per rad. ``|P - anchor_j|`` is bounded over all
  configurations by the triangle inequality along the kinematic chain from the
  body of joint j to the body of g: the anchor's offset in its body, then for
  each body on the way its offset from its parent (``body_pos``) plus, for
  each of its hinge joints, twice the anchor offset ``|jnt_pos|`` (a rotation
  about an off-origin anchor moves the body origin by at most that much) and,
  for each slide joint, its largest displacement from ``qpos0``; finally
  ``|geom_pos| + geom_rbound``. For a slide joint j the bound is 1.
  Joints not in the robot are held at qpos0 but treated the same way.

  Args:
    m: the model; joint_ids: (n,) robot joints; robot_geoms: (G,) geom ids;
    ancestor: (nbody, n) bool, joint k moves body b.

  Raises:
    ValueError: a joint without finite range between a robot joint and a geom.
  """
  n = len(joint_ids)
  L = np.zeros((len(robot_geoms), n))
  parent = m.body_parentid

  def joint_extent(jj):
    if m.jnt_type[jj] == HINGE:
      return 2.0 * np.linalg.norm(m.jnt_pos[jj])
    if m.jnt_type[jj] == SLIDE:
      adr = m.jnt_qposadr[jj]
      lo, hi = (m.jnt_range[jj] if m.jnt_limited[jj] else (-np.inf, np.inf))
      return max(abs(lo - m.qpos0[adr]), abs(hi - m.qpos0[adr]))
    # ball/free joints (held fixed at qpos0 for the robot, but be safe)
    return 2.0 * np.linalg.norm(m.jnt_pos[jj]) if m.jnt_type[jj] == int(mujoco.mjtJoint.mjJNT_BALL) else np.inf

  def body_hop(b):
    """Bound on |origin(b) - origin(parent(b))| over configurations."""
    hop = np.linalg.norm(m.body_pos[b])
    for jj in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
      hop += joint_extent(jj)
    return hop

  for gi, g in enumerate(robot_geoms):
    b = m.geom_bodyid[g]
    tail = np.linalg.norm(m.geom_pos[g]) + m.geom_rbound[g]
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
    raise ValueError("a joint without finite range lies between a robot joint and a robot geom:"
                     " the motion bound is infinite")
  return L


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
  geom_b = np.asarray(geom_b)
  is_self = geom_b >= 0
  b = np.where(is_self, geom_b, 0)
  moves_a, moves_b = geom_ancestor[geom_a], geom_ancestor[b]
  self_rows = L[geom_a] * (moves_a & ~moves_b) + L[b] * (moves_b & ~moves_a)
  return np.where(is_self[:, None], self_rows, L[geom_a])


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
