"""Small dense linear algebra for one matrix, as column operations.

The QP layer factors matrices of size 1..~70 a few times per solve. XLA's
LAPACK calls on CPU cost about a microsecond per matrix however small, so a
batch of thousands of tiny factorizations would be all call overhead. Written
as ``p`` column operations, the same code vectorizes across the batch under
``jax.vmap`` on CPU and GPU. Each function is one ``fori_loop`` over the
columns at every size, so that the compile time does not grow with the size
(unrolled, a Cholesky of 7 columns is 28 column operations, of 40 columns
800, and the layer factors several times per solve); on accelerators
a few columns per loop trip (``jaxsafe._loops``: a rolled loop there is a
host round trip per column).

Functions take ONE matrix; ``jax.vmap`` the caller. No pivoting: they are for
symmetric positive definite matrices. A masked matrix (identity on the rows
and columns switched off) stays positive definite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsafe._loops import fixed_loop

__all__ = ["masked_matrix", "spd_inverse", "psd_floor", "is_positive_semidefinite"]


def masked_matrix(M, mask):
  """``M`` where both row and column are selected, a scaled identity elsewhere.

  The identity is scaled to ``max(1, max_i |M_ii|)``: its pivots pass any
  relative pivot floor (``eps p max_i |M_ii|``), however large M's entries
  (a unit identity failed the floor once M's diagonal passed ~1/eps: rows
  scaled by 1e8 never solved).

  Args:
    M: (p, p) symmetric matrix.
    mask: (p,) bool.

  Returns:
    (p, p) ``diag(mask) M diag(mask) + s diag(1 - mask)``.
  """
  both = mask[:, None] & mask[None, :]
  eye = jnp.eye(M.shape[-1], dtype=bool)
  fill = jnp.maximum(1, jnp.max(jnp.abs(jnp.diagonal(M)), initial=0)).astype(M.dtype)
  return jnp.where(both, M, jnp.where(eye, fill, 0).astype(M.dtype))


def spd_inverse(M, pivot_floor):
  """Inverse of a symmetric matrix by Gauss-Jordan without pivoting.

  For a symmetric positive definite M the pivots are the Cholesky pivots
  (the successive Schur complements' diagonals), all positive, and no
  pivoting is needed; a pivot at or below ``pivot_floor`` marks M as not
  (numerically) positive definite and is replaced by 1 to keep the result
  finite. ``p`` rank-one updates of the whole matrix: cheaper under vmap than
  a Cholesky followed by triangular solves.

  Args:
    M: (p, p) symmetric matrix.
    pivot_floor: scalar threshold for the pivots.

  Returns:
    (Minv, ok): (p, p) inverse; ok, bool, all pivots > pivot_floor.
  """
  p = M.shape[-1]
  idx = jnp.arange(p)

  def pivot_step(k, carry):
    A, ok = carry
    piv = A[k, k]
    good = piv > pivot_floor
    piv = jnp.where(good, piv, jnp.ones_like(piv))
    ek = idx == k
    row = jnp.where(ek, 1, A[k, :]) / piv
    col = jnp.where(ek, -1, A[:, k])
    return jnp.where(ek[:, None] | ek[None, :], 0, A) - jnp.outer(col, row), ok & good

  return fixed_loop(p, pivot_step, (M, jnp.asarray(True)))


def psd_floor(M):
  """Rounding level of a symmetric (p, p) matrix's eigenvalues: ``100 p eps max_i |M_ii|``
  (a positive semidefinite matrix formed in floating point, e.g. ``J^T J``, may
  show eigenvalues this far below zero)."""
  p = M.shape[-1]
  return 100 * p * jnp.finfo(M.dtype).eps * jnp.max(jnp.abs(jnp.diagonal(M)), initial=0)


def is_positive_semidefinite(M):
  """Whether the symmetric matrix ``M`` is positive semidefinite within rounding.

  The pivots of ``M + 2 t I`` (``t = psd_floor(M)``) are all above ``t`` when
  ``lambda_min(M) >= 0`` (Cholesky pivots are at least the smallest
  eigenvalue), and some pivot is not when ``lambda_min(M) < -t``; between the
  two either answer may come. A zero matrix is semidefinite.
  """
  t = psd_floor(M)
  t = jnp.where(t > 0, t, jnp.finfo(M.dtype).tiny)
  _, ok = spd_inverse(M + 2 * t * jnp.eye(M.shape[-1], dtype=M.dtype), t)
  return ok
