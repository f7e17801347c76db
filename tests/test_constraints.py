"""Control constraints (18)-(29): formulas, the (27) sign, (30), (25) and Proposition 4."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsafe.constraints import (acceleration_bounds, compatible_position_bounds, describe_violations,
                                 estate_check, is_incompatible,
                                 naive_position_bounds, reduced_position_limits,
                                 joint_command_bounds)
from jaxsafe.deceleration import max_deceleration_command, stop_profile
from jaxsafe.controller.joint_loop import joint_closed_loop, push_toward_limit
from jaxsafe.limits import JointLimits

EXP1 = dict(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0)  # Experiment 1 (Sect. 5.2)


def test_estate_check_margins_and_nan():
  limits = JointLimits.create([-1, -1], [1, 1], 1.5, 2.0)
  c = estate_check(limits, jnp.array([1.2, 0.0]), jnp.array([0.0, -2.0]),
                   qddot=jnp.array([0.0, 3.0]))
  np.testing.assert_allclose(c.margin[0], [0.2, -1.0])   # (10)
  np.testing.assert_allclose(c.margin[3], [-1.5, 0.5])   # (13)
  np.testing.assert_allclose(c.margin[4], [-2.0, 1.0])   # (14)
  assert c.violated[0, 0] and c.violated[3, 1] and c.violated[4, 1]
  assert not bool(c.instant_safe)
  ok = estate_check(limits, jnp.zeros(2), jnp.zeros(2))
  assert bool(ok.instant_safe)
  nan = estate_check(limits, jnp.array([jnp.nan, 0.0]), jnp.zeros(2))
  assert not bool(nan.instant_safe)
  assert describe_violations(limits, c) == [
      "position_max (10) on joint 'joint0' by 0.2",
      "velocity_min (13) on joint 'joint1' by 0.5",
      "acceleration_max (14) on joint 'joint1' by 1"]
  assert describe_violations(limits, nan) == [
      "position_max (10) on joint 'joint0' by a non-finite amount",
      "position_min (11) on joint 'joint0' by a non-finite amount"]


def test_estate_check_on_a_batch_equals_per_state():
  rng = np.random.default_rng(4)
  limits = JointLimits.create([-1, -2, -1], [1, 2, 1], 1.5, 2.0)
  q = rng.uniform(-2.2, 2.2, (500, 3))
  qdot = rng.uniform(-2, 2, (500, 3))
  batch = jax.jit(lambda a, b: estate_check(limits, a, b))(q, qdot)
  assert batch.margin.shape == (500, 6, 3)
  for i in range(0, 500, 50):
    one = estate_check(limits, q[i], qdot[i])
    np.testing.assert_array_equal(batch.violated[i], one.violated)
  brute = np.all((q >= [-1, -2, -1]) & (q <= [1, 2, 1]) & (np.abs(qdot) <= 1.5), axis=1)
  np.testing.assert_array_equal(batch.instant_safe, brute)


def test_naive_velocity_and_acceleration_bounds_match_paper():
  q_min, q_max, dt = -1.0, 1.0, 0.01
  q, qdot = 0.3, 0.7
  lb, ub = naive_position_bounds(q, q_min, q_max, dt)
  assert ub == pytest.approx((q_max - q) / dt)        # (18)
  assert -lb == pytest.approx((q - q_min) / dt)       # (19): -qdot <= (q - q_m)/dt
  limits = JointLimits.create(q_min, q_max, 1.5, 2.0, a_min=-3.0)
  lb_a, ub_a = acceleration_bounds(limits, jnp.array([qdot]), dt)
  assert float(ub_a[0]) == pytest.approx(2.0 * dt + qdot)      # (23)
  assert float(-lb_a[0]) == pytest.approx(3.0 * dt - qdot)     # (24): -qdot <= -a_m dt - qdot(k)


def test_compatible_upper_bound_is_printed_26():
  a_m, a_M, dt = -2.0, 3.0, 0.002
  for q in np.linspace(-0.9, 0.99, 25):
    s1 = -np.sqrt(-2 * a_m * (1.0 - q)) / (a_m * dt)            # (28)
    printed = ((1.0 - q) - 0.5 * (s1**2 - s1) * a_m * dt**2) / ((s1 + 1) * dt)  # (26)
    _, ub = compatible_position_bounds(q, -1.0, 1.0, a_m, a_M, dt)
    assert float(ub) == pytest.approx(printed, rel=1e-12)


def test_compatible_lower_bound_mirrors_upper_and_fixes_27():
  """The lower bound is (26) mirrored; the printed (27) would forbid rest."""
  a_m, a_M, dt = -2.0, 3.0, 0.002
  qs = np.linspace(-0.99, 0.9, 25)
  lb, _ = compatible_position_bounds(qs, -1.0, 1.0, a_m, a_M, dt)
  # Mirror: q -> -q, q_M -> -q_m, a_m -> -a_M; an upper bound u becomes lower bound -u.
  _, ub_mirror = compatible_position_bounds(-qs, -1.0, 1.0, -a_M, -a_m, dt)
  np.testing.assert_allclose(lb, -ub_mirror, rtol=1e-12)
  s2 = np.sqrt(-2 * a_M * (-1.0 - qs)) / (a_M * dt)              # (29)
  rhs_27 = ((-1.0 - qs) - 0.5 * (s2**2 - s2) * a_M * dt**2) / ((s2 + 1) * dt)
  np.testing.assert_allclose(lb, rhs_27, rtol=1e-12)             # same expression...
  assert np.all(rhs_27 < 0)
  # ...but as printed, J_{c-} qdot <= rhs_27 means qdot >= -rhs_27 > 0: the joint
  # could never be at rest away from the limit, and qdot = 0 would violate it.
  assert np.all(0.0 < -rhs_27)
  assert np.all(lb <= 0.0)


def test_asymptotic_position_30():
  """ub = 0 exactly at q_M - (-a_m) dt^2 / 8 (30); negative beyond, positive before."""
  dt = 0.002
  limits = JointLimits.create(**EXP1)
  _, q_max_reduced = reduced_position_limits(limits, dt)
  assert float(q_max_reduced[0]) == pytest.approx(1.0 - 2.0 * dt**2 / 8, abs=1e-15)
  _, ub = compatible_position_bounds(q_max_reduced, -1.0, 1.0, -2.0, 2.0, dt)
  assert abs(float(ub[0])) < 1e-9
  _, ub_in = compatible_position_bounds(q_max_reduced - 1e-7, -1.0, 1.0, -2.0, 2.0, dt)
  _, ub_out = compatible_position_bounds(q_max_reduced + 1e-7, -1.0, 1.0, -2.0, 2.0, dt)
  assert float(ub_in[0]) > 0 > float(ub_out[0])


def test_compatible_bound_tends_to_continuous_stop_speed():
  """As dt -> 0, F_P' allows exactly the speed that stops at the limit: sqrt(2 a D)."""
  d = 0.3
  _, ub = compatible_position_bounds(1.0 - d, -1.0, 1.0, -2.0, 2.0, 1e-6)
  assert float(ub) == pytest.approx(np.sqrt(2 * 2.0 * d), rel=1e-5)


