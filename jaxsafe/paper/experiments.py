"""The three experiments of Sect. 5 in exact execution, and their metrics.

1. Fold-up to the joint limits (Sect. 5.2): 3 joints (2, 3, 5), limits
   ±1.0 rad, ±1.5 rad/s, ±2.0 rad/s^2, e_j = 0.1 rad; a constant, maximal
   desired site velocity for 5 s, then back at lower speed; naive vs compatible.
2. Cutter-head clutter with Algorithm 1 (Sect. 5.3): 6 joints, ±1 rad,
   a = 1.0 rad/s^2, ASB deceleration 0.9 (``stop_alpha``), e_j = 0.1 rad,
   e_c = 0.1 m; waypoints including unreachable ones near the obstacles.
3. Plane with Algorithm 2 + SAT (Sect. 5.4): 3 joints, d_i = 0.15 m,
   d_s = 0.07 m, e_c = 0.05 m, a setpoint below the plane, then one above;
   the SAT rows are loosened, not dropped, when the maximum deceleration
   violates them (``smooth_policy``).

Chatter (the paper's "oscillations on the accelerations", Sect. 5.3: "the
control alternates between the trajectory tracking and the alternative
behavior at nearly each time step"): the number of switches between sending
the task's command and sending the stop, per second; the total variation of
the commanded acceleration ``a(k) = (qdot(k+1) - qdot(k)) / dt`` per second,
``sum_k |a(k+1) - a(k)|_1 / T`` [rad/s^3]; and ASB take-overs per second. (A
robot held at rest by the stop has a small total variation and no switches,
but many take-overs: read the three together.)

Distances: ``min_distance_m`` is the distance to the environment (the paper's
figures), ``min_self_distance_m`` that between robot bodies; ``collisions`` and
``envelope_entries`` count samples where any pair is below 0, or below its own
envelope (e_c for the environment, the scene's self clearance for self pairs).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe.controller.config import ControllerConfig
from jaxsafe.controller.loop import LoopTrace, closed_loop
from jaxsafe.controller.step import StepReason, make_controller
from jaxsafe.limits import JointLimits
from jaxsafe.scene import load_bundled_scene

__all__ = ["Experiment", "experiment", "run_experiment", "run_experiment_mjx", "trace_metrics",
           "PAPER"]

PLANAR_JOINTS = ("j2_shoulder", "j3_elbow", "j5_pitch")

# The paper's figures per results key, where it gives one (Sect. 5).
PAPER = {
    1: {"max_joint_limit_overshoot_rad": {"naive": 0.56, "compatible": 0.0303,
                                          "note": "naive: potential overshoot 1.5^2/(2*2); "
                                                  "compatible: measured on the real robot "
                                                  "(execution error), 0 expected in exact execution"}},
    2: {"max_joint_limit_overshoot_rad": {"naive": 0.5}, "collisions": 0,
        "note": "4 approaches end inside e_c = 0.1 m without collision; chatter at t = 20 s"},
    3: {"collisions": 0, "min_distance_m": {"note": "never below e_c = 0.05 m; "
                                            "0.109 m at the SAT transition (t = 1.62 s)"}},
}


@dataclasses.dataclass(frozen=True)
class Experiment:
  """One experiment: scene, limits, controller configuration, start and task."""

  number: int
  scene: object
  limits: JointLimits
  config: ControllerConfig
  q0: np.ndarray
  duration: float
  waypoints: np.ndarray        # (W, 3) site targets [m] (experiments 2, 3) or velocities (1)
  switch_times: np.ndarray     # (W,) time each waypoint / velocity starts [s]
  speed: float                 # site speed toward a waypoint [m/s]
  mode_of_waypoints: str       # "velocity" or "target"

  # a run longer than this many control periods is refused (memory: the trace
  # keeps every step's diagnostics)
  MAX_STEPS = 2_000_000

  def __post_init__(self):
    steps = self.duration / self.config.dt
    if not (np.isfinite(steps) and round(steps) >= 1):
      raise ValueError(f"experiment {self.number}: duration {self.duration} s must cover at least "
                       f"one control period dt = {self.config.dt} s")
    if round(steps) > self.MAX_STEPS:
      raise ValueError(f"experiment {self.number}: duration {self.duration} s at dt = "
                       f"{self.config.dt} s is {round(steps):.3g} control periods, more than "
                       f"{self.MAX_STEPS:,}; shorten the run")

  @property
  def num_steps(self) -> int:
    return int(round(self.duration / self.config.dt))


def experiment(number: int, mode: str | None = None, dt: float | None = None,
               duration: float | None = None, smooth_policy: str = "relax") -> Experiment:
  """The set-up of experiment 1, 2 or 3 (``mode`` overrides the paper's mode).

  ``smooth_policy`` (experiment 3): what Algorithm 2 does with the SAT rows
  when the maximum deceleration violates them, ``"relax"`` (default) or the
  paper's ``"drop"`` (:func:`jaxsafe.controller.control_law.smooth_rows_for_step`). With
  ``"drop"`` the arrival (at 0.5 m/s, faster than the SAT allows) drops F_C
  down to the envelope e_c and the robot then alternates between the task and
  the stop at every step, the chatter the SAT was meant to remove.
  """
  if number == 1:
    scene = load_bundled_scene("empty", joints=PLANAR_JOINTS)
    limits = JointLimits.create([-1.0] * scene.n, 1.0, 1.5, 2.0, envelope=0.1, names=scene.joint_names)
    # The paper denies past-limit states (Sect. 5.1.2) so the naive robot can come back.
    config = ControllerConfig(mode=mode or "compatible", dt=dt or 0.002, obstacles=False,
                              damping=1e-2, past_limit="deny")
    return Experiment(1, scene, limits, config, np.array([0.6, 0.1, 0.1]), duration or 7.5,
                      np.array([[-3.0, 0.0, 0.0], [0.4, 0.0, 0.0]]), np.array([0.0, 5.0]),
                      0.0, "velocity")
  if number == 2:
    scene = load_bundled_scene("cutterhead")
    limits = JointLimits.create([-1.0] * scene.n, 1.0, 1.5, 1.0, envelope=0.1, names=scene.joint_names)
    # the paper's experiment 2 has no SAT, whichever algorithm runs it
    config = ControllerConfig(mode=mode or "alg1", dt=dt or 0.004, clearance=0.1,
                              stop_alpha=0.9, damping=1e-2, smooth_avoidance=False)
    # Each target lies inside or behind a cutter-head feature (unreachable).
    # Behind the centre cone, cutters 1, 2 and 5 (unreachable), then back out.
    targets = np.array([[2.3, 0.0, 1.3], [2.2, 0.8, 0.6], [2.2, -0.9, 1.9], [2.3, 0.3, 2.6],
                        [1.2, 0.0, 2.2]])
    return Experiment(2, scene, limits, config, np.array([0.0, 0.2, 0.5, 0.0, 0.5, 0.0]),
                      duration or 20.0, targets, np.array([0.0, 4.0, 8.0, 12.0, 16.0]), 0.4,
                      "target")
  if number == 3:
    scene = load_bundled_scene("plane", joints=PLANAR_JOINTS)
    limits = JointLimits.create(scene.limits.q_min, scene.limits.q_max, 1.5, 1.0, envelope=0.1,
                                names=scene.joint_names)
    config = ControllerConfig(mode=mode or "alg2", dt=dt or 0.004, clearance=0.05,
                              smooth_avoidance=True, influence_distance=0.15,
                              security_distance=0.07, smooth_gain=0.3, alpha=0.9, damping=1e-2,
                              smooth_policy=smooth_policy)
    # below the plane, then straight up away from it (Sect. 5.4)
    targets = np.array([[1.6, 0.0, -0.6], [1.6, 0.0, 1.2]])
    return Experiment(3, scene, limits, config, np.array([0.6, 0.9, 0.6]), duration or 8.0,
                      targets, np.array([0.0, 6.0]), 0.5, "target")
  raise ValueError(f"experiment must be 1, 2 or 3, got {number}")


def site_position(scene, site_id, q):
  return scene.site_kinematics(site_id, q)[0]


def desired_function(exp: Experiment):
  """``f(k, q, qdot, params)``: the experiment's desired site velocity [m/s]."""
  dt = exp.config.dt
  site_id = mujoco.mj_name2id(exp.scene.mj_model, mujoco.mjtObj.mjOBJ_SITE, exp.config.site)
  table = jnp.asarray(exp.waypoints)
  starts = jnp.asarray(exp.switch_times)

  def f(k, q, qdot, params):
    i = jnp.sum(k * dt >= starts) - 1
    if exp.mode_of_waypoints == "velocity":
      return table[i].astype(q.dtype)
    error = table[i] - site_position(exp.scene, site_id, q)
    norm = jnp.sqrt(jnp.sum(error**2) + 1e-12)
    return (exp.speed * error / jnp.maximum(norm, 0.1)).astype(q.dtype)  # saturated P law

  return f


def run_experiment(exp: Experiment) -> LoopTrace:
  controller = make_controller(exp.scene, exp.limits, exp.config)
  fn = jax.jit(lambda q0: closed_loop(controller, q0, jnp.zeros_like(q0), desired_function(exp),
                                      exp.num_steps))
  return jax.block_until_ready(fn(jnp.asarray(exp.q0, exp.limits.dtype)))


def run_experiment_mjx(exp: Experiment, time_constant: float = 0.02, substeps: int = 4):
  """The experiment in MJX dynamics on velocity servos (:mod:`jaxsafe.controller.servo`).

  Returns:
    (trace, tracking): ``trace`` a :class:`LoopTrace` of the measured positions
    and the commands sent (for :func:`trace_metrics` and the figures);
    ``tracking`` the :class:`~jaxsafe.controller.servo.MjxTrace`.
  """
  from jaxsafe.controller.servo import mjx_closed_loop, servo_model
  controller = make_controller(exp.scene, exp.limits, exp.config)
  model = servo_model(exp.scene.source, time_constant, exp.config.dt, substeps)
  fn = jax.jit(lambda q0: mjx_closed_loop(controller, exp.scene, model, q0,
                                          desired_function(exp), exp.num_steps, substeps))
  tr = jax.block_until_ready(fn(jnp.asarray(exp.q0, exp.limits.dtype)))
  zero = jnp.zeros_like(tr.command[:1])
  desired = jnp.zeros((exp.num_steps, 3), tr.q.dtype)  # not recorded in MJX runs
  return LoopTrace(tr.q, jnp.concatenate([zero, tr.command]), desired, tr.info), tr


def trace_metrics(exp: Experiment, trace: LoopTrace) -> dict:
  """The results.json numbers of one run (numpy; not jit-able)."""
  dt = exp.config.dt
  q = np.asarray(trace.q)
  qdot = np.asarray(trace.qdot)
  lo, hi = (np.asarray(x) for x in exp.limits.controller_position_limits())
  over_ctrl = np.maximum(np.maximum(q - hi, lo - q), 0.0)
  over_phys = np.maximum(np.maximum(q - np.asarray(exp.limits.q_max),
                                    np.asarray(exp.limits.q_min) - q), 0.0)
  clearance = exp.scene.clearance if exp.config.clearance is None else exp.config.clearance
  values = np.asarray(jax.jit(jax.vmap(exp.scene.pair_distance_values))(q))   # (T + 1, P)
  is_self = np.asarray(exp.scene.pair_is_self, bool)
  # each pair against its own envelope: e_c for the environment, the self clearance for self pairs
  pair_clearance = np.where(is_self, exp.scene.self_clearance, clearance)
  dist = values[:, ~is_self].min(axis=1) if (~is_self).any() else np.full(len(q), np.inf)
  self_dist = values[:, is_self].min(axis=1) if is_self.any() else np.full(len(q), np.inf)
  acc = np.diff(qdot, axis=0) / dt
  duration = (len(q) - 1) * dt
  info = trace.info
  reason = np.asarray(info.reason)
  takeovers = int(np.sum(np.asarray(info.asb_took_over)))
  sent_stop = np.asarray(info.sent_stop)
  switches = int(np.sum(sent_stop[1:] != sent_stop[:-1]))
  return {
      "experiment": exp.number,
      "mode": exp.config.mode,
      "dt_s": dt,
      "steps": int(len(q) - 1),
      "max_joint_limit_overshoot_rad": float(over_ctrl.max()),
      "max_physical_limit_overshoot_rad": float(over_phys.max()),
      "min_distance_m": _finite_or_none(dist.min()),
      "min_self_distance_m": _finite_or_none(self_dist.min()),
      # how far the robot entered the envelope e_c (0: never)
      "max_clearance_overshoot_m": float(max(0.0, clearance - dist.min()))
      if np.isfinite(dist.min()) else 0.0,
      "clearance_m": float(clearance),
      "self_clearance_m": float(exp.scene.self_clearance),
      "collisions": int(np.sum(np.any(values < 0.0, axis=1))),
      "envelope_entries": int(np.sum(np.any(values < pair_clearance, axis=1))),
      "infeasible_steps": int(np.sum((reason == StepReason.QP_NOT_SOLVED)
                                     | (reason == StepReason.INCOMPATIBLE_BOX))),
      "asb_takeovers": takeovers,
      "stops_sent": int(np.sum(np.asarray(info.sent_stop))),
      "chatter": {"acceleration_total_variation_per_s": float(np.abs(np.diff(acc, axis=0)).sum()
                                                              / duration),
                  "asb_takeovers_per_s": takeovers / duration,
                  "task_stop_switches_per_s": switches / duration},
      "max_abs_acceleration": float(np.abs(acc).max()),
      "paper": PAPER[exp.number],
      "_distance": dist,
      "_self_distance": self_dist,
  }


def _finite_or_none(x):
  return float(x) if np.isfinite(x) else None
