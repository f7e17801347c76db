"""Small numerically safe vector helpers shared by the distance kernels.

All helpers are single-example, branch-free (``jnp.where`` only) and keep
gradients finite in the branch that is not selected (the "double where" trick).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def tiny(dtype) -> float:
  """A squared-length threshold below which a vector is treated as zero."""
  return float(jnp.finfo(dtype).tiny) * 1e4


def safe_norm(v: Array) -> Array:
  """Euclidean norm with a finite gradient at ``v == 0`` (gradient 0 there)."""
  sq = jnp.sum(v * v, axis=-1)
  ok = sq > tiny(v.dtype)
  return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def normalize(v: Array, fallback: Array, eps: float | None = None) -> Array:
  """Unit vector along ``v``; ``fallback`` (assumed unit) where ``|v|`` is ~0.

  Args:
    v: (3,) vector.
    fallback: (3,) unit vector used when ``|v| <= eps``.
    eps: length threshold; default sqrt of the dtype's tiny.
  """
  n = safe_norm(v)
  thr = jnp.sqrt(tiny(v.dtype)) if eps is None else eps
  ok = n > thr
  return jnp.where(ok, v / jnp.where(ok, n, 1.0), fallback)


def any_perpendicular(u: Array) -> Array:
  """A unit vector perpendicular to ``u`` (any ``u``, also zero)."""
  ax = jnp.abs(u)
  # cross with the coordinate axis least aligned with u
  e = jnp.where(
      (ax[0] <= ax[1]) & (ax[0] <= ax[2]),
      jnp.array([1.0, 0.0, 0.0], u.dtype),
      jnp.where(ax[1] <= ax[2], jnp.array([0.0, 1.0, 0.0], u.dtype),
                jnp.array([0.0, 0.0, 1.0], u.dtype)))
  return normalize(jnp.cross(u, e), jnp.array([1.0, 0.0, 0.0], u.dtype))


def mat_vec(a: Array, v: Array) -> Array:
  """``a @ v`` for (..., m, k) and (..., k) (broadcast), as a product-sum.

  XLA CPU compiles each small dot (vmapped: a batched dot) to a kernel of its
  own; the product-sum fuses with its neighbours and compiles faster (the
  robot FK of the cutter head 0.71 -> 0.31 s; summing the three terms by hand
  is slower still: 0.88 s). The same values up to rounding.
  """
  return jnp.sum(a * v[..., None, :], axis=-1)


def mat_t_vec(a: Array, v: Array) -> Array:
  """``a.T @ v`` for (..., m, k) and (..., m) (as :func:`mat_vec`)."""
  return jnp.sum(a * v[..., :, None], axis=-2)


def mat_mat(a: Array, b: Array) -> Array:
  """``a @ b`` for (..., m, k) and (..., k, l) (as :func:`mat_vec`)."""
  return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def safe_div(a: Array, b: Array, default: float = 0.0,
             thr: float | Array | None = None) -> Array:
  """``a / b`` where ``|b| > thr``; ``default`` elsewhere (finite gradients)."""
  t = tiny(jnp.result_type(a, b)) if thr is None else thr
  ok = jnp.abs(b) > t
  return jnp.where(ok, a / jnp.where(ok, b, 1.0), default)
