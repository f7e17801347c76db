"""Exact signed distance between a capsule and a solid cylinder.

Replaces the general convex solver (``convex``) for this pair: the same
separating-axis value, found from the pair's structure instead of a generic
search (about 3x cheaper to run and compile).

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
``n = +-z`` (cap faces).

When the axis segment is outside the cylinder, the value is the segment's
distance minus ``r``, exact. When it enters, the origin is inside
``D = Y - S`` and the depth is the distance from the origin to the boundary of
``D`` (plus ``r``). The ball of that radius about the origin lies in ``D`` and
touches its boundary at the nearest point, so that point is not on an edge of
``D`` (a convex edge holds no ball touching it there): it is on a cap face
(``n = +-z``), on the cylinder's side (``n_z = 0``) or on a face swept along the
segment (``n.u = 0``). The maximum of ``g`` is therefore

* the maximum of ``g`` on one of the two kink circles (``convex.circle_search``),
* or ``+-z``; the circles' intersections ``+-(u x z)`` are added as well.

(Where ``g`` is smooth its stationary points have a single support point on
each side, an edge point of ``D``: maxima there occur only for separated
pairs, which the bisection decides.)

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

# refined local maxima per kink circle: a near-centred capsule gives two maxima of
# nearly equal height on n.u = 0, and refining only the best sample's bracket
# missed in 48 of 4,000 such poses (up to 1.7 mm; benchmarks/RESULTS.md)
CIRCLE_PEAKS = 4


def capsule_cylinder(sa: Array, pa: Array, ma: Array, sb: Array, pb: Array,
                     mb: Array, da=None, db=None) -> GeomDistance:
  """Signed distance of a capsule (a: radius, half-length) and a cylinder (b: radius, half-height)."""
  del da, db
  dt = pa.dtype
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
  # axis inside: the separating directions where g can peak (module docstring)
  circles = jax.vmap(lambda k: convex.circle_search(gfun, k, peaks=CIRCLE_PEAKS))(
      jnp.stack([u, z]))
  uz = normalize(jnp.cross(u, z), mb_[:, 0])  # u || z: any direction normal to both
  points = jnp.stack([z, -z, uz, -uz, normalize(pb_ - pa_, z), sep_n])
  cands = jnp.concatenate([circles, points])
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
