"""Tests of the QP layer (jaxsafe.qp) against quadprog / daqp and finite differences.

Problems are built with a known solution and a chosen active set (strict
complementarity), then solved by quadprog (Goldfarb-Idnani, ~1e-14) as the
independent reference.
"""

import numpy as np
import pytest
import jax
import jax.numpy as jnp
import quadprog
import daqp

from jaxsafe.qp import QPStatus
from jaxsafe.qp import solve_qp as _solve_qp
from jaxsafe.qp import solve_least_squares as _solve_least_squares

# Single problems are jitted (eager dispatch of every primitive is slow);
# keyword options are static.
solve_qp = jax.jit(_solve_qp, static_argnames=("max_iter", "tol", "kkt_tol", "throw"))
solve_least_squares = jax.jit(_solve_least_squares,
                              static_argnames=("max_iter", "tol", "kkt_tol", "throw"))

# Each problem shape is one XLA compile (tens of seconds on 2 cores): four sizes,
# many problems each.
SIZES = [2, 5, 7, 12]
# float32 accuracy (stated in jaxsafe.qp.layer): |x - x*|_inf <= bound (1 + |x*|_inf)
# with bound 1e-4 for box-only problems and 5e-3 with rows G x <= h, for
# cond(P) <= ~1e3 (the rounding of the data to float32 alone moves x* by
# ~cond * 6e-8); see test_float32_error_bound.
F32_BOUND_BOX = 1e-4
F32_BOUND_ROWS = 5e-3


def random_problems(rng, n, m, count, cond_floor=0.05):
  """Random strictly convex QPs with a known solution and random active sets.

  Each variable is free, at its lower or at its upper bound (multiplier
  magnitude in [0.1, 2]); each row of G is active (multiplier in [0.1, 2])
  or inactive by a margin in [0.1, 1]. At most n constraints are active.
  """
  M = rng.standard_normal((count, n + 1, n))
  P = np.einsum("bki,bkj->bij", M, M) + cond_floor * np.eye(n)
  x = rng.uniform(-1, 1, (count, n))
  state = rng.integers(0, 3, (count, n))      # 0 free, 1 lower, 2 upper
  G = rng.standard_normal((count, m, n))
  row_active = rng.random((count, m)) < 0.4
  # Keep the number of active constraints <= n (independence a.s.).
  for b in range(count):
    while (state[b] > 0).sum() + row_active[b].sum() > n:
      k = rng.integers(0, n)
      state[b, k] = 0
  width_lo = rng.uniform(0.1, 1, (count, n))
  width_hi = rng.uniform(0.1, 1, (count, n))
  lb = np.where(state == 1, x, x - width_lo)
  ub = np.where(state == 2, x, x + width_hi)
  z = np.where(state == 1, -rng.uniform(0.1, 2, (count, n)),
               np.where(state == 2, rng.uniform(0.1, 2, (count, n)), 0.0))
  mu = np.where(row_active, rng.uniform(0.1, 2, (count, m)), 0.0)
  Gx = np.einsum("bkn,bn->bk", G, x)
  h = np.where(row_active, Gx, Gx + rng.uniform(0.1, 1, (count, m)))
  q = -(np.einsum("bij,bj->bi", P, x) + np.einsum("bkn,bk->bn", G, mu) + z)
  return dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h, x=x)


def quadprog_solve(P, q, lb, ub, G, h):
  n = q.shape[0]
  C = np.concatenate([np.eye(n), -np.eye(n), -G], axis=0).T
  b = np.concatenate([lb, -ub, -h])
  return quadprog.solve_qp(P, -q, C, b, 0)[0]


_COMPILED = {}


def batched_solver(dtype):
  """One jitted vmap per dtype; jit caches one executable per shape."""
  if dtype not in _COMPILED:
    _COMPILED[dtype] = jax.jit(jax.vmap(_solve_qp))
  return _COMPILED[dtype]


def run_batch(pb, dtype):
  args = [jnp.asarray(pb[k], dtype) for k in ("P", "q", "lb", "ub", "G", "h")]
  return batched_solver(dtype)(*args)


@pytest.fixture(scope="module")
def problem_sets():
  rng = np.random.default_rng(20260101)
  sets = []
  for n in SIZES:                       # 4 sizes x 2000 = 8000 box-only problems
    sets.append(random_problems(rng, n, 0, 2000))
  for n, m in ((4, 3), (7, 6), (12, 6)):  # 3 x 800 = 2400 with rows G x <= h
    sets.append(random_problems(rng, n, m, 800))
  return sets


