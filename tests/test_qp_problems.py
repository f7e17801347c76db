"""Problem generators and references for the QP robustness tests (issue 11).

Used by tests/test_qp_robust.py and benchmarks/qp_robustness.py. The tests
here only check the generators themselves (feasible classes are feasible,
the infeasible class is not), with the independent references.
"""

import numpy as np
import daqp
import quadprog
from scipy.optimize import lsq_linear

CLASSES = ("well", "cond1e8", "cond1e12", "nearly_singular", "degenerate", "duplicated_rows",
           "fixed", "equalities", "infeasible")
N, M, M_EQ = 8, 10, 2


def arm_least_squares(rng, count, rows=False, n=7, k=6):
  """Damped least squares of a redundant arm: rank-6 Jacobian of 7 joints.

  ``min 1/2 |J x - b|^2 + 1/2 d |x|^2`` over the velocity box ``|x_i| <= v_i``
  and, with ``rows``, 3 rows ``G x <= h`` with ``h > 0`` (0 is feasible).
  """
  A = rng.normal(size=(count, k, n)) * rng.uniform(0.2, 1.0, size=(count, 1, n))
  b = rng.normal(size=(count, k)) * rng.uniform(0.5, 4.0, size=(count, 1))
  v = rng.uniform(0.5, 2.0, size=(count, n))
  pb = dict(A=A, b=b, lb=-v, ub=v)
  if rows:
    pb["G"] = rng.normal(size=(count, 3, n))
    pb["h"] = rng.uniform(0.05, 1.0, size=(count, 3))
  return pb


def lsq_objective(pb, i, damping, x):
  r = pb["A"][i] @ x - pb["b"][i]
  return 0.5 * r @ r + 0.5 * damping * x @ x


def lsq_reference(pb, i, damping):
  """(ok, objective): BVLS on the augmented system (box only), else daqp on
  the normal equations plus the best of a BVLS-warm check (rows)."""
  A, b = pb["A"][i], pb["b"][i]
  n = A.shape[1]
  Aa = np.concatenate([A, np.sqrt(damping) * np.eye(n)])
  ba = np.concatenate([b, np.zeros(n)])
  if "G" not in pb:
    r = lsq_linear(Aa, ba, bounds=(pb["lb"][i], pb["ub"][i]), method="bvls", tol=1e-14)
    return r.status >= 0, lsq_objective(pb, i, damping, r.x)
  P = A.T @ A + damping * np.eye(n)
  x, ok = _daqp(P, -A.T @ b, pb["lb"][i], pb["ub"][i], pb["G"][i], pb["h"][i])
  return ok, lsq_objective(pb, i, damping, x) if ok else np.nan


def _daqp(P, q, lb, ub, G, h, A_eq=None, b_eq=None):
  n = q.shape[0]
  A_eq = np.zeros((0, n)) if A_eq is None else A_eq
  b_eq = np.zeros(0) if b_eq is None else b_eq
  A = np.concatenate([np.eye(n), G, A_eq])
  bu = np.concatenate([np.minimum(ub, 1e30), h, b_eq])
  bl = np.concatenate([np.maximum(lb, -1e30), np.full(len(h), -1e30), b_eq])
  sense = np.concatenate([np.zeros(n + len(h)), np.full(len(b_eq), 5)]).astype(np.int32)
  x, _, exitflag, _ = daqp.solve(np.ascontiguousarray(P), np.ascontiguousarray(q),
                                 np.ascontiguousarray(A), bu, bl, sense)
  return np.asarray(x), exitflag == 1


def daqp_solve(pb, i):
  """(x, solved) of daqp on problem i of a class."""
  return _daqp(*(pb[k][i] for k in ("P", "q", "lb", "ub", "G", "h", "A_eq", "b_eq")))


def objective(pb, i, damping, x):
  if damping is not None:
    return lsq_objective(pb, i, damping, x)
  return 0.5 * x @ pb["P"][i] @ x + pb["q"][i] @ x


def _spectrum_P(rng, count, n, lo_exp):
  Q = np.linalg.qr(rng.normal(size=(count, n, n)))[0]
  ev = 10.0 ** rng.uniform(lo_exp, 0, size=(count, n))
  ev[:, 0], ev[:, 1] = 1.0, 10.0 ** lo_exp
  return np.einsum("bij,bj,bkj->bik", Q, ev, Q)


