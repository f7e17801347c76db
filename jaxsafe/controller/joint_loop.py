"""A joint-space closed loop under exact execution (Sect. 2, Experiment 1).

Each period the operator's desired velocity is projected on the per-joint box
of :func:`jaxsafe.constraints.joint_command_bounds`; for joint-only constraints
the QP (2)-(3) with a diagonal task is exactly this clip, and it separates per
joint. Where a joint's box is empty (an incompatibility, (25)) that joint gets
the maximum deceleration (32) and the step is flagged: the fallback rule of
:mod:`jaxsafe.controller.fallback` with ``per_joint=True``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.constraints import joint_command_bounds
from jaxsafe.controller.fallback import command_or_stop
from jaxsafe.limits import JointLimits

__all__ = ["JointLoopTrace", "joint_closed_loop", "push_toward_limit"]


class JointLoopTrace(NamedTuple):
  """A closed-loop run of ``num_steps`` periods.

  Attributes:
    q: (num_steps + 1, n) positions, row 0 the start [rad].
    qdot: (num_steps + 1, n) velocities (the executed commands) [rad/s].
    infeasible: (num_steps, n) bool, the box was empty at that step.
  """

  q: jax.Array
  qdot: jax.Array
  infeasible: jax.Array


def push_toward_limit(limits: JointLimits, upper: bool = True):
  """An adversarial operator that always asks for full speed toward a limit."""
  target = limits.v_max if upper else limits.v_min
  return lambda k, q, qdot: 10.0 * target


def joint_closed_loop(limits: JointLimits, q0, qdot0, dt, num_steps: int,
                      desired_velocity, position="compatible",
                      past_limit="infeasible") -> JointLoopTrace:
  """Runs the loop ``qdot(k+1) = clip(desired, lb, ub)``, ``q(k+1) = q(k) + dt qdot(k+1)``.

  Args:
    limits: joint limits.
    q0, qdot0: (n,) initial state.
    dt: control period [s].
    num_steps: static number of periods.
    desired_velocity: ``f(k, q, qdot) -> (n,)`` operator's desired velocity.
    position: ``"compatible"`` (F_P') or ``"naive"`` (F_P).
    past_limit: see :func:`jaxsafe.constraints.joint_command_bounds`.

  Returns:
    :class:`JointLoopTrace`.
  """
  q0 = jnp.asarray(q0, limits.dtype)
  qdot0 = jnp.asarray(qdot0, limits.dtype)

  def step(state, k):
    q, qdot = state
    lb, ub = joint_command_bounds(limits, q, qdot, dt, position=position,
                                  past_limit=past_limit)
    wanted = jnp.asarray(desired_velocity(k, q, qdot), limits.dtype)
    # Joint-only box, diagonal task: each joint is its own problem, so only
    # the joints without an admissible command stop.
    command, empty = command_or_stop(limits, qdot, dt, wanted, lb, ub, per_joint=True)
    q_next = q + dt * command
    return (q_next, command), (q_next, command, empty)

  _, (qs, qdots, empty) = jax.lax.scan(step, (q0, qdot0), jnp.arange(num_steps))
  return JointLoopTrace(
      q=jnp.concatenate([q0[None], qs]),
      qdot=jnp.concatenate([qdot0[None], qdots]),
      infeasible=empty,
  )