@pytest.fixture(scope="module")
def float64_results(problem_sets):
  return [run_batch(pb, jnp.float64) for pb in problem_sets]


def test_matches_quadprog_float64(problem_sets, float64_results):
  total = 0
  for pb, sol in zip(problem_sets, float64_results):
    n, m = pb["q"].shape[1], pb["G"].shape[1]
    ref = np.stack([quadprog_solve(*(pb[k][b] for k in ("P", "q", "lb", "ub", "G", "h")))
                    for b in range(len(pb["q"]))])
    np.testing.assert_allclose(ref, pb["x"], atol=1e-9, err_msg="reference disagrees with construction")
    status = np.asarray(sol.status)
    assert np.all(status == QPStatus.SOLVED), (n, m, np.bincount(status))
    err = np.abs(np.asarray(sol.x) - ref).max()
    assert err <= 1e-8, f"n={n} m={m}: |x - x*|_inf = {err:.2e}"
    total += len(status)
  assert total >= 10_000


@pytest.mark.slow  # 16 more compiles; test_qp_robust compares the schedules in the fast set
def test_schedules_agree(problem_sets, float64_results):
  """The three batch schedules take the same iterations: the compiled kernel
  (CPU default, the one the quadprog comparison above ran), compacted lanes
  and lockstep give the same working sets, iterations and statuses, and x,
  multipliers and gradients equal to rounding."""
  from jaxsafe.qp.schedule import batch_schedule
  if jax.default_backend() == "cpu":  # else the comparison would be lockstep vs lockstep
    assert all(batch_schedule("auto", len(pb["q"])) == "native" for pb in problem_sets)
  others = {s: jax.jit(jax.vmap(lambda *a, s=s: _solve_qp(*a, schedule=s)))
            for s in ("lockstep", "compact")}
  from jaxsafe.qp import native
  kernel = "native" if native.available() else "compact"
  grads = {s: jax.jit(jax.grad(lambda *a, s=s: jnp.sum(jnp.sin(jax.vmap(
      lambda *b: _solve_qp(*b, schedule=s))(*a).x)), argnums=(0, 1, 2, 3, 4, 5)))
           for s in (kernel, "lockstep")}
  for pb, sol in list(zip(problem_sets, float64_results))[::4]:
    args = [jnp.asarray(pb[k], jnp.float64) for k in ("P", "q", "lb", "ub", "G", "h")]
    for name, run in others.items():
      other = run(*args)
      for field in ("status", "active_bounds", "active_rows", "iterations"):
        np.testing.assert_array_equal(np.asarray(getattr(other, field)),
                                      np.asarray(getattr(sol, field)), err_msg=f"{name}: {field}")
      # Multipliers come from the stationarity of a refined solve whose
      # start (the iterations' point) differs at rounding level: 1e-8.
      for field, atol in (("x", 1e-10), ("bound_multipliers", 1e-8), ("row_multipliers", 1e-8)):
        np.testing.assert_allclose(np.asarray(getattr(other, field)), np.asarray(getattr(sol, field)),
                                   rtol=0, atol=atol, err_msg=f"{name}: {field}")
    # Gradients agree to rounding amplified by the conditioning of the
    # working set (the two XLA schedules differ as much on the row sets).
    for g_native, g_lock in zip(grads[kernel](*args), grads["lockstep"](*args)):
      g_native, g_lock = np.asarray(g_native), np.asarray(g_lock)
      scale = 1 + np.abs(g_lock).max(initial=0)
      np.testing.assert_allclose(g_native, g_lock, rtol=0, atol=1e-5 * scale)
  with pytest.raises(ValueError, match="schedule must be one of"):
    _solve_qp(jnp.eye(2), jnp.zeros(2), schedule="fast")


def test_active_set_reported(problem_sets, float64_results):
  for pb, sol in zip(problem_sets, float64_results):
    at = np.asarray(sol.active_bounds)
    expect = np.where(pb["lb"] == pb["x"], -1, np.where(pb["ub"] == pb["x"], 1, 0))
    np.testing.assert_array_equal(at, expect)
    z = np.asarray(sol.bound_multipliers)
    assert np.all(z[at == 1] > 0) and np.all(z[at == -1] < 0) and np.all(z[at == 0] == 0)


