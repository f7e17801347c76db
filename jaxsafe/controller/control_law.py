"""The control law (2)-(3) of Rubrecht et al. (2012) as one differentiable call.

At each control step the next joint velocity command ``qdot(k+1)`` is the
damped least-squares solution closest to the desired task velocity under the
control constraints::

    min  1/2 |J_T qdot - xdot_des|^2 + 1/2 lambda |qdot|^2              (2)
    s.t. lb <= qdot <= ub        F_P' (26)-(29), F_V (20)-(21), F_A (23)-(24)
         G_O qdot <= h_O         F_O (22): J_AB qdot <= d_AB / dt
         G_C qdot <= h_C         F_C (36): smooth avoidance (SAT), optional   (3)

The box comes from :func:`jaxsafe.constraints.joint_command_bounds`. Following
Algorithm 2 (Sect. 4.5.2), the smooth-avoidance rows F_C are a desired
behaviour, not a safety constraint: when the maximum-deceleration command
(32) violates them they are dropped for this step (or, on request, loosened
just enough to stay compatible: :func:`smooth_rows_for_step`). When the QP has no
solution the command is the maximum-deceleration command (32), clipped to
the box; the status says so. The returned command is always inside
``[lb, ub]`` unless the box itself is empty (status ``INCOMPATIBLE_BOX``:
the state is not safe): then every joint gets (32), the fallback rule of
:mod:`jaxsafe.controller.fallback` as Algorithm 1 applies it.

Written for ONE state; ``jax.vmap`` it over batches of states.
"""

from __future__ import annotations

import enum
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

import numpy as np

from jaxsafe import validation
from jaxsafe.constraints import ControlConstraints, joint_command_bounds
from jaxsafe.deceleration import max_deceleration_command
from jaxsafe.controller.fallback import command_or_stop
from jaxsafe.limits import JointLimits
from jaxsafe.qp import QPSolution, QPStatus, solve_least_squares

__all__ = ["CommandStatus", "CommandResult", "SOLVED_STATUSES", "SMOOTH_POLICIES", "command_solved",
           "smooth_rows_for_step", "project_command"]


class CommandStatus(enum.IntEnum):
  """What :func:`project_command` did (``CommandResult.status``, int32)."""

  SOLVED = 0
  """The QP with every given row was solved; the command is its solution."""
  SOLVED_WITHOUT_SMOOTH_ROWS = 1
  """The maximum-deceleration command violated the smooth-avoidance rows F_C
  (36), so they were dropped (Algorithm 2) and the QP was solved without them."""
  FALLBACK_DECELERATION = 2
  """The QP was not solved (``qp.status`` says why: infeasible obstacle rows,
  not converged, singular without damping, ...). The command is the
  maximum-deceleration command (32) clipped to ``[lb, ub]``."""
  INCOMPATIBLE_BOX = 3
  """Some joint has an empty box (``lb > ub``) or a non-finite bound: no
  admissible command exists, the state is NOT safe. The command is the
  maximum-deceleration command (32), unclipped (NaN for non-finite input)."""
  SOLVED_WITH_RELAXED_SMOOTH_ROWS = 4
  """``smooth_policy="relax"``: the maximum-deceleration command violated some
  F_C rows, so those were loosened to what an admissible witness command
  reaches (:func:`smooth_rows_for_step`) and the QP was solved with them."""


SOLVED_STATUSES = (CommandStatus.SOLVED, CommandStatus.SOLVED_WITHOUT_SMOOTH_ROWS,
                   CommandStatus.SOLVED_WITH_RELAXED_SMOOTH_ROWS)
SMOOTH_POLICIES = ("drop", "relax")


def command_solved(status) -> jax.Array:
  """bool: ``status`` says the command is the QP's solution (not a fallback)."""
  status = jnp.asarray(status)
  return functools.reduce(jnp.logical_or, [status == s for s in SOLVED_STATUSES])


class CommandResult(NamedTuple):
  """Result of one control step.

  Attributes:
    command: (n,) next joint velocity command qdot(k+1) [rad/s].
    status: int32, a :class:`CommandStatus`.
    qp: the :class:`jaxsafe.qp.QPSolution` of the control QP.
    lb, ub: (n,) the box on qdot(k+1) [rad/s] used.
    rows_satisfied: bool, the command satisfies the obstacle rows F_O (22)
      (always True without them); a fallback command need not, since F_O and
      F_A can be incompatible (Proposition 5): the caller's ASB must act.
    smooth_rows_used: bool, the F_C rows were part of the QP (as given, or
      loosened under ``smooth_policy="relax"``).
  """

  command: jax.Array
  status: jax.Array
  qp: QPSolution
  lb: jax.Array
  ub: jax.Array
  rows_satisfied: jax.Array
  smooth_rows_used: jax.Array


