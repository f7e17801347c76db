"""The forward solve of one QP: screening, first try, proximal path, status.

See :mod:`jaxsafe.qp.layer` for the method. Rows are two-sided here,
``row_lo <= G x <= h``: inequality rows have ``row_lo = -inf``, equality rows
``row_lo = h`` (the layer stacks ``A_eq x = b_eq`` under ``G``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.qp import certificate, kkt, minimizer, proximal, working_set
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
  direct: jax.Array      # bool, settled by the first try (its P^{-1}, H are valid)
  inverse: jax.Array     # (n, n) P^{-1} of the first try
  H: jax.Array           # (p, p) its (W_AA)^{-1}
  u: jax.Array           # (p,) its multipliers [z; mu] on the working set


def forward(P, q, lb, ub, G, h, row_lo, options: Options) -> Forward:
  """Solves one screened-or-not problem; the status decides what ``x`` means."""
  n = P.shape[0]
  m = G.shape[0]
  P = 0.5 * (P + P.T)

  # (1) Screening. Bounds and row sides may be infinite, never NaN.
  nonfinite = ~(jnp.all(jnp.isfinite(P)) & jnp.all(jnp.isfinite(q))
                & jnp.all(jnp.isfinite(G)) & ~jnp.any(jnp.isnan(lb))
                & ~jnp.any(jnp.isnan(ub)) & ~jnp.any(jnp.isnan(h))
                & ~jnp.any(jnp.isnan(row_lo)))
  empty_box = jnp.any(~(lb <= ub) | (lb == jnp.inf) | (ub == -jnp.inf))
  impossible_row = jnp.any((h == -jnp.inf) | (row_lo == jnp.inf) | (row_lo > h))
  bad = nonfinite | empty_box | impossible_row

  # (2)-(3) First try: P^{-1} by Gauss-Jordan (its pivots decide positive
  # definiteness) and the dual active set on P itself.
  ws = working_set.working_set(P, q, lb, ub, G, h, row_lo, bad, tol=options.tol,
                               max_iter=options.max_iter, schedule=options.schedule)
  pd = ws.positive_definite
  qs, lbs, ubs, Gs, hs, los = sanitize(bad | ~pd, q, lb, ub, G, h, row_lo)
  w = minimizer.view(ws.active, ws.side, n)
  u = jnp.where(ws.active, ws.u, 0)
  # (4) The minimizer on that working set, (5) its KKT check.
  cand = minimizer.direct_minimizer(P, qs, lbs, ubs, Gs, hs, los, w, u, ws.values)
  res = kkt.kkt_residuals(P, qs, lbs, ubs, Gs, hs, cand.x, cand.z, cand.mu, w.at_bound,
                          los, w.row_side)
  ok = ~bad & pd & ~ws.infeasible
  solved = ok & cand.ok & (res.primal <= options.kkt_tol) & (res.dual <= options.kkt_tol)
  ray = certificate.dual_ray(ws.inverse, ws.H, ws.blocking, ws.blocking_side, Gs)
  infeasible = ~bad & pd & ws.infeasible & certificate.certifies_infeasible(
      ray, lb, ub, G, h, row_lo, options.kkt_tol)
  direct = solved | infeasible
  not_convex = ~bad & ~pd
  x, z, mu, view = cand.x, cand.z, cand.mu, w
  iterations = ws.iterations
  primal, dual = res.primal, res.dual

  # (6) Lanes the first try did not settle: proximal outer iterations.
  if options.max_outer > 0:
    settled = bad | direct
    # Data of a settled lane is replaced by the dummy problem (finite).
    qp_, lbp, ubp, Gp, hp, lop = sanitize(settled, q, lb, ub, G, h, row_lo)
    Pp = jnp.where(settled, jnp.eye(n, dtype=P.dtype), P)
    prox = proximal.proximal_solve(
        Pp, qp_, lbp, ubp, Gp, hp, lop, settled, tol=options.tol, kkt_tol=options.kkt_tol,
        max_iter=options.max_iter, max_outer=options.max_outer, rho=options.rho,
        schedule=options.schedule)
    use = ~settled
    pick = lambda a, b: jnp.where(use, a, b)
    x, z, mu = pick(prox.x, x), pick(prox.z, z), pick(prox.mu, mu)
    view = jax.tree_util.tree_map(pick, prox.view, view)
    solved = solved | (use & prox.solved)
    infeasible = infeasible | (use & prox.infeasible)
    not_convex = use & prox.not_convex
    iterations = iterations + prox.iterations
    res = kkt.kkt_residuals(P, q, lb, ub, G, h, x, z, mu, view.at_bound, row_lo, view.row_side)
    primal, dual = pick(res.primal, primal), pick(res.dual, dual)

  status = jnp.where(
      nonfinite, QPStatus.NONFINITE_INPUT,
      jnp.where(empty_box, QPStatus.INFEASIBLE_BOUNDS,
                jnp.where(impossible_row, QPStatus.INFEASIBLE,
                          jnp.where(not_convex, QPStatus.NOT_POSITIVE_DEFINITE,
                                    jnp.where(infeasible, QPStatus.INFEASIBLE,
                                              jnp.where(solved, QPStatus.SOLVED,
                                                        QPStatus.NOT_CONVERGED))))))
  status = status.astype(jnp.int32)
  return Forward(x, z, mu, view, status, primal, dual, iterations, direct & solved,
                 ws.inverse, ws.H, jnp.concatenate([cand.z, cand.mu]) if m else u)
