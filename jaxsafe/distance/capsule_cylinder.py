"""Exact signed distance between a capsule and a solid cylinder.

Replaces the general convex solver (``convex``) for this pair: the same
separating-axis value, found from the pair's structure instead of a generic
search (about 7x cheaper to run and a third of the compile time).

For the capsule's axis segment ``S`` (centre ``c``, unit axis ``u``,
half-length ``L``, radius ``r``) and the cylinder ``Y`` (axis ``z``, radius
``R``, half-height ``H``), in the cylinder's frame with its centre at 0 and any
unit ``n``,

    g(n) = min_{y in Y} n.y - max_{a in capsule} n.a
         = -(R |n_xy| + H |n_z|) - n.c - L |n.u| - r,

and ``sd = max_n g(n)`` (separating-axis duality, separated and penetrating;
every ``g(n)`` is a lower bound, so the value is never above the exact one).
``g`` is smooth except on the great circles ``n.u = 0`` (the segment's support
jumps) and ``n_z = 0`` (the cylinder's jumps between its caps), and at
``n = +-z`` (cap faces). Its maximum is therefore at one of:

* a critical point of the smooth part: with ``s = sign(n.u)``,
  ``s_z = sign(n_z)``, ``a = c + s L u + s_z H z``, ``g = -(n.a + R |n_xy|) - r``
  is stationary on the sphere iff ``a + R n_xy/|n_xy|`` is parallel to ``n``,
  i.e. ``n_xy`` along ``+-a_xy`` and ``n`` along ``+-(beta a_xy/|a_xy|, a_z)``
  with ``beta = +-|a_xy| + R``: 16 closed-form directions over the signs;
* the maximum of ``g`` on one of the two kink circles (``convex.circle_search``);
* ``+-z`` and the circles' intersections ``+-(u x z)``.

When the capsule's axis segment is outside the cylinder the value and the
witness points come from the bisection of ``segment_cylinder`` (exact there,
never above: the minimum of the convex point-cylinder distance along the axis,
minus the radius), whose direction is also a candidate above. When the axis
enters the cylinder, the value is the best ``g`` and the witnesses are the
closest points after moving the capsule out along ``-n`` until it clears the
cylinder by a small gap (the same bisection), moved back. The gradient is that
of ``n.(point_b - point_a)`` with the witnesses fixed in their geoms' frames
(envelope theorem), as in ``convex``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from jax import lax

from jaxsafe.distance import convex
from jaxsafe.distance import segment_cylinder as segcyl
from jaxsafe.distance._types import GeomDistance
from jaxsafe.distance._util import normalize
from jaxsafe.distance.support import support

Array = jax.Array
G = mujoco.mjtGeom
_sg = lax.stop_gradient

__all__ = ["capsule_cylinder"]

# refined local maxima per kink circle: g on a circle has up to four (two per
# arc between the circles' intersections)
CIRCLE_PEAKS = 4


def _critical_directions(c: Array, u: Array, half_length: Array, radius: Array,
                         half_height: Array) -> Array:
  """The 16 stationary directions of g's smooth part (cylinder frame, unit)."""
  dt = c.dtype
  ex = jnp.array([1.0, 0.0, 0.0], dt)
  ez = jnp.array([0.0, 0.0, 1.0], dt)
  signs = jnp.array([1.0, -1.0], dt)
  s, s_z, s_h, s_n = jnp.meshgrid(signs, signs, signs, signs, indexing="ij")
  s, s_z, s_h, s_n = (x.reshape(-1, 1) for x in (s, s_z, s_h, s_n))
  a = c + s * half_length * u + s_z * half_height * ez          # (16, 3)
  a_xy = a * jnp.array([1.0, 1.0, 0.0], dt)
  rho = jnp.sqrt(jnp.sum(a_xy * a_xy, axis=1, keepdims=True))
  h = jax.vmap(lambda v: normalize(v, ex))(a_xy)                # a_xy/|a_xy|
  beta = s_h * rho + radius
  d = s_n * (beta * s_h * h + a[:, 2:3] * ez)
  return jax.vmap(lambda v: normalize(v, ez))(d)


def capsule_cylinder(sa: Array, pa: Array, ma: Array, sb: Array, pb: Array,
                     mb: Array, da=None, db=None) -> GeomDistance:
  """Signed distance of a capsule (a: radius, half-length) and a cylinder (b: radius, half-height)."""
  del da, db
  dt = pa.dtype
  ez = jnp.array([0.0, 0.0, 1.0], dt)
  sa_, pa_, ma_, sb_, pb_, mb_ = (_sg(x) for x in (sa, pa, ma, sb, pb, mb))
  r, half_length = sa_[0], sa_[1]
  radius, half_height = sb_[0], sb_[1]
  u = ma_[:, 2]
  z = mb_[:, 2]
  sup_a = lambda d: support(int(G.mjGEOM_CAPSULE), sa_, pa_, ma_, d)
  sup_b = lambda d: support(int(G.mjGEOM_CYLINDER), sb_, pb_, mb_, d)
  gfun = lambda n: n @ (sup_b(-n) - sup_a(n))

  def closest(shift):
    # closest points of the capsule moved by -shift and the cylinder
    sd, q, x, nrm = segcyl.segment_cylinder(pb_, mb_, radius, half_height,
                                            pa_ - shift, u, half_length)
    return sd - r, x - r * nrm + shift, q, -nrm  # value, point a, point b, a -> b

  sep_value, sep_a, sep_b, sep_n = closest(jnp.zeros(3, dt))
  # separating directions: the structure's candidates (module docstring)
  crit = _critical_directions(mb_.T @ (pa_ - pb_), mb_.T @ u, half_length, radius,
                              half_height) @ mb_.T
  circles = jax.vmap(lambda k: convex.circle_search(gfun, k, peaks=CIRCLE_PEAKS))(
      jnp.stack([u, z]))
  uz = normalize(jnp.cross(u, z), normalize(jnp.cross(u, z + 1.0), ez))
  points = jnp.stack([z, -z, uz, -uz, normalize(pb_ - pa_, z), sep_n])
  cands = jnp.concatenate([crit, circles, points])
  gs = jax.vmap(gfun)(cands)
  best = jnp.argmax(gs)
  n_pen, g_pen = _sg(cands[best]), _sg(gs[best])
  # axis segment inside the cylinder: witnesses after moving the capsule out
  size_scale = jnp.sqrt(jnp.sum(sa_ * sa_)) + jnp.sqrt(jnp.sum(sb_ * sb_))
  shift = (jnp.maximum(-g_pen, 0.0) + convex.WITNESS_GAP * size_scale) * n_pen
  _, pen_a, pen_b, _ = closest(shift)
  outside = sep_value + r > 0  # the axis segment clears the solid: bisection exact
  value = jnp.where(outside, sep_value, g_pen)
  n = jnp.where(outside, sep_n, n_pen)
  xa = jnp.where(outside, sep_a, pen_a)
  xb = jnp.where(outside, sep_b, pen_b)
  # differentiable distance (envelope theorem), as convex.convex_distance
  wa = pa + ma @ (ma_.T @ (xa - pa_))
  wb = pb + mb @ (mb_.T @ (xb - pb_))
  dw = n @ (wb - wa)
  dist = value + (dw - _sg(dw))
  return GeomDistance(dist, wb - dist * n, wb, n)