def smooth_rows_for_step(G_c, h_c, qdec, qdot, lb, ub, policy: str = "drop"):
  """The F_C rows (36) this step's QP uses, and whether (32) satisfies them as given.

  Algorithm 2 keeps F_C only when the maximum-deceleration command ``qdec``
  (32) satisfies every row: a sufficient test of compatibility with the joint
  box (Sect. 4.5.2). ``policy``:

  * ``"drop"`` (the paper): otherwise every row gets ``h = +inf`` for this step.
  * ``"relax"``: otherwise each row is loosened only as far as one admissible
    witness command ``w`` needs, ``h' = max(h, G w)``. ``w`` is ``qdec`` or the
    current velocity ``qdot(k)`` (when it lies in the box), whichever violates
    the rows less. ``w`` is in the box (``qdec`` wherever the box is
    compatible, F_P' (26)-(29)) and satisfies every loosened row, so F_C
    stays compatible with the box by construction; a row that either
    witness satisfies is unchanged; and the approach speed along a loosened
    row can never exceed both the braking command's and the current one's.
    Dropping lets the task spend the ASB2 margin approaching until the
    envelope e_c, where the controller alternates between the task and the
    stop at every step (experiment 3 chatter); loosening keeps the SAT
    shaping the arrival and the robot settles near d_s instead.

  Returns:
    ``(h, compatible)``: the row bounds to use, and the paper's test (bool).
  """
  if policy not in SMOOTH_POLICIES:
    raise ValueError(f"smooth_policy must be one of {SMOOTH_POLICIES}, got {policy!r}")
  if G_c.shape[0] == 0:
    return h_c, jnp.asarray(True)
  compatible = jnp.all(G_c @ qdec <= h_c)
  if policy == "drop":
    return jnp.where(compatible, h_c, jnp.inf), compatible
  qdot = jnp.asarray(qdot, h_c.dtype)
  now_admissible = jnp.all((qdot >= lb) & (qdot <= ub))
  excess_dec = jnp.max(G_c @ qdec - h_c)
  excess_now = jnp.where(now_admissible, jnp.max(G_c @ qdot - h_c), jnp.inf)
  witness = jnp.where(excess_now < excess_dec, qdot, qdec)
  return jnp.maximum(h_c, G_c @ witness), compatible


def _rows(rows, n, dtype, name):
  """(G, h) from a ``(G, h)`` pair or the rows of a :class:`ControlConstraints`."""
  if rows is None:
    return jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype)
  if isinstance(rows, ControlConstraints):
    # The joint box comes from the limits; a box here would be dropped unseen.
    box = (rows.lb, rows.ub)
    if all(validation.is_concrete(b) for b in box) and (
        np.any(np.isfinite(np.asarray(rows.lb))) or np.any(np.isfinite(np.asarray(rows.ub)))):
      raise ValueError(
          f"project_command: {name} must be rows only (ControlConstraints.from_rows); "
          "the joint box comes from the limits")
    rows = (rows.G, rows.h)
  G, h = rows
  G = jnp.asarray(G, dtype)
  h = jnp.asarray(h, dtype)
  if G.ndim != 2 or G.shape[1] != n or h.shape != (G.shape[0],):
    raise ValueError(
        f"project_command: {name} must be (G (k, {n}), h (k,)), got shapes "
        f"{G.shape} and {h.shape}")
  return G, h


