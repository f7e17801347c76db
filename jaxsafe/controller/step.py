"""One control period of the safe reactive controller: an optax-style ``init`` / ``step``.

One step (Fig. 4; Algorithms 1 and 2, Sect. 4.5), for the measured state
``(q(k), qdot(k))`` and a desired command:

1. F_O rows (22) with the envelope e_c from the scene's clearance path
   (:func:`jaxsafe.scene.clearance.body_clearances`; the step's one forward
   kinematics also gives the task Jacobian and the ASB's start values); for
   Algorithm 2 the SAT rows F_C (35)-(36) on the same distances;
2. the QP (2)-(3) on F_P' (or naive F_P) ∩ F_V ∩ F_A ∩ F_O (∩ F_C, dropped
   when the maximum-deceleration command (32) violates it):
   :func:`jaxsafe.controller.control_law.project_command` on the active joints;
3. the ASB check of the candidate (Algorithm 1: ASB1; Algorithm 2: ASB1 and
   ASB2 with ``alpha``), certified in continuous time on the executed segment
   and the stop after it (:mod:`jaxsafe.controller.segment`);
4. send the candidate, or the first element of the previous validated stop.

"The first element of phi_ASB1^{k-1}": at step k-1 the controller validated
the stop from the state ``sigma(k) = (q(k), qdot(k))`` it sent. Its first
element is the maximum-deceleration command (32) of that stop's start velocity,
``qdot_dec(qdot(k))`` (scale ``stop_alpha``). The state keeps that velocity,
``stop_qdot`` (the command last sent), so the fallback does not depend on a
measurement. Under exact execution ``stop_qdot == qdot(k)``, and after the
fallback the robot is on the second state of the validated stop, whose own
stop is the rest of it: still validated, so the fallback needs no new check.
A QP that is not solved, an empty box, a NaN anywhere, or a rejected ASB
check all send this stop and nothing else.
"""

from __future__ import annotations

import enum
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe import validation
from jaxsafe.constraints import joint_command_bounds
from jaxsafe.controller.control_law import CommandStatus, command_solved, project_command
from jaxsafe.controller.config import ControllerConfig, position_deceleration
from jaxsafe.controller.segment import segment_and_stop_check, virtual_predecessor_velocity
from jaxsafe.controller.torque import (controller_torque_limits, reserve_stop_feasible,
                                       torque_horizon)
from jaxsafe.deceleration import max_deceleration_command, stop_motion_signs
from jaxsafe.limits import JointLimits
from jaxsafe.asb import certifier_start
from jaxsafe.scene import clearance as scene_clearance
from jaxsafe.scene import kinematics

__all__ = ["StepReason", "STEP_REASON_NAMES", "StepInfo", "ControllerState", "ControllerParams",
           "Controller", "make_controller", "site_jacobian", "smooth_avoidance_rows"]


class StepReason(enum.IntEnum):
  """Why a step sent what it sent (``StepInfo.reason``). Only OK sends the QP's command."""

  OK = 0                 # the candidate was sent
  ASB_REJECTED = 1       # the ASB check of the candidate failed: the stop was sent
  QP_NOT_SOLVED = 2      # the QP had no solution (infeasible F_O, not converged, ...)
  INCOMPATIBLE_BOX = 3   # some joint has no admissible command (e.g. (25), naive F_P)
  NON_FINITE = 4         # NaN / inf in the state, the desired command or the candidate
  LOCKED_JOINT = 5       # a locked joint's box does not contain 0
  INVALID_PARAMETERS = 6  # traced ControllerParams out of range (dt <= 0, alpha outside (0, 1], ...)
  TORQUE_LIMIT = 7       # the candidate's reserve stop needs more torque than the actuators
                         # have (ControllerConfig.torque_limits): the stop was sent


STEP_REASON_NAMES = tuple(r.name.lower() for r in StepReason)


