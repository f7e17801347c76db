"""Can the motors make the stop? Joint torques along the maximum-deceleration stop.

The ASB (Sect. 4.5) certifies the stop (32) -- each joint braking at the
constant ``alpha a_max`` (``alpha a_min``) -- against the joint limits and
collisions. A real joint brakes with the torque
``tau = M(q) qddot + C(q, qdot) qdot + g(q) - qfrc_passive`` (``jaxsafe.dynamics.rne``),
which must stay inside the actuators' range (``jaxsafe.dynamics.limits``):
a constant ``a_max`` can ask for more than the motors have.

Continuous model checked. The stop's samples ``(q_k, qdot_k)`` are those of
:func:`jaxsafe.deceleration.stop_state`; over the control period
``[k dt, (k+1) dt]`` the executed motion has the period's constant
acceleration ``qddot_k = (qdot_{k+1} - qdot_k) / dt`` and its velocity
between ``qdot_k`` and ``qdot_{k+1}``. Its position lies in the hull of
``q_k``, ``q_k + dt qdot_k`` and the velocity ramp's own positions: a motion
whose velocity is linear between the samples' velocities runs ahead of the
paper's positions (Sect. 2, ``q`` linear between samples) by
``r_k = dt (qdot_0 - qdot_k) / 2`` at ``k dt``, so the box reaches
``q_k + r_k + dt (qdot_k + qdot_{k+1}) / 2``. The box holds the paper's
linear interpolation of the samples and the continuous ramp from
``(q_0, qdot_0)`` alike.
The torque is bounded over the WHOLE box by interval arithmetic
(:func:`jaxsafe.dynamics.rne.torque_enclosure`, rounding included), so
"feasible" holds for every state of every period, not only at the samples.
After the stop the robot rests at ``q_K`` and its motors hold it against
gravity: that state (``qdot = qddot = 0``) is checked too. ``steps_per_box``
periods may share one box (their hull): fewer, wider boxes, a looser bound,
still conservative.

Two tiers (:func:`torque_check`). Each box's bound is the intersection of two
interval recursions (``rne.torque_enclosure``); the body-frame one alone keeps
most boxes inside the range (about 96 % on the payload arm) at a third of the
cost. So every box gets the body-frame bound, and only the boxes it cannot
decide -- gathered across the batch -- get the world-frame one intersected with
it: the same verdict, joint and time as both on every box, for a fraction of the work.
The boxes after the stop (every joint at rest) share one bound.

Kernels are written for one candidate; :func:`torque_check` vmaps them over
the batch in one place (and gathers the second tier's boxes across it).
"""

from __future__ import annotations

import dataclasses
import weakref
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from jaxsafe import deceleration, validation
from jaxsafe.asb.check import asb_check, check_arguments, stop_horizon_steps
from jaxsafe.asb.verdict import AsbResult, Reason
from jaxsafe.dynamics import interval as iv
from jaxsafe.dynamics import rne
from jaxsafe.dynamics.limits import TorqueLimits, torque_limits_from_model
from jaxsafe.limits import JointLimits
from jaxsafe.rounding import sum_rounding_bound
from jaxsafe.scene import Scene

__all__ = ["TorqueModel", "torque_model", "scene_torque_limits", "TorqueResult",
           "torque_check", "stop_torques", "stop_torque_bounds", "TorqueAsbResult",
           "asb_torque_check", "feasible_deceleration_scale", "box_margins",
           "check_torque_limits"]


@dataclasses.dataclass(frozen=True, eq=False)
class TorqueModel:
  """Static dynamics data of a scene's robot (build with :func:`torque_model`)."""

  plan: rne.DynamicsPlan
  mjx_model: object          # mjx model of the constraint-free copy
  qpos0: np.ndarray
  qpos_adr: np.ndarray
  dof_adr: np.ndarray
  joint_names: tuple


_MODELS = weakref.WeakKeyDictionary()


