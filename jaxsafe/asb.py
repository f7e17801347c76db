"""Batched Alternative-Safe-Behaviour check: does a maximum-deceleration stop stay safe?

For each candidate e-state ``(q, qdot)`` the robot is stopped by the maximum
joint deceleration (32): ASB1 (Sect. 4.5.1, Algorithm 1 step 3) with the full
accelerations, ASB2 (Sect. 4.5.2, Algorithm 2 step 3) with accelerations scaled
by ``alpha``. The stop is safe when, at every time until rest (and so forever,
the scene being static), the joints stay inside the controller position limits
(q_min + e_j, q_max - e_j) (10)-(11) and every (robot geom, environment geom)
pair stays at least ``clearance`` = e_c apart (17), Sect. 5.1.2.

Time model (Sect. 2): the command ``qdot(k+1)`` is held over ``[k dt, (k+1) dt]``,
so ``q(t)`` is piecewise linear; under (32) every joint moves monotonically
(its velocity never changes sign), which the certified mode relies on.

Two modes:

* ``mode="certified"`` (default) -- continuous-time, Definition 2 (validity
  between samples). A point of robot geom ``g`` moves at most
  ``M_g = sum_j L[g, j] |q_j(t1) - q_j(t0)|`` over ``[t0, t1]``
  (``Scene.motion_bound``), so every pair distance satisfies
  ``d(t) >= (d(t0) + d(t1) - M_g) / 2`` on the interval (1-Lipschitz distance,
  monotone joints). The check walks along the stop by *conservative
  advancement*: from a certified time ``t0`` with distances ``d(t0)`` it jumps
  to the farthest ``t1`` with ``M_g(t0, t1) <= d_g(t0) - e_c`` (at least to the
  next control sample), evaluates the distances there, accepts ``[t0, t1]``
  when the two-endpoint bound is ``>= e_c`` for every pair, and otherwise
  bisects the interval (also below ``dt``: between samples ``q`` is linear).
  A distance ``< e_c`` found at any evaluated time is a real violation. The
  work is bounded statically by ``budget`` evaluations; anything not certified
  within it is "not safe: undecided". Never says "safe" for a stop that
  violates between samples.
* ``mode="sampled"`` -- the paper's own check: the state at every control
  sample ``k dt``, ``k = 0..num_steps``. It can miss a collision between two
  samples (the certified mode exists for that).

Evaluations: one "distance evaluation" is forward kinematics plus the
distances of all ``P`` pairs at one time. ``AsbResult.evaluations`` counts them
per candidate.

Every undecidable case is "not safe" with a reason (:class:`Reason`):
non-finite inputs or distances, a state already violating, a stop longer than
the sampled horizon, or an uncertified interval.
"""

from __future__ import annotations

import enum
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import deceleration, lanes
from jaxsafe.constraints import rounding_margin
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene

__all__ = [
    "Reason",
    "REASON_NAMES",
    "AsbResult",
    "asb_check",
    "asb_check_one",
    "mixable_asb_check",
    "make_asb_checker",
    "stop_horizon_steps",
    "describe",
    "summarize",
    "run_asb_check_cli",
    "add_asb_arguments",
    "random_candidates",
    "default_slots",
]


