"""Tests of project_command, the control law (2)-(3), and of tuning its damping
by gradient descent through the QP layer."""

import numpy as np
import pytest
import jax
import jax.numpy as jnp
import optax
import quadprog

from jaxsafe.constraints import joint_command_bounds
from jaxsafe.controller.control_law import (CommandStatus, command_solved, project_command,
                                 smooth_rows_for_step)
from jaxsafe.deceleration import max_deceleration_command
from jaxsafe.limits import JointLimits
from jaxsafe.qp import QPStatus

N = 3
DT = 0.02


@pytest.fixture(scope="module")
def limits():
  return JointLimits.create(q_min=[-2.5, -2.0, -2.0], q_max=[2.5, 2.0, 2.0],
                            v_max=[1.5, 1.5, 2.0], a_max=[8.0, 8.0, 10.0],
                            dtype=jnp.float64)


def _quadprog_lsq(J, xd, lam, lb, ub, G, h):
  n = J.shape[1]
  P = J.T @ J + lam * np.eye(n)
  C = np.concatenate([np.eye(n), -np.eye(n), -G], axis=0).T
  b = np.concatenate([lb, -ub, -h])
  return quadprog.solve_qp(P, J.T @ xd, C, b, 0)[0]


@pytest.fixture(scope="module")
def batched_command(limits):
  def one(q, qdot, J, xd, G, h):
    return project_command(limits, q, qdot, DT, J, xd, 0.05, obstacle_rows=(G, h))
  return jax.jit(jax.vmap(one))


def _random_states(limits, rng, count):
  q = rng.uniform(np.asarray(limits.q_min), np.asarray(limits.q_max), (count, N))
  # Push some joints close to a limit at speed, where F_P' and F_A bind.
  near = rng.random((count, N)) < 0.3
  q = np.where(near, np.asarray(limits.q_max) - rng.uniform(0, 0.05, (count, N)), q)
  qdot = rng.uniform(-1, 1, (count, N)) * np.asarray(limits.v_max)
  qdot = np.where(near, np.abs(qdot), qdot)
  J = rng.standard_normal((count, 2, N))
  xd = rng.standard_normal((count, 2)) * 2
  G = rng.standard_normal((count, 2, N))
  h = rng.uniform(-0.2, 0.5, (count, 2))
  return q, qdot, J, xd, G, h


def test_command_inside_box_and_matches_quadprog(limits, batched_command):
  rng = np.random.default_rng(0)
  q, qdot, J, xd, G, h = _random_states(limits, rng, 400)
  res = batched_command(*map(jnp.asarray, (q, qdot, J, xd, G, h)))
  cmd, lb, ub = map(np.asarray, (res.command, res.lb, res.ub))
  status = np.asarray(res.status)
  qp_status = np.asarray(res.qp.status)
  box_ok = np.all(lb <= ub, axis=1)
  assert np.all(status[~box_ok] == CommandStatus.INCOMPATIBLE_BOX)
  assert np.all(cmd[box_ok] >= lb[box_ok]) and np.all(cmd[box_ok] <= ub[box_ok])
  assert {CommandStatus.SOLVED, CommandStatus.FALLBACK_DECELERATION} <= set(status.tolist())
  for b in np.flatnonzero(box_ok):
    try:
      ref = _quadprog_lsq(J[b], xd[b], 0.05, lb[b], ub[b], G[b], h[b])
    except ValueError:     # quadprog: constraints are inconsistent
      assert qp_status[b] == QPStatus.INFEASIBLE, b
      assert status[b] == CommandStatus.FALLBACK_DECELERATION
      qdec = np.asarray(max_deceleration_command(limits, qdot[b], DT))
      np.testing.assert_allclose(cmd[b], np.clip(qdec, lb[b], ub[b]), atol=0)
      continue
    assert status[b] == CommandStatus.SOLVED, b
    np.testing.assert_allclose(cmd[b], ref, atol=1e-9)
    assert bool(res.rows_satisfied[b])