def test_naive_incompatibility_is_condition_25():
  rng = np.random.default_rng(3)
  limits = JointLimits.create(-1.0, 1.0, 100.0, 2.0)  # F_V never binds here
  dt = 0.01
  q = rng.uniform(0.5, 1.0, 4000)
  qdot = rng.uniform(0.0, 20.0, 4000)
  lb, ub = jax.vmap(lambda a, b: joint_command_bounds(
      limits, a[None], b[None], dt, position="naive"))(q, qdot)
  cond_25 = qdot > (1.0 - q) / dt - (-2.0) * dt
  np.testing.assert_array_equal(np.asarray(is_incompatible(lb, ub))[:, 0], cond_25)
  assert cond_25.any() and (~cond_25).any()


def test_past_limit_rules_are_explicit():
  limits = JointLimits.create(**EXP1, envelope=0.1)
  q, qdot = jnp.array([0.95]), jnp.array([0.0])   # past the controller limit 0.9
  lb, ub = joint_command_bounds(limits, q, qdot, 0.002)
  assert bool(is_incompatible(lb, ub)[0])         # default: reported, not clamped
  lb, ub = joint_command_bounds(limits, q, qdot, 0.002, past_limit="deny")
  assert not bool(is_incompatible(lb, ub)[0])     # Sect. 5.1.2: q_M <- max(q, q_M)
  assert float(ub[0]) <= 0.0                      # may not go further
  assert float(lb[0]) < 0.0                       # may come back


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
@pytest.mark.parametrize("envelope", [0.0, 0.1])
@pytest.mark.parametrize("position", ["compatible", "naive"])
def test_at_rest_on_a_limit_may_stay_or_come_back(dtype, envelope, position):
  """Red-team review 6: a joint resting exactly ON a controller limit (a slide at
  the end of its range, a home pose) is inside the closed limits: its box holds 0
  and the way back, whatever the rounding nudge of the constraints; one ulp past
  the limit is past it."""
  limits = JointLimits.create(**EXP1, envelope=envelope).astype(dtype)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  dt = 0.002
  for q, back in ((hi, -1.0), (lo, 1.0)):
    lb, ub = joint_command_bounds(limits, jnp.asarray(q, dtype), jnp.zeros(1, dtype), dt,
                             position=position)
    lb, ub = float(lb[0]), float(ub[0])
    assert lb <= 0.0 <= ub, (q, lb, ub)
    assert (lb if back < 0 else ub) * back > 0, (q, lb, ub)       # may come back
    assert (ub if back < 0 else lb) * back >= 0, (q, lb, ub)     # not further
    past = np.nextafter(q, q - back * 10.0).astype(np.dtype(dtype))
    lb, ub = joint_command_bounds(limits, jnp.asarray(past, dtype), jnp.zeros(1, dtype), dt,
                             position=position)
    assert bool(is_incompatible(lb, ub)[0]), (past, lb, ub)


