"""Issue 11: a QP layer a controller can trust.

Ill-conditioned and semidefinite problems (the damped least squares of a
redundant arm down to zero damping, random classes up to cond 1e12),
certified statuses (SOLVED by KKT, INFEASIBLE by a checked Farkas ray, a box
never infeasible), equality rows with gradients, qpsolvers' test problems,
and the same statuses whatever the schedule and under jit or eager.
Problem generators and references: tests/test_qp_problems.py.

Cheap by construction: every problem is padded to one of three shapes (the
arm's least squares, 7 x 3 rows; the random classes, 8 x 10 rows + 2
equalities; qpsolvers' problems, 10 x 10 + 10), all problems of a shape go
through one compiled batch per schedule (module fixtures), and the big
campaigns (thousands of problems per class, daqp / BVLS counts) live in
benchmarks/qp_robustness.py.
"""

import numpy as np
import pytest
import jax
import jax.numpy as jnp

from jaxsafe.qp import QPStatus, solve_least_squares, solve_qp
from jaxsafe.qp import certificate
from test_qp_problems import (CLASSES, arm_least_squares, daqp_solve, lsq_objective,
                              lsq_reference, objective, pad_equalities, random_class)

DAMPINGS = (1e-4, 1e-6, 1e-8, 1e-10, 1e-12, 0.0)
SCHEDULES = ("native", "lockstep")
LSQ_COUNT = 8        # arm problems per damping and per (box only, rows)
CLASS_COUNT = 12     # problems per random class


def _lsq_batch(schedule):
  return jax.jit(jax.vmap(lambda A, b, l, u, d, G, h: solve_least_squares(
      A, b, l, u, d, G, h, schedule=schedule)))


# The issue's box-only examples (damping 1e-10), padded to the arm's shape:
# zero Jacobian columns are variables the damping holds at 0.
ISSUE_EXAMPLES = (([[0.19, -0.52, -0.41]], [-4.88], [-1.0, 1.0, 1.0]),
                  ([[0.13, -0.13]], [1.28], [1.0, -1.0]))


@pytest.fixture(scope="module")
def lsq_results():
  """One batch: the family (damping x problem, box only as rows with h = inf,
  and with 3 rows), the issue's examples and a rank-1 least-norm problem."""
  pb = arm_least_squares(np.random.default_rng(11), LSQ_COUNT, rows=True)
  k, n = pb["A"].shape[1:]
  cases = []   # (A, b, lb, ub, damping, G, h, rows?)
  for d in DAMPINGS:
    for rows in (False, True):
      for i in range(LSQ_COUNT):
        h = pb["h"][i] if rows else np.full(3, np.inf)
        cases.append((pb["A"][i], pb["b"][i], pb["lb"][i], pb["ub"][i], d, pb["G"][i], h))
  extra = []
  for A, b, _ in ISSUE_EXAMPLES:
    Ap = np.zeros((k, n))
    Ap[:1, :len(A[0])] = A
    bp = np.zeros(k)
    bp[0] = b[0]
    extra.append((Ap, bp, -np.ones(n), np.ones(n), 1e-10, np.zeros((3, n)), np.full(3, np.inf)))
  A1 = np.zeros((k, n))
  A1[0, :3] = [1.0, 2.0, -1.0]
  b1 = np.zeros(k)
  b1[0] = 0.5
  extra.append((A1, b1, -10 * np.ones(n), 10 * np.ones(n), 0.0, np.zeros((3, n)),
                np.full(3, np.inf)))
  args = [jnp.asarray(np.stack(col)) for col in zip(*(cases + extra))]
  sols = {s: jax.tree_util.tree_map(np.asarray, _lsq_batch(s)(*args)) for s in SCHEDULES}
  return pb, len(cases), sols


