"""The closest point of a (possibly degenerate) tetrahedron to the origin: GJK's sub-problem."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe.distance._util import tiny

Array = jax.Array

__all__ = ["closest_simplex_point"]


def _closest_on_subset(W: Array, idx: tuple[int, ...]):
  """Projection of the origin on aff(W[idx]); (lambda (4,), feasible, sq).

  Closed forms (Cramer's rule) for 1-4 points; infeasible when the projection
  leaves the sub-simplex or the sub-simplex is degenerate.
  """
  dt = W.dtype
  k = len(idx)
  w0 = W[idx[0]]
  lam = jnp.zeros(4, dt)
  eps = 1e3 * jnp.finfo(dt).eps
  if k == 1:
    return lam.at[idx[0]].set(1.0), jnp.array(True), w0 @ w0
  if k == 2:
    e = W[idx[1]] - w0
    ee = e @ e
    ok = ee > tiny(dt)
    mu = jnp.where(ok, -(w0 @ e) / jnp.where(ok, ee, 1.0), 0.0)
    v = w0 + mu * e
    lam = lam.at[idx[0]].set(1.0 - mu).at[idx[1]].set(mu)
    return lam, ok & (mu >= 0) & (mu <= 1), v @ v
  if k == 3:
    e1 = W[idx[1]] - w0
    e2 = W[idx[2]] - w0
    a11, a12, a22 = e1 @ e1, e1 @ e2, e2 @ e2
    b1, b2 = -(w0 @ e1), -(w0 @ e2)
    det = a11 * a22 - a12 * a12
    ok = det > eps * a11 * a22 + tiny(dt)
    det_s = jnp.where(ok, det, 1.0)
    m1 = (b1 * a22 - b2 * a12) / det_s
    m2 = (a11 * b2 - a12 * b1) / det_s
    v = w0 + m1 * e1 + m2 * e2
    l0 = 1.0 - m1 - m2
    lam = lam.at[idx[0]].set(l0).at[idx[1]].set(m1).at[idx[2]].set(m2)
    return lam, ok & (m1 >= 0) & (m2 >= 0) & (l0 >= 0), v @ v
  # k == 4: origin inside the tetrahedron?  barycentric by signed volumes
  e1, e2, e3 = W[1] - W[0], W[2] - W[0], W[3] - W[0]
  vol = e1 @ jnp.cross(e2, e3)
  scale = jnp.sqrt((e1 @ e1) * (e2 @ e2) * (e3 @ e3)) + tiny(dt)
  ok = jnp.abs(vol) > eps * scale
  vol_s = jnp.where(ok, vol, 1.0)
  r = -W[0]
  m1 = (r @ jnp.cross(e2, e3)) / vol_s
  m2 = (e1 @ jnp.cross(r, e3)) / vol_s
  m3 = (e1 @ jnp.cross(e2, r)) / vol_s
  l0 = 1.0 - m1 - m2 - m3
  lam = jnp.stack([l0, m1, m2, m3])
  return lam, ok & jnp.all(lam >= 0), jnp.zeros((), dt)


# numpy, not jnp: a module-level jnp array would start JAX's backend at import
_EDGES = np.array(list(itertools.combinations(range(4), 2)))  # (6, 2)
_TRIS = np.array(list(itertools.combinations(range(4), 3)))  # (4, 3)


def _edge(W, idx):
  lam, ok, sq = _closest_on_subset(W[idx], (0, 1))
  return jnp.zeros(4, W.dtype).at[idx].set(lam[:2]), ok, sq


def _tri(W, idx):
  lam, ok, sq = _closest_on_subset(W[idx], (0, 1, 2))
  return jnp.zeros(4, W.dtype).at[idx].set(lam[:3]), ok, sq


def closest_simplex_point(W: Array) -> Array:
  """Barycentric weights (4,) of the closest point of conv(W) to the origin.

  The 15 faces of the (possibly degenerate) tetrahedron are enumerated
  (vmapped over edges and triangles); the nearest feasible projection is the
  closest point of the hull.
  """
  dt = W.dtype
  lam_v = jnp.eye(4, dtype=dt)
  sq_v = jnp.sum(W * W, axis=-1)
  lam_e, ok_e, sq_e = jax.vmap(_edge, (None, 0))(W, _EDGES)
  lam_t, ok_t, sq_t = jax.vmap(_tri, (None, 0))(W, _TRIS)
  lam_4, ok_4, sq_4 = _closest_on_subset(W, (0, 1, 2, 3))
  lams = jnp.concatenate([lam_v, lam_e, lam_t, lam_4[None]])
  sqs = jnp.concatenate([sq_v, jnp.where(ok_e, sq_e, jnp.inf),
                         jnp.where(ok_t, sq_t, jnp.inf),
                         jnp.where(ok_4, sq_4, jnp.inf)[None]])
  lam = lams[jnp.argmin(sqs)]
  lam = jnp.maximum(lam, 0.0)
  return lam / jnp.sum(lam)
