"""The minimizer on a working set, from the original data.

A working set (variables held at a bound, rows held at a side) turns the QP
into an equality-constrained one whose minimizer solves the reduced KKT
system (:mod:`jaxsafe.qp.kkt`). Held bounds are set exactly, so
``lb <= x <= ub`` holds to the last bit where a bound is active. Two ways:

* :func:`direct_minimizer`: the first try without rows, for a positive
  definite P whose iterations ran on P itself: it reads the iterations' last
  values (no new factorization).
* :func:`refined_minimizer`: for any positive semidefinite P (every other
  attempt of :mod:`jaxsafe.qp.proximal`): a regularized factorization refined
  against P (:func:`jaxsafe.qp.kkt.refined_kkt_solve`), backward stable
  whatever the conditioning, least-norm over a singular free subspace.

Both return the multipliers from the stationarity of the original data, so
the KKT check judges the result, not the way it was found.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.qp import kkt

__all__ = ["WorkingSetView", "Candidate", "view", "direct_minimizer", "refined_minimizer",
           "refinement_delta", "with_most_violated", "REFINEMENT_STEPS"]

# Refinement steps against P of the regularized factorization: a direction
# of P_FF with eigenvalue lambda keeps (delta / (delta + lambda))^steps of its
# error, so the stationarity residual is at most ~0.1 delta |x| (module kkt).
REFINEMENT_STEPS = 8


def refinement_delta(P):
  """Regularization of :func:`refined_minimizer`: ``eps^(2/3) max_i P_ii``.

  Large enough that the factorization of ``P_FF + delta I`` is accurate to
  ``eps / eps^(2/3)`` per step, small enough that four steps leave a residual
  ~``0.1 eps^(2/3)`` of P's scale, below the KKT tolerance.
  """
  eps = jnp.finfo(P.dtype).eps
  return eps ** (2.0 / 3.0) * jnp.max(jnp.abs(jnp.diagonal(P)))


class WorkingSetView(NamedTuple):
  """A working set as the minimizer reads it."""

  at_bound: jax.Array   # (n,) int32, -1 held at lb, +1 at ub, 0 free
  rows: jax.Array       # (m,) bool, rows held
  row_side: jax.Array   # (m,) +1 held at h, -1 at row_lo


class Candidate(NamedTuple):
  """A candidate solution with its multipliers (original data)."""

  x: jax.Array          # (n,)
  z: jax.Array          # (n,) bound multipliers, 0 where free
  mu: jax.Array         # (m,) row multipliers, 0 off the working set
  ok: jax.Array         # bool, the reduced system was solvable


def view(active, side, n: int) -> WorkingSetView:
  """Splits the iterations' (p,) working set into bounds and rows."""
  at_bound = jnp.where(active[:n], side[:n], 0).astype(jnp.int32)
  return WorkingSetView(at_bound, active[n:], side[n:])


def _held_values(w: WorkingSetView, lb, ub, G, h, row_lo):
  x_b = jnp.where(w.at_bound > 0, ub, jnp.where(w.at_bound < 0, lb, 0))
  row_value = None if h is None else jnp.where(w.row_side > 0, h, row_lo)
  return x_b, row_value


def direct_minimizer(q, lb, ub, w: WorkingSetView, u, values) -> Candidate:
  """Box-only minimizer of the first try (P positive definite, iterations on P).

  With ``C = I`` the iterations' last values ``v0 - W u`` (computed from the
  multipliers, no drift) are x; held bounds are set exactly.

  Args:
    q, lb, ub: the problem (no rows).
    w: the working set.
    u: (n,) the iterations' signed multipliers (the bound multipliers).
    values: (n,) the iterations' constraint values.
  """
  x_b, _ = _held_values(w, lb, ub, None, None, None)
  x = jnp.where(w.at_bound != 0, x_b, values)
  return Candidate(x, u, jnp.zeros((0,), q.dtype), jnp.asarray(True))


def refined_minimizer(P, q, lb, ub, G, h, row_lo, w: WorkingSetView, delta, x_start) -> Candidate:
  """Minimizer on the working set for a positive SEMIdefinite P.

  Refined from ``x_start`` (n,), the inner iterations' point: where ``P_FF``
  is singular on the free variables, the minimizer nearest to it in the null
  directions (:func:`jaxsafe.qp.kkt.refined_kkt_solve`), so that the outer
  iterations' centres move along the solution set instead of back to 0.
  """
  x_b, row_value = _held_values(w, lb, ub, G, h, row_lo)
  free = w.at_bound == 0
  r1 = -(q + P @ x_b)
  r2 = jnp.where(w.rows, row_value - G @ x_b, 0)
  x_f, mu, ok = kkt.refined_kkt_solve(P, G, free, w.rows, r1, r2, delta, REFINEMENT_STEPS,
                                      x_start)
  x = x_b + x_f
  z = jnp.where(w.at_bound == 0, 0, -(P @ x + q + G.T @ mu))
  return Candidate(x, z, mu, ok)


def with_most_violated(w: WorkingSetView, violations) -> WorkingSetView:
  """``w`` with the most violated constraint side that it does not hold added.

  A primal add step: the dual iterations can end one weakly active constraint
  short when their values carry rounding of the far unconstrained minimizer
  (``|P^{-1} q|`` large); the minimizer on ``w`` then crosses that
  constraint by little. Unchanged where nothing is violated.

  Args:
    w: the working set.
    violations: :class:`jaxsafe.qp.kkt.ScaledViolations` of the minimizer on ``w``.
  """
  n = w.at_bound.shape[0]
  free = w.at_bound == 0
  lo = jnp.where(free, violations.below_lb, -jnp.inf)
  up = jnp.where(free, violations.above_ub, -jnp.inf)
  hi = jnp.where(w.rows, -jnp.inf, violations.above_h)
  rlo = jnp.where(w.rows, -jnp.inf, violations.below_row_lo)
  worst = jnp.stack([jnp.concatenate([lo, rlo]), jnp.concatenate([up, hi])])  # (2, n + m)
  flat = jnp.argmax(worst)
  upper, j = flat // worst.shape[1], flat % worst.shape[1]
  add = jnp.max(worst) > 0
  side = jnp.where(upper == 1, 1, -1).astype(jnp.int32)
  idx = jnp.arange(worst.shape[1])
  at_bound = jnp.where(add & (idx[:n] == j), side, w.at_bound).astype(jnp.int32)
  pick_row = add & (idx[n:] == j)
  rows = w.rows | pick_row
  row_side = jnp.where(pick_row, side.astype(w.row_side.dtype), w.row_side)
  return WorkingSetView(at_bound, rows, row_side)