class StepInfo(NamedTuple):
  """Diagnostics of one step (all arrays; batched under vmap).

  Attributes:
    command: (n,) command sent qdot(k+1) [rad/s].
    candidate: (n,) the QP's command (NaN where it was not solved) [rad/s].
    asb_took_over: bool, the stop was sent instead of a solved candidate (the ASB
      check, or with ``torque_limits`` the reserve stop's torque check, failed).
    sent_stop: bool, the stop was sent (for any reason).
    reason: int32 :class:`StepReason`.
    qp_status: int32 :class:`jaxsafe.qp.QPStatus` of the control QP.
    command_status: int32 :class:`jaxsafe.controller.control_law.CommandStatus`.
    active_bounds: (n,) int32, -1 / +1 joint box bound active at the QP
      solution, 0 free (locked joints: 0).
    active_obstacle_rows: (nbody + self pairs,) bool, F_O rows active (bodies, then self pairs).
    active_smooth_rows: (nbody,) bool, F_C rows active.
    smooth_rows_used: bool, F_C was part of the QP (Algorithm 2's test passed,
      or the rows were loosened: ``ControllerConfig.smooth_policy``).
    min_distance: smallest clearance value to the environment at q(k), over the
      robot bodies' closest pairs (self pairs not included) [m].
    asb_evaluations: int32 distance evaluations used by the ASB checks.
  """

  command: jax.Array
  candidate: jax.Array
  asb_took_over: jax.Array
  sent_stop: jax.Array
  reason: jax.Array
  qp_status: jax.Array
  command_status: jax.Array
  active_bounds: jax.Array
  active_obstacle_rows: jax.Array
  active_smooth_rows: jax.Array
  smooth_rows_used: jax.Array
  min_distance: jax.Array
  asb_evaluations: jax.Array


class ControllerState(NamedTuple):
  """What the algorithms carry from one period to the next.

  Attributes:
    stop_q: (n,) start position of the last validated stop, q(k) [rad].
    stop_qdot: (n,) its start velocity, the command last sent [rad/s]; the
      fallback sends (32) of it.
    step: int32 number of steps done.
    info: :class:`StepInfo` of the last step.
  """

  stop_q: jax.Array
  stop_qdot: jax.Array
  step: jax.Array
  info: StepInfo


class ControllerParams(NamedTuple):
  """The controller's numbers, as array leaves: a jitted ``step`` that takes them as an
  argument is compiled once for all their values (sweep dt, alpha, the limits...).

  Attributes:
    limits: :class:`~jaxsafe.limits.JointLimits` of the robot joints.
    dt: control period [s].
    stop_alpha: deceleration scale of phi_ASB1 and of the stop sent, in (0, 1].
    alpha: ASB2's scale (Algorithm 2), in (0, 1].
    damping: lambda of (2) (>= 0).
    clearance: e_c [m] (>= 0), F_O (22) and the ASB.
    influence_distance, security_distance: d_i > d_s > e_c of (35) [m].
    smooth_gain: ``a`` of (35) [m/s] (>= 0).

  Traced values out of range make the step send its stop (``INVALID_PARAMETERS``),
  computed with the parameters the controller was made with.
  """

  limits: JointLimits
  dt: jax.Array
  stop_alpha: jax.Array
  alpha: jax.Array
  damping: jax.Array
  clearance: jax.Array
  influence_distance: jax.Array
  security_distance: jax.Array
  smooth_gain: jax.Array

  def replace(self, **changes) -> "ControllerParams":
    """These parameters with ``changes``, each cast to the dtype of the value it replaces
    (so a jitted ``step`` sees the same argument types and does not recompile)."""
    unknown = set(changes) - set(self._fields)
    if unknown:
      raise ValueError(f"ControllerParams.replace: unknown fields {sorted(unknown)}; fields are "
                       f"{self._fields}")
    out = {}
    for name, value in changes.items():
      old = getattr(self, name)
      if name == "limits":
        if not isinstance(value, JointLimits):
          raise ValueError(f"ControllerParams.replace: limits must be a JointLimits, got "
                           f"{type(value).__name__}")
        out[name] = value.astype(old.dtype)
      else:
        out[name] = jnp.asarray(value, old.dtype)
    return self._replace(**out)

  def valid(self, uses_smooth_rows: bool) -> jax.Array:
    """bool scalar: every parameter finite and in its range."""
    ranges = validation.RANGES      # the ranges the API and the CLI check
    ok = self.limits.valid() & ranges["dt"].contains(self.dt)
    for a in (self.stop_alpha, self.alpha):
      ok = ok & ranges["alpha"].contains(a)
    for name in ("damping", "clearance", "smooth_gain"):
      ok = ok & ranges[name].contains(getattr(self, name))
    if uses_smooth_rows:
      ok = ok & (self.security_distance > self.clearance) & (
          self.influence_distance > self.security_distance) & jnp.isfinite(self.influence_distance)
    return ok


