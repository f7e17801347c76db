"""Fast conservative clearance between a segment (capsule core) and a solid cylinder or box.

The same bisection serves boxes (:func:`segment_box`, with the box's exact
signed distance ``|max(|p| - h, 0)|`` outside, ``max_i(|p_i| - h_i)`` inside);
everything below holds for it word for word.

The signed distance from a point ``p`` (cylinder frame: axis z, radius R,
half height h) to the solid cylinder is, with ``r = |p_xy|``, ``z = p_z``,

    outside:  sd(p) = sqrt(max(r - R, 0)^2 + max(|z| - h, 0)^2)
    inside:   sd(p) = -min(R - r, h - |z|) = max(r - R, |z| - h)

It is convex in ``p`` (signed distance of a convex set) and 1-Lipschitz. Along
a segment ``p(t) = c + t a`` (``|a| = 1``, ``t`` in ``[-L, L]``) the function
``f(t) = sd(p(t))`` is therefore convex and 1-Lipschitz in ``t``. Its minimum
is found by bisection on the sign of a subgradient ``g(t) = grad sd . a``
(convexity: ``g(t) > 0`` puts every minimiser at or left of ``t``, ``g < 0``
at or right of it), a fixed number of iterations (no data-dependent loop).
After ``k`` halvings the minimiser lies in a bracket of half-width
``w = L 2^-k``; at the bracket midpoint ``f(mid) - f_min <= w``
(1-Lipschitz), so ``f(mid) - w`` is never above ``f_min``.

Iterations: 48 in float64 (``w <= L * 3.6e-15``, far below 1e-9 m for any
geom under a kilometre) and 24 in float32 (``w <= L * 6e-8``, below the
float32 rounding margin ``64 eps scale >= 7.6e-6 m`` that is subtracted as
well; float32 coordinates carry ~1e-7 relative error anyway). In float32 a subgradient whose
true value is within rounding of 0 may get the wrong sign; then ``f`` at that
point is within ``|g| * 2L`` (a few eps * L) of its minimum, which the rounding
margin of ``jaxsafe.distance.geometry`` (64 eps * scale) covers.

Capsule-cylinder clearance = ``min f - w - capsule radius``:

* separated (``min f > 0``): this is the exact signed distance of the two
  convex sets (distance of a dilated segment = distance of the segment minus
  the radius), minus ``w``: exact to ~1e-14 m in float64, never above.
* touching / penetrating (``min f <= 0``): the segment reaches into the
  cylinder. ``min f - radius`` is then NOT the penetration depth: the true
  signed distance (minus the minimal separating translation) is at least as
  deep, so the value is an UPPER bound of the true signed distance, still
  negative. For safety verdicts this suffices: any value below a clearance
  ``e_c >= 0`` is a real violation, since the true distance is even lower.

Gradients follow the envelope theorem: the minimiser ``t*`` is a
``stop_gradient``, and the distance is the point-cylinder closed form at
``p(t*)`` (exact partial derivatives with respect to both poses).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jaxsafe._loops import fixed_loop
from jaxsafe.distance import closed_form as cf
from jaxsafe.distance._util import mat_t_vec

Array = jax.Array
_sg = lax.stop_gradient

__all__ = ["segment_cylinder", "segment_box", "bisection_steps"]


def bisection_steps(dtype) -> int:
  """Fixed bisection count: 48 in float64, 24 in float32 (module docstring)."""
  return 48 if jnp.dtype(dtype) == jnp.float64 else 24


def _slope(p: Array, a: Array, radius: Array, half_height: Array) -> Array:
  """A value with the sign of ``grad sd(p) . a`` for a subgradient of the cylinder's sd.

  ``sd`` is the point-cylinder signed distance of the module docstring (its
  closed form with witness points: ``closed_form.cylinder_point``).

  Division-free form of the directional subgradient (the bisection only needs
  its sign): outside with ``r > R`` the gradient is
  ``(max(r-R,0) p_xy / r + max(|z|-h,0) sign(z) e_z) / sd``, scaled here by
  ``r sd > 0``; outside above/below a cap with ``r <= R`` it is ``sign(z) e_z``;
  inside (and on the surface) the normal of the nearer face (``p_xy . a`` has
  the sign of the radial term; 0 on the axis, a valid subgradient there).
  """
  rho = jnp.sqrt(p[0] * p[0] + p[1] * p[1])
  er = rho - radius
  ez = jnp.abs(p[2]) - half_height
  s_rad = p[0] * a[0] + p[1] * a[1]
  s_ax = jnp.where(p[2] >= 0, a[2], -a[2])
  cr = jnp.maximum(er, 0.0)
  cz = jnp.maximum(ez, 0.0)
  out = jnp.where(cr > 0, cr * s_rad + cz * s_ax * rho, s_ax)
  inside = jnp.where(er >= ez, s_rad, s_ax)
  return jnp.where((er > 0) | (ez > 0), out, inside)


def segment_cylinder(pos: Array, mat: Array, radius: Array, half_height: Array,
                     center: Array, axis: Array, half_length: Array,
                     iterations: int | None = None):
  """Core result between a cylinder (a) and a segment (b), conservative.

  The segment is ``center + t axis``, ``t`` in ``[-half_length, half_length]``,
  with ``axis`` a unit vector (a capsule's ``mat[:, 2]``).

  Args:
    pos, mat: (3,), (3, 3) cylinder world pose.
    radius, half_height: cylinder size [m].
    center, axis, half_length: the segment [m].
    iterations: bisection steps (static); default :func:`bisection_steps`.

  Returns:
    ``(sd, point_cylinder, point_segment, normal)`` (core-result convention of
    ``closed_form``, normal from the cylinder to the segment): ``sd`` is the
    minimum over the segment of the point-cylinder signed distance minus the
    final bracket half-width -- the exact segment-cylinder distance (never
    above) when separated, an upper bound of the (negative) true signed
    distance when they intersect.
  """
  c_l = mat_t_vec(mat, center - pos, written_out=True)
  a_l = mat_t_vec(mat, axis, written_out=True)
  t, half_width = _bisect(lambda x: _slope(x, a_l, radius, half_height), c_l, a_l,
                          half_length, iterations)
  x = center + t * axis
  sd, q, x, n = cf.cylinder_point(pos, mat, radius, half_height, x)
  return sd - half_width, q, x, n


def _bisect(slope_fn, c_l, a_l, half_length, iterations):
  """Minimiser bracket of a convex 1-Lipschitz f(t) on [-L, L] from slope signs.

  Returns (t, w): the final bracket's midpoint and half-width (both
  ``stop_gradient``); ``f(t) - w <= min f``.
  """
  k = bisection_steps(c_l.dtype) if iterations is None else int(iterations)
  L = jnp.maximum(half_length, 0.0)

  def body(_, ab):
    lo, hi = ab
    mid = 0.5 * (lo + hi)
    slope = slope_fn(c_l + mid * a_l)
    # slope > 0: minimisers at or left of mid; slope <= 0: at or right of it
    return jnp.where(slope > 0, lo, mid), jnp.where(slope > 0, mid, hi)

  lo, hi = fixed_loop(k, body, (_sg(-L), _sg(L)))
  return _sg(0.5 * (lo + hi)), _sg(0.5 * (hi - lo))


def _box_slope(p: Array, a: Array, h: Array) -> Array:
  """A value with the sign of ``grad sd_box(p) . a`` (box ``[-h, h]``, local).

  ``sd_box(p) = |max(|p| - h, 0)|`` outside and ``max_i(|p_i| - h_i)`` inside
  (exact signed distance of a box, convex, 1-Lipschitz). Outside the gradient
  is ``max(|p| - h, 0) sign(p) / sd`` (scaled here by ``sd > 0``); inside and on
  the surface the normal of the nearest face (the first of the largest ``e``).

  Written per coordinate, as :func:`_slope`: vmapped, a sum, ``any`` or
  ``argmax`` over the 3 coordinates is a reduce kernel of its own on XLA CPU,
  run at every bisection step (the search 6x slower, measured at 512 x 35 pairs).
  """
  e = [jnp.abs(p[i]) - h[i] for i in range(3)]
  sa = [jnp.where(p[i] >= 0, a[i], -a[i]) for i in range(3)]
  out = (jnp.maximum(e[0], 0.0) * sa[0] + jnp.maximum(e[1], 0.0) * sa[1]
         + jnp.maximum(e[2], 0.0) * sa[2])
  inside = jnp.where((e[0] >= e[1]) & (e[0] >= e[2]), sa[0],
                     jnp.where(e[1] >= e[2], sa[1], sa[2]))
  return jnp.where((e[0] > 0) | (e[1] > 0) | (e[2] > 0), out, inside)


def segment_box(pos: Array, mat: Array, h: Array, center: Array, axis: Array,
                half_length: Array, iterations: int | None = None):
  """Core result between a box (a; half sizes h) and a segment (b), conservative.

  Same search and contract as :func:`segment_cylinder` with the box's signed
  distance: exact (never above) unless the segment enters the box, where it is
  an upper bound of the negative signed distance.
  """
  c_l = mat_t_vec(mat, center - pos, written_out=True)
  a_l = mat_t_vec(mat, axis, written_out=True)
  t, half_width = _bisect(lambda x: _box_slope(x, a_l, h), c_l, a_l, half_length,
                          iterations)
  x = center + t * axis
  sd, q, x, n = cf.box_point(pos, mat, h, x)
  return sd - half_width, q, x, n
