"""IVS maps of one joint over a grid of (q, qdot) e-states (Sect. 2.3, Fig. 3).

Each cell is labelled

* ``VS`` (0): violates an e-state constraint now, (10)-(13), or is not finite;
* ``IVS`` (1): instant-safe, but even the maximum deceleration (32) leaves the
  position limits before coming to rest: an inevitable violation e-state;
* ``VIABLE`` (2): the maximum-deceleration stop stays inside the limits.

Under the discrete model (command held over each period) the maximum
deceleration minimises every partial sum of the velocities, so it is the best
any admissible control can do: the label is exact, not an approximation.
"""

from __future__ import annotations

import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import _checks
from jaxsafe.constraints import (compatible_position_bounds, estate_check,
                                 is_incompatible, rounding_margin,
                                 velocity_bounds)
from jaxsafe.deceleration import continuous_stop_distance, discrete_stop_distance
from jaxsafe.limits import JointLimits

__all__ = [
    "VS", "IVS", "VIABLE", "LABEL_NAMES",
    "CellVerdict", "SweepResult",
    "classify_state", "sweep_joint", "ivs_boundaries",
]

VS, IVS, VIABLE = 0, 1, 2
LABEL_NAMES = ("VS", "IVS", "viable")


class CellVerdict(NamedTuple):
  """Per-cell verdicts (all ``()`` for one cell).

  Attributes:
    label: int8 VS / IVS / VIABLE.
    stop_margin: distance left to the nearest limit at rest after the
      maximum-deceleration stop (negative: the stop leaves the limits) [rad].
    naive_infeasible: F_P (18)-(19), F_V and F_A have an empty intersection.
    compatible_admissible: the velocity satisfies the F_P' bound (26)-(29) at
      this position, i.e. F_P' admits holding it for one more period.
  """

  label: jax.Array
  stop_margin: jax.Array
  naive_infeasible: jax.Array
  compatible_admissible: jax.Array


def classify_state(limits: JointLimits, q, qdot, dt) -> CellVerdict:
  """Labels one e-state of a single joint (``limits.n == 1``; q, qdot scalars).

  Uses the physical limits q_min, q_max (the envelope is ignored here; pass
  shrunk limits to map the controller's view). In float32 a cell is labelled
  viable only with a margin above the rounding bound.
  """
  dtype = limits.dtype
  dt = _checks.positive_scalar("dt", dt)
  q = jnp.asarray(q, dtype).reshape(1)
  qdot = jnp.asarray(qdot, dtype).reshape(1)
  instant_safe = estate_check(limits, q, qdot).instant_safe
  speed = jnp.abs(qdot)
  decel = jnp.where(qdot < 0, limits.a_max, -limits.a_min)
  travel = discrete_stop_distance(speed, decel, dt)
  room = jnp.where(qdot < 0, q - limits.q_min, limits.q_max - q)
  tol = rounding_margin(dtype, q, limits.q_max, limits.q_min, travel)
  stop_margin = (room - travel)[0]
  stops_inside = stop_margin >= tol[0]
  label = jnp.where(~instant_safe, VS, jnp.where(stops_inside, VIABLE, IVS))
  naive_lb, naive_ub = velocity_bounds(limits, q, qdot, dt, position="naive")
  lb_p, ub_p = compatible_position_bounds(q, limits.q_min, limits.q_max,
                                          limits.a_min, limits.a_max, dt)
  admissible = (lb_p <= qdot) & (qdot <= ub_p)
  return CellVerdict(
      label=label.astype(jnp.int8),
      stop_margin=stop_margin,
      naive_infeasible=is_incompatible(naive_lb, naive_ub)[0],
      compatible_admissible=admissible[0],
  )


def _classify_rows(limits, q_rows, qdot_axis, dt):
  cells = jax.vmap(jax.vmap(classify_state, (None, None, 0, None)),
                   (None, 0, None, None))
  return cells(limits, q_rows, qdot_axis, dt)


_classify_rows_jit = jax.jit(_classify_rows)


