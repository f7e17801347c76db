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


def small_sum(x: Array, axis: int = -1) -> Array:
  """``jnp.sum(x, axis)``, written out term by term when that axis is short (<= 4).

  Vmapped, a reduction over a minor axis of 3 is a reduce of its own that XLA
  CPU runs several times slower than the same adds written out (the capsule-box
  bisection at 512 x 35 pairs, float32: 6x); written out they fuse with their
  neighbours.
  """
  n = x.shape[axis]
  if n > 4 or n == 0:
    return jnp.sum(x, axis=axis)
  return _fold_add([jnp.take(x, i, axis=axis) for i in range(n)])


def dot(u: Array, v: Array) -> Array:
  """``u . v`` over the last axis (3-vectors: written out, see :func:`small_sum`)."""
  return small_sum(u * v)


def small_argmin(values) -> Array:
  """Index (int32) of the smallest of a short sequence of scalars (the first on ties),
  written out (:func:`small_sum`)."""
  best, index = values[0], jnp.zeros((), jnp.int32)
  for i, v in enumerate(values[1:], start=1):
    better = v < best
    best, index = jnp.where(better, v, best), jnp.where(better, i, index)
  return index


def safe_norm(v: Array) -> Array:
  """Euclidean norm with a finite gradient at ``v == 0`` (gradient 0 there)."""
  sq = small_sum(v * v)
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


def mat_vec(a: Array, v: Array, written_out: bool = False) -> Array:
  """``a @ v`` for (..., m, k) and (..., k) (broadcast), as a product-sum.

  XLA CPU compiles each small dot (vmapped: a batched dot) to a kernel of its
  own; the product-sum fuses with its neighbours and compiles faster (the
  robot FK of the cutter head 0.71 -> 0.31 s). ``written_out`` (k <= 4):
  ``sum_k a[..., :, k] v[..., k]`` instead, with no (m, k) product formed:
  for the distance kernels' frame changes, where a fused kernel would
  otherwise loop over that product and redo the lanes' scalar work (the
  search before it) for each of its 9 entries (seen in the certifier's
  profile: 2 ms of a 512-slot step). Not the default: the forward kinematics
  written out compiles ~3x slower. Same values up to rounding.
  """
  k = a.shape[-1]
  if not written_out or k > 4:
    return jnp.sum(a * v[..., None, :], axis=-1)
  return _fold_add([a[..., :, i] * v[..., i, None] for i in range(k)])


def mat_t_vec(a: Array, v: Array, written_out: bool = False) -> Array:
  """``a.T @ v`` for (..., m, k) and (..., m) (as :func:`mat_vec`)."""
  m = a.shape[-2]
  if not written_out or m > 4:
    return jnp.sum(a * v[..., :, None], axis=-2)
  return _fold_add([a[..., i, :] * v[..., i, None] for i in range(m)])


def mat_mat(a: Array, b: Array) -> Array:
  """``a @ b`` for (..., m, k) and (..., k, l) (as :func:`mat_vec`)."""
  return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def _fold_add(terms):
  out = terms[0]
  for t in terms[1:]:
    out = out + t
  return out


def safe_div(a: Array, b: Array, default: float = 0.0,
             thr: float | Array | None = None) -> Array:
  """``a / b`` where ``|b| > thr``; ``default`` elsewhere (finite gradients)."""
  t = tiny(jnp.result_type(a, b)) if thr is None else thr
  ok = jnp.abs(b) > t
  return jnp.where(ok, a / jnp.where(ok, b, 1.0), default)
