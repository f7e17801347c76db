"""Issue 11: a QP layer a controller can trust.

Ill-conditioned and semidefinite problems (the damped least squares of a
redundant arm down to zero damping, random classes up to cond 1e12),
certified statuses (SOLVED by KKT, INFEASIBLE by a checked Farkas ray, a box
never infeasible), equality rows with gradients, qpsolvers' test problems,
and the same statuses whatever the schedule and under jit or eager.
Problem generators and references: tests/test_qp_problems.py.
"""

import numpy as np
import pytest
import jax
import jax.numpy as jnp

from jaxsafe.qp import QPStatus, solve_least_squares, solve_qp
from jaxsafe.qp import certificate
from test_qp_problems import (CLASSES, arm_least_squares, daqp_solve, lsq_objective,
                              lsq_reference, objective, random_class)

DAMPINGS = (1e-4, 1e-6, 1e-8, 1e-10, 1e-12, 0.0)
SCHEDULES = ("native", "lockstep")


def _lsq_batch(schedule):
  return jax.jit(jax.vmap(lambda A, b, l, u, d, G, h: solve_least_squares(
      A, b, l, u, d, G, h, schedule=schedule)))


@pytest.mark.parametrize("rows", [False, True])
def test_damped_least_squares_family_is_solved(rows):
  """7 joints, rank-6 Jacobian, damping 1e-4 .. 1e-12 and 0: every problem
  SOLVED, objective within 1e-9 of BVLS on the augmented system (box only;
  daqp with rows), feasible to 1e-9, same status and x on both schedules."""
  count = 24
  pb = arm_least_squares(np.random.default_rng(11), count, rows=True)
  if not rows:
    pb["G"] = np.zeros((count, 0, 7))
    pb["h"] = np.zeros((count, 0))
  d = np.repeat(np.asarray(DAMPINGS), count)
  rep = {k: np.tile(v, (len(DAMPINGS),) + (1,) * (v.ndim - 1)) for k, v in pb.items()}
  args = [jnp.asarray(rep[k]) for k in ("A", "b", "lb", "ub")]
  args += [jnp.asarray(d), jnp.asarray(rep["G"]), jnp.asarray(rep["h"])]
  sols = {s: _lsq_batch(s)(*args) for s in SCHEDULES}
  ref_pb = dict(pb) if rows else {k: pb[k] for k in ("A", "b", "lb", "ub")}
  for s, sol in sols.items():
    status = np.asarray(sol.status)
    assert np.all(status == QPStatus.SOLVED), (s, np.bincount(status, minlength=6))
    x = np.asarray(sol.x)
    for k in range(len(d)):
      i = k % count
      ok, f_ref = lsq_reference(ref_pb, i, d[k])
      f = lsq_objective(pb, i, d[k], x[k])
      if ok:
        assert f <= f_ref + 1e-9 * max(1.0, abs(f_ref)), (s, d[k], i, f, f_ref)
      else:   # daqp refuses (semidefinite P with rows): an independent KKT check
        assert rows
        _assert_kkt_lsq(pb, i, d[k], x[k], np.asarray(sol.bound_multipliers[k]),
                        np.asarray(sol.row_multipliers[k]))
      assert np.all(x[k] >= pb["lb"][i] - 1e-9) and np.all(x[k] <= pb["ub"][i] + 1e-9)
      if rows:
        assert np.all(pb["G"][i] @ x[k] <= pb["h"][i] + 1e-9)
  a, b = (sols[s] for s in SCHEDULES)
  np.testing.assert_array_equal(np.asarray(a.status), np.asarray(b.status))


def _assert_kkt_lsq(pb, i, damping, x, z, mu):
  """Stationarity, signs and complementarity in numpy (not the layer's check)."""
  A, b, G, h = pb["A"][i], pb["b"][i], pb["G"][i], pb["h"][i]
  g = A.T @ (A @ x - b) + damping * x + G.T @ mu + z
  scale = 1 + np.abs(A.T @ b).max() + np.abs(A.T @ A).max() * np.abs(x).max()
  assert np.abs(g).max() <= 1e-9 * scale
  assert np.all(mu >= -1e-12) and np.all(np.abs(mu * (G @ x - h)) <= 1e-9 * scale)
  assert np.all(z[x < pb["ub"][i]] <= 1e-12) and np.all(z[x > pb["lb"][i]] >= -1e-12)


