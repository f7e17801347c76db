"""P^{-1} and the dual active-set iterations as a compiled CPU kernel, lane by lane.

XLA runs a batched ``while_loop`` as array operations over all the lanes it
steps: on CPU each operation on ``(lanes, p)`` shapes costs about a
microsecond however few lanes are left, and a step of
dual active-set step is some thirty of them. This module
runs steps (2)-(3) of the layer (:mod:`jaxsafe.qp.working_set`; the kernel is :mod:`jaxsafe.qp.native_kernel`: the
inverse, the constraint-space data, the iterations, with the same choices in
the same order) as one loop per lane in machine code (numba; the sizes are
fixed at compile time so the small loops unroll), on all cores, called from
the jitted program through ``jax.pure_callback``. Every lane then costs its own steps and nothing else:
no lockstep (:func:`jaxsafe.lanes.lockstep_while`), no compaction
(:func:`jaxsafe.lanes.compacted_while`).

The kernel computes in float64 whatever the input dtype, so a float32 batch
finds its working set with more digits than the XLA path would; the layer
recomputes the minimizer on that working set in the input dtype and its KKT
check decides the status either way.

The kernel is compiled on first use for each problem size ``(n, m)`` (a few
seconds) and cached on disk by numba where it can write (next to this file
or in numba's user cache directory), so later processes load it in
milliseconds. Lanes are independent, so the results do not depend on how the
batch is split over threads.
A program that uses it runs on the host CPU and cannot be exported
(``jax.export``): use ``schedule="compact"`` there.
"""

from __future__ import annotations

import concurrent.futures
import functools
import os
import threading

import numpy as np

import jax
import jax.numpy as jnp

from jaxsafe.qp.lane import WorkingSet
from jaxsafe.qp.native_kernel import compiled_kernel

__all__ = ["available", "working_set_batch"]

# Lanes per thread below which splitting a batch costs more than it saves
# (waking a thread: tens of microseconds; a lane: about a microsecond).
_MIN_LANES_PER_WORKER = 256


def available() -> bool:
  """Whether the compiled kernel can be used (numba importable)."""
  try:
    import numba  # noqa: F401
  except ImportError:
    return False
  return True


_POOL = None
_POOL_LOCK = threading.Lock()


def _workers() -> int:
  try:
    return max(1, len(os.sched_getaffinity(0)))
  except AttributeError:
    return max(1, os.cpu_count() or 1)


def _pool():
  # One pool per process: a forked child does not inherit the threads.
  global _POOL
  with _POOL_LOCK:
    if _POOL is None or _POOL[0] != os.getpid():
      _POOL = (os.getpid(),
               concurrent.futures.ThreadPoolExecutor(_workers(), thread_name_prefix="jaxsafe-qp"))
    return _POOL[1]


def _layout(n: int, m: int):
  """Column ranges of the packed callback arrays (few arrays: each costs a copy
  and some Python on the way through ``pure_callback``)."""
  p = n + m
  vec_in = dict(q=(0, n), lb=(n, 2 * n), ub=(2 * n, 3 * n), h=(3 * n, 3 * n + m),
                row_lo=(3 * n + m, 3 * n + 2 * m), bad=(3 * n + 2 * m, 3 * n + 2 * m + 1))
  mat_out = dict(Pinv=(0, n * n), H=(n * n, n * n + p * p))
  vec_out = dict(u=(0, p), side=(p, 2 * p), values=(2 * p, 3 * p), active=(3 * p, 4 * p),
                 pd=(4 * p, 4 * p + 1), infeasible=(4 * p + 1, 4 * p + 2),
                 iterations=(4 * p + 2, 4 * p + 3), blocking=(4 * p + 3, 4 * p + 4),
                 blocking_side=(4 * p + 4, 4 * p + 5))
  return vec_in, mat_out, vec_out