class Reason(enum.IntEnum):
  """Why a candidate is (not) safe. ``SAFE`` is the only safe code."""

  SAFE = 0
  NON_FINITE_INPUT = 1        # q, qdot, dt, alpha or clearance not finite / invalid
  INITIAL_POSITION_LIMIT = 2  # q(0) outside the controller position limits
  INITIAL_VELOCITY_LIMIT = 3  # qdot(0) outside [v_min, v_max]
  INITIAL_COLLISION = 4       # a pair closer than the clearance at t = 0
  POSITION_LIMIT = 5          # a joint leaves its limits during the stop
  COLLISION = 6               # a pair closer than the clearance during the stop
  UNDECIDED = 7               # certified mode: budget exhausted / not certifiable
  HORIZON_EXCEEDED = 8        # sampled mode: the stop lasts longer than num_steps
  NON_FINITE_DISTANCE = 9     # a distance kernel returned NaN/inf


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
      the continuous minimum, which is >= clearance whenever ``safe``; a
      negative value may understate the depth of a capsule-cylinder/box
      penetration, see ``jaxsafe.geometry.geom_clearance``).
    min_distance_pair: (B,) int32 pair index of ``min_distance``.
    stop_time: (B,) duration of the stop until rest [s].
    evaluations: (B,) int32 distance evaluations used (FK + all pairs each).
  """

  safe: jax.Array
  reason: jax.Array
  violation_time: jax.Array
  violation_pair: jax.Array
  violation_joint: jax.Array
  certified_until: jax.Array
  min_distance: jax.Array
  min_distance_pair: jax.Array
  stop_time: jax.Array
  evaluations: jax.Array


def stop_horizon_steps(limits: JointLimits, dt: float, alpha: float = 1.0) -> int:
  """Static number of steps that covers every stop from ``|qdot| <= v``-limits.

  ``max_j ceil(max(v_max_j, -v_min_j) / (alpha a_j dt))`` (concrete values only).
  """
  v = np.maximum(np.asarray(limits.v_max), -np.asarray(limits.v_min))
  a = np.minimum(np.asarray(limits.a_max), -np.asarray(limits.a_min)) * float(alpha)
  return int(np.max(np.ceil(v / (a * float(dt)) - 1e-9)))


# --------------------------------------------------------------------- pieces
def _interp_q(limits, q0, qdot0, dt, tau, alpha):
  """q at fractional step ``tau`` (linear between samples, Sect. 2)."""
  k = jnp.floor(tau)
  qa, _ = deceleration.stop_state(limits, q0, qdot0, dt, k, alpha)
  qb, _ = deceleration.stop_state(limits, q0, qdot0, dt, k + 1, alpha)
  return qa + (tau - k) * (qb - qa)


def _joint_limit_violation(limits, q0, qdot0, dt, alpha, k_end, lo, hi):
  """First step at which a joint leaves [lo, hi] during the stop (monotone q).

  Returns (violated bool, first step int, joint int).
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
  lo_k, hi_k = jax.lax.fori_loop(0, 32, body, (lo_k, hi_k))
  first = jnp.where(bad_end, hi_k, jnp.inf)
  joint = jnp.argmin(first)
  return bad_end.any(), first[joint], joint.astype(jnp.int32)


class _Eval(NamedTuple):
  d: jax.Array          # (P,) distances, lower bounds where not exact
  dmin: jax.Array       # smallest exact distance
  pmin: jax.Array       # its pair
  hit: jax.Array        # an exact distance < clearance: a real violation
  unsure: jax.Array     # a lower bound < clearance (cannot decide this time)


def _evaluate(scene: Scene, q, c_eff, exact_per_group) -> _Eval:
  """Pair values of one evaluation (:meth:`Scene.clearance_values`).

  Evaluated values are exact (within rounding, never above) when positive; a
  negative one may be an upper bound of a deeper penetration (capsule axis
  inside a cylinder or box). So: evaluated and below ``c_eff`` is a real violation;
  a lower bound below ``c_eff`` is undecidable; and a negative value that is
  NOT below ``c_eff`` (only possible with a negative clearance) is not a lower
  bound either, hence undecidable too.
  """
  d, exact = scene.clearance_values(q, exact_per_group)
  d_exact = jnp.where(exact, d, jnp.inf)
  p = jnp.argmin(d_exact)
  below = d < c_eff
  unsure = jnp.any(below & ~exact) | jnp.any(exact & ~below & (d < 0))
  return _Eval(d, d_exact[p], p.astype(jnp.int32), jnp.any(below & exact), unsure)


def _checked_position_limits(limits: JointLimits):
  """Controller position limits nudged inward by a rounding bound.

  The stop position is a sum of float terms; in float32 it can land an ulp
  inside a limit it truly crosses. The margin (a few ulps of the position
  range, ~1e-6 rad in float32, ~1e-15 in float64) keeps verdicts conservative.
  """
  lo, hi = limits.controller_position_limits()
  margin = rounding_margin(limits.dtype, limits.q_min, limits.q_max,
                           limits.q_max - limits.q_min)
  return lo + margin, hi - margin


