"""E-state constraints (10)-(15) and joint control constraints at the velocity level.

Every joint control constraint of Rubrecht et al. (2012) is a box on the next
command ``qdot(k+1)``:

* ``F_P``  naive position bound (18)-(19): ``(q_m - q)/dt <= qdot(k+1) <= (q_M - q)/dt``;
* ``F_V``  velocity bound (20)-(21): ``v_min <= qdot(k+1) <= v_max``;
* ``F_A``  acceleration bound (23)-(24): ``qdot + a_min dt <= qdot(k+1) <= qdot + a_max dt``;
* ``F_P'`` compatible position bound (26)-(29), which keeps the distance to the
  limit larger than the distance needed to stop.

:func:`joint_command_bounds` intersects them into one box ``(lb, ub)``;
:func:`joint_constraints` returns the same box as a :class:`ControlConstraints`,
the form the obstacle rows F_O (22) and smooth-avoidance rows F_C (36) take too.

Note on (27): as printed it pairs ``J_{c_i^-}`` (i.e. ``-qdot(k+1) <= ...``)
with an expression that is already a *lower* bound on ``qdot(k+1)``. Mirroring
(26) (``q -> -q``, ``q_M -> -q_m``, ``a_m -> -a_M``) gives::

    qdot(k+1) >= ((q_m - q) - 1/2 (s_2^2 - s_2) a_M dt^2) / ((s_2 + 1) dt)

with ``s_2`` from (29); ``tests/test_constraints.py`` checks it against the
mirrored upper bound and against Proposition 4.

All functions are written for one state of ``n`` joints; ``vmap`` for batches.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.limits import JointLimits
from jaxsafe.rounding import rounding_safe_limits, sum_rounding_bound

__all__ = [
    "ESTATE_CONSTRAINTS",
    "EStateCheck",
    "estate_check",
    "describe_violations",
    "naive_position_bounds",
    "compatible_position_bounds",
    "velocity_limit_bounds",
    "acceleration_bounds",
    "joint_command_bounds",
    "joint_constraints",
    "is_incompatible",
    "ControlConstraints",
    "reduced_position_limits",
]

PositionRule = Literal["compatible", "naive"]
PastLimitRule = Literal["infeasible", "deny"]

# Row order of EStateCheck.margin, with the paper's equation numbers.
ESTATE_CONSTRAINTS = (
    "position_max (10)",
    "position_min (11)",
    "velocity_max (12)",
    "velocity_min (13)",
    "acceleration_max (14)",
    "acceleration_min (15)",
)


class EStateCheck(NamedTuple):
  """E-state constraints (10)-(15) evaluated on one e-state.

  Attributes:
    margin: (..., 6, n) constraint values ``g`` with ``g <= 0`` meaning satisfied,
      rows in the order of ``ESTATE_CONSTRAINTS``; positive entries are the
      amount of violation [rad, rad/s, rad/s^2].
    violated: (..., 6, n) bool; NaN margins count as violated.
    instant_safe: (...) bool, all constraints satisfied (Sect. 2.2).
  """

  margin: jax.Array
  violated: jax.Array
  instant_safe: jax.Array


def estate_check(limits: JointLimits, q, qdot, qddot=None,
                 use_envelope: bool = False) -> EStateCheck:
  """Evaluates (10)-(15) on one e-state.

  Args:
    limits: joint limits.
    q: (..., n) joint positions [rad]; leading batch axes broadcast.
    qdot: (..., n) joint velocities [rad/s].
    qddot: optional (..., n) joint accelerations [rad/s^2]; when omitted the
      acceleration rows are -inf (not checked).
    use_envelope: check against the envelope-shrunk position limits.

  Returns:
    :class:`EStateCheck`.
  """
  validation.boolean("use_envelope", use_envelope, "estate_check")
  dtype = limits.dtype
  q = validation.joint_vector("q", q, limits.n, dtype, batched=True, who="estate_check")
  qdot = validation.joint_vector("qdot", qdot, limits.n, dtype, batched=True, who="estate_check")
  if qddot is not None:
    qddot = validation.joint_vector("qddot", qddot, limits.n, dtype, batched=True,
                                    who="estate_check")
  validation.broadcastable("estate_check", q=q, qdot=qdot, qddot=qddot)
  if use_envelope:
    q_min, q_max = limits.controller_position_limits()
  else:
    q_min, q_max = limits.q_min, limits.q_max
  if qddot is None:
    acc_max = acc_min = jnp.full_like(q, -jnp.inf)
  else:
    acc_max, acc_min = qddot - limits.a_max, limits.a_min - qddot
  margin = jnp.stack(jnp.broadcast_arrays(
      q - q_max,
      q_min - q,
      qdot - limits.v_max,
      limits.v_min - qdot,
      acc_max,
      acc_min,
  ), axis=-2)
  violated = ~(margin <= 0)
  return EStateCheck(margin, violated, ~jnp.any(violated, axis=(-2, -1)))


def describe_violations(limits: JointLimits, check: EStateCheck) -> list[str]:
  """Readable list of the violated constraints of one e-state (not jit-able).

  Example: ``["position_max (10) on joint 'elbow' by 0.031"]``.
  """
  margin = np.asarray(check.margin)
  if margin.ndim != 2:
    raise ValueError(f"describe_violations takes one e-state, got margins of shape {margin.shape}")
  out = []
  for row, col in zip(*np.nonzero(np.asarray(check.violated))):
    amount = margin[row, col]
    how = "by a non-finite amount" if not np.isfinite(amount) else f"by {amount:.6g}"
    out.append(f"{ESTATE_CONSTRAINTS[row]} on joint {limits.names[col]!r} {how}")
  return out


def naive_position_bounds(q, q_min, q_max, dt):
  """Naive position control constraint F_P, (18)-(19)."""
  return (q_min - q) / dt, (q_max - q) / dt


def _compatible_upper(distance, decel, dt):
  """(26) with (28), written with ``decel = -a_m > 0``, ``distance = q_M - q >= 0``.

  ``(D - 1/2 (s^2 - s) a_m dt^2) / ((s + 1) dt)`` with
  ``s = -sqrt(-2 a_m D) / (a_m dt) = sqrt(2 a D) / (a dt)``.
  """
  s = jnp.sqrt(2 * decel * distance) / (decel * dt)
  return (distance + 0.5 * (s**2 - s) * decel * dt**2) / ((s + 1) * dt)


def compatible_position_bounds(q, q_min, q_max, a_min, a_max, dt):
  """Compatible position control constraint F_P', (26)-(29).

  The upper bound is (26) with (28); the lower bound is (27) with (29) read as
  a lower bound on ``qdot(k+1)`` (see the module docstring). Positions past a
  limit give NaN for that side; :func:`joint_command_bounds` decides what they mean.

  Args:
    q: (n,) joint positions [rad].
    q_min, q_max: (n,) position limits [rad].
    a_min, a_max: (n,) acceleration limits, a_min < 0 < a_max [rad/s^2].
    dt: control period [s].

  Returns:
    (lb, ub), each (n,) [rad/s].
  """
  ub = _compatible_upper(q_max - q, -a_min, dt)
  lb = -_compatible_upper(q - q_min, a_max, dt)
  return lb, ub


def reduced_position_limits(limits: JointLimits, dt):
  """Asymptotic limits of F_P', (30): ``q_M' = q_M + a_m dt^2 / 8``.

  Computed on the controller (envelope-shrunk) limits.
  """
  q_min, q_max = limits.controller_position_limits()
  return q_min + limits.a_max * dt**2 / 8, q_max + limits.a_min * dt**2 / 8


def velocity_limit_bounds(limits: JointLimits):
  """Velocity control constraint F_V, (20)-(21)."""
  return limits.v_min, limits.v_max


def acceleration_bounds(limits: JointLimits, qdot, dt):
  """Acceleration control constraint F_A, (23)-(24)."""
  qdot = jnp.asarray(qdot, limits.dtype)
  return qdot + limits.a_min * dt, qdot + limits.a_max * dt


def joint_command_bounds(
    limits: JointLimits,
    q,
    qdot,
    dt,
    position: PositionRule = "compatible",
    past_limit: PastLimitRule = "infeasible",
    deceleration=1.0,
):
  """Per-joint box on the next command ``qdot(k+1)``: F_P (or F_P') ∩ F_V ∩ F_A.

  Position limits are the controller's, shrunk by the envelope (Sect. 5.1.2).

  Args:
    limits: joint limits.
    q: (n,) joint positions q(k) [rad].
    qdot: (n,) joint velocities qdot(k) [rad/s].
    dt: control period [s], > 0.
    position: ``"compatible"`` for F_P' (26)-(29), ``"naive"`` for F_P (18)-(19).
    past_limit: what a joint already past a controller position limit means.
      ``"infeasible"`` (default): its box is empty (lb = +inf, ub = -inf), so
      the state is reported by :func:`is_incompatible` and a QP using the box
      says infeasible. ``"deny"``: the paper's practical rule (Sect. 5.1.2),
      the violated limit becomes the current position,
      ``q_m <- min(q(k), q_m)`` and ``q_M <- max(q(k), q_M)``, so the joint
      may not go further but may come back.
    deceleration: scale in (0, 1] of the deceleration that F_P' (26)-(29) stays
      compatible with: the stop at ``deceleration * a_min/max`` from any state
      it admits ends inside the limits. 1: the robot's full deceleration (the
      paper); Algorithm 2 uses ASB2's ``alpha`` (Sect. 4.5.2: "deceleration
      predictions are based on under-estimated capabilities"), else ASB2
      rejects every command that approaches a limit at full deceleration.
      F_A keeps the full limits.

  Returns:
    (lb, ub), each (n,) [rad/s]. Where the constraints are incompatible (the
    condition (25) for naive F_P), ``lb > ub``. Non-finite input gives NaN
    bounds, which :func:`is_incompatible` reports. Position and velocity
    limits are nudged inward by a rounding bound (a few ulps) so that float32
    is conservative, see :func:`jaxsafe.rounding.rounding_safe_limits`.
  """
  if position not in ("compatible", "naive"):
    raise ValueError(
        f"joint_command_bounds: position must be 'compatible' or 'naive', got {position!r}")
  if past_limit not in ("infeasible", "deny"):
    raise ValueError(
        f"joint_command_bounds: past_limit must be 'infeasible' or 'deny', got {past_limit!r}")
  if validation.is_concrete(deceleration) and np.ndim(deceleration) == 0 and not (
      isinstance(deceleration, (bool, np.bool_))
      or not np.asarray(deceleration).dtype.kind in "iuf"
      or 0 < float(np.asarray(deceleration)) <= 1):
    raise ValueError(f"joint_command_bounds: deceleration must lie in (0, 1], got {deceleration!r}")
  dtype = limits.dtype
  # traced: NaN where invalid, so the bounds are NaN (incompatible)
  dt, deceleration = validation.stop_arguments("joint_command_bounds", dt, deceleration, dtype,
                                               alpha_name="deceleration", n=limits.n)
  q = validation.joint_vector("q", q, limits.n, dtype, who="joint_command_bounds")
  qdot = validation.joint_vector("qdot", qdot, limits.n, dtype, who="joint_command_bounds")
  q_min, q_max, v_min, v_max, a_min, a_max = rounding_safe_limits(limits, dt)
  # "past" against the limits themselves: q(k) is a measured input, and a joint
  # resting ON a limit (a slide at the end of its range, a home pose) may stay or
  # come back; only the constraints are built on the nudged limits
  on_min, on_max = limits.controller_position_limits()
  past_max = q > on_max
  past_min = q < on_min
  if past_limit == "deny":
    q_max = jnp.maximum(q, q_max)
    q_min = jnp.minimum(q, q_min)
  if position == "compatible":
    lb_p, ub_p = compatible_position_bounds(q, q_min, q_max, deceleration * a_min,
                                            deceleration * a_max, dt)
    # Between q_M' (30) and q_M exact arithmetic never goes, but rounding can
    # (float32 resolves ~1e-7 rad, a_m dt^2 / 8 is ~5e-7 rad at 2 ms): there
    # (26) would demand moving back at a speed (32) may not reach from rest.
    # Standing still stays admissible, which keeps F_P' ∩ F_A non-empty.
    ub_p = jnp.where(q <= on_max, jnp.maximum(ub_p, 0.0), ub_p)
    lb_p = jnp.where(q >= on_min, jnp.minimum(lb_p, 0.0), lb_p)
  else:
    lb_p, ub_p = naive_position_bounds(q, q_min, q_max, dt)
  # between a nudged limit and the limit itself (a few ulps; (26) is NaN there):
  # stand still or come back
  ub_p = jnp.where((q > q_max) & (q <= on_max), 0.0, ub_p)
  lb_p = jnp.where((q < q_min) & (q >= on_min), 0.0, lb_p)
  # F_A is not shrunk: the maximum-deceleration command (32) lies on it.
  lb_a, ub_a = acceleration_bounds(limits, qdot, dt)
  # jnp.maximum propagates NaN, so non-finite input keeps NaN bounds.
  lb = jnp.maximum(jnp.maximum(lb_p, v_min), lb_a)
  ub = jnp.minimum(jnp.minimum(ub_p, v_max), ub_a)
  if past_limit == "infeasible":
    past = past_max | past_min
    lb = jnp.where(past, jnp.inf, lb)
    ub = jnp.where(past, -jnp.inf, ub)
  return lb, ub


# The name README has always used; F_P' ∩ F_V ∩ F_A, not F_V alone.


def is_incompatible(lb, ub):
  """(n,) bool: the box is empty (``lb > ub``, e.g. condition (25)) or NaN."""
  return ~(lb <= ub)


class ControlConstraints(NamedTuple):
  """Control constraints on the next command ``x = qdot(k+1)``, (9): a box and rows.

  ``lb <= x <= ub`` and ``G x <= h``, the form the QP (2)-(3) takes. Every
  control constraint of the paper is one: F_P / F_P', F_V, F_A are boxes,
  F_O (22) and F_C (36) are rows. ``intersect`` stacks them without glue.

  Attributes:
    lb: (n,) lower bounds on qdot(k+1) [rad/s] (``-inf``: none).
    ub: (n,) upper bounds [rad/s] (``+inf``: none).
    G: (k, n) row Jacobians (k may be 0).
    h: (k,) row bounds [same units as ``G x``]; ``+inf`` disables a row.
  """

  lb: jax.Array
  ub: jax.Array
  G: jax.Array
  h: jax.Array

  @classmethod
  def from_box(cls, lb, ub) -> "ControlConstraints":
    """A box only (no rows)."""
    lb, ub = jnp.asarray(lb), jnp.asarray(ub)
    return cls(lb, ub, jnp.zeros((0, lb.shape[-1]), lb.dtype), jnp.zeros((0,), lb.dtype))

  @classmethod
  def from_rows(cls, G, h) -> "ControlConstraints":
    """Rows only (an unbounded box)."""
    G, h = jnp.asarray(G), jnp.asarray(h)
    n = G.shape[-1]
    return cls(jnp.full((n,), -jnp.inf, G.dtype), jnp.full((n,), jnp.inf, G.dtype), G, h)

  @property
  def num_rows(self) -> int:
    return self.G.shape[-2]

  def intersect(self, *others: "ControlConstraints") -> "ControlConstraints":
    """The intersection: the tightest box, all rows stacked in order."""
    lb, ub, G, h = self
    for o in others:
      lb, ub = jnp.maximum(lb, o.lb), jnp.minimum(ub, o.ub)
      G = jnp.concatenate([G, o.G], axis=-2)
      h = jnp.concatenate([h, o.h], axis=-1)
    return ControlConstraints(lb, ub, G, h)


def joint_constraints(
    limits: JointLimits,
    q,
    qdot,
    dt,
    position: PositionRule = "compatible",
    past_limit: PastLimitRule = "infeasible",
) -> ControlConstraints:
  """F_P (or F_P') ∩ F_V ∩ F_A on ``qdot(k+1)`` as a :class:`ControlConstraints` (no rows).

  The box of :func:`joint_command_bounds` (same arguments, same rules); intersect
  it with obstacle rows F_O (22) with ``.intersect(ControlConstraints.from_rows(G, h))``.
  """
  return ControlConstraints.from_box(*joint_command_bounds(
      limits, q, qdot, dt, position=position, past_limit=past_limit))