def torque_model(scene: Scene) -> TorqueModel:
  """The :class:`TorqueModel` of ``scene`` (built once per scene).

  Raises:
    ValueError: forces the dynamics do not model (``rne.dynamics_plan``), by name.
  """
  if not isinstance(scene, Scene):
    raise ValueError(f"torque_model: scene must be a jaxsafe Scene, got {type(scene).__name__}")
  if scene not in _MODELS:
    m = rne.constraint_free_model(scene.mj_model)
    plan = rne.dynamics_plan(m, scene.joint_ids, scene.joint_names)
    with jax.ensure_compile_time_eval():   # may be first called under jit: concrete arrays
      mjx_model = mjx.put_model(m)
    _MODELS[scene] = TorqueModel(
        plan=plan, mjx_model=mjx_model, qpos0=m.qpos0.copy(), qpos_adr=scene.qpos_adr.copy(),
        dof_adr=m.jnt_dofadr[scene.joint_ids].copy(), joint_names=scene.joint_names)
  return _MODELS[scene]


def scene_torque_limits(scene: Scene, tau_max=None, dtype=None) -> TorqueLimits:
  """The robot joints' torque limits read from the scene's model
  (:func:`jaxsafe.dynamics.limits.torque_limits_from_model`)."""
  return torque_limits_from_model(scene.mj_model, scene.joint_ids, scene.joint_names,
                                  tau_max=tau_max, dtype=dtype)


class TorqueResult(NamedTuple):
  """Torque verdicts of a batch of B stops (leading axis B).

  Attributes:
    feasible: (B,) bool, True only if the torque bound stays inside the range
      over every period of the stop and at rest after it.
    reason: (B,) int32 :class:`~jaxsafe.asb.verdict.Reason`: SAFE, TORQUE_LIMIT,
      or a start-state reason (NON_FINITE_INPUT, INITIAL_VELOCITY_LIMIT: the
      horizon covers velocities within the limits only, HORIZON_EXCEEDED).
    violation_joint: (B,) int32, the joint whose bound first leaves its range (-1: none).
    violation_time: (B,) start [s] of the first box (``steps_per_box`` periods)
      where a bound leaves the range (inf: none).
    margin: (B, n) per joint, a certified lower bound of
      ``min over the stop of min(tau_max - tau, tau - tau_min)`` [N m or N]:
      >= 0 for every joint whenever ``feasible`` (NaN for a rejected start).
      A box the body-frame bound decides contributes that bound's margin (it
      can lie below the two bounds' intersection, never above the true margin).
    margin_time: (B, n) start [s] of the box where that bound is smallest.
  """

  feasible: jax.Array
  reason: jax.Array
  violation_joint: jax.Array
  violation_time: jax.Array
  margin: jax.Array
  margin_time: jax.Array


def _step_box(limits, q, qdot, dt, alpha, k):
  """Bounds of the state over period k (module docstring), rounding included:
  (q_lo, q_hi, qd_lo, qd_hi, qdd_lo, qdd_hi), each (n,)."""
  qa, va = deceleration.stop_state(limits, q, qdot, dt, k, alpha)
  _, vb = deceleration.stop_state(limits, q, qdot, dt, k + 1, alpha)
  return _period_box(limits, q, qdot, dt, alpha, k, qa, va, vb)


def _period_box(limits, q, qdot, dt, alpha, k, qa, va, vb):
  """:func:`_step_box` from the stop's states at k and k + 1: (q_k, qdot_k) = (qa, va),
  qdot_{k+1} = vb."""
  dtype = limits.dtype
  qc = qa + dt * va
  qr = qa + 0.5 * dt * (qdot - va)          # the velocity ramp's position at k dt
  qe = qr + 0.5 * dt * (va + vb)            # and at (k + 1) dt
  kf = jnp.asarray(k, dtype)
  decel = jnp.maximum(-limits.a_min, limits.a_max) * alpha
  # closed-form errors: terms up to dt (k + 1) |qdot(0)| in q, |qdot(0)| + a dt in qdot
  eq = sum_rounding_bound(dtype, q, 2 * dt * (kf + 2) * qdot)
  ev = sum_rounding_bound(dtype, qdot, qdot, decel * dt)
  acc = (vb - va) / dt
  ea = 2 * ev / dt
  q_lo = jnp.minimum(jnp.minimum(qa, qc), jnp.minimum(qr, qe))
  q_hi = jnp.maximum(jnp.maximum(qa, qc), jnp.maximum(qr, qe))
  return (q_lo - eq, q_hi + eq,
          jnp.minimum(va, vb) - ev, jnp.maximum(va, vb) + ev, acc - ea, acc + ea)


