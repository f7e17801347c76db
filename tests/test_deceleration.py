"""Closed-form maximum-deceleration stops (32) against a step-by-step loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsafe
from jaxsafe.deceleration import (continuous_stop_distance, discrete_stop_distance,
                                  max_deceleration_command, stop_profile,
                                  stop_state, stop_steps, stop_trajectory)
from jaxsafe.limits import JointLimits


def reference_command(qdot, a_min, a_max, dt):
  """(32) written out as the paper states it, one scalar at a time."""
  if qdot >= -a_min * dt:
    return qdot + a_min * dt
  if qdot <= -a_max * dt:
    return qdot + a_max * dt
  return 0.0


def reference_stop(q, qdot, a_min, a_max, dt, max_steps=100_000):
  """Applies (32) step by step until rest; returns positions, velocities."""
  qs, vs = [q], [qdot]
  while vs[-1] != 0.0 and len(qs) <= max_steps:
    v = reference_command(vs[-1], a_min, a_max, dt)
    qs.append(qs[-1] + dt * v)
    vs.append(v)
  return np.array(qs), np.array(vs)


def test_paper_worked_example_sect_1_3():
  """1.0 rad/s at 2 rad/s^2 stops in 0.5 s over 0.25 rad; discrete within O(dt)."""
  limits = JointLimits.create(-10, 10, 5, 2.0)
  for dt in (0.01, 0.002, 0.0005):
    p = stop_profile(limits, jnp.zeros(1), jnp.ones(1), dt)
    assert float(p.continuous_stop_time[0]) == pytest.approx(0.5)
    assert float(p.continuous_stop_displacement[0]) == pytest.approx(0.25)
    assert abs(float(p.stop_time[0]) - 0.5) <= dt
    # Exact discrete distance is v^2/(2a) - v dt / 2 when v is a multiple of a dt.
    assert float(p.stop_displacement[0]) == pytest.approx(0.25 - 0.5 * dt, abs=1e-12)
    assert abs(float(p.stop_displacement[0]) - 0.25) <= 1.0 * dt


def test_command_matches_equation_32():
  rng = np.random.default_rng(0)
  limits = JointLimits.create(-np.ones(4), np.ones(4), 3.0, [2.0, 1.0, 0.5, 4.0],
                              a_min=[-1.0, -2.0, -0.5, -3.0])
  dt = 0.01
  for qdot in rng.uniform(-0.1, 0.1, size=(200, 4)):
    got = np.asarray(max_deceleration_command(limits, qdot, dt))
    want = [reference_command(v, float(limits.a_min[i]), float(limits.a_max[i]), dt)
            for i, v in enumerate(qdot)]
    np.testing.assert_allclose(got, want, atol=1e-15)



@pytest.mark.parametrize("alpha", [1.0, 0.9])
def test_closed_form_equals_step_by_step_loop(alpha):
  rng = np.random.default_rng(1)
  limits = JointLimits.create(-np.ones(3), np.ones(3), 2.0, [2.0, 1.0, 3.0],
                              a_min=[-1.5, -2.0, -0.7])
  dt = 0.004
  num = 1200
  traj = jax.jit(jax.vmap(lambda q, v: stop_trajectory(limits, q, v, dt, num, alpha)))
  qs0 = rng.uniform(-1, 1, (40, 3))
  vs0 = rng.uniform(-2, 2, (40, 3))
  vs0[0] = [0.0, 1e-9, -1e-9]          # already (almost) at rest
  vs0[1] = [2 * 1.5 * dt, -2 * 1.0 * dt, 0.5 * dt]  # exact multiples of a dt
  q_all, v_all = (np.asarray(x) for x in traj(qs0, vs0))
  steps = np.asarray(jax.vmap(lambda v: stop_steps(limits, v, dt, alpha))(vs0))
  for b in range(len(qs0)):
    for j in range(3):
      a_min = float(limits.a_min[j]) * alpha
      a_max = float(limits.a_max[j]) * alpha
      q_ref, v_ref = reference_stop(qs0[b, j], vs0[b, j], a_min, a_max, dt)
      assert int(steps[b, j]) == len(q_ref) - 1, (b, j)
      k = min(len(q_ref), num + 1)
      np.testing.assert_allclose(q_all[b, :k, j], q_ref[:k], atol=1e-12)
      np.testing.assert_allclose(v_all[b, :k, j], v_ref[:k], atol=1e-12)
      # at rest after the stop
      np.testing.assert_allclose(q_all[b, k:, j], q_ref[-1], atol=1e-12)
      np.testing.assert_array_equal(v_all[b, k:, j], 0.0)


def test_stop_state_at_traced_step_and_profile_agree():
  limits = JointLimits.create(-1, 1, 1.5, 2.0)
  dt = 0.002
  q0, v0 = jnp.array([0.1]), jnp.array([1.3])
  p = stop_profile(limits, q0, v0, dt)
  q_end, v_end = jax.jit(lambda k: stop_state(limits, q0, v0, dt, k))(p.stop_steps[0])
  np.testing.assert_allclose(q_end, p.stop_position, atol=1e-14)
  assert float(v_end[0]) == 0.0
  _, v_before = stop_state(limits, q0, v0, dt, p.stop_steps[0] - 1)
  assert float(v_before[0]) > 0.0


def test_discrete_distance_converges_to_continuous():
  speeds = jnp.linspace(0.0, 3.0, 101)
  for dt in (0.01, 0.001):
    err = discrete_stop_distance(speeds, 2.0, dt) - continuous_stop_distance(speeds, 2.0)
    assert float(jnp.max(jnp.abs(err))) <= float(speeds.max()) * dt
    assert float(jnp.max(err)) <= 1e-15  # discrete never travels further


def test_non_finite_velocity_never_stops():
  limits = JointLimits.create(-1, 1, 1.5, 2.0)
  steps = stop_steps(limits, jnp.array([jnp.nan]), 0.002)
  assert int(steps[0]) == np.iinfo(np.int32).max
  p = stop_profile(limits, jnp.zeros(1), jnp.array([jnp.inf]), 0.002)
  assert not np.isfinite(float(p.stop_position[0]))


def test_float32_matches_float64():
  rng = np.random.default_rng(2)
  l64 = JointLimits.create(-np.ones(2), np.ones(2), 1.5, 2.0)
  l32 = l64.astype(jnp.float32)
  q0, v0 = rng.uniform(-1, 1, (100, 2)), rng.uniform(-1.5, 1.5, (100, 2))
  f = lambda l: jax.vmap(lambda q, v: stop_trajectory(l, q, v, 0.002, 400))(
      q0.astype(l.dtype), v0.astype(l.dtype))
  q64, _ = f(l64)
  q32, _ = f(l32)
  assert q32.dtype == jnp.float32
  np.testing.assert_allclose(q32, q64, atol=2e-5)


# ------------------------------------------------------ review 4 (inputs): F08, F16
def test_stop_profile_and_trajectory_check_shapes_dtypes_and_scalars():
  """F08: (2,) q for one joint was broadcast, complex q lost its imaginary part, a (2,) dt
  was broadcast, alpha=True was accepted, dt="0.002" gave a numpy TypeError."""
  limits = JointLimits.create(-1.0, 1.0, 1.5, 2.0)
  q, v = jnp.array([0.7]), jnp.array([1.2])
  cases = [
      (lambda: stop_profile(limits, jnp.array([0.7, 0.1]), v, 0.002),
       r"stop_profile: q must have shape \(1,\)"),
      (lambda: stop_profile(limits, jnp.ones((3, 1, 1)), jnp.ones((3, 1, 1)), 0.002),
       r"stop_profile: q must have shape \(1,\)"),
      (lambda: stop_profile(limits, jnp.array([0.1 + 1j]), v, 0.002), "q must be a real"),
      (lambda: stop_profile(limits, q, v, jnp.array([0.002, 0.002])),
       r"stop_profile: dt must have shape \(\)"),
      (lambda: stop_profile(limits, q, v, 0.002, alpha=True), "alpha must be a real number"),
      (lambda: stop_profile(limits, q, v, "0.002"), "stop_profile: dt must be a real"),
      (lambda: stop_trajectory(limits, q, jnp.ones(2), 0.002, 3),
       r"stop_trajectory: qdot must have shape \(1,\)"),
      (lambda: stop_trajectory(limits, q, v, 0.002, 10**12),
       "stop_trajectory: num_steps must be an integer <="),
      (lambda: stop_trajectory(limits, q, v, 0.002, 10**9), "stop_trajectory: num_steps = "),
  ]
  for call, words in cases:
    with pytest.raises(ValueError, match=words):
      call()


def test_per_joint_alpha_is_each_joints_own_scalar_stop():
  """alpha (and joint_command_bounds' deceleration) may be one value per joint, (n,)
  (refused as a non-scalar for a while: red-team review 5); each joint stops as with
  its own scalar."""
  limits = JointLimits.create([-1.0, -1.0], [1.0, 1.0], 1.5, 2.0)
  q, v, alpha = jnp.array([0.5, 0.5]), jnp.array([1.0, 1.0]), np.array([0.5, 1.0])
  both = stop_profile(limits, q, v, 0.002, alpha).stop_position
  one_by_one = [stop_profile(limits, q, v, 0.002, float(a)).stop_position[k]
                for k, a in enumerate(alpha)]
  np.testing.assert_allclose(both, one_by_one, rtol=0, atol=1e-15)
  lb, ub = jaxsafe.joint_command_bounds(limits, q, v, 0.002, deceleration=alpha)
  for k, a in enumerate(alpha):
    lb_k, ub_k = jaxsafe.joint_command_bounds(limits, q, v, 0.002, deceleration=float(a))
    assert (lb[k], ub[k]) == (lb_k[k], ub_k[k])
  for bad, words in ((np.array([0.5, 1.5]), r"must be in \(0, 1\]"),
                     (np.array([0.5, 0.5, 0.5]), r"alpha must have shape \(2,\)"),
                     (np.array([True, True]), "must be real numbers")):
    with pytest.raises(ValueError, match=words):
      stop_profile(limits, q, v, 0.002, bad)
  traced = jax.jit(lambda a: stop_profile(limits, q, v, 0.002, a).stop_position)
  out = traced(jnp.array([0.5, 2.0]))
  assert out[0] == both[0] and np.isnan(out[1])


def test_invalid_traced_dt_or_alpha_give_nan_stops_not_shorter_ones():
  """F08: under jit alpha = 2 gave a shorter stop (0.8788 for 1.0588), dt < 0 gave q."""
  limits = JointLimits.create(-1.0, 1.0, 1.5, 2.0)
  q, v = jnp.array([0.7]), jnp.array([1.2])
  by_alpha = jax.jit(lambda a: stop_profile(limits, q, v, 0.002, a).stop_position)
  assert float(by_alpha(1.0)[0]) == pytest.approx(1.0588)
  for bad in (2.0, -0.5, 0.0, np.nan):
    assert np.isnan(by_alpha(bad)).all(), bad
  by_dt = jax.jit(lambda d: stop_profile(limits, q, v, d))
  p = by_dt(-0.002)
  assert np.isnan(p.stop_position).all() and int(p.stop_steps[0]) == np.iinfo(np.int32).max
  traj = jax.jit(lambda a: stop_trajectory(limits, q, v, 0.002, 3, a)[0])(2.0)
  assert np.isnan(traj[1:]).all()
