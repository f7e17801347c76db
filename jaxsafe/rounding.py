"""Rounding bounds: every margin that keeps float results conservative, in one place.

jaxsafe's verdicts are computed in floating point, float32 included. Where a
result could come out on the optimistic side of a limit by a rounding error,
it is moved to the safe side by one of the bounds below. Each is a bound on
the rounding error of the computation it guards (a few ulps of the magnitudes
involved), negligible in float64 (~1e-15 relative) and ~1e-6 relative in
float32. Callers name the guarded quantity; no margin is written anywhere else.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsafe.distance._util import small_sum

__all__ = [
    "sum_rounding_bound",
    "distance_rounding_bound",
    "floor_with_rounding",
    "rounding_residue_to_zero",
    "rounding_safe_limits",
    "checked_position_limits",
    "interval_rounding_bound",
]


def sum_rounding_bound(dtype, *magnitudes):
  """Bound on the rounding error of a sum of terms of the given magnitudes.

  ``8 eps (|m_1| + |m_2| + ...)``: used where a position is compared with a
  limit after a few float operations (sweep labels, ASB joint limits).
  """
  eps = jnp.finfo(dtype).eps
  total = sum(jnp.abs(m) for m in magnitudes)
  return 8 * eps * total


def distance_rounding_bound(size_a, pos_a, size_b, pos_b, a_is_plane: bool = False,
                            b_is_plane: bool = False):
  """Bound on the floating-point error of a geom-pair distance kernel [m].

  ``64 eps (1 + |pos_a| + |pos_b| + |size_a| + |size_b|)`` (plane sizes
  excluded: they are only drawing sizes). Subtracted from every returned
  distance so that a float32 distance never exceeds the exact one.
  """
  dt = pos_a.dtype

  def nrm(x):
    return jnp.sqrt(small_sum(jnp.reshape(x * x, (-1,))))

  scale = 1.0 + nrm(pos_a) + nrm(pos_b)
  if not a_is_plane:
    scale = scale + nrm(size_a)
  if not b_is_plane:
    scale = scale + nrm(size_b)
  return 64.0 * jnp.finfo(dt).eps * jax.lax.stop_gradient(scale)


def floor_with_rounding(x):
  """floor(x), with values within rounding of the next integer rounded up.

  jit and eager may round ``|qdot| / (a dt)`` differently by an ulp; this keeps
  the stop step counts (32) they produce identical.
  """
  eps = jnp.finfo(jnp.result_type(x)).eps
  return jnp.floor(x * (1 + 8 * eps))


def rounding_residue_to_zero(value, scale):
  """``value`` where it exceeds the rounding residue ``8 eps scale``, else 0.

  A speed left after k decelerating steps, ``|qdot| - k a dt``, is exactly 0 in
  exact arithmetic when the stop ends on a step; rounding leaves ~1 ulp.
  """
  eps = jnp.finfo(jnp.result_type(value)).eps
  return jnp.where(value > 8 * eps * scale, value, 0.0)


def rounding_safe_limits(limits, dt):
  """Controller limits nudged inward so that rounding cannot make F_P' optimistic.

  Positions are shrunk by ``8 eps max(|q_min|, |q_max|)`` and velocities by 8
  ulps; F_P' (26)-(29) is built for a deceleration reduced by
  ``16 eps (v_max / (a dt) + 1)`` so that Proposition 4 holds with a slack of
  ~16 ulps of ``v_max`` instead of exactly, which keeps F_P' ∩ F_A non-empty in
  float32. In float64 the changes are ~1e-12 relative.

  Returns:
    (q_min, q_max, v_min, v_max, a_min, a_max), each (n,).
  """
  eps = jnp.finfo(limits.dtype).eps
  q_min, q_max = limits.controller_position_limits()
  q_tol = 8 * eps * jnp.maximum(jnp.abs(limits.q_min), jnp.abs(limits.q_max))
  v_max, v_min = limits.v_max * (1 - 8 * eps), limits.v_min * (1 - 8 * eps)
  speed = jnp.maximum(limits.v_max, -limits.v_min)
  a_min = limits.a_min * (1 - 16 * eps * (speed / (-limits.a_min * dt) + 1))
  a_max = limits.a_max * (1 - 16 * eps * (speed / (limits.a_max * dt) + 1))
  return q_min + q_tol, q_max - q_tol, v_min, v_max, a_min, a_max


def checked_position_limits(limits):
  """Controller position limits (10)-(11) nudged inward for the ASB's joint check.

  The stop position is a sum of float terms; in float32 it can land an ulp
  inside a limit it truly crosses. The margin (a few ulps of the position
  range, ~1e-6 rad in float32, ~1e-15 in float64) keeps verdicts conservative.
  """
  lo, hi = limits.controller_position_limits()
  margin = sum_rounding_bound(limits.dtype, limits.q_min, limits.q_max,
                              limits.q_max - limits.q_min)
  return lo + margin, hi - margin


def interval_rounding_bound(dtype, magnitude):
  """Bound on the rounding error of one interval operation of result ``magnitude``.

  ``4 eps |magnitude|``: one rounded add, multiply or 3-term dot (gamma_3 < 4 eps)
  or a libm sin / cos (a few ulps; a constant cast from float64 is one rounding).
  The interval arithmetic of ``jaxsafe.dynamics.interval`` adds it to the radius
  of every result, so a float32 torque enclosure still holds the exact torque.
  """
  return 4 * jnp.finfo(dtype).eps * jnp.abs(magnitude)