def test_damped_least_squares_family_is_solved(lsq_results):
  """7 joints, rank-6 Jacobian, damping 1e-4 .. 1e-12 and 0, box only and
  with rows: every problem SOLVED, objective within 1e-9 of BVLS on the
  augmented system (box only; daqp or a numpy KKT check with rows), feasible
  to 1e-9, the same status and x on both schedules."""
  pb, count, sols = lsq_results
  for s, sol in sols.items():
    status = sol.status[:count]
    assert np.all(status == QPStatus.SOLVED), (s, np.bincount(status, minlength=6))
  c = 0
  for d in DAMPINGS:
    for rows in (False, True):
      ref_pb = dict(pb) if rows else {key: pb[key] for key in ("A", "b", "lb", "ub")}
      for i in range(LSQ_COUNT):
        ok, f_ref = lsq_reference(ref_pb, i, d)
        for s, sol in sols.items():
          x = sol.x[c]
          f = lsq_objective(pb, i, d, x)
          if ok:
            assert f <= f_ref + 1e-9 * max(1.0, abs(f_ref)), (s, d, rows, i, f, f_ref)
          else:   # daqp refuses (semidefinite P with rows): an independent KKT check
            assert rows
            _assert_kkt_lsq(pb, i, d, x, sol.bound_multipliers[c], sol.row_multipliers[c])
          assert np.all(x >= pb["lb"][i] - 1e-9) and np.all(x <= pb["ub"][i] + 1e-9)
          if rows:
            assert np.all(pb["G"][i] @ x <= pb["h"][i] + 1e-9)
        c += 1
  # Same status; the same x where the minimizer is well determined (damping
  # >= 1e-8); below, (nearly) a set of minimizers, along which rounding moves
  # x: the objectives agree (checked against BVLS above for both).
  a, b = (sols[s] for s in SCHEDULES)
  np.testing.assert_array_equal(a.status, b.status)
  unique = 2 * LSQ_COUNT * sum(d >= 1e-8 for d in DAMPINGS)
  np.testing.assert_allclose(a.x[:unique], b.x[:unique], rtol=0, atol=1e-8)


def _assert_kkt_lsq(pb, i, damping, x, z, mu):
  """Stationarity, signs and complementarity in numpy (not the layer's check)."""
  A, b, G, h = pb["A"][i], pb["b"][i], pb["G"][i], pb["h"][i]
  g = A.T @ (A @ x - b) + damping * x + G.T @ mu + z
  scale = 1 + np.abs(A.T @ b).max() + np.abs(A.T @ A).max() * np.abs(x).max()
  assert np.abs(g).max() <= 1e-9 * scale
  assert np.all(mu >= -1e-12) and np.all(np.abs(mu * (G @ x - h)) <= 1e-9 * scale)
  assert np.all(z[x < pb["ub"][i]] <= 1e-12) and np.all(z[x > pb["lb"][i]] >= -1e-12)


def test_zero_damping_rank_deficient_gives_the_least_norm_minimizer(lsq_results):
  """Damping 0, A of rank 1, no bound active: the least-norm minimizer A^+ b
  (to the stated ~1e-6: rounding in the null space is amplified by 1 / delta)."""
  _, count, sols = lsq_results
  A = np.zeros((6, 7))
  A[0, :3] = [1.0, 2.0, -1.0]
  b = np.zeros(6)
  b[0] = 0.5
  for s, sol in sols.items():
    assert sol.status[-1] == QPStatus.SOLVED, s
    np.testing.assert_allclose(sol.x[-1], np.linalg.pinv(A) @ b, atol=1e-6, err_msg=s)


def test_issue_examples_solved(lsq_results):
  """The issue's box-only examples (damping 1e-10): once INFEASIBLE under jit
  and NOT_CONVERGED eager; a box is never infeasible."""
  _, count, sols = lsq_results
  for j, (_, _, expected) in enumerate(ISSUE_EXAMPLES):
    for s, sol in sols.items():
      assert sol.status[count + j] == QPStatus.SOLVED, s
      x = sol.x[count + j]
      np.testing.assert_allclose(x[:len(expected)], expected, atol=1e-12, err_msg=s)
      np.testing.assert_allclose(x[len(expected):], 0, atol=1e-9, err_msg=s)


