"""Exact box-box signed distance.

Separated boxes: the closest points of two convex polytopes lie on a
vertex-face, vertex-edge, vertex-vertex or edge-edge pair, so the distance is
the minimum of (8 vertices of a vs solid box b), (8 vertices of b vs solid box
a) and (12 x 12 edge-edge segment distances), all closed form.

Penetrating boxes: the Minkowski difference of two boxes is a zonotope whose
facet normals are the 15 separating axes (3 + 3 face normals, 9 edge cross
products); the penetration depth (minimal separating translation) is the
smallest overlap over these axes -- exact, not an approximation. Whether the
boxes overlap is decided by the same axes (some axis separates iff they are
disjoint).

Gradients: both branches are differentiable closed forms of the poses; their
inner choices (feature pair, segment parameters, axis index) are piecewise
constant.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import lax

from jaxsafe.distance import closed_form as cf
from jaxsafe.distance._types import GeomDistance
from jaxsafe.distance._util import normalize, safe_norm
from jaxsafe.distance.support import support

Array = jax.Array
_sg = lax.stop_gradient
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)

# numpy, not jnp: a module-level jnp array would start JAX's backend at import
_SIGNS = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)
                   for sz in (-1.0, 1.0)])  # (8, 3)


def _edges_local(h: Array):
  """12 box edges as (start (12, 3), direction (12, 3)) in the local frame."""
  starts, dirs = [], []
  for i in range(3):
    j, k = (i + 1) % 3, (i + 2) % 3
    for sj in (-1.0, 1.0):
      for sk in (-1.0, 1.0):
        s = [0.0, 0.0, 0.0]
        s[i], s[j], s[k] = -1.0, sj, sk
        d = [0.0, 0.0, 0.0]
        d[i] = 2.0
        starts.append(s)
        dirs.append(d)
  starts = jnp.asarray(starts, h.dtype) * h
  dirs = jnp.asarray(dirs, h.dtype) * h
  return starts, dirs


def _separated(ha, pa, ma, hb, pb, mb) -> GeomDistance:
  """Exact distance of two disjoint boxes by closest feature pairs."""
  dt = pa.dtype
  va = pa + (_SIGNS.astype(dt) * ha) @ ma.T  # (8, 3) world vertices
  vb = pb + (_SIGNS.astype(dt) * hb) @ mb.T
  # vertices of b vs box a (a is the solid): normal a -> b
  sd1, qa1, xb1, n1 = jax.vmap(lambda x: cf.box_point(pa, ma, ha, x))(vb)
  # vertices of a vs box b: result normal b -> a, flip
  sd2, qb2, xa2, n2 = jax.vmap(lambda x: cf.box_point(pb, mb, hb, x))(va)
  # edge pairs
  sa_l, da_l = _edges_local(ha)
  sb_l, db_l = _edges_local(hb)
  sa, da = pa + sa_l @ ma.T, da_l @ ma.T
  sb, db = pb + sb_l @ mb.T, db_l @ mb.T
  # edge-edge pairs: only interior closest points are needed (endpoint cases
  # are vertex-box candidates above)
  ia, ib = jnp.meshgrid(jnp.arange(12), jnp.arange(12), indexing="ij")
  ia, ib = ia.ravel(), ib.ravel()
  A0, AD, B0, BD = sa[ia], da[ia], sb[ib], db[ib]
  r = A0 - B0
  a_ = jnp.sum(AD * AD, -1)
  e_ = jnp.sum(BD * BD, -1)
  b_ = jnp.sum(AD * BD, -1)
  c_ = jnp.sum(AD * r, -1)
  f_ = jnp.sum(BD * r, -1)
  s, t, ok = cf.interior_segment_params(a_, b_, c_, e_, f_)
  s, t = _sg(s), _sg(t)
  ea = A0 + s[:, None] * AD
  eb = B0 + t[:, None] * BD
  sq_e = jnp.where(ok, jnp.sum((eb - ea) ** 2, axis=-1), jnp.inf)
  # choose the best candidate (on squared / plain distances, no gradient)
  d_all = _sg(jnp.concatenate([sd1, sd2, jnp.sqrt(jnp.maximum(sq_e, 0.0))]))
  k = jnp.argmin(d_all)
  pa_all = jnp.concatenate([qa1, xa2, ea])
  pb_all = jnp.concatenate([xb1, qb2, eb])
  point_a = pa_all[k]
  point_b = pb_all[k]
  delta = point_b - point_a
  n_fb = jnp.concatenate([n1, -n2, jnp.zeros((144, 3), dt)])[k]
  n_fb = normalize(n_fb, normalize(pb - pa, jnp.array([0.0, 0.0, 1.0], dt)))
  n = normalize(delta, n_fb)
  return GeomDistance(safe_norm(delta), point_a, point_b, n)


def _sat(ha, pa, ma, hb, pb, mb):
  """Largest signed separation over the 15 box-box axes (world frame).

  Returns (sep, n, k): sep < 0 is minus the penetration depth; n unit from
  a to b; k the axis index (0-2 faces of a, 3-5 faces of b, 6-14 edges).
  """
  dt = pa.dtype
  fa = ma.T  # rows: a's axes (world)
  fb = mb.T
  cr = jnp.cross(fa[:, None, :], fb[None, :, :]).reshape(9, 3)
  crn = safe_norm(cr)
  ok = crn > 1e-6
  axes = jnp.concatenate([fa, fb, cr / jnp.where(ok, crn, 1.0)[:, None]])
  valid = jnp.concatenate([jnp.ones(6, bool), ok])
  t = pb - pa
  proj = axes @ t
  ra = jnp.sum(jnp.abs(axes @ ma) * ha, axis=-1)
  rb = jnp.sum(jnp.abs(axes @ mb) * hb, axis=-1)
  sep = jnp.abs(proj) - ra - rb
  sep = jnp.where(valid, sep, -jnp.inf)
  k = jnp.argmax(sep)
  sgn = jnp.where(proj[k] >= 0, 1.0, -1.0).astype(dt)
  return sep[k], sgn * axes[k], k


def box_box(ha, pa, ma, hb, pb, mb, da=None, db=None) -> GeomDistance:
  """Exact signed distance between boxes a and b (half sizes ha, hb)."""
  dt = pa.dtype
  sep, n, k = _sat(ha, pa, ma, hb, pb, mb)
  # penetration witnesses, by the kind of the deepest axis
  vb = support(_BOX, hb, pb, mb, -n)  # deepest point of b
  va = support(_BOX, ha, pa, ma, n)  # deepest point of a
  # edge-edge: closest points of a's supporting edge and b's supporting edge
  i = jnp.clip((k - 6) // 3, 0, 2)
  j = jnp.clip((k - 6) % 3, 0, 2)
  ea_dir = ma[:, i] * ha[i]
  eb_dir = mb[:, j] * hb[j]
  # supporting edges: through the support vertex, along the edge direction
  sgn_a = _sg(jnp.where((ma.T @ n)[i] >= 0, 1.0, -1.0).astype(dt))
  sgn_b = _sg(jnp.where((mb.T @ -n)[j] >= 0, 1.0, -1.0).astype(dt))
  ea0 = va - sgn_a * ea_dir - ea_dir  # edge centre minus half the edge
  eb0 = vb - sgn_b * eb_dir - eb_dir
  _, t = cf.closest_segment_params(ea0, 2.0 * ea_dir, eb0, 2.0 * eb_dir)
  pb_edge = eb0 + t * 2.0 * eb_dir
  pb_pen = jnp.where(k < 3, vb, jnp.where(k < 6, va + sep * n, pb_edge))
  pen = GeomDistance(sep, pb_pen - sep * n, pb_pen, n)
  sepd = _separated(ha, pa, ma, hb, pb, mb)
  is_sep = sep > 0
  return jax.tree.map(lambda x, y: jnp.where(is_sep, x, y), sepd, pen)


KERNELS = {(_BOX, _BOX): box_box}
