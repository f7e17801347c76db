"""The QP layer: exact, batched (vmap), differentiable (implicit, custom_vjp).

::

    min_x 1/2 x^T P x + q^T x   s.t.  lb <= x <= ub,  G x <= h

``P`` symmetric positive definite, ``n`` small (1..~12), a few rows ``G``.
:func:`solve_least_squares` is the damped least-squares form of the control
law (2)-(3) of Rubrecht et al. (2012): ``P = A^T A + lambda I``,
``q = -A^T b``.

Method. (1) Input screening: non-finite data, an empty box or a row with
``h = -inf`` is reported before any iteration (the lane then runs on a
harmless dummy problem). (2) A Cholesky of ``P`` decides positive definiteness.
(3) Goldfarb-Idnani dual active-set iterations
(:mod:`jaxsafe.qp.dual_active_set`) find the working set, or prove
infeasibility, in at most ``max_iter`` changes. (4) The minimizer on that
working set is recomputed from the reduced KKT system
(:mod:`jaxsafe.qp.kkt`): variables in the working set are set to their bound
exactly, so ``lb <= x <= ub`` holds to the last bit where a bound is active.
(5) A KKT check decides ``SOLVED``; otherwise ``x`` is NaN.

Derivatives. ``x`` is differentiated by the implicit function theorem on the
final working set: bounds and rows in it are held as equalities and the
reduced KKT system, being symmetric, gives the adjoint with the same two
Cholesky factorizations. Exact where the working set is locally stable (strict
complementarity). Convention at degenerate points (a weakly active constraint,
i.e. active with zero multiplier): the constraint is treated as held if and
only if it is in the solver's final working set, so the result is the
derivative of the problem with that constraint as an equality; this is one
element of the Clarke generalized Jacobian and equals the one-sided
derivative for perturbations that keep the constraint active. Where
``lb_i == ub_i`` the derivative with respect to the common value is split in
halves between ``lb_i`` and ``ub_i``. Lanes whose status is not ``SOLVED``
get zero gradients. Multipliers and residuals are not differentiated.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe.qp import kkt
from jaxsafe.qp import linalg as la
from jaxsafe.qp.dual_active_set import dual_active_set
from jaxsafe.qp.status import QPSolution, QPStatus, status_message

__all__ = ["solve_qp", "solve_least_squares", "default_tolerances"]


def default_tolerances(dtype):
  """Default ``(tol, kkt_tol)`` for a float dtype.

  ``tol``: scaled violation under which the active-set iterations count a row
  as satisfied. ``kkt_tol``: largest scaled KKT residual accepted as SOLVED.
  """
  if jnp.finfo(dtype).bits >= 64:
    return 1e-12, 1e-9
  return 1e-5, 1e-3


def default_max_iter(n: int, m: int) -> int:
  """Default iteration budget: working-set changes for ``n`` bounds, ``m`` rows."""
  return 2 * (n + m) + 8


def _check_shapes(P, q, lb, ub, G, h):
  if P.ndim != 2 or P.shape[0] != P.shape[1]:
    raise ValueError(
        f"solve_qp: P must be a square (n, n) matrix for ONE problem (jax.vmap for "
        f"batches), got shape {P.shape}")
  n = P.shape[0]
  for name, v in (("q", q), ("lb", lb), ("ub", ub)):
    if v.shape != (n,):
      raise ValueError(f"solve_qp: {name} must have shape ({n},) to match P, got {v.shape}")
  if G.ndim != 2 or G.shape[1] != n:
    raise ValueError(f"solve_qp: G must have shape (m, {n}), got {G.shape}")
  if h.shape != (G.shape[0],):
    raise ValueError(f"solve_qp: h must have shape ({G.shape[0]},) to match G, got {h.shape}")


def _forward(P, q, lb, ub, G, h, options):
  max_iter, tol, kkt_tol = options
  n = P.shape[0]
  m = G.shape[0]
  dtype = P.dtype
  eps = jnp.finfo(dtype).eps
  P = 0.5 * (P + P.T)

  # (1) Screening. Bounds and h may be infinite, never NaN.
  nonfinite = ~(jnp.all(jnp.isfinite(P)) & jnp.all(jnp.isfinite(q))
                & jnp.all(jnp.isfinite(G)) & ~jnp.any(jnp.isnan(lb))
                & ~jnp.any(jnp.isnan(ub)) & ~jnp.any(jnp.isnan(h)))
  empty_box = jnp.any(~(lb <= ub) | (lb == jnp.inf) | (ub == -jnp.inf))
  impossible_row = jnp.any(h == -jnp.inf)
  bad = nonfinite | empty_box | impossible_row

  def sanitize(flag, P, q, lb, ub, G, h):
    return (jnp.where(flag, jnp.eye(n, dtype=dtype), P), jnp.where(flag, 0, q),
            jnp.where(flag, -1, lb), jnp.where(flag, 1, ub),
            jnp.where(flag, 0, G), jnp.where(flag, 1, h))

  P, q, lb, ub, G, h = sanitize(bad, P, q, lb, ub, G, h)

  # (2) Positive definiteness of P.
  Pl = la.rows_of(P)
  diag_max = la.max_of([jnp.abs(Pl[i][i]) for i in range(n)])
  _, pd = la.cholesky(Pl, 100 * n * eps * diag_max)
  pd = pd & (diag_max > 0)
  P, q, lb, ub, G, h = sanitize(~pd, P, q, lb, ub, G, h)
  Pl, ql, lbl, ubl = la.rows_of(P), la.entries_of(q), la.entries_of(lb), la.entries_of(ub)
  Gl, hl = la.rows_of(G), la.entries_of(h)
  Lp, _ = la.cholesky(Pl, 0.0)

  # (3) Working set by dual active-set iterations, in constraint space.
  eye = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
  Linv_cols = [la.solve_lower(Lp, [eye[i][j] for i in range(n)]) for j in range(n)]
  # Pinv[i][j] = sum_k Linv[k][i] Linv[k][j]; Linv_cols[j][k] = Linv[k][j].
  Pinv = [[la.dot(Linv_cols[i], Linv_cols[j]) for j in range(n)] for i in range(n)]
  x0 = [-v for v in la.matvec(Pinv, ql)]
  PinvGt = [la.matvec(Pinv, Gl[k]) for k in range(m)]      # PinvGt[k] = P^-1 G_k
  W = [Pinv[i] + [PinvGt[k][i] for k in range(m)] for i in range(n)]
  W += [PinvGt[a] + [la.dot(Gl[b], PinvGt[a]) for b in range(m)] for a in range(m)]
  v0 = x0 + [la.dot(Gl[k], x0) for k in range(m)]
  lo = lbl + [jnp.asarray(-jnp.inf, dtype)] * m
  up = ubl + hl
  g_norm = [jnp.sqrt(la.dot(Gl[k], Gl[k])) for k in range(m)]
  row_norm = [jnp.ones((), dtype)] * n + [jnp.where(g > 0, g, 1.0) for g in g_norm]
  equality = [lbl[i] == ubl[i] for i in range(n)] + [jnp.asarray(False)] * m
  ws = dual_active_set(W, v0, lo, up, row_norm, equality, tol, max_iter)

  # (4) Exact minimizer on the working set.
  at_bound = [jnp.where(ws.active[i], ws.side[i], 0.0) for i in range(n)]
  free = [a == 0 for a in at_bound]
  rows = ws.active[n:]
  x_b = [jnp.where(at_bound[i] > 0, ubl[i], jnp.where(at_bound[i] < 0, lbl[i], 0.0))
         for i in range(n)]
  Pxb = la.matvec(Pl, x_b)
  r1 = [-(ql[i] + Pxb[i]) for i in range(n)]
  r2 = [jnp.where(rows[k], hl[k] - la.dot(Gl[k], x_b), 0.0) for k in range(m)]
  x_f, mu, solve_ok = kkt.reduced_kkt_solve(Pl, Gl, free, rows, r1, r2)
  x = [x_b[i] + x_f[i] for i in range(n)]
  Px = la.matvec(Pl, x)
  Gmu = la.matvec_transposed(Gl, mu, n) if m else [0.0] * n
  z = [jnp.where(free[i], 0.0, -(Px[i] + ql[i] + Gmu[i])) for i in range(n)]

  # (5) KKT check decides the status.
  res = kkt.kkt_residuals(Pl, ql, lbl, ubl, Gl, hl, x, z, mu, at_bound)
  kkt_ok = solve_ok & (res.primal <= kkt_tol) & (res.dual <= kkt_tol)
  status = jnp.where(
      nonfinite, QPStatus.NONFINITE_INPUT,
      jnp.where(empty_box, QPStatus.INFEASIBLE_BOUNDS,
                jnp.where(impossible_row, QPStatus.INFEASIBLE,
                          jnp.where(~pd, QPStatus.NOT_POSITIVE_DEFINITE,
                                    jnp.where(ws.infeasible, QPStatus.INFEASIBLE,
                                              jnp.where(kkt_ok, QPStatus.SOLVED,
                                                        QPStatus.NOT_CONVERGED))))))
  status = status.astype(jnp.int32)
  solved = status == QPStatus.SOLVED
  x = la.to_array(x, dtype)
  mu = la.to_array(mu, dtype)
  z = la.to_array(z, dtype)
  at_bound = la.to_array(at_bound, dtype).astype(jnp.int32)
  rows = la.to_array(rows, bool) if m else jnp.zeros((0,), bool)
  sol = QPSolution(
      x=jnp.where(solved, x, jnp.nan),
      status=status,
      bound_multipliers=jnp.where(solved, z, jnp.nan),
      row_multipliers=jnp.where(solved, mu, jnp.nan),
      active_bounds=at_bound,
      active_rows=rows,
      primal_residual=res.primal,
      dual_residual=res.dual,
      iterations=ws.iterations)
  saved = (P, G, jnp.where(solved, x, 0), jnp.where(solved, mu, 0), at_bound, rows,
           solved, lb == ub)
  return sol, saved


@functools.partial(jax.custom_vjp, nondiff_argnums=(6,))
def _solve(P, q, lb, ub, G, h, options):
  return _forward(P, q, lb, ub, G, h, options)[0]


def _solve_fwd(P, q, lb, ub, G, h, options):
  return _forward(P, q, lb, ub, G, h, options)


def _solve_bwd(options, saved, cotangent):
  del options
  P, G, x, mu, at_bound, rows, solved, equality = saved
  n = P.shape[0]
  m = G.shape[0]
  dtype = P.dtype
  free = at_bound == 0
  xbar = jnp.where(solved, jnp.nan_to_num(cotangent.x), 0)
  # Adjoint: K [a; a_mu] = [xbar_F; 0] with the reduced KKT matrix K.
  Pl, Gl = la.rows_of(P), la.rows_of(G)
  a, a_mu, _ = kkt.reduced_kkt_solve(
      Pl, Gl, la.entries_of(free), la.entries_of(rows) if m else [],
      la.entries_of(xbar), [jnp.zeros((), dtype)] * m)
  a = la.to_array(a, dtype)
  a_mu = la.to_array(a_mu, dtype)
  P_bar = -0.5 * (jnp.outer(a, x) + jnp.outer(x, a))
  q_bar = -a
  G_bar = -(jnp.outer(mu, a) + jnp.outer(a_mu, x))
  h_bar = a_mu
  held = jnp.where(free, 0, xbar - (P @ a + G.T @ a_mu))
  lb_bar = jnp.where(equality, 0.5 * held, jnp.where(at_bound < 0, held, 0))
  ub_bar = jnp.where(equality, 0.5 * held, jnp.where(at_bound > 0, held, 0))
  return P_bar, q_bar, lb_bar, ub_bar, G_bar, h_bar


_solve.defvjp(_solve_fwd, _solve_bwd)


def _raise_on_failure(status):
  status = np.asarray(status)
  bad = np.flatnonzero(status.reshape(-1) != QPStatus.SOLVED)
  if bad.size:
    first = int(bad[0])
    code = int(status.reshape(-1)[first])
    where = f" (batch element {first} of {status.size}, {bad.size} failed)" if status.ndim else ""
    raise ValueError(f"solve_qp: {status_message(code)}{where}")


def solve_qp(P, q, lb=None, ub=None, G=None, h=None, *, max_iter: int | None = None,
             tol: float | None = None, kkt_tol: float | None = None,
             throw: bool = False) -> QPSolution:
  """Solves one box- and row-constrained convex QP exactly.

  ``min 1/2 x^T P x + q^T x  s.t.  lb <= x <= ub,  G x <= h``.

  Written for ONE problem: ``jax.vmap`` it for batches (the iteration loop
  then runs until every lane is done, at most ``max_iter`` changes). Works
  under ``jit``, in float32 and float64 (the dtype of ``P``/``q``).

  Args:
    P: (n, n) symmetric positive definite matrix (its symmetric part is used).
    q: (n,) linear term.
    lb, ub: (n,) bounds, may be -inf / +inf; None for no bound.
    G: (m, n) rows of ``G x <= h`` (m small, may be 0); None for none.
    h: (m,) right-hand side; ``+inf`` disables a row, ``-inf`` is infeasible.
    max_iter: most working-set changes (static); default ``2 (n + m) + 8``.
    tol: scaled violation treated as satisfied in the iterations.
    kkt_tol: largest scaled KKT residual accepted as SOLVED.
      Defaults from :func:`default_tolerances`.
    throw: if True, a status other than SOLVED raises ``ValueError`` (under
      ``jit`` too, through a host callback; the error names the first failed
      batch element). With the default ``False``, check ``status``.

  Returns:
    :class:`QPSolution`; ``x`` is differentiable with respect to P, q, lb,
    ub, G and h (see the module docstring for the convention at degenerate
    points), and NaN unless ``status == QPStatus.SOLVED``.

  Raises:
    ValueError: on inconsistent shapes (at trace time).
  """
  P = jnp.asarray(P)
  q = jnp.asarray(q)
  dtype = jnp.result_type(P, q, jnp.float32)
  if not jnp.issubdtype(dtype, jnp.floating):
    dtype = jnp.float32
  P = P.astype(dtype)
  q = q.astype(dtype)
  n = P.shape[-1] if P.ndim else 0
  lb = jnp.full((n,), -jnp.inf, dtype) if lb is None else jnp.asarray(lb, dtype)
  ub = jnp.full((n,), jnp.inf, dtype) if ub is None else jnp.asarray(ub, dtype)
  if (G is None) != (h is None):
    raise ValueError("solve_qp: give both G and h, or neither")
  G = jnp.zeros((0, n), dtype) if G is None else jnp.asarray(G, dtype)
  h = jnp.zeros((0,), dtype) if h is None else jnp.asarray(h, dtype)
  _check_shapes(P, q, lb, ub, G, h)
  d_tol, d_kkt = default_tolerances(dtype)
  options = (int(default_max_iter(n, G.shape[0]) if max_iter is None else max_iter),
             float(d_tol if tol is None else tol), float(d_kkt if kkt_tol is None else kkt_tol))
  sol = _solve(P, q, lb, ub, G, h, options)
  if throw:
    jax.debug.callback(_raise_on_failure, sol.status)
  return sol


def solve_least_squares(A, b, lb=None, ub=None, damping=0.0, G=None, h=None, **kwargs) -> QPSolution:
  """Damped, constrained least squares, the control law (2)-(3).

  ``min 1/2 |A x - b|^2 + 1/2 damping |x|^2  s.t.  lb <= x <= ub,  G x <= h``
  (one problem; ``jax.vmap`` for batches).

  Args:
    A: (k, n) matrix (e.g. the task Jacobian J_T).
    b: (k,) target (e.g. the desired task velocity).
    lb, ub: (n,) bounds or None.
    damping: scalar lambda >= 0 (differentiable). With ``damping = 0`` and a
      rank-deficient ``A`` the status is NOT_POSITIVE_DEFINITE.
    G, h: optional rows ``G x <= h``.
    **kwargs: passed to :func:`solve_qp`.

  Returns:
    :class:`QPSolution`, differentiable with respect to A, b, damping, lb,
    ub, G and h.
  """
  A = jnp.asarray(A)
  b = jnp.asarray(b)
  dtype = jnp.result_type(A, b, jnp.float32)
  A = A.astype(dtype)
  b = b.astype(dtype)
  if A.ndim != 2 or b.shape != (A.shape[0],):
    raise ValueError(
        f"solve_least_squares: A must be (k, n) and b (k,), got {A.shape} and {b.shape}")
  n = A.shape[1]
  P = A.T @ A + jnp.asarray(damping, dtype) * jnp.eye(n, dtype=dtype)
  q = -A.T @ b
  return solve_qp(P, q, lb, ub, G, h, **kwargs)