def test_agrees_with_daqp_on_rows():
  rng = np.random.default_rng(5)
  pb = random_problems(rng, 7, 6, 200)
  sol = run_batch(pb, jnp.float64)
  for b in range(200):
    n = 7
    A = np.concatenate([np.eye(n), pb["G"][b]])
    bupper = np.concatenate([pb["ub"][b], pb["h"][b]])
    blower = np.concatenate([pb["lb"][b], np.full(6, -1e30)])
    sense = np.zeros(n + 6, dtype=np.int32)
    x, _, exitflag, _ = daqp.solve(pb["P"][b], pb["q"][b], A, bupper, blower, sense)
    assert exitflag == 1
    np.testing.assert_allclose(np.asarray(sol.x[b]), x, atol=1e-8)


# Each size compiles its float32 programs: the fast set keeps the rows problem, the slow
# set (CI: -m slow) the box-only sizes too.
@pytest.mark.parametrize("sets", [(5,), pytest.param((0, 2, 3), marks=pytest.mark.slow)],
                         ids=["rows", "box"])
def test_float32_error_bound(problem_sets, sets):
  # Sizes 2, 7, 12 box-only and 7 variables with 6 rows (first 400 of each).
  for pb in (problem_sets[i] for i in sets):
    pb = {k: v[:400] for k, v in pb.items()}
    sol = run_batch(pb, jnp.float32)
    assert sol.x.dtype == jnp.float32
    status = np.asarray(sol.status)
    # float32 never claims a wrong answer: SOLVED lanes meet the bound, the
    # rest (if any) say NOT_CONVERGED.
    assert np.all((status == QPStatus.SOLVED) | (status == QPStatus.NOT_CONVERGED))
    assert np.mean(status == QPStatus.SOLVED) >= 0.995
    ok = status == QPStatus.SOLVED
    err = np.abs(np.asarray(sol.x, np.float64)[ok] - pb["x"][ok]).max(axis=1)
    F32_BOUND = F32_BOUND_ROWS if pb["G"].shape[1] else F32_BOUND_BOX
    bound = F32_BOUND * (1 + np.abs(pb["x"][ok]).max(axis=1))
    assert np.all(err <= bound), float((err / bound).max())
    # Held bounds are exact in float32 too.
    at = np.asarray(sol.active_bounds)[ok]
    x32 = np.asarray(sol.x)[ok]
    lb32 = np.asarray(jnp.asarray(pb["lb"][ok], jnp.float32))
    ub32 = np.asarray(jnp.asarray(pb["ub"][ok], jnp.float32))
    assert np.all(x32[at == -1] == lb32[at == -1]) and np.all(x32[at == 1] == ub32[at == 1])


# ---------------------------------------------------------------- derivatives

def central_difference(f, args, i, h=1e-6):
  # strongly typed float64 copies: one signature for every call (a weakly typed
  # argument, e.g. jnp.full(n, 0.5), plus a numpy step would retrace f)
  args = [jnp.asarray(np.asarray(a, np.float64)) for a in args]
  arg = np.asarray(args[i], np.float64)
  out = np.zeros(arg.shape)
  for idx in np.ndindex(arg.shape):
    e = np.zeros(arg.shape)
    e[idx] = h
    plus = [a if k != i else a + e for k, a in enumerate(args)]
    minus = [a if k != i else a - e for k, a in enumerate(args)]
    out[idx] = (f(*plus) - f(*minus)) / (2 * h)
  return out


# box-only gradients are also checked in the fast set by test_least_squares_gradients; the
# 4 x 0 problem compiles its own programs (slow set, CI: -m slow)
@pytest.mark.parametrize("n,m,seed", [pytest.param(4, 0, 2, marks=pytest.mark.slow), (7, 6, 4)])
def test_gradients_match_finite_differences(n, m, seed):
  rng = np.random.default_rng(seed)
  pb = random_problems(rng, n, m, 4)
  w = jnp.asarray(rng.standard_normal(n))
  f = jax.jit(lambda *a: _solve_qp(*a).x @ w)
  grad = jax.jit(jax.grad(f, argnums=tuple(range(6))))
  for b in range(4):
    args = [jnp.asarray(pb[k][b]) for k in ("P", "q", "lb", "ub", "G", "h")]
    grads = grad(*args)
    for i, name in enumerate(("P", "q", "lb", "ub", "G", "h")):
      fd = central_difference(f, args, i)
      np.testing.assert_allclose(np.asarray(grads[i]), fd, atol=2e-7, rtol=1e-6,
                                 err_msg=f"d x / d {name}, problem {b}")


