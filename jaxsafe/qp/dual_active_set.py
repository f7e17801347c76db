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
step: that row leaves ``A``, ``j`` stays in progress). The dual objective
increases strictly, so no working set repeats and the method is exact after
finitely many steps (Goldfarb and Idnani 1983; quadprog implements it). A
violated row that depends linearly on ``A`` and admits no partial step
proves infeasibility.

The iterations live in constraint space with ``W = C P^{-1} C^T`` formed
once, and keep ``H = (W_AA)^{-1}`` (zero off ``A``) by rank-one updates:
bordering when a row joins, a Schur downdate when one leaves. Every step
does the same O(p^2) work (p = n + m), so the loop vmaps without
data-dependent shapes; it runs until all lanes of a batch are done or
``max_iter`` steps. Rounding in ``H`` can only mislead the choice of working
set: the caller recomputes the minimizer on the final set exactly and checks
the KKT conditions, so an error shows as a status, never as a wrong answer.

Batches. Under ``jax.vmap`` the loop would run every lane until the slowest
is done (typically 2-3 x the mean number of changes). On CPU the batched
rule can compact lanes instead (:func:`jaxsafe.lanes.compacted_while`): the
same iterations, lane by lane, at a cost set by their total. The layer's
default on CPU runs these iterations in a compiled kernel instead
(:mod:`jaxsafe.qp.native`); see :mod:`jaxsafe.qp.schedule`.
"""

from __future__ import annotations

from typing import NamedTuple

import functools

import jax
import jax.numpy as jnp

from jaxsafe import lanes
from jaxsafe.qp.schedule import COMPACT_SLOTS, xla_schedule

__all__ = ["ActiveSetResult", "dual_active_set"]


class ActiveSetResult(NamedTuple):
  """Final working set of :func:`dual_active_set` (one example)."""

  u: jax.Array           # (p,) signed multipliers (> 0 upper side), 0 off A
  H: jax.Array           # (p, p) (W_AA)^{-1}, zero off the working set
  active: jax.Array      # (p,) bool, rows held as equalities
  side: jax.Array        # (p,) +1 upper side (C_k x = up_k), -1 lower side
  infeasible: jax.Array  # bool: a violated row depends on the working set
  iterations: jax.Array  # int32: working-set changes
  values: jax.Array      # (p,) C x at the final iterate, v0 - W u
  blocking: jax.Array    # int32: the dependent row that proved infeasibility, -1 none
  blocking_side: jax.Array  # its side sj (+1: it violates up)


class _Problem(NamedTuple):
  """Data of one problem, as the iterations read it."""

  W: jax.Array           # (p, p) C P^{-1} C^T
  v0: jax.Array          # (p,) C x0
  lo: jax.Array          # (p,)
  up: jax.Array          # (p,)
  row_norm: jax.Array    # (p,)
  equality: jax.Array    # (p,) bool
  threshold: jax.Array   # (p,) violation counted as satisfied


class _State(NamedTuple):
  u: jax.Array           # (p,) signed multipliers, 0 off the working set
  H: jax.Array           # (p, p) inverse of W_AA, zero off A
  active: jax.Array      # (p,) bool
  side: jax.Array        # (p,) +-1
  j: jax.Array           # int32 row in progress after a partial step, -1 none
  sj: jax.Array          # side of row j (+1: it violates up)
  done: jax.Array        # bool
  infeasible: jax.Array  # bool
  it: jax.Array          # int32
  v: jax.Array           # (p,) C x of the current iterate, v0 - W u


def _make_problem(W, v0, lo, up, row_norm, equality, tol) -> _Problem:
  bound_mag = jnp.where(jnp.isfinite(up), jnp.abs(up),
                        jnp.where(jnp.isfinite(lo), jnp.abs(lo), 0))
  return _Problem(W, v0, lo, up, row_norm, equality, tol * (row_norm + bound_mag))


def _violation(prob: _Problem, v, active):
  """Scaled violation of each row not in the working set (<= 0: satisfied)."""
  return jnp.where(active, -jnp.inf,
                   (jnp.maximum(v - prob.up, prob.lo - v) - prob.threshold) / prob.row_norm)


def _initial_state(prob: _Problem) -> _State:
  p = prob.W.shape[-1]
  dtype = prob.W.dtype
  # The unconstrained minimizer may already be feasible: done before any step.
  feasible = jnp.max(_violation(prob, prob.v0, jnp.zeros(p, bool))) <= 0
  return _State(
      u=jnp.zeros(p, dtype), H=jnp.zeros((p, p), dtype), active=jnp.zeros(p, bool),
      side=jnp.ones(p, dtype), j=jnp.asarray(-1, jnp.int32), sj=jnp.asarray(1, dtype),
      done=feasible, infeasible=jnp.asarray(False),
      it=jnp.asarray(0, jnp.int32), v=prob.v0)


def _step(prob: _Problem, s: _State, num_vars: int, max_iter: int) -> _State:
  """One working-set change (or the verdict converged / infeasible).

  A lane that is done or has made ``max_iter`` changes is left unchanged.
  """
  W, v0, lo, up, row_norm, equality, threshold = prob
  p = W.shape[-1]
  dtype = W.dtype
  dep_tol = 10 * p * jnp.finfo(dtype).eps
  idx = jnp.arange(p)
  cand = _violation(prob, s.v, s.active)
  pick = jnp.argmax(cand).astype(jnp.int32)
  need = s.j < 0
  running = ~s.done & (s.it < max_iter)
  converged_now = running & need & (jnp.max(cand) <= 0)
  j = jnp.where(need, pick, s.j)
  e = idx == j
  # one-hot sums instead of gathers: they fuse with their producers
  ep = idx == pick
  # over - under = 2 v - up - lo, and the violation of row j below, are
  # computed from v directly: reusing over / under costs two extra kernels.
  sj = jnp.where(need, jnp.where(jnp.sum(jnp.where(ep, 2 * s.v - up - lo, 0)) > 0, 1, -1).astype(dtype), s.sj)

  # Direction: raise u_j by sj while the working set stays satisfied.
  wj = W[:, j]
  r = s.H @ wj                                   # zero off A
  w_jj = jnp.sum(jnp.where(e, wj, 0))
  schur = w_jj - wj @ r
  du = jnp.where(e, sj, -sj * r)
  viol_j = jnp.sum(jnp.where(e, sj * s.v - jnp.where(sj > 0, up, -lo), 0))
  # Dependent on the working set: the Schur complement vanishes (relative
  # to the terms it is computed from), or n rows are already held (p rows
  # in n unknowns: n held ones span everything).
  n_held = jnp.sum(s.active.astype(jnp.int32))
  dependent = ((schur <= dep_tol * (w_jj + jnp.sum(jnp.abs(wj * r))))
               | (n_held >= num_vars))
  t_full = jnp.where(dependent, jnp.inf,
                     jnp.maximum(viol_j, 0) / jnp.where(dependent, 1, schur))
  shrink = s.active & ~equality & (s.side * du < 0)
  ratio = jnp.where(shrink, jnp.maximum(s.side * s.u, 0) / jnp.where(shrink, -s.side * du, 1),
                    jnp.inf)
  drop = jnp.argmin(ratio)
  t_part = jnp.min(ratio)
  infeasible_now = running & ~converged_now & (t_full == jnp.inf) & (t_part == jnp.inf)
  partial = t_part < t_full
  t = jnp.where(infeasible_now, 0, jnp.minimum(t_full, t_part))
  step = running & ~converged_now & ~infeasible_now

  d = idx == drop
  u = s.u + t * du
  u = jnp.where(partial & d, 0, u)
  # H update, one rank-one term: bordering when j joins (g = r - e_j,
  # coefficient 1/schur), Schur downdate when row `drop` leaves
  # (g = H[:, drop], coefficient -1/H[drop, drop]).
  hd = s.H[:, drop]
  g = jnp.where(partial, hd, jnp.where(e, -1, r))
  pivot = jnp.where(partial, -jnp.sum(jnp.where(d, hd, 0)), schur)
  coef = jnp.where(step & (pivot != 0), 1 / jnp.where(pivot != 0, pivot, 1), 0)
  H = s.H + coef * jnp.outer(g, g)
  out = step & partial & d
  H = jnp.where(out[:, None] | out[None, :], 0, H)
  active = jnp.where(partial, s.active & ~d, s.active | e)
  side = jnp.where(~partial & e, sj, s.side)
  j_next = jnp.where(partial, j, -1).astype(jnp.int32)

  # Constraint values at the new iterate, recomputed from the multipliers
  # (no drift). After a full step, no violated row left means converged:
  # decided here rather than by one more step.
  v_new = v0 - W @ u
  converged_after = ~partial & (jnp.max(_violation(prob, v_new, active)) <= 0)

  keep = lambda new, old: jnp.where(step, new, old)
  # An infeasible verdict keeps its blocking row j (the dual ray's row).
  return _State(
      u=keep(u, s.u), H=H, active=keep(active, s.active),
      side=keep(side, s.side), j=jnp.where(infeasible_now, j, keep(j_next, s.j)),
      sj=jnp.where(infeasible_now, sj, keep(sj, s.sj)),
      done=s.done | converged_now | infeasible_now | (step & converged_after),
      infeasible=s.infeasible | infeasible_now,
      it=s.it + step.astype(jnp.int32), v=keep(v_new, s.v))


def _result(s: _State) -> ActiveSetResult:
  blocking = jnp.where(s.infeasible, s.j, -1).astype(jnp.int32)
  return ActiveSetResult(s.u, s.H, s.active, s.side, s.infeasible, s.it, s.v, blocking,
                         jnp.where(s.infeasible, s.sj, 1))


def dual_active_set(W, v0, lo, up, row_norm, equality, tol, max_iter: int,
                    num_vars: int, schedule: str = "auto"):
  """Runs the dual active-set iterations on one problem.

  Args:
    W: (p, p) ``C P^{-1} C^T``.
    v0: (p,) ``C x0``, constraint values at the unconstrained minimizer.
    lo, up: (p,) row bounds, may be infinite; ``lo <= up``.
    row_norm: (p,) Euclidean norms of the rows of C (1 for zero rows).
    equality: (p,) bool, ``lo == up``: such rows are never dropped.
    tol: scaled violation under which a row counts as satisfied.
    max_iter: static, most working-set changes.
    num_vars: static, n; at most n rows can be held (independent).
    schedule: static, how a ``jax.vmap`` of this function runs its lanes:
      ``"lockstep"``, ``"compact"`` or ``"auto"``
      (:func:`jaxsafe.qp.schedule.xla_schedule`);
      results are the same either way.

  Returns:
    ActiveSetResult. A lane that spends its last change is judged by the
    caller's KKT check.
  """
  step = functools.partial(_step, num_vars=num_vars, max_iter=max_iter)
  done = lambda s: s.done | (s.it >= max_iter)

  @jax.custom_batching.custom_vmap
  def run(prob):
    def body(s):
      return step(prob, s)
    final = jax.lax.while_loop(lambda s: ~s.done & (s.it < max_iter), body,
                               _initial_state(prob))
    return _result(final)

  @run.def_vmap
  def _run_batched(axis_size, in_batched, prob):
    (batched,) = in_batched
    prob = jax.tree_util.tree_map(
        lambda a, b: a if b else jnp.broadcast_to(a, (axis_size,) + a.shape), prob, batched)
    how = xla_schedule(schedule, axis_size)
    if how == "compact":
      states = lanes.compacted_while(step, done, _initial_state, prob, slots=COMPACT_SLOTS)
    else:
      states = lanes.lockstep_while(step, done, _initial_state, prob)
    res = _result(states)
    return res, jax.tree_util.tree_map(lambda _: True, res)

  return run(_make_problem(W, v0, lo, up, row_norm, equality, tol))