def _box_state(limits, q, qdot, dt, alpha, b, num_steps, steps_per_box):
  """Intervals (q, qdot, qddot), each (n,), holding every state of box b: the hull of
  periods ``b steps_per_box ...`` (clamped to num_steps) of :func:`_step_box`. The
  periods share their end states (steps_per_box + 1 closed forms, not 2 steps_per_box)."""
  ks = jnp.minimum(b * steps_per_box + jnp.arange(steps_per_box), num_steps)
  ends = jnp.concatenate([ks, ks[-1:] + 1])
  qs, vs = jax.vmap(lambda k: deceleration.stop_state(limits, q, qdot, dt, k, alpha))(ends)
  # period j ends at k_j + 1: the next period's start, or (clamped) the last end state
  vb = jnp.where((ks[1:] == ks[:-1] + 1)[:, None], vs[1:-1], vs[-1])
  vb = jnp.concatenate([vb, vs[-1:]])
  lo_q, hi_q, lo_v, hi_v, lo_a, hi_a = jax.vmap(
      lambda k, qa, va, v1: _period_box(limits, q, qdot, dt, alpha, k, qa, va, v1))(
          ks, qs[:-1], vs[:-1], vb)
  return (iv.box(lo_q.min(0), hi_q.max(0)), iv.box(lo_v.min(0), hi_v.max(0)),
          iv.box(lo_a.min(0), hi_a.max(0)))


def _num_boxes(num_steps, steps_per_box):
  return -(-(num_steps + 1) // steps_per_box)


def stop_torque_bounds(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=1.0, *,
                       num_steps: int, steps_per_box: int = 1):
  """Torque enclosures along the stop of ONE candidate, box by box.

  Args:
    scene: the scene (static); limits: joint limits; q, qdot: (n,) start.
    dt: control period [s]; alpha: deceleration scale (ASB2, Sect. 4.5.2).
    num_steps: periods covered (static): boxes hold periods 0..num_steps, the
      last at rest when the stop is shorter.
    steps_per_box: periods per box (static).

  Returns:
    (tau_lo, tau_hi, t0): (NB, n) lower and upper torque bounds and (NB,) the
    box start times [s], ``NB = ceil((num_steps + 1) / steps_per_box)``.
  """
  tm = torque_model(scene)
  nb = _num_boxes(num_steps, steps_per_box)

  def one_box(b):
    tau = rne.torque_enclosure(
        tm.plan, *_box_state(limits, q, qdot, dt, alpha, b, num_steps, steps_per_box))
    return iv.lower(tau), iv.upper(tau)

  # one box at a time: a (B, NB) batch of enclosures would not fit in memory
  lo, hi = jax.lax.map(one_box, jnp.arange(nb))
  return lo, hi, jnp.arange(nb) * steps_per_box * dt


def box_margins(tau_lo, tau_hi, torque_limits: TorqueLimits):
  """Per box and joint, the certified margin ``min(tau_max - tau_hi, tau_lo - tau_min)``
  (NaN stays NaN: never a margin)."""
  dtype = tau_lo.dtype
  tmin = jnp.asarray(torque_limits.tau_min, dtype)
  tmax = jnp.asarray(torque_limits.tau_max, dtype)
  return jnp.minimum(tmax - tau_hi, tau_lo - tmin)


class _Start(NamedTuple):
  """One candidate's start checks and the sanitized state its stop is built from."""

  finite: jax.Array      # inputs finite and valid
  vel_bad: jax.Array     # start velocity outside the limits
  long: jax.Array        # stop longer than num_steps
  steps: jax.Array       # periods until every joint rests
  q: jax.Array
  qdot: jax.Array
  dt: jax.Array
  alpha: jax.Array


def _start(limits, torque_limits, q, qdot, dt, alpha, num_steps):
  """:class:`_Start` of ONE candidate (a rejected one gets a harmless stand-in state)."""
  dtype = limits.dtype
  q, qdot = jnp.asarray(q, dtype), jnp.asarray(qdot, dtype)
  dt, alpha = jnp.asarray(dt, dtype), jnp.asarray(alpha, dtype)
  finite = (jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qdot)) & jnp.isfinite(dt)
            & (dt > 0) & jnp.isfinite(alpha) & (alpha > 0) & (alpha <= 1) & limits.valid()
            & torque_limits.valid())
  vel_bad = jnp.any((qdot < limits.v_min) | (qdot > limits.v_max))
  q_s = jnp.where(finite, q, 0.5 * (limits.q_min + limits.q_max))
  qdot_s = jnp.where(finite & ~vel_bad, qdot, 0.0)
  dt_s, alpha_s = jnp.where(finite, dt, 1.0), jnp.where(finite, alpha, 1.0)
  steps = jnp.max(deceleration.stop_steps(limits, qdot_s, dt_s, alpha_s))
  return _Start(finite, vel_bad, steps > num_steps, steps, q_s, qdot_s, dt_s, alpha_s)


