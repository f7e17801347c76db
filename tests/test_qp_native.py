"""Tests of the QP layer's compiled CPU kernel (jaxsafe.qp.native).

The reference is the XLA implementation of the same iterations (lockstep
schedule), itself tested against quadprog in test_qp.py; the statuses of bad
lanes are the ones test_qp.py documents for single problems.
"""

import threading

import numpy as np
import pytest
import jax
import jax.numpy as jnp

from jaxsafe.qp import QPStatus, native, solve_qp
from jaxsafe.qp import schedule as qp_schedule
from test_qp import random_problems

# numba is a dependency; a machine without it (a GPU box with a minimal
# install) still runs the rest of the QP tests.
pytest.importorskip("numba")

FIELDS = ("P", "q", "lb", "ub", "G", "h")


def _batched(schedule, **kwargs):
  return jax.jit(jax.vmap(lambda *a: solve_qp(*a, schedule=schedule, **kwargs)))


NATIVE = _batched("native")
LOCKSTEP = _batched("lockstep")


def _args(pb, dtype=jnp.float64):
  return [jnp.asarray(pb[k], dtype) for k in FIELDS]


def _assert_same(a, b, atol=1e-10):
  """Same statuses; on the other lanes same working sets and iterations, and
  the same numbers up to rounding. (A lane proved infeasible may reach its
  proof through another sequence of working sets: where a violated row
  depends on the working set, rounding-level multiplier directions decide
  whether one more partial step is taken first.)"""
  status = np.asarray(a.status)
  np.testing.assert_array_equal(status, np.asarray(b.status), err_msg="status")
  keep = status != QPStatus.INFEASIBLE
  for field in ("active_bounds", "active_rows", "iterations"):
    np.testing.assert_array_equal(np.asarray(getattr(a, field))[keep],
                                  np.asarray(getattr(b, field))[keep], err_msg=field)
  for field in ("x", "bound_multipliers", "row_multipliers", "primal_residual", "dual_residual"):
    np.testing.assert_allclose(np.asarray(getattr(a, field))[keep],
                               np.asarray(getattr(b, field))[keep],
                               rtol=0, atol=atol, err_msg=field)


def _bad_lanes(rng, n=4, m=3, count=40):
  """A batch mixing good problems with every kind of bad one (sizes shared
  with test_qp.py, so the compiled kernels are too)."""
  pb = random_problems(rng, n, m, count)
  kinds = {}
  pb["q"][0, 1] = np.nan;                         kinds[0] = QPStatus.NONFINITE_INPUT
  pb["P"][1, 2, 2] = np.inf;                      kinds[1] = QPStatus.NONFINITE_INPUT
  pb["lb"][2, 0], pb["ub"][2, 0] = 1.0, -1.0;     kinds[2] = QPStatus.INFEASIBLE_BOUNDS
  pb["h"][3, 1] = -np.inf;                        kinds[3] = QPStatus.INFEASIBLE
  pb["P"][4] = -np.eye(n);                        kinds[4] = QPStatus.NOT_POSITIVE_DEFINITE
  v = rng.standard_normal(n)
  pb["P"][5] = np.outer(v, v);                    kinds[5] = QPStatus.SOLVED  # semidefinite
  # contradictory rows g x <= -1 and -g x <= -1
  pb["G"][6, 0], pb["G"][6, 1] = v, -v
  pb["h"][6, 0], pb["h"][6, 1] = -1.0, -1.0;      kinds[6] = QPStatus.INFEASIBLE
  pb["lb"][7] = pb["ub"][7] = 0.25                # all fixed, rows off (h = inf)
  pb["h"][7] = np.inf;                            kinds[7] = QPStatus.SOLVED
  return pb, kinds


def test_bad_lanes_in_a_native_batch_get_their_status_and_leave_the_others_alone():
  pb, kinds = _bad_lanes(np.random.default_rng(3))
  nat, lock = NATIVE(*_args(pb)), LOCKSTEP(*_args(pb))
  status = np.asarray(nat.status)
  for lane, expected in kinds.items():
    assert status[lane] == expected, (lane, QPStatus(status[lane]).name, expected.name)
  good = np.setdiff1d(np.arange(len(status)), list(kinds))
  assert np.all(status[good] == QPStatus.SOLVED)
  np.testing.assert_allclose(np.asarray(nat.x)[good], pb["x"][good], atol=1e-8)
  assert np.all(np.isnan(np.asarray(nat.x)[[0, 1, 2, 3, 4, 6]]))
  assert np.all(np.isfinite(np.asarray(nat.x)[5]))
  np.testing.assert_allclose(np.asarray(nat.x)[7], 0.25, atol=0)
  _assert_same(nat, lock)


# Four programs (two budgets, two schedules) to compile: in the slow set (CI: -m slow).
@pytest.mark.slow
def test_iteration_budget_in_the_kernel_matches_xla():
  pb = random_problems(np.random.default_rng(4), 7, 6, 64)
  for budget in (0, 3):   # max_iter is per inner solve: the first try alone
    nat = _batched("native", max_iter=budget, max_outer=0)(*_args(pb))
    lock = _batched("lockstep", max_iter=budget, max_outer=0)(*_args(pb))
    _assert_same(nat, lock)
    assert np.all(np.asarray(nat.iterations) <= budget)
  assert np.any(np.asarray(nat.status) == QPStatus.NOT_CONVERGED)


