"""Exact closed-form distances between "cores" and solid primitives.

A sphere is a point core and a capsule a segment core, each dilated by its
radius ``r``: for convex sets ``sd(A + B_r, C) = sd(A, C) - r`` holds both when
separated and when penetrating (penetration depth = minimal translation), so
every sphere/capsule kernel is a core kernel followed by :func:`dilate`.

Core results are tuples ``(sd, point_solid, point_core, normal)`` with the
normal pointing from the solid (first argument) to the core, and
``point_core - point_solid == sd * normal``.

All functions are single-example, branch-free on traced values, with fixed
operation counts (no data-dependent loops). Inner optimisation parameters
(segment parameters, active axes) are passed through ``lax.stop_gradient``:
by the envelope theorem the gradient of a minimum is the partial gradient at
the minimiser, so distances stay differentiable with respect to poses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jaxsafe.distance._types import GeomDistance
from jaxsafe.distance._util import (any_perpendicular, dot, mat_t_vec, mat_vec, normalize,
                                    safe_div, safe_norm, small_argmin, small_sum, tiny)

Array = jax.Array
_sg = lax.stop_gradient


def dilate(sd: Array, point_a: Array, point_b_core: Array, normal: Array,
           radius_b: Array | float = 0.0, radius_a: Array | float = 0.0) -> GeomDistance:
  """Dilates both sides of a core result by radii (sphere/capsule skins)."""
  return GeomDistance(
      distance=sd - radius_a - radius_b,
      point_a=point_a + radius_a * normal,
      point_b=point_b_core - radius_b * normal,
      normal=normal)


# ----------------------------------------------------------------------------
# core vs core (points and segments)
# ----------------------------------------------------------------------------


def interior_segment_params(a: Array, b: Array, c: Array, e: Array, f: Array):
  """Stationary point (s, t) of the squared distance of two segments, if interior.

  For segments ``p1 + s d1`` and ``p2 + t d2``, from the dot products
  ``a = d1.d1``, ``b = d1.d2``, ``c = d1.r``, ``e = d2.d2``, ``f = d2.r`` with
  ``r = p1 - p2`` (elementwise: any batch shape). Returns ``(s, t, ok)``:
  ``ok`` where the segments are not parallel and the unconstrained minimiser
  lies in ``[0, 1]^2`` (then it is the closest pair of points); elsewhere
  ``s, t`` are finite but meaningless. Not ``stop_gradient``-ed.
  """
  dt = a.dtype
  denom = a * e - b * b
  ok = denom > 1e3 * jnp.finfo(dt).eps * a * e + tiny(dt)
  s = safe_div(b * f - c * e, denom)
  t = safe_div(a * f - b * c, denom)
  ok = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
  return s, t, ok


def closest_segment_params(p1: Array, d1: Array, p2: Array, d2: Array):
  """Parameters (s, t) in [0, 1]^2 of the closest points of two segments.

  Segments are ``p1 + s d1`` and ``p2 + t d2``; zero-length segments (points)
  are allowed. The minimiser is the best of five exact candidates: the
  unconstrained interior stationary point (when it lies in the square and the
  segments are not parallel) and the four endpoint-vs-segment projections. The
  squared distance is convex in (s, t), so its minimum over the square is on
  one of these, whatever the geometry (parallel segments included).
  """
  dt = p1.dtype
  r = p1 - p2
  a = dot(d1, d1)
  e = dot(d2, d2)
  b = dot(d1, d2)
  c = dot(d1, r)
  f = dot(d2, r)
  s_int, t_int, ok_int = interior_segment_params(a, b, c, e, f)
  s_c = jnp.stack([
      s_int,
      jnp.zeros((), dt),
      jnp.ones((), dt),
      jnp.clip(safe_div(-c, a), 0.0, 1.0),
      jnp.clip(safe_div(b - c, a), 0.0, 1.0),
  ])
  t_c = jnp.stack([
      t_int,
      jnp.clip(safe_div(f, e), 0.0, 1.0),
      jnp.clip(safe_div(f + b, e), 0.0, 1.0),
      jnp.zeros((), dt),
      jnp.ones((), dt),
  ])
  diff = r[None, :] + s_c[:, None] * d1[None, :] - t_c[:, None] * d2[None, :]
  sq = small_sum(diff * diff)
  k = small_argmin([jnp.where(ok_int, sq[0], jnp.inf)] + [sq[i] for i in range(1, 5)])
  return _sg(s_c[k]), _sg(t_c[k])


def segment_segment(p1: Array, d1: Array, p2: Array, d2: Array):
  """Core result between segment 1 (as "solid" a) and segment 2 (core b).

  When the segments intersect, the signed distance of two segments is 0 (their
  Minkowski difference is flat) and the normal is ``d1 x d2`` (any
  perpendicular if parallel).
  """
  s, t = closest_segment_params(p1, d1, p2, d2)
  ca = p1 + s * d1
  cb = p2 + t * d2
  delta = cb - ca
  fb = normalize(jnp.cross(d1, d2), any_perpendicular(d1 + d2))
  n = normalize(delta, fb)
  return safe_norm(delta), ca, cb, n


def point_point(xa: Array, xb: Array):
  """Core result between two points."""
  delta = xb - xa
  n = normalize(delta, jnp.array([0.0, 0.0, 1.0], xa.dtype))
  return safe_norm(delta), xa, xb, n


def segment_point(p: Array, d: Array, x: Array):
  """Core result between segment ``p + s d`` (a) and point ``x`` (b)."""
  s = _sg(jnp.clip(safe_div(dot(x - p, d), dot(d, d)), 0.0, 1.0))
  ca = p + s * d
  delta = x - ca
  n = normalize(delta, any_perpendicular(d))
  return safe_norm(delta), ca, x, n


# ----------------------------------------------------------------------------
# box (half sizes h, local frame) vs point / segment
# ----------------------------------------------------------------------------


def _box_point_local(h: Array, p: Array):
  """Signed distance from local point ``p`` to box ``[-h, h]``.

  Returns (sd, q, n): q the closest point on the box surface (local), n the
  unit normal from the box to the point (local). Inside, the nearest face is
  used (exact signed distance of a box).
  """
  dt = p.dtype
  q_out = jnp.clip(p, -h, h)
  delta = p - q_out
  dist_out = safe_norm(delta)
  depth = h - jnp.abs(p)  # per-axis distance to the faces, > 0 inside
  k = small_argmin([depth[0], depth[1], depth[2]])
  sgn = jnp.where(p[k] >= 0, 1.0, -1.0).astype(dt)
  eye = jnp.eye(3, dtype=dt)
  n_in = sgn * eye[k]
  q_in = jnp.where(eye[k] > 0, sgn * h, p)
  outside = (depth[0] < 0) | (depth[1] < 0) | (depth[2] < 0)
  n_out = normalize(delta, n_in)
  sd = jnp.where(outside, dist_out, -depth[k])
  q = jnp.where(outside, q_out, q_in)
  n = jnp.where(outside, n_out, n_in)
  return sd, q, n


def box_point(pos: Array, mat: Array, h: Array, x: Array):
  """Core result between a box (a) and a point ``x`` (b), world frame."""
  p = mat_t_vec(mat, x - pos, written_out=True)
  sd, q, n = _box_point_local(h, p)
  return sd, pos + mat_vec(mat, q, True), x, mat_vec(mat, n, True)


def _box_sq_outside(h: Array, p: Array) -> Array:
  """Squared distance from local points ``p`` (..., 3) to the solid box."""
  e = jnp.maximum(jnp.abs(p) - h, 0.0)
  return jnp.sum(e * e, axis=-1)


def _segment_box_sep_param(h: Array, p0: Array, u: Array) -> Array:
  """Exact minimiser t in [0, 1] of the distance from ``p0 + t u`` to the box.

  The squared distance is convex and piecewise quadratic in t, with breakpoints
  where a coordinate crosses a face plane (+-h_i). Its minimum is at a
  breakpoint or at the stationary point of the quadratic on one of the 7
  pieces; all 15 candidates are evaluated (fixed cost, no loop).
  """
  dt = p0.dtype
  bp = jnp.concatenate([
      jnp.array([0.0, 1.0], dt),
      jnp.clip(safe_div(h - p0, u), 0.0, 1.0),
      jnp.clip(safe_div(-h - p0, u), 0.0, 1.0),
  ])
  bp = jnp.sort(bp)
  lo, hi = bp[:-1], bp[1:]
  mid = 0.5 * (lo + hi)
  pm = p0[None, :] + mid[:, None] * u[None, :]  # (7, 3)
  target = jnp.where(pm > h, h, jnp.where(pm < -h, -h, 0.0))
  active = (jnp.abs(pm) > h).astype(dt)
  aa = jnp.sum(active * u * u, axis=-1)
  bb = jnp.sum(active * (p0 - target) * u, axis=-1)
  ts = jnp.clip(safe_div(-bb, aa), lo, hi)
  ts = jnp.where(aa > 0, ts, mid)  # no active axis: the piece is inside
  cand = jnp.concatenate([bp, ts])
  pts = p0[None, :] + cand[:, None] * u[None, :]
  sq = _box_sq_outside(h, pts)
  return cand[jnp.argmin(sq)], jnp.min(sq)


def _segment_box_sat(h: Array, p0: Array, u: Array):
  """Exact (negative) signed distance of a segment intersecting the box.

  The Minkowski difference box - segment is a zonotope with generators
  e_1, e_2, e_3, u, whose facet normals are e_i and u x e_i. The penetration
  depth is the smallest overlap over these 6 axes (separating axis theorem,
  exact for zonotopes). Returns (sd, n) with n from box to segment (local).
  """
  dt = p0.dtype
  eye = jnp.eye(3, dtype=dt)
  cr = jnp.cross(u[None, :], eye)  # (3, 3)
  crn = safe_norm(cr)
  ok_cr = crn > 1e-6 * (safe_norm(u) + tiny(dt))
  axes = jnp.concatenate([eye, cr / jnp.where(ok_cr, crn, 1.0)[:, None]])
  valid = jnp.concatenate([jnp.ones(3, bool), ok_cr])
  hb = jnp.sum(jnp.abs(axes) * h[None, :], axis=-1)
  s0 = axes @ p0
  s1 = axes @ (p0 + u)
  lo = jnp.minimum(s0, s1)
  hi = jnp.maximum(s0, s1)
  sep_pos = lo - hb
  sep_neg = -hi - hb
  sep = jnp.maximum(sep_pos, sep_neg)
  sep = jnp.where(valid, sep, -jnp.inf)
  k = jnp.argmax(sep)
  # axes are differentiable functions of the pose (u x e_i rotates with both
  # geoms): the depth is exactly the selected axis' overlap, so its gradient is
  # the gradient of that expression (no stop_gradient on the axis).
  n = jnp.where(sep_pos[k] >= sep_neg[k], 1.0, -1.0).astype(dt) * axes[k]
  return sep[k], n, k


def box_segment(pos: Array, mat: Array, h: Array, p0w: Array, uw: Array):
  """Core result between a box (a) and a segment ``p0w + t uw`` (b), world."""
  dt = p0w.dtype
  p0 = mat.T @ (p0w - pos)
  u = mat.T @ uw
  t_sep, sq_min = _segment_box_sep_param(h, p0, u)
  t_sep = _sg(t_sep)
  # separated: point-box at the minimiser
  p_sep = p0 + t_sep * u
  q_sep = jnp.clip(p_sep, -h, h)
  delta = p_sep - q_sep
  sd_sep = safe_norm(delta)
  n_sep = normalize(delta, jnp.array([0.0, 0.0, 1.0], dt))
  # penetrating: separating-axis depth; witness = deepest endpoint along -n
  sd_pen, n_pen, k_pen = _segment_box_sat(h, p0, u)
  sd_pen = jnp.minimum(sd_pen, 0.0)
  e0 = n_pen @ p0
  e1 = n_pen @ (p0 + u)
  t_face = jnp.where(jnp.abs(e0 - e1) <= 1e-9 * (jnp.abs(e0) + 1.0), 0.5,
                     jnp.where(e0 < e1, 0.0, 1.0)).astype(dt)
  # edge axis u x e_i: witness = point of the segment nearest the box edge
  # (along e_i) that supports the box in direction n
  i_edge = jnp.maximum(k_pen - 3, 0)
  e_i = jnp.eye(3, dtype=dt)[i_edge]
  corner = jnp.where(e_i > 0, 0.0, jnp.where(n_pen >= 0, h, -h))
  _, t_edge = closest_segment_params(corner - h[i_edge] * e_i,
                                     2.0 * h[i_edge] * e_i, p0, u)
  t_pen = _sg(jnp.where(k_pen >= 3, t_edge, t_face))
  p_pen = p0 + t_pen * u
  q_pen = p_pen - sd_pen * n_pen
  sep = sq_min > 0
  sd = jnp.where(sep, sd_sep, sd_pen)
  pc = jnp.where(sep, p_sep, p_pen)
  q = jnp.where(sep, q_sep, q_pen)
  n = jnp.where(sep, n_sep, n_pen)
  return sd, pos + mat @ q, pos + mat @ pc, mat @ n


# ----------------------------------------------------------------------------
# plane (a) vs anything with a support function
# ----------------------------------------------------------------------------


def plane_point(pos: Array, mat: Array, x: Array):
  """Core result between a plane (a; normal = local z) and a point (b)."""
  n = mat[:, 2]
  sd = dot(n, x - pos)
  return sd, x - sd * n, x, n


def plane_segment(pos: Array, mat: Array, p0: Array, u: Array):
  """Core result between a plane (a) and a segment ``p0 + t u`` (b)."""
  n = mat[:, 2]
  s0 = dot(n, p0 - pos)
  s1 = dot(n, p0 + u - pos)
  x = jnp.where(s0 <= s1, p0, p0 + u)
  sd = jnp.minimum(s0, s1)
  return sd, x - sd * n, x, n


def plane_support(pos: Array, mat: Array, lowest_point: Array):
  """Core result between a plane and a convex geom given its lowest point.

  Args:
    pos, mat: plane pose.
    lowest_point: (3,) world support point of geom b in direction ``-n``.
  """
  n = mat[:, 2]
  sd = dot(n, lowest_point - pos)
  return sd, lowest_point - sd * n, lowest_point, n


# ----------------------------------------------------------------------------
# cylinder (a; radius R, half height hz, axis local z) vs point
# ----------------------------------------------------------------------------


def cylinder_point(pos: Array, mat: Array, radius: Array, half_height: Array,
                   x: Array):
  """Core result between a solid cylinder (a) and a point ``x`` (b), exact."""
  dt = x.dtype
  p = mat_t_vec(mat, x - pos, written_out=True)
  rho = safe_norm(p[:2])
  radial = normalize(jnp.concatenate([p[:2], jnp.zeros(1, dt)]),
                     jnp.array([1.0, 0.0, 0.0], dt))
  dr = rho - radius
  dz = jnp.abs(p[2]) - half_height
  sz = jnp.where(p[2] >= 0, 1.0, -1.0).astype(dt)
  ez = jnp.array([0.0, 0.0, 1.0], dt)
  # closest point on the solid (outside) / on the surface (inside)
  rho_c = jnp.minimum(rho, radius)
  z_c = jnp.clip(p[2], -half_height, half_height)
  q_out = rho_c * radial + z_c * ez
  delta = p - q_out
  outside = (dr > 0) | (dz > 0)
  side = dr >= dz  # inside: the nearer surface is the side
  n_in = jnp.where(side, radial, sz * ez)
  q_in = jnp.where(side, radius * radial + p[2] * ez,
                   jnp.concatenate([p[:2], (sz * half_height)[None]]))
  n_out = normalize(delta, n_in)
  sd = jnp.where(outside, safe_norm(delta), jnp.maximum(dr, dz))
  q = jnp.where(outside, q_out, q_in)
  n = jnp.where(outside, n_out, n_in)
  return sd, pos + mat_vec(mat, q, True), x, mat_vec(mat, n, True)
