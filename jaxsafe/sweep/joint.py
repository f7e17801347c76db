"""IVS maps of one joint over a grid of (q, qdot) e-states (Sect. 2.3, Fig. 3).

Each cell is labelled (:class:`jaxsafe.sweep.labels.Region`)

* ``VS`` (0): violates an e-state constraint now, (10)-(13), or is not finite;
* ``IVS`` (1): instant-safe, but even the maximum deceleration (32) leaves the
  position limits before coming to rest: an inevitable violation e-state;
* ``VIABLE`` (2): the maximum-deceleration stop stays inside the limits.

Under the discrete model (command held over each period) the maximum
deceleration minimises every partial sum of the velocities, so it is the best
any admissible control can do: the label is exact, not an approximation.
:func:`classify_joint_state` is the cell kernel; :func:`sweep_joint` runs it
through the generic driver :func:`jaxsafe.sweep.grid.sweep_grid`.
"""

from __future__ import annotations

import dataclasses
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.constraints import (compatible_position_bounds, estate_check,
                                 is_incompatible, joint_command_bounds)
from jaxsafe.deceleration import discrete_stop_distance
from jaxsafe.limits import JointLimits
from jaxsafe.rounding import sum_rounding_bound
from jaxsafe.sweep.grid import grid_output_bytes, sweep_grid
from jaxsafe.sweep.labels import LABEL_NAMES, Region

__all__ = ["CellVerdict", "SweepResult", "classify_joint_state", "classify_state",
           "sweep_joint", "sweep_joint_output_bytes"]


class CellVerdict(NamedTuple):
  """Per-cell verdicts (all ``()`` for one cell).

  Attributes:
    label: int8 :class:`Region` (VS / IVS / VIABLE).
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


def classify_joint_state(limits: JointLimits, q, qdot, dt) -> CellVerdict:
  """Labels one e-state of a single joint (``limits.n == 1``; q, qdot scalars).

  Uses the physical limits q_min, q_max (the envelope is ignored here; pass
  shrunk limits to map the controller's view). In float32 a cell is labelled
  viable only with a margin above the rounding bound.
  """
  dtype = limits.dtype
  dt = validation.positive_scalar("dt", dt, dtype)
  q = jnp.asarray(q, dtype).reshape(1)
  qdot = jnp.asarray(qdot, dtype).reshape(1)
  instant_safe = estate_check(limits, q, qdot).instant_safe
  speed = jnp.abs(qdot)
  decel = jnp.where(qdot < 0, limits.a_max, -limits.a_min)
  travel = discrete_stop_distance(speed, decel, dt)
  room = jnp.where(qdot < 0, q - limits.q_min, limits.q_max - q)
  tol = sum_rounding_bound(dtype, q, limits.q_max, limits.q_min, travel)
  stop_margin = (room - travel)[0]
  stops_inside = stop_margin >= tol[0]
  label = jnp.where(~instant_safe, int(Region.VS),
                    jnp.where(stops_inside, int(Region.VIABLE), int(Region.IVS)))
  naive_lb, naive_ub = joint_command_bounds(limits, q, qdot, dt, position="naive")
  lb_p, ub_p = compatible_position_bounds(q, limits.q_min, limits.q_max,
                                          limits.a_min, limits.a_max, dt)
  admissible = (lb_p <= qdot) & (qdot <= ub_p)
  return CellVerdict(
      label=label.astype(jnp.int8),
      stop_margin=stop_margin,
      naive_infeasible=is_incompatible(naive_lb, naive_ub)[0],
      compatible_admissible=admissible[0],
  )




def _joint_cell(context, q, qdot):
  """The grid driver's cell kernel: context is ``(limits, dt)``."""
  limits, dt = context
  return classify_joint_state(limits, q, qdot, dt)


class SweepResult(NamedTuple):
  """A labelled (q, qdot) grid; arrays are NumPy, indexed [i_q, i_qdot].

  Attributes:
    q: (Nq,) grid positions [rad].
    v: (Nv,) grid velocities [rad/s].
    label: (Nq, Nv) int8 :class:`Region` (VS / IVS / VIABLE).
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
    return {LABEL_NAMES[r]: int(np.sum(self.label == r)) for r in Region}


def sweep_joint(
    limits: JointLimits,
    dt,
    q_grid,
    v_grid,
    *,
    rows_per_chunk: int | None = None,
    progress: bool = False,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = True,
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
      with the same grid, limits, dt and dtype resumes from it.
    resume: ``True``: a checkpoint of another sweep raises ValueError naming
      what differs; ``False``: an existing checkpoint is overwritten.

  Returns:
    :class:`SweepResult`.
  """
  limits = validation.single_joint("sweep_joint", limits)
  validation.joint_limits("sweep_joint", limits)
  dt = validation.positive_scalar("dt", dt, limits.dtype)
  validation.integer("rows_per_chunk", rows_per_chunk, "sweep_joint", low=1, optional=True)
  q_axis = _grid_axis("q_grid", q_grid, float(limits.q_min[0]), float(limits.q_max[0]))
  v_axis = _grid_axis("v_grid", v_grid, float(limits.v_min[0]), float(limits.v_max[0]))
  params = {f"limits.{f.name}": getattr(limits, f.name) for f in dataclasses.fields(limits)}
  params["dt"] = np.float64(dt)
  grid = sweep_grid(_joint_cell, (q_axis, v_axis), context=(limits, dt),
                    name="jaxsafe.sweep.joint.classify_joint_state", params=params,
                    dtype=limits.dtype, rows_per_chunk=rows_per_chunk, progress=progress,
                    checkpoint=checkpoint, resume=resume, desc="sweep_joint")
  return SweepResult(q=q_axis, v=v_axis, seconds=grid.seconds,
                     compile_seconds=grid.compile_seconds, **grid.values._asdict())


def sweep_joint_output_bytes(limits: JointLimits, num_q: int, num_v: int) -> int:
  """Host bytes of the arrays :func:`sweep_joint` returns for an ``num_q x num_v`` grid.

  No compilation and no work (:func:`jaxsafe.sweep.grid.grid_output_bytes`).
  """
  limits = validation.single_joint("sweep_joint_output_bytes", limits)
  return grid_output_bytes(_joint_cell, (num_q, num_v), context=(limits, 1.0),
                           dtype=limits.dtype)


def _grid_axis(name, grid, lo, hi):
  if isinstance(grid, (int, np.integer)):
    if grid < 2:
      raise ValueError(f"{name} must have at least 2 points, got {grid}")
    pad = 0.1 * (hi - lo)
    if not (np.isfinite(pad) and np.isfinite(lo - pad) and np.isfinite(hi + pad)):
      raise ValueError(f"{name}: the limits [{lo:g}, {hi:g}] are too wide to grid (the span "
                       "overflows); pass the grid points instead")
    return np.linspace(lo - pad, hi + pad, int(grid))
  axis = np.asarray(grid, dtype=np.float64)
  if axis.ndim != 1 or axis.size < 1:
    raise ValueError(f"{name} must be a 1-D array of grid points, got shape {axis.shape}")
  if not np.all(np.isfinite(axis)):
    raise ValueError(f"{name} has non-finite entries")
  return axis