def _finish(st: _Start, lo, hi, t0, torque_limits) -> TorqueResult:
  """TorqueResult fields of ONE candidate from its boxes' torque bounds (NB, n)."""
  dtype = lo.dtype
  t0 = t0.astype(dtype)
  box_margin = box_margins(lo, hi, torque_limits)
  bad = ~(box_margin >= 0)                                  # NaN: not feasible
  margin = jnp.min(box_margin, axis=0)
  margin = jnp.where(jnp.any(jnp.isnan(box_margin), axis=0), jnp.nan, margin)
  margin_time = t0[jnp.argmin(jnp.where(jnp.isnan(box_margin), -jnp.inf, box_margin), axis=0)]
  box_bad = jnp.any(bad, axis=1)
  first = jnp.argmax(box_bad)
  any_bad = jnp.any(box_bad)
  joint = jnp.argmax(bad[first])
  reason = jnp.where(~st.finite, Reason.NON_FINITE_INPUT,
                     jnp.where(st.vel_bad, Reason.INITIAL_VELOCITY_LIMIT,
                               jnp.where(st.long, Reason.HORIZON_EXCEEDED,
                                         jnp.where(any_bad, Reason.TORQUE_LIMIT, Reason.SAFE))))
  reason = reason.astype(jnp.int32)
  ok = st.finite & ~st.vel_bad & ~st.long
  torque_bad = reason == Reason.TORQUE_LIMIT
  return TorqueResult(
      feasible=reason == Reason.SAFE, reason=reason,
      violation_joint=jnp.where(torque_bad, joint, -1).astype(jnp.int32),
      violation_time=jnp.where(torque_bad, t0[first], jnp.inf),
      margin=jnp.where(ok, margin, jnp.nan),
      margin_time=jnp.where(ok, margin_time, jnp.nan))


def _check_one(scene, limits, torque_limits, q, qdot, dt, alpha, num_steps, steps_per_box):
  """TorqueResult fields of ONE candidate, every box with both enclosures."""
  st = _start(limits, torque_limits, q, qdot, dt, alpha, num_steps)
  lo, hi, t0 = stop_torque_bounds(scene, limits, st.q, st.qdot, st.dt, st.alpha,
                                  num_steps=num_steps, steps_per_box=steps_per_box)
  return _finish(st, lo, hi, t0, torque_limits)