class Controller(NamedTuple):
  """An optax-style pair of pure functions (jit and vmap them freely).

  ``init(q0, qdot0) -> state``; ``step(state, q, qdot, desired, params=None) ->
  (command, state)``; ``params``: the :class:`ControllerParams` the controller was
  made with (pass changed ones, ``controller.params.replace(dt=...)``, to ``step``).
  """

  init: Callable
  step: Callable
  config: ControllerConfig
  params: ControllerParams


def site_jacobian(scene, site_id: int, q):
  """(3, n) linear Jacobian of a site w.r.t. the robot joints.

  :meth:`jaxsafe.scene.Scene.site_kinematics` (the fast kinematics path, tested
  against ``mujoco.mj_jacSite``; 0.013 ms instead of 0.64 ms for
  ``mjx.kinematics`` + ``mjx.jac`` on the cutter-head arm).
  """
  return scene.site_kinematics(site_id, q)[1].astype(q.dtype)


def smooth_avoidance_rows(jacobian, distance, config: ControllerConfig, params=None):
  """SAT rows F_C (35)-(36): ``J_AB qdot <= a (d - d_s) / (d_i - d_s)`` where ``d <= d_i``.

  ``J_AB = -d distance / d q`` (the F_O row Jacobian), so the row bounds the
  approach speed ``-d_dot``; ``h = +inf`` (no row) for ``d > d_i``. Unless
  ``config.smooth_retreat``, the bound is clipped at 0 below d_s (no approach,
  no forced retreat): as printed, (35) demands moving away below d_s, which
  the maximum deceleration from rest (0) never satisfies, so Algorithm 2's
  compatibility test would drop F_C at every step once the arrival overshoots
  into area II, handing the robot back to the ASB's chatter. ``params``
  (:class:`ControllerParams`): d_i, d_s and ``a`` from there instead of ``config``.
  """
  src = config if params is None else params
  d_i, d_s = src.influence_distance, src.security_distance
  h = src.smooth_gain * (distance - d_s) / (d_i - d_s)
  if not config.smooth_retreat:
    h = jnp.maximum(h, 0.0)
  return jacobian, jnp.where(distance <= d_i, h, jnp.inf)


def _empty_info(n, n_obstacle_rows, nbody, dtype):
  z = jnp.zeros((n,), dtype)
  f = jnp.asarray(False)
  i = jnp.asarray(0, jnp.int32)
  return StepInfo(z, z, f, f, i, i, i, jnp.zeros((n,), jnp.int32), jnp.zeros((n_obstacle_rows,), bool),
                  jnp.zeros((nbody,), bool), f, jnp.asarray(jnp.inf, dtype), i)