def _initial_checks(scene, limits, q, qdot, dt, alpha, clearance):
  """Reason code for the start state alone (before any distance)."""
  finite = (jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qdot)) & jnp.isfinite(dt)
            & (dt > 0) & jnp.isfinite(alpha) & (alpha > 0) & (alpha <= 1)
            & jnp.isfinite(clearance))
  lo, hi = _checked_position_limits(limits)
  pos_bad = jnp.any((q < lo) | (q > hi))
  vel_bad = jnp.any((qdot < limits.v_min) | (qdot > limits.v_max))
  reason = jnp.where(~finite, Reason.NON_FINITE_INPUT,
                     jnp.where(pos_bad, Reason.INITIAL_POSITION_LIMIT,
                               jnp.where(vel_bad, Reason.INITIAL_VELOCITY_LIMIT,
                                         Reason.SAFE)))
  return reason.astype(jnp.int32)


class _Context(NamedTuple):
  """Per-candidate constants of a check (sanitised inputs and joint-limit results)."""
  q: jax.Array          # (n,) start position (sanitised)
  qdot: jax.Array       # (n,)
  dt: jax.Array
  alpha: jax.Array
  c_eff: jax.Array      # clearance + tolerance [m]
  ok0: jax.Array        # start state passes the input / limit checks
  reason0: jax.Array
  k_end: jax.Array      # steps until rest (float)
  tau_end: jax.Array    # steps to check collisions (up to a joint-limit violation)
  jl_bad: jax.Array
  jl_time: jax.Array
  jl_joint: jax.Array


def _prepare(scene, limits, q, qdot, dt, alpha, clearance, tolerance) -> _Context:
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
  lo, hi = _checked_position_limits(limits)
  jl_bad, jl_step, jl_joint = _joint_limit_violation(limits, q_s, qdot_s, dt_s, alpha_s,
                                                     k_end, lo, hi)
  jl_step = jl_step.astype(dtype)
  tau_end = jnp.where(jl_bad, jl_step, k_end)
  return _Context(q_s, qdot_s, dt_s, alpha_s, jnp.where(ok0, clearance + tolerance, 0.0),
                  ok0, reason0, k_end, tau_end, jl_bad,
                  jnp.where(jl_bad, jl_step * dt_s, jnp.inf), jl_joint)


def _finalize(ctx: _Context, col, mode, num_steps) -> AsbResult:
  (c_reason, c_time, c_pair, cert_until, dmin, pmin, evals) = col
  stop_time = ctx.k_end * ctx.dt
  col_definite = (c_reason == Reason.COLLISION) | (c_reason == Reason.INITIAL_COLLISION)
  use_jl = ctx.jl_bad & ~(col_definite & (c_time <= ctx.jl_time))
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
                         jnp.minimum(cert_until, jnp.where(use_jl, ctx.jl_time, jnp.inf)))
  cert_until = jnp.where(ctx.ok0, cert_until, 0.0)
  return AsbResult(
      safe=safe, reason=reason, violation_time=vtime, violation_pair=vpair,
      violation_joint=vjoint, certified_until=cert_until,
      min_distance=jnp.where(ctx.ok0, dmin, jnp.nan),
      min_distance_pair=jnp.where(ctx.ok0, pmin, -1).astype(jnp.int32),
      stop_time=jnp.where(ctx.ok0, stop_time, jnp.nan),
      evaluations=jnp.where(ctx.ok0, evals, 0).astype(jnp.int32))


def asb_check_one(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=1.0,
                  clearance=None, *, mode: str = "certified", budget: int = 48,
                  num_steps: int | None = None, advance: float = 1.0,
                  tolerance=None, exact_per_group: int = 2) -> AsbResult:
  """ASB check of ONE candidate, ``q``, ``qdot`` of shape (n,) (see :func:`asb_check`).

  In certified mode the candidate gets the whole ``budget`` of evaluations.
  """
  ctx = _prepare(scene, limits, q, qdot, dt, alpha, clearance, tolerance)
  if mode == "certified":
    cert = _Certifier(scene, limits, advance, exact_per_group, budget=budget)
    st = cert.init(ctx)
    st = jax.lax.while_loop(lambda s: (s["status"] < 0) & (s["evals"] < budget),
                            lambda s: cert.step(ctx, s), st)
    col = cert.outcome(ctx, st)
  elif mode == "sampled":
    if num_steps is None:
      num_steps = stop_horizon_steps(limits, dt, alpha)
    col = _sampled(scene, limits, ctx, num_steps, exact_per_group)
  else:
    raise ValueError(f"mode must be 'certified' or 'sampled', got {mode!r}")
  return _finalize(ctx, col, mode, num_steps)


