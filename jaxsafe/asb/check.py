"""The public ASB checks: one candidate, a batch, and both stops of Algorithm 2.

No ``jax.jit`` here: the caller decides where to compile, e.g.
``jax.jit(functools.partial(asb_check, scene, mode="sampled", num_steps=n))``
with limits, q, qdot, dt, alpha and clearance as traced arguments (changing
them does not recompile).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.asb.certified import MOTION_BOUNDS, certify_batch, certify_one, default_slots
from jaxsafe.asb.sampled import check_samples
from jaxsafe.asb.verdict import AsbResult, CertifierStart, finalize_result, prepare_candidate
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene

__all__ = [
    "asb_check",
    "asb_check_one",
    "asb1_and_asb2_check",
    "BothStopsResult",
    "stop_horizon_steps",
    "check_arguments",
]

_MODES = ("certified", "sampled")


def _check_mode(mode):
  if mode not in _MODES:
    raise ValueError(f"mode must be 'certified' or 'sampled', got {mode!r}")


def check_arguments(who, scene, limits, q, qdot, dt, alpha, clearance, mode, budget,
                     num_steps, advance, tolerance, slots, exact_per_group, batched):
  """Checks every argument of an ASB check before tracing; each error names it
  (``who`` names the caller in the messages). Used by :func:`asb_check`,
  :func:`asb_check_one` and the arm maps (``jaxsafe.sweep.arm``)."""
  if not isinstance(scene, Scene):
    raise ValueError(f"{who}: scene must be a jaxsafe Scene, got {type(scene).__name__}")
  if not isinstance(limits, JointLimits):
    raise ValueError(f"{who}: limits must be a JointLimits, got {type(limits).__name__}")
  if limits.n != scene.n:
    raise ValueError(f"{who}: limits have {limits.n} joints, the scene has {scene.n} "
                     f"({scene.joint_names})")
  validation.joint_limits(who, limits, scene)
  for name, x in (("q", q), ("qdot", qdot)):
    validation.joint_positions(scene, name, x, who, batched=batched)
  if np.shape(q) != np.shape(qdot):
    raise ValueError(f"{who}: q and qdot shapes differ: {np.shape(q)} vs {np.shape(qdot)}")
  if batched and np.shape(q)[0] == 0:
    # nothing to check; the compacted driver cannot gather from an empty batch
    raise ValueError(f"{who}: q and qdot hold no candidate (batch size B = 0); "
                     "give at least one state of shape (1, n)")
  # in the limits' dtype too: 1e-50 s is 0 in float32 (as validation.positive_scalar)
  validation.control_period(who, dt, limits.dtype)
  validation.in_range("alpha", alpha, who, dtype=limits.dtype)
  if clearance is not None:
    validation.in_range("clearance", clearance, who, dtype=limits.dtype)
  if tolerance is not None:
    validation.real_scalar("tolerance", tolerance, who, low=0.0)
  _check_mode(mode)
  # int32 in the graph: a larger value would wrap around
  validation.int32_option("budget", budget, who, low=validation.RANGES["budget"].low)
  validation.int32_option("num_steps", num_steps, who, low=1, optional=True)
  validation.int32_option("slots", slots, who, low=1, optional=True)
  validation.int32_option("exact_per_group", exact_per_group, who, low=0)
  validation.real_scalar("advance", advance, who, low=0.0, high=2.0, low_open=True, high_open=True)


def _check_motion_bound(who, motion_bound):
  if motion_bound not in MOTION_BOUNDS:
    raise ValueError(f"{who}: motion_bound must be one of {', '.join(map(repr, MOTION_BOUNDS))},"
                     f" got {motion_bound!r}")


def _check_start(scene, start, mode):
  """``start`` of :func:`asb_check_one`: a :class:`CertifierStart` of this scene's shapes."""
  if mode != "certified":
    raise ValueError("asb_check_one: start is for mode='certified' only")
  if not isinstance(start, CertifierStart):
    raise ValueError(f"asb_check_one: start must be a jaxsafe.asb.CertifierStart (see "
                     f"jaxsafe.asb.certifier_start), got {type(start).__name__}")
  K = scene.directional.num_selected
  named = [("distance", start.distance, (scene.num_pairs,)),
           ("evaluated", start.evaluated, (scene.num_pairs,)),
           ("lever", start.lever, (len(scene.robot_geoms), scene.n))]
  if start.directions is not None:
    if not isinstance(start.directions, (tuple, list)) or len(start.directions) != 3:
      raise ValueError("asb_check_one: start.directions must be (selected, g, c)")
    named += [("selected", start.directions[0], (K,)), ("g", start.directions[1], (K,)),
              ("c", start.directions[2], (K, scene.n))]
  for name, x, shape in named:
    if np.shape(x) != shape:
      raise ValueError(f"asb_check_one: start's {name} has shape {np.shape(x)}, expected {shape}")


