"""The forward solve of one QP: screening, first try, proximal path, status.

See :mod:`jaxsafe.qp.layer` for the method. Rows are two-sided here,
``row_lo <= G x <= h``: inequality rows have ``row_lo = -inf``, equality rows
``row_lo = h`` (the layer stacks ``A_eq x = b_eq`` under ``G``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.qp import linalg, minimizer, proximal
from jaxsafe.qp.lane import sanitize
from jaxsafe.qp.status import QPStatus

__all__ = ["Options", "Forward", "forward"]


class Options(NamedTuple):
  """Static options of a solve (hashable: the custom_jvp's nondiff argument)."""

  max_iter: int
  tol: float
  kkt_tol: float
  schedule: str
  max_outer: int
  rho: float


class Forward(NamedTuple):
  """Everything the layer returns or differentiates with (one problem)."""

  x: jax.Array
  z: jax.Array
  mu: jax.Array
  view: minimizer.WorkingSetView
  status: jax.Array
  primal: jax.Array
  dual: jax.Array
  iterations: jax.Array
  direct: jax.Array      # bool, solved by the first try (its P^{-1}, H are valid)
  inverse: jax.Array     # (n, n) P^{-1} of the first try
  H: jax.Array           # (p, p) its (W_AA)^{-1}
  u: jax.Array           # (p,) its multipliers [z; mu] on the working set


def forward(P, q, lb, ub, G, h, row_lo, options: Options) -> Forward:
  """Solves one screened-or-not problem; the status decides what ``x`` means."""
  n = P.shape[0]
  P = 0.5 * (P + P.T)

  # (1) Screening. Bounds and row sides may be infinite, never NaN.
  nonfinite = ~(jnp.all(jnp.isfinite(P)) & jnp.all(jnp.isfinite(q))
                & jnp.all(jnp.isfinite(G)) & ~jnp.any(jnp.isnan(lb))
                & ~jnp.any(jnp.isnan(ub)) & ~jnp.any(jnp.isnan(h))
                & ~jnp.any(jnp.isnan(row_lo)))
  empty_box = jnp.any(~(lb <= ub) | (lb == jnp.inf) | (ub == -jnp.inf))
  impossible_row = jnp.any((h == -jnp.inf) | (row_lo == jnp.inf) | (row_lo > h))
  # Convexity of P itself, within rounding: the outer iterations only see
  # P + eps I (eps = rho max P_ii), which hides eigenvalues down to -eps.
  not_convex = ~nonfinite & ~linalg.is_positive_semidefinite(jnp.where(nonfinite, 0, P))
  bad = nonfinite | empty_box | impossible_row | not_convex

  # (2)-(6) The first try on P, then the proximal outer iterations, in one
  # loop (jaxsafe.qp.proximal); a lane that failed screening runs the dummy.
  qs, lbs, ubs, Gs, hs, los = sanitize(bad, q, lb, ub, G, h, row_lo)
  Ps = jnp.where(bad, jnp.eye(n, dtype=P.dtype), P)
  r = proximal.proximal_solve(
      Ps, qs, lbs, ubs, Gs, hs, los, bad, tol=options.tol, kkt_tol=options.kkt_tol,
      max_iter=options.max_iter, max_outer=options.max_outer, rho=options.rho,
      schedule=options.schedule)

  status = jnp.where(
      nonfinite, QPStatus.NONFINITE_INPUT,
      jnp.where(empty_box, QPStatus.INFEASIBLE_BOUNDS,
                jnp.where(impossible_row, QPStatus.INFEASIBLE,
                          jnp.where(not_convex | r.not_convex, QPStatus.NOT_POSITIVE_DEFINITE,
                                    jnp.where(r.infeasible, QPStatus.INFEASIBLE,
                                              jnp.where(r.solved, QPStatus.SOLVED,
                                                        QPStatus.NOT_CONVERGED))))))
  status = status.astype(jnp.int32)
  return Forward(r.x, r.z, r.mu, r.view, status, r.primal, r.dual, r.iterations,
                 r.direct & r.solved, r.inverse, r.H, jnp.concatenate([r.z, r.mu]))