def test_float32_native_batch_is_solved_within_the_stated_bound():
  pb = random_problems(np.random.default_rng(5), 7, 0, 200)
  sol = NATIVE(*_args(pb, jnp.float32))
  assert sol.x.dtype == jnp.float32
  solved = np.asarray(sol.status) == QPStatus.SOLVED
  assert solved.mean() > 0.99
  err = np.abs(np.asarray(sol.x, np.float64) - pb["x"]).max(axis=1)
  assert np.all(err[solved] <= 1e-4 * (1 + np.abs(pb["x"]).max(axis=1))[solved])


def test_results_do_not_depend_on_how_the_batch_is_split_over_threads(monkeypatch):
  pb = random_problems(np.random.default_rng(6), 7, 6, 600)
  args = _args(pb)
  split = NATIVE(*args)
  monkeypatch.setattr(native, "_MIN_LANES_PER_WORKER", 10**9)     # one chunk
  one = _batched("native")(*args)   # a new jit: the host function is read when traced
  for a, b in zip(jax.tree_util.tree_leaves(split), jax.tree_util.tree_leaves(one)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow  # four more compiles of the kernel path
def test_nested_vmap_and_gradients_through_the_kernel():
  pb = random_problems(np.random.default_rng(7), 4, 3, 128)
  args = _args(pb)
  nested = jax.jit(jax.vmap(jax.vmap(lambda *a: solve_qp(*a, schedule="native"))))
  sol2 = nested(*[a.reshape((4, 32) + a.shape[1:]) for a in args])
  flat = NATIVE(*args)
  np.testing.assert_array_equal(np.asarray(sol2.status).reshape(-1), np.asarray(flat.status))
  np.testing.assert_allclose(np.asarray(sol2.x).reshape(flat.x.shape), np.asarray(flat.x),
                             rtol=0, atol=1e-12)
  w = jnp.asarray(np.random.default_rng(8).standard_normal(flat.x.shape))
  grad = lambda schedule: jax.jit(jax.grad(lambda *a: jnp.sum(w * jax.vmap(
      lambda *b: solve_qp(*b, schedule=schedule))(*a).x), argnums=tuple(range(6))))(*args)
  for g_nat, g_lock in zip(grad("native"), grad("lockstep")):
    np.testing.assert_allclose(np.asarray(g_nat), np.asarray(g_lock), rtol=1e-8, atol=1e-8)


def test_concurrent_calls_from_threads():
  pb = random_problems(np.random.default_rng(9), 7, 0, 512)
  args = _args(pb)
  expected = NATIVE(*args)
  results, errors = [None] * 4, []

  def work(i):
    try:
      results[i] = NATIVE(*args).x.block_until_ready()
    except Exception as e:  # noqa: BLE001 - reported below
      errors.append(e)

  threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
  for t in threads:
    t.start()
  for t in threads:
    t.join()
  assert not errors, errors
  for x in results:
    np.testing.assert_array_equal(np.asarray(x), np.asarray(expected.x))


def test_auto_schedule_and_missing_numba(monkeypatch):
  if jax.default_backend() == "cpu":
    assert qp_schedule.batch_schedule("auto", 4096) == "native"
    assert qp_schedule.batch_schedule("auto", 64) == "lockstep"
  monkeypatch.setattr(native, "available", lambda: False)
  if jax.default_backend() == "cpu":
    assert qp_schedule.batch_schedule("auto", 4096) == "compact"
  with pytest.raises(ValueError, match="needs numba"):
    qp_schedule.batch_schedule("native", 4096)


def test_fixed_variables_in_a_native_batch():
  """Variables with lb == ub are held whatever their multiplier's sign (never
  dropped); checked lane by lane against the XLA loop and quadprog."""
  from test_qp import quadprog_solve
  rng = np.random.default_rng(10)
  pb = random_problems(rng, 7, 3, 200)
  for b in range(200):
    for i in rng.choice(7, 2, replace=False):
      pb["lb"][b, i] = pb["ub"][b, i] = rng.uniform(pb["lb"][b, i], pb["ub"][b, i])
  nat, lock = NATIVE(*_args(pb)), LOCKSTEP(*_args(pb))
  _assert_same(nat, lock)
  status = np.asarray(nat.status)
  assert np.mean(status == QPStatus.SOLVED) > 0.5
  for b in np.flatnonzero(status == QPStatus.SOLVED)[:50]:
    ref = quadprog_solve(*(pb[k][b] for k in FIELDS))
    np.testing.assert_allclose(np.asarray(nat.x[b]), ref, atol=1e-8)


def test_thread_pool_is_renewed_in_a_forked_child(monkeypatch):
  """A forked child has the parent's pool object but none of its threads:
  the kernel must not wait on it (a new pool per process id)."""
  parent = native._pool()
  assert native._pool() is parent
  monkeypatch.setattr(native.os, "getpid", lambda: -1)
  child = native._pool()
  assert child is not parent
  assert child.submit(lambda: 42).result(timeout=10) == 42