def project_command(
    limits: JointLimits,
    q,
    qdot,
    dt,
    jacobian,
    desired_velocity,
    damping,
    obstacle_rows=None,
    smooth_rows=None,
    *,
    position: str = "compatible",
    past_limit: str = "infeasible",
    alpha: float = 1.0,
    max_iter: int | None = None,
    smooth_policy: str = "drop",
    position_deceleration: float = 1.0,
) -> CommandResult:
  """One step of the control law (2)-(3): the safe command closest to the task.

  Args:
    limits: joint limits of the n joints.
    q: (n,) joint positions q(k) [rad].
    qdot: (n,) joint velocities qdot(k) [rad/s].
    dt: control period [s].
    jacobian: (m, n) task Jacobian J_T(q(k)).
    desired_velocity: (m,) desired task velocity xdot_des(k+1).
    damping: scalar lambda >= 0 [same units as J^T J]; differentiable. With
      a redundant or singular J_T, ``damping > 0`` is needed.
    obstacle_rows: optional ``(G, h)``, G (k, n), h (k,), or a rows-only
      :class:`jaxsafe.constraints.ControlConstraints` (``from_rows``): F_O
      (22) rows ``J_AB qdot <= d_AB / dt``, one per robot body; ``h = +inf``
      disables a row. Hard constraints.
    smooth_rows: optional ``(G, h)`` or rows-only ControlConstraints: F_C (36)
      rows (SAT), dropped (``smooth_policy="drop"``, Algorithm 2) or loosened
      (``"relax"``) for this step when the maximum-deceleration command
      violates one of them: :func:`smooth_rows_for_step`.
    position, past_limit: passed to :func:`jaxsafe.constraints.joint_command_bounds`.
    alpha: deceleration scale of the fallback command (32) (1 for ASB1).
    max_iter: iteration budget of the QP (default of :func:`jaxsafe.qp.solve_qp`).
    smooth_policy: ``"drop"`` or ``"relax"``, see :func:`smooth_rows_for_step`.
    position_deceleration: the deceleration scale F_P' stays compatible with
      (``deceleration`` of :func:`jaxsafe.constraints.joint_command_bounds`).

  Returns:
    :class:`CommandResult`. ``command`` is differentiable (with respect to
    the Jacobian, the desired velocity, the damping, the state and the rows).
  """
  dtype = limits.dtype
  n = limits.q_min.shape[0]
  J = jnp.asarray(jacobian, dtype)
  xdot_des = jnp.asarray(desired_velocity, dtype)
  if J.ndim != 2 or J.shape[1] != n or xdot_des.shape != (J.shape[0],):
    raise ValueError(
        f"project_command: jacobian must be (m, {n}) and desired_velocity (m,), got "
        f"{J.shape} and {xdot_des.shape}")
  G_o, h_o = _rows(obstacle_rows, n, dtype, "obstacle_rows")
  G_c, h_c = _rows(smooth_rows, n, dtype, "smooth_rows")

  lb, ub = joint_command_bounds(limits, q, qdot, dt, position=position, past_limit=past_limit,
                                deceleration=position_deceleration)
  qdec = max_deceleration_command(limits, qdot, dt, alpha)

  h_c, smooth_ok = smooth_rows_for_step(G_c, h_c, qdec, qdot, lb, ub, smooth_policy)
  G = jnp.concatenate([G_o, G_c], axis=0)
  h = jnp.concatenate([h_o, h_c], axis=0)
  qp = solve_least_squares(J, xdot_des, lb, ub, damping, G, h, max_iter=max_iter)
  solved = qp.status == QPStatus.SOLVED

  # Unsolved: propose (32). The rule clips the proposal to the box (the QP
  # solution is exact at active bounds, the clip guards rounding of free
  # variables in float32) and stops all joints where some box is empty.
  proposal = jnp.where(solved, jnp.nan_to_num(qp.x), qdec)
  command, incompatible = command_or_stop(limits, qdot, dt, proposal, lb, ub, alpha=alpha)
  box_empty = jnp.any(incompatible)
  status = jnp.where(
      box_empty, CommandStatus.INCOMPATIBLE_BOX,
      jnp.where(~solved, CommandStatus.FALLBACK_DECELERATION,
                jnp.where(smooth_ok | (G_c.shape[0] == 0), CommandStatus.SOLVED,
                          CommandStatus.SOLVED_WITH_RELAXED_SMOOTH_ROWS
                          if smooth_policy == "relax"
                          else CommandStatus.SOLVED_WITHOUT_SMOOTH_ROWS))).astype(jnp.int32)
  if G_o.shape[0]:
    # A check tolerance, not a safety margin: an active row holds with
    # equality up to the rounding of G x (n products), so a strict test would
    # report a solved command as violating its row.
    scale = jnp.sqrt(jnp.sum(G_o * G_o, axis=1)) * jnp.max(jnp.abs(command)) + jnp.abs(h_o)
    tol = 100 * jnp.finfo(dtype).eps * scale
    rows_satisfied = jnp.all(G_o @ command <= h_o + tol)
  else:
    rows_satisfied = jnp.asarray(True)
  return CommandResult(command=command, status=status, qp=qp, lb=lb, ub=ub,
                       rows_satisfied=rows_satisfied,
                       smooth_rows_used=((smooth_ok | (smooth_policy == "relax"))
                                         & (G_c.shape[0] > 0)))