def make_controller(scene, limits: JointLimits, config: ControllerConfig) -> Controller:
  """The controller of ``config.mode`` for a scene and its joint limits.

  Args:
    scene: the :class:`~jaxsafe.scene.Scene` (static).
    limits: limits of the scene's n robot joints (closed over as constants).
    config: :class:`ControllerConfig`.

  Returns:
    :class:`Controller`, its ``config`` with the defaults filled in
    (:meth:`ControllerConfig.resolved`). ``step`` is for ONE robot: ``jax.vmap``
    it (with its state) for a batch, see :func:`jaxsafe.controller.filter_batch`.
  """
  if not isinstance(config, ControllerConfig):
    raise ValueError(f"make_controller: config must be a ControllerConfig, got "
                     f"{type(config).__name__}")
  if not isinstance(limits, JointLimits):
    raise ValueError(f"make_controller: limits must be a JointLimits, got {type(limits).__name__}")
  n = scene.n
  if limits.n != n:
    raise ValueError(f"make_controller: limits have {limits.n} joints, the scene has {n}")
  validation.joint_limits("make_controller", limits, scene)
  if config.active_joints is not None:
    idx = config.active_joints
    if (isinstance(idx, (str, bytes)) or not all(isinstance(i, (int, np.integer)) for i in idx)
        or not len(idx) or len(set(int(i) for i in idx)) != len(idx)
        or not all(0 <= int(i) < n for i in idx)):
      raise ValueError(f"ControllerConfig.active_joints must be distinct joint indices in "
                       f"0..{n - 1} of {scene.joint_names}, at least one; got {idx!r}")
  dtype = limits.dtype
  dt = config.dt
  nbody = len(scene.robot_bodies)
  # F_O: one row per robot body, then one per self pair (Scene.body_clearances)
  n_obstacle_rows = nbody + int(np.sum(scene.pair_is_self)) if config.obstacles else 0
  active = np.arange(n) if config.active_joints is None else np.asarray(config.active_joints)
  locked = np.setdiff1d(np.arange(n), active)
  active_names = tuple(limits.names[i] for i in active) if limits.names else ()
  clearance = scene.clearance if config.clearance is None else config.clearance
  config = config.resolved(clearance)     # the SAT's defaults from e_c
  if config.uses_smooth_rows and not config.security_distance > clearance:
    # (35) holds the robot at d_s; at or below e_c F_O (22) binds first, and the
    # robot grazes the envelope where no stop can be certified (take-overs)
    raise ValueError(f"ControllerConfig.security_distance d_s = {config.security_distance} m "
                     f"must exceed the clearance e_c = {clearance} m for the SAT rows (35)")
  site_id = None
  if config.task == "site":
    site_id = mujoco.mj_name2id(scene.mj_model, mujoco.mjtObj.mjOBJ_SITE, config.site)
    if site_id < 0:
      raise ValueError(f"no site named {config.site!r} in the scene")
    if site_id not in scene.kinematics_plan.sites:
      raise ValueError(f"ControllerConfig.site {config.site!r} is not on a body that the "
                       "robot joints move")
  made_with = ControllerParams(
      limits, *(jnp.asarray(x, dtype) for x in (
          dt, config.stop_alpha, config.alpha, config.damping, clearance,
          config.influence_distance, config.security_distance, config.smooth_gain)))
  asb_options = dict(mode=config.asb_mode, budget=config.asb_budget,
                     exact_per_group=config.exact_per_group)
  if config.asb_mode == "sampled":
    asb_options["num_steps"] = config.asb_num_steps
  else:
    asb_options["motion_bound"] = config.motion_bound

  torque_limits = controller_torque_limits(scene, limits, config)   # None: off
  torque_steps = torque_horizon(limits, config) if torque_limits is not None else None

  def init(q0, qdot0=None) -> ControllerState:
    q0 = validation.joint_vector("q0", q0, n, dtype, who="Controller.init")
    qdot0 = (jnp.zeros_like(q0) if qdot0 is None
             else validation.joint_vector("qdot0", qdot0, n, dtype, who="Controller.init"))
    return ControllerState(q0, qdot0, jnp.asarray(0, jnp.int32), _empty_info(n, n_obstacle_rows, nbody, dtype))

  def step(state: ControllerState, q, qdot, desired, params: ControllerParams | None = None):
    if params is None:
      params = made_with
    elif not isinstance(params, ControllerParams):
      raise ValueError(f"Controller.step: params must be a ControllerParams (controller.params"
                       f"._replace(...)), got {type(params).__name__}")
    if jax.tree.structure(params.limits) != jax.tree.structure(limits) or params.limits.n != n:
      raise ValueError(f"Controller.step: params.limits must be JointLimits of the {n} joints "
                       f"{scene.joint_names}")
    params = ControllerParams(*jax.tree.map(lambda x: jnp.asarray(x, dtype), tuple(params)))
    params_ok = params.valid(config.uses_smooth_rows)
    for name, x in (("q", q), ("qdot", qdot)):
      if jnp.shape(x) != (n,):  # shapes are static: checked while tracing
        raise ValueError(f"Controller.step: {name} must have shape ({n},) (one entry per "
                         f"joint {scene.joint_names}; vmap for a batch), got {jnp.shape(x)}")
    q = jnp.asarray(q, dtype)
    qdot = jnp.asarray(qdot, dtype)
    desired = jnp.asarray(desired, dtype)
    finite_in = (jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qdot))
                 & jnp.all(jnp.isfinite(desired)))
    # out-of-range parameters: evaluate with those the controller was made with and
    # send the stop (the verdict below never trusts these values)
    lim = jax.tree.map(lambda a, b: jnp.where(params_ok, a, b), params.limits, limits)
    p = jax.tree.map(lambda a, b: jnp.where(params_ok, a, b), params, made_with)._replace(
        limits=lim)
    dt_p, clearance_p = p.dt, p.clearance
    sub_lim = jax.tree.map(lambda x: x[active], lim).replace(names=active_names)
    # NaN in the state would poison every kernel: evaluate at a harmless
    # state and send the stop (the verdict below never trusts these values).
    q_eval = jnp.where(finite_in, q, state.stop_q)
    qdot_eval = jnp.where(finite_in, qdot, state.stop_qdot)
    desired_eval = jnp.where(finite_in, desired, 0.0)

    # the one forward kinematics of the step: F_O (22), the task Jacobian, the ASB's start
    if config.task == "site":
      fk, _, J = kinematics.robot_and_site_kinematics(scene, q_eval, site_id)
      J = J.astype(dtype)
    else:
      fk = kinematics.robot_kinematics(scene, q_eval)
      J = jnp.eye(n, dtype=dtype)
    clear = scene_clearance.body_clearances(scene, q_eval, config.exact_per_group, fk=fk)
    if config.obstacles:
      rows = clear.constraints(dt_p, clearance_p, scene.self_clearance)
      G_o, h_o = rows.G, rows.h
    else:
      G_o, h_o = jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype)
    if config.uses_smooth_rows:
      G_c, h_c = smooth_avoidance_rows(clear.jacobian, clear.distance, config, p)
    else:
      G_c, h_c = jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype)

    decel = position_deceleration(config.mode, p.stop_alpha, p.alpha)
    res = project_command(sub_lim, q_eval[active], qdot_eval[active], dt_p, J[:, active],
                          desired_eval, p.damping, (G_o[:, active], h_o),
                          (G_c[:, active], h_c), position=config.position_rule,
                          past_limit=config.past_limit, alpha=p.stop_alpha,
                          max_iter=config.qp_max_iter, smooth_policy=config.smooth_policy,
                          position_deceleration=decel)
    candidate = jnp.zeros((n,), dtype).at[active].set(res.command)
    solved = command_solved(res.status)
    box_ok = res.status != CommandStatus.INCOMPATIBLE_BOX
    if len(locked):
      lb, ub = joint_command_bounds(lim, q_eval, qdot_eval, dt_p, position=config.position_rule,
                                    past_limit=config.past_limit,
                                    deceleration=decel)
      locked_ok = jnp.all((lb[locked] <= 0) & (ub[locked] >= 0))
    else:
      locked_ok = jnp.asarray(True)
    finite = finite_in & jnp.all(jnp.isfinite(candidate))
    proposed = solved & box_ok & locked_ok & finite & params_ok

    evaluations = jnp.asarray(0, jnp.int32)
    if config.uses_asb:
      options = asb_options
      if config.asb_mode == "certified":
        # both stops start at q(k): the step's own clearance values are their
        # first evaluation (same kernels and screening), with the levers there;
        # the directional terms for the signs of the checked stops' start
        # velocity (both alphas: the candidate's own signs, segment.py)
        sign = None
        if config.motion_bound == "directional":
          sign = stop_motion_signs(virtual_predecessor_velocity(lim, candidate, dt_p,
                                                                p.stop_alpha))
        start = certifier_start(scene, fk, clear.pair_distance, clear.pair_evaluated,
                                clear.pair_normal, sign)
        options = dict(asb_options, start=start)
      # Algorithm 1: ASB1; Algorithm 2: ASB1 and ASB2, as one check vmapped
      # over the two decelerations (one loop: on CPU the loop overhead is most
      # of a single candidate's cost)
      alphas = jnp.stack([p.stop_alpha, p.alpha] if config.mode == "alg2" else [p.stop_alpha])
      check = lambda a: segment_and_stop_check(scene, lim, q_eval, candidate, dt_p, a,
                                               clearance_p, **options)
      safe_each, results = jax.vmap(check)(alphas)
      safe = jnp.all(safe_each)
      evaluations = evaluations + jnp.sum(results.evaluations, dtype=jnp.int32)
    else:
      safe = jnp.asarray(True)
    torque_ok = jnp.asarray(True)
    if torque_limits is not None:   # the reserve stop must be one the motors can make
      torque_ok = reserve_stop_feasible(scene, lim, torque_limits, q_eval, candidate, dt_p, alphas,
                                        num_steps=torque_steps,
                                        steps_per_box=config.torque_steps_per_box)
    accept = proposed & safe & torque_ok

    # (4.2): the first element of the previous validated stop.
    stop = max_deceleration_command(lim, state.stop_qdot, dt_p, p.stop_alpha)
    command = jnp.where(accept, candidate, stop)
    reason = jnp.where(
        ~params_ok, StepReason.INVALID_PARAMETERS,
        jnp.where(~finite_in, StepReason.NON_FINITE,
        jnp.where(~box_ok, StepReason.INCOMPATIBLE_BOX,
                  jnp.where(~solved, StepReason.QP_NOT_SOLVED,
                            jnp.where(~locked_ok, StepReason.LOCKED_JOINT,
                                      jnp.where(~finite, StepReason.NON_FINITE,
                                                jnp.where(~safe, StepReason.ASB_REJECTED,
                                                jnp.where(~torque_ok, StepReason.TORQUE_LIMIT,
                                                          StepReason.OK))))))))
    n_o = G_o.shape[0]
    active_rows = res.qp.active_rows
    active_bounds = jnp.zeros((n,), jnp.int32).at[active].set(res.qp.active_bounds)
    obstacle_active = (active_rows[:n_o] if n_o else jnp.zeros((n_obstacle_rows,), bool))
    smooth_active = (active_rows[n_o:] if G_c.shape[0] else jnp.zeros((nbody,), bool))
    info = StepInfo(
        command=command, candidate=jnp.where(proposed, candidate, jnp.nan),
        asb_took_over=proposed & ~(safe & torque_ok), sent_stop=~accept,
        reason=reason.astype(jnp.int32), qp_status=res.qp.status.astype(jnp.int32),
        command_status=res.status.astype(jnp.int32), active_bounds=active_bounds,
        active_obstacle_rows=obstacle_active & solved,
        active_smooth_rows=smooth_active & solved, smooth_rows_used=res.smooth_rows_used,
        # +inf without environment pairs (a robot checked only against itself)
        min_distance=jnp.min(clear.distance, initial=jnp.inf),
        asb_evaluations=evaluations)
    # The validated stop now starts at sigma(k+1) = (q(k) + dt qdot(k+1), qdot(k+1)).
    new_state = ControllerState(q + dt_p * command, command, state.step + 1, info)
    return command, new_state

  return Controller(init, step, config, made_with)