def test_smooth_rows_dropped_when_deceleration_violates_them(limits):
  q = jnp.zeros(N)
  qdot = jnp.array([1.0, 0.0, 0.0])
  J = jnp.eye(2, N)
  xd = jnp.array([2.0, 0.0])
  qdec = max_deceleration_command(limits, qdot, DT)       # (32): 1 - 8 * 0.02 = 0.84
  # F_C row qdot_1 <= 0.5: violated by qdec -> dropped (Algorithm 2).
  G_c, h_c = jnp.array([[1.0, 0.0, 0.0]]), jnp.array([0.5])
  assert float(qdec[0]) > 0.5
  f = jax.jit(lambda G, h: project_command(limits, q, qdot, DT, J, xd, 0.01, smooth_rows=(G, h)))
  res = f(G_c, h_c)
  assert res.status == CommandStatus.SOLVED_WITHOUT_SMOOTH_ROWS
  assert not bool(res.smooth_rows_used)
  assert float(res.command[0]) > 0.5
  # Row qdot_1 <= 0.9: satisfied by qdec -> kept and binding.
  res = f(G_c, jnp.array([0.9]))
  assert res.status == CommandStatus.SOLVED and bool(res.smooth_rows_used)
  assert float(res.command[0]) == pytest.approx(0.9, abs=1e-12)


def test_smooth_rows_relaxed_to_the_braking_or_the_current_command(limits):
  """smooth_policy="relax": a violated F_C row is loosened to what one admissible
  witness reaches (the maximum deceleration (32) or the current velocity), and
  the command is the QP's on the loosened rows (quadprog on the same data)."""
  q = jnp.zeros(N)
  J, xd = jnp.eye(2, N), jnp.array([2.0, 0.0])
  f = jax.jit(lambda qdot, G, h: project_command(limits, q, qdot, DT, J, xd, 0.01,
                                                 smooth_rows=(G, h), smooth_policy="relax"))
  # qdot_1 <= 0.5 from qdot_1 = 1: (32) gives 0.84, the current 1.0 -> h' = 0.84
  qdot = jnp.array([1.0, 0.0, 0.0])
  res = f(qdot, jnp.array([[1.0, 0.0, 0.0]]), jnp.array([0.5]))
  assert res.status == CommandStatus.SOLVED_WITH_RELAXED_SMOOTH_ROWS
  assert bool(res.smooth_rows_used) and bool(command_solved(res.status))
  assert float(res.command[0]) == pytest.approx(0.84, abs=1e-12)
  # qdot_1 - 2 qdot_2 <= -0.1 from (1, 0.5): current 0 < braking 0.16 -> h' = 0
  qdot = jnp.array([1.0, 0.5, 0.0])
  G, h = np.array([[1.0, -2.0, 0.0]]), np.array([-0.1])
  res = f(qdot, jnp.asarray(G), jnp.asarray(h))
  assert res.status == CommandStatus.SOLVED_WITH_RELAXED_SMOOTH_ROWS
  ref = _quadprog_lsq(np.eye(2, N), np.asarray(xd), 0.01, np.asarray(res.lb), np.asarray(res.ub),
                      G, np.array([0.0]))
  np.testing.assert_allclose(np.asarray(res.command), ref, atol=1e-9)
  assert float(G[0] @ np.asarray(res.command)) <= 1e-12
  # a row that (32) satisfies is kept as given: same command as "drop"
  G_ok, h_ok = jnp.array([[1.0, 0.0, 0.0]]), jnp.array([0.9])
  kept = f(jnp.array([1.0, 0.0, 0.0]), G_ok, h_ok)
  assert kept.status == CommandStatus.SOLVED
  assert float(kept.command[0]) == pytest.approx(0.9, abs=1e-12)
  with pytest.raises(ValueError, match="smooth_policy"):
    project_command(limits, q, qdot, DT, J, xd, 0.01, smooth_rows=(G_ok, h_ok),
                    smooth_policy="soften")


