"""Certified check of an executed step AND the stop after it, as one ASB check.

Under exact execution (Sect. 2) the command ``v = qdot(k+1)`` is held over
``[k dt, (k+1) dt]``: the robot moves on the segment ``q(k) -> q(k) + dt v``
and then, if every later candidate is rejected, along the maximum-deceleration
stop (32) from ``(q(k+1), v)``. Both are ONE maximum-deceleration stop, the one
from the virtual state ``(q(k), w)`` whose first command (32) is ``v``::

    w = v + alpha |a_min| dt   (v > 0),   v - alpha a_max dt   (v < 0),   0   (v = 0)

so the certified ASB check of ``(q(k), w)`` (continuous time, Definition 2)
covers the segment, not only the samples. ``w`` may exceed the velocity limits
by ``alpha a dt``; the check runs with the velocity limits widened by that
much (they only enter its start test: a stop never speeds up), and ``v``
itself is tested against the true limits here.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxsafe.asb import asb_check_one
from jaxsafe.limits import JointLimits

__all__ = ["virtual_predecessor_velocity", "segment_and_stop_check"]


def virtual_predecessor_velocity(limits: JointLimits, command, dt, alpha=1.0):
  """(n,) velocity ``w`` whose maximum-deceleration command (32) is ``command``."""
  v = jnp.asarray(command, limits.dtype)
  return jnp.where(v > 0, v - alpha * limits.a_min * dt,
                   jnp.where(v < 0, v - alpha * limits.a_max * dt, jnp.zeros_like(v)))


def segment_and_stop_check(scene, limits: JointLimits, q, command, dt, alpha=1.0,
                           clearance=None, **asb_options):
  """ASB verdict on the step ``q -> q + dt command`` followed by its stop (32).

  Args:
    scene: the :class:`~jaxsafe.scene.Scene` (static).
    limits: joint limits (controller position limits with e_j are enforced).
    q: (n,) position q(k) [rad].
    command: (n,) candidate command qdot(k+1) [rad/s].
    dt: control period [s].
    alpha: deceleration scale of the stop (1: ASB1, < 1: ASB2).
    clearance: e_c [m] (None: the scene's).
    **asb_options: keyword options of :func:`jaxsafe.asb.asb_check_one`.

  Returns:
    (safe, result): safe is a bool scalar (False for a command outside the
    velocity limits or non-finite); result the :class:`~jaxsafe.asb.AsbResult`
    of the virtual stop (its times count from q(k), i.e. from ``k dt``).
  """
  v = jnp.asarray(command, limits.dtype)
  w = virtual_predecessor_velocity(limits, v, dt, alpha)
  widened = limits.replace(v_max=limits.v_max - alpha * limits.a_min * dt,
                           v_min=limits.v_min - alpha * limits.a_max * dt)
  result = asb_check_one(scene, widened, q, w, dt, alpha, clearance, **asb_options)
  in_limits = jnp.all((v >= limits.v_min) & (v <= limits.v_max))
  return result.safe & in_limits, result
