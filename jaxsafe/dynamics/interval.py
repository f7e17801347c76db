"""Midpoint-radius interval arithmetic on arrays, rounding included.

An :class:`Interval` ``(m, r)`` stands for every value in ``[m - r, m + r]``
(elementwise). Every operation returns an enclosure of the exact result for
all inputs in the operands' intervals: the radius grows by the first-order
terms ``|a_m| b_r + a_r |b_m|``, the second-order term ``a_r b_r``, and the
rounding bound of ``jaxsafe.rounding.interval_rounding_bound`` (so float32
enclosures hold too). Used by ``jaxsafe.dynamics.rne`` to bound joint torques
over a box of states.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.rounding import interval_rounding_bound

__all__ = ["Interval", "point", "constant", "box", "add", "sub", "neg", "mul", "scale",
           "cross", "matvec", "matmul", "transpose", "dot", "sin", "cos", "lower", "upper",
           "contains"]


class Interval(NamedTuple):
  """Midpoints ``m`` and radii ``r >= 0`` of the same shape."""

  m: jax.Array
  r: jax.Array


def _round(m, r):
  """The result's radius plus its rounding (of the midpoint and of the radius)."""
  return Interval(m, r + interval_rounding_bound(m.dtype, jnp.abs(m) + r))


def point(x) -> Interval:
  """A value known exactly (radius 0)."""
  x = jnp.asarray(x)
  return Interval(x, jnp.zeros_like(x))


def constant(x, dtype) -> Interval:
  """A float64 model constant cast to ``dtype``, with the cast's rounding as radius."""
  x = jnp.asarray(x, dtype)
  return Interval(x, interval_rounding_bound(dtype, x))


def box(lo, hi) -> Interval:
  """``[lo, hi]`` (elementwise, lo <= hi); the halving rounds outward."""
  m = 0.5 * (lo + hi)
  r = jnp.maximum(hi - m, m - lo)
  return _round(m, r)


def lower(a: Interval):
  return a.m - a.r


def upper(a: Interval):
  return a.m + a.r


def contains(a: Interval, x):
  """Elementwise: x lies in a (tests)."""
  return (lower(a) <= x) & (x <= upper(a))


def add(a: Interval, b: Interval) -> Interval:
  return _round(a.m + b.m, a.r + b.r)


def sub(a: Interval, b: Interval) -> Interval:
  return _round(a.m - b.m, a.r + b.r)


def neg(a: Interval) -> Interval:
  return Interval(-a.m, a.r)


def mul(a: Interval, b: Interval) -> Interval:
  """Elementwise product (broadcasting)."""
  return _round(a.m * b.m, jnp.abs(a.m) * b.r + a.r * jnp.abs(b.m) + a.r * b.r)


def scale(c, a: Interval) -> Interval:
  """``c * a`` for an exact array ``c`` (broadcasting)."""
  c = jnp.asarray(c, a.m.dtype)
  return _round(c * a.m, jnp.abs(c) * a.r)


def _cross_abs(x, y):
  """Per component, the sum of the absolute products of ``x cross y``."""
  return jnp.stack([x[..., 1] * y[..., 2] + x[..., 2] * y[..., 1],
                    x[..., 2] * y[..., 0] + x[..., 0] * y[..., 2],
                    x[..., 0] * y[..., 1] + x[..., 1] * y[..., 0]], axis=-1)


def cross(a: Interval, b: Interval) -> Interval:
  """Cross product of 3-vectors (last axis)."""
  m = jnp.cross(a.m, b.m)
  am, bm = jnp.abs(a.m), jnp.abs(b.m)
  r = _cross_abs(am, b.r) + _cross_abs(a.r, bm) + _cross_abs(a.r, b.r)
  # each component is a 2-term sum of products: the bound on its magnitudes
  return _round(m, r + interval_rounding_bound(m.dtype, _cross_abs(am, bm)))


def matvec(A: Interval, x: Interval) -> Interval:
  """``A @ x`` for (3, 3) and (3,)."""
  Am, xm = jnp.abs(A.m), jnp.abs(x.m)
  m = A.m @ x.m
  r = Am @ x.r + A.r @ xm + A.r @ x.r
  return _round(m, r + interval_rounding_bound(m.dtype, Am @ xm))


def matmul(A: Interval, B: Interval) -> Interval:
  """``A @ B`` for (3, 3) matrices."""
  Am, Bm = jnp.abs(A.m), jnp.abs(B.m)
  m = A.m @ B.m
  r = Am @ B.r + A.r @ Bm + A.r @ B.r
  return _round(m, r + interval_rounding_bound(m.dtype, Am @ Bm))


def transpose(A: Interval) -> Interval:
  return Interval(A.m.T, A.r.T)


def dot(a: Interval, b: Interval) -> Interval:
  """Dot product of 3-vectors (last axis)."""
  am, bm = jnp.abs(a.m), jnp.abs(b.m)
  m = jnp.sum(a.m * b.m, axis=-1)
  r = jnp.sum(am * b.r + a.r * bm + a.r * b.r, axis=-1)
  return _round(m, r + interval_rounding_bound(m.dtype, jnp.sum(am * bm, axis=-1)))


def sin(a: Interval) -> Interval:
  """sin over the interval: ``|sin(m + d) - sin m| <= |cos m| |d| + d^2 / 2`` (Taylor)."""
  m = jnp.sin(a.m)
  r = jnp.abs(jnp.cos(a.m)) * a.r + 0.5 * a.r * a.r
  # libm's error is absolute (a few ulps of 1), not relative to a small sine
  return _round(m, r + interval_rounding_bound(m.dtype, 1.0))


def cos(a: Interval) -> Interval:
  """cos over the interval: ``|cos(m + d) - cos m| <= |sin m| |d| + d^2 / 2`` (Taylor)."""
  m = jnp.cos(a.m)
  r = jnp.abs(jnp.sin(a.m)) * a.r + 0.5 * a.r * a.r
  return _round(m, r + interval_rounding_bound(m.dtype, 1.0))