def random_class(name, rng, count, n=N, m=M):
  """A batch of one problem class; ``feasible`` says whether all are feasible."""
  if name in ("cond1e8", "cond1e12"):
    P = _spectrum_P(rng, count, n, -8 if name == "cond1e8" else -12)
  elif name == "nearly_singular":
    B = rng.normal(size=(count, n, n - 2))
    P = np.einsum("bik,bjk->bij", B, B) + 1e-13 * np.eye(n)
  else:
    B = rng.normal(size=(count, n + 1, n))
    P = np.einsum("bki,bkj->bij", B, B) + 0.05 * np.eye(n)
  x_f = rng.uniform(-0.5, 0.5, size=(count, n))           # a feasible point
  lb = x_f - rng.uniform(0.1, 1.5, size=(count, n))
  ub = x_f + rng.uniform(0.1, 1.5, size=(count, n))
  G = rng.normal(size=(count, m, n))
  h = np.einsum("bkn,bn->bk", G, x_f) + rng.uniform(0.0, 0.5, size=(count, m))
  q = rng.normal(size=(count, n)) * 3
  A_eq = np.zeros((count, 0, n))
  b_eq = np.zeros((count, 0))
  feasible = True
  if name == "degenerate":
    # Weakly active constraints: q makes x_f stationary with multipliers 0
    # on rows active at x_f (h = G x_f on half of them).
    h[:, : m // 2] = np.einsum("bkn,bn->bk", G[:, : m // 2], x_f)
    q = -np.einsum("bij,bj->bi", P, x_f)
  elif name == "duplicated_rows":
    G[:, m // 2:] = G[:, : m - m // 2]
    h[:, m // 2:] = h[:, : m - m // 2]
  elif name == "fixed":
    fix = rng.random(size=(count, n)) < 0.3
    lb = np.where(fix, x_f, lb)
    ub = np.where(fix, x_f, ub)
  elif name == "equalities":
    A_eq = rng.normal(size=(count, M_EQ, n))
    b_eq = np.einsum("bkn,bn->bk", A_eq, x_f)
  elif name == "infeasible":
    # Two rows g x <= h_1, -g x <= -h_1 - gap: no common point (with the box).
    gap = rng.uniform(0.05, 1.0, size=count)
    G[:, -1] = -G[:, 0]
    h[:, -1] = -h[:, 0] - gap
    feasible = False
  return dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h, A_eq=A_eq, b_eq=b_eq, feasible=feasible)


def pad_equalities(pb, rows=M_EQ):
  """``pb`` with its equality rows padded to ``rows`` by zero rows ``0 = 0``
  (never held, they change nothing): every class then has one shape, one
  compile."""
  count, have, n = pb["A_eq"].shape
  if have < rows:
    pb["A_eq"] = np.concatenate([pb["A_eq"], np.zeros((count, rows - have, n))], axis=1)
    pb["b_eq"] = np.concatenate([pb["b_eq"], np.zeros((count, rows - have))], axis=1)
  return pb


def quadprog_feasible(pb, i):
  """Feasibility by quadprog on the projection problem min |x|^2."""
  n = pb["q"].shape[1]
  C = np.concatenate([pb["A_eq"][i], np.eye(n), -np.eye(n), -pb["G"][i]]).T
  bb = np.concatenate([pb["b_eq"][i], pb["lb"][i], -pb["ub"][i], -pb["h"][i]])
  try:
    quadprog.solve_qp(np.eye(n), np.zeros(n), C, bb, pb["A_eq"].shape[1])
    return True
  except ValueError:
    return False


def test_generated_classes_are_as_labelled():
  for name in CLASSES:
    pb = random_class(name, np.random.default_rng(1), 20)
    for i in range(20):
      assert quadprog_feasible(pb, i) == pb["feasible"], (name, i)


def test_least_squares_reference_solves_the_family():
  pb = arm_least_squares(np.random.default_rng(2), 10)
  for i in range(10):
    ok, f = lsq_reference(pb, i, 1e-10)
    assert ok and np.isfinite(f)