def test_least_squares_gradients():
  rng = np.random.default_rng(7)
  A = jnp.asarray(rng.standard_normal((3, 5)))        # redundant: needs damping
  b = jnp.asarray(rng.standard_normal(3) * 4)
  lb = -jnp.full(5, 0.5)
  ub = jnp.full(5, 0.6)
  damping = jnp.asarray(0.3)
  sol = solve_least_squares(A, b, lb, ub, damping)
  assert sol.status == QPStatus.SOLVED
  assert 0 < np.sum(np.asarray(sol.active_bounds) != 0) < 5
  w = jnp.asarray(rng.standard_normal(5))
  f = jax.jit(lambda A, b, lam, lb, ub: _solve_least_squares(A, b, lb, ub, lam).x @ w)
  args = [A, b, damping, lb, ub]
  grads = jax.jit(jax.grad(f, argnums=(0, 1, 2, 3, 4)))(*args)
  for i in range(5):
    np.testing.assert_allclose(np.asarray(grads[i]), central_difference(f, args, i),
                               atol=2e-7, rtol=1e-6)


# Forward mode compiles its own programs (~20 s on 2 cores): in the slow set (CI: -m slow);
# the README's jax.jacfwd line runs in the README test.
@pytest.mark.slow
@pytest.mark.parametrize("n,m,seed", [(5, 0, 11), (6, 4, 12)])
def test_forward_mode_matches_reverse_mode_and_finite_differences(n, m, seed):
  # jvp and jacfwd come from the same custom_jvp rule whose transpose gives
  # grad: both must agree with each other and with central differences.
  rng = np.random.default_rng(seed)
  pb = random_problems(rng, n, m, 3)
  names = ("P", "q", "lb", "ub", "G", "h")
  x_of = jax.jit(lambda *a: _solve_qp(*a).x)
  jacfwd = jax.jit(jax.jacfwd(x_of, argnums=tuple(range(6))))
  jacrev = jax.jit(jax.jacrev(x_of, argnums=tuple(range(6))))
  jvp = jax.jit(lambda a, t: jax.jvp(x_of, a, t)[1])
  for b in range(3):
    args = [jnp.asarray(pb[k][b]) for k in names]
    sol = _solve_qp(*args)
    assert sol.status == QPStatus.SOLVED
    assert np.any(np.asarray(sol.active_bounds) != 0)
    jf, jr = jacfwd(*args), jacrev(*args)
    tangents = [jnp.asarray(rng.standard_normal(a.shape)) for a in args]
    dx = jvp(args, tangents)
    eps = 1e-6
    plus = x_of(*[a + eps * t for a, t in zip(args, tangents)])
    minus = x_of(*[a - eps * t for a, t in zip(args, tangents)])
    np.testing.assert_allclose(np.asarray(dx), np.asarray(plus - minus) / (2 * eps),
                               atol=1e-6, rtol=1e-5, err_msg=f"jvp, problem {b}")
    for i, name in enumerate(names):
      np.testing.assert_allclose(np.asarray(jf[i]), np.asarray(jr[i]), atol=1e-12, rtol=1e-10,
                                 err_msg=f"jacfwd vs jacrev, d x / d {name}, problem {b}")


def test_derivatives_zero_for_unsolved_lanes():
  P, q, lb, ub = jnp.eye(2), jnp.ones(2), jnp.ones(2), -jnp.ones(2)   # empty box
  _, dx = jax.jvp(lambda q: _solve_qp(P, q, lb, ub).x, (q,), (jnp.ones(2),))
  assert np.all(np.asarray(dx) == 0)
  # x is NaN here, so the cotangent of sum(x^2) is NaN too: the gradient
  # must still be exactly zero, not NaN.
  grads = jax.grad(lambda P, q, lb, ub: jnp.sum(_solve_qp(P, q, lb, ub).x ** 2),
                   argnums=(0, 1, 2, 3))(P, q, lb, ub)
  for g in grads:
    assert np.all(np.asarray(g) == 0)


@pytest.mark.slow  # gradients through vmap are also checked in test_qp_native and test_qp_robust
def test_vmap_of_grad_works():
  rng = np.random.default_rng(8)
  pb = random_problems(rng, 4, 2, 16)
  args = [jnp.asarray(pb[k]) for k in ("P", "q", "lb", "ub", "G", "h")]
  g = jax.jit(jax.vmap(jax.grad(lambda *a: jnp.sum(_solve_qp(*a).x), argnums=1)))(*args)
  g1 = jax.jit(jax.grad(lambda *a: jnp.sum(_solve_qp(*a).x), argnums=1))(*[a[3] for a in args])
  np.testing.assert_allclose(np.asarray(g[3]), np.asarray(g1), rtol=1e-12, atol=1e-12)


