"""The KKT system on a working set: exact solve, residual check, adjoint.

On a working set (variables ``B`` held at a bound, rows ``R`` of ``G x <= h``
held as equalities, free variables ``F``) the minimizer solves::

    [P_FF    G_RF^T] [x_F ]   [-q_F - P_FB x_B]
    [G_RF    0     ] [mu_R] = [h_R  - G_RB x_B]

:func:`reduced_kkt_solve` solves it with a Cholesky of ``P_FF`` and one of
the Schur complement ``G_RF P_FF^{-1} G_RF^T``, both masked to static shapes.
The matrix is symmetric, so the same solve gives the adjoint used by
implicit differentiation.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.qp import linalg

__all__ = ["KKTResiduals", "reduced_kkt_solve", "kkt_residuals"]


def reduced_kkt_solve(P, G, free, rows, r1, r2):
  """Solves the reduced KKT system above for right-hand side (r1, r2).

  Args:
    P: (n, n) symmetric positive definite.
    G: (m, n) rows (m may be 0).
    free: (n,) bool, free variables F.
    rows: (m,) bool, rows R in the working set.
    r1: (n,) first block (read on F).
    r2: (m,) second block (read on R).

  Returns:
    (x, mu, ok): x (n,) zero off F; mu (m,) zero off R; ok, both
    factorizations had positive pivots (``G_RF`` of full row rank).
  """
  n = P.shape[-1]
  m = G.shape[0]
  eps = jnp.finfo(P.dtype).eps
  floor = eps * n * jnp.max(jnp.abs(jnp.diagonal(P)))
  L, ok = linalg.cholesky(linalg.masked_matrix(P, free), floor)
  w = linalg.solve_lower(L, jnp.where(free, r1, 0))
  if m == 0:
    x = linalg.solve_upper_transposed(L, w)
    return jnp.where(free, x, 0), jnp.zeros((0,), P.dtype), ok
  Gm = jnp.where(rows[:, None] & free[None, :], G, 0)
  Y = linalg.solve_lower(L, Gm.T)                      # (n, m) L^{-1} G_RF^T
  S = Y.T @ Y
  floor_s = eps * (n + m) * jnp.max(jnp.abs(jnp.diagonal(S)))
  Ls, ok_s = linalg.cholesky(linalg.masked_matrix(S, rows), floor_s)
  mu = linalg.cho_solve(Ls, jnp.where(rows, Y.T @ w - r2, 0))
  mu = jnp.where(rows, mu, 0)
  x = linalg.solve_upper_transposed(L, w - Y @ mu)
  return jnp.where(free, x, 0), mu, ok & ok_s


class KKTResiduals(NamedTuple):
  """Scaled KKT residuals of a candidate solution (scalars)."""

  primal: jax.Array   # largest scaled constraint violation
  dual: jax.Array     # largest scaled stationarity error or wrong-sign multiplier


def kkt_residuals(P, q, lb, ub, G, h, x, z, mu, at_bound):
  """Scaled KKT residuals of ``(x, z, mu)``.

  Stationarity ``P x + q + G^T mu + z = 0``; ``mu >= 0``; ``z_i >= 0`` at an
  upper bound, ``<= 0`` at a lower bound (any sign where ``lb_i == ub_i``),
  0 where free; feasibility of the box and the rows. Complementarity holds by
  construction (multipliers live on the working set, held as equalities).

  Args:
    P, q, lb, ub, G, h: the problem (P symmetric positive semidefinite).
    x: (n,) candidate; z: (n,) bound multipliers; mu: (m,) row multipliers.
    at_bound: (n,) int, -1 / +1 held at lb / ub, 0 free.

  Returns:
    KKTResiduals: box violations divided by ``1 + |bound|``, row violations
    by ``|G_k| + |h_k|``, dual errors by ``1 + |q| + |P| |x| + |G^T mu|``.
    NaN anywhere gives +inf.
  """
  Gmu = G.T @ mu
  g = P @ x + q + Gmu + z
  # P is positive (semi)definite here, so max_ij |P_ij| = max_i P_ii
  # (|P_ij| <= sqrt(P_ii P_jj)): the diagonal gives it without a full pass.
  dual_scale = (1 + jnp.max(jnp.abs(q)) + jnp.max(jnp.diagonal(P)) * jnp.max(jnp.abs(x))
                + jnp.max(jnp.abs(Gmu), initial=0))
  wrong_sign = jnp.where(lb == ub, 0, jnp.maximum(-at_bound * z, 0))
  dual = jnp.maximum(jnp.max(jnp.abs(g)), jnp.max(wrong_sign))
  dual = jnp.maximum(dual, jnp.max(-mu, initial=0)) / dual_scale
  box = jnp.maximum(
      jnp.where(jnp.isfinite(lb), (lb - x) / (1 + jnp.abs(lb)), 0),
      jnp.where(jnp.isfinite(ub), (x - ub) / (1 + jnp.abs(ub)), 0))
  primal = jnp.maximum(jnp.max(box), 0)
  if G.shape[0]:
    rn = jnp.sqrt(jnp.sum(G * G, axis=1))
    row = jnp.where(jnp.isfinite(h), (G @ x - h) / (rn + jnp.abs(h) + 1e-30), 0)
    primal = jnp.maximum(primal, jnp.max(row))
  primal = jnp.where(jnp.isnan(primal) | jnp.any(jnp.isnan(x)), jnp.inf, primal)
  dual = jnp.where(jnp.isnan(dual), jnp.inf, dual)
  return KKTResiduals(primal, dual)