class _Certifier:
  """Conservative advancement with two-endpoint certification (module docstring).

  ``init`` / ``step`` / ``outcome`` act on ONE candidate; the batched driver
  vmaps them over the slots of :func:`jaxsafe.lanes.compacted_while`.
  """

  def __init__(self, scene: Scene, limits: JointLimits, advance: float,
               exact_per_group: int = 2, min_substep: float = 2.0**-12,
               bisection_steps: int = 24, budget: int = 48):
    self.scene = scene
    self.budget = budget
    self.exact_per_group = exact_per_group
    self.limits = limits
    self.advance = advance
    self.min_substep = min_substep
    self.bisection_steps = bisection_steps
    dtype = limits.dtype
    self.L = jnp.asarray(scene.motion_bound, dtype)      # (G, n)
    self.pg = jnp.asarray(scene.pair_robot_geom)         # (P,)

  def q_at(self, ctx, tau):
    return _interp_q(self.limits, ctx.q, ctx.qdot, ctx.dt, tau, ctx.alpha)

  def motion(self, qa, qb):
    return self.L @ jnp.abs(qb - qa)                     # (G,)

  def propose(self, ctx, tau0, q_tau0, d0):
    """Farthest tau with M_g(tau0, tau) <= advance * slack_g, at least the next sample."""
    G = self.L.shape[0]
    slack = (jnp.full((G,), jnp.inf, d0.dtype).at[self.pg].min(d0) - ctx.c_eff) * self.advance
    def fits(tau):
      return jnp.all(self.motion(q_tau0, self.q_at(ctx, tau)) <= slack)
    def body(_, ab):
      a, b = ab
      mid = 0.5 * (a + b)
      f = fits(mid)
      return jnp.where(f, mid, a), jnp.where(f, b, mid)
    a, _ = jax.lax.fori_loop(0, self.bisection_steps, body, (tau0, ctx.tau_end))
    t_adv = jnp.where(fits(ctx.tau_end), ctx.tau_end, a)
    t_next_sample = jnp.minimum(jnp.floor(tau0) + 1.0, ctx.tau_end)
    return jnp.maximum(t_adv, t_next_sample)

  def init(self, ctx):
    """State before any evaluation (the first ``step`` evaluates t = 0)."""
    dtype = ctx.q.dtype
    P = self.pg.shape[0]
    zero = jnp.zeros((), dtype)
    status = jnp.where(ctx.ok0, -1, Reason.NON_FINITE_INPUT).astype(jnp.int32)
    return dict(status=status, started=jnp.asarray(False), tau0=zero, q_tau0=ctx.q,
                d0=jnp.full((P,), jnp.inf, dtype), tau1=zero,
                evals=jnp.zeros((), jnp.int32), dmin=jnp.asarray(jnp.inf, dtype),
                pmin=jnp.int32(-1), vtime=jnp.asarray(jnp.inf, dtype), vpair=jnp.int32(-1))

  def step(self, ctx, c):
    """One distance evaluation at ``tau1``; a no-op for a candidate that is
    decided or has used its budget."""
    running0 = (c["status"] < 0) & (c["evals"] < self.budget)
    first = ~c["started"]
    tau0, tau1 = c["tau0"], c["tau1"]
    q1 = self.q_at(ctx, tau1)
    e1 = _evaluate(self.scene, q1, ctx.c_eff, self.exact_per_group)
    finite = jnp.all(jnp.isfinite(e1.d))
    hit = e1.hit
    m = self.motion(c["q_tau0"], q1)[self.pg]            # (P,)
    # d(t) >= (d0 + d1 - M) / 2 on [tau0, tau1] (1-Lipschitz, monotone joints)
    lb = jnp.minimum(0.5 * (c["d0"] + e1.d - m), jnp.minimum(c["d0"], e1.d))
    certified = first | jnp.all(lb >= ctx.c_eff)
    reached_end = certified & (tau1 >= ctx.tau_end)
    too_fine = (~certified) & ((tau1 - tau0) < 2 * self.min_substep)
    status = jnp.where(~finite, Reason.NON_FINITE_DISTANCE,
                       jnp.where(hit, jnp.where(first, Reason.INITIAL_COLLISION,
                                                Reason.COLLISION),
                                 # an undecidable value is never certified away
                                 # (the first evaluation is "certified" as a point)
                                 jnp.where(e1.unsure, Reason.UNDECIDED,
                                           jnp.where(reached_end, Reason.SAFE,
                                                     jnp.where(too_fine,
                                                               Reason.UNDECIDED, -1)))))
    new_tau0 = jnp.where(certified, tau1, tau0)
    new_q0 = jnp.where(certified, q1, c["q_tau0"])
    new_d0 = jnp.where(certified, e1.d, c["d0"])
    nxt = self.propose(ctx, new_tau0, new_q0, new_d0)
    new = dict(status=status.astype(jnp.int32), started=jnp.asarray(True),
               tau0=new_tau0, q_tau0=new_q0, d0=new_d0,
               tau1=jnp.where(certified, nxt, 0.5 * (tau0 + tau1)),
               evals=c["evals"] + 1,
               dmin=jnp.minimum(c["dmin"], e1.dmin),
               pmin=jnp.where(e1.dmin < c["dmin"], e1.pmin, c["pmin"]),
               vtime=jnp.where(hit, tau1 * ctx.dt, c["vtime"]),
               vpair=jnp.where(hit, e1.pmin, c["vpair"]).astype(jnp.int32))
    return jax.tree_util.tree_map(lambda a, b: jnp.where(running0, a, b), new, c)

  def outcome(self, ctx, c):
    status = jnp.where(c["status"] < 0, Reason.UNDECIDED, c["status"]).astype(jnp.int32)
    return (status, c["vtime"], c["vpair"], c["tau0"] * ctx.dt, c["dmin"], c["pmin"],
            c["evals"])