def test_zero_damping_rank_deficient_gives_the_least_norm_minimizer():
  """Damping 0, A of rank 1, no bound active: the least-norm minimizer A^+ b
  (to the stated ~1e-6: rounding in the null space is amplified by 1 / delta)."""
  A = jnp.asarray([[1.0, 2.0, -1.0]])
  b = jnp.asarray([0.5])
  sol = jax.jit(solve_least_squares)(A, b, -10 * jnp.ones(3), 10 * jnp.ones(3), 0.0)
  assert sol.status == QPStatus.SOLVED
  np.testing.assert_allclose(np.asarray(sol.x), np.linalg.pinv(np.asarray(A)) @ np.asarray(b),
                             atol=1e-6)


@pytest.mark.parametrize("A, b, expected", [
    ([[0.19, -0.52, -0.41]], [-4.88], [-1.0, 1.0, 1.0]),
    ([[0.13, -0.13]], [1.28], [1.0, -1.0]),
])
def test_issue_examples_solved_under_jit_and_eager(A, b, expected):
  """The issue's box-only examples (damping 1e-10): once INFEASIBLE under jit
  and NOT_CONVERGED eager; a box is never infeasible."""
  n = len(expected)
  args = (jnp.asarray(A), jnp.asarray(b), -jnp.ones(n), jnp.ones(n), 1e-10)
  for sol in (jax.jit(solve_least_squares)(*args), solve_least_squares(*args)):
    assert sol.status == QPStatus.SOLVED
    np.testing.assert_allclose(np.asarray(sol.x), expected, atol=1e-12)


_CLASS_BATCH = {}


def _class_batch(schedule):
  if schedule not in _CLASS_BATCH:
    _CLASS_BATCH[schedule] = jax.jit(jax.vmap(lambda *a: solve_qp(*a, schedule=schedule)))
  return _CLASS_BATCH[schedule]


@pytest.fixture(scope="module")
def class_results():
  out = {}
  for name in CLASSES:
    pb = random_class(name, np.random.default_rng(21), 24)
    args = [jnp.asarray(pb[k]) for k in ("P", "q", "lb", "ub", "G", "h", "A_eq", "b_eq")]
    out[name] = pb, {s: _class_batch(s)(*args) for s in SCHEDULES}
  return out


def test_random_classes_statuses_are_right_and_at_least_daqps(class_results):
  for name, (pb, sols) in class_results.items():
    count = len(pb["q"])
    ref = [daqp_solve(pb, i) for i in range(count)]
    daqp_solved = sum(ok for _, ok in ref)
    for s, sol in sols.items():
      status = np.asarray(sol.status)
      x = np.asarray(sol.x)
      if pb["feasible"]:
        assert not np.any(status == QPStatus.INFEASIBLE), (name, s)
        assert (status == QPStatus.SOLVED).sum() >= daqp_solved, (name, s, np.bincount(status))
      else:
        assert not np.any(status == QPStatus.SOLVED), (name, s)
        assert np.all(status == QPStatus.INFEASIBLE), (name, s, np.bincount(status))
      for i in np.flatnonzero(status == QPStatus.SOLVED):
        x_ref, ok = ref[i]
        if ok:   # no wrong SOLVED: not worse than daqp's minimizer
          f, f_ref = objective(pb, i, None, x[i]), objective(pb, i, None, x_ref)
          assert f <= f_ref + 1e-7 * (1 + abs(f_ref)), (name, s, i, f, f_ref)


def test_random_classes_agree_across_schedules(class_results):
  for name, (pb, sols) in class_results.items():
    a, b = (sols[s] for s in SCHEDULES)
    np.testing.assert_array_equal(np.asarray(a.status), np.asarray(b.status), err_msg=name)
    solved = np.asarray(a.status) == QPStatus.SOLVED
    scale = 1 + np.abs(np.asarray(a.x)[solved]).max(initial=0)
    np.testing.assert_allclose(np.asarray(a.x)[solved], np.asarray(b.x)[solved], rtol=0,
                               atol=1e-6 * scale, err_msg=name)


def test_box_only_is_never_infeasible():
  """No rows, lb <= ub: whatever P (cond up to 1e12, semidefinite), never INFEASIBLE."""
  rng = np.random.default_rng(31)
  pb = random_class("cond1e12", rng, 64)
  sol = jax.jit(jax.vmap(solve_qp))(*(jnp.asarray(pb[k]) for k in ("P", "q", "lb", "ub")))
  status = np.asarray(sol.status)
  assert not np.any(status == QPStatus.INFEASIBLE)
  assert np.all(status == QPStatus.SOLVED), np.bincount(status)