# --------------------------------------------------------- status and inputs

def _box_problem(n=3):
  return jnp.eye(n) * 2.0, -jnp.arange(1.0, n + 1), -jnp.ones(n), jnp.ones(n)


def test_empty_box_is_reported():
  P, q, lb, ub = _box_problem()
  sol = solve_qp(P, q, lb.at[1].set(2.0), ub)
  assert sol.status == QPStatus.INFEASIBLE_BOUNDS
  assert np.all(np.isnan(np.asarray(sol.x)))
  sol = solve_qp(P, q, lb.at[0].set(jnp.inf), ub.at[0].set(jnp.inf))
  assert sol.status == QPStatus.INFEASIBLE_BOUNDS


def test_fixed_variable_lb_equals_ub():
  P, q, lb, ub = _box_problem()
  sol = solve_qp(P, q, lb.at[2].set(0.25), ub.at[2].set(0.25))
  assert sol.status == QPStatus.SOLVED
  assert float(sol.x[2]) == 0.25
  ref = quadprog_solve(np.array(P), np.array(q), np.array([-1, -1, 0.25]),
                       np.array([1, 1, 0.25]), np.zeros((0, 3)), np.zeros(0))
  np.testing.assert_allclose(np.asarray(sol.x), ref, atol=1e-12)
  # Derivative w.r.t. the common value, split between lb and ub.
  glb, gub = jax.jit(jax.grad(lambda lb, ub: _solve_qp(P, q, lb, ub).x[2], argnums=(0, 1)))(
      lb.at[2].set(0.25), ub.at[2].set(0.25))
  assert float(glb[2]) == pytest.approx(0.5) and float(gub[2]) == pytest.approx(0.5)


def test_singular_least_squares_without_damping():
  """Rank-deficient A, damping 0: the least-norm minimizer (no bound active)."""
  A = jnp.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])   # rank 2 < 3
  sol = solve_least_squares(A, jnp.ones(2), -jnp.ones(3), jnp.ones(3), damping=0.0)
  assert sol.status == QPStatus.SOLVED
  x = np.asarray(sol.x)
  np.testing.assert_allclose(np.asarray(A) @ x, [1.0, 1.0], atol=1e-12)   # a minimizer
  # the least-norm one, up to rounding amplified in the null space (1, -1, 1) by
  # |P| / delta of the regularized refinement (jaxsafe.qp.kkt.refined_kkt_solve: ~1e-6)
  np.testing.assert_allclose(x, [1 / 3, 2 / 3, 1 / 3], atol=1e-5)
  sol = solve_least_squares(A, jnp.ones(2), -jnp.ones(3), jnp.ones(3), damping=1e-3)
  assert sol.status == QPStatus.SOLVED


def test_indefinite_P_is_reported():
  P = jnp.array([[1.0, 0.0], [0.0, -1.0]])
  sol = solve_qp(P, jnp.zeros(2), -jnp.ones(2), jnp.ones(2))
  assert sol.status == QPStatus.NOT_POSITIVE_DEFINITE
  assert np.all(np.isnan(np.asarray(sol.x)))


@pytest.mark.parametrize("field", ["P", "q", "lb", "ub", "G", "h"])
def test_nan_input_is_reported(field):
  P, q, lb, ub = _box_problem()
  G, h = jnp.ones((1, 3)), jnp.ones(1)
  args = dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h)
  args[field] = args[field].at[(0,) * args[field].ndim].set(jnp.nan)
  sol = solve_qp(**args)
  assert sol.status == QPStatus.NONFINITE_INPUT
  assert np.all(np.isnan(np.asarray(sol.x)))
  g = jax.jit(jax.grad(lambda q: jnp.nansum(_solve_qp(**{**args, "q": q}).x)))(args["q"])
  assert np.all(np.asarray(g) == 0)


def test_infinite_bounds_and_disabled_rows():
  P, q, _, _ = _box_problem()
  sol = solve_qp(P, q, None, None, jnp.ones((1, 3)), jnp.array([jnp.inf]))
  np.testing.assert_allclose(np.asarray(sol.x), np.linalg.solve(np.asarray(P), -np.asarray(q)))
  assert sol.status == QPStatus.SOLVED
  sol = solve_qp(P, q, None, None, jnp.ones((1, 3)), jnp.array([-jnp.inf]))
  assert sol.status == QPStatus.INFEASIBLE


