"""The fallback rule (no admissible command -> (32)): one rule, used by both call sites."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe.constraints import is_incompatible, joint_command_bounds
from jaxsafe.controller.control_law import CommandStatus, project_command
from jaxsafe.deceleration import max_deceleration_command
from jaxsafe.controller.fallback import command_or_stop
from jaxsafe.controller.joint_loop import joint_closed_loop
from jaxsafe.limits import JointLimits

DT = 0.01
LIMITS = JointLimits.create(q_min=[-1.0, -1.0], q_max=[1.0, 1.0], v_max=1.5, a_max=2.0)
# Joint 0 is past q_max (an empty box with past_limit="infeasible"), joint 1 is fine.
Q, QDOT = jnp.array([1.05, 0.0]), jnp.array([0.8, 0.6])
WANTED = jnp.array([1.0, 0.6])     # joint 1: hold its speed, inside its box


def test_the_rule_per_joint_and_for_all_joints():
  lb, ub = joint_command_bounds(LIMITS, Q, QDOT, DT)
  assert is_incompatible(lb, ub).tolist() == [True, False]
  qdec = np.asarray(max_deceleration_command(LIMITS, QDOT, DT))
  every, empty = command_or_stop(LIMITS, QDOT, DT, WANTED, lb, ub)
  assert empty.tolist() == [True, False]
  np.testing.assert_array_equal(every, qdec)                  # Algorithm 1: the robot stops
  each, _ = command_or_stop(LIMITS, QDOT, DT, WANTED, lb, ub, per_joint=True)
  assert float(each[0]) == qdec[0]
  assert float(each[1]) == float(jnp.clip(WANTED[1], lb[1], ub[1]))
  assert float(each[1]) != qdec[1]
  # no empty box: the proposal clipped to the box, whatever per_joint says
  lb_ok, ub_ok = joint_command_bounds(LIMITS, jnp.zeros(2), QDOT, DT)
  for per_joint in (False, True):
    cmd, empty = command_or_stop(LIMITS, QDOT, DT, 10 * WANTED, lb_ok, ub_ok, per_joint=per_joint)
    assert not bool(jnp.any(empty))
    np.testing.assert_array_equal(cmd, jnp.clip(10 * WANTED, lb_ok, ub_ok))


def test_joint_loop_applies_the_rule_per_joint():
  tr = joint_closed_loop(LIMITS, Q, QDOT, DT, 1, lambda k, q, qdot: WANTED)
  lb, ub = joint_command_bounds(LIMITS, Q, QDOT, DT)
  expected, empty = command_or_stop(LIMITS, QDOT, DT, WANTED, lb, ub, per_joint=True)
  np.testing.assert_array_equal(tr.qdot[1], expected)
  np.testing.assert_array_equal(tr.infeasible[0], empty)


def test_control_law_applies_the_rule_to_all_joints():
  res = jax.jit(lambda q, qdot: project_command(LIMITS, q, qdot, DT, jnp.eye(2), WANTED, 1e-3))(
      Q, QDOT)
  assert res.status == CommandStatus.INCOMPATIBLE_BOX
  expected, _ = command_or_stop(LIMITS, QDOT, DT, WANTED, res.lb, res.ub)
  np.testing.assert_array_equal(res.command, expected)
  np.testing.assert_array_equal(res.command, max_deceleration_command(LIMITS, QDOT, DT))
