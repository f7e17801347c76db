"""The KKT system on a working set: exact solve, residual check, adjoint.

On a working set (variables ``B`` held at a bound, rows ``R`` of ``G x <= h``
held as equalities, free variables ``F``) the minimizer solves::

    [P_FF    G_RF^T] [x_F ]   [-q_F - P_FB x_B]
    [G_RF    0     ] [mu_R] = [h_R  - G_RB x_B]

:func:`reduced_kkt_solve` solves it with a Cholesky of ``P_FF`` and one of
the Schur complement ``G_RF P_FF^{-1} G_RF^T``, both masked to static shapes.
The matrix is symmetric, so the same solve gives the adjoint used by
implicit differentiation. Vectors are lists of scalars (:mod:`linalg`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.qp import linalg as la

__all__ = ["KKTResiduals", "reduced_kkt_solve", "kkt_residuals"]


def reduced_kkt_solve(P, G, free, rows, r1, r2):
  """Solves the reduced KKT system above for right-hand side (r1, r2).

  Args:
    P: n x n symmetric positive definite (lists).
    G: m x n rows (lists; m may be 0).
    free: n bool, free variables F.
    rows: m bool, rows R in the working set.
    r1: n, first block (read on F).
    r2: m, second block (read on R).

  Returns:
    (x, mu, ok): x (n, zero off F), mu (m, zero off R), ok: both
    factorizations had positive pivots (``G_RF`` of full row rank).
  """
  n = len(P)
  m = len(G)
  eps = jnp.finfo(P[0][0].dtype).eps
  floor = eps * n * la.max_of([jnp.abs(P[i][i]) for i in range(n)])
  L, ok = la.cholesky(la.masked(P, free), floor)
  w = la.solve_lower(L, [jnp.where(free[i], r1[i], 0.0) for i in range(n)])
  if m == 0:
    x = la.solve_upper_transposed(L, w)
    return [jnp.where(free[i], x[i], 0.0) for i in range(n)], [], ok
  # Y = L^{-1} G_RF^T, column k for row k of G.
  Y = [la.solve_lower(L, [jnp.where(rows[k] & free[i], G[k][i], 0.0) for i in range(n)])
       for k in range(m)]                                   # Y[k] is a column
  S = [[la.dot(Y[a], Y[b]) for b in range(m)] for a in range(m)]
  floor_s = eps * (n + m) * la.max_of([jnp.abs(S[k][k]) for k in range(m)])
  Ls, ok_s = la.cholesky(la.masked(S, rows), floor_s)
  mu = la.cho_solve(Ls, [jnp.where(rows[k], la.dot(Y[k], w) - r2[k], 0.0) for k in range(m)])
  mu = [jnp.where(rows[k], mu[k], 0.0) for k in range(m)]
  w2 = [w[i] - la.dot([Y[k][i] for k in range(m)], mu) for i in range(n)]
  x = la.solve_upper_transposed(L, w2)
  return [jnp.where(free[i], x[i], 0.0) for i in range(n)], mu, ok & ok_s


class KKTResiduals(NamedTuple):
  """Scaled KKT residuals of a candidate solution (scalars)."""

  primal: jax.Array   # largest scaled constraint violation
  dual: jax.Array     # largest scaled stationarity error or wrong-sign multiplier


def kkt_residuals(P, q, lb, ub, G, h, x, z, mu, at_bound):
  """Scaled KKT residuals of ``(x, z, mu)`` (lists of scalars).

  Stationarity ``P x + q + G^T mu + z = 0``; ``mu >= 0``; ``z_i >= 0`` at an
  upper bound, ``<= 0`` at a lower bound (any sign where ``lb_i == ub_i``),
  0 where free; feasibility of box and rows. Complementarity holds by
  construction (multipliers live on the working set, held as equalities).

  Returns:
    KKTResiduals: box violations divided by ``1 + |bound|``, row violations
    by ``|G_k| + |h_k|``, dual errors by ``1 + |q| + |P| |x| + |G^T mu|``.
    NaN anywhere gives +inf.
  """
  n = len(P)
  m = len(G)
  Gmu = la.matvec_transposed(G, mu, n) if m else [0.0] * n
  Px = la.matvec(P, x)
  g = [Px[i] + q[i] + Gmu[i] + z[i] for i in range(n)]
  absmax = lambda vs: la.max_of([jnp.abs(v) for v in vs])
  dual_scale = (1 + absmax(q) + la.max_of([absmax(row) for row in P]) * absmax(x)
                + (absmax(Gmu) if m else 0.0))
  errs = []
  for i in range(n):
    wrong = jnp.where(lb[i] == ub[i], 0.0, jnp.maximum(-at_bound[i] * z[i], 0))
    errs.append(jnp.maximum(jnp.abs(g[i]), wrong))
  errs += [jnp.maximum(-mu_k, 0) for mu_k in mu]
  dual = la.max_of(errs) / dual_scale
  viols = []
  for i in range(n):
    viols.append(jnp.where(jnp.isfinite(lb[i]), (lb[i] - x[i]) / (1 + jnp.abs(lb[i])), 0.0))
    viols.append(jnp.where(jnp.isfinite(ub[i]), (x[i] - ub[i]) / (1 + jnp.abs(ub[i])), 0.0))
  for k in range(m):
    rn = jnp.sqrt(la.dot(G[k], G[k]))
    viols.append(jnp.where(jnp.isfinite(h[k]),
                           (la.dot(G[k], x) - h[k]) / (rn + jnp.abs(h[k]) + 1e-30), 0.0))
  primal = jnp.maximum(la.max_of(viols), 0)
  primal = jnp.where(jnp.isnan(primal), jnp.inf, primal)
  dual = jnp.where(jnp.isnan(dual), jnp.inf, dual)
  return KKTResiduals(primal, dual)
