"""Small dense linear algebra for one matrix, as column operations.

The QP layer factors matrices of size 1..~70 a few times per solve. XLA's
LAPACK calls on CPU cost about a microsecond per matrix however small, so a
batch of thousands of tiny factorizations would be all call overhead. Written
as ``p`` column operations, the same code vectorizes across the batch under
``jax.vmap`` on CPU and GPU. Each function is one ``fori_loop`` over the
columns at every size, so that the compile time does not grow with the size
(unrolled, a Cholesky of 7 columns is 28 column operations, of 40 columns
800, and the layer factors several times per solve).

Functions take ONE matrix; ``jax.vmap`` the caller. No pivoting: they are for
symmetric positive definite matrices. A masked matrix (identity on the rows
and columns switched off) stays positive definite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["masked_matrix", "spd_inverse"]


def masked_matrix(M, mask):
  """``M`` where both row and column are selected, identity elsewhere.

  Args:
    M: (p, p) symmetric matrix.
    mask: (p,) bool.

  Returns:
    (p, p) ``diag(mask) M diag(mask) + diag(1 - mask)``.
  """
  both = mask[:, None] & mask[None, :]
  eye = jnp.eye(M.shape[-1], dtype=bool)
  return jnp.where(both, M, jnp.where(eye, 1, 0).astype(M.dtype))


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

  return jax.lax.fori_loop(0, p, pivot_step, (M, jnp.asarray(True)))
