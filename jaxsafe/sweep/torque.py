"""What a_max may a user declare? Torque-feasible deceleration maps (issue 34).

The paper's stop (32) brakes each joint at a constant ``a_max`` (``a_min``); the
conclusion names torque limits as the open problem. For each state of a region
of the e-state space -- the cells of a 2-D slice (:mod:`jaxsafe.sweep.arm.slices`)
or a list of states (e.g. random states of the viable set) -- this module finds
the largest common scale ``s`` such that the stop (32) with ``s a_max`` and
``s a_min`` is certified torque-feasible
(:func:`jaxsafe.asb.torque.feasible_deceleration_scale`, interval Newton-Euler
over every period, rounding included), and checks the declared ``a_max``
(``s = 1``, :func:`jaxsafe.asb.torque.torque_check`): its verdict, the joint
that runs out of torque first, and the per-joint margins.

The answer is a common scale, not one per joint: a scale per joint is a
search in n dimensions (n bisections of n+1 checks each at least) and the
joints' torques couple through M(q); the common scale is the one a user
applies to the declared vector, and the declared check names the binding joint
per state (``declared_joint``).

Conservative in every step:

* a state's ``scale`` is certified feasible for that state's stop: the
  bisection's, or 1 where the declared check passes and that is larger (0: no
  scale tried is -- not ``low``, ``high`` nor the declared -- counted in
  ``no_feasible_scale``, never a silent 0 in a min);
* the region's scale is the smallest per-state scale, then VERIFIED: every
  region state is torque-checked again at that one scale (feasibility need not
  be monotone in ``s``: a gentler stop rests elsewhere); where a state fails,
  the scale is lowered and verified again; None where no scale >= ``low`` is
  verified for every state;
* the region is its SAMPLED states (grid cells or the states given): the
  result says nothing between grid cells.

Cells run through :func:`jaxsafe.sweep.grid.sweep_grid` (chunks, tqdm progress
bar, checkpoint and resume with a fingerprint of the scene, limits, torque
limits and every option).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.asb import torque as asb_torque
from jaxsafe.asb.check import stop_horizon_steps
from jaxsafe.dynamics.limits import TorqueLimits
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene
from jaxsafe.sweep.arm import scene_digest
from jaxsafe.sweep.arm.slices import EStateSlice
from jaxsafe.sweep.grid import sweep_grid

__all__ = ["AmaxCell", "AmaxMap", "amax_map_slice", "amax_map_states"]

SLICE_KERNEL = "jaxsafe.sweep.torque.amax_map_slice"
STATES_KERNEL = "jaxsafe.sweep.torque.amax_map_states"
# the region scale is lowered by this factor per failed verification (at most _TRIES times)
_LOWER, _TRIES = 0.9, 6


class AmaxCell(NamedTuple):
  """Per-state verdicts (leading axis B).

  Attributes:
    scale: (B,) certified torque-feasible deceleration scale (0: none found, not
      even ``low``; module docstring).
    declared_feasible: (B,) bool, the declared a_max's stop is certified feasible.
    declared_reason: (B,) int8 :class:`~jaxsafe.asb.Reason` of the declared check.
    declared_joint: (B,) int8 joint that first leaves its torque range at the
      declared a_max (-1: none).
    declared_margin: (B, n) certified torque margin per joint at the declared
      a_max [N m or N] (NaN for a rejected start).
    in_region: (B,) bool, the start state is finite and inside the position and
      velocity limits (states outside are not counted in the region's numbers).
  """

  scale: jax.Array
  declared_feasible: jax.Array
  declared_reason: jax.Array
  declared_joint: jax.Array
  declared_margin: jax.Array
  in_region: jax.Array


class AmaxMap(NamedTuple):
  """The torque-feasible deceleration over a region (NumPy arrays).

  Attributes:
    cells: :class:`AmaxCell`, each field shaped like the grid (slice) or (B,)
      (states), plus the joint axis for ``declared_margin``.
    axes: the slice's axes (None for states).
    slice: the :class:`EStateSlice` (None for states).
    q, qdot: the states (states mode; None for a slice).
    joint_names: the robot joints.
    declared_a_max, declared_a_min: (n,) the limits' [rad/s^2 or m/s^2].
    low, high: the scale bracket searched.
    states: states in the region (``cells.in_region``).
    no_feasible_scale: region states with no certified scale (``scale == 0``: not
      ``low``, ``high``, the bisection's nor the declared).
    declared_infeasible: region states whose declared a_max is not certified feasible.
    declared_infeasible_fraction: ``declared_infeasible / states`` (NaN: no states).
    candidate_scale: smallest per-state scale over the region states feasible at
      some scale (before verification; NaN where there are none).
    region_scale: a scale VERIFIED torque-feasible for every region state
      (module docstring); None where ``no_feasible_scale > 0`` or none verified.
    region_scale_feasible_states: the same, verified over the region states with
      a feasible scale only (None where none verified).
    region_a_max, region_a_min: (n,) ``region_scale`` times the declared values
      (None with it): an a_max every stop from the region's states can make.
    binding_joint_counts: (n,) region states whose declared check first fails at each joint.
    seconds, compile_seconds: the sweep's run and compile time [s] (this call).
    verify_seconds: the verification passes [s].
    cells_computed: cells computed by this call (the rest resumed).
  """

  cells: AmaxCell
  axes: tuple | None
  slice: EStateSlice | None
  q: np.ndarray | None
  qdot: np.ndarray | None
  joint_names: tuple
  declared_a_max: np.ndarray
  declared_a_min: np.ndarray
  low: float
  high: float
  states: int
  no_feasible_scale: int
  declared_infeasible: int
  declared_infeasible_fraction: float
  candidate_scale: float
  region_scale: float | None
  region_scale_feasible_states: float | None
  region_a_max: np.ndarray | None
  region_a_min: np.ndarray | None
  binding_joint_counts: np.ndarray
  seconds: float
  compile_seconds: float
  verify_seconds: float
  cells_computed: int

  def summary(self) -> dict:
    """The region's numbers, JSON-ready (per joint by name)."""
    names = self.joint_names
    per_joint = lambda a: None if a is None else {k: float(v) for k, v in zip(names, a)}
    opt = lambda x: None if x is None or not np.isfinite(x) else float(x)
    return {
        "states": self.states, "no_feasible_scale": self.no_feasible_scale,
        "declared_infeasible": self.declared_infeasible,
        "declared_infeasible_fraction": opt(self.declared_infeasible_fraction),
        "scale_bracket": [self.low, self.high],
        "candidate_scale": opt(self.candidate_scale),
        "region_scale": opt(self.region_scale),
        "region_scale_feasible_states": opt(self.region_scale_feasible_states),
        "declared_a_max": per_joint(self.declared_a_max),
        "declared_a_min": per_joint(self.declared_a_min),
        "region_a_max": per_joint(self.region_a_max),
        "region_a_min": per_joint(self.region_a_min),
        "binding_joint_counts": {k: int(v) for k, v in zip(names, self.binding_joint_counts)},
        "note": ("region_scale is certified at every sampled state (each state's stop at "
                 "region_scale * a_max is torque-checked), not between them; None: some "
                 "state has no certified scale, not even the bracket's low end"),
    }


def _check(who, scene, limits, torque_limits, dt, low, high, iterations, steps_per_box):
  if not isinstance(scene, Scene):
    raise ValueError(f"{who}: scene must be a jaxsafe Scene, got {type(scene).__name__}")
  if not isinstance(limits, JointLimits) or limits.n != scene.n:
    raise ValueError(f"{who}: limits must be the JointLimits of the scene's {scene.n} joints "
                     f"{scene.joint_names}")
  validation.joint_limits(who, limits, scene)
  asb_torque.check_torque_limits(who, scene, torque_limits)
  validation.control_period(who, dt)
  validation.real_scalar("low", low, who, low=0.0, low_open=True)
  validation.real_scalar("high", high, who, low=float(low), low_open=True)
  validation.integer("iterations", iterations, who, low=0, high=64)
  validation.integer("steps_per_box", steps_per_box, who, low=1, high=validation.INT32_MAX)
  asb_torque.torque_model(scene)   # refuses unmodelled forces before any compile


class _ScaleCell(NamedTuple):
  scale: jax.Array
  in_region: jax.Array


class _CheckCell(NamedTuple):
  feasible: jax.Array
  reason: jax.Array
  joint: jax.Array
  margin: jax.Array


def _states(n, from_slice, a, b, coord0, coords):
  if from_slice:      # a, b: the slice's base (2n,) and directions (d, 2n)
    sigma = a + jnp.stack((coord0,) + coords, -1) @ b
    return sigma[:, :n], sigma[:, n:]
  idx = coord0.astype(jnp.int32)   # a, b: the states (B, n); the coordinate is the index
  return a[idx], b[idx]


@functools.lru_cache(maxsize=16)
def _scale_kernel(scene, from_slice, dt, low, high, iterations, steps_per_box, num_steps):
  """Batched cell kernel: the bisection (one object per static configuration, so
  that compiles are reused)."""
  def kernel(context, coord0, *coords):
    limits, tl, a, b = context
    q, qdot = _states(scene.n, from_slice, a, b, coord0, coords)
    scale = asb_torque.feasible_deceleration_scale(
        scene, limits, tl, q, qdot, dt, low=low, high=high, iterations=iterations,
        steps_per_box=steps_per_box, num_steps=num_steps)
    inside = ((q >= limits.q_min) & (q <= limits.q_max) & (qdot >= limits.v_min)
              & (qdot <= limits.v_max))   # NaN: outside
    return _ScaleCell(scale.astype(limits.dtype), jnp.all(inside, axis=-1))
  return kernel


@functools.lru_cache(maxsize=16)
def _check_kernel(scene, from_slice, dt, steps_per_box, num_steps):
  """Batched cell kernel: the torque check at ``scale`` times the declared
  accelerations (the declared check and the region scale's verification share it)."""
  def kernel(context, coord0, *coords):
    limits, tl, a, b, scale = context
    q, qdot = _states(scene.n, from_slice, a, b, coord0, coords)
    lim = limits.replace(a_max=limits.a_max * scale, a_min=limits.a_min * scale)
    r = asb_torque.torque_check(scene, lim, tl, q, qdot, dt, num_steps=num_steps,
                                steps_per_box=steps_per_box)
    return _CheckCell(r.feasible, r.reason.astype(jnp.int8), r.violation_joint.astype(jnp.int8),
                      r.margin.astype(limits.dtype))
  return kernel


def _run(scene, limits, tl, from_slice, axes, a, b, dt, low, high, iterations, steps_per_box,
         num_steps, rows_per_chunk, progress, checkpoint, resume, params, name):
  """Both grids (the bisection, the declared check) and the region scale's verification."""
  dtype = limits.dtype
  a, b = jnp.asarray(a, dtype), jnp.asarray(b, dtype)
  if rows_per_chunk is None:   # one chunking for the three grids: one compile per kernel
    rows_per_chunk = 64 if (progress or checkpoint is not None) else len(axes[0])
  grid_opts = dict(dtype=dtype, rows_per_chunk=rows_per_chunk, progress=progress,
                   resume=resume, batched=True)
  scale_kernel = _scale_kernel(scene, from_slice, float(dt), float(low), float(high),
                               int(iterations), int(steps_per_box), num_steps)
  check_kernel = _check_kernel(scene, from_slice, float(dt), int(steps_per_box), num_steps)
  declared_checkpoint = None
  if checkpoint is not None:
    root, ext = os.path.splitext(os.fspath(checkpoint))
    declared_checkpoint = f"{root}.declared{ext or '.npz'}"
  check_params = {k: v for k, v in params.items() if k not in ("low", "high", "iterations")}
  one = jnp.asarray(1.0, dtype)
  g_scale = sweep_grid(scale_kernel, axes, context=(limits, tl, a, b), name=f"{name}.scale",
                       params=params, checkpoint=checkpoint, desc="amax_map: scale", **grid_opts)
  g_decl = sweep_grid(check_kernel, axes, context=(limits, tl, a, b, one), name=f"{name}.declared",
                      params=check_params, checkpoint=declared_checkpoint,
                      desc="amax_map: declared a_max", **grid_opts)
  sc, dc = g_scale.values, g_decl.values
  # both are certified feasible scales: a declared a_max the check accepts is kept
  # where the bisection's bracket end fails (feasibility is not monotone in s)
  best = np.maximum(np.asarray(sc.scale), np.where(np.asarray(dc.feasible), 1.0, 0.0))
  cells = AmaxCell(scale=best.astype(np.asarray(sc.scale).dtype), declared_feasible=dc.feasible,
                   declared_reason=dc.reason, declared_joint=dc.joint, declared_margin=dc.margin,
                   in_region=sc.in_region)
  inr = np.asarray(sc.in_region)
  scale = np.asarray(cells.scale)
  ok_low = inr & (scale > 0)

  # the region's scale: min over the states, verified at every one of them (module docstring)
  t0 = time.perf_counter()
  feas = None
  s = float(scale[ok_low].min()) if ok_low.any() else float("nan")
  for _ in range(_TRIES if ok_low.any() else 0):
    if not s >= low:
      break
    g = sweep_grid(check_kernel, axes, context=(limits, tl, a, b, jnp.asarray(s, dtype)),
                   name=f"{name}.verify", params=check_params,
                   desc=f"amax_map: verify scale {s:.4g}", **grid_opts)
    if np.all(np.asarray(g.values.feasible)[ok_low]):
      feas = s
      break
    s = max(float(low), s * _LOWER) if s > low else -1.0
  verify_seconds = time.perf_counter() - t0
  region = feas if (ok_low == inr).all() and inr.any() else None

  states = int(inr.sum())
  declared_bad = int((~np.asarray(dc.feasible) & inr).sum())
  joint = np.asarray(dc.joint)[inr]
  a_max, a_min = np.asarray(limits.a_max, float), np.asarray(limits.a_min, float)
  # the products the verification checked, in the limits' dtype (not re-rounded in float64)
  scaled = lambda x: np.asarray(x * jnp.asarray(region, dtype), float)
  return dict(
      cells=cells, joint_names=tuple(scene.joint_names), declared_a_max=a_max,
      declared_a_min=a_min, low=float(low), high=float(high), states=states,
      no_feasible_scale=int((inr & ~ok_low).sum()), declared_infeasible=declared_bad,
      declared_infeasible_fraction=declared_bad / states if states else float("nan"),
      candidate_scale=float(scale[ok_low].min()) if ok_low.any() else float("nan"),
      region_scale=region, region_scale_feasible_states=feas,
      region_a_max=None if region is None else scaled(limits.a_max),
      region_a_min=None if region is None else scaled(limits.a_min),
      binding_joint_counts=np.bincount(joint[joint >= 0].astype(int), minlength=scene.n),
      seconds=g_scale.seconds + g_decl.seconds,
      compile_seconds=g_scale.compile_seconds + g_decl.compile_seconds,
      verify_seconds=verify_seconds, cells_computed=g_scale.cells_computed)


def _params(scene, limits, tl, dt, low, high, iterations, steps_per_box, num_steps):
  p = {f"limits.{f.name}": getattr(limits, f.name) for f in dataclasses.fields(limits)}
  p.update({"torque_limits.tau_min": tl.tau_min, "torque_limits.tau_max": tl.tau_max})
  p.update(scene_digest(scene))
  p.update({"dt": np.float64(dt), "low": np.float64(low), "high": np.float64(high),
            "iterations": np.int64(iterations), "steps_per_box": np.int64(steps_per_box),
            "num_steps": np.int64(num_steps)})
  return p


def _prepare(who, scene, limits, torque_limits, dt, low, high, iterations, steps_per_box,
             num_steps):
  limits = scene.limits if limits is None else limits
  if torque_limits is None:
    torque_limits = asb_torque.scene_torque_limits(scene, dtype=limits.dtype)
  _check(who, scene, limits, torque_limits, dt, low, high, iterations, steps_per_box)
  torque_limits = torque_limits.astype(limits.dtype)
  if num_steps is None:
    num_steps = stop_horizon_steps(limits, dt, float(low))
  validation.integer("num_steps", num_steps, who, low=1, high=validation.INT32_MAX - 1)
  return limits, torque_limits, int(num_steps)


def amax_map_slice(scene: Scene, slice_: EStateSlice, axes, *, limits: JointLimits | None = None,
                   torque_limits: TorqueLimits | None = None, dt=0.01, low: float = 0.1,
                   high: float = 2.0, iterations: int = 8, steps_per_box: int = 1,
                   num_steps: int | None = None, rows_per_chunk: int | None = None,
                   progress: bool = False, checkpoint: str | os.PathLike | None = None,
                   resume: bool = True) -> AmaxMap:
  """The torque-feasible deceleration scale at every cell of a grid over an e-state slice.

  Args:
    scene: the scene; slice_: the :class:`EStateSlice`; axes: its d axes
      (:func:`jaxsafe.sweep.arm.slice_axes`).
    limits: joint limits (default ``scene.limits``): the declared a_max, a_min.
    torque_limits: default :func:`jaxsafe.asb.torque.scene_torque_limits`.
    dt: control period [s].
    low, high: the scale bracket (``0 < low < high``); iterations: bisection steps.
    steps_per_box: periods per torque-enclosure box (more: faster, looser, conservative).
    num_steps: the stops' horizon (default: every stop from the velocity limits at ``low``).
    rows_per_chunk, progress, checkpoint, resume: as :func:`jaxsafe.sweep.grid.sweep_grid`.

  Returns:
    :class:`AmaxMap`.

  Raises:
    ValueError: before any compile, naming the argument: no torque limit for a
      joint, forces the dynamics do not model, bad bracket or options.
  """
  who = "amax_map_slice"
  if not isinstance(slice_, EStateSlice) or slice_.n != scene.n:
    raise ValueError(f"{who}: slice_ must be an EStateSlice of the scene's {scene.n} joints")
  limits, tl, num_steps = _prepare(who, scene, limits, torque_limits, dt, low, high, iterations,
                                   steps_per_box, num_steps)
  axes = tuple(np.asarray(a, np.float64) for a in axes)
  if len(axes) != slice_.ndim or any(a.ndim != 1 or a.size < 1 or not np.isfinite(a).all()
                                     for a in axes):
    raise ValueError(f"{who}: axes must be {slice_.ndim} non-empty finite 1-D arrays")
  params = _params(scene, limits, tl, dt, low, high, iterations, steps_per_box, num_steps)
  params.update({"slice.base": slice_.base, "slice.directions": slice_.directions})
  out = _run(scene, limits, tl, True, axes, slice_.base, slice_.directions, dt, low, high,
             iterations, steps_per_box, num_steps, rows_per_chunk, progress, checkpoint, resume,
             params, SLICE_KERNEL)
  return AmaxMap(axes=axes, slice=slice_, q=None, qdot=None, **out)


def amax_map_states(scene: Scene, q, qdot, *, limits: JointLimits | None = None,
                    torque_limits: TorqueLimits | None = None, dt=0.01, low: float = 0.1,
                    high: float = 2.0, iterations: int = 8, steps_per_box: int = 1,
                    num_steps: int | None = None, chunk: int = 256, progress: bool = False,
                    checkpoint: str | os.PathLike | None = None,
                    resume: bool = True) -> AmaxMap:
  """:func:`amax_map_slice` over a list of states ``q``, ``qdot`` (B, n), e.g. random
  states of the viable set; ``chunk`` states per compiled call."""
  who = "amax_map_states"
  limits, tl, num_steps = _prepare(who, scene, limits, torque_limits, dt, low, high, iterations,
                                   steps_per_box, num_steps)
  validation.joint_positions(scene, "q", q, who, batched=True)
  validation.joint_positions(scene, "qdot", qdot, who, batched=True)
  q, qdot = np.asarray(q, np.float64), np.asarray(qdot, np.float64)
  if q.shape != qdot.shape or q.shape[0] < 1:
    raise ValueError(f"{who}: q and qdot must both be (B, {scene.n}) with B >= 1, got "
                     f"{q.shape} and {qdot.shape}")
  validation.integer("chunk", chunk, who, low=1)
  params = _params(scene, limits, tl, dt, low, high, iterations, steps_per_box, num_steps)
  params.update({"states.q": q, "states.qdot": qdot})
  out = _run(scene, limits, tl, False, (np.arange(q.shape[0], dtype=np.float64),), q, qdot, dt,
             low, high, iterations, steps_per_box, num_steps, chunk, progress, checkpoint, resume,
             params, STATES_KERNEL)
  return AmaxMap(axes=None, slice=None, q=q, qdot=qdot, **out)