def _solve_host(P, G, vec_in, *, tol, max_iter, eps, dep_tol):
  """Host side of the callback: flattens the batch, runs the kernel on all cores."""
  dtype = np.asarray(P).dtype
  n = P.shape[-1]
  m = G.shape[-2]
  p = n + m
  batch_shape = P.shape[:-2]
  f64 = lambda a, shape: np.ascontiguousarray(np.asarray(a, np.float64).reshape(shape))
  P = f64(P, (-1, n, n))
  B = P.shape[0]
  G = f64(G, (B, m, n))
  vec_in = f64(vec_in, (B, -1))
  lay_in, lay_mat, lay_vec = _layout(n, m)
  col = lambda a, name, lay: a[:, lay[name][0]:lay[name][1]]
  q, lb, ub, h, row_lo = (col(vec_in, k, lay_in) for k in ("q", "lb", "ub", "h", "row_lo"))
  bad = col(vec_in, "bad", lay_in)[:, 0] != 0
  mat = np.empty((B, n * n + p * p))
  vec = np.empty((B, 4 * p + 5))
  # The kernel writes booleans and counts into scratch, floats into views.
  active = np.empty((B, p), np.bool_)
  pd = np.empty((B,), np.bool_)
  infeasible = np.empty((B,), np.bool_)
  iterations = np.empty((B,), np.int32)
  blocking = np.empty((B,), np.int64)
  Pinv = col(mat, "Pinv", lay_mat).reshape(B, n, n)
  H = col(mat, "H", lay_mat).reshape(B, p, p)
  u, side, values = (col(vec, k, lay_vec) for k in ("u", "side", "values"))
  blocking_side = col(vec, "blocking_side", lay_vec)[:, 0]
  kernel = compiled_kernel(n, m)
  args = (P, q, lb, ub, G, h, row_lo, bad, eps, tol, max_iter, dep_tol, Pinv, H, pd, u, active,
          side, values, infeasible, iterations, blocking, blocking_side)
  # Chunks of the batch on all cores: this thread takes the first (one
  # thread fewer to wake), the pool the others.
  chunks = min(_workers(), max(1, B // _MIN_LANES_PER_WORKER))
  edges = [B * c // chunks for c in range(chunks + 1)]
  futures = [_pool().submit(kernel, edges[c], edges[c + 1], *args) for c in range(1, chunks)]
  kernel(edges[0], edges[1], *args)
  for f in futures:
    f.result()
  col(vec, "active", lay_vec)[:] = active
  col(vec, "pd", lay_vec)[:, 0] = pd
  col(vec, "infeasible", lay_vec)[:, 0] = infeasible
  col(vec, "iterations", lay_vec)[:, 0] = iterations
  col(vec, "blocking", lay_vec)[:, 0] = blocking
  return (mat.reshape(batch_shape + mat.shape[1:]).astype(dtype, copy=False),
          vec.reshape(batch_shape + vec.shape[1:]).astype(dtype, copy=False))


def working_set_batch(P, q, lb, ub, G, h, row_lo, bad, *, tol: float, max_iter: int):
  """:func:`jaxsafe.qp.working_set.working_set` for a batch, in one kernel.

  The same computation lane by lane: ``P^{-1}`` by
  :func:`jaxsafe.qp.linalg.spd_inverse`'s Gauss-Jordan (same pivots, same
  definiteness test), a harmless problem on lanes that are ``bad`` or not
  positive definite, the constraint-space data, and the iterations of
  :func:`jaxsafe.qp.dual_active_set.dual_active_set`.

  Args:
    P: (B, n, n) symmetric. q, lb, ub: (B, n). G: (B, m, n). h, row_lo: (B, m),
      the rows ``row_lo <= G x <= h``.
    bad: (B,) bool, lanes whose data failed the layer's screening.
    tol: scaled violation counted as satisfied. max_iter: most changes.

  Returns:
    :class:`jaxsafe.qp.lane.WorkingSet`, batched, floats in the input
    dtype (computed in float64).
  """
  dtype = P.dtype
  B, n = q.shape
  m = G.shape[1]
  p = n + m
  eps = float(jnp.finfo(dtype).eps)
  _, lay_mat, lay_vec = _layout(n, m)
  vec_in = jnp.concatenate([q, lb, ub, h, row_lo, bad.astype(dtype)[:, None]], axis=1)
  shapes = (jax.ShapeDtypeStruct((B, n * n + p * p), dtype),
            jax.ShapeDtypeStruct((B, 4 * p + 5), dtype))
  host = functools.partial(_solve_host, tol=float(tol), max_iter=int(max_iter), eps=eps,
                           dep_tol=10 * p * eps)
  mat, vec = jax.pure_callback(host, shapes, P, G, vec_in, vmap_method="broadcast_all")
  col = lambda a, name, lay: a[:, lay[name][0]:lay[name][1]]
  flag = lambda name: col(vec, name, lay_vec)[:, 0] != 0
  return WorkingSet(
      inverse=col(mat, "Pinv", lay_mat).reshape(B, n, n),
      H=col(mat, "H", lay_mat).reshape(B, p, p),
      positive_definite=flag("pd"), u=col(vec, "u", lay_vec),
      active=col(vec, "active", lay_vec) != 0, side=col(vec, "side", lay_vec),
      infeasible=flag("infeasible"),
      iterations=col(vec, "iterations", lay_vec)[:, 0].astype(jnp.int32),
      values=col(vec, "values", lay_vec),
      blocking=col(vec, "blocking", lay_vec)[:, 0].astype(jnp.int32),
      blocking_side=col(vec, "blocking_side", lay_vec)[:, 0])