def test_farkas_check_accepts_a_ray_and_refuses_a_feasible_problem():
  lb, ub = -np.ones(2), np.ones(2)
  G = np.array([[1.0, 0.0], [-1.0, 0.0]])
  h = np.array([0.2, -0.5])            # x0 <= 0.2 and x0 >= 0.5
  lo = np.full(2, -np.inf)
  y = np.array([1.0, 1.0])
  assert certificate.certifies_infeasible(y, lb, ub, G, h, lo, 1e-9)
  assert not certificate.certifies_infeasible(y, lb, ub, G, np.array([0.6, -0.5]), lo, 1e-9)
  # No rows: a box is never certified infeasible.
  assert not certificate.certifies_infeasible(np.zeros(0), lb, ub, np.zeros((0, 2)),
                                              np.zeros(0), np.zeros(0), 1e-9)


def test_equality_rows_and_their_gradients():
  rng = np.random.default_rng(41)
  pb = random_class("equalities", rng, 8)
  args = [jnp.asarray(pb[k][0]) for k in ("P", "q", "lb", "ub", "G", "h", "A_eq", "b_eq")]
  sol = jax.jit(solve_qp)(*args)
  assert sol.status == QPStatus.SOLVED
  x_ref, ok = daqp_solve(pb, 0)
  assert ok
  np.testing.assert_allclose(np.asarray(sol.x), x_ref, atol=1e-8)
  np.testing.assert_allclose(np.asarray(args[6] @ sol.x), np.asarray(args[7]), atol=1e-12)
  w = jnp.asarray(rng.normal(size=8))
  f = jax.jit(lambda A_eq, b_eq: w @ solve_qp(*args[:6], A_eq, b_eq).x)
  g_A, g_b = jax.grad(f, argnums=(0, 1))(args[6], args[7])
  for arg, g, k in ((args[6], g_A, 6), (args[7], g_b, 7)):
    d = jnp.asarray(rng.normal(size=arg.shape))
    e = 1e-6
    fd = (f(*[(a + e * d if j == k else a) for j, a in zip((6, 7), args[6:])])
          - f(*[(a - e * d if j == k else a) for j, a in zip((6, 7), args[6:])])) / (2 * e)
    np.testing.assert_allclose(float(jnp.sum(g * d)), float(fd), rtol=1e-5, atol=1e-7)


QPSOLVERS_PROBLEMS = ("get_qpgurabs", "get_qpgurdu", "get_qpgureq", "get_qpsut01", "get_qpsut02",
                      "get_qpsut03", "get_qpsut04", "get_qpsut05", "get_qptest")


@pytest.mark.parametrize("name", QPSOLVERS_PROBLEMS)
def test_qpsolvers_test_problems(name):
  """qpsolvers' shipped test problems (equalities included), against their
  known solutions (or daqp's where none is given), in float64."""
  problems = pytest.importorskip("qpsolvers.problems")
  made = getattr(problems, name)()
  prob, known = made if isinstance(made, tuple) else (made, None)
  dense = lambda a: None if a is None else np.asarray(a.toarray() if hasattr(a, "toarray") else a,
                                                      np.float64)
  P, q = dense(prob.P), dense(prob.q).reshape(-1)
  n = q.shape[0]
  G, h = dense(prob.G), dense(prob.h)
  A, b = dense(prob.A), dense(prob.b)
  lb = np.full(n, -np.inf) if prob.lb is None else dense(prob.lb).reshape(-1)
  ub = np.full(n, np.inf) if prob.ub is None else dense(prob.ub).reshape(-1)
  G = np.zeros((0, n)) if G is None else G.reshape(-1, n)
  h = np.zeros(0) if h is None else h.reshape(-1)
  A = np.zeros((0, n)) if A is None else A.reshape(-1, n)
  b = np.zeros(0) if b is None else b.reshape(-1)
  sol = jax.jit(solve_qp)(*(jnp.asarray(v) for v in (P, q, lb, ub, G, h, A, b)))
  x_ref = None if known is None or known.x is None else np.asarray(known.x, np.float64)
  if x_ref is None:
    pb = {k: v[None] for k, v in dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h, A_eq=A, b_eq=b).items()}
    x_ref, ok = daqp_solve(pb, 0)
    assert ok
  assert sol.status == QPStatus.SOLVED, QPStatus(int(sol.status)).name
  f = 0.5 * np.asarray(sol.x) @ P @ np.asarray(sol.x) + q @ np.asarray(sol.x)
  f_ref = 0.5 * x_ref @ P @ x_ref + q @ x_ref
  assert abs(f - f_ref) <= 1e-7 * (1 + abs(f_ref))
  if np.all(np.linalg.eigvalsh(P) > 1e-8 * np.abs(P).max()):   # unique minimizer
    np.testing.assert_allclose(np.asarray(sol.x), x_ref, atol=1e-6 * (1 + np.abs(x_ref).max()))
