"""Maximum-deceleration stops in closed form: (32) and the ASB1 / ASB2 profiles.

Time model (exact execution, Sect. 2 of Rubrecht et al. 2012): the command
``qdot(k+1)`` is held over ``[k dt, (k+1) dt]`` and
``q(k+1) = q(k) + dt * qdot(k+1)``; between samples ``q`` is linear in ``t``.

Under the maximum deceleration (32) each joint's speed drops by ``a dt`` per
step until it is below ``a dt``, then the command is 0::

    |qdot(j)| = max(|qdot(0)| - j a dt, 0)

with ``a = -a_min`` when moving up and ``a = a_max`` when moving down. The
position is the sum of an arithmetic series, so every quantity below is a
closed form: no loop over time steps. ASB2 (Sect. 4.5.2) is the same stop with
accelerations scaled by ``alpha <= 1``.

All functions are written for one state of ``n`` joints; ``jax.vmap`` them
over batches.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.limits import JointLimits
from jaxsafe.rounding import floor_with_rounding, rounding_residue_to_zero

__all__ = [
    "StopProfile",
    "max_deceleration_command",
    "stop_profile",
    "stop_steps",
    "stop_state",
    "stop_trajectory",
    "stop_motion_signs",
    "continuous_stop_distance",
    "discrete_stop_distance",
]


def _braking(limits: JointLimits, qdot, alpha):
  """Direction of motion s, speed |qdot| and braking deceleration a > 0."""
  qdot = jnp.asarray(qdot, limits.dtype)
  direction = jnp.where(qdot < 0, -1.0, 1.0).astype(qdot.dtype)
  decel = jnp.where(qdot < 0, limits.a_max, -limits.a_min) * alpha
  return direction, jnp.abs(qdot), decel


def stop_motion_signs(qdot):
  """(n,) the sign of each joint's motion along the stop (32) from ``qdot`` (0: at rest).

  Under (32) each joint decelerates monotonically to rest, never reversing:
  its motion keeps the sign of its start velocity. The directional bound
  (``jaxsafe.scene.directional``) relies on it.
  """
  return jnp.sign(qdot)


def max_deceleration_command(limits: JointLimits, qdot, dt, alpha=1.0):
  """The maximum-deceleration command (32).

  Args:
    limits: joint limits (a_min < 0 < a_max are used).
    qdot: (n,) current joint velocities qdot(k) [rad/s].
    dt: control period [s].
    alpha: acceleration scale (1 for ASB1, alpha <= 1 for ASB2).

  Returns:
    (n,) qdot_dec(k+1) [rad/s]: ``qdot + a_min dt`` if ``qdot >= -a_min dt``,
    ``qdot + a_max dt`` if ``qdot <= -a_max dt``, else 0.
  """
  dt, alpha = validation.stop_arguments("max_deceleration_command", dt, alpha, limits.dtype,
                                        n=limits.n)
  qdot = jnp.asarray(qdot, limits.dtype)
  a_min = limits.a_min * alpha
  a_max = limits.a_max * alpha
  return jnp.where(qdot >= -a_min * dt, qdot + a_min * dt,
                   jnp.where(qdot <= -a_max * dt, qdot + a_max * dt,
                             jnp.zeros_like(qdot)))


def _full_decel_steps(speed, decel, dt):
  """floor(|qdot| / (a dt)): the number of steps with a nonzero command."""
  return floor_with_rounding(speed / (decel * dt))


def _remaining_speed(speed, decel, dt, k):
  """|qdot(k)| = max(|qdot| - k a dt, 0), with rounding residue set to 0."""
  return rounding_residue_to_zero(speed - k * decel * dt, speed)


def _stop_steps(speed, decel, dt):
  """Full steps m, plus one if a remainder 0 < |qdot| - m a dt < a dt is left.

  Defined from the same m as the velocities, so the two never disagree by a
  rounding error.
  """
  m = _full_decel_steps(speed, decel, dt)
  return m + (_remaining_speed(speed, decel, dt, m) > 0)


def _displacement(speed, decel, dt, k):
  """Distance covered after k steps of (32), k >= 0 (float)."""
  m = jnp.minimum(k, _full_decel_steps(speed, decel, dt))
  m = jnp.maximum(m, 0.0)
  return dt * (m * speed - decel * dt * m * (m + 1) / 2)


class StopProfile(NamedTuple):
  """A maximum-deceleration stop from one state, per joint.

  Attributes:
    stop_steps: (n,) int32 steps until the joint is at rest (qdot == 0).
    stop_time: (n,) stop_steps * dt [s].
    stop_displacement: (n,) signed displacement until rest [rad].
    stop_position: (n,) position at rest [rad].
    continuous_stop_time: (n,) |qdot| / a, the continuous-time limit [s].
    continuous_stop_displacement: (n,) signed qdot^2 / (2 a) [rad].
  """

  stop_steps: jax.Array
  stop_time: jax.Array
  stop_displacement: jax.Array
  stop_position: jax.Array
  continuous_stop_time: jax.Array
  continuous_stop_displacement: jax.Array


def stop_steps(limits: JointLimits, qdot, dt, alpha=1.0):
  """(n,) int32 number of steps of (32) until each joint is at rest.

  Non-finite velocities give the int32 maximum: they never stop (so do an
  invalid traced dt or alpha, NaN by :func:`jaxsafe.validation.stop_arguments`).
  """
  dt, alpha = validation.stop_arguments("stop_steps", dt, alpha, limits.dtype,
                                        n=limits.n)
  _, speed, decel = _braking(limits, qdot, alpha)
  steps = _stop_steps(speed, decel, dt)
  big = jnp.iinfo(jnp.int32).max
  return jnp.where(jnp.isfinite(steps) & (steps < big), steps,
                   big).astype(jnp.int32)


def stop_profile(limits: JointLimits, q, qdot, dt, alpha=1.0) -> StopProfile:
  """Closed-form maximum-deceleration stop (ASB1; ASB2 with ``alpha < 1``).

  Args:
    limits: joint limits.
    q: (n,) joint positions q(k) [rad].
    qdot: (n,) joint velocities qdot(k) [rad/s].
    dt: control period [s].
    alpha: acceleration scale in (0, 1].

  Returns:
    The :class:`StopProfile`. Under ``jit``, an invalid traced dt or alpha
    gives NaN positions and times (the rule of
    :func:`jaxsafe.constraints.joint_command_bounds`), never a shorter stop.

  Raises:
    ValueError: naming the argument, for q or qdot not real of shape (n,), a
      dt or alpha not a real scalar, and (concrete) dt <= 0, alpha outside (0, 1].
  """
  dt, alpha = validation.stop_arguments("stop_profile", dt, alpha, limits.dtype,
                                        n=limits.n)
  q = validation.joint_vector("q", q, limits.n, limits.dtype, who="stop_profile")
  qdot = validation.joint_vector("qdot", qdot, limits.n, limits.dtype, who="stop_profile")
  direction, speed, decel = _braking(limits, qdot, alpha)
  steps = stop_steps(limits, qdot, dt, alpha)
  displacement = direction * _displacement(speed, decel, dt, jnp.inf)
  return StopProfile(
      stop_steps=steps,
      stop_time=_stop_steps(speed, decel, dt) * dt,
      stop_displacement=displacement,
      stop_position=q + displacement,
      continuous_stop_time=speed / decel,
      continuous_stop_displacement=direction * speed**2 / (2 * decel),
  )


def continuous_stop_distance(speed, decel):
  """Continuous-time stopping distance qdot^2 / (2 |a|) (Sect. 1.3) [rad]."""
  return speed**2 / (2 * jnp.abs(decel))


def discrete_stop_distance(speed, decel, dt):
  """Distance covered by the discrete stop (32) from ``speed`` at ``decel`` > 0.

  ``dt (m |qdot| - a dt m (m + 1) / 2)`` with ``m = floor(|qdot| / (a dt))``;
  it tends to ``qdot^2 / (2 a)`` as ``dt -> 0`` and differs by ``O(dt)``.
  """
  return _displacement(jnp.abs(speed), decel, dt, jnp.inf)


def stop_state(limits: JointLimits, q, qdot, dt, k, alpha=1.0):
  """State after ``k`` steps of the maximum-deceleration stop, in closed form.

  Args:
    limits: joint limits.
    q: (n,) joint positions q(0) [rad].
    qdot: (n,) joint velocities qdot(0) [rad/s].
    dt: control period [s].
    k: step index, an integer >= 0 (scalar, possibly traced).
    alpha: acceleration scale.

  Returns:
    (q_k, qdot_k), each (n,).
  """
  dt, alpha = validation.stop_arguments("stop_state", dt, alpha, limits.dtype,
                                        n=limits.n)
  q = jnp.asarray(q, limits.dtype)
  qdot = jnp.asarray(qdot, limits.dtype)
  direction, speed, decel = _braking(limits, qdot, alpha)
  k = jnp.asarray(k, q.dtype)
  q_k = q + direction * _displacement(speed, decel, dt, k)
  m = _full_decel_steps(speed, decel, dt)
  qdot_k = jnp.where(
      k == 0, qdot,
      jnp.where(k <= m, direction * _remaining_speed(speed, decel, dt, k), 0.0))
  return q_k, qdot_k


# stop_trajectory's samples; a longer stop is a closed form (stop_profile/stop_state)
_MAX_TRAJECTORY_BYTES = 2**31


def stop_trajectory(limits: JointLimits, q, qdot, dt, num_steps: int,
                    alpha=1.0):
  """The discrete stop sequence, samples 0..num_steps (row 0 is the start).

  Args:
    limits: joint limits.
    q: (n,) joint positions [rad].
    qdot: (n,) joint velocities [rad/s].
    dt: control period [s].
    num_steps: static number of steps.
    alpha: acceleration scale.

  Returns:
    (q, qdot), each (num_steps + 1, n). ``qdot[j]`` for j >= 1 is the command
    held over step j, i.e. ``q[j] = q[j-1] + dt qdot[j]``.
  """
  validation.integer("num_steps", num_steps, "stop_trajectory", low=0,
                     high=validation.INT32_MAX - 1)
  dt, alpha = validation.stop_arguments("stop_trajectory", dt, alpha, limits.dtype,
                                        n=limits.n)
  q = validation.joint_vector("q", q, limits.n, limits.dtype, who="stop_trajectory")
  qdot = validation.joint_vector("qdot", qdot, limits.n, limits.dtype, who="stop_trajectory")
  # (num_steps + 1) x n x 2 values: refuse what cannot be allocated before XLA tries
  size = 2 * (num_steps + 1) * limits.n * np.dtype(limits.dtype).itemsize
  if size > _MAX_TRAJECTORY_BYTES:
    raise ValueError(f"stop_trajectory: num_steps = {num_steps} needs {size / 2**30:.3g} GiB "
                     f"for its samples (more than {_MAX_TRAJECTORY_BYTES / 2**30:g} GiB); use "
                     "stop_profile or stop_state for a long stop")
  ks = jnp.arange(num_steps + 1)
  return jax.vmap(lambda k: stop_state(limits, q, qdot, dt, k, alpha))(ks)
