"""What an ASB verdict is made of: reason codes, the result, and the checks around the distances.

A stop's verdict (:class:`AsbResult`) combines three parts: the start state
alone (:func:`prepare_candidate`: finite inputs, position (10)-(11) and
velocity (12)-(13) limits), the joint limits along the stop (closed form,
monotone joints under (32)), and the pair distances along the stop, which a
driver (``jaxsafe.asb.certified`` or ``jaxsafe.asb.sampled``) walks with
:func:`evaluate_pairs` and reports as a :class:`PairOutcome`.
:func:`finalize_result` merges them; whatever cannot be decided is not safe.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe import deceleration
from jaxsafe._loops import fixed_loop
from jaxsafe.limits import JointLimits
from jaxsafe.rounding import checked_position_limits
from jaxsafe.scene import Scene
from jaxsafe.scene import clearance as scene_clearance
from jaxsafe.scene import directional as scene_directional
from jaxsafe.scene import motion as scene_motion

__all__ = [
    "Reason",
    "REASON_NAMES",
    "AsbResult",
    "PairEvaluation",
    "CertifierStart",
    "certifier_start",
    "evaluate_pairs",
    "judge_pairs",
    "PairOutcome",
    "CandidateContext",
    "prepare_candidate",
    "finalize_result",
]


class Reason(enum.IntEnum):
  """Why a candidate is (not) safe. ``SAFE`` is the only safe code."""

  SAFE = 0
  NON_FINITE_INPUT = 1        # q, qdot, dt, alpha, clearance or limits not finite / invalid
  INITIAL_POSITION_LIMIT = 2  # q(0) outside the controller position limits
  INITIAL_VELOCITY_LIMIT = 3  # qdot(0) outside [v_min, v_max]
  INITIAL_COLLISION = 4       # a pair closer than the clearance at t = 0
  POSITION_LIMIT = 5          # a joint leaves its limits during the stop
  COLLISION = 6               # a pair closer than the clearance during the stop
  UNDECIDED = 7               # certified mode: budget exhausted / not certifiable
  HORIZON_EXCEEDED = 8        # sampled mode: the stop lasts longer than num_steps
  NON_FINITE_DISTANCE = 9     # a distance kernel returned NaN/inf
  TORQUE_LIMIT = 10           # the stop's torque bound leaves the actuators' range (asb.torque)


REASON_NAMES = tuple(r.name.lower() for r in Reason)


class AsbResult(NamedTuple):
  """Verdicts of a batch of B candidates (leading axis B; one candidate: none).

  Attributes:
    safe: (B,) bool, True only if the whole stop is certified safe.
    reason: (B,) int32 :class:`Reason` code.
    violation_time: (B,) time of the violation found [s] (inf if none). For
      collisions in certified mode, the first violation lies in
      ``(certified_until, violation_time]``.
    violation_pair: (B,) int32 index into ``scene.pairs`` of the colliding
      pair (-1 if none).
    violation_joint: (B,) int32 index of the joint leaving its limits (-1 if none).
    certified_until: (B,) time up to which the stop is known to be safe [s].
    min_distance: (B,) smallest signed pair distance evaluated along the stop
      [m] (certified mode: at the evaluated times only, an upper estimate of
      the continuous minimum, which is >= the smallest clearance whenever
      ``safe``: see ``min_margin`` for the margin to each pair's own; a
      negative value may understate the depth of a capsule-cylinder/box
      penetration, see ``jaxsafe.distance.geometry.geom_clearance``).
    min_distance_pair: (B,) int32 pair index of ``min_distance``.
    min_margin: (B,) smallest margin ``d_p - c_p`` evaluated along the stop
      [m], ``c_p`` the pair's clearance (e_c, or ``scene.self_clearance``
      for self pairs) plus the rounding ``tolerance``: >= 0 whenever ``safe``
      (unlike ``min_distance``, which a self pair may hold below e_c), negative
      at a violation (evaluated times only, like ``min_distance``).
    min_margin_pair: (B,) int32 pair index of ``min_margin``.
    stop_time: (B,) duration of the stop until rest [s].
    evaluations: (B,) int32 distance evaluations used (FK + all pairs each).
    undecided_pair: (B,) int32, for UNDECIDED: the pair that could not be
      certified (its bound below the clearance, or undecidable value), -1
      otherwise (or when not known).
    undecided_time: (B,) for UNDECIDED: the time [s] the walk was trying to
      certify up to from ``certified_until`` (inf otherwise).
  """

  safe: jax.Array
  reason: jax.Array
  violation_time: jax.Array
  violation_pair: jax.Array
  violation_joint: jax.Array
  certified_until: jax.Array
  min_distance: jax.Array
  min_distance_pair: jax.Array
  min_margin: jax.Array
  min_margin_pair: jax.Array
  stop_time: jax.Array
  evaluations: jax.Array
  undecided_pair: jax.Array
  undecided_time: jax.Array


# ------------------------------------------------------------ pair distances
class PairEvaluation(NamedTuple):
  """The pair values of one distance evaluation, judged against the clearance."""

  d: jax.Array          # (P,) distances [m], lower bounds where not exact
  dmin: jax.Array       # smallest exact distance [m]
  pmin: jax.Array       # its pair
  hit: jax.Array        # an exact distance < clearance: a real violation
  worst: jax.Array      # int32, the pair of the smallest margin d - clearance (on a
                        # hit, the deepest violation: with self pairs the clearances differ)
  margin: jax.Array     # that margin [m] (exact pairs; inf if none)
  unsure: jax.Array     # a lower bound < clearance (cannot decide this time)
  unsure_pair: jax.Array  # int32, of those pairs the one of the smallest margin (-1: none)
  lever: jax.Array | None = None  # (G, n) local motion levers at q (when asked for)
  # (selected (K,), g (K,), c (K, n)): directional terms at q (jaxsafe.scene.directional)
  directions: tuple | None = None


class CertifierStart(NamedTuple):
  """The values at a stop's start ``q(0)`` that the caller already has (a controller
  step's own clearance pass): they stand for the certifier's first evaluation,
  which still counts in ``evaluations``. Built by :func:`certifier_start`.

  Attributes:
    distance: (P,) clearance values at q(0) (``Scene.clearance_values`` with the
      check's ``exact_per_group``) [m].
    evaluated: (P,) bool, False where ``distance`` is a screening bound.
    lever: (G, n) local motion levers at q(0) (``jaxsafe.scene.motion.local_levers``).
    directions: ``(selected (K,), g (K,), c (K, n))``, the directional terms
      (``jaxsafe.scene.directional.directional_terms``) for the signs of the
      stop's start velocity; None: the first interval certified by the local
      bound alone.
  """

  distance: jax.Array
  evaluated: jax.Array
  lever: jax.Array
  directions: tuple | None = None


def certifier_start(scene: Scene, fk, distance, evaluated, normal=None,
                    sign=None) -> CertifierStart:
  """:class:`CertifierStart` from the forward kinematics ``fk``
  (``jaxsafe.scene.kinematics.RobotKinematics`` at q(0)) and the clearance values
  there; with ``sign`` (n,) (the signs of the stop's joint motions,
  ``jaxsafe.deceleration.stop_motion_signs``) and the pairs' ``normal`` (P, 3)
  also the directional terms."""
  lever = scene_motion.local_levers(scene.local_motion, *fk)
  directions = None
  if sign is not None:
    directions = tuple(scene_directional.directional_terms(scene.directional, *fk, normal,
                                                           distance, sign))
  return CertifierStart(distance, evaluated, lever, directions)


def evaluate_pairs(scene: Scene, q, c_eff, exact_per_group, levers: bool = False,
                   sign=None) -> PairEvaluation:
  """Pair values at one robot position ``q`` (n,) (:meth:`Scene.clearance_values`),
  judged by :func:`judge_pairs`; with ``levers`` also the local motion levers at ``q``,
  with ``sign`` (n,) (the signs of the joint motions ahead) also the directional terms."""
  if sign is not None:
    d, exact, lever, directions = scene_clearance.clearance_values_and_directions(
        scene, q, exact_per_group, sign)
    return judge_pairs(d, exact, c_eff, lever, directions)
  lever = None
  if levers:
    d, exact, lever = scene_clearance.clearance_values_and_levers(scene, q, exact_per_group)
  else:
    d, exact = scene.clearance_values(q, exact_per_group)
  return judge_pairs(d, exact, c_eff, lever)


def judge_pairs(d, exact, c_eff, lever=None, directions=None) -> PairEvaluation:
  """:class:`PairEvaluation` of pair values ``d`` (P,) against the clearance ``c_eff``.

  Evaluated values are exact (within rounding, never above) when positive; a
  negative one may be an upper bound of a deeper penetration (capsule axis
  inside a cylinder or box). So: evaluated and below ``c_eff`` is a real violation;
  a lower bound below ``c_eff`` is undecidable; and a negative value that is
  NOT below ``c_eff`` (only possible with a negative clearance) is not a lower
  bound either, hence undecidable too. ``exact``: (P,) bool, evaluated (not a
  screening bound).
  """
  d_exact = jnp.where(exact, d, jnp.inf)
  p = jnp.argmin(d_exact)
  below = d < c_eff
  # pairs are ranked by their margin: self pairs have their own clearance
  margin = d - c_eff
  margin_exact = jnp.where(exact, margin, jnp.inf)
  worst = jnp.argmin(margin_exact)
  unsure_mask = (below & ~exact) | (exact & ~below & (d < 0))
  unsure = jnp.any(unsure_mask)
  up = jnp.where(unsure, jnp.argmin(jnp.where(unsure_mask, margin, jnp.inf)), -1)
  return PairEvaluation(d, d_exact[p], p.astype(jnp.int32), jnp.any(below & exact),
                        worst.astype(jnp.int32), margin_exact[worst], unsure,
                        up.astype(jnp.int32), lever, directions)


class PairOutcome(NamedTuple):
  """What a distance driver found along ONE stop (joint limits aside)."""

  reason: jax.Array            # int32 Reason: SAFE, (INITIAL_)COLLISION, UNDECIDED, NON_FINITE_DISTANCE
  violation_time: jax.Array    # [s], inf if none
  violation_pair: jax.Array    # int32, -1 if none
  certified_until: jax.Array   # [s]
  min_distance: jax.Array      # [m], smallest exact distance evaluated
  min_distance_pair: jax.Array  # int32
  min_margin: jax.Array        # [m], smallest exact d - clearance evaluated (per pair's clearance)
  min_margin_pair: jax.Array   # int32
  evaluations: jax.Array       # int32
  undecided_pair: jax.Array    # int32, -1 if none / unknown
  undecided_time: jax.Array    # [s], the time being certified when undecided (inf if none)


# --------------------------------------------------------- start and joints
def _joint_limit_violation(limits, q0, qdot0, dt, alpha, k_end, lo, hi):
  """When a joint first leaves [lo, hi] during the stop (monotone q).

  The first step k already outside is found per joint; q is linear on
  [k - 1, k] (Sect. 2), so the exact crossing is ``k - 1 + (bound - q(k-1)) /
  (q(k) - q(k-1))`` (q(k-1) is inside: k is the first step outside, and the
  start is inside).

  Returns (violated bool, crossing time in steps (float), joint int).
  """
  prof = deceleration.stop_profile(limits, q0, qdot0, dt, alpha)
  q_end = prof.stop_position
  bad_end = (q_end < lo) | (q_end > hi)

  def out(k):
    qk, _ = deceleration.stop_state(limits, q0, qdot0, dt, k, alpha)
    return (qk < lo) | (qk > hi)

  # per-joint binary search for the first k in [1, k_end] with out(k)
  k_max = jnp.maximum(k_end, 1).astype(q0.dtype)
  lo_k = jnp.zeros_like(q0)              # known inside
  hi_k = jnp.full_like(q0, k_max)        # known outside where bad_end
  def body(_, c):
    a, b = c
    mid = jnp.floor((a + b) / 2)
    o = out(mid)
    return jnp.where(o, a, mid), jnp.where(o, mid, b)
  lo_k, hi_k = fixed_loop(32, body, (lo_k, hi_k))
  qa, _ = deceleration.stop_state(limits, q0, qdot0, dt, hi_k - 1, alpha)
  qb, _ = deceleration.stop_state(limits, q0, qdot0, dt, hi_k, alpha)
  bound = jnp.where(qb > hi, hi, lo)
  step = qb - qa
  frac = jnp.clip((bound - qa) / jnp.where(step == 0, 1.0, step), 0.0, 1.0)
  # a moving joint that starts ON its limit (in the few-ulp band outside the
  # nudged one) crosses at t = 0: the search then ends below step 1
  crossing = jnp.maximum((hi_k - 1) + frac, 0.0)
  first = jnp.where(bad_end, crossing, jnp.inf)
  joint = jnp.argmin(first)
  return bad_end.any(), first[joint], joint.astype(jnp.int32)


def _initial_checks(scene, limits, q, qdot, dt, alpha, clearance):
  """Reason code for the start state alone (before any distance).

  Invalid traced limits (``JointLimits.valid``), or position limits that leave
  the model range the motion bound relies on (``Scene.joint_travel_range``),
  are invalid input: concrete ones are refused before tracing.
  """
  travel = jnp.asarray(scene.joint_travel_range, limits.dtype)
  limits_ok = (limits.valid() & jnp.all(limits.q_min >= travel[:, 0])
               & jnp.all(limits.q_max <= travel[:, 1]))
  finite = (jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qdot)) & jnp.isfinite(dt)
            & (dt > 0) & jnp.isfinite(alpha) & (alpha > 0) & (alpha <= 1)
            & jnp.isfinite(clearance) & (clearance >= 0) & limits_ok)
  # q(0) is an input, not a rounded sum: the limits themselves (a joint may rest ON one)
  lo, hi = limits.controller_position_limits()
  pos_bad = jnp.any((q < lo) | (q > hi))
  vel_bad = jnp.any((qdot < limits.v_min) | (qdot > limits.v_max))
  reason = jnp.where(~finite, Reason.NON_FINITE_INPUT,
                     jnp.where(pos_bad, Reason.INITIAL_POSITION_LIMIT,
                               jnp.where(vel_bad, Reason.INITIAL_VELOCITY_LIMIT,
                                         Reason.SAFE)))
  return reason.astype(jnp.int32)


class CandidateContext(NamedTuple):
  """Per-candidate constants of a check (sanitised inputs and joint-limit results)."""

  q: jax.Array          # (n,) start position [rad] (sanitised)
  qdot: jax.Array       # (n,) [rad/s]
  dt: jax.Array         # [s]
  alpha: jax.Array
  c_eff: jax.Array      # clearance + tolerance [m]; (P,) per pair with self pairs
  ok0: jax.Array        # start state passes the input / limit checks
  reason0: jax.Array
  k_end: jax.Array      # steps until rest (float)
  tau_end: jax.Array    # steps to check collisions (up to a joint-limit crossing)
  jl_bad: jax.Array
  jl_time: jax.Array    # [s], the exact crossing
  jl_joint: jax.Array


def prepare_candidate(scene: Scene, limits: JointLimits, q, qdot, dt, alpha, clearance,
                      tolerance) -> CandidateContext:
  """Start-state checks and the joint limits along the stop of ONE candidate.

  Args:
    scene: the scene (its ``clearance`` when ``clearance`` is None).
    limits: joint limits; the start is checked against the controller limits
      (10)-(11) themselves (a joint may rest on one), the stop of each moving
      joint against them nudged inward by ``jaxsafe.rounding.checked_position_limits``.
    q: (n,) start position [rad].
    qdot: (n,) start velocity [rad/s].
    dt: control period [s].
    alpha: deceleration scale in (0, 1] (ASB2, Sect. 4.5.2).
    clearance: e_c [m] or None, for the environment pairs (self pairs:
      ``scene.self_clearance``).
    tolerance: extra distance margin [m] or None (0 in float64, 1e-5 m in float32).

  Returns:
    The :class:`CandidateContext`; rejected inputs are replaced by harmless
    ones (``ok0`` False) so that the closed forms stay finite.
  """
  dtype = limits.dtype
  q = jnp.asarray(q, dtype)
  qdot = jnp.asarray(qdot, dtype)
  dt = jnp.asarray(dt, dtype)
  alpha = jnp.asarray(alpha, dtype)
  clearance = jnp.asarray(scene.clearance if clearance is None else clearance, dtype)
  if tolerance is None:
    tolerance = 0.0 if dtype == jnp.float64 else 1e-5
  reason0 = _initial_checks(scene, limits, q, qdot, dt, alpha, clearance)
  ok0 = reason0 == Reason.SAFE
  # sanitise so that the closed forms below stay finite for rejected inputs
  q_s = jnp.where(ok0, q, 0.5 * (limits.q_min + limits.q_max))
  qdot_s = jnp.where(ok0, qdot, 0.0)
  dt_s = jnp.where(ok0, dt, 1.0)
  alpha_s = jnp.where(ok0, alpha, 1.0)
  steps = deceleration.stop_steps(limits, qdot_s, dt_s, alpha_s)
  k_end = jnp.max(steps).astype(dtype)
  # nudged for the joints that move (their stop positions are rounded sums);
  # a joint at rest stays exactly at q(0), checked above against the limits
  lo_c, hi_c = checked_position_limits(limits)
  lo_t, hi_t = limits.controller_position_limits()
  still = qdot_s == 0
  lo, hi = jnp.where(still, lo_t, lo_c), jnp.where(still, hi_t, hi_c)
  jl_bad, jl_step, jl_joint = _joint_limit_violation(limits, q_s, qdot_s, dt_s, alpha_s,
                                                     k_end, lo, hi)
  jl_step = jl_step.astype(dtype)
  tau_end = jnp.where(jl_bad, jl_step, k_end)
  c_eff = clearance + tolerance
  if scene.pair_is_self.any():  # self pairs keep scene.self_clearance
    c_eff = jnp.where(jnp.asarray(scene.pair_is_self),
                      jnp.asarray(scene.self_clearance, dtype) + tolerance, c_eff)
  return CandidateContext(q_s, qdot_s, dt_s, alpha_s, jnp.where(ok0, c_eff, 0.0),
                          ok0, reason0, k_end, tau_end, jl_bad,
                          jnp.where(jl_bad, jl_step * dt_s, jnp.inf), jl_joint)


# ------------------------------------------------------------------ verdict
def finalize_result(ctx: CandidateContext, pairs: PairOutcome, mode: str,
                    num_steps: int | None) -> AsbResult:
  """The verdict of ONE candidate: start checks, joint limits and pair outcome merged.

  The first violation in time is reported. The pairs are only walked up to
  the joint-limit crossing (``ctx.tau_end``), so a collision found is never
  later than it; the joint limit is the reason only when the pairs are
  certified (sampled: clear at every sample) up to the crossing. A walk that
  stops short of it (UNDECIDED, non-finite distance) stays that: the stop may
  collide before reaching the limit. In sampled mode a stop longer than
  ``num_steps`` samples is not safe.
  """
  c_reason, c_time, c_pair = pairs.reason, pairs.violation_time, pairs.violation_pair
  stop_time = ctx.k_end * ctx.dt
  use_jl = ctx.jl_bad & (c_reason == Reason.SAFE)
  reason = jnp.where(use_jl, Reason.POSITION_LIMIT, c_reason)
  if mode == "sampled":
    reason = jnp.where((reason == Reason.SAFE) & (ctx.k_end > num_steps),
                       Reason.HORIZON_EXCEEDED, reason)
  reason = jnp.where(ctx.ok0, reason, ctx.reason0).astype(jnp.int32)
  safe = reason == Reason.SAFE
  definite = ((reason == Reason.COLLISION) | (reason == Reason.INITIAL_COLLISION)
              | (reason == Reason.POSITION_LIMIT))
  vtime = jnp.where(use_jl, ctx.jl_time, c_time)
  vtime = jnp.where(definite, vtime, jnp.inf)
  vtime = jnp.where(reason == Reason.INITIAL_COLLISION, 0.0, vtime)
  vpair = jnp.where((reason == Reason.COLLISION) | (reason == Reason.INITIAL_COLLISION),
                    c_pair, -1).astype(jnp.int32)
  vjoint = jnp.where(reason == Reason.POSITION_LIMIT, ctx.jl_joint, -1).astype(jnp.int32)
  cert_until = jnp.where(safe, stop_time,
                         jnp.minimum(pairs.certified_until,
                                     jnp.where(use_jl, ctx.jl_time, jnp.inf)))
  cert_until = jnp.where(ctx.ok0, cert_until, 0.0)
  return AsbResult(
      safe=safe, reason=reason, violation_time=vtime, violation_pair=vpair,
      violation_joint=vjoint, certified_until=cert_until,
      min_distance=jnp.where(ctx.ok0, pairs.min_distance, jnp.nan),
      min_distance_pair=jnp.where(ctx.ok0, pairs.min_distance_pair, -1).astype(jnp.int32),
      min_margin=jnp.where(ctx.ok0, pairs.min_margin, jnp.nan),
      min_margin_pair=jnp.where(ctx.ok0, pairs.min_margin_pair, -1).astype(jnp.int32),
      stop_time=jnp.where(ctx.ok0, stop_time, jnp.nan),
      evaluations=jnp.where(ctx.ok0, pairs.evaluations, 0).astype(jnp.int32),
      undecided_pair=jnp.where(reason == Reason.UNDECIDED, pairs.undecided_pair,
                               -1).astype(jnp.int32),
      undecided_time=jnp.where(reason == Reason.UNDECIDED, pairs.undecided_time, jnp.inf))
