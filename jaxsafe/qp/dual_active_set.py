"""Goldfarb-Idnani dual active-set iterations for ``lo <= C x <= up``.

Problem (one example)::

    min_x 1/2 x^T P x + q^T x   s.t.  lo <= C x <= up,   C = [I; G]

so the first ``n`` rows are the box ``lb <= x <= ub`` and the last ``m`` rows
are ``G x <= h`` (``lo = -inf``). With ``P`` positive definite, each iterate
is the minimizer over a working set ``A`` of rows held as equalities,
``x = x0 - P^{-1} C_A^T u_A`` with ``x0 = -P^{-1} q`` and signed multipliers
``u`` (> 0 on an upper side, < 0 on a lower side). An iteration takes one
violated row ``j`` and raises its multiplier until either ``j`` is satisfied
(full step: ``j`` joins ``A``) or an active multiplier reaches zero (partial
step: that row leaves ``A`` and ``j`` stays in progress). The dual objective
increases strictly, so no working set repeats: the method is exact after
finitely many steps (Goldfarb and Idnani 1983, the method of quadprog). A
violated row that depends linearly on ``A`` and admits no partial step proves
infeasibility.

The iterations live in constraint space with ``W = C P^{-1} C^T``, formed
once: a step solves ``W_AA r = W_Aj`` with a masked Cholesky of fixed size
``p = n + m``, so every step does the same work, and the loop runs until all
lanes of a batch are done or ``max_iter`` steps. Vectors are lists of
scalars (see :mod:`jaxsafe.qp.linalg`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.qp import linalg as la

__all__ = ["ActiveSetResult", "dual_active_set"]


class ActiveSetResult(NamedTuple):
  """Final working set (one example; lists of p scalars)."""

  active: list           # p bool: rows held as equalities
  side: list             # p: +1 upper side (C_k x = up_k), -1 lower side
  infeasible: jax.Array  # bool: a violated row depends on the working set
  iterations: jax.Array  # int32: working-set changes


class _State(NamedTuple):
  u: list                # p signed multipliers, 0 off the working set
  active: list           # p bool
  side: list             # p, +-1
  current: list          # p bool, one-hot row j in progress (after a partial step)
  has_current: jax.Array  # bool
  sj: jax.Array          # side of row j (+1: it violates up)
  done: jax.Array
  infeasible: jax.Array
  it: jax.Array          # int32


def dual_active_set(W, v0, lo, up, row_norm, equality, tol, max_iter: int):
  """Runs the dual active-set iterations on one problem.

  Args:
    W: p x p lists, ``C P^{-1} C^T``.
    v0: p, ``C x0`` (constraint values at the unconstrained minimizer).
    lo, up: p row bounds, may be infinite; ``lo <= up``.
    row_norm: p Euclidean norms of the rows of C (1 for zero rows).
    equality: p bool, ``lo == up``: such rows are never dropped.
    tol: scaled violation under which a row counts as satisfied.
    max_iter: static, most working-set changes.

  Returns:
    ActiveSetResult.
  """
  p = len(W)
  dtype = v0[0].dtype
  eps = jnp.finfo(dtype).eps
  dep_tol = 100 * p * eps
  pivot_floor = eps * p * la.max_of([jnp.abs(W[i][i]) for i in range(p)])
  threshold = []
  for i in range(p):
    mag = jnp.where(jnp.isfinite(up[i]), jnp.abs(up[i]),
                    jnp.where(jnp.isfinite(lo[i]), jnp.abs(lo[i]), 0.0))
    threshold.append(tol * (row_norm[i] + mag))
  inv_norm = [1.0 / r for r in row_norm]

  def body(s: _State) -> _State:
    v = [v0[i] - la.dot(W[i], s.u) for i in range(p)]
    over = [v[i] - up[i] for i in range(p)]
    under = [lo[i] - v[i] for i in range(p)]
    cand = [jnp.where(s.active[i], -jnp.inf,
                      (jnp.maximum(over[i], under[i]) - threshold[i]) * inv_norm[i])
            for i in range(p)]
    best = la.max_of(cand)
    pick = la.first_true([c == best for c in cand])
    none_left = best <= 0
    need = ~s.has_current
    e = [jnp.where(need, pick[i], s.current[i]) for i in range(p)]
    over_j = la.dot([jnp.where(e[i], 1.0, 0.0) for i in range(p)], over)
    under_j = la.dot([jnp.where(e[i], 1.0, 0.0) for i in range(p)], under)
    sj = jnp.where(need, jnp.where(over_j > under_j, 1.0, -1.0).astype(dtype), s.sj)
    converged_now = need & none_left

    # Direction: raise u_j by sj while the working set stays satisfied.
    wj = [la.dot([jnp.where(e[k], W[i][k], 0.0) for k in range(p)], [1.0] * p)
          for i in range(p)]
    w_jj = la.dot([jnp.where(e[i], 1.0, 0.0) for i in range(p)], wj)
    La, _ = la.cholesky(la.masked(W, s.active), pivot_floor)
    r = la.cho_solve(La, [jnp.where(s.active[i], wj[i], 0.0) for i in range(p)])
    r = [jnp.where(s.active[i], r[i], 0.0) for i in range(p)]
    schur = w_jj - la.dot(wj, r)
    du = [jnp.where(e[i], sj, -sj * r[i]) for i in range(p)]

    viol_j = jnp.where(sj > 0, over_j, under_j)
    dependent = schur <= dep_tol * w_jj
    t_full = jnp.where(dependent, jnp.inf,
                       jnp.maximum(viol_j, 0) / jnp.where(dependent, 1.0, schur))
    ratio = []
    for i in range(p):
      shrink = s.active[i] & ~equality[i] & (s.side[i] * du[i] < 0)
      ratio.append(jnp.where(
          shrink, jnp.maximum(s.side[i] * s.u[i], 0) / jnp.where(shrink, -s.side[i] * du[i], 1.0),
          jnp.inf))
    t_part = la.min_of(ratio)
    drop = la.first_true([rt == t_part for rt in ratio])
    infeasible_now = ~converged_now & (t_full == jnp.inf) & (t_part == jnp.inf)
    partial = t_part < t_full
    t = jnp.where(infeasible_now, 0.0, jnp.minimum(t_full, t_part))

    step = ~s.done & ~converged_now & ~infeasible_now
    u, active, side, current = [], [], [], []
    for i in range(p):
      dropped = partial & drop[i]
      added = ~partial & e[i]
      u.append(jnp.where(step, jnp.where(dropped, 0.0, s.u[i] + t * du[i]), s.u[i]))
      active.append(jnp.where(step, (s.active[i] & ~dropped) | added, s.active[i]))
      side.append(jnp.where(step & added, sj, s.side[i]))
      current.append(jnp.where(step, partial & e[i], s.current[i]))
    return _State(
        u=u, active=active, side=side, current=current,
        has_current=jnp.where(step, partial, s.has_current),
        sj=jnp.where(step, sj, s.sj),
        done=s.done | converged_now | infeasible_now,
        infeasible=s.infeasible | (~s.done & infeasible_now),
        it=s.it + step.astype(jnp.int32))

  zero = jnp.zeros((), dtype)
  init = _State(
      u=[zero] * p, active=[jnp.asarray(False)] * p, side=[zero + 1] * p,
      current=[jnp.asarray(False)] * p, has_current=jnp.asarray(False),
      sj=zero + 1, done=jnp.asarray(False), infeasible=jnp.asarray(False),
      it=jnp.asarray(0, jnp.int32))
  # A lane that spends its last change is judged by the caller's KKT check.
  final = jax.lax.while_loop(lambda s: ~s.done & (s.it < max_iter), body, init)
  return ActiveSetResult(final.active, final.side, final.infeasible, final.it)
