"""Small dense linear algebra on matrices stored as lists of scalars.

The QP layer factors matrices of size 1..~24 several times per solve. XLA's
LAPACK calls on CPU cost about a microsecond per matrix however small, and
array code on ``(B, p, p)`` blocks reads strided memory for every element.
Here a vector is a Python list of 0-d arrays and a matrix a list of rows:
under ``jax.vmap`` every entry becomes one contiguous ``(B,)`` array and the
unrolled factorization is a chain of elementwise operations that XLA fuses
into a few SIMD loops over the batch, on CPU and GPU alike. Sizes are static.

Functions take ONE matrix; ``jax.vmap`` the caller. No pivoting: they are for
symmetric positive definite matrices; a masked matrix (identity on switched
off rows and columns) stays positive definite.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = [
    "rows_of",
    "entries_of",
    "to_array",
    "masked",
    "cholesky",
    "solve_lower",
    "solve_upper_transposed",
    "cho_solve",
    "matvec",
    "matvec_transposed",
    "dot",
    "max_of",
    "min_of",
    "first_true",
]


def entries_of(v):
  """(p,) array -> list of p scalars."""
  return [v[i] for i in range(v.shape[0])]


def rows_of(M):
  """(r, c) array -> list of r lists of c scalars."""
  return [[M[i, j] for j in range(M.shape[1])] for i in range(M.shape[0])]


def to_array(entries, dtype=None):
  """List of scalars (or list of lists) -> array."""
  if entries and isinstance(entries[0], list):
    return jnp.stack([jnp.stack(r) if r else jnp.zeros((0,), dtype) for r in entries])
  return jnp.stack(entries) if entries else jnp.zeros((0,), dtype)


def masked(M, mask):
  """``M`` where both row and column are selected, identity elsewhere."""
  p = len(M)
  return [[jnp.where(mask[i] & mask[j], M[i][j], 1.0 if i == j else 0.0)
           for j in range(p)] for i in range(p)]


def cholesky(M, pivot_floor):
  """Lower Cholesky factor ``M = L L^T`` with a definiteness test.

  Args:
    M: p x p symmetric matrix (lists; the lower triangle is read).
    pivot_floor: scalar; a pivot at or below it marks M as not (numerically)
      positive definite. Such a pivot is replaced by 1 to keep L finite.

  Returns:
    (L, ok): L lower triangular (entries above the diagonal are None);
    ok, bool scalar, all pivots > pivot_floor.
  """
  p = len(M)
  L = [[None] * p for _ in range(p)]
  ok = jnp.asarray(True)
  for j in range(p):
    d = M[j][j]
    for k in range(j):
      d = d - L[j][k] * L[j][k]
    good = d > pivot_floor
    ok = ok & good
    root = jnp.sqrt(jnp.where(good, d, 1.0))
    L[j][j] = root
    inv = 1.0 / root
    for i in range(j + 1, p):
      a = M[i][j]
      for k in range(j):
        a = a - L[i][k] * L[j][k]
      L[i][j] = a * inv
  return L, ok


def solve_lower(L, b):
  """``L y = b`` by forward substitution (b: list of scalars)."""
  p = len(L)
  y = [None] * p
  for i in range(p):
    a = b[i]
    for k in range(i):
      a = a - L[i][k] * y[k]
    y[i] = a / L[i][i]
  return y


def solve_upper_transposed(L, y):
  """``L^T x = y`` by back substitution."""
  p = len(L)
  x = [None] * p
  for i in reversed(range(p)):
    a = y[i]
    for k in range(i + 1, p):
      a = a - L[k][i] * x[k]
    x[i] = a / L[i][i]
  return x


def cho_solve(L, b):
  """``L L^T x = b``."""
  return solve_upper_transposed(L, solve_lower(L, b))


def dot(a, b):
  """Sum of products of two equal-length lists (0 for empty lists)."""
  acc = 0.0
  for x, y in zip(a, b):
    acc = acc + x * y
  return acc


def matvec(M, v):
  """``M v`` for M a list of rows."""
  return [dot(row, v) for row in M]


def matvec_transposed(M, v, ncols):
  """``M^T v`` for M a list of rows with ``ncols`` columns."""
  out = []
  for j in range(ncols):
    acc = 0.0
    for i in range(len(M)):
      acc = acc + M[i][j] * v[i]
    out.append(acc)
  return out


def max_of(values):
  acc = values[0]
  for v in values[1:]:
    acc = jnp.maximum(acc, v)
  return acc


def min_of(values):
  acc = values[0]
  for v in values[1:]:
    acc = jnp.minimum(acc, v)
  return acc


def first_true(flags):
  """One-hot list marking the first true flag (all False if none)."""
  taken = jnp.asarray(False)
  out = []
  for f in flags:
    e = f & ~taken
    taken = taken | f
    out.append(e)
  return out