def _certified_batched(scene, limits, ctx, slots, budget, advance, exact_per_group):
  """Runs the certifier on a batch, candidates compacted into slots.

  Each candidate gets up to ``budget`` evaluations, whatever the rest of the
  batch does; one still running after them ends UNDECIDED. Candidates that
  finish leave their slot to a waiting one (:func:`jaxsafe.lanes.compacted_while`),
  so the work follows the evaluations the candidates need, not the batch size
  times the slowest candidate. Two phases: every candidate gets up to
  ``_FIRST_PHASE_EVALUATIONS`` in ``slots`` slots; the few still running
  continue in ``slots // 8`` slots (at least 32, at most ``slots``), so that a long tail of hard candidates
  does not keep all slots stepping.
  """
  cert = _Certifier(scene, limits, advance, exact_per_group, budget=budget)
  done = lambda c: (c["status"] >= 0) | (c["evals"] >= budget)
  first = min(budget, _FIRST_PHASE_EVALUATIONS)
  st = lanes.compacted_while(cert.step, lambda c: done(c) | (c["evals"] >= first),
                             cert.init, ctx, slots=slots)
  if first < budget:
    running = ~jax.vmap(done)(st)
    order = jnp.argsort(~running, stable=True)          # running candidates first
    take = lambda tree: jax.tree_util.tree_map(lambda a: a[order], tree)
    st_sorted = take(st)
    tail = lanes.compacted_while(
        lambda op, c: cert.step(op[0], c), done, lambda op: op[1], (take(ctx), st_sorted),
        slots=min(slots, max(slots // 8, 32)), num_active=jnp.sum(running.astype(jnp.int32)))
    # lanes past num_active come back as zeros: keep their phase-1 state
    keep = running[order]
    merged = jax.tree_util.tree_map(
        lambda part, old: jnp.where(keep.reshape(keep.shape + (1,) * (part.ndim - 1)), part, old),
        tail, st_sorted)
    st = jax.tree_util.tree_map(lambda full, m: full.at[order].set(m), st, merged)
  return jax.vmap(cert.outcome)(ctx, st)


_FIRST_PHASE_EVALUATIONS = 16


def default_slots(batch: int, backend: str | None = None) -> int:
  """Default number of candidates :func:`asb_check` evaluates at once.

  Most stops are certified in a few evaluations, a few need tens; slots
  freed by the quick ones are refilled with waiting candidates. On CPU 512
  slots were fastest (cutter-head scene, B = 10^4, 2 cores: 128..10^4
  tried), and an eighth of smaller batches. A GPU needs many lanes in
  flight: an eighth of the batch rounded up to a power of two, at least
  32768. Measured at B = 10^6: on an H200 32768 / 65536 / 131072 / 250000 /
  10^6 slots gave 1.14 / 1.19 / 1.31 / 1.00 / 0.55 M candidates/s; on an
  H100 131072 slots gave 1.09 M/s and 125000 (B / 8) 0.97 M/s. B = 10^5:
  32768 slots 0.68 M/s (H200) and 0.62 M/s (H100), 25000 0.59 M/s (H200).
  """
  backend = jax.default_backend() if backend is None else backend
  if backend == "cpu":
    return int(min(batch, max(128, min(512, batch // 8))))
  eighth = max(1, -(-batch // 8))
  return int(min(batch, max(32768, 1 << (eighth - 1).bit_length())))


def _sampled(scene, limits, ctx: _Context, num_steps, exact_per_group=2):
  """Distances at every control sample k = 0..num_steps (the paper's check)."""
  dtype = ctx.q.dtype

  def step(carry, k):
    first_k, first_p, dmin, pmin, nonfinite, unsure = carry
    qk, _ = deceleration.stop_state(limits, ctx.q, ctx.qdot, ctx.dt, k, ctx.alpha)
    e = _evaluate(scene, qk, ctx.c_eff, exact_per_group)
    active = k.astype(dtype) <= ctx.tau_end
    unsure = unsure | (active & e.unsure & (first_k < 0))
    hit = active & e.hit & (first_k < 0)
    first_p = jnp.where(hit, e.pmin, first_p)
    first_k = jnp.where(hit, k, first_k)
    better = active & (e.dmin < dmin)
    dmin = jnp.where(better, e.dmin, dmin)
    pmin = jnp.where(better, e.pmin, pmin)
    nonfinite = nonfinite | (active & ~jnp.all(jnp.isfinite(e.d)))
    return (first_k, first_p, dmin, pmin, nonfinite, unsure), None

  init = (jnp.int32(-1), jnp.int32(-1), jnp.asarray(jnp.inf, dtype), jnp.int32(-1),
          jnp.asarray(False), jnp.asarray(False))
  (first_k, first_p, dmin, pmin, nonfinite, unsure), _ = jax.lax.scan(
      step, init, jnp.arange(num_steps + 1, dtype=jnp.int32))
  hit = first_k >= 0
  status = jnp.where(nonfinite, Reason.NON_FINITE_DISTANCE,
                     jnp.where(hit & (first_k == 0), Reason.INITIAL_COLLISION,
                               jnp.where(hit, Reason.COLLISION,
                                         jnp.where(unsure, Reason.UNDECIDED,
                                                   Reason.SAFE)))).astype(jnp.int32)
  vtime = jnp.where(hit, first_k.astype(dtype) * ctx.dt, jnp.inf)
  # samples only: nothing is certified between samples
  cert_until = jnp.zeros((), dtype)
  evals = jnp.full((), num_steps + 1, jnp.int32)
  return status, vtime, first_p, cert_until, dmin, pmin, evals


def asb_check(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=1.0,
              clearance=None, *, mode: str = "certified", budget: int = 48,
              num_steps: int | None = None, advance: float = 1.0,
              tolerance=None, slots: int | None = None,
              exact_per_group: int = 2) -> AsbResult:
  """Batched ASB check: is the maximum-deceleration stop of each candidate safe?

  Args:
    scene: the :class:`~jaxsafe.scene.Scene` (static).
    limits: joint limits (array leaves; the controller position limits shrunk
      by the envelope e_j are enforced).
    q: (B, n) joint positions [rad].
    qdot: (B, n) joint velocities [rad/s].
    dt: control period [s].
    alpha: acceleration scale in (0, 1] (1: ASB1, < 1: ASB2, Sect. 4.5.2).
    clearance: e_c [m]: a pair closer than this is a collision (Sect. 5.1.2).
      Default ``scene.clearance``.
    mode: ``"certified"`` (continuous time, Definition 2) or ``"sampled"``
      (control samples only).
    budget: certified mode: maximum distance evaluations per candidate
      (static); a candidate not decided within it is UNDECIDED (not safe).
    slots: certified mode: candidates evaluated at once (static; default
      :func:`default_slots`). Only the speed depends on it: every candidate
      gets its ``budget`` whatever the rest of the batch needs.
    num_steps: sampled mode: number of samples after the start (static);
      default :func:`stop_horizon_steps` (needs concrete limits).
    advance: certified mode: fraction (0, 2) of the distance slack used per
      conservative step (1 is always certifiable; larger is greedier).
    tolerance: extra distance margin [m] covering forward-kinematics rounding
      (default 0 in float64, 1e-5 m in float32).
    exact_per_group: distances come from :meth:`Scene.clearance_values`
      (``jaxsafe.geometry.geom_clearance``: capsule-cylinder and capsule-box
      pairs use a fast kernel, exact when separated). Pairs that still need the iterative
      convex kernel (a robot capsule/box with an environment ellipsoid, a
      robot box with an environment cylinder) are bounded below by boxes; this
      many per type group, the nearest by the bound, get exact distances at
      each evaluation. A bound below the clearance that is not resolved
      exactly makes the candidate UNDECIDED. No effect on scenes without such
      pairs (the bundled ones).

  Returns:
    :class:`AsbResult` with leading axis B.

  Raises:
    ValueError: if q or qdot do not have shape (B, n), or ``mode`` is unknown.
  """
  n = scene.n
  if limits.n != n:
    raise ValueError(f"limits have {limits.n} joints, the scene has {n} ({scene.joint_names})")
  for name, x in (("q", q), ("qdot", qdot)):
    shape = np.shape(x)
    if len(shape) != 2 or shape[1] != n:
      raise ValueError(f"{name} must have shape (B, {n}) (joints {scene.joint_names}), got {shape}")
  if np.shape(q) != np.shape(qdot):
    raise ValueError(f"q and qdot shapes differ: {np.shape(q)} vs {np.shape(qdot)}")
  if mode not in ("certified", "sampled"):
    raise ValueError(f"mode must be 'certified' or 'sampled', got {mode!r}")
  if mode == "sampled" and num_steps is None:
    num_steps = stop_horizon_steps(limits, dt, alpha)
  vm = lambda f: jax.vmap(f, in_axes=(0, 0, None, None, None))
  ctx = vm(functools.partial(_prepare, scene, limits, tolerance=tolerance))(
      q, qdot, dt, alpha, clearance)
  if mode == "certified":
    if slots is None:
      slots = default_slots(np.shape(q)[0])
    col = _certified_batched(scene, limits, ctx, slots, budget, advance, exact_per_group)
  else:
    col = jax.vmap(functools.partial(_sampled, scene, limits, num_steps=num_steps,
                                     exact_per_group=exact_per_group))(ctx)
  return jax.vmap(functools.partial(_finalize, mode=mode, num_steps=num_steps))(ctx, col)


def mixable_asb_check(scene: Scene, limits: JointLimits, q, qdot, dt, alpha,
                      clearance=None, **kwargs):
  """Algorithm 2 step (3): both ASB1 (full deceleration) and ASB2 (``alpha``).

  Returns:
    (asb1, asb2, safe): the two :class:`AsbResult` and (B,) ``asb1.safe & asb2.safe``.
  """
  r1 = asb_check(scene, limits, q, qdot, dt, 1.0, clearance, **kwargs)
  r2 = asb_check(scene, limits, q, qdot, dt, alpha, clearance, **kwargs)
  return r1, r2, r1.safe & r2.safe


def make_asb_checker(scene: Scene, *, mode: str = "certified", budget: int = 48,
                     num_steps: int | None = None, advance: float = 1.0,
                     tolerance=None, slots: int | None = None,
                     exact_per_group: int = 2):
  """A jitted ``check(limits, q, qdot, dt, alpha, clearance) -> AsbResult``.

  ``limits``, ``dt``, ``alpha`` and ``clearance`` are traced (no recompilation
  when they change); the mode and sizes are fixed here. For
  ``mode="sampled"`` pass ``num_steps``.
  """
  if mode == "sampled" and num_steps is None:
    raise ValueError("make_asb_checker(mode='sampled') needs num_steps (static)")

  @jax.jit
  def check(limits, q, qdot, dt, alpha=1.0, clearance=scene.clearance):
    return asb_check(scene, limits, q, qdot, dt, alpha, clearance, mode=mode,
                     budget=budget, num_steps=num_steps, advance=advance,
                     tolerance=tolerance, slots=slots,
                     exact_per_group=exact_per_group)
  return check


# ------------------------------------------------------------------ reporting
def describe(scene: Scene, result: AsbResult, i: int) -> str:
  """One line saying what happened to candidate ``i`` of a batched result."""
  r = Reason(int(result.reason[i]))
  if r == Reason.SAFE:
    return (f"safe: stops in {float(result.stop_time[i]):.3f} s, min distance "
            f"{float(result.min_distance[i]):.4f} m ({result.evaluations[i]} evaluations)")
  msg = f"not safe: {r.name.lower()}"
  if r in (Reason.COLLISION, Reason.INITIAL_COLLISION):
    a, b = scene.pair_names(int(result.violation_pair[i]))
    msg += f" of {a!r} with {b!r} at t = {float(result.violation_time[i]):.4f} s"
  elif r == Reason.POSITION_LIMIT:
    msg += (f" of joint {scene.joint_names[int(result.violation_joint[i])]!r} at "
            f"t = {float(result.violation_time[i]):.4f} s")
  elif r == Reason.UNDECIDED:
    msg += f" (certified up to {float(result.certified_until[i]):.4f} s)"
  return msg


def summarize(result: AsbResult) -> dict:
  """Counts per reason, evaluations statistics (plain Python numbers)."""
  reason = np.asarray(result.reason)
  ev = np.asarray(result.evaluations)
  return {
      "candidates": int(reason.size),
      "safe": int((reason == 0).sum()),
      "reasons": {REASON_NAMES[r]: int((reason == r).sum()) for r in range(len(Reason))
                  if (reason == r).any()},
      "evaluations_mean": float(ev.mean()) if ev.size else 0.0,
      "evaluations_max": int(ev.max()) if ev.size else 0,
  }


def add_asb_arguments(parser):
  """Adds the options of ``jaxsafe asb`` to an argparse parser."""
  parser.add_argument("--scene", default="cutterhead",
                      help="bundled scene name (cutterhead, plane, empty) or MJCF path")
  parser.add_argument("--joints", nargs="*", default=None, help="robot joint names")
  parser.add_argument("--batch", type=int, default=1000, help="random candidates")
  parser.add_argument("--states", default=None,
                      help=".npz with arrays q (B, n) and qdot (B, n) instead of random ones")
  parser.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  parser.add_argument("--alpha", type=float, default=1.0, help="ASB2 acceleration scale")
  parser.add_argument("--clearance", type=float, default=None, help="e_c [m]")
  parser.add_argument("--mode", choices=("certified", "sampled"), default="certified")
  parser.add_argument("--budget", type=int, default=48)
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--out", default=None, help="write per-candidate results (.npz)")
  return parser


def random_candidates(scene: Scene, limits: JointLimits, batch: int, seed: int = 0,
                      speed_fraction: float = 1.0):
  """Uniform random e-states inside the controller limits (numpy, float64)."""
  rng = np.random.default_rng(seed)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  q = rng.uniform(lo, hi, size=(batch, scene.n))
  qdot = rng.uniform(np.asarray(limits.v_min), np.asarray(limits.v_max),
                     size=(batch, scene.n)) * speed_fraction
  return q, qdot


def run_asb_check_cli(args) -> dict:
  """Entry point for a ``jaxsafe asb`` subcommand (see :func:`add_asb_arguments`)."""
  import json
  import os
  import time
  from jaxsafe.scene import BUNDLED_SCENES, load_bundled_scene
  if args.scene in BUNDLED_SCENES:
    scene = load_bundled_scene(args.scene, joints=args.joints)
  else:
    scene = Scene.from_mjcf(args.scene, joints=args.joints)
  limits = scene.limits
  if args.states:
    data = np.load(args.states)
    q, qdot = data["q"], data["qdot"]
  else:
    q, qdot = random_candidates(scene, limits, args.batch, args.seed)
  q = jnp.asarray(q, limits.dtype)
  qdot = jnp.asarray(qdot, limits.dtype)
  clearance = scene.clearance if args.clearance is None else args.clearance
  num_steps = stop_horizon_steps(limits, args.dt, args.alpha) if args.mode == "sampled" else None
  check = make_asb_checker(scene, mode=args.mode, budget=args.budget, num_steps=num_steps)
  t0 = time.perf_counter()
  res = jax.block_until_ready(check(limits, q, qdot, args.dt, args.alpha, clearance))
  elapsed = time.perf_counter() - t0
  summary = summarize(res)
  summary.update(scene=args.scene, mode=args.mode, dt=args.dt, alpha=args.alpha,
                 clearance=clearance, seconds_including_compile=elapsed)
  print(json.dumps(summary, indent=2))
  if args.out:
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    np.savez(args.out, q=np.asarray(q), qdot=np.asarray(qdot),
             **{f: np.asarray(v) for f, v in res._asdict().items()})
  return summary