@pytest.mark.slow
@pytest.mark.parametrize("A, b, expected", ISSUE_EXAMPLES)
def test_issue_examples_same_under_jit_and_eager(A, b, expected):
  """The same problems at their own size, jit and eager (eager runs the
  loops op by op: slow)."""
  n = len(expected)
  args = (jnp.asarray(A), jnp.asarray(b), -jnp.ones(n), jnp.ones(n), 1e-10)
  for sol in (jax.jit(solve_least_squares)(*args), solve_least_squares(*args)):
    assert sol.status == QPStatus.SOLVED
    np.testing.assert_allclose(np.asarray(sol.x), expected, atol=1e-12)


_KEYS = ("P", "q", "lb", "ub", "G", "h", "A_eq", "b_eq")


@pytest.fixture(scope="module")
def class_batch():
  return {s: jax.jit(jax.vmap(lambda *a, s=s: solve_qp(*a, schedule=s))) for s in SCHEDULES}


@pytest.fixture(scope="module")
def class_results(class_batch):
  """Every class in one batch of one shape, plus the box-only variant of
  cond 1e12 (rows disabled by h = +inf), per schedule."""
  pbs = {name: pad_equalities(random_class(name, np.random.default_rng(21), CLASS_COUNT))
         for name in CLASSES}
  box = dict(pbs["cond1e12"])
  box["h"] = np.full_like(box["h"], np.inf)
  box["A_eq"] = np.zeros_like(box["A_eq"])
  box["b_eq"] = np.zeros_like(box["b_eq"])
  pbs["box_only_cond1e12"] = box
  pbs[REGRESSIONS] = _campaign_regressions()
  pbs[SCALED] = _scaled_rows()
  args = [jnp.asarray(np.concatenate([pbs[name][k] for name in pbs])) for k in _KEYS]
  sols = {s: jax.tree_util.tree_map(np.asarray, class_batch[s](*args)) for s in SCHEDULES}
  out = {}
  for c, name in enumerate(pbs):
    part = slice(c * CLASS_COUNT, (c + 1) * CLASS_COUNT)
    out[name] = pbs[name], {s: jax.tree_util.tree_map(lambda v: v[part], sol)
                            for s, sol in sols.items()}
  return out


# Problems of `benchmarks/qp_robustness.py` (--count, --seed) that once ended
# NOT_CONVERGED where daqp solves them: nearly singular P whose 4-step refined
# minimizer left held rows violated by 1e-7..1e-5 (module minimizer); a cond 1e8
# problem whose dual iterations ended one weakly active row short (multiplier
# 1.2e-5; the primal add step of jaxsafe.qp.proximal); one whose inner
# iterations at rho = 1e-6 ended on a wrong working set that the next centre
# reproduced (proximal.default_rho).
REGRESSIONS = "campaign_regressions"
_REGRESSION_PICKS = (("nearly_singular", 128, 0, (29, 32, 50, 67, 86, 115)),
                     ("cond1e8", 128, 0, (95,)), ("cond1e8", 512, 1, (411,)))


def _campaign_regressions():
  picked = []
  for name, count, seed, idx in _REGRESSION_PICKS:
    pb = pad_equalities(random_class(name, np.random.default_rng(seed), count))
    picked += [{k: pb[k][i] for k in _KEYS} for i in idx]
  picked += picked[: CLASS_COUNT - len(picked)]     # one batch shape for every group
  out = {k: np.stack([p[k] for p in picked]) for k in _KEYS}
  out["feasible"] = True
  return out


