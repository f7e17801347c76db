"""The KKT system on a working set: exact solve, residual check, adjoint.

On a working set (variables ``B`` held at a bound, rows ``R`` of ``G x <= h``
held as equalities, free variables ``F``) the minimizer solves::

    [P_FF    G_RF^T] [x_F ]   [-q_F - P_FB x_B]
    [G_RF    0     ] [mu_R] = [h_R  - G_RB x_B]

:func:`reduced_kkt_factor` inverts ``P_FF`` and the Schur complement
``S = G_RF P_FF^{-1} G_RF^T`` by Gauss-Jordan (:func:`jaxsafe.qp.linalg.spd_inverse`,
masked to static shapes: two rolled loops whatever n and m), so that a solve
is matrix products only; the callers refine against the original data, which
makes the result backward stable. The matrix is symmetric, so the same solve
gives the adjoint used by implicit differentiation.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe._loops import fixed_loop
from jaxsafe.qp import linalg

__all__ = ["KKTResiduals", "ReducedKKTFactor", "reduced_kkt_factor", "reduced_kkt_apply",
           "reduced_kkt_solve", "refined_kkt_solve", "kkt_residuals", "ScaledViolations",
           "scaled_violations"]


class ReducedKKTFactor(NamedTuple):
  """Inverses of the reduced KKT blocks on one working set (see the module)."""

  Pinv: jax.Array    # (n, n) P_FF^{-1}, zero off F
  Y: jax.Array       # (n, m) P_FF^{-1} G_RF^T
  Sinv: jax.Array    # (m, m) S^{-1}, zero off R
  free: jax.Array    # (n,) bool
  rows: jax.Array    # (m,) bool
  ok: jax.Array      # bool, both inversions had positive pivots


def reduced_kkt_factor(P, G, free, rows):
  """Factors the reduced KKT matrix of P, G on the working set (free, rows).

  Args:
    P: (n, n) symmetric positive definite on F.
    G: (m, n) rows (m may be 0).
    free: (n,) bool, free variables F.
    rows: (m,) bool, rows R in the working set.

  Returns:
    :class:`ReducedKKTFactor`; ``ok`` is False unless ``P_FF`` is positive
    definite and ``G_RF`` of full row rank (numerically).
  """
  n = P.shape[-1]
  m = G.shape[0]
  eps = jnp.finfo(P.dtype).eps
  floor = eps * n * jnp.max(jnp.abs(jnp.diagonal(P)))
  Pinv, ok = linalg.spd_inverse(linalg.masked_matrix(P, free), floor)
  Pinv = jnp.where(free[:, None] & free[None, :], Pinv, 0)
  if m == 0:
    return ReducedKKTFactor(Pinv, jnp.zeros((n, 0), P.dtype), jnp.zeros((0, 0), P.dtype),
                            free, rows, ok)
  Gm = jnp.where(rows[:, None] & free[None, :], G, 0)
  Y = Pinv @ Gm.T                                      # (n, m) P_FF^{-1} G_RF^T
  S = 0.5 * (Gm @ Y + (Gm @ Y).T)
  floor_s = eps * (n + m) * jnp.max(jnp.abs(jnp.diagonal(S)))
  Sinv, ok_s = linalg.spd_inverse(linalg.masked_matrix(S, rows), floor_s)
  Sinv = jnp.where(rows[:, None] & rows[None, :], Sinv, 0)
  return ReducedKKTFactor(Pinv, Y, Sinv, free, rows, ok & ok_s)


def reduced_kkt_apply(f: ReducedKKTFactor, r1, r2):
  """Solves the reduced KKT system with factors ``f`` for right-hand side (r1, r2).

  ``mu = S^{-1} (Y^T r1 - r2)``, ``x = P_FF^{-1} r1 - Y mu`` (matrix products).

  Returns:
    (x, mu): x (n,) zero off F; mu (m,) zero off R. Linear in (r1, r2).
  """
  r1 = jnp.where(f.free, r1, 0)
  w = f.Pinv @ r1
  if f.rows.shape[0] == 0:
    return w, jnp.zeros((0,), r1.dtype)
  mu = f.Sinv @ jnp.where(f.rows, f.Y.T @ r1 - r2, 0)
  return w - f.Y @ mu, mu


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
    inversions had positive pivots (``G_RF`` of full row rank).
  """
  f = reduced_kkt_factor(P, G, free, rows)
  x, mu = reduced_kkt_apply(f, r1, r2)
  return x, mu, f.ok


def refined_kkt_solve(P, G, free, rows, r1, r2, delta, steps: int, x_start=None):
  """The reduced KKT system of a positive SEMIdefinite P, by regularized refinement.

  Factors ``P + delta I`` once and runs ``steps`` refinement steps against
  ``P`` from ``x_start`` (zero by default; proximal-point iterations on the
  working set): directions of ``P_FF`` with eigenvalue ``lambda >> delta``
  converge at once, the others by ``delta / (delta + lambda)`` a step, and a
  null direction keeps its start: from zero, for a singular ``P_FF``, the
  result is the least-norm solution over the free variables, up to rounding
  amplified by ``|P| / delta`` in the null space (~1e-6 relative in
  float64); from a point near the solution set, the solution nearest to it.
  The residuals are those of ``P``, so a KKT check on the original data
  judges the result.

  Returns:
    (x, mu, ok) as :func:`reduced_kkt_solve`; ok: ``G_RF`` has full row rank.
  """
  n = P.shape[-1]
  f = reduced_kkt_factor(P + delta * jnp.eye(n, dtype=P.dtype), G, free, rows)

  def refine(_, xm):
    x, mu = xm
    e1 = jnp.where(free, r1 - P @ x - G.T @ mu, 0)
    e2 = jnp.where(rows, r2 - G @ x, 0)
    dx, dmu = reduced_kkt_apply(f, e1, e2)
    return x + dx, mu + dmu

  x0 = jnp.zeros_like(r1) if x_start is None else jnp.where(free, x_start, 0)
  x, mu = fixed_loop(steps, refine, (x0, jnp.zeros_like(r2)))
  return x, mu, f.ok