class SweepResult(NamedTuple):
  """A labelled (q, qdot) grid; arrays are NumPy, indexed [i_q, i_qdot].

  Attributes:
    q: (Nq,) grid positions [rad].
    v: (Nv,) grid velocities [rad/s].
    label: (Nq, Nv) int8 VS / IVS / VIABLE.
    stop_margin: (Nq, Nv) room left at rest [rad].
    naive_infeasible: (Nq, Nv) bool.
    compatible_admissible: (Nq, Nv) bool.
    seconds: wall time of the run, compilation excluded [s].
    compile_seconds: time spent compiling [s].
  """

  q: np.ndarray
  v: np.ndarray
  label: np.ndarray
  stop_margin: np.ndarray
  naive_infeasible: np.ndarray
  compatible_admissible: np.ndarray
  seconds: float
  compile_seconds: float

  def counts(self) -> dict[str, int]:
    return {name: int(np.sum(self.label == i))
            for i, name in enumerate(LABEL_NAMES)}


def _as_single_joint(limits: JointLimits) -> JointLimits:
  if limits.n != 1:
    raise ValueError(
        f"sweep_joint maps one joint; got limits for {limits.n} joints "
        f"({limits.names}). Select one, e.g. with jax.tree_util.tree_map(lambda x: x[i:i+1], limits)")
  return limits


def sweep_joint(
    limits: JointLimits,
    dt,
    q_grid,
    v_grid,
    *,
    rows_per_chunk: int | None = None,
    progress: bool = False,
    checkpoint: str | os.PathLike | None = None,
) -> SweepResult:
  """Labels every cell of a (q, qdot) grid of one joint.

  Args:
    limits: limits of one joint (``limits.n == 1``).
    dt: control period [s].
    q_grid: (Nq,) positions [rad], or an int Nq for a uniform grid that spans
      the position limits with a 10 % margin on each side.
    v_grid: (Nv,) velocities [rad/s], or an int Nv (same rule on velocities).
    rows_per_chunk: positions per compiled call (default: all at once, or 64
      when a progress bar or a checkpoint is asked for).
    progress: show a tqdm progress bar over the chunks.
    checkpoint: an ``.npz`` path; finished chunks are saved there and a rerun
      with the same grid and limits resumes from it.

  Returns:
    :class:`SweepResult`.
  """
  limits = _as_single_joint(limits)
  dt = _checks.positive_scalar("dt", dt)
  dtype = limits.dtype
  q_axis = _grid_axis("q_grid", q_grid, float(limits.q_min[0]),
                      float(limits.q_max[0]))
  v_axis = _grid_axis("v_grid", v_grid, float(limits.v_min[0]),
                      float(limits.v_max[0]))
  nq, nv = q_axis.size, v_axis.size
  if rows_per_chunk is None:
    rows_per_chunk = 64 if (progress or checkpoint) else nq
  rows_per_chunk = max(1, min(int(rows_per_chunk), nq))
  chunks = [(s, min(s + rows_per_chunk, nq)) for s in range(0, nq, rows_per_chunk)]

  fields = ("label", "stop_margin", "naive_infeasible", "compatible_admissible")
  out = {
      "label": np.full((nq, nv), -1, np.int8),
      "stop_margin": np.full((nq, nv), np.nan, np.dtype(dtype)),
      "naive_infeasible": np.zeros((nq, nv), bool),
      "compatible_admissible": np.zeros((nq, nv), bool),
  }
  done = np.zeros(len(chunks), bool)
  fingerprint = _fingerprint(limits, dt, q_axis, v_axis, rows_per_chunk)
  if checkpoint is not None and os.path.exists(checkpoint):
    saved = np.load(checkpoint)
    if str(saved["fingerprint"]) == fingerprint:
      for f in fields:
        out[f] = saved[f].copy()
      done = saved["done"].copy()

  v_dev = jnp.asarray(v_axis, dtype)
  t0 = time.perf_counter()
  compiled = {}

  def compiled_for(rows):
    if rows not in compiled:
      compiled[rows] = _classify_rows_jit.lower(
          limits, jax.ShapeDtypeStruct((rows,), dtype), v_dev, dt).compile()
    return compiled[rows]

  for s, e in chunks[:1] + chunks[-1:]:
    compiled_for(e - s)
  compile_seconds = time.perf_counter() - t0

  iterator = range(len(chunks))
  if progress:
    from tqdm.auto import tqdm
    iterator = tqdm(iterator, desc="sweep_joint", unit="chunk",
                    initial=int(done.sum()), total=len(chunks))
  t1 = time.perf_counter()
  for c in iterator:
    if done[c]:
      continue
    s, e = chunks[c]
    verdict = compiled_for(e - s)(limits, jnp.asarray(q_axis[s:e], dtype), v_dev, dt)
    verdict = jax.device_get(verdict)
    for f in fields:
      out[f][s:e] = getattr(verdict, f)
    done[c] = True
    if checkpoint is not None:
      _save_checkpoint(checkpoint, fingerprint, out, done)
  seconds = time.perf_counter() - t1
  return SweepResult(q=q_axis, v=v_axis, seconds=seconds,
                     compile_seconds=compile_seconds, **out)