def test_bad_input_errors():
  limits = JointLimits.create([-1, -1], [1, 1], 1.5, 2.0)
  with pytest.raises(ValueError, match="dt must be a finite number > 0"):
    joint_command_bounds(limits, jnp.zeros(2), jnp.zeros(2), 0.0)
  with pytest.raises(ValueError, match="dt must be a finite number > 0"):
    joint_command_bounds(limits, jnp.zeros(2), jnp.zeros(2), float("nan"))
  with pytest.raises(ValueError, match=r"q must have shape \(2,\)"):
    joint_command_bounds(limits, jnp.zeros(3), jnp.zeros(2), 0.01)
  with pytest.raises(ValueError, match="position must be"):
    joint_command_bounds(limits, jnp.zeros(2), jnp.zeros(2), 0.01, position="exact")
  lb, ub = joint_command_bounds(limits, jnp.array([jnp.nan, 0.0]), jnp.zeros(2), 0.01)
  assert bool(is_incompatible(lb, ub)[0]) and not bool(is_incompatible(lb, ub)[1])
  # A traced dt cannot be checked at trace time: a bad value gives NaN, never a box.
  lb, ub = jax.jit(lambda dt: joint_command_bounds(limits, jnp.zeros(2), jnp.zeros(2), dt))(-1.0)
  assert bool(jnp.all(is_incompatible(lb, ub)))