def test_infeasible_rows_are_reported_and_agree_with_quadprog():
  rng = np.random.default_rng(11)
  count, n, m = 300, 5, 4
  pb = random_problems(rng, n, m, count)
  # Row 0: g^T x <= h0, row 1: -g^T x <= -(h0 + gap): contradictory when gap > 0.
  # Half of the lanes get gap > 0 (infeasible), half gap < 0 (feasible slab).
  g = rng.standard_normal((count, n))
  gap = np.where(np.arange(count) % 2 == 0, rng.uniform(0.01, 1, count), -rng.uniform(0.01, 1, count))
  h0 = rng.uniform(-0.5, 0.5, count)
  pb["G"][:, 0] = g
  pb["G"][:, 1] = -g
  pb["h"][:, 0] = h0
  pb["h"][:, 1] = -(h0 + gap)
  # Box [-3, 3] is wide enough for the slab to cut it.
  pb["lb"][:] = -3
  pb["ub"][:] = 3
  sol = run_batch(pb, jnp.float64)
  status = np.asarray(sol.status)
  for b in range(count):
    args = [pb[k][b] for k in ("P", "q", "lb", "ub", "G", "h")]
    try:
      ref = quadprog_solve(*args)
      feasible = True
    except ValueError:
      feasible = False
    if feasible:
      assert status[b] == QPStatus.SOLVED, b
      np.testing.assert_allclose(np.asarray(sol.x[b]), ref, atol=1e-8)
    else:
      assert status[b] == QPStatus.INFEASIBLE, b
      assert np.all(np.isnan(np.asarray(sol.x[b])))
  assert np.sum(status == QPStatus.INFEASIBLE) >= count // 3


def test_iteration_budget_reports_not_converged():
  rng = np.random.default_rng(12)
  pb = random_problems(rng, 8, 0, 50)
  args = [jnp.asarray(pb[k]) for k in ("P", "q", "lb", "ub", "G", "h")]
  sol = jax.jit(jax.vmap(lambda *a: _solve_qp(*a, max_iter=1)))(*args)
  status = np.asarray(sol.status)
  active = (pb["lb"] == pb["x"]) | (pb["ub"] == pb["x"])
  needs_more = active.sum(axis=1) > 1
  assert np.any(needs_more)
  assert np.all(status[needs_more] == QPStatus.NOT_CONVERGED)
  assert np.all(np.isnan(np.asarray(sol.x)[needs_more]))


def test_throw_raises_under_jit():
  P, q, lb, ub = _box_problem()
  f = jax.jit(lambda lb: _solve_qp(P, q, lb, ub, throw=True).x)
  f(lb).block_until_ready()
  with pytest.raises(Exception, match="empty box"):
    f(lb.at[0].set(5.0)).block_until_ready()


def test_shape_errors_name_the_argument():
  P, q, lb, ub = _box_problem()
  with pytest.raises(ValueError, match="lb must have shape"):
    _solve_qp(P, q, lb[:2], ub)
  with pytest.raises(ValueError, match="jax.vmap"):
    _solve_qp(P[None], q, lb, ub)
  with pytest.raises(ValueError, match="both G and h"):
    _solve_qp(P, q, lb, ub, G=jnp.ones((1, 3)))


def test_jit_does_not_recompile_for_new_values():
  rng = np.random.default_rng(13)
  f = jax.jit(jax.vmap(_solve_qp))
  for seed in range(3):
    pb = random_problems(np.random.default_rng(seed), 3, 1, 8)
    f(*[jnp.asarray(pb[k]) for k in ("P", "q", "lb", "ub", "G", "h")])
  assert f._cache_size() == 1
  del rng


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_dtypes_are_kept(dtype):
  P, q, lb, ub = _box_problem()
  sol = solve_qp(P.astype(dtype), q.astype(dtype), lb.astype(dtype), ub.astype(dtype))
  assert sol.x.dtype == dtype and sol.status == QPStatus.SOLVED
  g = jax.jit(jax.grad(lambda q: jnp.sum(_solve_qp(P.astype(dtype), q, lb.astype(dtype), ub.astype(dtype)).x)))(
      q.astype(dtype))
  assert g.dtype == dtype
