"""Small dense linear algebra for one matrix, as column operations.

The QP layer factors matrices of size 1..~70 a few times per solve. XLA's
LAPACK calls on CPU cost about a microsecond per matrix however small, so a
batch of thousands of tiny factorizations would be all call overhead. Written
as ``p`` column operations, the same code vectorizes across the batch under
``jax.vmap`` on CPU and GPU. Up to :data:`UNROLL_MAX` the operations are
unrolled (fastest for the control law's sizes); above, each function is one
``fori_loop`` over the columns, so that the compile time does not grow with
the size (an unrolled Cholesky of 40 columns is 800 operations).

Functions take ONE matrix; ``jax.vmap`` the caller. No pivoting: they are for
symmetric positive definite matrices. A masked matrix (identity on the rows
and columns switched off) stays positive definite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

UNROLL_MAX = 8

__all__ = ["UNROLL_MAX", "masked_matrix", "spd_inverse", "cholesky", "solve_lower", "solve_upper_transposed", "cho_solve"]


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


def cholesky(M, pivot_floor):
  """Lower Cholesky factor ``M = L L^T`` with a definiteness test.

  Args:
    M: (p, p) symmetric matrix.
    pivot_floor: scalar; a pivot ``M_jj - sum_k L_jk^2`` at or below it marks
      M as not (numerically) positive definite; it is replaced by 1 so that L
      stays finite.

  Returns:
    (L, ok): L (p, p) lower triangular; ok, bool, all pivots > pivot_floor.
  """
  p = M.shape[-1]
  rows = jnp.arange(p)
  if p > UNROLL_MAX:
    def column(j, carry):
      L, ok = carry
      acc = M[:, j] - L @ L[j, :]          # columns >= j of L are still zero
      d = acc[j]
      good = d > pivot_floor
      root = jnp.sqrt(jnp.where(good, d, jnp.ones_like(d)))
      col = jnp.where(rows > j, acc / root, jnp.where(rows == j, root, 0)).astype(M.dtype)
      return L.at[:, j].set(col), ok & good
    return jax.lax.fori_loop(0, p, column, (jnp.zeros_like(M), jnp.asarray(True)))
  cols = []
  ok = jnp.asarray(True)
  for j in range(p):
    acc = M[:, j]
    for k in range(j):
      acc = acc - cols[k] * cols[k][j]
    d = acc[j]
    good = d > pivot_floor
    ok = ok & good
    root = jnp.sqrt(jnp.where(good, d, jnp.ones_like(d)))
    col = jnp.where(rows > j, acc / root, jnp.where(rows == j, root, 0)).astype(M.dtype)
    cols.append(col)
  return jnp.stack(cols, axis=1), ok


def solve_lower(L, b):
  """Solves ``L y = b`` by forward substitution; b is (p,) or (p, k)."""
  p = L.shape[-1]
  if p > UNROLL_MAX:
    def row(i, y):
      return y.at[i].set((b[i] - L[i, :] @ y) / L[i, i])   # rows >= i of y are zero
    return jax.lax.fori_loop(0, p, row, jnp.zeros_like(b))
  ys = []
  for i in range(p):
    acc = b[i]
    for k in range(i):
      acc = acc - L[i, k] * ys[k]
    ys.append(acc / L[i, i])
  return jnp.stack(ys, axis=0)


def solve_upper_transposed(L, y):
  """Solves ``L^T x = y`` by back substitution; y is (p,) or (p, k)."""
  p = L.shape[-1]
  if p > UNROLL_MAX:
    def row(t, x):
      i = p - 1 - t
      return x.at[i].set((y[i] - L[:, i] @ x) / L[i, i])   # rows <= i of x are zero
    return jax.lax.fori_loop(0, p, row, jnp.zeros_like(y))
  xs = [None] * p
  for i in reversed(range(p)):
    acc = y[i]
    for k in range(i + 1, p):
      acc = acc - L[k, i] * xs[k]
    xs[i] = acc / L[i, i]
  return jnp.stack(xs, axis=0)


def cho_solve(L, b):
  """Solves ``L L^T x = b``; b is (p,) or (p, k)."""
  return solve_upper_transposed(L, solve_lower(L, b))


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

  carry = (M, jnp.asarray(True))
  if p > UNROLL_MAX:
    return jax.lax.fori_loop(0, p, pivot_step, carry)
  for k in range(p):
    carry = pivot_step(k, carry)
  return carry