def _grid_axis(name, grid, lo, hi):
  if isinstance(grid, (int, np.integer)):
    if grid < 2:
      raise ValueError(f"{name} must have at least 2 points, got {grid}")
    pad = 0.1 * (hi - lo)
    return np.linspace(lo - pad, hi + pad, int(grid))
  axis = np.asarray(grid, dtype=np.float64)
  if axis.ndim != 1 or axis.size < 1:
    raise ValueError(f"{name} must be a 1-D array of grid points, got shape {axis.shape}")
  if not np.all(np.isfinite(axis)):
    raise ValueError(f"{name} has non-finite entries")
  return axis


def _fingerprint(limits, dt, q_axis, v_axis, rows_per_chunk):
  import hashlib
  h = hashlib.sha256()
  for leaf in jax.tree_util.tree_leaves(limits):
    h.update(np.asarray(leaf, np.float64).tobytes())
  h.update(np.asarray(dt, np.float64).tobytes())
  h.update(q_axis.tobytes())
  h.update(v_axis.tobytes())
  h.update(str((rows_per_chunk, str(limits.dtype))).encode())
  return h.hexdigest()


def _save_checkpoint(path, fingerprint, out, done):
  tmp = str(path) + ".tmp.npz"
  np.savez(tmp, fingerprint=fingerprint, done=done, **out)
  os.replace(tmp, path)


class Boundaries(NamedTuple):
  """IVS boundaries of one joint as curves q(v) for plotting.

  Attributes:
    v: (K,) velocities [rad/s].
    continuous_upper: (K,) ``q_max - v^2 / (2 |a_min|)`` for v >= 0, NaN else.
    continuous_lower: (K,) ``q_min + v^2 / (2 a_max)`` for v <= 0, NaN else.
    discrete_upper: (K,) exact discrete-time boundary for v >= 0 [rad].
    discrete_lower: (K,) exact discrete-time boundary for v <= 0 [rad].
  """

  v: np.ndarray
  continuous_upper: np.ndarray
  continuous_lower: np.ndarray
  discrete_upper: np.ndarray
  discrete_lower: np.ndarray


def ivs_boundaries(limits: JointLimits, dt, v) -> Boundaries:
  """Continuous (Sect. 1.3) and exact discrete IVS boundaries for one joint."""
  limits = _as_single_joint(limits)
  v = np.asarray(v, np.float64)
  q_min, q_max = float(limits.q_min[0]), float(limits.q_max[0])
  a_up, a_down = -float(limits.a_min[0]), float(limits.a_max[0])
  speed = np.abs(v)
  up, down = v >= 0, v <= 0
  disc_up = np.asarray(discrete_stop_distance(jnp.asarray(speed), a_up, dt))
  disc_down = np.asarray(discrete_stop_distance(jnp.asarray(speed), a_down, dt))
  return Boundaries(
      v=v,
      continuous_upper=np.where(up, q_max - np.asarray(continuous_stop_distance(speed, a_up)), np.nan),
      continuous_lower=np.where(down, q_min + np.asarray(continuous_stop_distance(speed, a_down)), np.nan),
      discrete_upper=np.where(up, q_max - disc_up, np.nan),
      discrete_lower=np.where(down, q_min + disc_down, np.nan),
  )