def _chunk(N, share):
  """Boxes per pass of :func:`_refine_where`: about N / share, at least 1024 (or N), at
  most 2^20 (a pass's intermediates grow with it)."""
  return max(1, min(N, 1024), min(-(-N // share), 2**20))


def _refine_where(mask, refine, lo, hi, chunk):
  """``refine(c, b, lo_cb, hi_cb) -> (lo', hi')`` on the boxes (c, b) where ``mask``
  (B, NB), ``chunk`` boxes at a time (gathered: a vmapped check would pay for every
  box); lo, hi (B, NB, n) elsewhere unchanged. The while loop runs
  ceil(count / chunk) times."""
  B, nb = mask.shape
  n = lo.shape[-1]
  N = B * nb
  count = jnp.sum(mask)
  pad = -N % chunk
  order = jnp.nonzero(mask.reshape(-1), size=N + pad, fill_value=N)[0]  # masked first
  lo, hi = lo.reshape(N, n), hi.reshape(N, n)

  def body(c):
    i, lo, hi = c
    idx = jax.lax.dynamic_slice(order, (i * chunk,), (chunk,))
    safe = jnp.minimum(idx, N - 1)
    new_lo, new_hi = jax.vmap(refine)(safe // nb, safe % nb, lo[safe], hi[safe])
    # the fill index N lies outside: dropped
    return (i + 1, lo.at[idx].set(new_lo, mode="drop"), hi.at[idx].set(new_hi, mode="drop"))

  _, lo, hi = jax.lax.while_loop(lambda c: c[0] * chunk < count, body, (0, lo, hi))
  return lo.reshape(B, nb, n), hi.reshape(B, nb, n)


def _tiered_check(scene, limits, torque_limits, q, qdot, dt, alpha, num_steps, steps_per_box):
  """:class:`TorqueResult` of B candidates; each box as :func:`_check_one`'s, in two tiers.

  Tier 1, every box the stop moves in: the body-frame enclosure
  (``rne.body_frame_enclosure``, a third of the cost of both). The boxes after the
  stop (all periods at or past the last joint's rest) share the first such box's
  bound: their states are the same floats (the closed form stops counting at rest),
  so its rounding bound holds for them. A box whose body-frame bound stays inside
  the range on every joint is certified: the intersection with the world frame's
  could only be tighter. Tier 2, the other boxes only (a few percent: their margin
  is small or negative): the world-frame enclosure intersected with it, as
  ``rne.torque_enclosure`` (the same floats, so the same verdict). Both tiers
  gather their boxes across the batch (:func:`_refine_where`). Verdicts are those
  of both enclosures on every box; a margin from tier 1 alone is a certified,
  possibly looser, lower bound.
  """
  plan = torque_model(scene).plan
  nb = _num_boxes(num_steps, steps_per_box)
  B = q.shape[0]
  t0 = jnp.arange(nb) * steps_per_box * jnp.asarray(dt, limits.dtype)
  st = jax.vmap(lambda a, b: _start(limits, torque_limits, a, b, dt, alpha, num_steps))(q, qdot)

  def state(c, b):
    return _box_state(limits, st.q[c], st.qdot[c], st.dt[c], st.alpha[c], b, num_steps,
                      steps_per_box)

  def first_tier(c, b):
    tau = rne.body_frame_enclosure(plan, *state(c, b))
    return iv.lower(tau), iv.upper(tau)

  # the first box at rest (a moving one where the stop fills the horizon: unused then)
  rest_box = jnp.minimum(-(-st.steps // steps_per_box), nb - 1)
  rest_lo, rest_hi = jax.vmap(first_tier)(jnp.arange(B), rest_box)
  moving = jnp.arange(nb)[None, :] * steps_per_box < st.steps[:, None]
  lo = jnp.broadcast_to(rest_lo[:, None], (B, nb, rest_lo.shape[-1]))
  hi = jnp.broadcast_to(rest_hi[:, None], lo.shape)
  lo, hi = _refine_where(moving, lambda c, b, l, h: first_tier(c, b), lo, hi,
                         _chunk(moving.size, 16))
  undecided = ~jnp.all(box_margins(lo, hi, torque_limits) >= 0, axis=-1)

  def second_tier(c, b, lo_cb, hi_cb):
    tau = rne.intersect(lo_cb, hi_cb, rne.world_frame_enclosure(plan, *state(c, b)))
    return iv.lower(tau), iv.upper(tau)

  lo, hi = _refine_where(undecided, second_tier, lo, hi, _chunk(undecided.size, 32))
  return jax.vmap(lambda s, l, h: _finish(s, l, h, t0, torque_limits))(st, lo, hi)


def check_torque_limits(who: str, scene: Scene, torque_limits) -> None:
  """Raises ValueError unless ``torque_limits`` is a valid :class:`TorqueLimits` of the
  scene's joints (every caller of the torque check and the a_max map asks here)."""
  if not isinstance(torque_limits, TorqueLimits):
    raise ValueError(f"{who}: torque_limits must be a TorqueLimits (jaxsafe.asb.torque."
                     f"scene_torque_limits(scene)), got {type(torque_limits).__name__}")
  if torque_limits.n != scene.n:
    raise ValueError(f"{who}: torque_limits have {torque_limits.n} joints, the scene has "
                     f"{scene.n} ({scene.joint_names})")
  torque_limits.check(who)


def _check_torque_arguments(who, scene, limits, torque_limits, q, qdot, dt, alpha,
                            num_steps, steps_per_box):
  check_arguments(who, scene, limits, q, qdot, dt, alpha, None, "certified", 1,
                  num_steps, 1.0, None, None, 0, batched=True)
  check_torque_limits(who, scene, torque_limits)
  validation.integer("steps_per_box", steps_per_box, who, low=1, high=validation.INT32_MAX)
  torque_model(scene)   # refuses unmodelled forces before tracing


def torque_check(scene: Scene, limits: JointLimits, torque_limits: TorqueLimits, q, qdot, dt,
                 alpha=1.0, *, num_steps: int | None = None,
                 steps_per_box: int = 1) -> TorqueResult:
  """Batched torque check of the maximum-deceleration stops (32) of B candidates.

  Args:
    scene: the scene (static); limits: joint limits (their a_max, a_min make the stop).
    torque_limits: the joints' actuator ranges (:func:`scene_torque_limits`).
    q, qdot: (B, n) start states [rad, rad/s].
    dt: control period [s]; alpha: deceleration scale in (0, 1] (ASB2).
    num_steps: periods covered (static); default :func:`stop_horizon_steps`
      (concrete limits, dt and alpha; pass it under ``jit``). A longer stop is
      not feasible (HORIZON_EXCEEDED).
    steps_per_box: periods per enclosure box (static; module docstring).

  Returns:
    :class:`TorqueResult` with leading axis B.

  Raises:
    ValueError: as :func:`jaxsafe.asb.asb_check` for the shared arguments;
      torque_limits not a valid TorqueLimits of the scene's joints; a model
      with forces the dynamics do not model.
  """
  _check_torque_arguments("torque_check", scene, limits, torque_limits, q, qdot, dt, alpha,
                          num_steps, steps_per_box)
  if num_steps is None:
    num_steps = stop_horizon_steps(limits, dt, alpha)
  return _tiered_check(scene, limits, torque_limits, jnp.asarray(q, limits.dtype),
                       jnp.asarray(qdot, limits.dtype), dt, alpha, num_steps, steps_per_box)


def stop_torques(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=1.0, *,
                 num_steps: int):
  """Torques at the control samples of B stops, through ``mjx.inverse``.

  Sample k is ``(q_k, qdot_k)`` of :func:`jaxsafe.deceleration.stop_state` with
  the acceleration of period k, ``(qdot_{k+1} - qdot_k) / dt`` (0 once at rest).

  Args:
    q, qdot: (B, n) start states; num_steps: samples 0..num_steps (static).

  Returns:
    (tau (B, num_steps + 1, n), t (num_steps + 1,) [s]).
  """
  validation.integer("num_steps", num_steps, "stop_torques", low=0,
                     high=validation.INT32_MAX - 1)
  tm = torque_model(scene)

  def sample(q0, v0, k):
    qa, va = deceleration.stop_state(limits, q0, v0, dt, k, alpha)
    _, vb = deceleration.stop_state(limits, q0, v0, dt, k + 1, alpha)
    return rne.mjx_torques(tm.mjx_model, tm.qpos0, tm.qpos_adr, tm.dof_adr, qa, va,
                           (vb - va) / dt)

  ks = jnp.arange(num_steps + 1)
  one = lambda q0, v0: jax.vmap(lambda k: sample(q0, v0, k))(ks)
  q = jnp.asarray(q, limits.dtype)
  qdot = jnp.asarray(qdot, limits.dtype)
  return jax.vmap(one)(q, qdot), ks * dt


class TorqueAsbResult(NamedTuple):
  """The certified ASB with the torque check (:func:`asb_torque_check`).

  Attributes:
    result: the :class:`~jaxsafe.asb.verdict.AsbResult`, its verdict merged:
      a stop the ASB certifies whose torque check fails is not safe with the
      torque check's reason (TORQUE_LIMIT, with ``violation_joint`` and
      ``violation_time`` the torque check's; HORIZON_EXCEEDED for a
      ``torque_steps`` shorter than the stop), as is one whose torque
      violation comes before its collision or joint-limit violation.
    torque: the :class:`TorqueResult` (None when ``torque=False``).
    asb: the ASB's own result, before merging.
  """

  result: AsbResult
  torque: TorqueResult | None
  asb: AsbResult


def _merge(asb: AsbResult, tq: TorqueResult) -> AsbResult:
  """The ASB's verdict with the torque check's: a stop the ASB certifies whose torque
  check fails (any reason) is not safe with the torque check's reason; a torque
  violation before the ASB's definite violation is reported instead of it."""
  definite = (asb.reason == Reason.COLLISION) | (asb.reason == Reason.POSITION_LIMIT)
  torque_limit = tq.reason == Reason.TORQUE_LIMIT
  earlier = definite & torque_limit & (tq.violation_time < asb.violation_time)
  use = (asb.safe & ~tq.feasible) | earlier
  # the torque check certifies nothing past its violation (or at all, for a start reason)
  torque_until = jnp.where(torque_limit, tq.violation_time, 0.0)
  return asb._replace(
      safe=asb.safe & tq.feasible,
      reason=jnp.where(use, tq.reason, asb.reason).astype(jnp.int32),
      violation_time=jnp.where(use, tq.violation_time, asb.violation_time),
      violation_pair=jnp.where(use, -1, asb.violation_pair).astype(jnp.int32),
      violation_joint=jnp.where(use, tq.violation_joint, asb.violation_joint).astype(jnp.int32),
      certified_until=jnp.where(use, jnp.minimum(asb.certified_until, torque_until),
                                asb.certified_until))


def asb_torque_check(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=1.0,
                     clearance=None, *, torque: bool = True,
                     torque_limits: TorqueLimits | None = None,
                     steps_per_box: int = 1, torque_steps: int | None = None,
                     **asb_options) -> TorqueAsbResult:
  """The ASB check (:func:`jaxsafe.asb.asb_check`) and, with ``torque``, the torque check.

  A stop is safe when the ASB certifies it AND its torques are certified
  inside the actuators' ranges (:func:`torque_check`).

  Args:
    scene, limits, q, qdot, dt, alpha, clearance: as :func:`~jaxsafe.asb.asb_check`.
    torque: the mode flag: False gives the plain ASB (``torque`` None).
    torque_limits: default :func:`scene_torque_limits` (the model's, in the
      limits' dtype).
    steps_per_box, torque_steps: :func:`torque_check`'s ``steps_per_box`` and
      ``num_steps``.
    **asb_options: the keyword options of :func:`~jaxsafe.asb.asb_check`.
  """
  validation.boolean("torque", torque, "asb_torque_check")
  if torque:
    if torque_limits is None:
      torque_limits = scene_torque_limits(scene, dtype=limits.dtype)
    _check_torque_arguments("asb_torque_check", scene, limits, torque_limits, q, qdot, dt,
                            alpha, torque_steps, steps_per_box)
  res = asb_check(scene, limits, q, qdot, dt, alpha, clearance, **asb_options)
  if not torque:
    return TorqueAsbResult(res, None, res)
  tq = torque_check(scene, limits, torque_limits, q, qdot, dt, alpha, num_steps=torque_steps,
                    steps_per_box=steps_per_box)
  return TorqueAsbResult(_merge(res, tq), tq, res)


def feasible_deceleration_scale(scene: Scene, limits: JointLimits, torque_limits: TorqueLimits,
                                q, qdot, dt, *, low: float = 0.1, high: float = 1.0,
                                iterations: int = 10, steps_per_box: int = 1,
                                num_steps: int | None = None):
  """What a_max may a user declare? A torque-feasible deceleration scale per state.

  For each state, bisection on ``s`` in ``[low, high]``: the stop (32) with the
  accelerations ``s a_max`` and ``s a_min`` is torque-checked
  (:func:`torque_check`, certified) at each trial ``s``. The returned ``s`` is
  certified feasible for that state's stop (0 where not even ``low`` is).
  Feasibility need not be monotone in ``s`` (a slower stop rests elsewhere):
  the result is a certified feasible scale, within ``(high - low) / 2^iterations``
  of the largest feasible one where it is; not proved the largest otherwise.
  ``min`` over a set of states gives a scale for every stop from it:
  ``s * limits.a_max`` is then an a_max the motors can make from each state.

  Args:
    scene, limits, torque_limits, q, qdot, dt: as :func:`torque_check` (q, qdot (B, n)).
    low, high: the bracket, ``0 < low < high`` (concrete); the horizon covers the
      slowest stop, at ``low``.
    iterations: bisection steps (static).
    steps_per_box: as :func:`torque_check`.
    num_steps: the horizon (static); default :func:`stop_horizon_steps` at
      ``alpha = low`` (concrete limits and dt: pass it under ``jit``).

  Returns:
    (B,) scale per state (0: not feasible at ``low``).
  """
  who = "feasible_deceleration_scale"
  _check_torque_arguments(who, scene, limits, torque_limits, q, qdot, dt, 1.0, num_steps,
                          steps_per_box)
  validation.real_scalar("low", low, who, low=0.0, low_open=True)
  validation.real_scalar("high", high, who, low=float(low), low_open=True)
  validation.integer("iterations", iterations, who, low=0, high=64)
  if num_steps is None:
    num_steps = stop_horizon_steps(limits, dt, float(low))
  dtype = limits.dtype
  q, qdot = jnp.asarray(q, dtype), jnp.asarray(qdot, dtype)

  def feasible(scale):
    def one(q0, v0, s):
      lim = dataclasses.replace(limits, a_max=limits.a_max * s, a_min=limits.a_min * s)
      return _check_one(scene, lim, torque_limits, q0, v0, dt, 1.0, num_steps,
                        steps_per_box).feasible
    return jax.vmap(one)(q, qdot, scale)

  B = q.shape[0]
  lo = jnp.full(B, low, dtype)
  hi = jnp.full(B, high, dtype)

  # one check per pass (one compiled copy): pass 0 tries high, pass 1 low, then bisection
  def step(i, c):
    a, b, ok_hi, ok_lo = c
    trial = jnp.where(i == 0, hi, jnp.where(i == 1, lo, 0.5 * (a + b)))
    ok = feasible(trial)
    bisect = i >= 2
    return (jnp.where(bisect & ok, trial, a), jnp.where(bisect & ~ok, trial, b),
            jnp.where(i == 0, ok, ok_hi), jnp.where(i == 1, ok, ok_lo))

  no = jnp.zeros(B, bool)
  a, _, ok_hi, ok_lo = jax.lax.fori_loop(0, iterations + 2, step, (lo, hi, no, no))
  return jnp.where(ok_hi, hi, jnp.where(ok_lo, a, 0.0))
