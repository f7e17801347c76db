"""The QP layer: exact, batched (vmap), differentiable (implicit, custom_jvp).

::

    min_x 1/2 x^T P x + q^T x   s.t.  lb <= x <= ub,  G x <= h,  A_eq x = b_eq

``P`` symmetric positive semidefinite, ``n`` small (1..~30), a few rows.
:func:`solve_least_squares` is the damped least-squares form of the control
law (2)-(3) of Rubrecht et al. (2012): ``P = A^T A + lambda I``,
``q = -A^T b``, any ``lambda >= 0``.

Method (:mod:`jaxsafe.qp.forward`). (1) Input screening: non-finite data, an
empty box or an impossible row (``h = -inf``) is reported before any
iteration (the lane then runs on a harmless dummy problem). Then one loop of
attempts (:mod:`jaxsafe.qp.proximal`): (2)-(3) the first try: ``P^{-1}`` by
Gauss-Jordan (its pivots decide positive definiteness) and Goldfarb-Idnani
dual active-set iterations (:mod:`jaxsafe.qp.dual_active_set`) on P itself;
in XLA or, on CPU by default, in one compiled kernel
(:mod:`jaxsafe.qp.working_set`, :mod:`jaxsafe.qp.native`). (4) The minimizer
on that working set, from the original data (:mod:`jaxsafe.qp.minimizer`):
held bounds are set exactly, so ``lb <= x <= ub`` holds to the last bit
where a bound is active. (5) A KKT check on the original data decides
SOLVED; a reported infeasibility counts only with a checked Farkas
certificate (:mod:`jaxsafe.qp.certificate`). (6) A lane that (5) did not
settle (ill-conditioned or singular P, rounding-misled working set, an
uncertified infeasibility) goes on with proximal outer iterations (as
daqp): inner solves with ``P + eps I`` around a moving centre, the
minimizer of the original problem on each working set (a regularized
inverse of the reduced KKT system refined against P from the inner point,
so that its residuals are P's), the same KKT check and certificate. Statuses
are decided by these checks on the original data alone, so the schedules and
jit / eager, which may round differently inside, agree on them. Every loop is
a ``while_loop`` / ``fori_loop`` (no Python unrolling over sizes or
iterations), so the compile time hardly grows with n, m or the budgets.

Accuracy (float64): well-conditioned problems against quadprog on 10^4
random problems, ``|x - x*|_inf <= 1e-8`` (observed ~1e-13); the damped least
squares of a redundant arm, damping 1e-4 down to 0, objective within 1e-9 of
BVLS (observed ~1e-15); random P up to cond 1e12 at least as many solved as
daqp (benchmarks/qp_robustness.py). float32 ``|x - x*|_inf <= 1e-4 (1 +
|x*|_inf)`` box-only and ``5e-3 (1 + |x*|_inf)`` with rows for cond(P) up to
~1e3.

Derivatives. ``x`` is differentiated by the implicit function theorem on the
final working set A: bounds and rows in it are held as equalities. For the
first try's lanes the tangent map is
``dx = P^{-1} r - M H (M^T r - dd_A + dC_A x)`` with
``r = -dq - dP x - dC^T u``, ``M = P^{-1} C^T`` and ``H = (C_A P^{-1}
C_A^T)^{-1}`` kept by the iterations: a few matrix-vector products; for the
proximal lanes the same equations solved as the reduced KKT system of P on A
(least-norm where P is singular on the free variables). It is a
``custom_jvp``, so forward mode (``jax.jvp``, ``jax.jacfwd``) and reverse
mode (``jax.grad``, ``jax.vjp``, by JAX's transposition of the same linear
map) both work, and agree. Exact where the working set is locally stable
(strict complementarity). Convention at degenerate points (a weakly active
constraint, i.e. active with zero multiplier): the constraint is treated as
held if and only if it is in the solver's final working set, so the result
is the derivative of the problem with that constraint as an equality; this
is one element of the Clarke generalized Jacobian and equals the one-sided
derivative for perturbations that keep the constraint active. Where
``lb_i == ub_i`` the solution moves with the mean of the two, so the
derivative with respect to the common value is split in halves between
``lb_i`` and ``ub_i``. Equality rows are always held: ``dx/db_eq`` is exact.
Lanes whose status is not ``SOLVED`` get zero derivatives. Multipliers and
residuals are not differentiated.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.qp import forward as forward_mod
from jaxsafe.qp import kkt, minimizer, proximal
from jaxsafe.qp.schedule import any_lane, batch_schedule
from jaxsafe.qp.status import QPSolution, QPStatus, status_message

__all__ = ["solve_qp", "solve_least_squares", "default_tolerances", "default_max_outer"]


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


def default_max_outer(n: int, m: int) -> int:
  """Default budget of proximal outer iterations (each one inner solve).

  100: nearly singular P (rank n - 2, 1e-13 I) needed up to ~60 in the
  robustness classes; settled lanes of a batch cost no inner steps.
  """
  return 100


def _check_shapes(P, q, lb, ub, G, h, names=("G", "h")):
  if P.ndim != 2 or P.shape[0] != P.shape[1]:
    raise ValueError(
        f"solve_qp: P must be a square (n, n) matrix for ONE problem (jax.vmap for "
        f"batches), got shape {P.shape}")
  n = P.shape[0]
  for name, v in (("q", q), ("lb", lb), ("ub", ub)):
    if v.shape != (n,):
      raise ValueError(f"solve_qp: {name} must have shape ({n},) to match P, got {v.shape}")
  g, r = names
  if G.ndim != 2 or G.shape[1] != n:
    raise ValueError(f"solve_qp: {g} must have shape (m, {n}), got {G.shape}")
  if h.shape != (G.shape[0],):
    raise ValueError(f"solve_qp: {r} must have shape ({G.shape[0]},) to match {g}, got {h.shape}")


def _outputs(f: forward_mod.Forward, m: int) -> QPSolution:
  solved = f.status == QPStatus.SOLVED
  nan = lambda v: jnp.where(solved, v, jnp.nan)
  return QPSolution(
      x=nan(f.x), status=f.status, bound_multipliers=nan(f.z),
      row_multipliers=nan(f.mu[:m]), active_bounds=f.view.at_bound,
      active_rows=f.view.rows[:m], primal_residual=f.primal, dual_residual=f.dual,
      iterations=f.iterations, equality_multipliers=nan(f.mu[m:]))


@functools.partial(jax.custom_jvp, nondiff_argnums=(7, 8))
def _solve(P, q, lb, ub, G, h, row_lo, m, options):
  return _outputs(forward_mod.forward(P, q, lb, ub, G, h, row_lo, options), m)


def _zero_tangent(value):
  if jnp.issubdtype(value.dtype, jnp.inexact):
    return jnp.zeros_like(value)
  return np.zeros(value.shape, jax.dtypes.float0)


@_solve.defjvp
def _solve_jvp(m, options, primals, tangents):
  """Implicit differentiation on the working set A (bounds and rows held).

  On A, ``P x + q + C_A^T u_A = 0`` and ``C_A x = d_A``. Differentiating:
  ``dx = P^{-1} r - M du`` with ``r = -dq - dP x - dC^T u``, ``M = P^{-1} C^T``
  and ``du = H (M^T r - d_rhs)``, ``d_rhs = dd - dC x``, ``H = (W_AA)^{-1}``
  kept by the iterations (zero off A): the first try's lanes. Lanes settled
  by the proximal path solve the same equations as the reduced KKT system of
  P on A (:func:`jaxsafe.qp.kkt.refined_kkt_solve`). Both are linear in the
  tangents, so JAX transposes them for reverse mode (``grad``, ``vjp``) and
  uses them as they are for forward mode (``jvp``, ``jacfwd``).
  """
  P, q, lb, ub, G, h, row_lo = primals
  f = forward_mod.forward(P, q, lb, ub, G, h, row_lo, options)
  sol = _outputs(f, m)
  dP, dq, dlb, dub, dG, dh, drow_lo = tangents
  n = P.shape[0]
  solved = f.status == QPStatus.SOLVED
  # An unsolved lane's data may hold NaN: replaced, so that its zero
  # tangent stays zero through the products below (0 * NaN is NaN).
  P = jnp.where(solved, 0.5 * (P + P.T), jnp.eye(n, dtype=P.dtype))
  G = jnp.where(solved, G, 0)
  x = jnp.where(solved, f.x, 0)
  at_bound = f.view.at_bound
  # Held values: a fixed variable (lb == ub) moves with the mean of the two,
  # so its derivative splits in halves between lb and ub; a row moves with
  # the side it is held at (an equality row's two sides are one value).
  d_bound = jnp.where(lb == ub, 0.5 * (dlb + dub),
                      jnp.where(at_bound > 0, dub, jnp.where(at_bound < 0, dlb, 0)))
  d_row = jnp.where(f.view.row_side > 0, dh, drow_lo)
  dPs = 0.5 * (dP + dP.T)
  # First-try lanes: P^{-1} and H of the iterations.
  direct = solved & f.direct
  u = jnp.where(direct, f.u, 0)
  Pinv = jnp.where(direct, f.inverse, jnp.eye(n, dtype=P.dtype))
  H = jnp.where(direct, f.H, 0)
  M = jnp.concatenate([Pinv, Pinv @ G.T], axis=1) if G.shape[0] else Pinv
  r = -dq - dPs @ x - dG.T @ u[n:]
  du = H @ (M.T @ r - jnp.concatenate([d_bound, d_row - dG @ x]))
  dx_direct = Pinv @ r - M @ du
  dx = dx_direct
  if options.max_outer > 0:
    # Proximal lanes: the reduced KKT system of P on the working set (the
    # identity elsewhere, so that no NaN of an unsolved lane leaks through).
    # Skipped (a branch, not a select) when no lane of the batch needs it.
    prox = solved & ~f.direct
    mu = jnp.where(prox, f.mu, 0)
    Pk = jnp.where(prox, P, jnp.eye(n, dtype=P.dtype))
    Gk = jnp.where(prox, G, 0)
    xk = jnp.where(prox, x, 0)
    rows = f.view.rows & prox
    free = (at_bound == 0) | ~prox
    dx_b = jnp.where(prox & (at_bound != 0), d_bound, 0)

    def kkt_tangent():
      r1 = -dq - dPs @ xk - dG.T @ mu - Pk @ dx_b
      r2 = jnp.where(rows, d_row - dG @ xk - Gk @ dx_b, 0)
      delta = jnp.maximum(minimizer.refinement_delta(Pk), jnp.finfo(P.dtype).tiny)
      dx_f, _, _ = kkt.refined_kkt_solve(Pk, Gk, free, rows, r1, r2, delta,
                                         minimizer.REFINEMENT_STEPS)
      return dx_b + dx_f

    dx_kkt = jax.lax.cond(any_lane(prox), kkt_tangent, lambda: jnp.zeros_like(dx_direct))
    dx = jnp.where(direct, dx_direct, dx_kkt)
  tangent = jax.tree_util.tree_map(_zero_tangent, sol)._replace(x=jnp.where(solved, dx, 0))
  return sol, tangent


# Compiled once per shape and options: a call outside ``jit`` (eager, or
# ``jax.grad`` of an eager function) runs the compiled solver instead of
# dispatching its loops op by op (2-3 x faster on the first call, far more on
# later ones); inside ``jit`` / ``vmap`` it is inlined like any function.
_solve_compiled = jax.jit(_solve, static_argnums=(7, 8))


def _raise_on_failure(status):
  status = np.asarray(status)
  bad = np.flatnonzero(status.reshape(-1) != QPStatus.SOLVED)
  if bad.size:
    first = int(bad[0])
    code = int(status.reshape(-1)[first])
    where = f" (batch element {first} of {status.size}, {bad.size} failed)" if status.ndim else ""
    raise ValueError(f"solve_qp: {status_message(code)}{where}")


def _row_scale(rows):
  """(m,) a power of two per row bringing its norm into [0.7, 1.4] (1 for a zero
  or non-finite row; constant: no derivative)."""
  rows = jax.lax.stop_gradient(rows)
  norm = jnp.sqrt(jnp.sum(rows * rows, axis=1))
  usable = (norm > 0) & jnp.isfinite(norm)
  power = jnp.round(-jnp.log2(jnp.where(usable, norm, 1)))
  return jnp.where(usable, jnp.exp2(power), 1).astype(rows.dtype)


def solve_qp(P, q, lb=None, ub=None, G=None, h=None, A_eq=None, b_eq=None, *,
             max_iter: int | None = None, tol: float | None = None,
             kkt_tol: float | None = None, throw: bool = False, schedule: str = "auto",
             max_outer: int | None = None) -> QPSolution:
  """Solves one box-, row- and equality-constrained convex QP exactly.

  ``min 1/2 x^T P x + q^T x  s.t.  lb <= x <= ub,  G x <= h,  A_eq x = b_eq``.

  Written for ONE problem: ``jax.vmap`` it for batches (the iteration loop
  then runs until every lane is done, at most ``max_iter`` changes). Works
  under ``jit``, in float32 and float64 (the dtype of ``P``/``q``).

  Args:
    P: (n, n) symmetric positive semidefinite matrix (its symmetric part is
      used); ill-conditioned or singular P goes the proximal path.
    q: (n,) linear term.
    lb, ub: (n,) bounds, may be -inf / +inf; None for no bound.
    G: (m, n) rows of ``G x <= h`` (m small, may be 0); None for none.
    h: (m,) right-hand side; ``+inf`` disables a row, ``-inf`` is infeasible.
    A_eq: (m_eq, n) equality rows (never dropped); None for none.
    b_eq: (m_eq,) their right-hand side.
    max_iter: most working-set changes of one inner solve (static); default
      ``2 (n + m + m_eq) + 8``.
    max_outer: most proximal outer iterations (static; 0 turns the proximal
      path off); default from :func:`default_max_outer`.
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
      (and, in float32, the native kernel's float64 working-set search; and,
      where the minimizer is not unique, which minimizer).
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
  # --- argument checks (issue 12; jaxsafe.validation): dtypes and options before tracing ---
  validation.qp_arguments("solve_qp", dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h, A_eq=A_eq, b_eq=b_eq),
                       max_iter=max_iter, tol=tol, kkt_tol=kkt_tol, max_outer=max_outer)
  validation.boolean("throw", throw, "solve_qp")
  # --- end of argument checks ---
  P = jnp.asarray(P)
  q = jnp.asarray(q)
  # integer data take the default float (float64 under x64), float16 float32
  dtype = jnp.promote_types(jnp.result_type(P, q, float), jnp.float32)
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
  if (A_eq is None) != (b_eq is None):
    raise ValueError("solve_qp: give both A_eq and b_eq, or neither")
  A_eq = jnp.zeros((0, n), dtype) if A_eq is None else jnp.asarray(A_eq, dtype)
  b_eq = jnp.zeros((0,), dtype) if b_eq is None else jnp.asarray(b_eq, dtype)
  _check_shapes(P, q, lb, ub, G, h)
  _check_shapes(P, q, lb, ub, A_eq, b_eq, ("A_eq", "b_eq"))
  m = G.shape[0]
  d_tol, d_kkt = default_tolerances(dtype)
  options = forward_mod.Options(
      max_iter=int(default_max_iter(n, m + A_eq.shape[0]) if max_iter is None else max_iter),
      tol=float(d_tol if tol is None else tol),
      kkt_tol=float(d_kkt if kkt_tol is None else kkt_tol), schedule=schedule,
      max_outer=int(default_max_outer(n, m + A_eq.shape[0]) if max_outer is None else max_outer),
      rho=float(proximal.default_rho(dtype)))
  batch_schedule(schedule, 1)  # validates the name before tracing further
  # Two-sided rows row_lo <= G x <= h: equalities have row_lo = h = b_eq.
  rows = jnp.concatenate([G, A_eq], axis=0)
  up = jnp.concatenate([h, b_eq])
  lo = jnp.concatenate([jnp.full((m,), -jnp.inf, dtype), b_eq])
  # Rows equilibrated by powers of two (exact: the scaled problem has the same
  # x and KKT residuals; its multipliers are the original ones divided by the
  # scale): rows of norms 1e-8 and 1e8 in one problem otherwise left the
  # constraint-space matrix too ill-conditioned for the working-set search.
  row_scale = _row_scale(rows)
  sol = _solve_compiled(P, q, lb, ub, rows * row_scale[:, None], up * row_scale,
                        lo * row_scale, m, options)
  sol = sol._replace(row_multipliers=sol.row_multipliers * row_scale[:m],
                     equality_multipliers=sol.equality_multipliers * row_scale[m:])
  if throw:
    if validation.is_concrete(sol.status):
      _raise_on_failure(sol.status)   # eager: a plain raise, no callback traceback
    else:
      # under jit only a host callback can raise (JAX logs its traceback first)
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
      rank-deficient ``A`` the minimizer is not unique; the layer returns the
      one its proximal iterations reach from ``x = 0``: the least-norm
      minimizer (to ~1e-6 relative in float64) when no constraint is active, in general a minimizer whose
      component in the null space of ``A`` over the free variables is the
      least-norm one on its working set.
    G, h: optional rows ``G x <= h``.
    **kwargs: passed to :func:`solve_qp`.

  Returns:
    :class:`QPSolution`, differentiable with respect to A, b, damping, lb,
    ub, G and h.
  """
  # --- argument checks (issue 12; jaxsafe.validation): dtypes and damping before tracing ---
  validation.qp_arguments("solve_least_squares", dict(A=A, b=b, lb=lb, ub=ub, G=G, h=h),
                       damping=damping)
  # --- end of argument checks ---
  A = jnp.asarray(A)
  b = jnp.asarray(b)
  dtype = jnp.promote_types(jnp.result_type(A, b, float), jnp.float32)
  A = A.astype(dtype)
  b = b.astype(dtype)
  if A.ndim != 2 or b.shape != (A.shape[0],):
    raise ValueError(
        f"solve_least_squares: A must be (k, n) and b (k,), got {A.shape} and {b.shape}")
  n = A.shape[1]
  P = A.T @ A + jnp.asarray(damping, dtype) * jnp.eye(n, dtype=dtype)
  q = -A.T @ b
  return solve_qp(P, q, lb, ub, G, h, **kwargs)