# Rows of norms 1e-6 .. 1e8 in one problem and objectives scaled 1e-6 .. 1e6
# (red-team review 3): 54 of 64 such problems ended NOT_CONVERGED before the
# rows were equilibrated (jaxsafe.qp.layer._row_scale) and the masked pivots
# scaled (jaxsafe.qp.linalg.masked_matrix). The minimizer is the unscaled one.
SCALED = "scaled_rows_and_objective"


def _scaled_rows():
  rng = np.random.default_rng(23)
  pb = pad_equalities(random_class("well", rng, CLASS_COUNT))
  pb["x_ref"] = np.stack([daqp_solve(pb, i)[0] for i in range(CLASS_COUNT)])
  row = 10.0 ** rng.uniform(-6, 8, size=pb["h"].shape)
  obj = 10.0 ** rng.uniform(-6, 6, size=(CLASS_COUNT, 1))
  pb["G"] = pb["G"] * row[:, :, None]
  pb["h"] = pb["h"] * row
  pb["P"] = pb["P"] * obj[:, :, None]
  pb["q"] = pb["q"] * obj
  return pb


def test_scaled_rows_and_objectives_are_solved(class_results):
  pb, sols = class_results[SCALED]
  for s, sol in sols.items():
    np.testing.assert_array_equal(sol.status, QPStatus.SOLVED, err_msg=s)
    np.testing.assert_allclose(sol.x, pb["x_ref"], atol=1e-6, err_msg=s)


def test_campaign_regressions_are_solved_like_daqp(class_results):
  pb, sols = class_results[REGRESSIONS]
  for s, sol in sols.items():
    np.testing.assert_array_equal(sol.status, QPStatus.SOLVED, err_msg=s)
    for i in range(CLASS_COUNT):
      x_ref, ok = daqp_solve(pb, i)
      assert ok
      np.testing.assert_allclose(sol.x[i], x_ref, atol=1e-6, err_msg=f"{s} {i}")


def test_random_classes_statuses_are_right_and_at_least_daqps(class_results):
  """No INFEASIBLE on a feasible problem, no SOLVED on an infeasible one, no
  SOLVED worse than daqp's minimizer, at least as many solved as daqp."""
  for name, (pb, sols) in class_results.items():
    if name in ("box_only_cond1e12", SCALED):
      continue
    ref = [daqp_solve(pb, i) for i in range(CLASS_COUNT)]
    daqp_solved = sum(ok for _, ok in ref)
    for s, sol in sols.items():
      status = sol.status
      if pb["feasible"]:
        assert not np.any(status == QPStatus.INFEASIBLE), (name, s)
        assert (status == QPStatus.SOLVED).sum() >= daqp_solved, (
            name, s, np.bincount(status))
      else:
        assert not np.any(status == QPStatus.SOLVED), (name, s)
        assert np.all(status == QPStatus.INFEASIBLE), (name, s, np.bincount(status))
      for i in np.flatnonzero(status == QPStatus.SOLVED):
        x_ref, ok = ref[i]
        if ok:   # no wrong SOLVED: not worse than daqp's minimizer
          f, f_ref = objective(pb, i, None, sol.x[i]), objective(pb, i, None, x_ref)
          assert f <= f_ref + 1e-7 * (1 + abs(f_ref)), (name, s, i, f, f_ref)


def test_random_classes_agree_across_schedules(class_results):
  for name, (pb, sols) in class_results.items():
    a, b = (sols[s] for s in SCHEDULES)
    np.testing.assert_array_equal(a.status, b.status, err_msg=name)
    solved = a.status == QPStatus.SOLVED
    scale = 1 + np.abs(a.x[solved]).max(initial=0)
    np.testing.assert_allclose(a.x[solved], b.x[solved], rtol=0, atol=1e-6 * scale,
                               err_msg=name)


def test_box_only_is_never_infeasible(class_results):
  """No rows, lb <= ub: whatever P (cond up to 1e12), never INFEASIBLE; solved."""
  _, sols = class_results["box_only_cond1e12"]
  for s, sol in sols.items():
    assert not np.any(sol.status == QPStatus.INFEASIBLE), s
    assert np.all(sol.status == QPStatus.SOLVED), (s, np.bincount(sol.status))