@functools.partial(jax.jit, static_argnames=("num_steps",))
def _random_reachable_walk(limits, dt, key, q0, num_steps):
  """Random admissible closed loops under F_P', F_V, F_A; checks (32) at every state."""

  def step(carry, key):
    q, qdot, target = carry
    k_flip, k_pick = jax.random.split(key)
    lb, ub = joint_command_bounds(limits, q, qdot, dt)
    dec = max_deceleration_command(limits, qdot, dt)
    dec_ok = (lb <= dec) & (dec <= ub)
    infeasible = is_incompatible(lb, ub)
    flip = jax.random.uniform(k_flip, target.shape) < 0.01
    target = jnp.where(flip, 1.0 - target, target)
    u = jax.random.uniform(k_pick, q.shape, q.dtype)
    pick = jnp.where(u < 0.1, u / 0.1, target)        # mostly the extremes, sometimes inside
    command = lb + pick * (ub - lb)
    q_next = q + dt * command
    return (q_next, command, target), (dec_ok, infeasible, q_next)

  n = q0.shape[0]
  target = (jax.random.uniform(key, (n,)) < 0.5).astype(q0.dtype)
  keys = jax.random.split(key, num_steps)
  _, (dec_ok, infeasible, qs) = jax.lax.scan(
      step, (q0, jnp.zeros_like(q0), target), keys)
  return dec_ok, infeasible, qs


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_proposition_4_on_a_million_reachable_states(dtype):
  """qdot_dec (32) satisfies F_P', F_V and F_A together at every reachable state."""
  limits = JointLimits.create(
      q_min=[-1.0, -0.5, -2.0, -1.0], q_max=[1.0, 0.7, 2.0, 1.0],
      v_max=[1.5, 0.8, 3.0, 1.5], a_max=[2.0, 5.0, 1.0, 2.0],
      a_min=[-2.0, -1.0, -4.0, -2.0], envelope=[0.0, 0.05, 0.1, 0.0], dtype=dtype)
  lanes, num_steps = 1024, 500          # 1024 x 500 x 4 joints = 2.0e6 joint-states
  for dt in (0.002, 0.02):
    q_lo, q_hi = reduced_position_limits(limits, dt)
    key = jax.random.PRNGKey(7)
    # Start at rest strictly inside (30); float32 nudges limits inward by a few ulps.
    margin = 1e-5 * (q_hi - q_lo)
    q0 = jax.random.uniform(key, (lanes, 4), dtype, q_lo + margin, q_hi - margin)
    walk = jax.vmap(lambda k, q: _random_reachable_walk(limits, dt, k, q, num_steps))
    dec_ok, infeasible, qs = walk(jax.random.split(key, lanes), q0)
    assert not bool(jnp.any(infeasible)), "F_P' ∩ F_V ∩ F_A empty at a reachable state"
    assert bool(jnp.all(dec_ok)), "qdot_dec (32) not admissible at a reachable state"
    # both limits were approached closely, and never passed (30)
    q_hi64 = np.asarray(q_hi, np.float64)
    q_lo64 = np.asarray(q_lo, np.float64)
    qs = np.asarray(qs, np.float64)
    assert np.all(qs <= q_hi64 + 1e-6) and np.all(qs >= q_lo64 - 1e-6)
    assert np.all(q_hi64 - qs.max(axis=(0, 1)) < 1e-3)
    assert np.all(qs.min(axis=(0, 1)) - q_lo64 < 1e-3)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_reduced_deceleration_makes_the_gentler_stop_compatible(dtype):
  """``deceleration=alpha``: from every command F_P' admits, the stop at alpha times the
  deceleration (ASB2, Sect. 4.5.2) ends inside the limits; at full deceleration it does not."""
  limits = JointLimits.create(q_min=[-1.0, -0.5, -2.0], q_max=[1.0, 0.7, 2.0],
                              v_max=[1.5, 0.8, 3.0], a_max=[2.0, 5.0, 1.0],
                              a_min=[-2.0, -1.0, -4.0], envelope=[0.0, 0.05, 0.1], dtype=dtype)
  dt, alpha = 0.004, 0.9
  key1, key2 = jax.random.split(jax.random.PRNGKey(3))
  lo, hi = (np.asarray(x, np.float64) for x in limits.controller_position_limits())
  q = jax.random.uniform(key1, (4096, 3), dtype, jnp.asarray(lo), jnp.asarray(hi))
  qdot = jax.random.uniform(key2, (4096, 3), dtype, limits.v_min, limits.v_max)

  def stop_ends(deceleration):
    lb, ub = jax.vmap(lambda a, b: joint_command_bounds(limits, a, b, dt,
                                                    deceleration=deceleration))(q, qdot)
    ok = np.asarray(lb <= ub)
    ends = []
    for x in (lb, ub):   # the box's extreme commands, then the alpha-stop from q + dt x
      x = jnp.where(lb <= ub, x, 0.0)
      prof = jax.vmap(lambda a, v: stop_profile(limits, a + dt * v, v, dt, alpha))(q, x)
      ends.append(np.asarray(prof.stop_position, np.float64))
    return ok, ends

  ok, ends = stop_ends(alpha)
  assert ok.mean() > 0.5
  tol = 1e-12 if dtype == jnp.float64 else 1e-5
  lo_b, hi_b = (np.broadcast_to(x, ok.shape)[ok] for x in (lo, hi))
  for end in ends:
    assert np.all((end[ok] >= lo_b - tol) & (end[ok] <= hi_b + tol))
  ok1, ends1 = stop_ends(1.0)
  over = [np.maximum(e - hi, lo - e)[ok1] for e in ends1]
  assert max(o.max() for o in over) > 1e-3   # full-deceleration F_P' is not enough
  with pytest.raises(ValueError, match="deceleration must lie in"):
    joint_command_bounds(limits, q[0], qdot[0], dt, deceleration=1.5)


