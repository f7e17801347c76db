"""Labels of an arm-wide e-state map (Sect. 2.3, Fig. 3), from ASB verdicts.

An arm cell is first checked now (the e-state constraints (10)-(13) and the
clearance e_c of (17), Sect. 5.1.2), then by the maximum-deceleration stops of
the ASB (Sect. 4.5): ASB1 (full deceleration) and, when ``alpha`` is given,
ASB2 (deceleration scaled by ``alpha``). The label says which.

Inner approximation: with obstacles, a cell that the maximum-deceleration stop
does not certify may still be viable under another control sequence (steering
away instead of braking straight), so "not certified" cells contain the IVS
set but are not the set itself; the certified cells are a subset of the
viable ones. Without obstacles (joint limits only) the maximum deceleration is
optimal and the labels coincide with the 1-joint closed form
(:func:`jaxsafe.sweep.sweep_joint`).
"""

from __future__ import annotations

import enum

import jax.numpy as jnp
import numpy as np

from jaxsafe.asb import Reason

__all__ = ["ArmRegion", "ARM_LABEL_NAMES", "ARM_LABEL_TEXT", "arm_label_text", "reason_label_table",
           "initial_collision_label", "with_asb2_verdict", "CERTIFIED_LABELS", "VIOLATING_LABELS"]


class ArmRegion(enum.IntEnum):
  """What an arm grid cell is (``ArmSweepResult.label``, int8)."""

  VIOLATING_POSITION = 0
  """A joint is outside its physical position limits q_min, q_max now (10)-(11)."""
  VIOLATING_VELOCITY = 1
  """A joint velocity is outside [v_min, v_max] now (12)-(13)."""
  VIOLATING_COLLISION = 2
  """A robot geom penetrates an environment geom now (signed distance < 0)."""
  VIOLATING_SELF_COLLISION = 3
  """Two robot geoms penetrate, or are closer than the self clearance, now
  (when the scene checks self pairs)."""
  VIOLATING_ENVELOPE = 4
  """Inside the physical limits but inside an envelope now: a joint within e_j of
  its limit (Sect. 5.1.2) or an environment pair closer than the clearance e_c
  (but nothing penetrating)."""
  STOP_LEAVES_LIMITS = 5
  """Instant-safe, but the maximum-deceleration stop leaves the controller
  position limits: an IVS of the joint limits (exact, (32) is optimal)."""
  STOP_COLLIDES = 6
  """Instant-safe, but the maximum-deceleration stop comes closer than e_c to
  an obstacle: not certified (inner approximation; another control might
  avoid it)."""
  UNDECIDED = 7
  """The certified check ran out of budget (or met a non-finite value):
  not certified, not known to be unsafe."""
  CERTIFIED = 8
  """The ASB1 stop is certified safe in continuous time (and the ASB2 stop
  too when alpha is given): viable."""
  ASB1_ONLY = 9
  """alpha given: the ASB1 stop is certified, the ASB2 one is not (viable,
  but the mixable ASB of Algorithm 2 is not available)."""
  ASB2_ONLY = 10
  """alpha given: only the reduced-deceleration ASB2 stop is certified (viable)."""


ARM_LABEL_NAMES = tuple(r.name.lower() for r in ArmRegion)

# Short legend texts, indexed by ArmRegion.
ARM_LABEL_TEXT = (
    "violating now: joint position",
    "violating now: joint velocity",
    "violating now: collision",
    "violating now: self-collision",
    "violating now: envelope (e_j or e_c)",
    "stop (32) leaves the joint limits (IVS)",
    "stop (32) collides: not certified",
    "undecided (budget)",
    "certified safe (ASB1)",
    "certified by ASB1 only",
    "certified by ASB2 only",
)


def arm_label_text(region: int, with_asb2: bool = False) -> str:
  """Legend text of a region; ``with_asb2`` (the map was made with alpha):
  CERTIFIED then means both stops are certified."""
  if with_asb2 and region == ArmRegion.CERTIFIED:
    return "certified safe (ASB1 and ASB2)"
  return ARM_LABEL_TEXT[region]


