"""The compiled per-lane kernel of :mod:`jaxsafe.qp.native` (numba source).

Steps (2)-(3) of the layer for lanes ``start..stop`` of a batch, with the
same choices in the same order as the XLA path: ``P^{-1}`` as
:func:`jaxsafe.qp.linalg.spd_inverse`, the constraint-space data as
:mod:`jaxsafe.qp.working_set` builds it, the dummy problem of
:func:`jaxsafe.qp.lane.sanitize`, then the steps of
:mod:`jaxsafe.qp.dual_active_set` (rows ``row_lo <= G x <= h``, equality
rows never dropped; the blocking row of an infeasible verdict is returned
for the Farkas ray of :mod:`jaxsafe.qp.certificate`). Compiled on first use for each size
``(n, m)`` and cached on disk by numba where it can write.
"""

from __future__ import annotations

import functools

import numpy as np

from jaxsafe.qp.lane import DUMMY_BOX, DUMMY_H

__all__ = ["compiled_kernel"]


def _njit(fn, **kwargs):
  import numba
  try:
    return numba.njit(nogil=True, error_model="numpy", cache=True, **kwargs)(fn)
  except RuntimeError:  # no writable cache location: compile in memory
    return numba.njit(nogil=True, error_model="numpy", cache=False, **kwargs)(fn)


@functools.lru_cache(maxsize=None)
def compiled_kernel(n: int, m: int):
  """Compiled ``solve_lanes`` for problems with ``n`` variables and ``m`` rows."""
  p = n + m

  def solve_lanes(start, stop, P, q, lb, ub, G, h, hl, bad, eps, tol, max_iter, dep_tol,
                  Pinv, H, pd, u, active, side, v, infeasible, iterations, blocking,
                  blocking_side):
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
          lo[a] = -DUMMY_BOX
          up[a] = DUMMY_BOX
          for b in range(n):
            W[a, b] = 1.0 if a == b else 0.0
        for i in range(m):
          up[n + i] = DUMMY_H
          lo[n + i] = -np.inf
          for b in range(n):
            Gs[i, b] = 0.0
      else:
        for a in range(n):
          qs[a] = q[k, a]
          lo[a] = lb[k, a]
          up[a] = ub[k, a]
        for i in range(m):
          up[n + i] = h[k, i]
          lo[n + i] = hl[k, i]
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
        norm = np.sqrt(sq)
        rn[n + i] = norm if norm > 0 else 1.0
        eq[n + i] = lo[n + i] == up[n + i]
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
      blocking[k] = -1
      blocking_side[k] = 1.0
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
          blocking[k] = j
          blocking_side[k] = sj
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
