"""The torque-checked ASB in the controller: the stop kept in reserve is one the motors can make.

Opt in with ``ControllerConfig(torque_limits=...)`` (``alg1`` / ``alg2``). After the
candidate ``v = qdot(k+1)`` the robot is at ``sigma(k+1) = (q(k) + dt v, v)``;
the stop the controller keeps in reserve is (32) from there, at each checked
scale (ASB1's ``stop_alpha``; Algorithm 2 also ASB2's ``alpha``). It is the
stop the fallback sends ("the first element of the previous validated stop",
Sect. 4.5), so a candidate is sent only if that stop's torques are certified
inside the actuators' range (:func:`jaxsafe.asb.torque.torque_check`: every
period and the rest state after it). The step's own segment
``[k dt, (k+1) dt]`` (the QP's command) is not torque-checked here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe.asb import torque as asb_torque
from jaxsafe.asb.check import stop_horizon_steps
from jaxsafe.dynamics.limits import TorqueLimits

__all__ = ["controller_torque_limits", "torque_horizon", "reserve_stop_feasible"]


def controller_torque_limits(scene, limits, config):
  """The :class:`TorqueLimits` of ``config.torque_limits`` for the scene's joints (None: off).

  Raises:
    ValueError: by joint name, where the model gives no limit; a wrong number of
      values; forces the dynamics do not model.
  """
  spec = config.torque_limits
  if spec is None:
    return None
  who = "ControllerConfig.torque_limits"
  if spec == "model":
    tl = asb_torque.scene_torque_limits(scene, dtype=limits.dtype)
  elif spec[0] == "tau_max":
    values = np.asarray(spec[1])
    if values.size not in (1, scene.n):
      raise ValueError(f"{who}: {values.size} tau_max values for the {scene.n} joints "
                       f"{scene.joint_names}; give one or {scene.n}")
    tl = TorqueLimits.create(np.broadcast_to(values, (scene.n,)), names=scene.joint_names,
                             dtype=limits.dtype)
  else:
    lo, hi = spec
    if len(hi) != scene.n:
      raise ValueError(f"{who}: limits of {len(hi)} joints, the scene has {scene.n} "
                       f"({scene.joint_names})")
    tl = TorqueLimits.create(tau_max=hi, tau_min=lo, names=scene.joint_names, dtype=limits.dtype)
  asb_torque.torque_model(scene)   # refuses unmodelled forces before tracing
  return tl


def torque_horizon(limits, config) -> int:
  """Static periods the reserve stops' torque check covers: every stop from the
  velocity limits at the gentlest checked scale (a longer stop, under traced
  parameters, is not feasible: HORIZON_EXCEEDED)."""
  alpha = min(config.stop_alpha, config.alpha) if config.mode == "alg2" else config.stop_alpha
  return stop_horizon_steps(limits, config.dt, alpha)


def reserve_stop_feasible(scene, limits, torque_limits, q, command, dt, alphas, *,
                          num_steps: int, steps_per_box: int = 1):
  """bool scalar: the stop (32) from ``(q + dt command, command)`` is certified
  torque-feasible at every scale in ``alphas`` (k,). One robot: q, command (n,)."""
  q_next = (q + dt * command)[None]
  v = command[None]

  def one(alpha):
    return asb_torque.torque_check(scene, limits, torque_limits, q_next, v, dt, alpha,
                                   num_steps=num_steps, steps_per_box=steps_per_box).feasible[0]

  return jnp.all(jax.vmap(one)(alphas))