def stop_horizon_steps(limits: JointLimits, dt: float, alpha: float = 1.0) -> int:
  """Static number of steps that covers every stop from ``|qdot| <= v``-limits.

  ``max_j ceil(max(v_max_j, -v_min_j) / (alpha a_j dt))`` (concrete values only).
  """
  v = np.maximum(np.asarray(limits.v_max), -np.asarray(limits.v_min))
  a = np.minimum(np.asarray(limits.a_max), -np.asarray(limits.a_min)) * float(alpha)
  return int(np.max(np.ceil(v / (a * float(dt)) - 1e-9)))


def asb_check_one(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=1.0,
                  clearance=None, *, mode: str = "certified", budget: int = 48,
                  num_steps: int | None = None, advance: float = 1.0,
                  tolerance=None, exact_per_group: int = 2, start=None,
                  motion_bound: str = "local") -> AsbResult:
  """ASB check of ONE candidate, ``q``, ``qdot`` of shape (n,) (see :func:`asb_check`).

  In certified mode the candidate gets the whole ``budget`` of evaluations.
  ``start`` (certified mode): a :class:`~jaxsafe.asb.verdict.CertifierStart`,
  the clearance values and local levers already computed at ``q``
  (:func:`~jaxsafe.asb.verdict.certifier_start`), to skip the first evaluation.
  """
  check_arguments("asb_check_one", scene, limits, q, qdot, dt, alpha, clearance, mode, budget,
                   num_steps, advance, tolerance, None, exact_per_group, batched=False)
  _check_motion_bound("asb_check_one", motion_bound)
  if start is not None:
    _check_start(scene, start, mode)
  ctx = prepare_candidate(scene, limits, q, qdot, dt, alpha, clearance, tolerance)
  if mode == "certified":
    pairs = certify_one(scene, limits, ctx, budget, advance, exact_per_group, start,
                        bound=motion_bound)
  else:
    if num_steps is None:
      num_steps = stop_horizon_steps(limits, dt, alpha)
    pairs = check_samples(scene, limits, ctx, num_steps, exact_per_group)
  return finalize_result(ctx, pairs, mode, num_steps)