CERTIFIED_LABELS = (ArmRegion.CERTIFIED, ArmRegion.ASB1_ONLY, ArmRegion.ASB2_ONLY)
VIOLATING_LABELS = tuple(ArmRegion(i) for i in range(5))

# ASB reasons, by name (reasons the ASB may add later map here when named so;
# any other code is UNDECIDED, never certified).
_BY_REASON_NAME = {
    "SAFE": ArmRegion.CERTIFIED,
    "NON_FINITE_INPUT": ArmRegion.UNDECIDED,
    "INITIAL_POSITION_LIMIT": ArmRegion.VIOLATING_POSITION,   # split off: envelope
    "INITIAL_VELOCITY_LIMIT": ArmRegion.VIOLATING_VELOCITY,
    "INITIAL_COLLISION": ArmRegion.VIOLATING_COLLISION,       # split: initial_collision_label
    "POSITION_LIMIT": ArmRegion.STOP_LEAVES_LIMITS,
    "COLLISION": ArmRegion.STOP_COLLIDES,
    "UNDECIDED": ArmRegion.UNDECIDED,
    "HORIZON_EXCEEDED": ArmRegion.UNDECIDED,
    "NON_FINITE_DISTANCE": ArmRegion.UNDECIDED,
}


def reason_label_table() -> jnp.ndarray:
  """int8 table ``label = table[reason]`` over every :class:`Reason` code."""
  size = max(int(r) for r in Reason) + 1
  table = np.full(size, int(ArmRegion.UNDECIDED), np.int8)
  for r in Reason:
    table[int(r)] = int(_BY_REASON_NAME.get(r.name, ArmRegion.UNDECIDED))
  return jnp.asarray(table)


def initial_collision_label(scene, min_distance, min_distance_pair, violation_pair):
  """(B,) int8 label of cells whose start is an initial collision (reason INITIAL_COLLISION).

  A penetration now (the smallest distance < 0) is a collision with the
  environment or a self-collision, by the pair that penetrates; otherwise the
  violated pair (the one past its own clearance, ``AsbResult.violation_pair``)
  is an environment pair inside e_c (VIOLATING_ENVELOPE) or a self pair inside
  the self clearance (VIOLATING_SELF_COLLISION).
  """
  is_self = jnp.asarray(np.asarray(scene.pair_is_self, bool))
  pair_is_self = lambda p: is_self[jnp.maximum(p, 0)]
  penetration = jnp.where(pair_is_self(min_distance_pair), ArmRegion.VIOLATING_SELF_COLLISION,
                          ArmRegion.VIOLATING_COLLISION)
  within = jnp.where(pair_is_self(violation_pair), ArmRegion.VIOLATING_SELF_COLLISION,
                     ArmRegion.VIOLATING_ENVELOPE)
  return jnp.where(min_distance < 0, penetration, within).astype(jnp.int8)


def with_asb2_verdict(asb1_label, asb1_safe, asb2_safe):
  """The label once the ASB2 stop (accelerations scaled by alpha, Sect. 4.5.2) is known.

  Both stops certified: the ASB1 label (CERTIFIED); only one certified:
  ASB1_ONLY or ASB2_ONLY; neither: the ASB1 label (why ASB1 failed).

  Args:
    asb1_label: (B,) int8 labels from the ASB1 verdict.
    asb1_safe: (B,) bool, the ASB1 stop is certified.
    asb2_safe: (B,) bool, the ASB2 stop is certified.

  Returns:
    (B,) int8 labels.
  """
  only1 = jnp.int8(ArmRegion.ASB1_ONLY)
  only2 = jnp.int8(ArmRegion.ASB2_ONLY)
  return jnp.where(asb1_safe & ~asb2_safe, only1,
                   jnp.where(~asb1_safe & asb2_safe, only2, asb1_label)).astype(jnp.int8)