def test_printed_27_breaks_proposition_4():
  """With (27) as printed (-qdot <= rhs) even the rest state is not admissible."""
  dt = 0.002
  q = np.linspace(-0.9, 0.9, 50)
  s2 = np.sqrt(-2 * 2.0 * (-1.0 - q)) / (2.0 * dt)
  rhs = ((-1.0 - q) - 0.5 * (s2**2 - s2) * 2.0 * dt**2) / ((s2 + 1) * dt)
  qdot_dec = 0.0                 # (32) from rest
  assert np.all(-qdot_dec > rhs)   # printed (27) violated by the deceleration command


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_experiment_1_naive_overshoots_compatible_does_not(dtype):
  """Experiment 1 limits, adversarial operator, exact execution (Sect. 5.2)."""
  limits = JointLimits.create(**EXP1, dtype=dtype)
  dt = 0.002
  expected_overshoot = 1.5**2 / (2 * 2.0)   # 0.5625 rad, "could reach 0.56 rad"
  for upper in (True, False):
    sign = 1.0 if upper else -1.0
    run = lambda pos: joint_closed_loop(limits, jnp.array([-0.9 * sign]), jnp.zeros(1),
                                        dt, 2500, push_toward_limit(limits, upper),
                                        position=pos)
    naive = run("naive")
    overshoot = float(jnp.max(sign * naive.q)) - 1.0
    assert overshoot == pytest.approx(expected_overshoot, abs=1.5 * dt * 1.5)
    assert bool(jnp.any(naive.infeasible))
    compat = run("compatible")
    assert not bool(jnp.any(compat.infeasible))
    bound = 1.0 - 2.0 * dt**2 / 8            # (30)
    assert float(jnp.max(sign * compat.q.astype(jnp.float64))) <= bound + 1e-12
    assert float(jnp.max(sign * compat.q)) > bound - 1e-5   # it does get there


def test_vmap_over_batch_and_jit():
  limits = JointLimits.create([-1, -1, -1], [1, 1, 1], 1.5, 2.0)
  q = jnp.linspace(-0.9, 0.9, 30).reshape(10, 3)
  qdot = jnp.linspace(-1.4, 1.4, 30).reshape(10, 3)
  f = jax.jit(jax.vmap(lambda a, b: joint_command_bounds(limits, a, b, 0.002)))
  lb, ub = f(q, qdot)
  assert lb.shape == (10, 3)
  for i in range(10):
    lb_i, ub_i = joint_command_bounds(limits, q[i], qdot[i], 0.002)
    np.testing.assert_allclose(lb[i], lb_i)
    np.testing.assert_allclose(ub[i], ub_i)


def test_joint_constraints_is_the_box_as_control_constraints():
  from jaxsafe.constraints import ControlConstraints, joint_command_bounds, joint_constraints
  limits = JointLimits.create([-1, -2], [1, 2], 1.5, 2.0)
  q, qdot = jnp.array([0.9, -1.95]), jnp.array([1.0, -0.5])
  for past in ("infeasible", "deny"):
    c = joint_constraints(limits, q, qdot, 0.01, position="naive", past_limit=past)
    lb, ub = joint_command_bounds(limits, q, qdot, 0.01, position="naive", past_limit=past)
    assert isinstance(c, ControlConstraints) and c.num_rows == 0 and c.G.shape == (0, 2)
    np.testing.assert_array_equal(c.lb, lb)
    np.testing.assert_array_equal(c.ub, ub)
  assert joint_command_bounds is joint_command_bounds      # the old name
