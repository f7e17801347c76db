"""The fallback rule: where no admissible command exists, send the maximum deceleration (32).

A control step proposes a command (the operator's clip, the QP solution) and
checks it against the box ``[lb, ub]`` of F_P' ∩ F_V ∩ F_A. An empty box
(``lb > ub`` or NaN, :func:`jaxsafe.constraints.is_incompatible`) means no
command satisfies the joint control constraints: the physical acceleration
limits win and the command is the maximum-deceleration command (32), the
first element of the stop phi_ASB1 (Algorithm 1, Sect. 4.5). Elsewhere the
proposal is clipped to the box, so the command never leaves it.

The paper applies the stop to the whole robot (Algorithm 1, step 4.2): one
joint without an admissible command stops every joint (``per_joint=False``,
the default; :func:`jaxsafe.controller.control_law.project_command`). When the control
problem separates joint by joint (joint-only constraints and a diagonal task,
:func:`jaxsafe.controller.joint_loop.joint_closed_loop`) each joint is its own 1-joint
system and only the joints with an empty box stop (``per_joint=True``).

Written for one state of ``n`` joints; ``jax.vmap`` for batches.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxsafe.constraints import is_incompatible
from jaxsafe.deceleration import max_deceleration_command
from jaxsafe.limits import JointLimits

__all__ = ["command_or_stop"]


def command_or_stop(limits: JointLimits, qdot, dt, proposal, lb, ub, *, alpha=1.0,
                    per_joint: bool = False):
  """The proposal clipped to ``[lb, ub]``, or the stop (32) where the box is empty.

  Args:
    limits: joint limits.
    qdot: (n,) joint velocities qdot(k) [rad/s].
    dt: control period [s].
    proposal: (n,) proposed command qdot(k+1) [rad/s].
    lb, ub: (n,) the box of F_P' ∩ F_V ∩ F_A on qdot(k+1) [rad/s].
    alpha: deceleration scale of (32) (1 for ASB1).
    per_joint: stop only the joints with an empty box (a problem that
      separates per joint); default: any empty box stops all joints.

  Returns:
    (command, incompatible): command (n,) [rad/s], inside ``[lb, ub]`` where
    no stop is applied; the stop is unclipped (NaN for non-finite input).
    incompatible (n,) bool, the joints whose box is empty (whatever
    ``per_joint`` says).
  """
  shapes = {name: jnp.shape(x) for name, x in (("qdot", qdot), ("proposal", proposal),
                                                 ("lb", lb), ("ub", ub))}
  if len(set(shapes.values())) != 1 or not shapes["qdot"] or shapes["qdot"][-1] != limits.n:
    raise ValueError(f"command_or_stop: qdot, proposal, lb and ub must have the same shape "
                     f"(..., {limits.n}) (one entry per joint), got {shapes}")
  incompatible = is_incompatible(lb, ub)
  stop = incompatible if per_joint else jnp.broadcast_to(jnp.any(incompatible),
                                                         incompatible.shape)
  command = jnp.where(stop, max_deceleration_command(limits, qdot, dt, alpha),
                      jnp.clip(proposal, lb, ub))
  return command, incompatible
