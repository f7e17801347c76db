"""Closed loops in MJX dynamics: the arm on joint velocity servos (execution error, Sect. 5.1.2).

The servo model is the scene's MJCF edited through ``mujoco.MjSpec``: one
velocity actuator per hinge joint (``tau = k_v (qdot_sp - qdot)``, the
controller's command as the setpoint ``qdot_sp``), gravity compensation on
every body (``gravcomp = 1``, as a hydraulic arm's servo valves hold the
load), contacts and joint-limit constraints off (the controller's limits and
distances are what is measured). Each gain is ``k_v = M_ii(q0) / tau``: a
first-order velocity response of time constant ``tau`` on the diagonal of
the joint-space inertia at the start.

The envelope such a servo needs (:func:`predicted_joint_envelope`): the
controller plans under exact execution (Sect. 2) from the measured position
and the command last sent; a first-order servo that follows a command
decelerating at ``a`` lags it by ``a tau`` [rad/s], so during a braking from
``v`` (``v / a`` seconds) each step moves ``dt a tau`` farther than planned,
``tau v`` in all, and the lag's own decay after the command reaches 0 adds
``a tau^2``:  ``e_j >= tau v_max + a_max tau^2`` past the controller limit.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from jaxsafe.controller.step import Controller, StepInfo
from jaxsafe.scene.kinematics import cast_floats

__all__ = ["servo_model", "predicted_joint_envelope", "predicted_clearance_envelope", "MjxTrace",
           "mjx_closed_loop",
           "mjx_closed_loop_batch"]


def servo_model(path: str, time_constant: float = 0.02, dt: float = 0.002,
                substeps: int = 4) -> mujoco.MjModel:
  """The scene of ``path`` with velocity servos on its hinge joints (see module docstring).

  Args:
    path: MJCF file of the scene (e.g. ``models/scene_empty.xml``).
    time_constant: tau of each joint's velocity response [s].
    dt: control period [s]; the physics timestep is ``dt / substeps``.
    substeps: physics steps per control period.

  Returns:
    the compiled ``MjModel``; actuator i drives the i-th hinge joint, named
    ``servo_<joint>``.
  """
  spec = mujoco.MjSpec.from_file(path)
  for body in spec.bodies:
    if body.name != "world":
      body.gravcomp = 1.0
  base = spec.compile()
  data = mujoco.MjData(base)
  mujoco.mj_forward(base, data)
  inertia = np.zeros((base.nv, base.nv))
  mujoco.mj_fullM(base, data, inertia)
  for j in range(base.njnt):
    if base.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
      continue
    name = mujoco.mj_id2name(base, mujoco.mjtObj.mjOBJ_JOINT, j)
    dof = base.jnt_dofadr[j]
    act = spec.add_actuator()
    act.name = f"servo_{name}"
    act.target = name
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    # the joint's own damping adds to k_v; the response stays first order
    act.set_to_velocity(kv=float(inertia[dof, dof] / time_constant))
  spec.option.timestep = dt / substeps
  spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
  spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
  return spec.compile()


def predicted_joint_envelope(limits, time_constant: float):
  """(n,) envelope e_j a first-order velocity servo needs: ``tau v_max + a_max tau^2`` [rad]."""
  v = jnp.maximum(limits.v_max, -limits.v_min)
  a = jnp.maximum(limits.a_max, -limits.a_min)
  return time_constant * v + a * time_constant**2


def predicted_clearance_envelope(scene, limits, time_constant: float) -> float:
  """Envelope e_c [m] the same servo needs around the environment.

  The servo keeps each joint within :func:`predicted_joint_envelope` of the
  exact-execution position, and a pair's distance changes by at most
  ``sum_j Lp[p, j] |dq_j|`` (``Scene.pair_motion_bound``), so no environment
  pair comes closer than the controller assumes by more than
  ``max_p sum_j Lp[p, j] e_j`` (a bound: every joint at its worst at once).
  """
  e_j = np.asarray(predicted_joint_envelope(limits, time_constant), float)
  env = ~np.asarray(scene.pair_is_self, bool)
  if not env.any():
    return 0.0
  return float(np.max(np.asarray(scene.pair_motion_bound, float)[env] @ e_j))


class MjxTrace(NamedTuple):
  """One episode in MJX dynamics (leading batch axes under vmap).

  Attributes:
    q: (T + 1, n) measured positions [rad].
    qdot: (T + 1, n) measured velocities [rad/s].
    command: (T, n) commands sent (servo setpoints) [rad/s].
    tracking_error: (T, n) ``q(k+1) - (q(k) + dt command(k))``: the execution
      error against exact execution [rad].
    info: :class:`~jaxsafe.controller.StepInfo` with a leading (T,) axis.
  """

  q: jax.Array
  qdot: jax.Array
  command: jax.Array
  tracking_error: jax.Array
  info: StepInfo


def mjx_closed_loop(controller: Controller, scene, model, q0, desired_fn: Callable,
                    num_steps: int, substeps: int, params=None) -> MjxTrace:
  """``num_steps`` control periods of ``substeps`` ``mjx.step`` each (``lax.scan``).

  The controller sees the measured position and, as its velocity, the command
  it sent last (the exact-execution assumption it is built on, Sect. 2); the
  servos get the new command as their setpoint. Joints of the model that are
  not the scene's robot joints get setpoint 0.

  Args:
    controller: from :func:`~jaxsafe.controller.make_controller` on ``scene``.
    scene: the :class:`~jaxsafe.scene.Scene` (its joints are driven).
    model: the servo ``MjModel`` (:func:`servo_model`) of the same MJCF.
    q0: (n,) start position, at rest.
    desired_fn: ``f(k, q, qdot, params) -> desired`` as in
      :func:`~jaxsafe.controller.closed_loop`.
    num_steps: static number of control periods.
    substeps: static physics steps per period.
    params: pytree passed to ``desired_fn``.

  Returns:
    :class:`MjxTrace`.
  """
  dt = controller.config.dt
  q0 = jnp.asarray(q0)
  dtype = q0.dtype
  mx = cast_floats(mjx.put_model(model), dtype)
  joint_ids = np.asarray(scene.joint_ids)
  qpos_adr = jnp.asarray(model.jnt_qposadr[joint_ids])
  dof_adr = jnp.asarray(model.jnt_dofadr[joint_ids])
  act_of_joint = {int(model.actuator_trnid[i, 0]): i for i in range(model.nu)}
  act_idx = jnp.asarray([act_of_joint[int(j)] for j in joint_ids])
  qpos = jnp.asarray(model.qpos0, dtype).at[qpos_adr].set(q0)
  data = mjx.make_data(mx).replace(qpos=qpos)

  def body(carry, k):
    state, d = carry
    q = d.qpos[qpos_adr]
    desired = desired_fn(k, q, state.stop_qdot, params)
    command, state = controller.step(state, q, state.stop_qdot, desired)
    d = d.replace(ctrl=jnp.zeros((model.nu,), dtype).at[act_idx].set(command))
    d = jax.lax.fori_loop(0, substeps, lambda _, x: mjx.step(mx, x), d)
    q_next = d.qpos[qpos_adr]
    return (state, d), (q_next, d.qvel[dof_adr], command, q_next - (q + dt * command),
                        state.info)

  init = (controller.init(q0, jnp.zeros_like(q0)), data)
  _, (qs, qdots, commands, errors, info) = jax.lax.scan(body, init, jnp.arange(num_steps))
  return MjxTrace(jnp.concatenate([q0[None], qs]),
                  jnp.concatenate([jnp.zeros_like(q0)[None], qdots]), commands, errors, info)


def mjx_closed_loop_batch(controller, scene, model, q0, desired_fn, num_steps, substeps,
                          params=None) -> MjxTrace:
  """:func:`mjx_closed_loop` vmapped over episodes: q0 (B, n), params with axis B."""
  run = lambda a, p: mjx_closed_loop(controller, scene, model, a, desired_fn, num_steps,
                                     substeps, p)
  return jax.vmap(run)(q0, params)
