"""Pair distances of a scene, the closest pair per robot body, and the F_O rows (22).

Every query runs the robot forward kinematics once
(:func:`jaxsafe.scene.kinematics.robot_kinematics`) and then :func:`pair_values`,
the one batched loop over the pairs grouped by kernel
(``jaxsafe.distance.geometry.kernel_types``), with one of two kernel families:

* ``geom_distance`` -- the exact signed distance (:func:`distances`,
  :func:`pair_distance_values`, :func:`obstacle_rows`);
* ``geom_clearance`` -- the value for safety checks (:func:`clearance_values`
  for the ASB, :func:`body_clearances` / :func:`obstacle_constraints` for the
  controller): exact when separated; for capsule-cylinder and capsule-box pairs
  whose capsule axis enters the other solid, a negative UPPER bound of the
  signed distance (the true penetration is at least as deep; see
  ``jaxsafe.distance.geometry.geom_clearance``).

Screening (:func:`is_screened`, the one place of the policy): pairs that would
need the iterative convex solver may get a lower bound instead (boxes around
a cylinder/ellipsoid, capsules around the geoms of a mesh pair), exact values
only for the few closest of their type group (environment pairs only; self
pairs are always evaluated).

Self pairs (two robot geoms) get their own F_O rows after the per-body rows:
``normal^T (J_A - J_B) qdot <= d / dt`` (both witness points move).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe import validation
from jaxsafe.constraints import ControlConstraints
from jaxsafe.distance._util import mat_t_vec, mat_vec
from jaxsafe.distance.geometry import (GeomDistance, geom_clearance, geom_distance, hull_distance,
                              is_fast_clearance_pair, is_polytope_pair, kernel_sizes,
                              kernel_types)
from jaxsafe.scene import directional, kinematics, motion

if TYPE_CHECKING:
  from jaxsafe.scene.model import Scene

__all__ = ["SceneDistances", "BodyClearances", "is_screened", "pair_values",
           "closest_pair_per_body", "distances", "pair_distance_values",
           "screened_distance_values", "clearance_values", "clearance_values_and_levers",
           "clearance_values_and_directions",
           "obstacle_rows",
           "body_clearances", "obstacle_constraints"]

_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
_SCREEN_ENV = {_CYLINDER, int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)}
_SCREEN_ROBOT = {int(mujoco.mjtGeom.mjGEOM_CAPSULE), _BOX}


class SceneDistances(NamedTuple):
  """Distances of all pairs (environment, then self) at one configuration.

  Attributes:
    distance: (P,) signed distance of each pair [m] (negative: penetration).
    point_a: (P, 3) witness point on the (first) robot geom [m].
    point_b: (P, 3) witness point on the environment geom (self pair: the
      second robot geom) [m].
    normal: (P, 3) unit normal from geom a to geom b.
    body_distance: (nbody,) smallest environment-pair distance of each robot
      body [m] (+inf for a body without pairs).
    body_pair: (nbody,) int32 index into ``scene.pairs`` of that closest pair
      (-1 for a body without pairs).
  """

  distance: jax.Array
  point_a: jax.Array
  point_b: jax.Array
  normal: jax.Array
  body_distance: jax.Array
  body_pair: jax.Array


class BodyClearances(NamedTuple):
  """Clearance values at one configuration, per robot body, with their F_O rows.

  One forward kinematics and one :func:`pair_values` pass with
  ``geom_clearance``: everything a controller step needs about obstacles.

  Attributes:
    distance: (nbody,) value ``d`` of each body's closest pair [m] (+inf
      without pairs): the ``geom_clearance`` value, or for a pair left
      unevaluated by screening a box lower bound of its distance.
    pair: (nbody,) int32 index into ``scene.pairs`` of that pair (-1: none).
    jacobian: (nbody, n) line Jacobian ``J_AB = normal^T J_A`` of the robot
      witness point A of that pair along A -> B (``= -d distance / d q``).
    pair_distance: (P,) the value of every pair [m].
    pair_evaluated: (P,) bool, False where ``pair_distance`` is a box bound.
    self_jacobian: (S, n) row ``normal^T (J_A - J_B)`` of each self pair
      (``scene.pairs[scene.pair_is_self]``), its value in ``pair_distance``.
    pair_normal: (P, 3) unit normal of every pair from its robot geom to the other.
  """

  distance: jax.Array
  pair: jax.Array
  jacobian: jax.Array
  pair_distance: jax.Array
  pair_evaluated: jax.Array
  self_jacobian: jax.Array
  pair_normal: jax.Array

  def constraints(self, dt, clearance, self_clearance=0.0) -> ControlConstraints:
    """F_O (22) with the envelope e_c: ``J_AB qdot(k+1) <= (d - e_c) / dt``, per body.

    The envelope is an origin offset of the distance (Sect. 5.1.2: a collision
    is declared below ``e_c``), so the step keeps ``d >= e_c`` to first order.

    Args:
      dt: control period [s].
      clearance: envelope e_c around the environment [m].
      self_clearance: the same for the self-pair rows [m] (``scene.self_clearance``).

    Returns:
      ``ControlConstraints`` with rows only: (nbody + S, n), the body rows then
      one per self pair; a body without pairs has ``h = +inf`` (no constraint).
      Under ``jit``, an invalid traced ``dt`` (<= 0, non-finite) or envelope
      (< 0, non-finite) makes EVERY ``h`` NaN: the QP reports
      ``NONFINITE_INPUT`` and the controller sends its stop (fails closed).
      NaN rather than ``-inf``: ``-inf`` would read as a certified
      ``INFEASIBLE`` geometry, while the fault is the input.

    Raises:
      ValueError: naming the argument, for a concrete dt that is not a finite
        number > 0 or an envelope that is not a finite number >= 0 (also after
        the cast to the rows' dtype), or a non-scalar / non-real one.
    """
    who = "BodyClearances.constraints"
    dtype = self.distance.dtype
    dt = validation.control_period(who, dt, dtype)   # traced: NaN where invalid
    ok = jnp.asarray(True)
    for name, e in (("clearance", clearance), ("self_clearance", self_clearance)):
      validation.real_scalar(name, e, who, low=0.0, dtype=dtype)
      if not validation.is_concrete(e):
        ok = ok & jnp.isfinite(e) & (e >= 0)
    S = self.self_jacobian.shape[0]
    if S == 0:
      G, h = self.jacobian, self.distance - clearance
    else:
      G = jnp.concatenate([self.jacobian, self.self_jacobian])
      h = jnp.concatenate([self.distance - clearance, self.pair_distance[-S:] - self_clearance])
    return ControlConstraints.from_rows(G, jnp.where(ok, h / dt, jnp.nan))


def is_screened(type_a: int, type_b: int, clearance: bool) -> bool:
  """Whether pairs of these types may be screened by a lower bound.

  A robot capsule or box with an environment cylinder or ellipsoid, when the
  kernel of the path (exact: ``geom_distance``; ``clearance``:
  ``geom_clearance``) is iterative (the convex solver, or the capsule-cylinder
  searches of ``jaxsafe.distance.capsule_cylinder``): box bounds. A mesh with
  any geom but a plane (always the convex solver): capsule bounds
  (:func:`_mesh_screen`).
  """
  if _MESH in (type_a, type_b):
    return _PLANE not in (type_a, type_b)
  return (type_a in _SCREEN_ROBOT and type_b in _SCREEN_ENV
          and not (clearance and is_fast_clearance_pair(type_a, type_b)))


def _bounding_boxes(tb, size, mat):
  """Two boxes containing each cylinder/ellipsoid: (half sizes 1, half sizes 2,
  world rotation of box 2 = geom frame turned 45 degrees about its z)."""
  size = np.asarray(size, float)
  if tb == _CYLINDER:
    a = b = size[:, 0]
    c = size[:, 1]
  else:
    a, b, c = size[:, 0], size[:, 1], size[:, 2]
  box1 = np.stack([a, b, c], axis=1)
  diag = np.sqrt(0.5 * (a**2 + b**2))  # extent of an ellipse along the diagonals
  box2 = np.stack([diag, diag, c], axis=1)
  cz, sz = np.cos(np.pi / 4), np.sin(np.pi / 4)
  rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
  rot2 = np.einsum("gij,jk->gik", np.asarray(mat).reshape(-1, 3, 3), rz)
  return box1, box2, rot2


def _vmapped(kernel, ta, tb):
  return jax.vmap(lambda sa, pa, ma, sb, pb, mb: kernel(ta, sa, pa, ma, tb, sb, pb, mb))


def _vmapped_hulls(kernel, ta, tb, has_a, has_b):
  """:func:`_vmapped` with per-pair mesh hulls (None for a geom that is no mesh)."""
  def one(sa, pa, ma, sb, pb, mb, da, db):
    return kernel(ta, sa, pa, ma, tb, sb, pb, mb, data_a=da, data_b=db)
  return jax.vmap(one, in_axes=(0,) * 6 + (0 if has_a else None, 0 if has_b else None))


def _kernel_groups(scene: Scene, clearance: bool, exact_per_group: int | None):
  """Static plan of :func:`pair_values`: (screened env groups, merged groups).

  Pairs are evaluated by kernel (``jaxsafe.distance.geometry.kernel_types``), not by
  their own types: environment and self pairs of one kernel share one
  vmapped call (one compiled kernel). Screened environment groups keep their
  own path (box bounds, then the closest few exactly).
  """
  screened, merged = [], {}
  for ta, tb, idx in scene.pair_groups:
    if (exact_per_group is not None and is_screened(ta, tb, clearance)
        and exact_per_group < len(idx)):
      screened.append((ta, tb, idx))
      if _MESH in (ta, tb):   # its closest few join the kernel's one call
        merged.setdefault(_kernel_key(ta, tb), [])
    else:
      merged.setdefault(_kernel_key(ta, tb), []).append(np.asarray(idx))
  for ta, tb, idx in scene.self_pair_groups:
    merged.setdefault(_kernel_key(ta, tb), []).append(np.asarray(idx))
  return screened, [(key, np.sort(np.concatenate(parts)) if parts else np.zeros(0, int))
                    for key, parts in sorted(merged.items())]


def _mesh_screen(scene: Scene, groups, pose_pos, pose_mat, pose_b, exact_per_group, dtype):
  """Capsule lower bounds of the screened mesh groups' pairs, and the closest few.

  Each geom lies in its capsule (``jaxsafe.scene.hulls.bounding_capsules``), so
  the capsules' signed distance (closed form, rounding margin included) is a
  lower bound of the pair's.

  Returns:
    ``((indices (Q,), GeomDistance (Q,)), picks)``: the bounds of all Q pairs of
    ``groups`` (their witnesses: the capsules'), and per group the traced
    indices of its ``exact_per_group`` pairs with the smallest bounds.
  """
  caps = scene.hulls
  idx = np.concatenate([np.asarray(i) for _, _, i in groups])
  ra, rb = scene.pair_robot_geom[idx], pose_b[idx]

  def capsule(rows, pos, mat):
    c = pos[rows] + mat_vec(mat[rows], jnp.asarray(caps.capsule_pos[rows], dtype))
    return c, mat[rows] @ jnp.asarray(caps.capsule_rot[rows], dtype)

  ca, Ra = capsule(ra, pose_pos, pose_mat)
  cb, Rb = capsule(rb, pose_pos, pose_mat)
  res = jax.vmap(lambda sa, pa, ma, sb, pb, mb: geom_distance(_CAPSULE, sa, pa, ma, _CAPSULE, sb,
                                                              pb, mb))(
      jnp.asarray(caps.capsule_size[ra], dtype), ca, Ra,
      jnp.asarray(caps.capsule_size[rb], dtype), cb, Rb)
  picks, start = [], 0
  for _, _, i in groups:
    part = res.distance[start:start + len(i)]
    _, top = jax.lax.top_k(-part, exact_per_group)
    picks.append(jnp.asarray(i, jnp.int32)[top])
    start += len(i)
  return (idx, res), picks


def _kernel_key(ta, tb):
  """(kernel type a, kernel type b, polytope): pairs with a mesh split into the
  dilated-polytope pairs and the others (``geometry.hull_distance``)."""
  ka, kb = kernel_types(ta, tb)
  return ka, kb, bool(ka == kb == _MESH and is_polytope_pair(ta, tb))


def pair_values(scene: Scene, gpos, gmat, clearance: bool = False,
                exact_per_group: int | None = None):
  """All pairs from the robot geom poses: the one batched loop over kernels.

  Args:
    scene: the scene (static).
    gpos, gmat: (G, 3), (G, 3, 3) robot geom poses (:func:`robot_kinematics`).
    clearance: use ``geom_clearance`` (True) or ``geom_distance`` (static).
    exact_per_group: None: every pair evaluated. Else, in each type group that
      :func:`is_screened`, only the ``exact_per_group`` pairs with the smallest
      lower bounds are evaluated; the others keep the bound (the larger of
      the distances to the cylinder's/ellipsoid's bounding box and to the same
      box turned 45 degrees about its axis; for a mesh pair the distance of
      the two geoms' bounding capsules) with its witnesses (static).

  Returns:
    (GeomDistance with (P,) / (P, 3) fields, evaluated (P,) bool).
  """
  kernel = geom_clearance if clearance else geom_distance
  dtype = gpos.dtype
  m = scene.mj_model
  P = scene.num_pairs
  size = kernel_sizes(m.geom_type, m.geom_size)
  out = GeomDistance(jnp.zeros((P,), dtype), jnp.zeros((P, 3), dtype),
                     jnp.zeros((P, 3), dtype), jnp.zeros((P, 3), dtype))
  evaluated = jnp.zeros((P,), bool)
  env_pos, env_mat = scene.kinematics_plan.env_pose
  screened, merged = _kernel_groups(scene, clearance, exact_per_group)
  # geom b's pose: the robot's (self pairs) or the static environment's, one
  # table of the robot geoms and the environment geoms that are in pairs
  env_geoms = np.unique(scene.pairs[~scene.pair_is_self, 1])
  pose_pos = jnp.concatenate([gpos, jnp.asarray(env_pos[env_geoms], dtype)])
  pose_mat = jnp.concatenate([gmat, jnp.asarray(env_mat[env_geoms], dtype)])
  pose_b = np.where(scene.pair_is_self, scene.pair_robot_geom_b,
                    gpos.shape[0] + np.searchsorted(env_geoms, scene.pairs[:, 1]))
  mesh_picked = {}   # kernel key -> traced indices of screened pairs to evaluate
  mesh_groups = [(ta, tb, idx) for ta, tb, idx in screened if _MESH in (ta, tb)]
  if mesh_groups:
    bound, picks = _mesh_screen(scene, mesh_groups, pose_pos, pose_mat, pose_b,
                                exact_per_group, dtype)
    out = jax.tree.map(lambda o, v: o.at[bound[0]].set(v), out, bound[1])
    for (ta, tb, _), sel in zip(mesh_groups, picks):
      mesh_picked.setdefault(_kernel_key(ta, tb), []).append(sel)
  for ta, tb, idx in screened:
    if _MESH in (ta, tb):
      continue
    ra = scene.pair_robot_geom[idx]
    gb = scene.pairs[idx, 1]
    sa = jnp.asarray(size[scene.pairs[idx, 0]], dtype)
    pa, ma = gpos[ra], gmat[ra]
    sb = jnp.asarray(size[gb], dtype)
    pb = jnp.asarray(env_pos[gb], dtype)
    mb = jnp.asarray(env_mat[gb], dtype)
    box1, box2, rot2 = _bounding_boxes(tb, m.geom_size[gb], env_mat[gb])
    box_fn = _vmapped(geom_distance, ta, _BOX)
    r1 = box_fn(sa, pa, ma, jnp.asarray(box1, dtype), pb, mb)
    r2 = box_fn(sa, pa, ma, jnp.asarray(box2, dtype), pb, jnp.asarray(rot2, dtype))
    lb = jnp.maximum(r1.distance, r2.distance)
    bound = jax.tree.map(
        lambda x, y: jnp.where((r2.distance > r1.distance).reshape((-1,) + (1,) * (x.ndim - 1)),
                               y, x), r1, r2)._replace(distance=lb)
    out = jax.tree.map(lambda o, v: o.at[idx].set(v), out, bound)
    _, top = jax.lax.top_k(-lb, exact_per_group)
    res = _vmapped(kernel, ta, tb)(sa[top], pa[top], ma[top], sb[top], pb[top], mb[top])
    sel = jnp.asarray(idx)[top]
    out = jax.tree.map(lambda o, v: o.at[sel].set(v), out, res)
    evaluated = evaluated.at[sel].set(True)
  for (ka, kb, polytope), idx in merged:
    ra = scene.pair_robot_geom[idx]
    sa = jnp.asarray(size[scene.pairs[idx, 0]], dtype)
    sb = jnp.asarray(size[scene.pairs[idx, 1]], dtype)
    # hull rows share the pose table's numbering
    hull = lambda rows: jax.tree.map(lambda x: jnp.asarray(x, dtype)[rows], scene.hulls.shapes)
    if ka == kb == _MESH:
      # the unscreened pairs and the closest few of each screened group: one call
      idx = jnp.concatenate([jnp.asarray(idx, jnp.int32)]
                            + mesh_picked.get((ka, kb, polytope), []))
      ra = jnp.asarray(scene.pair_robot_geom)[idx]
      rb = jnp.asarray(pose_b)[idx]
      one = lambda pa, ma, da, pb, mb, db: hull_distance(pa, ma, da, pb, mb, db,
                                                         polytope=polytope)
      res = jax.vmap(one)(gpos[ra], gmat[ra], hull(ra), pose_pos[rb], pose_mat[rb], hull(rb))
    elif _MESH in (ka, kb):   # plane-mesh: closed form on the hull's vertices
      res = _vmapped_hulls(kernel, ka, kb, ka == _MESH, kb == _MESH)(
          sa, gpos[ra], gmat[ra], sb, pose_pos[pose_b[idx]], pose_mat[pose_b[idx]],
          hull(ra) if ka == _MESH else None, hull(pose_b[idx]) if kb == _MESH else None)
    else:
      res = _vmapped(kernel, ka, kb)(sa, gpos[ra], gmat[ra], sb, pose_pos[pose_b[idx]],
                                     pose_mat[pose_b[idx]])
    out = jax.tree.map(lambda o, v: o.at[idx].set(v), out, res)
    evaluated = evaluated.at[idx].set(True)
  return out, evaluated


def closest_pair_per_body(scene: Scene, distance):
  """(body_distance (nbody,), body_pair (nbody,) int32) from pair values (P,).

  The paper keeps one F_O row per segment, the shortest distance (22).
  """
  mask = jnp.asarray(scene.pair_body[None, :] == np.arange(len(scene.robot_bodies))[:, None])
  masked = jnp.where(mask, distance[None, :], jnp.inf)
  body_p = jnp.argmin(masked, axis=1).astype(jnp.int32)
  body_d = jnp.min(masked, axis=1)
  has = mask.any(axis=1)
  return body_d, jnp.where(has, body_p, -1)


def _line_jacobians(scene: Scene, res: GeomDistance, body_pair, anchors, axes):
  """(nbody, n) rows ``normal^T J_A(point_a)`` of each body's pair (22)."""
  if len(scene.robot_bodies) == 0:  # only self pairs
    return jnp.zeros((0, scene.n), res.distance.dtype)
  p = jnp.maximum(body_pair, 0)
  jac = jax.vmap(lambda pt, b: kinematics.point_jacobian(scene, anchors, axes, pt, b))(
      res.point_a[p], jnp.arange(len(scene.robot_bodies)))
  return mat_t_vec(jac, res.normal[p])     # normal^T J per body (a product-sum, as the FK)


def _self_jacobians(scene: Scene, res: GeomDistance, anchors, axes):
  """(S, n) rows ``normal^T (J_A(point_a) - J_B(point_b))`` of the self pairs."""
  idx = np.flatnonzero(scene.pair_is_self)
  if idx.size == 0:
    return jnp.zeros((0, scene.n), res.distance.dtype)
  jac = lambda pt, g: kinematics.point_jacobian_of_geom(scene, anchors, axes, pt, g)
  ja = jax.vmap(jac)(res.point_a[idx], jnp.asarray(scene.pair_robot_geom[idx]))
  jb = jax.vmap(jac)(res.point_b[idx], jnp.asarray(scene.pair_robot_geom_b[idx]))
  return mat_t_vec(ja - jb, res.normal[idx])


def distances(scene: Scene, q) -> SceneDistances:
  """Exact signed distances of all pairs at ``q``, and the closest pair per body."""
  gpos, gmat, _, _ = kinematics.robot_kinematics(scene, q)
  res, _ = pair_values(scene, gpos, gmat)
  body_d, body_p = closest_pair_per_body(scene, res.distance)
  return SceneDistances(res.distance, res.point_a, res.point_b, res.normal, body_d, body_p)


def pair_distance_values(scene: Scene, q) -> jax.Array:
  """(P,) exact signed pair distances [m] at ``q``."""
  gpos, gmat, _, _ = kinematics.robot_kinematics(scene, q)
  return pair_values(scene, gpos, gmat)[0].distance


def screened_distance_values(scene: Scene, q, exact_per_group: int = 2):
  """(d (P,), exact (P,) bool): exact distances, box lower bounds where screened."""
  gpos, gmat, _, _ = kinematics.robot_kinematics(scene, q)
  res, exact = pair_values(scene, gpos, gmat, False, exact_per_group)
  return res.distance, exact


def clearance_values(scene: Scene, q, exact_per_group: int = 2):
  """(d (P,), evaluated (P,) bool): ``geom_clearance`` values, box bounds where screened."""
  gpos, gmat, _, _ = kinematics.robot_kinematics(scene, q)
  res, evaluated = pair_values(scene, gpos, gmat, True, exact_per_group)
  return res.distance, evaluated


def clearance_values_and_levers(scene: Scene, q, exact_per_group: int = 2):
  """:func:`clearance_values` and the (G, n) levers of the local motion bound at ``q``
  (``jaxsafe.scene.motion.local_levers``), from one forward kinematics."""
  gpos, gmat, anchors, axes = kinematics.robot_kinematics(scene, q)
  res, evaluated = pair_values(scene, gpos, gmat, True, exact_per_group)
  return res.distance, evaluated, motion.local_levers(scene.local_motion, gpos, gmat, anchors,
                                                      axes)


def clearance_values_and_directions(scene: Scene, q, exact_per_group: int, sign):
  """:func:`clearance_values_and_levers` and the directional terms ``(selected (K,),
  g (K,), c (K, n))`` of the closest environment pairs
  (``jaxsafe.scene.directional.directional_terms``) for joint motions of sign
  ``sign`` (n,), from one forward kinematics."""
  gpos, gmat, anchors, axes = kinematics.robot_kinematics(scene, q)
  res, evaluated = pair_values(scene, gpos, gmat, True, exact_per_group)
  lever = motion.local_levers(scene.local_motion, gpos, gmat, anchors, axes)
  terms = directional.directional_terms(scene.directional, gpos, gmat, anchors, axes, res.normal,
                                        res.distance, sign)
  return res.distance, evaluated, lever, terms


def obstacle_rows(scene: Scene, q):
  """F_O rows (22) on exact distances, no envelope: ``(J_AB (R, n), d (R,))``.

  R = nbody + S: one row per robot body (its closest environment pair), then
  one per self pair.
  """
  gpos, gmat, anchors, axes = kinematics.robot_kinematics(scene, q)
  res, _ = pair_values(scene, gpos, gmat)
  body_d, body_p = closest_pair_per_body(scene, res.distance)
  J = _line_jacobians(scene, res, body_p, anchors, axes)
  if not scene.pair_is_self.any():
    return J, body_d
  return (jnp.concatenate([J, _self_jacobians(scene, res, anchors, axes)]),
          jnp.concatenate([body_d, res.distance[scene.pair_is_self]]))


def body_clearances(scene: Scene, q, exact_per_group: int = 2,
                    fk: kinematics.RobotKinematics | None = None) -> BodyClearances:
  """Clearance values per body and their F_O rows, from one forward kinematics
  (``fk``: that of ``q``, already computed by the caller; None computes it)."""
  gpos, gmat, anchors, axes = kinematics.robot_kinematics(scene, q) if fk is None else fk
  res, evaluated = pair_values(scene, gpos, gmat, True, exact_per_group)
  body_d, body_p = closest_pair_per_body(scene, res.distance)
  return BodyClearances(body_d, body_p, _line_jacobians(scene, res, body_p, anchors, axes),
                        res.distance, evaluated, _self_jacobians(scene, res, anchors, axes),
                        res.normal)


def obstacle_constraints(scene: Scene, q, dt, clearance=None,
                         exact_per_group: int = 2) -> ControlConstraints:
  """F_O (22) with the envelope e_c: ``J_AB qdot(k+1) <= (d - e_c) / dt`` per body.

  ``d`` is the ``geom_clearance`` value (see :meth:`jaxsafe.scene.Scene.obstacle_constraints`).
  """
  e_c = scene.clearance if clearance is None else clearance
  return body_clearances(scene, q, exact_per_group).constraints(dt, e_c, scene.self_clearance)
