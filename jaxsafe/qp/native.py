"""P^{-1} and the dual active-set iterations as a compiled CPU kernel, lane by lane.

XLA runs a batched ``while_loop`` as array operations over all the lanes it
steps: on CPU each operation on ``(lanes, p)`` shapes costs about a
microsecond however few lanes are left, and a step of
:func:`jaxsafe.qp.dual_active_set._step` is some thirty of them. This module
runs steps (2)-(3) of the layer (:mod:`jaxsafe.qp.working_set`: the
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


def _njit(fn, **kwargs):
  import numba
  try:
    return numba.njit(nogil=True, error_model="numpy", cache=True, **kwargs)(fn)
  except RuntimeError:  # no writable cache location: compile in memory
    return numba.njit(nogil=True, error_model="numpy", cache=False, **kwargs)(fn)


@functools.lru_cache(maxsize=None)
def _kernel(n: int, m: int):
  """Compiled ``solve_lanes`` for problems with ``n`` variables and ``m`` rows."""
  p = n + m

  def solve_lanes(start, stop, P, q, lb, ub, G, h, bad, eps, tol, max_iter, dep_tol,
                  Pinv, H, pd, u, active, side, v, infeasible, iterations):
    """Lanes start..stop: P^{-1} as linalg.spd_inverse, the constraint-space
    data as working_set._working_set_xla builds it, then the iterations."""
    row = np.empty(n)
    col = np.empty(n)
    qs = np.empty(n)
    Gs = np.empty((m, n))
    W = np.empty((p, p))
    v0 = np.empty(p)
    lo = np.empty(p)
    up = np.empty(p)
    rn = np.empty(p)
    eq = np.empty(p, np.bool_)
    thr = np.empty(p)
    r = np.empty(p)
    g = np.empty(p)
    held = np.empty(p, np.int64)
    for k in range(start, stop):
      # Gauss-Jordan without pivoting in W's leading block (as
      # linalg.spd_inverse); its pivots decide definiteness.
      diag_max = 0.0
      for a in range(n):
        diag_max = max(diag_max, abs(P[k, a, a]))
        for b in range(n):
          W[a, b] = P[k, a, b]
      floor = 100 * n * eps * diag_max
      ok = diag_max > 0
      for c in range(n):
        piv = W[c, c]
        if not piv > floor:
          ok = False
          piv = 1.0
        inv = 1.0 / piv
        for b in range(n):
          row[b] = W[c, b] * inv
          col[b] = W[b, c]
        row[c] = inv
        col[c] = -1.0
        for b in range(n):
          W[c, b] = 0.0
          W[b, c] = 0.0
        for a in range(n):
          ca = col[a]
          for b in range(n):
            W[a, b] -= ca * row[b]
      pd[k] = ok
      dummy = bad[k] or not ok
      # A lane with bad data or an indefinite P runs on a harmless problem
      # (the values of working_set.sanitize). lo, up: row bounds of [I; G].
      if dummy:
        for a in range(n):
          qs[a] = 0.0
          lo[a] = -1.0
          up[a] = 1.0
          for b in range(n):
            W[a, b] = 1.0 if a == b else 0.0
        for i in range(m):
          up[n + i] = 1.0
          for b in range(n):
            Gs[i, b] = 0.0
      else:
        for a in range(n):
          qs[a] = q[k, a]
          lo[a] = lb[k, a]
          up[a] = ub[k, a]
        for i in range(m):
          up[n + i] = h[k, i]
          for b in range(n):
            Gs[i, b] = G[k, i, b]
      for a in range(n):
        acc = 0.0
        for b in range(n):
          w_ab = W[a, b]
          Pinv[k, a, b] = w_ab
          acc += w_ab * qs[b]
        v0[a] = -acc                  # x0 = -P^{-1} q
        for i in range(m):
          acc = 0.0
          for b in range(n):
            acc += W[a, b] * Gs[i, b]
          W[a, n + i] = acc           # P^{-1} G^T
          W[n + i, a] = acc
      for i in range(m):
        for i2 in range(m):
          acc = 0.0
          for b in range(n):
            acc += Gs[i, b] * W[b, n + i2]
          W[n + i, n + i2] = acc      # G P^{-1} G^T
      for a in range(n):
        rn[a] = 1.0
        eq[a] = lo[a] == up[a]
      for i in range(m):
        acc = 0.0
        sq = 0.0
        for b in range(n):
          acc += Gs[i, b] * v0[b]
          sq += Gs[i, b] * Gs[i, b]
        v0[n + i] = acc               # G x0
        lo[n + i] = -np.inf
        norm = np.sqrt(sq)
        rn[n + i] = norm if norm > 0 else 1.0
        eq[n + i] = False
      for i in range(p):
        mag = abs(up[i]) if np.isfinite(up[i]) else (abs(lo[i]) if np.isfinite(lo[i]) else 0.0)
        thr[i] = tol * (rn[i] + mag)
      # The steps of dual_active_set._step.
      for a in range(p):
        u[k, a] = 0.0
        active[k, a] = False
        side[k, a] = 1.0
        v[k, a] = v0[a]
        for b in range(p):
          H[k, a, b] = 0.0
      infeasible[k] = False
      it = 0
      j = -1
      sj = 1.0
      n_held = 0
      while it < max_iter:
        if j < 0:
          # Most violated row not in the working set (scaled; first index on
          # ties, as jnp.argmax). None: converged. (Checked here only: at the
          # start and after each full step, where _step also checks.)
          best = -np.inf
          for i in range(p):
            if not active[k, i]:
              c = (max(v[k, i] - up[i], lo[i] - v[k, i]) - thr[i]) / rn[i]
              if c > best:
                best = c
                j = i
          if best <= 0:
            break
          sj = 1.0 if 2 * v[k, j] - up[j] - lo[j] > 0 else -1.0
        # Direction: raise u_j by sj while the working set stays satisfied.
        # H, r and u vanish off the working set (and j): the loops run over
        # `held` (its rows, ascending) only, adding exactly the nonzero terms
        # of _step's dense products.
        for a in range(p):
          r[a] = 0.0
        for ia in range(n_held):
          a = held[ia]
          acc = 0.0
          for ib in range(n_held):
            b = held[ib]
            acc += H[k, a, b] * W[b, j]
          r[a] = acc
        w_jj = W[j, j]
        wr = 0.0
        wr_abs = 0.0
        for ia in range(n_held):
          a = held[ia]
          term = W[a, j] * r[a]
          wr += term
          wr_abs += abs(term)
        schur = w_jj - wr
        viol_j = sj * v[k, j] - (up[j] if sj > 0 else -lo[j])
        dependent = (schur <= dep_tol * (w_jj + wr_abs)) or (n_held >= n)
        t_full = np.inf if dependent else max(viol_j, 0.0) / schur
        # Ratio test over the held rows whose multiplier shrinks (du = -sj r).
        t_part = np.inf
        drop = -1
        for ia in range(n_held):
          a = held[ia]
          du_a = -sj * r[a]
          if not eq[a] and side[k, a] * du_a < 0:
            ratio = max(side[k, a] * u[k, a], 0.0) / (-side[k, a] * du_a)
            if ratio < t_part:
              t_part = ratio
              drop = a
        if t_full == np.inf and t_part == np.inf:
          infeasible[k] = True   # j depends on the working set, no partial step
          break
        partial = t_part < t_full
        t = min(t_full, t_part)
        for ia in range(n_held):
          a = held[ia]
          u[k, a] += t * (-sj * r[a])
        u[k, j] += t * sj
        # H update, one rank-one term (as _step): bordering when j joins
        # (g = r - e_j, coefficient 1 / schur), Schur downdate when row
        # `drop` leaves (g = H[:, drop], coefficient -1 / H[drop, drop]).
        if partial:
          u[k, drop] = 0.0
          pivot = -H[k, drop, drop]
          for ia in range(n_held):
            a = held[ia]
            g[a] = H[k, a, drop]
        else:
          pivot = schur
          for ia in range(n_held):
            a = held[ia]
            g[a] = r[a]
          g[j] = -1.0
          # j joins: insert it into `held`, keeping the rows ascending.
          pos = n_held
          while pos > 0 and held[pos - 1] > j:
            held[pos] = held[pos - 1]
            pos -= 1
          held[pos] = j
          n_held += 1
        if pivot != 0:
          coef = 1.0 / pivot
          for ia in range(n_held):
            a = held[ia]
            ga = coef * g[a]
            for ib in range(n_held):
              b = held[ib]
              H[k, a, b] += ga * g[b]
        if partial:
          for ia in range(n_held):
            a = held[ia]
            H[k, a, drop] = 0.0
            H[k, drop, a] = 0.0
          active[k, drop] = False
          # drop leaves `held`
          pos = 0
          while held[pos] != drop:
            pos += 1
          for ia in range(pos, n_held - 1):
            held[ia] = held[ia + 1]
          n_held -= 1
        else:
          active[k, j] = True
          side[k, j] = sj
        it += 1
        # Constraint values recomputed from the multipliers (no drift); u is
        # nonzero on `held` and, after a partial step, on j.
        for a in range(p):
          acc = v0[a]
          for ib in range(n_held):
            b = held[ib]
            acc -= W[a, b] * u[k, b]
          if partial:
            acc -= W[a, j] * u[k, j]
          v[k, a] = acc
        if not partial:
          j = -1
      iterations[k] = it

  return _njit(solve_lanes)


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
                bad=(3 * n + m, 3 * n + m + 1))
  mat_out = dict(Pinv=(0, n * n), H=(n * n, n * n + p * p))
  vec_out = dict(u=(0, p), side=(p, 2 * p), values=(2 * p, 3 * p), active=(3 * p, 4 * p),
                 pd=(4 * p, 4 * p + 1), infeasible=(4 * p + 1, 4 * p + 2),
                 iterations=(4 * p + 2, 4 * p + 3))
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
  q, lb, ub, h = (col(vec_in, k, lay_in) for k in ("q", "lb", "ub", "h"))
  bad = col(vec_in, "bad", lay_in)[:, 0] != 0
  mat = np.empty((B, n * n + p * p))
  vec = np.empty((B, 4 * p + 3))
  # The kernel writes booleans and counts into scratch, floats into views.
  active = np.empty((B, p), np.bool_)
  pd = np.empty((B,), np.bool_)
  infeasible = np.empty((B,), np.bool_)
  iterations = np.empty((B,), np.int32)
  Pinv = col(mat, "Pinv", lay_mat).reshape(B, n, n)
  H = col(mat, "H", lay_mat).reshape(B, p, p)
  u, side, values = (col(vec, k, lay_vec) for k in ("u", "side", "values"))
  kernel = _kernel(n, m)
  args = (P, q, lb, ub, G, h, bad, eps, tol, max_iter, dep_tol, Pinv, H, pd, u, active,
          side, values, infeasible, iterations)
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
  return (mat.reshape(batch_shape + mat.shape[1:]).astype(dtype, copy=False),
          vec.reshape(batch_shape + vec.shape[1:]).astype(dtype, copy=False))


def working_set_batch(P, q, lb, ub, G, h, bad, *, tol: float, max_iter: int):
  """:func:`jaxsafe.qp.working_set.working_set` for a batch, in one kernel.

  The same computation lane by lane: ``P^{-1}`` by
  :func:`jaxsafe.qp.linalg.spd_inverse`'s Gauss-Jordan (same pivots, same
  definiteness test), a harmless problem on lanes that are ``bad`` or not
  positive definite, the constraint-space data, and the iterations of
  :func:`jaxsafe.qp.dual_active_set.dual_active_set`.

  Args:
    P: (B, n, n) symmetric. q, lb, ub: (B, n). G: (B, m, n). h: (B, m).
    bad: (B,) bool, lanes whose data failed the layer's screening.
    tol: scaled violation counted as satisfied. max_iter: most changes.

  Returns:
    :class:`jaxsafe.qp.working_set.WorkingSet`, batched, floats in the input
    dtype (computed in float64).
  """
  from jaxsafe.qp.working_set import WorkingSet
  dtype = P.dtype
  B, n = q.shape
  m = G.shape[1]
  p = n + m
  eps = float(jnp.finfo(dtype).eps)
  _, lay_mat, lay_vec = _layout(n, m)
  vec_in = jnp.concatenate([q, lb, ub, h, bad.astype(dtype)[:, None]], axis=1)
  shapes = (jax.ShapeDtypeStruct((B, n * n + p * p), dtype),
            jax.ShapeDtypeStruct((B, 4 * p + 3), dtype))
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
      values=col(vec, "values", lay_vec))