def test_equality_rows_hold_and_match_daqp(class_results):
  pb, sols = class_results["equalities"]
  for s, sol in sols.items():
    assert np.all(sol.status == QPStatus.SOLVED), s
    for i in range(CLASS_COUNT):
      x_ref, ok = daqp_solve(pb, i)
      assert ok
      np.testing.assert_allclose(sol.x[i], x_ref, atol=1e-8)
      np.testing.assert_allclose(pb["A_eq"][i] @ sol.x[i], pb["b_eq"][i], atol=1e-12)


@pytest.mark.slow  # ~12 s of compile; equality values are checked in the fast set above
def test_equality_gradients_match_finite_differences(class_batch):
  """d(w.x)/d(A_eq, b_eq) by reverse mode against central differences, all
  evaluations in one batch of the classes' shape."""
  rng = np.random.default_rng(41)
  pb = random_class("equalities", rng, 1)
  base = [jnp.asarray(pb[k][0]) for k in _KEYS]
  w = jnp.asarray(rng.normal(size=base[1].shape))
  f = lambda A_eq, b_eq: w @ solve_qp(*base[:6], A_eq, b_eq, schedule="lockstep").x
  g_A, g_b = jax.jit(jax.grad(f, argnums=(0, 1)))(base[6], base[7])
  dA = rng.normal(size=base[6].shape)
  db = rng.normal(size=base[7].shape)
  e = 1e-6
  batch = len(CLASSES) * CLASS_COUNT + CLASS_COUNT
  stack = [np.repeat(np.asarray(v)[None], batch, axis=0) for v in base]
  for j, sign in ((0, 1), (1, -1), (2, 1), (3, -1)):
    if j < 2:
      stack[6][j] = stack[6][j] + sign * e * dA
    else:
      stack[7][j] = stack[7][j] + sign * e * db
  sol = class_batch["lockstep"](*map(jnp.asarray, stack))
  assert np.all(np.asarray(sol.status[:4]) == QPStatus.SOLVED)
  val = np.asarray(sol.x[:4]) @ np.asarray(w)
  np.testing.assert_allclose(float(jnp.sum(g_A * dA)), (val[0] - val[1]) / (2 * e),
                             rtol=1e-5, atol=1e-7)
  np.testing.assert_allclose(float(jnp.sum(g_b * db)), (val[2] - val[3]) / (2 * e),
                             rtol=1e-5, atol=1e-7)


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


QPSOLVERS_PROBLEMS = ("get_qpgurabs", "get_qpgurdu", "get_qpgureq", "get_qpsut01", "get_qpsut02",
                      "get_qpsut03", "get_qpsut04", "get_qpsut05", "get_qptest")
_QPS_N = _QPS_M = _QPS_EQ = 10     # the largest of them: all padded to this


def _dense(a):
  return None if a is None else np.asarray(a.toarray() if hasattr(a, "toarray") else a,
                                           np.float64)


