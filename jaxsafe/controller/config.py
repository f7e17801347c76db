"""Static configuration of the safe reactive controller (Algorithms 1 and 2, Sect. 4.5).

The four modes are configurations of one step (:mod:`jaxsafe.controller.step`):

* ``naive``      -- F_P (18)-(19) ∩ F_V ∩ F_A (∩ F_O), no ASB;
* ``compatible`` -- F_P' (26)-(29) ∩ F_V ∩ F_A (∩ F_O), no ASB (Sect. 5.2);
* ``alg1``       -- compatible constraints and the ASB1 check (Algorithm 1);
* ``alg2``       -- compatible constraints, the SAT rows F_C (35)-(36) (on by
  default, d_s and d_i from e_c: :data:`SAT_SECURITY_OFFSET`,
  :data:`SAT_INFLUENCE_OFFSET`) and the ASB1 and ASB2 checks (Algorithm 2).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.asb.certified import MOTION_BOUNDS
from jaxsafe.controller.control_law import SMOOTH_POLICIES

__all__ = ["MODES", "ControllerConfig", "position_deceleration", "SAT_SECURITY_OFFSET", "SAT_INFLUENCE_OFFSET"]

MODES = ("naive", "compatible", "alg1", "alg2")
Mode = Literal["naive", "compatible", "alg1", "alg2"]
# Default SAT distances (35) above the clearance e_c: the paper's experiment 3
# (Sect. 5.4: e_c = 0.05 m, d_s = 0.07 m, d_i = 0.15 m).
SAT_SECURITY_OFFSET = 0.02   # d_s - e_c [m]
SAT_INFLUENCE_OFFSET = 0.10  # d_i - e_c [m]


def position_deceleration(mode: str, stop_alpha, alpha):
  """The deceleration scale F_P' is made compatible with (:attr:`ControllerConfig.position_deceleration`
  says why): ``min(stop_alpha, alpha)`` in Algorithm 2, else ``stop_alpha``; traced values too."""
  if mode != "alg2":
    return stop_alpha
  if isinstance(stop_alpha, (int, float)) and isinstance(alpha, (int, float)):
    return min(stop_alpha, alpha)          # the configuration's own numbers stay Python floats
  return jnp.minimum(stop_alpha, alpha)


def _torque_limits_field(value):
  """``ControllerConfig.torque_limits`` in its hashable form (see there)."""
  from jaxsafe.dynamics.limits import TorqueLimits
  who = "ControllerConfig"
  if value is None or value == "model" or (isinstance(value, tuple) and len(value) == 2
                                           and value[0] == "tau_max"):
    return value
  if isinstance(value, TorqueLimits):
    value.check(f"{who}.torque_limits")
    return (tuple(float(x) for x in np.asarray(value.tau_min)),
            tuple(float(x) for x in np.asarray(value.tau_max)))
  if isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, tuple) for v in value):
    TorqueLimits.create(tau_max=value[1], tau_min=value[0])   # validated by name
    return value
  if isinstance(value, str):
    raise ValueError(f"{who}: torque_limits must be None, 'model', a TorqueLimits or tau_max "
                     f"values, got {value!r}")
  try:
    arr = np.asarray(value, dtype=float) if np.ndim(value) <= 1 else None
  except (TypeError, ValueError):
    arr = None
  if arr is None:
    raise ValueError(f"{who}: torque_limits must be None, 'model', a TorqueLimits or tau_max "
                     f"values (one, or one per joint), got {value!r}")
  TorqueLimits.create(tau_max=arr)   # finite and > 0, named by joint
  return ("tau_max", tuple(float(x) for x in arr.reshape(-1)))


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
  """Everything static about one controller (hashable; closed over by ``jit``).

  Attributes:
    mode: one of :data:`MODES`.
    dt: control period [s].
    task: ``"site"``: the desired command is a 3-D linear velocity of the site
      ``site`` [m/s] (task Jacobian from MJX); ``"joint"``: the desired command
      is a joint-velocity vector (n,) [rad/s] (J_T = identity: a safety filter
      for a policy's action).
    site: MJCF site name of the end effector (``task="site"``).
    damping: lambda of the damped least squares (2) [m^2/rad^2 or 1].
    active_joints: indices of the joints the QP may move; the others are
      locked (zero velocity; their box must contain 0, else the step stops).
      None: all joints.
    obstacles: add the F_O rows (22) with the envelope ``clearance``.
    clearance: e_c [m] (None: the scene's). Used by F_O and by the ASB.
    stop_alpha: deceleration scale of the stop phi_ASB1 (prediction and the
      command sent by the fallback); experiment 2 uses 0.9 (Sect. 5.3).
    alpha: ASB2 deceleration scale (Algorithm 2), ``alpha <~ 1``.
    smooth_avoidance: Algorithm 2 only: add the SAT rows F_C (36). None
      (default): on in ``alg2`` with ``obstacles`` (Algorithm 2 as printed).
    influence_distance: d_i of (35) [m]; None: e_c + :data:`SAT_INFLUENCE_OFFSET`.
    security_distance: d_s of (35) [m], above e_c; None: e_c +
      :data:`SAT_SECURITY_OFFSET`.
    smooth_gain: ``a`` of (35) [m/s].
    smooth_retreat: keep (35) below d_s as printed (a demanded retreat);
      default False: the bound is clipped at 0 there (see
      :func:`jaxsafe.controller.smooth_avoidance_rows`).
    smooth_policy: what Algorithm 2 does with F_C when the maximum-deceleration
      command violates it: ``"drop"`` the rows for the step (the paper), or
      ``"relax"`` them just enough to stay compatible
      (:func:`jaxsafe.controller.control_law.smooth_rows_for_step`; experiment 3).
    position: override of the position rule (None: ``naive`` for the naive
      mode, ``compatible`` otherwise).
    past_limit: see :func:`jaxsafe.constraints.joint_command_bounds`.
    asb_mode: ``"certified"`` (default, continuous time) or ``"sampled"``.
    asb_budget: certified mode: distance evaluations per check.
    motion_bound: certified mode: the motion bound of the check
      (``jaxsafe.asb.asb_check``'s ``motion_bound``). Default
      ``"directional"``: the F_O rows (22) hold the robot at e_c, where the
      local bound certifies a few millimetres of travel per evaluation and
      runs out of budget (a spurious stop); Algorithm 2, cutter head: 36.8 ->
      10.7 evaluations per step, p99 latency 16 -> 7 ms, and none of the 47
      take-overs the local bound made on the same states.
    asb_num_steps: sampled mode: samples per stop (static; required there).
    exact_per_group: screening of costly pairs (see :func:`jaxsafe.asb.asb_check`).
    qp_max_iter: iteration budget of the QP (None: the solver's default).
    torque_limits: the torque-checked ASB (issue 34; ``alg1`` / ``alg2`` only).
      None (default): off. ``"model"``: the scene's actuator ranges
      (:func:`jaxsafe.asb.torque.scene_torque_limits`); or a
      :class:`~jaxsafe.dynamics.TorqueLimits`, or per-joint ``tau_max`` values
      (one or n; symmetric). On: a candidate is sent only if the stop it keeps
      in reserve -- (32) from ``sigma(k+1) = (q(k) + dt v, v)``, each checked
      alpha -- is certified inside the actuators' range
      (:func:`jaxsafe.asb.torque.torque_check`); else the step sends its stop,
      reason ``TORQUE_LIMIT``. Stored as a tuple ``(tau_min, tau_max)`` of
      tuples (or ``"model"``, or ``("tau_max", values)``): the config stays hashable.
    torque_steps_per_box: control periods per torque-enclosure box (more:
      faster, looser, still conservative).
  """

  mode: Mode = "alg1"
  dt: float = 0.002
  task: Literal["site", "joint"] = "site"
  site: str = "tcp"
  damping: float = 1e-3
  active_joints: tuple[int, ...] | None = None
  obstacles: bool = True
  clearance: float | None = None
  stop_alpha: float = 1.0
  alpha: float = 0.9
  smooth_avoidance: bool | None = None
  influence_distance: float | None = None
  security_distance: float | None = None
  smooth_gain: float = 0.3
  smooth_retreat: bool = False
  smooth_policy: Literal["drop", "relax"] = "drop"
  position: Literal["compatible", "naive"] | None = None
  past_limit: Literal["infeasible", "deny"] = "infeasible"
  asb_mode: Literal["certified", "sampled"] = "certified"
  asb_budget: int = 48
  motion_bound: Literal["directional", "local", "global"] = "directional"
  asb_num_steps: int | None = None
  exact_per_group: int = 2
  qp_max_iter: int | None = None
  torque_limits: object = None
  torque_steps_per_box: int = 1

  def __post_init__(self):
    # every field checked here, by name, before any tracing (issue 12)
    who = "ControllerConfig"
    for name, allowed in (("mode", MODES), ("task", ("site", "joint")),
                          ("smooth_policy", SMOOTH_POLICIES),
                          ("position", ("compatible", "naive", None)),
                          ("past_limit", ("infeasible", "deny")),
                          ("asb_mode", ("certified", "sampled")),
                          ("motion_bound", MOTION_BOUNDS)):
      validation.choice(name, getattr(self, name), allowed, who)
    if not isinstance(self.site, str):
      raise ValueError(f"{who}: site must be a site name (str), got {self.site!r}")
    for name in ("obstacles", "smooth_avoidance", "smooth_retreat"):
      if name != "smooth_avoidance" or self.smooth_avoidance is not None:
        validation.boolean(name, getattr(self, name), who)
    validation.control_period(who, self.dt)
    # the ranges of jaxsafe.validation.RANGES (ControllerParams.valid reads the same)
    for name, kind in (("damping", "damping"), ("influence_distance", "clearance"),
                       ("security_distance", "clearance"), ("smooth_gain", "smooth_gain"),
                       ("clearance", "clearance"), ("stop_alpha", "alpha"), ("alpha", "alpha")):
      if getattr(self, name) is not None:
        validation.in_range(kind, getattr(self, name), who, label=name)
    validation.int32_option("asb_budget", self.asb_budget, who,
                            low=validation.RANGES["budget"].low)
    validation.int32_option("asb_num_steps", self.asb_num_steps, who, low=1, optional=True)
    validation.int32_option("exact_per_group", self.exact_per_group, who, low=0)
    validation.int32_option("qp_max_iter", self.qp_max_iter, who, low=0, optional=True)
    if self.active_joints is not None:
      idx = self.active_joints
      ok = not isinstance(idx, (str, bytes)) and np.ndim(idx) == 1
      idx = tuple(idx) if ok else ()
      if not ok or not all(isinstance(i, (int, np.integer)) and not isinstance(i, (bool, np.bool_))
                           for i in idx):
        raise ValueError(f"{who}: active_joints must be distinct joint indices (a sequence of "
                         f"integers) or None, got {self.active_joints!r}")
      # a tuple of ints, whatever sequence was given: the config stays hashable
      object.__setattr__(self, "active_joints", tuple(int(i) for i in idx))
    if (self.influence_distance is not None and self.security_distance is not None
        and not self.influence_distance > self.security_distance):
      raise ValueError("ControllerConfig: influence_distance d_i must exceed security_distance d_s")
    validation.int32_option("torque_steps_per_box", self.torque_steps_per_box, who, low=1)
    object.__setattr__(self, "torque_limits", _torque_limits_field(self.torque_limits))
    if self.torque_limits is not None and not self.uses_asb:
      raise ValueError(f"{who}: torque_limits checks the ASB's stop: it needs mode 'alg1' or "
                       f"'alg2', got mode={self.mode!r}")
    if self.asb_mode == "sampled" and self.asb_num_steps is None and self.uses_asb:
      raise ValueError("ControllerConfig: asb_mode='sampled' needs asb_num_steps")

  @property
  def uses_asb(self) -> bool:
    return self.mode in ("alg1", "alg2")

  @property
  def uses_smooth_rows(self) -> bool:
    """The step adds the SAT rows F_C (36): Algorithm 2 with obstacles, unless switched off."""
    if self.smooth_avoidance is None:
      return self.mode == "alg2" and self.obstacles
    return self.mode == "alg2" and self.smooth_avoidance

  def resolved(self, clearance: float) -> "ControllerConfig":
    """This configuration with its defaults filled in for the clearance e_c [m]:
    ``smooth_avoidance`` by mode, d_s and d_i above e_c (the module's offsets).

    Raises:
      ValueError: d_i <= d_s after filling in.
    """
    d_s = (clearance + SAT_SECURITY_OFFSET if self.security_distance is None
           else self.security_distance)
    # area I keeps the paper's depth above d_s when d_s is given alone
    d_i = (d_s + SAT_INFLUENCE_OFFSET - SAT_SECURITY_OFFSET if self.influence_distance is None
           else self.influence_distance)
    return self.replace(smooth_avoidance=self.uses_smooth_rows, security_distance=float(d_s),
                        influence_distance=float(d_i))

  @property
  def position_deceleration(self) -> float:
    """Deceleration scale F_P' (26)-(29) is made compatible with: the gentlest stop
    the step checks or sends (``stop_alpha``; Algorithm 2 also ASB2's ``alpha``).

    With F_P' built for full deceleration, a command that approaches a joint
    limit at the edge of F_P' has a gentler stop that overshoots it: ASB2
    (Algorithm 2) or an ASB1 at ``stop_alpha < 1`` rejects it at every step
    near the limit, a chatter the paper's compatible joint constraints exist to
    avoid (Sect. 4.5.1: with them "the only remaining constraint to check ... is
    F_O"). Under-estimated capabilities for the control law is Algorithm 2's
    design (Sect. 4.5.2).
    """
    return position_deceleration(self.mode, self.stop_alpha, self.alpha)

  @property
  def position_rule(self) -> str:
    if self.position is not None:
      return self.position
    return "naive" if self.mode == "naive" else "compatible"

  def replace(self, **changes) -> "ControllerConfig":
    return dataclasses.replace(self, **changes)
