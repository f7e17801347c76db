"""The directional motion bound: a fixed separating direction, moved to first order.

The certified ASB check (:mod:`jaxsafe.asb.certified`) needs, for each pair, a
lower bound of its distance over a piece of the stop. The local and global
bounds of :mod:`jaxsafe.scene.motion` charge every point's full speed, so a
link sliding along an obstacle at a few millimetres (the F_O rows (22) bring
the robot there) can only be certified a few millimetres of travel at a time.
This bound charges only the motion TOWARDS the obstacle.

For a robot geom A and a static environment geom B, any unit ``n`` gives

    sd(q) >= g_n(q) = min_{b in B} n.b - max_{a in A(q)} n.a

(separating-axis duality: ``sd = max_n g_n``, separated or penetrating). With
``n`` fixed at the normal of the last evaluation (at ``q0``, where ``g_n`` is
within rounding of the distance), ``g_n(q) >= g_n(q0) - U`` for every ``q`` in
the box between ``q0`` and ``q0 + delta`` (joints monotone under (32), signs
``s``), with

    U = sum_k max(c_k, 0) |delta_k| + Q(|delta|)

* first order: ``c_k = max_{a in A} s_k n . J_k(a)``, the largest speed towards
  B that joint k gives a point of A at ``q0``; for a hinge
  ``n . (w_k x (a - o_k)) = (n x w_k) . (a - o_k)``, so
  ``c_k = h_A(s_k n x w_k) - s_k (n x w_k) . o_k`` with ``h_A`` A's support
  function; for a slide ``s_k n . w_k``. (The point of A that is closest to B
  may change: the max over A covers it.)
* second order (Taylor along the segment from q0, which stays in the box):
  for joints j before k on A's chain, ``d2 a / dq_j dq_k = w_j x (w_k x (a -
  o_k))`` (hinges; 0 when j is a slide, ``w_j x w_k`` when k is), of norm at
  most the distance of ``a`` from k's axis, bounded over the box by the local
  levers grown by the joints after k (``motion.local_rows``). Hence
  ``Q = sum_k r_k |delta_k| (hinge_k |delta_k| / 2 + E_k)``, ``E_k`` the sum of
  ``|delta_j|`` over the hinges j before k, ``r_k`` that grown lever (1 for a
  slide).

Then ``max_{a} n.(a(q) - a(q0)) <= U``, so ``h_{A(q)}(n)`` grows by at most U.
Environment pairs only (self pairs keep the local bound), and only the
:data:`PAIRS_PER_GEOM` closest of each robot geom at each evaluation (the
pairs far away are not the ones that hold a walk back; the rest keep the
local bound). Support functions come in one closed form for every primitive
(a Minkowski sum of a ball, a disc, a box and an ellipsoid,
:func:`support_params`; a mesh: the box about its origin that contains its
hull). Rounding:
``g`` loses 64 eps of the magnitudes involved (as the distance kernels,
``jaxsafe.rounding.distance_rounding_bound``), ``c_k`` the same per radian.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe.distance._util import mat_t_vec, normalize, small_sum
from jaxsafe.distance.support import primitive_params
from jaxsafe.scene.hulls import geom_hull
from jaxsafe.scene.motion import rows_times

__all__ = ["PAIRS_PER_GEOM", "DirectionalPlan", "directional_plan", "support_params",
           "support_value", "directional_terms", "directional_bound", "selected_rows",
           "selected_drop"]

# Environment pairs of each robot geom with a directional certificate per
# evaluation (its closest); a per-geom argmin, where a sort of all pairs
# (top_k) cost 3 x the rest of the terms on CPU.
PAIRS_PER_GEOM = 2

_G = mujoco.mjtGeom
_PLANE = int(_G.mjGEOM_PLANE)


class DirectionalPlan(NamedTuple):
  """Static data of the directional bound (numpy, from the model).

  Attributes:
    num_env: E, the environment pairs (the first E of ``scene.pairs``).
    num_selected: K, the pairs selected per evaluation: for each robot geom
      its :data:`PAIRS_PER_GEOM` closest (all it has if fewer).
    geom_pairs: (G, E) bool, environment pair p belongs to robot geom g.
    pick_geoms: ``(geoms, ...)``, per round of the selection the robot geoms
      that still have a pair to pick.
    robot_params: (G, 8) :func:`support_params` of the robot geoms.
    env_params: (E, 8) those of each pair's environment geom (0 for planes).
    env_pos, env_mat: (E, 3), (E, 3, 3) its static pose (qpos0).
    is_plane: (E,) bool; plane_normal: (E, 3) for a plane, the direction from
      the robot into its half-space (minus its z axis), else 0.
    pair_geom: (E,) robot geom of each pair.
    moves: (G, n) bool, joint j moves robot geom g.
    hinge: (n,) bool.
    earlier_hinge: (G, n, n) ``earlier_hinge[g, j, k]``: hinge j comes before
      joint k on g's chain (both move g).
    magnitude: (E,) static part of the rounding magnitude (1 + |sizes| + |pos_b|).
  """

  num_env: int
  num_selected: int
  geom_pairs: np.ndarray
  pick_geoms: tuple
  robot_params: np.ndarray
  env_params: np.ndarray
  env_pos: np.ndarray
  env_mat: np.ndarray
  is_plane: np.ndarray
  plane_normal: np.ndarray
  pair_geom: np.ndarray
  moves: np.ndarray
  hinge: np.ndarray
  earlier_hinge: np.ndarray
  magnitude: np.ndarray


def support_params(geom_type: int, size, hull=None) -> np.ndarray:
  """(8,) ``(ball radius, disc radius, box half sizes (3), ellipsoid radii (3))``
  (``jaxsafe.distance.support.primitive_params``: every primitive is such a
  Minkowski sum, so its support function is the sum of theirs,
  :func:`support_value`). A mesh (``hull``: its (k, 3) hull vertices in the
  geom frame) gets the box about the origin containing its hull, a superset:
  the bound stays valid (g lower, c_k higher), only looser. Planes: zeros.
  """
  if geom_type == _PLANE:
    return np.zeros(8)
  out = primitive_params(geom_type, size)
  if geom_type == _G.mjGEOM_MESH:
    if hull is None:
      raise ValueError("a mesh geom needs its hull vertices")
    out[2:5] = np.max(np.abs(hull), axis=0) * (1 + 1e-12)
  return out


def support_value(params, d):
  """``max_{x in geom} d . x`` in the geom's frame, for :func:`support_params` ``params``
  (..., 8) and local directions ``d`` (..., 3)."""
  def norm(v):
    return jnp.sqrt(small_sum(v * v, axis=-1))
  return (params[..., 0] * norm(d) + params[..., 1] * norm(d[..., :2])
          + small_sum(params[..., 2:5] * jnp.abs(d), axis=-1) + norm(params[..., 5:8] * d))


def directional_plan(m: mujoco.MjModel, pairs, is_self, robot_geoms, pair_geom, geom_ancestor,
                     hinge, downstream, env_pose) -> DirectionalPlan:
  """The :class:`DirectionalPlan` of a scene (``downstream``: ``motion.downstream_joints``)."""
  num_env = int(np.sum(~np.asarray(is_self)))
  env = np.asarray(pairs)[:num_env].reshape(-1, 2)
  env_types = m.geom_type[env[:, 1]]
  is_plane = env_types == _PLANE
  env_pos = env_pose[0][env[:, 1]].reshape(-1, 3)
  env_mat = env_pose[1][env[:, 1]].reshape(-1, 3, 3)
  plane_normal = np.where(is_plane[:, None], -env_mat[:, :, 2], 0.0)
  hull = lambda g: geom_hull(m, g)[0] if m.geom_type[g] == _G.mjGEOM_MESH else None
  env_params = np.array([support_params(t, m.geom_size[g], hull(g))
                         for t, g in zip(env_types, env[:, 1])]).reshape(-1, 8)
  robot_params = np.array([support_params(m.geom_type[g], m.geom_size[g], hull(g))
                           for g in robot_geoms]).reshape(-1, 8)
  moves = np.asarray(geom_ancestor, bool)
  hinge = np.asarray(hinge, bool)
  earlier_hinge = (hinge[None, :, None] & np.asarray(downstream, bool)[None]
                   & moves[:, :, None] & moves[:, None, :])
  pg = np.asarray(pair_geom)[:num_env]
  magnitude = (1.0 + np.abs(robot_params[pg]).sum(axis=1) + np.abs(env_params).sum(axis=1)
               + np.where(is_plane, 0.0, np.linalg.norm(env_pos, axis=1)))
  geom_pairs = pg[None, :] == np.arange(len(robot_geoms))[:, None]
  count = geom_pairs.sum(axis=1)
  pick_geoms = tuple(np.flatnonzero(count > r) for r in range(PAIRS_PER_GEOM))
  num_selected = int(sum(len(p) for p in pick_geoms))
  return DirectionalPlan(num_env, num_selected, geom_pairs, pick_geoms, robot_params, env_params,
                         env_pos, env_mat, is_plane, plane_normal, pg, moves, hinge,
                         earlier_hinge, magnitude)


def directional_terms(plan: DirectionalPlan, gpos, gmat, anchors, axes, normal, distance, sign):
  """``(selected (K,), g (K,), c (K, n))`` at one configuration, for the motion signs ``sign``.

  Args:
    plan: the scene's :class:`DirectionalPlan` (static).
    gpos, gmat, anchors, axes: robot geom poses and joint anchors / axes there
      (:func:`jaxsafe.scene.kinematics.robot_kinematics`).
    normal: (P, 3) pair normals from the robot geom to the other geom (the
      evaluation's; any direction is valid, the closer to the true normal the
      tighter). Planes use their own normal.
    distance: (P,) the pair values there: the closest environment pairs of
      each robot geom are selected.
    sign: (n,) sign of each joint's motion from here on (0: the joint is still).

  Returns:
    ``selected``: the K environment pairs (indices into ``scene.pairs``);
    ``g``: a lower bound of each one's signed distance here along its
    direction ``n``; ``c``: the first-order coefficients ``max(c_k, 0)``
    (module docstring, rounding pad included). A direction that cannot be
    normalized gives ``g = -inf`` (no certificate).
  """
  dtype = gpos.dtype
  K = plan.num_selected
  if K == 0:
    return (jnp.zeros((0,), jnp.int32), jnp.zeros((0,), dtype),
            jnp.zeros((0, anchors.shape[0]), dtype))
  eps = jnp.finfo(dtype).eps
  d_env = jnp.where(jnp.isnan(distance[:plan.num_env]), -jnp.inf, distance[:plan.num_env])
  masked = jnp.where(jnp.asarray(plan.geom_pairs), d_env[None, :], jnp.inf)   # (G, E)
  picks = []
  for geoms in plan.pick_geoms:   # each round: every geom's closest pair not yet picked
    rows = masked[geoms]
    best = jnp.argmin(rows, axis=1)
    picks.append(best)
    masked = masked.at[geoms, best].set(jnp.inf)   # (a geom's other pairs are finite)
  sel = jnp.concatenate(picks)
  take = lambda table: jnp.asarray(table, dtype)[sel]
  raw = normal[sel]
  usable = small_sum(raw * raw, axis=1) > 1e6 * jnp.finfo(dtype).tiny
  z = jnp.array([0.0, 0.0, 1.0], dtype)
  nvec = jax.vmap(lambda v: normalize(v, z))(raw)
  is_plane = jnp.asarray(plan.is_plane)[sel]
  nvec = jnp.where(is_plane[:, None], take(plan.plane_normal), nvec)
  usable = usable | is_plane
  pg = jnp.asarray(plan.pair_geom)[sel]
  pa, ma = gpos[pg], gmat[pg]                                    # (K, 3), (K, 3, 3)
  params_a = jnp.asarray(plan.robot_params, dtype)[pg]           # (K, 8)
  sgn = jnp.asarray(sign, dtype)
  # local frame of the robot geom: h_A(d) = d . pos + support_value(R^T d)
  # products as product-sums, not einsums: small dots compile to kernels of their own
  n_loc = mat_t_vec(ma, nvec)                                     # (K, 3)
  w_loc = mat_t_vec(ma[:, None], axes[None])                      # (K, n, 3)
  u_loc = sgn[None, :, None] * jnp.cross(n_loc[:, None, :], w_loc)   # R^T (s_k n x w_k)
  u = sgn[None, :, None] * jnp.cross(nvec[:, None, :], axes[None, :, :])
  h_n = small_sum(nvec * pa, axis=-1) + support_value(params_a, n_loc)
  h_u = small_sum(u * pa[:, None], axis=-1) + support_value(params_a[:, None, :], u_loc)
  # environment: min_b n.b = n . pos_b - support_value_B(-R_b^T n); planes n . pos_b
  mb = take(plan.env_mat)
  pb = take(plan.env_pos)
  low = (small_sum(nvec * pb, axis=-1)
         - support_value(take(plan.env_params), mat_t_vec(mb, nvec)))
  magnitude = take(plan.magnitude) + jnp.sqrt(small_sum(pa * pa, axis=1))
  g = low - h_n - 64 * eps * magnitude
  g = jnp.where(usable & jnp.isfinite(g), g, -jnp.inf)
  # first order: hinge c_k = h_A(u_k) - u_k . o_k, slide c_k = s_k n . w_k
  c_hinge = h_u - small_sum(u * anchors[None], axis=-1)
  c_slide = sgn[None, :] * small_sum(nvec[:, None] * axes[None], axis=-1)
  c = jnp.where(jnp.asarray(plan.hinge)[None, :], c_hinge, c_slide)
  pad = 64 * eps * (magnitude[:, None] + jnp.sqrt(small_sum(anchors * anchors, axis=1))[None, :])
  c = jnp.maximum(c, 0.0) + pad
  return sel.astype(jnp.int32), g, jnp.where(jnp.asarray(plan.moves)[pg], c, 0.0)


def directional_bound(plan: DirectionalPlan, selected, c, rows_geom, reach):
  """(K,) bound ``U`` on how much each selected pair's ``g_n`` can drop.

  Args:
    plan: :class:`DirectionalPlan` (static).
    selected, c: (K,) pairs and (K, n) first-order coefficients of
      :func:`directional_terms`.
    rows_geom: (G, n) the levers grown over the motion (``motion.local_rows``
      at a reach at least ``reach``): bounds on each geom's points' distance
      from each hinge axis (1 for slides, 0 for joints that do not move g).
    reach: (n,) ``|delta|``, the largest joint motion from the evaluation.
  """
  return selected_drop(plan, c, *selected_rows(plan, selected, rows_geom), reach)


def selected_rows(plan: DirectionalPlan, selected, rows_geom):
  """The geom data of the selected pairs: ``(rows (n, K), earlier (n, K, n))``, transposed
  for :func:`selected_drop` (gathered once, used for many reaches)."""
  geom = jnp.asarray(plan.pair_geom)[selected]
  earlier = jnp.asarray(plan.earlier_hinge, rows_geom.dtype)[geom]        # (K, n, n)
  return rows_geom[geom].T, earlier.transpose(1, 0, 2)


def selected_drop(plan: DirectionalPlan, c, rows_t, earlier_t, reach):
  """:func:`directional_bound` from :func:`selected_rows` (n fused multiply-adds per term)."""
  dtype = c.dtype
  if plan.num_selected == 0:
    return jnp.zeros((0,), dtype)
  earlier = rows_times(earlier_t, reach)                 # (K, n): hinges before each joint
  half = 0.5 * jnp.asarray(plan.hinge, dtype)
  acc = rows_t[0] * reach[0] * (half[0] * reach[0] + earlier[:, 0])
  for k in range(1, rows_t.shape[0]):
    acc = acc + rows_t[k] * reach[k] * (half[k] * reach[k] + earlier[:, k])
  eps = jnp.finfo(dtype).eps
  return (rows_times(c.T, reach) + acc) * (1 + 64 * eps)