class ScaledViolations(NamedTuple):
  """Signed scaled violations of each side of each constraint (> 0: violated)."""

  below_lb: jax.Array      # (n,) (lb - x) / (1 + |lb|), -inf where lb = -inf
  above_ub: jax.Array      # (n,) (x - ub) / (1 + |ub|)
  above_h: jax.Array       # (m,) (G x - h) / (|G_k| + |h_k|)
  below_row_lo: jax.Array  # (m,) (row_lo - G x) / (|G_k| + |row_lo_k|)


def scaled_violations(lb, ub, G, h, row_lo, x) -> ScaledViolations:
  """The primal residual's terms, per constraint side (the scaling of :func:`kkt_residuals`)."""
  below_lb = jnp.where(jnp.isfinite(lb), (lb - x) / (1 + jnp.abs(lb)), -jnp.inf)
  above_ub = jnp.where(jnp.isfinite(ub), (x - ub) / (1 + jnp.abs(ub)), -jnp.inf)
  rn = jnp.sqrt(jnp.sum(G * G, axis=1))
  Gx = G @ x
  above_h = jnp.where(jnp.isfinite(h), (Gx - h) / (rn + jnp.abs(h) + 1e-30), -jnp.inf)
  below_row_lo = jnp.where(jnp.isfinite(row_lo),
                           (row_lo - Gx) / (rn + jnp.abs(row_lo) + 1e-30), -jnp.inf)
  return ScaledViolations(below_lb, above_ub, above_h, below_row_lo)


class KKTResiduals(NamedTuple):
  """Scaled KKT residuals of a candidate solution (scalars)."""

  primal: jax.Array   # largest scaled constraint violation
  dual: jax.Array     # largest scaled stationarity error or wrong-sign multiplier


def kkt_residuals(P, q, lb, ub, G, h, x, z, mu, at_bound, row_lo=None, row_side=None):
  """Scaled KKT residuals of ``(x, z, mu)``.

  Stationarity ``P x + q + G^T mu + z = 0``; ``mu_k >= 0`` on a row held at
  its upper side ``h_k``, ``<= 0`` at its lower side ``row_lo_k`` (any sign
  on an equality row), ``z_i >= 0`` at an upper bound, ``<= 0`` at a lower
  bound (any sign where ``lb_i == ub_i``), 0 where free; feasibility of the
  box and the rows. Complementarity holds by construction (multipliers live
  on the working set, held as equalities).

  Args:
    P, q, lb, ub, G, h: the problem (P symmetric positive semidefinite).
    x: (n,) candidate; z: (n,) bound multipliers; mu: (m,) row multipliers.
    at_bound: (n,) int, -1 / +1 held at lb / ub, 0 free.
    row_lo: (m,) lower sides of the rows (default ``-inf``: ``G x <= h``).
    row_side: (m,) +1 / -1, the side a row is held at (default +1).

  Returns:
    KKTResiduals: box violations divided by ``1 + |bound|``, row violations
    by ``|G_k| + |h_k|``; the dual residual is the largest stationarity error
    ``|g_i|``, bound multiplier of the wrong sign, or row multiplier of the
    wrong sign times ``|G_k|``, divided by ``1 + max|q| + max|P x| + max|G^T
    mu| + max|z|`` (computed values, as OSQP scales its residuals).
    NaN anywhere gives +inf.
  """
  m = G.shape[0]
  if row_lo is None:
    row_lo = jnp.full((m,), -jnp.inf, P.dtype)
  if row_side is None:
    row_side = jnp.ones((m,), P.dtype)
  Gmu = G.T @ mu
  Px = P @ x
  g = Px + q + Gmu + z
  # Scaled by the computed terms, not by |P| |x| (nor any bound on the
  # rounding, which grows with |x| too): along a null direction of P, |P| |x|
  # grows with x while P x stays 0, and a walk to x ~ 1e11 once passed with
  # g_i = 1. The price: a minimizer ~1e7 times larger than |q| / |P| along a
  # dense null direction of P is refused (NOT_CONVERGED), never misjudged.
  dual_scale = (1 + jnp.max(jnp.abs(q)) + jnp.max(jnp.abs(Px)) + jnp.max(jnp.abs(Gmu), initial=0)
                + jnp.max(jnp.abs(z)))
  wrong_sign = jnp.where(lb == ub, 0, jnp.maximum(-at_bound * z, 0))
  dual = jnp.maximum(jnp.max(jnp.abs(g)), jnp.max(wrong_sign))
  # a row multiplier of the wrong sign, in units of the gradient it adds
  row_wrong = jnp.where(row_lo == h, 0, jnp.maximum(-row_side * mu, 0))
  row_norm = jnp.sqrt(jnp.sum(G * G, axis=1))
  dual = jnp.maximum(dual, jnp.max(row_wrong * row_norm, initial=0)) / dual_scale
  v = scaled_violations(lb, ub, G, h, row_lo, x)
  primal = jnp.maximum(jnp.maximum(jnp.max(v.below_lb), jnp.max(v.above_ub)), 0)
  if m:
    primal = jnp.maximum(primal, jnp.maximum(jnp.max(v.above_h), jnp.max(v.below_row_lo)))
  primal = jnp.where(jnp.isnan(primal) | jnp.any(jnp.isnan(x)), jnp.inf, primal)
  dual = jnp.where(jnp.isnan(dual), jnp.inf, dual)
  return KKTResiduals(primal, dual)