def test_relaxed_rows_are_compatible_by_construction(limits):
  """Random states and rows: h' >= h; rows unchanged where a witness satisfies all of
  them; some witness in the box satisfies every loosened row, so the QP on the box and
  F_C alone is always solved (quadprog, on the rows loosened by 1e-10 because the
  feasible set may be a single vertex, gives the same command)."""
  rng = np.random.default_rng(3)
  count = 200
  lo, hi = np.asarray(limits.q_min), np.asarray(limits.q_max)
  q = rng.uniform(0.5 * lo, 0.5 * hi, size=(count, N))
  qdot = rng.uniform(-1.2, 1.2, size=(count, N))
  G = rng.normal(size=(count, 4, N))
  h = rng.normal(scale=0.3, size=(count, 4))
  J, xd = np.eye(2, N), np.array([1.0, -1.0])

  def one(q, qdot, G, h):
    lb, ub = joint_command_bounds(limits, q, qdot, DT)
    qdec = max_deceleration_command(limits, qdot, DT)
    h2, compatible = smooth_rows_for_step(G, h, qdec, qdot, lb, ub, "relax")
    res = project_command(limits, q, qdot, DT, J, xd, 0.01, smooth_rows=(G, h),
                          smooth_policy="relax")
    return lb, ub, qdec, h2, compatible, res

  lb, ub, qdec, h2, compatible, res = jax.tree.map(
      np.asarray, jax.jit(jax.vmap(one))(*map(jnp.asarray, (q, qdot, G, h))))
  assert np.all(h2 >= h)
  assert set(res.status.tolist()) <= {CommandStatus.SOLVED, CommandStatus.SOLVED_WITH_RELAXED_SMOOTH_ROWS}
  for b in range(count):
    Gb, hb = G[b], h[b]
    now_in_box = np.all((qdot[b] >= lb[b]) & (qdot[b] <= ub[b]))
    if np.all(Gb @ qdec[b] <= hb) or (now_in_box and np.all(Gb @ qdot[b] <= hb)):
      np.testing.assert_array_equal(h2[b], hb)
    assert bool(compatible[b]) == bool(np.all(Gb @ qdec[b] <= hb))
    assert (res.status[b] == CommandStatus.SOLVED) == bool(compatible[b])
    witnesses = [qdec[b]] + ([qdot[b]] if now_in_box else [])
    # (h2 is G w as JAX rounds it: allow the last bits of the product)
    assert any(np.all(Gb @ w <= h2[b] + 1e-12) and np.all(w >= lb[b]) and np.all(w <= ub[b])
               for w in witnesses)
    ref = _quadprog_lsq(J, xd, 0.01, lb[b], ub[b], Gb, h2[b] + 1e-10)
    np.testing.assert_allclose(res.command[b], ref, atol=1e-6)


def test_past_limit_and_nan_state_are_not_safe(limits):
  f = jax.jit(lambda q, qdot: project_command(limits, q, qdot, DT, jnp.eye(2, N),
                                              jnp.ones(2), 0.1))
  res = f(jnp.array([2.6, 0.0, 0.0]), jnp.zeros(N))         # past q_max of joint 0
  assert res.status == CommandStatus.INCOMPATIBLE_BOX
  res = f(jnp.array([jnp.nan, 0.0, 0.0]), jnp.zeros(N))
  assert res.status == CommandStatus.INCOMPATIBLE_BOX
  assert res.qp.status != QPStatus.SOLVED


