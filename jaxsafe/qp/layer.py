"""The QP layer: exact, batched (vmap), differentiable (implicit, custom_jvp).

::

    min_x 1/2 x^T P x + q^T x   s.t.  lb <= x <= ub,  G x <= h

``P`` symmetric positive definite, ``n`` small (1..~12), a few rows ``G``.
:func:`solve_least_squares` is the damped least-squares form of the control
law (2)-(3) of Rubrecht et al. (2012): ``P = A^T A + lambda I``,
``q = -A^T b``.

Method. (1) Input screening: non-finite data, an empty box or a row with
``h = -inf`` is reported before any iteration (the lane then runs on a
harmless dummy problem). (2) ``P^{-1}`` by Gauss-Jordan, whose pivots (the
Cholesky pivots) decide positive definiteness.
(3) Goldfarb-Idnani dual active-set iterations
(:mod:`jaxsafe.qp.dual_active_set`) find the working set, or prove
infeasibility, in at most ``max_iter`` changes. Steps (2)-(3) of a batch run
in XLA or, on CPU by default, in one compiled kernel
(:mod:`jaxsafe.qp.working_set`, :mod:`jaxsafe.qp.native`); the rest is XLA
on the original data either way, so the KKT check (5) is independent of the
kernel. (4) The minimizer on that
working set: variables held at a bound are set to it exactly, so
``lb <= x <= ub`` holds to the last bit where a bound is active; free
variables are ``x0 - P^{-1} C^T u`` (box only) or, with rows, the solution of
the reduced KKT system (:mod:`jaxsafe.qp.kkt`) with one refinement step.
(5) A KKT check decides ``SOLVED``; otherwise ``x`` is NaN.

Accuracy (tested against quadprog on 10^4 random problems, n = 2..12, random
active sets, cond(P) up to ~1e3): float64 ``|x - x*|_inf <= 1e-8`` (observed
~1e-13); float32 ``|x - x*|_inf <= 1e-4 (1 + |x*|_inf)`` box-only and
``5e-3 (1 + |x*|_inf)`` with rows. In float32 with rows about 0.3% of such
random problems end NOT_CONVERGED (the working set found in float32 fails the
KKT check) rather than SOLVED with a larger error.

Derivatives. ``x`` is differentiated by the implicit function theorem on the
final working set A: bounds and rows in it are held as equalities. The
tangent map is ``dx = P^{-1} r - M H (M^T r - dd_A + dC_A x)`` with
``r = -dq - dP x - dC^T u``, ``M = P^{-1} C^T`` and ``H = (C_A P^{-1}
C_A^T)^{-1}`` kept by the iterations: a few matrix-vector products, no new
factorization. It is a ``custom_jvp``, so forward mode (``jax.jvp``,
``jax.jacfwd``) and reverse mode (``jax.grad``, ``jax.vjp``, by JAX's
transposition of the same linear map) both work, and agree. Exact where the working set is locally stable (strict
complementarity). Convention at degenerate points (a weakly active constraint,
i.e. active with zero multiplier): the constraint is treated as held if and
only if it is in the solver's final working set, so the result is the
derivative of the problem with that constraint as an equality; this is one
element of the Clarke generalized Jacobian and equals the one-sided
derivative for perturbations that keep the constraint active. Where
``lb_i == ub_i`` the solution moves with the mean of the two, so the
derivative with respect to the common value is split in halves between
``lb_i`` and ``ub_i``. Lanes whose status is not ``SOLVED`` get zero
derivatives. Multipliers and residuals are not differentiated.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import _checks
from jaxsafe.qp import kkt, working_set
from jaxsafe.qp.lane import sanitize
from jaxsafe.qp.schedule import batch_schedule
from jaxsafe.qp.status import QPSolution, QPStatus, status_message

__all__ = ["solve_qp", "solve_least_squares", "default_tolerances"]


def default_tolerances(dtype):
  """Default ``(tol, kkt_tol)`` for a float dtype.

  ``tol``: scaled violation under which the active-set iterations count a row
  as satisfied. ``kkt_tol``: largest scaled KKT residual accepted as SOLVED.
  """
  if jnp.finfo(dtype).bits >= 64:
    return 1e-12, 1e-9
  return 1e-5, 1e-4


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
  max_iter, tol, kkt_tol, schedule = options
  n = P.shape[0]
  m = G.shape[0]
  P = 0.5 * (P + P.T)

  # (1) Screening. Bounds and h may be infinite, never NaN.
  nonfinite = ~(jnp.all(jnp.isfinite(P)) & jnp.all(jnp.isfinite(q))
                & jnp.all(jnp.isfinite(G)) & ~jnp.any(jnp.isnan(lb))
                & ~jnp.any(jnp.isnan(ub)) & ~jnp.any(jnp.isnan(h)))
  empty_box = jnp.any(~(lb <= ub) | (lb == jnp.inf) | (ub == -jnp.inf))
  impossible_row = jnp.any(h == -jnp.inf)
  bad = nonfinite | empty_box | impossible_row

  # (2)-(3) P^{-1} by Gauss-Jordan, whose pivots decide positive
  # definiteness (non-finite P fails it too: NaN pivots compare false), and
  # the working set by dual active-set iterations in constraint space.
  # Lanes that fail either test run on a harmless dummy problem; P itself is
  # left as given: the KKT check and the rows' recompute read it, and a dummy
  # lane's status is already decided by the flags (its x is NaN either way).
  ws = working_set.working_set(P, q, lb, ub, G, h, bad, tol=tol, max_iter=max_iter,
                               schedule=schedule)
  pd = ws.positive_definite
  q, lb, ub, G, h = sanitize(bad | ~pd, q, lb, ub, G, h)
  Pinv = ws.inverse

  # (4) Minimizer on the working set, x = x0 - P^{-1} C^T u, recomputed from
  # the multipliers (no accumulated drift); held bounds are set exactly.
  M = jnp.concatenate([Pinv, Pinv @ G.T], axis=1) if m else Pinv   # (n, p) P^{-1} C^T
  u = jnp.where(ws.active, ws.u, 0)
  at_bound = jnp.where(ws.active[:n], ws.side[:n], 0).astype(jnp.int32)
  rows = ws.active[n:]
  x_b = jnp.where(at_bound > 0, ub, jnp.where(at_bound < 0, lb, 0))
  if m:
    # With rows, W mixes P^{-1} and G: recompute the minimizer on the working
    # set from the reduced KKT system (backward stable; matters in float32).
    r1 = -(q + P @ x_b)
    r2 = jnp.where(rows, h - G @ x_b, 0)
    free = at_bound == 0
    x_f, mu, solve_ok = kkt.reduced_kkt_solve(P, G, free, rows, r1, r2)
    # One step of iterative refinement: the Schur complement is formed as a
    # product (its condition is squared), which costs digits in float32.
    e1 = jnp.where(free, r1 - P @ x_f - G.T @ mu, 0)
    e2 = jnp.where(rows, r2 - G @ x_f, 0)
    dx, dmu, _ = kkt.reduced_kkt_solve(P, G, free, rows, e1, e2)
    x_f, mu = x_f + dx, mu + dmu
    x = x_b + x_f
    z = jnp.where(at_bound == 0, 0, -(P @ x + q + G.T @ mu))
    u = jnp.concatenate([z, mu])
  else:
    # Box only: C = I, so the iterations' last values v0 - W u (computed from
    # the multipliers, no drift) are x.
    x = jnp.where(at_bound != 0, x_b, ws.values[:n])
    z = u[:n]
    mu = u[n:]
    solve_ok = jnp.asarray(True)

  # (5) KKT check decides the status.
  res = kkt.kkt_residuals(P, q, lb, ub, G, h, x, z, mu, at_bound)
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
  saved = (Pinv, M, ws.H, jnp.where(solved, x, 0), jnp.where(solved, u, 0), at_bound,
           solved, lb == ub)
  return sol, saved


@functools.partial(jax.custom_jvp, nondiff_argnums=(6,))
def _solve(P, q, lb, ub, G, h, options):
  return _forward(P, q, lb, ub, G, h, options)[0]


def _zero_tangent(value):
  if jnp.issubdtype(value.dtype, jnp.inexact):
    return jnp.zeros_like(value)
  return np.zeros(value.shape, jax.dtypes.float0)


@_solve.defjvp
def _solve_jvp(options, primals, tangents):
  """Implicit differentiation on the working set A (rows ``C_A x = d_A`` held).

  On A, ``P x + q + C_A^T u_A = 0`` and ``C_A x = d_A``. Differentiating:
  ``dx = P^{-1} r - M du`` with ``r = -dq - dP x - dC^T u``, ``M = P^{-1} C^T``
  and ``du = H (M^T r - d_rhs)``, ``d_rhs = dd - dC x``, ``H = (W_AA)^{-1}``
  kept by the iterations (zero off A). Linear in the tangents and built from
  matrix-vector products, so JAX transposes it for reverse mode (``grad``,
  ``vjp``) and uses it as is for forward mode (``jvp``, ``jacfwd``).
  """
  sol, (Pinv, M, H, x, u, at_bound, solved, equality) = _forward(*primals, options)
  dP, dq, dlb, dub, dG, dh = tangents
  n = Pinv.shape[0]
  r = -dq - (0.5 * (dP + dP.T)) @ x - dG.T @ u[n:]
  # Held bound values: a fixed variable (lb == ub) moves with the mean of
  # the two, so its derivative splits in halves between lb and ub.
  d_bound = jnp.where(equality, 0.5 * (dlb + dub),
                      jnp.where(at_bound > 0, dub, jnp.where(at_bound < 0, dlb, 0)))
  d_rhs = jnp.concatenate([d_bound, dh - dG @ x])
  du = H @ (M.T @ r - d_rhs)
  dx = jnp.where(solved, Pinv @ r - M @ du, 0)
  tangent = jax.tree_util.tree_map(_zero_tangent, sol)._replace(x=dx)
  return sol, tangent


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
             throw: bool = False, schedule: str = "auto") -> QPSolution:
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
    schedule: how a ``jax.vmap`` of this function runs steps (2)-(3) of its
      lanes: ``"lockstep"`` (every lane until the slowest is done),
      ``"compact"`` (finished lanes leave, waiting ones take their place;
      :mod:`jaxsafe.lanes`), ``"native"`` (each lane's loop to its end in a
      compiled CPU kernel, :mod:`jaxsafe.qp.native`; a host callback, so the
      program cannot be exported) or ``"auto"`` (native on CPU for batches of
      128 or more, lockstep otherwise and on GPU). Only the speed differs
      (and, in float32, the native kernel's float64 working-set search).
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
  # --- argument checks (issue 12; jaxsafe._checks): dtypes and options before tracing ---
  _checks.qp_arguments("solve_qp", dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h), max_iter=max_iter,
                       tol=tol, kkt_tol=kkt_tol)
  # --- end of argument checks ---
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
             float(d_tol if tol is None else tol), float(d_kkt if kkt_tol is None else kkt_tol),
             schedule)
  batch_schedule(schedule, 1)  # validates the name before tracing further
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
  # --- argument checks (issue 12; jaxsafe._checks): dtypes and damping before tracing ---
  _checks.qp_arguments("solve_least_squares", dict(A=A, b=b, lb=lb, ub=ub, G=G, h=h),
                       damping=damping)
  # --- end of argument checks ---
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
