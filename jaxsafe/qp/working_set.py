"""From a screened problem to ``P^{-1}`` and its final working set.

Steps (2) and (3) of :func:`jaxsafe.qp.layer.solve_qp`, for ONE problem:
``P^{-1}`` by Gauss-Jordan (:func:`jaxsafe.qp.linalg.spd_inverse`, whose
pivots decide positive definiteness), a harmless dummy problem on lanes that
failed screening or are not positive definite, the constraint-space data of
the rows ``lo <= C x <= up`` (``C = [I; G]``), and the Goldfarb-Idnani
iterations (:func:`jaxsafe.qp.dual_active_set.dual_active_set`).

Under ``jax.vmap`` the batch runs by one of three schedules
(:func:`jaxsafe.qp.schedule.batch_schedule`): in XLA, lockstep or with compacted lanes; or, the
default on CPU, in one compiled kernel that runs each lane's loop to its end
(:mod:`jaxsafe.qp.native`). The schedules take the same steps and find the
same working sets; only the speed differs (and, in float32, the kernel's
float64 arithmetic).
"""

from __future__ import annotations

import functools
import jax
import jax.numpy as jnp

from jaxsafe.qp import linalg, native
from jaxsafe.qp.dual_active_set import dual_active_set
from jaxsafe.qp.lane import WorkingSet, sanitize
from jaxsafe.qp.schedule import SCHEDULES, batch_schedule

__all__ = ["WorkingSet", "working_set", "batch_schedule", "sanitize", "SCHEDULES"]

def _working_set_xla(P, q, lb, ub, G, h, row_lo, bad, tol, max_iter, schedule):
  n = P.shape[0]
  m = G.shape[0]
  dtype = P.dtype
  diag_max = jnp.max(jnp.abs(jnp.diagonal(P)))
  Pinv, pd = linalg.spd_inverse(P, linalg.psd_floor(P))
  pd = pd & (diag_max > 0)
  dummy = bad | ~pd
  q, lb, ub, G, h, row_lo = sanitize(dummy, q, lb, ub, G, h, row_lo)
  Pinv = jnp.where(dummy, jnp.eye(n, dtype=dtype), Pinv)
  x0 = -Pinv @ q
  if m:
    PinvGt = Pinv @ G.T                                 # (n, m)
    W = jnp.block([[Pinv, PinvGt], [PinvGt.T, G @ PinvGt]])
  else:
    W = Pinv
  v0 = jnp.concatenate([x0, G @ x0])
  lo = jnp.concatenate([lb, row_lo])
  up = jnp.concatenate([ub, h])
  g_norm = jnp.sqrt(jnp.sum(G * G, axis=1))
  row_norm = jnp.concatenate([jnp.ones((n,), dtype), jnp.where(g_norm > 0, g_norm, 1)])
  equality = lo == up
  ws = dual_active_set(W, v0, lo, up, row_norm, equality, tol, max_iter, n, schedule)
  return WorkingSet(inverse=Pinv, H=ws.H, positive_definite=pd,
                    u=ws.u, active=ws.active, side=ws.side, infeasible=ws.infeasible,
                    iterations=ws.iterations, values=ws.values, blocking=ws.blocking,
                    blocking_side=ws.blocking_side)


def working_set(P, q, lb, ub, G, h, row_lo, bad, *, tol: float, max_iter: int,
                schedule: str = "auto"):
  """``P^{-1}``, positive definiteness and the final working set of one problem.

  Args:
    P: (n, n) symmetric. q, lb, ub: (n,). G: (m, n). h, row_lo: (m,), the
      rows ``row_lo <= G x <= h`` (``row_lo = -inf`` for ``G x <= h``).
    bad: bool, the problem failed screening (non-finite data, empty box, a
      row with ``h = -inf``): it runs on a harmless dummy problem.
    tol, max_iter: as for :func:`jaxsafe.qp.dual_active_set.dual_active_set`.
    schedule: static, how a ``jax.vmap`` runs (:func:`batch_schedule`).

  Returns:
    :class:`WorkingSet` (a dummy lane's is that of its dummy problem).
  """
  tol = float(tol)
  max_iter = int(max_iter)

  @jax.custom_batching.custom_vmap
  def run(P, q, lb, ub, G, h, row_lo, bad):
    return _working_set_xla(P, q, lb, ub, G, h, row_lo, bad, tol, max_iter, "auto")

  @run.def_vmap
  def _run_batched(axis_size, in_batched, *args):
    args = [a if b else jnp.broadcast_to(a, (axis_size,) + a.shape)
            for a, b in zip(args, in_batched)]
    how = batch_schedule(schedule, axis_size)
    if how == "native":
      out = native.working_set_batch(*args, tol=tol, max_iter=max_iter)
    else:
      out = jax.vmap(functools.partial(_working_set_xla, tol=tol, max_iter=max_iter,
                                       schedule=how))(*args)
    return out, jax.tree_util.tree_map(lambda _: True, out)

  return run(P, q, lb, ub, G, h, row_lo, bad)
