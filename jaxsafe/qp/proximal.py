"""The attempts of one solve: the first try on P, then proximal-point outer iterations.

Attempt 0 runs the dual active set on P itself (the first try of
:mod:`jaxsafe.qp.layer`). A lane that it does not settle (ill-conditioned or
singular P, rounding-misled working set, an uncertified infeasibility) goes
on, as daqp does (Arnstrom, Bemporad, Axehill 2022): each outer iteration
solves the strictly convex problem::

    min 1/2 x^T (P + eps I) x + (q - eps c)^T x   s.t. the same constraints

around a centre ``c`` (``c = 0`` first), with ``eps = rho max_i P_ii``, so
the inner iterations (:mod:`jaxsafe.qp.working_set`) always see a matrix of
condition at most ~``1 / rho``. On the working set it finds, the minimizer
of the ORIGINAL problem is computed (:func:`jaxsafe.qp.minimizer.refined_minimizer`,
backward stable) and KKT-checked on the original data: a pass is SOLVED.
Where it fails the check because it crosses a constraint that the working
set does not hold (the dual iterations, whose values carry the rounding of the
far unconstrained minimizer, can end one weakly active constraint short),
primal add steps hold that constraint too and try again (:func:`_minimize`).
Otherwise that minimizer is the next centre (a regularized Newton step from
a point stationary on its working set) and the loop goes on.

Infeasibility: when the inner iterations find a dependent blocking row, the
dual ray is checked as a Farkas certificate on the original data
(:mod:`jaxsafe.qp.certificate`). If the check fails (rounding in an
ill-conditioned ``H``), the next outer iteration solves the projection
``min 1/2 |x - c|^2`` instead, whose constraint-space matrix ``C C^T`` is as
well conditioned as the rows themselves: it either finds a feasible point
(the next centre) or a ray that the check accepts.

One ``while_loop`` over the attempts holds every one of them (one copy of the
inner solve, minimizer, KKT check and certificate in the program, so the
compile time does not grow with the budget); its trip count is the batch's
(:func:`jaxsafe.qp.schedule.any_lane`), and settled lanes run the inner
iterations on the harmless dummy problem (:func:`jaxsafe.qp.lane.sanitize`),
which costs no steps.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.qp import certificate, kkt, minimizer, working_set
from jaxsafe.qp.schedule import any_lane

__all__ = ["ProximalResult", "proximal_solve", "default_rho"]


def default_rho(dtype) -> float:
  """Relative proximal weight: the inner condition number is at most ~1 / rho.

  The outer iterations' centre is the minimizer of the original problem on the
  last working set (a Newton step), so convergence does not need a small rho;
  what a small rho costs is accuracy: the inner iterations' values carry
  rounding ~``eps |P| |x0| / eps_prox`` of the far unconstrained minimizer
  ``x0``, enough at rho = 1e-6 (float64) to end on a wrong working set that
  the next centre reproduces (5 of 512 cond 1e8 problems, seed 1,
  ``benchmarks/qp_robustness.py``). 1e-4 and 1e-3 solved every problem there.
  """
  return 1e-4 if jnp.finfo(dtype).bits >= 64 else 1e-3


class ProximalResult(NamedTuple):
  """Outcome of the attempts for one lane."""

  x: jax.Array            # (n,) last candidate minimizer
  z: jax.Array            # (n,)
  mu: jax.Array           # (m,)
  view: minimizer.WorkingSetView
  solved: jax.Array       # bool, passed the KKT check on the original data
  infeasible: jax.Array   # bool, a Farkas certificate was checked
  not_convex: jax.Array   # bool, P + eps I is not positive definite
  iterations: jax.Array   # int32, inner working-set changes, all attempts
  outer: jax.Array        # int32, attempts run
  primal: jax.Array       # scaled KKT residuals of the last candidate
  dual: jax.Array
  direct: jax.Array       # bool, settled by attempt 0 (its inverse, H are P's)
  inverse: jax.Array      # (n, n) P^{-1} of attempt 0
  H: jax.Array            # (p, p) its (W_AA)^{-1}


# Primal add steps after an attempt whose minimizer fails the KKT check
# (:func:`_minimize`): one was enough on every such problem of the robustness
# classes (a weakly active row missed by the dual iterations); two cost one
# more pass on those lanes only.
POLISH_STEPS = 2


def _passes(cand: minimizer.Candidate, res: kkt.KKTResiduals, kkt_tol):
  return cand.ok & (res.primal <= kkt_tol) & (res.dual <= kkt_tol)


def _minimize(P, q, lb, ub, G, h, row_lo, delta, kkt_tol, ws, w, first, tried, budget):
  """The minimizer of the original problem on the attempt's working set, polished.

  Pass 0: the minimizer on ``w``, the inner iterations' working set. Where it
  fails the KKT check (lanes ``tried``), up to POLISH_STEPS primal add steps:
  each holds the most violated constraint side of the last minimizer as well
  (:func:`jaxsafe.qp.minimizer.with_most_violated`) and minimizes again; the
  first pass that passes the check on the original data is kept. An add step
  is a working-set change: it counts against the attempt's ``max_iter``
  (``budget``, the changes left), so that NOT_CONVERGED still means the budget
  ran out. One loop, one copy of the minimizer in the program; the add steps
  run only while a lane of the batch needs them.

  Returns:
    (w, cand, res, polished, added): the pass kept (pass 0 where none
    passed); polished, an add step's result was kept; added (int32), the add
    steps run.
  """
  n = P.shape[0]
  m = G.shape[0]

  def minimize(k, w_k, x_start):
    refined = lambda: minimizer.refined_minimizer(P, q, lb, ub, G, h, row_lo, w_k, delta,
                                                  x_start)
    if m:
      return refined()
    # Box only, first try, pass 0: the iterations ran on P itself and their
    # last values are x (no factorization); every other pass refines against P.
    return jax.lax.cond(
        first & (k == 0),
        lambda: minimizer.direct_minimizer(q, lb, ub, w_k, jnp.where(ws.active, ws.u, 0),
                                           ws.values),
        refined)

  def body(c):
    k, w_prev, c_prev, best, added = c
    add = k > 0
    w_add = minimizer.with_most_violated(w_prev,
                                         kkt.scaled_violations(lb, ub, G, h, row_lo, c_prev.x))
    w_k = jax.tree_util.tree_map(lambda a, b: jnp.where(add, a, b), w_add, w_prev)
    cand = minimize(k, w_k, jnp.where(add, c_prev.x, ws.values[:n]))
    res = kkt.kkt_residuals(P, q, lb, ub, G, h, cand.x, cand.z, cand.mu, w_k.at_bound,
                            row_lo, w_k.row_side)
    ok = tried & _passes(cand, res, kkt_tol)
    runs = add & tried & ~best[3] & (k - 1 < budget)
    take = ~add | (runs & ok)
    best = jax.tree_util.tree_map(lambda a, b: jnp.where(take, a, b),
                                  (w_k, cand, res, ok, add), best)
    return k + 1, w_k, cand, best, added + runs.astype(jnp.int32)

  def more(c):
    k, _, _, best, _ = c
    return (k == 0) | ((k <= POLISH_STEPS) & any_lane(tried & ~best[3]))

  dtype = P.dtype
  none = minimizer.Candidate(jnp.zeros((n,), dtype), jnp.zeros((n,), dtype),
                             jnp.zeros((m,), dtype), jnp.asarray(False))
  inf = jnp.asarray(jnp.inf, dtype)
  best = (w, none, kkt.KKTResiduals(inf, inf), jnp.asarray(False), jnp.asarray(False))
  zero = jnp.zeros((), jnp.int32)
  _, _, _, (w, cand, res, _, polished), added = jax.lax.while_loop(
      more, body, (zero, w, none, best, zero))
  return w, cand, res, polished, added


class _State(NamedTuple):
  k: jax.Array
  centre: jax.Array
  probe: jax.Array
  done: jax.Array
  res: ProximalResult


def proximal_solve(P, q, lb, ub, G, h, row_lo, settled, *, tol: float, kkt_tol: float,
                   max_iter: int, max_outer: int, rho: float, schedule: str) -> ProximalResult:
  """The first try and up to ``max_outer`` outer iterations for one problem.

  Args:
    P: (n, n) symmetric. q, lb, ub: (n,). G: (m, n).
    h, row_lo: (m,) rows ``row_lo <= G x <= h``.
    settled: bool, the lane needs no attempt (failed screening: runs the dummy).
    tol, max_iter: inner iterations (:func:`jaxsafe.qp.working_set.working_set`).
    kkt_tol: KKT tolerance of SOLVED. max_outer: static, most outer iterations
      after the first try. rho: relative proximal weight. schedule: inner
      batch schedule.
  """
  n = P.shape[0]
  m = G.shape[0]
  dtype = P.dtype
  eye = jnp.eye(n, dtype=dtype)
  diag_max = jnp.max(jnp.abs(jnp.diagonal(P)))
  scale = jnp.where(diag_max > 0, diag_max, 1)
  eps = rho * scale
  delta = jnp.maximum(minimizer.refinement_delta(P), jnp.finfo(dtype).tiny)

  def body(s: _State) -> _State:
    first = s.k == 0                      # unbatched: the loop counter of the batch
    P_k = jnp.where(s.probe, scale * eye, jnp.where(first, P, P + eps * eye))
    q_k = jnp.where(s.probe, -scale * s.centre, q - jnp.where(first, 0, eps) * s.centre)
    ws = working_set.working_set(P_k, q_k, lb, ub, G, h, row_lo, s.done, tol=tol,
                                 max_iter=max_iter, schedule=schedule)
    w = minimizer.view(ws.active, ws.side, n)
    live = ~s.done
    tried = live & ~s.probe & ws.positive_definite & ~ws.infeasible
    w, cand, res, polished, added = _minimize(P, q, lb, ub, G, h, row_lo, delta, kkt_tol, ws, w,
                                              first, tried, max_iter - ws.iterations)
    solved = tried & _passes(cand, res, kkt_tol)
    ray = certificate.dual_ray(ws.inverse, ws.H, ws.blocking, ws.blocking_side, G)
    infeasible = live & ws.infeasible & certificate.certifies_infeasible(
        ray, lb, ub, G, h, row_lo, kkt_tol)
    # P itself may be singular (the first try says nothing then); P + eps I not.
    not_convex = live & ~first & ~s.probe & ~ws.positive_definite
    finite = jnp.all(jnp.isfinite(cand.x))
    # Next centre: 0 after the first try (the outer iterations start there),
    # then the polished minimizer (or, after a projection that found the
    # constraints feasible, the projected point); unchanged after an
    # uncertified infeasible verdict, which the projection settles next.
    x_sub = jnp.where(w.at_bound != 0, jnp.where(w.at_bound > 0, ub, lb), ws.values[:n])
    centre = jnp.where(ws.infeasible, s.centre,
                       jnp.where(s.probe | ~finite, x_sub, cand.x))
    centre = jnp.where(first, 0, centre)
    probe = ws.infeasible & ~infeasible
    new = ProximalResult(cand.x, cand.z, cand.mu, w, solved, infeasible, not_convex,
                         s.res.iterations + ws.iterations + added, s.res.outer + 1,
                         res.primal, res.dual,
                         first & (solved | infeasible) & ~polished,
                         jnp.where(first, ws.inverse, s.res.inverse),
                         jnp.where(first, ws.H, s.res.H))
    res_out = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), new, s.res)
    return _State(s.k + 1, jnp.where(live, centre, s.centre), jnp.where(live, probe, s.probe),
                  s.done | solved | infeasible | not_convex, res_out)

  zero_n = jnp.zeros((n,), dtype)
  p = n + m
  init_res = ProximalResult(
      zero_n, zero_n, jnp.zeros((m,), dtype),
      minimizer.WorkingSetView(jnp.zeros((n,), jnp.int32), jnp.zeros((m,), bool),
                               jnp.ones((m,), dtype)),
      jnp.asarray(False), jnp.asarray(False), jnp.asarray(False),
      jnp.asarray(0, jnp.int32), jnp.asarray(0, jnp.int32), jnp.asarray(jnp.inf, dtype),
      jnp.asarray(jnp.inf, dtype), jnp.asarray(False), eye, jnp.zeros((p, p), dtype))
  init = _State(jnp.asarray(0, jnp.int32), zero_n, jnp.asarray(False), settled, init_res)
  # The predicate is one bool for the whole batch (any lane still running),
  # so that the counter k stays unbatched and the first try's box-only
  # shortcut above is a branch, not a select.
  final = jax.lax.while_loop(lambda s: any_lane(~s.done) & (s.k <= max_outer), body, init)
  return final.res