def asb_check(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=1.0,
              clearance=None, *, mode: str = "certified", budget: int = 48,
              num_steps: int | None = None, advance: float = 1.0,
              tolerance=None, slots: int | None = None,
              exact_per_group: int = 2, phases: int | None = None,
              motion_bound: str = "local") -> AsbResult:
  """Batched ASB check: is the maximum-deceleration stop of each candidate safe?

  Args:
    scene: the :class:`~jaxsafe.scene.Scene` (static).
    limits: joint limits (array leaves; the controller position limits shrunk
      by the envelope e_j are enforced).
    q: (B, n) joint positions [rad].
    qdot: (B, n) joint velocities [rad/s].
    dt: control period [s].
    alpha: acceleration scale in (0, 1] (1: ASB1, < 1: ASB2, Sect. 4.5.2).
    clearance: e_c [m]: an environment pair closer than this is a collision
      (Sect. 5.1.2). Default ``scene.clearance``. Self pairs (two robot
      geoms, ``scene.pair_is_self``) use ``scene.self_clearance``.
    mode: ``"certified"`` (continuous time, Definition 2) or ``"sampled"``
      (control samples only).
    budget: certified mode: maximum distance evaluations per candidate
      (static); a candidate not decided within it is UNDECIDED (not safe).
    slots: certified mode: candidates evaluated at once (static; default
      :func:`~jaxsafe.asb.certified.default_slots`). Only the speed depends on
      it: every candidate gets its ``budget`` whatever the rest of the batch needs.
    phases: certified mode: 1 or 2 passes of the compacted driver (static;
      default :func:`~jaxsafe.asb.certified.tail_phase`'s rule). Two run the
      hard tail in fewer slots (faster runs of mid-size and GPU batches), one
      compiles in half the time. Only the speed depends on it.
    motion_bound: certified mode: ``"local"`` (default: each geom's lever about
      each joint axis at the last certified configuration,
      ``jaxsafe.scene.motion.local_pair_motion``) or ``"global"`` (the bound
      over all configurations, ``Scene.pair_motion_bound``). Both are
      rigorous; the local one decides more stops (on the bundled scenes 40-60 %
      fewer UNDECIDED, ~20 % fewer evaluations) at a higher cost per evaluation
      (2-core CPU, B = 10^4, float32, side by side: cutter head run 0.85 x,
      plane 1.12 x; compile 1.2 x). ``"directional"``: the local bound and, for
      each robot geom's two closest environment pairs, the separating direction
      of the last evaluation moved to first order
      (``jaxsafe.scene.directional``): decides near-constant close pairs (a
      link sliding along an obstacle) in a few evaluations where the others
      run out of budget; on random states (2-core CPU, B = 10^4, float32)
      cutter head 18 % fewer evaluations, UNDECIDED 260 -> 171, run 1.07 x,
      compile 1.46 x; plane scene (cheap kernels) run 2.1 x: hence not this
      function's default, but the controller's.
    num_steps: sampled mode: number of samples after the start (static);
      default :func:`stop_horizon_steps` (needs concrete limits, dt and alpha:
      pass it when ``asb_check`` is jitted).
    advance: certified mode: fraction (0, 2) of the distance slack used per
      conservative step (1 is always certifiable; larger is greedier).
    tolerance: extra distance margin [m] covering forward-kinematics rounding
      (default 0 in float64, 1e-5 m in float32).
    exact_per_group: distances come from :meth:`Scene.clearance_values`
      (``jaxsafe.distance.geometry.geom_clearance``: capsule-cylinder and capsule-box
      pairs use a fast kernel, exact when separated). Pairs that still need the iterative
      convex kernel (a robot capsule/box with an environment ellipsoid, a
      robot box with an environment cylinder) are bounded below by boxes; this
      many per type group, the nearest by the bound, get exact distances at
      each evaluation. A bound below the clearance that is not resolved
      exactly makes the candidate UNDECIDED. No effect on scenes without such
      pairs (the bundled ones).

  Returns:
    :class:`~jaxsafe.asb.verdict.AsbResult` with leading axis B.

  Raises:
    ValueError: naming the argument, for a q or qdot not of shape (B, n) or not
      real, an empty batch (B = 0: refused rather than an empty result, so a
      forgotten filter is not read as "nothing unsafe"), an unknown ``mode``,
      integer options above 2^31 - 1 (int32 in the graph), and (where
      concrete) dt <= 0 (also once cast to the limits' dtype), alpha outside
      (0, 1], clearance < 0, budget < 1, advance outside (0, 2) or a
      non-finite scalar. Traced scalars are checked in the graph instead
      (reason NON_FINITE_INPUT).
  """
  check_arguments("asb_check", scene, limits, q, qdot, dt, alpha, clearance, mode, budget,
                   num_steps, advance, tolerance, slots, exact_per_group, batched=True)
  validation.integer("phases", phases, "asb_check", low=1, high=2, optional=True)
  _check_motion_bound("asb_check", motion_bound)
  if mode == "sampled" and num_steps is None:
    num_steps = stop_horizon_steps(limits, dt, alpha)
  q, qdot = jnp.asarray(q), jnp.asarray(qdot)   # nested lists are arrays, not pytrees
  # the per-candidate kernels, vmapped here over the batch
  vm = lambda f: jax.vmap(f, in_axes=(0, 0, None, None, None))
  ctx = vm(functools.partial(prepare_candidate, scene, limits, tolerance=tolerance))(
      q, qdot, dt, alpha, clearance)
  if mode == "certified":
    if slots is None:
      slots = default_slots(np.shape(q)[0])
    pairs = certify_batch(scene, limits, ctx, slots, budget, advance, exact_per_group,
                          phases=phases, bound=motion_bound)
  else:
    pairs = jax.vmap(functools.partial(check_samples, scene, limits, num_steps=num_steps,
                                       exact_per_group=exact_per_group))(ctx)
  return jax.vmap(functools.partial(finalize_result, mode=mode, num_steps=num_steps))(ctx, pairs)


class BothStopsResult(NamedTuple):
  """Algorithm 2 step (3) on a batch: the two stops and the joint verdict."""

  asb1: AsbResult   # full deceleration (Sect. 4.5.1)
  asb2: AsbResult   # deceleration scaled by alpha (Sect. 4.5.2)
  safe: jax.Array   # (B,) asb1.safe & asb2.safe


def asb1_and_asb2_check(scene: Scene, limits: JointLimits, q, qdot, dt, alpha,
                        clearance=None, **kwargs) -> BothStopsResult:
  """Algorithm 2 step (3), the mixable joint deceleration ASB: ASB1 and ASB2 both safe.

  Args:
    scene, limits, q, qdot, dt, clearance: as :func:`asb_check`.
    alpha: ASB2's acceleration scale in (0, 1].
    **kwargs: the keyword options of :func:`asb_check`, for both checks.

  Returns:
    :class:`BothStopsResult` ``(asb1, asb2, safe)``.
  """
  validation.real_scalar("alpha", alpha, "asb1_and_asb2_check", low=0.0, high=1.0, low_open=True)
  r1 = asb_check(scene, limits, q, qdot, dt, 1.0, clearance, **kwargs)
  r2 = asb_check(scene, limits, q, qdot, dt, alpha, clearance, **kwargs)
  return BothStopsResult(r1, r2, r1.safe & r2.safe)
