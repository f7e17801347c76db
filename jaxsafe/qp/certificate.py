"""Certified infeasibility: a Farkas dual ray, checked on the original data.

The rows ``row_lo <= G x <= h`` and the box ``lb <= x <= ub`` have no common
point if some signed row weights ``y`` (``y_k > 0`` only where ``h_k`` is
finite, ``< 0`` only where ``row_lo_k`` is) make the weighted row
``c = G^T y`` impossible over the box::

    min_{lb <= x <= ub} c^T x  >  sigma(y) = sum_k max(y_k h_k, y_k row_lo_k)

since every feasible x has ``c^T x = y^T G x <= sigma(y)``. The box enters
exactly (its minimum is a sum of corner terms), so a problem with no rows can
never be certified infeasible, and a box with ``lb <= ub`` never is.

The ray comes from the dual active-set iterations: when a violated row ``j``
depends on the working set A and no multiplier can shrink, the dual
direction ``y = s_j (e_j - H W e_j)`` (``W = C P^{-1} C^T``,
``H = (W_AA)^{-1}``) increases the dual objective without bound. Rounding in
``H`` can spoil the ray but not the check: a ray that fails it proves
nothing and the layer does not report INFEASIBLE.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["dual_ray", "certifies_infeasible"]


def dual_ray(inverse, H, blocking, blocking_side, G):
  """The dual ray ``s_j (e_j - H W e_j)`` of a dependent blocking row (one problem).

  Args:
    inverse: (n, n) ``P^{-1}`` of the problem the iterations ran on.
    H: (p, p) ``(W_AA)^{-1}``, zero off the working set.
    blocking: int32 row ``j`` of ``C = [I; G]`` (``-1``: none, the ray is 0).
    blocking_side: its side ``s_j`` (+1 upper).
    G: (m, n) rows.

  Returns:
    (m,) the ray's row weights (the box part is replaced by the exact box
    minimum in :func:`certifies_infeasible`).
  """
  n = inverse.shape[0]
  C = jnp.concatenate([jnp.eye(n, dtype=G.dtype), G], axis=0)        # (p, n)
  e = jnp.arange(C.shape[0]) == blocking
  c_j = jnp.sum(jnp.where(e[:, None], C, 0), axis=0)
  w_j = C @ (inverse @ c_j)
  y = blocking_side * (e.astype(G.dtype) - H @ w_j)
  return jnp.where(blocking >= 0, y[n:], 0)


def certifies_infeasible(y, lb, ub, G, h, row_lo, tol):
  """Whether row weights ``y`` prove ``{lb <= x <= ub, row_lo <= G x <= h}`` empty.

  Weights of the wrong sign for a row's finite sides are set to zero (any
  sign-valid ``y`` is a valid implication). Components of ``c = G^T y``
  where the box is unbounded must vanish: ``|c_i| <= tol (|G|^T |y|)_i``
  counts as zero (rounding of a ray whose exact ``c_i`` is 0). The gap
  ``min_box c^T x - sigma(y)`` must exceed the rounding of its own terms.

  Args:
    y: (m,) signed row weights (``> 0``: upper side ``h``).
    lb, ub: (n,) box, ``lb <= ub``, may be infinite.
    G: (m, n); h, row_lo: (m,) the rows' sides, may be infinite.
    tol: relative size of a component of ``c`` that counts as zero.

  Returns:
    bool scalar.
  """
  n = lb.shape[0]
  m = G.shape[0]
  if m == 0:
    return jnp.asarray(False)
  y = jnp.where(((y > 0) & jnp.isfinite(h)) | ((y < 0) & jnp.isfinite(row_lo)), y, 0)
  c = G.T @ y
  c_scale = jnp.abs(G).T @ jnp.abs(y)
  corner = jnp.where(c > 0, lb, ub)                   # minimizes c_i x_i over the box
  negligible = jnp.abs(c) <= tol * c_scale
  usable = jnp.isfinite(corner) | negligible
  term = jnp.where(jnp.isfinite(corner) & (c != 0), c * corner, 0)
  side = jnp.where(y > 0, h, jnp.where(y < 0, row_lo, 0))
  row_term = jnp.where(y != 0, y * side, 0)
  gap = jnp.sum(term) - jnp.sum(row_term)
  # Rounding of the sums and of c itself (m terms each).
  eps = jnp.finfo(G.dtype).eps
  scale = (jnp.sum(jnp.abs(term)) + jnp.sum(jnp.abs(row_term))
           + jnp.sum(jnp.where(jnp.isfinite(corner), c_scale * jnp.abs(corner), 0)))
  margin = 4 * (n + m + 2) * eps * scale
  return jnp.all(usable) & jnp.any(y != 0) & (gap > margin)