def test_rows_as_control_constraints_equal_the_tuple_form(limits):
  from jaxsafe.constraints import ControlConstraints
  rng = np.random.default_rng(1)
  q, qdot, J, xd, G, h = (jnp.asarray(a[0]) for a in _random_states(limits, rng, 1))
  as_tuple = project_command(limits, q, qdot, DT, J, xd, 0.05, obstacle_rows=(G, h),
                             smooth_rows=(G[:1], h[:1] + 1.0))
  as_type = project_command(limits, q, qdot, DT, J, xd, 0.05,
                            obstacle_rows=ControlConstraints.from_rows(G, h),
                            smooth_rows=ControlConstraints.from_rows(G[:1], h[:1] + 1.0))
  np.testing.assert_array_equal(as_type.command, as_tuple.command)
  assert int(as_type.status) == int(as_tuple.status)
  with pytest.raises(ValueError, match="rows only"):
    project_command(limits, q, qdot, DT, J, xd, 0.05,
                    obstacle_rows=ControlConstraints(-jnp.ones(N), jnp.ones(N), G, h))


def test_bad_shapes_raise(limits):
  with pytest.raises(ValueError, match="jacobian"):
    project_command(limits, jnp.zeros(N), jnp.zeros(N), DT, jnp.eye(2, 4), jnp.ones(2), 0.1)
  with pytest.raises(ValueError, match="obstacle_rows"):
    project_command(limits, jnp.zeros(N), jnp.zeros(N), DT, jnp.eye(2, N), jnp.ones(2), 0.1,
                    obstacle_rows=(jnp.ones((1, 2)), jnp.ones(1)))


# ------------------------------------------------- tuning the damping (optax)

LINKS = jnp.array([0.5, 0.4, 0.3])
TARGET = jnp.array([0.3, 0.75])


def _tip(q):
  angles = jnp.cumsum(q)
  return jnp.array([jnp.sum(LINKS * jnp.cos(angles)), jnp.sum(LINKS * jnp.sin(angles))])


def make_tracking_loss(limits, steps=40, gain=4.0, effort=0.02):
  """Tracking cost of a planar 3-link arm driven by the control law (2)-(3)."""
  def loss(log_damping):
    damping = jnp.exp(log_damping)

    def step(state, _):
      q, qdot = state
      J = jax.jacfwd(_tip)(q)
      xdot_des = gain * (TARGET - _tip(q))
      res = project_command(limits, q, qdot, DT, J, xdot_des, damping)
      q_next = q + DT * res.command
      cost = jnp.sum((_tip(q_next) - TARGET) ** 2) + effort * jnp.sum(res.command ** 2)
      return (q_next, res.command), (cost, res.status)

    q0 = jnp.array([0.3, 1.2, 0.9], jnp.float64)
    _, (costs, status) = jax.lax.scan(step, (q0, jnp.zeros(N, jnp.float64)), None, length=steps)
    return DT * jnp.sum(costs), status
  return loss


# A use of the gradients (optax over a closed loop; ~12 s of compile): the slow set (CI: -m
# slow); the gradients themselves are checked by finite differences in test_qp.
@pytest.mark.slow
def test_tuning_damping_by_gradient_descent(limits):
  loss = make_tracking_loss(limits)
  value_and_grad = jax.jit(jax.value_and_grad(loss, has_aux=True))
  value = jax.jit(lambda x: loss(x)[0])
  x = jnp.asarray(np.log(1.0))
  (l0, status), g = value_and_grad(x)
  assert np.all(np.asarray(status) == CommandStatus.SOLVED)
  # Exact gradient through 40 QP solves (joint limits active) vs central differences.
  h = 1e-5
  fd = (value(x + h) - value(x - h)) / (2 * h)
  np.testing.assert_allclose(float(g), float(fd), rtol=1e-5)
  opt = optax.adam(0.2)
  opt_state = opt.init(x)
  for _ in range(15):
    (l, _), g = value_and_grad(x)
    updates, opt_state = opt.update(g, opt_state)
    x = optax.apply_updates(x, updates)
  l_final = value(x)
  assert float(l_final) < 0.9 * float(l0), (float(l0), float(l_final), float(jnp.exp(x)))