def _qpsolvers_problem(name):
  """(padded arrays, original arrays, known x or None). Padding: variables
  fixed at 0 (lb = ub = 0, P_ii = 1), rows 0 x <= inf, equalities 0 = 0."""
  problems = pytest.importorskip("qpsolvers.problems")
  made = getattr(problems, name)()
  prob, known = made if isinstance(made, tuple) else (made, None)
  P, q = _dense(prob.P), _dense(prob.q).reshape(-1)
  n = q.shape[0]
  G, h, A, b = _dense(prob.G), _dense(prob.h), _dense(prob.A), _dense(prob.b)
  lb = np.full(n, -np.inf) if prob.lb is None else _dense(prob.lb).reshape(-1)
  ub = np.full(n, np.inf) if prob.ub is None else _dense(prob.ub).reshape(-1)
  G = np.zeros((0, n)) if G is None else G.reshape(-1, n)
  h = np.zeros(0) if h is None else h.reshape(-1)
  A = np.zeros((0, n)) if A is None else A.reshape(-1, n)
  b = np.zeros(0) if b is None else b.reshape(-1)
  orig = dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h, A_eq=A, b_eq=b)
  N, M, E = _QPS_N, _QPS_M, _QPS_EQ
  Pp = np.eye(N)
  Pp[:n, :n] = P
  pad = lambda v, size, fill: np.concatenate([v, np.full(size - v.shape[0], fill)])
  padm = lambda a, rows: np.pad(a, ((0, rows - a.shape[0]), (0, N - n)))
  padded = dict(P=Pp, q=pad(q, N, 0.0), lb=pad(lb, N, 0.0), ub=pad(ub, N, 0.0),
                G=padm(G, M), h=pad(h, M, np.inf), A_eq=padm(A, E), b_eq=pad(b, E, 0.0))
  x_known = None if known is None or known.x is None else np.asarray(known.x, np.float64)
  return padded, orig, x_known


def test_qpsolvers_test_problems():
  """qpsolvers' shipped test problems (equalities included), against their
  known solutions (or daqp's where none is given), in float64, padded to one
  shape and solved in one batch on both schedules."""
  made = [_qpsolvers_problem(name) for name in QPSOLVERS_PROBLEMS]
  args = [jnp.asarray(np.stack([p[k] for p, _, _ in made])) for k in _KEYS]
  for s in SCHEDULES:
    sol = jax.tree_util.tree_map(np.asarray, jax.jit(jax.vmap(
        lambda *a: solve_qp(*a, schedule=s)))(*args))
    for c, (name, (_, orig, x_ref)) in enumerate(zip(QPSOLVERS_PROBLEMS, made)):
      n = orig["q"].shape[0]
      if x_ref is None:
        x_ref, ok = daqp_solve({k: v[None] for k, v in orig.items()}, 0)
        assert ok, name
      assert sol.status[c] == QPStatus.SOLVED, (s, name, QPStatus(int(sol.status[c])).name)
      x = sol.x[c, :n]
      P, q = orig["P"], orig["q"]
      f, f_ref = 0.5 * x @ P @ x + q @ x, 0.5 * x_ref @ P @ x_ref + q @ x_ref
      assert abs(f - f_ref) <= 1e-7 * (1 + abs(f_ref)), (s, name, f, f_ref)
      np.testing.assert_allclose(sol.x[c, n:], 0, atol=0, err_msg=name)
      if np.all(np.linalg.eigvalsh(P) > 1e-8 * np.abs(P).max()):   # unique minimizer
        np.testing.assert_allclose(x, x_ref, atol=1e-6 * (1 + np.abs(x_ref).max()),
                                   err_msg=(s, name))


