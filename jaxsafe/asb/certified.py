"""Certified (continuous-time) distance check of a stop: conservative advancement.

The distance of pair ``p`` varies by at most ``M_p`` over ``[t0, t1]``: by
default the local bound ``jaxsafe.scene.motion.local_pair_motion`` from the
levers at the certified configuration ``q(t0)`` (each point's distance to each
hinge axis there, grown by the joints after the hinge), never above the global
``M_p = sum_j Lp[p, j] |q_j(t1) - q_j(t0)|`` (``Scene.pair_motion_bound``: for
an environment pair the motion bound of its robot geom, for a self pair the
bound of the two geoms' relative motion). So
``d_p(t) >= (d_p(t0) + d_p(t1) - M_p) / 2`` on the interval (M_p bounds the
total variation: joints monotone under (32)). With the directional bound
(``jaxsafe.scene.directional``) the closest environment pairs of each robot
geom are also certified by ``d_p(t) >= g_p - U_p`` (the separating direction
at ``t0`` moved to first order; one endpoint), whichever is larger. From a certified time ``t0``
with distances ``d(t0)`` the :class:`Certifier` jumps to the farthest ``t1``
with ``M_p(t0, t1) <= d_p(t0) - e_c`` for every pair (at least to the next control sample),
evaluates the distances there, accepts ``[t0, t1]`` when the two-endpoint
bound is ``>= e_c`` for every pair, and otherwise bisects the interval (also
below ``dt``: between samples ``q`` is linear, Sect. 2). When the farthest
``t1`` is the end of the stop (``M_p <= d_p(t0) - e_c`` over all of it), the rest
is certified by the one endpoint and the walk ends without evaluating there. A distance ``< e_c``
at any evaluated time is a real violation; anything not certified within the
``budget`` of evaluations is UNDECIDED (Definition 2: validity between samples).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import deceleration, lanes
from jaxsafe._loops import fixed_loop
from jaxsafe.asb.verdict import (CandidateContext, CertifierStart, PairOutcome, Reason,
                                 evaluate_pairs, judge_pairs)
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene
from jaxsafe.scene import directional as scene_directional
from jaxsafe.scene import motion as scene_motion

__all__ = [
    "Certifier",
    "certify_one",
    "certify_batch",
    "default_slots",
    "tail_phase",
    "tail_slots",
    "FIRST_PHASE_EVALUATIONS",
    "MOTION_BOUNDS",
]

# Evaluations every candidate gets in the first phase of certify_batch.
FIRST_PHASE_EVALUATIONS = 16
# Motion bounds of the certified check (Certifier); asb_check's default is "local",
# the controller's "directional" (ControllerConfig.motion_bound says why).
MOTION_BOUNDS = ("local", "directional", "global")


def _interp_q(limits, q0, qdot0, dt, tau, alpha):
  """q at fractional step ``tau`` (linear between samples, Sect. 2)."""
  k = jnp.floor(tau)
  qa, _ = deceleration.stop_state(limits, q0, qdot0, dt, k, alpha)
  qb, _ = deceleration.stop_state(limits, q0, qdot0, dt, k + 1, alpha)
  return qa + (tau - k) * (qb - qa)


class Certifier:
  """Conservative advancement with two-endpoint certification (module docstring).

  ``bound`` (static): ``"local"`` (default; the levers are one more (G, n)
  table per candidate), ``"directional"`` (the local bound and, for the
  closest environment pairs, also the directional one,
  ``jaxsafe.scene.directional``: each pair's separating direction of the last
  certified point moved to first order; a pair's interval is certified by
  either) or ``"global"``.

  ``init`` / ``step`` / ``outcome`` act on ONE candidate (its
  :class:`~jaxsafe.asb.verdict.CandidateContext`); :func:`certify_batch`
  vmaps them over the slots of :func:`jaxsafe.lanes.compacted_while`.
  """

  def __init__(self, scene: Scene, limits: JointLimits, advance: float,
               exact_per_group: int = 2, min_substep: float = 2.0**-12,
               bisection_steps: int | None = None, budget: int = 48,
               bound: str = "local"):
    if bound not in MOTION_BOUNDS:
      raise ValueError(f"Certifier: bound must be one of {MOTION_BOUNDS}, got {bound!r}")
    self.scene = scene
    self.local_bound = bound != "global"
    self.directional = bound == "directional" and scene.directional.num_env > 0
    if bisection_steps is None:
      # the proposal's resolution: 2^-16 of the rest of the stop is < 0.02 samples
      # of a 1.5 s stop at 2 ms (16 and 24 steps gave the same evaluations on the
      # cutter head); the global bound keeps its 24 (its verdicts unchanged)
      bisection_steps = 16 if self.local_bound else 24
    self.budget = budget
    self.exact_per_group = exact_per_group
    self.limits = limits
    self.advance = advance
    self.min_substep = min_substep
    self.bisection_steps = bisection_steps
    dtype = limits.dtype
    self.L = jnp.asarray(scene.motion_bound, dtype)      # (G, n)
    self.pg = jnp.asarray(scene.pair_robot_geom)         # (P,)
    self.Lp = jnp.asarray(scene.pair_motion_bound, dtype)  # (P, n)
    # pairs whose row is not L[pg] (self pairs, tightened plane pairs): static
    self.own_row = np.any(scene.pair_motion_bound != scene.motion_bound[scene.pair_robot_geom],
                          axis=1)

  def q_at(self, ctx, tau):
    return _interp_q(self.limits, ctx.q, ctx.qdot, ctx.dt, tau, ctx.alpha)

  def motion(self, qa, qb, lever):
    """(P,) bound M_p on each pair's distance change from qa to qb (monotone joints);
    ``lever`` (G, n): the local levers at qa (``scene.motion.local_pair_motion``)."""
    dq = jnp.abs(qb - qa)
    if self.local_bound:
      return scene_motion.local_pair_motion(self.scene.local_motion, lever, dq)
    # where Lp's row is L[pg]: per geom then gathered (the sums of the plain bound)
    by_geom = (self.L @ dq)[self.pg]
    if not self.own_row.any():
      return by_geom
    return jnp.where(jnp.asarray(self.own_row), self.Lp @ dq, by_geom)

  def propose(self, ctx, tau0, q_tau0, d0, lever, dirs=None):
    """Farthest tau with M_p(tau0, tau) <= advance * slack_p, at least the next sample
    (``dirs``: the directional terms ``(selected, g, c)`` at tau0, where the bound is
    directional).

    Returns ``(tau, whole)``: ``whole`` when the rest of the stop fits (with
    ``advance <= 1``): then ``d_p(t) >= d_p(tau0) - M_p(tau0, t) >= e_c`` on all
    of ``[tau0, tau_end]`` (one endpoint; the bounds are monotone in ``|dq|``),
    so it is certified without evaluating its end.
    """
    slack = (d0 - ctx.c_eff) * self.advance
    t_next_sample = jnp.minimum(jnp.floor(tau0) + 1.0, ctx.tau_end)
    if not self.local_bound:
      def fits(tau):
        return jnp.all(self.motion(q_tau0, self.q_at(ctx, tau), lever) <= slack)
      a, _ = self._bisect(fits, tau0, ctx.tau_end, self.bisection_steps)
      whole = fits(ctx.tau_end)
      return jnp.maximum(jnp.where(whole, ctx.tau_end, a), t_next_sample), self._whole(whole)
    # Local bound: its rows are fixed for every tau up to an upper bracket b
    # (growth taken at |q(b) - q(tau0)|), so each level of the bisection costs
    # one row computation and linear tests on G + Q values (the pairs that
    # take their geom's row compared with their smallest slack). The proposal
    # only picks tau1; ``step`` certifies with the exact local bound.
    plan = self.scene.local_motion
    if dirs is not None:
      # the selected environment pairs pass with the local bound within their
      # slack or the directional one within g - e_c (one endpoint: no advance
      # beyond 1); the others with the local bound (per geom, smallest slack)
      sel, dg, dc = dirs
      G = self.L.shape[0]
      slack_sel = slack[sel]
      slack_dir = (dg - jnp.broadcast_to(ctx.c_eff, slack.shape)[sel]) * min(self.advance, 1.0)
      row_of_sel = jnp.asarray(np.where(plan.is_own, G + plan.own_slot, plan.pair_geom))[sel]
      slack = slack.at[sel].set(jnp.inf)
    slack_geom = jax.ops.segment_min(jnp.where(plan.is_own, jnp.inf, slack), plan.pair_geom,
                                     num_segments=self.L.shape[0])
    slack_rows = jnp.concatenate([slack_geom, slack[plan.own]])
    def fits_with(rows, tau):
      adq = jnp.abs(self.q_at(ctx, tau) - q_tau0)
      ok = jnp.all(scene_motion.rows_times(rows[0], adq) <= slack_rows)
      if dirs is None:
        return ok
      local_sel = scene_motion.rows_times(rows[1], adq)
      drop = scene_directional.selected_drop(self.scene.directional, dc, *rows[2:], adq)
      return ok & jnp.all((local_sel <= slack_sel) | (drop <= slack_dir))
    def rows_at(tau):   # geom rows and own rows stacked (transposed): one product a halving
      rows_geom, rows_own = scene_motion.local_rows(plan, lever,
                                                    jnp.abs(self.q_at(ctx, tau) - q_tau0))
      rows_t = jnp.concatenate([rows_geom, rows_own]).T
      if dirs is None:
        return (rows_t,)
      return (rows_t, rows_t[:, row_of_sel],
              *scene_directional.selected_rows(self.scene.directional, sel, rows_geom))
    rows_end = rows_at(ctx.tau_end)
    a, b = self._bisect(lambda t: fits_with(rows_end, t), tau0, ctx.tau_end,
                        self.bisection_steps // 2)
    rows_b = rows_at(b)
    a, _ = self._bisect(lambda t: fits_with(rows_b, t), a, b,
                        self.bisection_steps - self.bisection_steps // 2)
    whole = fits_with(rows_end, ctx.tau_end)
    return jnp.maximum(jnp.where(whole, ctx.tau_end, a), t_next_sample), self._whole(whole)

  def _whole(self, fits_end):
    # with advance > 1 a fit is only certified with the second endpoint
    return fits_end if self.advance <= 1 else jnp.zeros_like(fits_end)

  @staticmethod
  def _bisect(fits, a, b, steps):
    """``steps`` halvings of ``[a, b]`` keeping ``fits(a)`` (or a the start) and not ``fits(b)``."""
    def body(_, ab):
      lo, hi = ab
      mid = 0.5 * (lo + hi)
      f = fits(mid)
      return jnp.where(f, mid, lo), jnp.where(f, hi, mid)
    return fixed_loop(steps, body, (a, b))

  def init(self, ctx):
    """State before any evaluation (the first ``step`` evaluates t = 0)."""
    dtype = ctx.q.dtype
    P = self.pg.shape[0]
    zero = jnp.zeros((), dtype)
    status = jnp.where(ctx.ok0, -1, Reason.NON_FINITE_INPUT).astype(jnp.int32)
    state = dict(status=status, started=jnp.asarray(False), tau0=zero, q_tau0=ctx.q,
                 d0=jnp.full((P,), jnp.inf, dtype), tau1=zero, lever=self.L,
                 evals=jnp.zeros((), jnp.int32), dmin=jnp.asarray(jnp.inf, dtype),
                 pmin=jnp.int32(-1), mmin=jnp.asarray(jnp.inf, dtype), mpair=jnp.int32(-1),
                 vtime=jnp.asarray(jnp.inf, dtype), vpair=jnp.int32(-1),
                 wpair=jnp.int32(-1), wtau=zero)
    if self.directional:
      state.update(zip(("dsel", "dg", "dc"), self.no_directions(dtype)))
    return state

  def no_directions(self, dtype):
    """Directional terms that certify nothing (before the first evaluation)."""
    K = self.scene.directional.num_selected
    return (jnp.arange(K, dtype=jnp.int32), jnp.full((K,), -jnp.inf, dtype),
            jnp.zeros((K, self.L.shape[1]), dtype))

  def done(self, c):
    """Decided, or out of budget."""
    return (c["status"] >= 0) | (c["evals"] >= self.budget)

  def evaluate(self, ctx, c):
    """(q, pair values) at the time ``tau1`` the walk tries to certify up to."""
    q1 = self.q_at(ctx, c["tau1"])
    sign = deceleration.stop_motion_signs(ctx.qdot) if self.directional else None
    return q1, evaluate_pairs(self.scene, q1, ctx.c_eff, self.exact_per_group,
                              levers=self.local_bound, sign=sign)

  def step(self, ctx, c):
    """One distance evaluation at ``tau1``; a no-op for a candidate that is
    decided or has used its budget."""
    return self.after_evaluation(ctx, c, *self.evaluate(ctx, c))

  def after_evaluation(self, ctx, c, q1, e1):
    """The walk after the evaluation ``e1`` at ``q1 = q(tau1)`` (:meth:`step`)."""
    running0 = (c["status"] < 0) & (c["evals"] < self.budget)
    first = ~c["started"]
    tau0, tau1 = c["tau0"], c["tau1"]
    finite = jnp.all(jnp.isfinite(e1.d))
    hit = e1.hit
    if self.directional:   # the local rows serve both bounds
      reach = jnp.abs(q1 - c["q_tau0"])
      rows = scene_motion.local_rows(self.scene.local_motion, c["lever"], reach)
      m = scene_motion.pair_motion_of_rows(self.scene.local_motion, *rows, reach)
    else:
      m = self.motion(c["q_tau0"], q1, c["lever"])         # (P,)
    # d(t) >= (d0 + d1 - M) / 2 on [tau0, tau1] (1-Lipschitz, monotone joints)
    lb = jnp.minimum(0.5 * (c["d0"] + e1.d - m), jnp.minimum(c["d0"], e1.d))
    if self.directional:   # d(t) >= g - U on the interval, selected environment pairs
      drop = scene_directional.directional_bound(self.scene.directional, c["dsel"], c["dc"],
                                                 rows[0], reach)
      lb = lb.at[c["dsel"]].max(c["dg"] - drop)
    certified = first | jnp.all(lb >= ctx.c_eff)
    new_tau0 = jnp.where(certified, tau1, tau0)
    new_q0 = jnp.where(certified, q1, c["q_tau0"])
    new_d0 = jnp.where(certified, e1.d, c["d0"])
    new_lever = jnp.where(certified, e1.lever, c["lever"]) if self.local_bound else c["lever"]
    dirs = None
    if self.directional:
      dirs = tuple(jnp.where(certified, new_t, old_t) for new_t, old_t in
                   zip(e1.directions, (c["dsel"], c["dg"], c["dc"])))
    nxt, whole = self.propose(ctx, new_tau0, new_q0, new_d0, new_lever, dirs)
    # the rest of the stop certified from tau1 by one endpoint: no evaluation at its end
    rest_certified = certified & whole
    reached_end = certified & (tau1 >= ctx.tau_end) | rest_certified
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
    new = dict(status=status.astype(jnp.int32), started=jnp.asarray(True),
               tau0=jnp.where(rest_certified, ctx.tau_end, new_tau0), q_tau0=new_q0,
               d0=new_d0, lever=new_lever,
               tau1=jnp.where(certified, nxt, 0.5 * (tau0 + tau1)),
               evals=c["evals"] + 1,
               dmin=jnp.minimum(c["dmin"], e1.dmin),
               pmin=jnp.where(e1.dmin < c["dmin"], e1.pmin, c["pmin"]),
               mmin=jnp.minimum(c["mmin"], e1.margin),
               mpair=jnp.where(e1.margin < c["mmin"], e1.worst, c["mpair"]),
               vtime=jnp.where(hit, tau1 * ctx.dt, c["vtime"]),
               vpair=jnp.where(hit, e1.worst, c["vpair"]).astype(jnp.int32),
               # the pair holding the walk back: an undecidable value, else the
               # pair of the smallest margin of its bound over the last interval
               wpair=jnp.where(e1.unsure, e1.unsure_pair,
                               jnp.where(first, e1.worst,
                                         jnp.argmin(lb - ctx.c_eff))).astype(jnp.int32),
               # ... and the end of the interval it is waiting on
               wtau=jnp.where(certified & ~e1.unsure, nxt, tau1))
    if self.directional:
      new.update(dsel=dirs[0], dg=dirs[1], dc=dirs[2])
    return jax.tree_util.tree_map(lambda a, b: jnp.where(running0, a, b), new, c)

  def outcome(self, ctx, c) -> PairOutcome:
    """The :class:`PairOutcome`; still running means UNDECIDED.

    Undecided: ``wpair`` could not be certified beyond ``tau0``; the walk was
    trying to reach ``wtau`` (an undecidable value: at ``wtau`` itself).
    """
    status = jnp.where(c["status"] < 0, Reason.UNDECIDED, c["status"]).astype(jnp.int32)
    return PairOutcome(status, c["vtime"], c["vpair"], c["tau0"] * ctx.dt, c["dmin"],
                       c["pmin"], c["mmin"], c["mpair"], c["evals"], c["wpair"],
                       c["wtau"] * ctx.dt)


def certify_one(scene: Scene, limits: JointLimits, ctx: CandidateContext, budget: int,
                advance: float, exact_per_group: int,
                start: CertifierStart | None = None, bound: str = "local") -> PairOutcome:
  """Certifies the stop of ONE candidate, with the whole ``budget`` of evaluations.

  ``start``: a :class:`~jaxsafe.asb.verdict.CertifierStart` at ``ctx.q`` (e.g.
  from the controller's own evaluation of the current state): it replaces the
  first evaluation (which still counts in ``evaluations``). Without its
  directional terms the first interval is certified by the local bound alone.
  None evaluates them here.
  """
  cert = Certifier(scene, limits, advance, exact_per_group, budget=budget, bound=bound)
  st = cert.init(ctx)
  if start is not None:
    dirs = None
    if cert.directional:
      dirs = (tuple(start.directions) if start.directions is not None
              else cert.no_directions(ctx.q.dtype))
    st = cert.after_evaluation(ctx, st, ctx.q, judge_pairs(start.distance, start.evaluated,
                                                           ctx.c_eff, start.lever, dirs))
  st = jax.lax.while_loop(lambda s: ~cert.done(s), lambda s: cert.step(ctx, s), st)
  return cert.outcome(ctx, st)


def certify_batch(scene: Scene, limits: JointLimits, ctx: CandidateContext, slots: int,
                  budget: int, advance: float, exact_per_group: int,
                  backend: str | None = None, phases: int | None = None,
                  bound: str = "local") -> PairOutcome:
  """Runs the certifier on a batch (leading axis of ``ctx``), compacted into slots.

  Each candidate gets up to ``budget`` evaluations, whatever the rest of the
  batch does; one still running after them ends UNDECIDED. Candidates that
  finish leave their slot to a waiting one (:func:`jaxsafe.lanes.compacted_while`),
  so the work follows the evaluations the candidates need, not the batch size
  times the slowest candidate. Where :func:`tail_phase` says so (GPU), two
  phases: every candidate gets up to ``FIRST_PHASE_EVALUATIONS`` in ``slots``
  slots; the few still running continue in ``slots // 8`` slots (at least 32,
  at most ``slots``), so that a long tail of hard candidates does not keep all
  slots stepping. The verdicts are the same either way.
  """
  cert = Certifier(scene, limits, advance, exact_per_group, budget=budget, bound=bound)
  done = cert.done
  num_lanes = jax.tree_util.tree_leaves(ctx)[0].shape[0]
  two_phases = tail_phase(num_lanes, min(slots, num_lanes), backend, phases)
  first = min(budget, FIRST_PHASE_EVALUATIONS) if two_phases else budget
  st = lanes.compacted_while(cert.step, lambda c: done(c) | (c["evals"] >= first),
                             cert.init, ctx, slots=slots)
  if first < budget:
    running = ~jax.vmap(done)(st)
    order = jnp.argsort(~running, stable=True)          # running candidates first
    take = lambda tree: jax.tree_util.tree_map(lambda a: a[order], tree)
    st_sorted = take(st)
    tail = lanes.compacted_while(
        lambda op, c: cert.step(op[0], c), done, lambda op: op[1], (take(ctx), st_sorted),
        slots=tail_slots(slots), num_active=jnp.sum(running.astype(jnp.int32)))
    # lanes past num_active come back as zeros: keep their phase-1 state
    keep = running[order]
    merged = jax.tree_util.tree_map(
        lambda part, old: jnp.where(keep.reshape(keep.shape + (1,) * (part.ndim - 1)), part, old),
        tail, st_sorted)
    st = jax.tree_util.tree_map(lambda full, m: full.at[order].set(m), st, merged)
  return jax.vmap(cert.outcome)(ctx, st)


# On CPU one phase when the batch holds at least this many slots' worth of candidates,
_ONE_PHASE_BATCH_PER_SLOT = 64
# or at most this many candidates (the run is well under the second copy's compile time).
_ONE_PHASE_SMALL_BATCH = 256


def tail_slots(slots: int) -> int:
  """Slots of :func:`certify_batch`'s second phase: an eighth, at least 32, at most ``slots``."""
  return min(slots, max(slots // 8, 32))


def tail_phase(batch: int, slots: int, backend: str | None = None,
               phases: int | None = None) -> bool:
  """Whether :func:`certify_batch` runs the hard tail in a second, narrower phase.

  The second phase costs a second compiled copy of the certifier step (about
  twice the compile time: cutter head 10.2 s instead of 5.3 s at B = 64..1000)
  and saves the steps of idle slots while the last, hard candidates finish.
  ``phases`` (1 or 2) decides; by default (None): two on a GPU (wide slots
  freed); on CPU two only for batches between 256 and 64 x ``slots``.
  Measured on the 2-core VM (cutter head, float64, certified, one phase
  against two): B = 64 run 0.25 vs 0.14 s, B = 256 0.55 vs 0.32 s, B = 1,000
  1.01 vs 0.71 s; float32 at B = 10^4 (512 slots) 0.95-1.01 x, and on the
  plane scene (cheap evaluations, so the tail is a larger share) 1.2-1.6 x
  slower. Up to 256 candidates the run stays under a second and the 5 s of
  compile saved dominate unless the same shape is called many times (pass
  ``phases=2`` then); very large batches (arm maps, chunked sweeps) compile
  once and keep the tail small. Never where the second phase would not be
  narrower (``slots <= 32``): it would only repeat the first phase's step.
  The verdicts are the same either way.
  """
  if phases is not None:
    return phases == 2 and tail_slots(slots) < slots
  if tail_slots(slots) >= slots:
    return False
  backend = jax.default_backend() if backend is None else backend
  if backend != "cpu":
    return True
  return _ONE_PHASE_SMALL_BATCH < batch < _ONE_PHASE_BATCH_PER_SLOT * slots


def default_slots(batch: int, backend: str | None = None) -> int:
  """Default number of candidates :func:`certify_batch` evaluates at once.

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