def test_statuses_of_semidefinite_unbounded_indefinite_and_scaled_problems():
  """Red-team review 3, one batch of 2-variable problems:

  * a box-only problem with P = diag(1e8, 0): the minimizer is at the bound
    x2 = 1e4 (was SOLVED at x2 = 2181: one global scale of the dual residual
    let a large x hide a stationarity error of 1);
  * unbounded (P = diag(1, 0), q2 = -1, x2 free): never SOLVED (was SOLVED at 2e11);
  * rows scaled by 1e8: SOLVED, multipliers of the original rows;
  * P with an eigenvalue of -5e-5 (was NOT_CONVERGED) and -1e-12 relative:
    NOT_POSITIVE_DEFINITE; -1e-17 (rounding of a semidefinite P): solved.
  """
  inf = np.inf
  cases = [  # P, q, lb, ub, G, h
      (np.diag([1e8, 0.0]), [0.0, -1.0], [-1.0, -1e4], [1.0, 1e4], np.eye(2), [inf, inf]),
      (np.diag([1.0, 0.0]), [0.0, -1.0], [-inf, -inf], [inf, inf], np.eye(2), [inf, inf]),
      (np.eye(2), [-2.0, -2.0], [-inf, -inf], [inf, inf], 1e8 * np.eye(2), [1e8, 5e8]),
      (np.diag([1.0, -5e-5]), [0.0, 0.0], [-1.0, -1.0], [1.0, 1.0], np.eye(2), [inf, inf]),
      (np.diag([1.0, -1e-12]), [0.0, 1e-9], [-1.0, -1.0], [1.0, 1.0], np.eye(2), [inf, inf]),
      (np.diag([1.0, -1e-17]), [0.0, 1e-9], [-1.0, -1.0], [1.0, 1.0], np.eye(2), [inf, inf]),
  ]
  args = [jnp.asarray(np.stack([np.asarray(c[k], float) for c in cases])) for k in range(6)]
  for s in SCHEDULES:
    sol = jax.tree_util.tree_map(np.asarray, jax.jit(jax.vmap(
        lambda *a: solve_qp(*a, schedule=s)))(*args))
    st = sol.status
    assert st[0] == QPStatus.SOLVED, (s, st)
    np.testing.assert_allclose(sol.x[0], [0.0, 1e4], atol=1e-8)
    assert st[1] != QPStatus.SOLVED, (s, st, sol.x[1])
    assert st[2] == QPStatus.SOLVED, (s, st)
    np.testing.assert_allclose(sol.x[2], [1.0, 2.0], atol=1e-12)
    # 1 - 2 + 1e8 mu1 = 0 on the original row 1e8 x1 <= 1e8
    np.testing.assert_allclose(sol.row_multipliers[2], [1e-8, 0.0], rtol=1e-10, atol=1e-20)
    assert st[3] == QPStatus.NOT_POSITIVE_DEFINITE and st[4] == QPStatus.NOT_POSITIVE_DEFINITE, (
        s, st)
    assert st[5] == QPStatus.SOLVED, (s, st)
    np.testing.assert_allclose(sol.x[5], [0.0, -1.0], atol=1e-12)


@pytest.mark.slow  # ~10 s of compile (value and gradient); the values are in the fast set
def test_row_equilibration_keeps_gradients():
  """d x / d (G, h) through the power-of-two row scaling: central differences."""
  P = np.array([[2.0, 0.3], [0.3, 1.0]])
  q = np.array([-1.0, -1.0])
  G = np.array([[3e5, 1e5], [-1e-3, 2e-3]])
  h = np.array([1e5, 5e-4])
  f = jax.jit(lambda G, h: solve_qp(P, q, G=G, h=h).x @ np.array([1.0, -2.0]))
  gG, gh = jax.grad(f, argnums=(0, 1))(G, h)
  for arr, grad, k in ((G, gG, 0), (h, gh, 1)):
    for idx in np.ndindex(arr.shape):
      e = np.zeros_like(arr)
      step = 1e-6 * max(abs(arr[idx]), 1e-3)
      e[idx] = step
      args_p = [G, h]
      args_m = [G, h]
      args_p[k] = arr + e
      args_m[k] = arr - e
      fd = (f(*args_p) - f(*args_m)) / (2 * step)
      np.testing.assert_allclose(grad[idx], fd, rtol=1e-5, atol=1e-9 / step * 1e-6,
                                 err_msg=f"{'Gh'[k]}{idx}")


def test_throw_raises_cleanly_outside_jit(capfd):
  """Review 4, F16: eager throw=True printed a 'jax.debug.callback failed' traceback first."""
  with pytest.raises(ValueError, match=r"solve_qp: non-finite input"):
    solve_qp(np.eye(2) * np.nan, np.ones(2), throw=True)
  assert "callback failed" not in capfd.readouterr().err
  with pytest.raises(ValueError, match="solve_qp: throw must be True or False"):
    solve_qp(np.eye(2), np.ones(2), throw="yes")
