"""IVS region maps of the whole arm in a scene (Sect. 2.3, Fig. 3), from batched ASB checks.

Every cell of a grid over an affine slice of the e-state space
(:mod:`jaxsafe.sweep.arm.slices`) is labelled (:class:`ArmRegion`) by the
certified ASB check :func:`jaxsafe.asb.asb_check` of its maximum-deceleration
stop (32): violating now (and which constraint), the stop leaves the joint
limits, the stop collides, undecided, or certified safe (by ASB1; with
``alpha``, by ASB1 and ASB2, or only one of them).

Inner approximation: with obstacles, "not certified by the maximum-deceleration
stop" is NOT the IVS set: it contains it, and the certified cells are a
subset of the viable ones. Without obstacles the labels equal the 1-joint
closed form (:func:`jaxsafe.sweep.sweep_joint`).

The cells run through the generic driver :func:`jaxsafe.sweep.grid.sweep_grid`
(chunks, progress bar, checkpoint and resume, a fingerprint of the scene file,
the model, limits, dt, slice, grid, alpha, clearance and the check options)
and are split over local devices (:mod:`jaxsafe.sweep.sharding`).

Several hosts (``jax.distributed``): run the same script on every host, e.g.
on two machines (``host0`` reachable on port 12345 from the other)::

    # host 0:                                   # host 1:
    JAXSAFE_PROCESS=0 python map.py             JAXSAFE_PROCESS=1 python map.py

where ``map.py`` starts with
``jax.distributed.initialize("host0:12345", num_processes=2, process_id=int(os.environ["JAXSAFE_PROCESS"]))``
and maps ``rows_for_process(axis0, jax.process_index(), jax.process_count())``
(its block of rows of the first axis) on its local devices
(``devices="all"`` means ``jax.local_devices()``), with its own checkpoint.
The blocks are concatenated along the first axis afterwards: cells do not
depend on each other, so the result equals the one-host map.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import numbers
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe._memory import GIB, available_memory_bytes
from jaxsafe.asb import Reason, asb_check
from jaxsafe.asb.check import check_arguments as check_asb_arguments
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene
from jaxsafe.sweep.arm.labels import (ARM_LABEL_NAMES, ArmRegion, initial_collision_label,
                                     reason_label_table, with_asb2_verdict)
from jaxsafe.sweep.arm.slices import EStateSlice
from jaxsafe.sweep.grid import sweep_grid
from jaxsafe.sweep.sharding import cell_mesh, resolve_devices, shard_cells

__all__ = ["ArmCell", "ArmSweepResult", "classify_arm_states", "sweep_arm", "slice_axes",
           "scene_digest", "rows_for_process", "sweep_arm_output_bytes"]

KERNEL_NAME = "jaxsafe.sweep.arm.classify_arm_states"


class ArmCell(NamedTuple):
  """Verdicts of a batch of B cells (leading axis B).

  Attributes:
    label: (B,) int8 :class:`ArmRegion`.
    asb1_reason: (B,) int8 :class:`jaxsafe.asb.Reason` of the ASB1 stop.
    asb2_reason: (B,) int8 Reason of the ASB2 stop (-1 without alpha).
    min_distance: (B,) smallest pair distance evaluated along the ASB1 stop [m].
    stop_time: (B,) duration of the ASB1 stop [s] (NaN when violating now).
    evaluations: (B,) int32 distance evaluations of the ASB1 check.
  """

  label: jax.Array
  asb1_reason: jax.Array
  asb2_reason: jax.Array
  min_distance: jax.Array
  stop_time: jax.Array
  evaluations: jax.Array


# The dtype of each ArmCell field (None: the limits' float dtype);
# classify_arm_states casts to them, so sweep_arm_output_bytes is exact.
_CELL_DTYPES = ArmCell(label=np.int8, asb1_reason=np.int8, asb2_reason=np.int8,
                       min_distance=None, stop_time=None, evaluations=np.int32)


def sweep_arm_output_bytes(grid, dtype) -> int:
  """Host bytes of the arrays :func:`sweep_arm` returns for ``grid`` points per axis.

  Args:
    grid: points per axis, e.g. ``(256, 256)``.
    dtype: the limits' float dtype.
  """
  cells = math.prod(int(g) for g in grid)
  return cells * sum(np.dtype(dtype if d is None else d).itemsize for d in _CELL_DTYPES)


def classify_arm_states(scene: Scene, limits: JointLimits, q, qdot, dt, alpha=None,
                        clearance=None, *, budget: int = 48, slots: int | None = None,
                        exact_per_group: int = 2) -> ArmCell:
  """Labels a batch of arm e-states by their certified ASB verdicts.

  Args:
    scene: the scene (static).
    limits: joint limits (traced).
    q: (B, n) joint positions [rad].
    qdot: (B, n) joint velocities [rad/s].
    dt: control period [s].
    alpha: ASB2 acceleration scale in (0, 1], or None for ASB1 only (whether
      it is None is static; its value is traced).
    clearance: e_c [m] (default ``scene.clearance``).
    budget, slots, exact_per_group: options of :func:`jaxsafe.asb.asb_check`
      (certified mode).

  Returns:
    :class:`ArmCell`. Only a certified stop gives a certified label: a cell
    the check cannot decide is UNDECIDED.
  """
  check = functools.partial(asb_check, scene, limits, q, qdot, dt, clearance=clearance,
                            mode="certified", budget=budget, slots=slots,
                            exact_per_group=exact_per_group)
  if alpha is None:
    r1 = check(1.0)
  else:
    # both stops through one compiled ASB (alpha is traced): half the compile of two calls
    both = jax.lax.map(check, jnp.stack([jnp.ones_like(alpha), jnp.asarray(alpha)]))
    r1, r2 = (jax.tree_util.tree_map(lambda a, k=k: a[k], both) for k in (0, 1))
  label = reason_label_table()[r1.reason]
  # violating now, split: physical limit vs envelope e_j
  inside = jnp.all((q >= limits.q_min) & (q <= limits.q_max), axis=-1)
  envelope = (r1.reason == Reason.INITIAL_POSITION_LIMIT) & inside
  label = jnp.where(envelope, jnp.int8(ArmRegion.VIOLATING_ENVELOPE), label)
  label = jnp.where(r1.reason == Reason.INITIAL_COLLISION,
                    initial_collision_label(scene, r1.min_distance, r1.min_distance_pair,
                                            r1.violation_pair), label)
  reason2 = jnp.full_like(r1.reason, -1)
  if alpha is not None:
    reason2 = r2.reason
    label = with_asb2_verdict(label, r1.safe, r2.safe)
  cell = ArmCell(label=label, asb1_reason=r1.reason, asb2_reason=reason2,
                 min_distance=r1.min_distance, stop_time=r1.stop_time, evaluations=r1.evaluations)
  return ArmCell(*(x.astype(limits.dtype if d is None else d) for x, d in zip(cell, _CELL_DTYPES)))


class ArmSweepResult(NamedTuple):
  """A labelled grid over an e-state slice; arrays are NumPy, indexed [i_0, ..., i_{d-1}].

  Attributes:
    axes: d arrays (N_k,) of slice coordinates.
    slice: the :class:`EStateSlice`.
    label, asb1_reason, asb2_reason, min_distance, stop_time, evaluations:
      :class:`ArmCell` fields, shape ``(N_0, ..., N_{d-1})``.
    seconds: wall time of the chunks computed by this call, compilation excluded [s].
    compile_seconds: compilation time [s].
    devices: the devices used (their ``str``).
    cells_computed: cells computed by this call (the others were resumed from
      the checkpoint).
  """

  axes: tuple
  slice: EStateSlice
  label: np.ndarray
  asb1_reason: np.ndarray
  asb2_reason: np.ndarray
  min_distance: np.ndarray
  stop_time: np.ndarray
  evaluations: np.ndarray
  seconds: float
  compile_seconds: float
  devices: tuple
  cells_computed: int = 0

  def counts(self) -> dict[str, int]:
    """Cells per label, every :class:`ArmRegion` named."""
    return {ARM_LABEL_NAMES[r]: int(np.sum(self.label == r)) for r in ArmRegion}


def scene_digest(scene: Scene) -> dict[str, str]:
  """sha256 of the scene's MJCF file and of the compiled model (what decides distances).

  The model digest also covers included files (``arm6.xml``) and scenes loaded
  from a string.
  """
  out = {}
  if scene.source is not None and os.path.exists(scene.source):
    with open(scene.source, "rb") as f:
      out["scene.file_sha256"] = hashlib.sha256(f.read()).hexdigest()
  m = scene.mj_model
  h = hashlib.sha256()
  for name in ("body_parentid", "body_pos", "body_quat", "jnt_type", "jnt_bodyid", "jnt_pos",
               "jnt_axis", "jnt_range", "qpos0", "geom_type", "geom_bodyid", "geom_size",
               "geom_pos", "geom_quat", "geom_contype", "geom_conaffinity"):
    a = np.ascontiguousarray(getattr(m, name))
    h.update(name.encode() + a.dtype.str.encode() + str(a.shape).encode() + a.tobytes())
  if m.nmesh:   # mesh hulls decide distances too (not hashed without meshes: digests unchanged)
    for name in ("geom_dataid", "mesh_vert", "mesh_vertadr", "mesh_vertnum"):
      a = np.ascontiguousarray(getattr(m, name))
      h.update(name.encode() + a.dtype.str.encode() + str(a.shape).encode() + a.tobytes())
  # what decides a cell beyond the model: pairs, bounds and both clearances
  for a in (scene.pairs, scene.pair_is_self, scene.joint_ids, scene.motion_bound,
            scene.joint_travel_range, np.asarray(scene.clearance),
            np.asarray(scene.self_clearance), np.asarray(scene.self_collision)):
    h.update(np.ascontiguousarray(a).tobytes())
  out["scene.model_sha256"] = h.hexdigest()
  return out


def slice_axes(slice_: EStateSlice, limits: JointLimits, grid, pad: float = 0.1) -> tuple:
  """Uniform axes spanning, per direction, the x where the e-state stays in the limits.

  For each direction row the range is the intersection, over its nonzero
  components, of the x with ``base + x D`` inside [q_min, q_max] (positions) or
  [v_min, v_max] (velocities); widened by ``pad`` of its length on each side
  so the violating cells show.

  Args:
    slice_: the slice.
    limits: joint limits (physical).
    grid: d ints, points per axis (>= 2).
    pad: fraction (finite, >= 0) of each range added on both sides.
  """
  sizes = tuple(np.atleast_1d(grid).tolist())
  if len(sizes) != slice_.ndim:
    raise ValueError(f"slice_axes: grid needs {slice_.ndim} sizes >= 2, got {grid!r}")
  for k, size in enumerate(sizes):
    validation.integer(f"grid[{k}]", size, "slice_axes", low=2)
  grid = tuple(int(g) for g in sizes)
  validation.real_scalar("pad", pad, "slice_axes", low=0.0)
  lo_s = np.r_[np.asarray(limits.q_min), np.asarray(limits.v_min)]
  hi_s = np.r_[np.asarray(limits.q_max), np.asarray(limits.v_max)]
  axes = []
  for row, size in zip(slice_.directions, grid):
    nz = row != 0
    a = (lo_s[nz] - slice_.base[nz]) / row[nz]
    b = (hi_s[nz] - slice_.base[nz]) / row[nz]
    lo, hi = np.max(np.minimum(a, b)), np.min(np.maximum(a, b))
    if not lo < hi:
      raise ValueError("a slice direction leaves the limits for every x: the base state "
                       "is outside them")
    w = pad * (hi - lo)
    axes.append(np.linspace(lo - w, hi + w, size))
  return tuple(axes)


def rows_for_process(axis, process_index: int, process_count: int) -> np.ndarray:
  """This process's contiguous block of ``axis`` (multi-host maps, ``jax.distributed``)."""
  blocks = np.array_split(np.asarray(axis), int(process_count))
  return blocks[int(process_index)]


def _checked_axes(axes, ndim) -> tuple:
  """The axes as float64 arrays; ValueError naming an axis that is not 1-D, real and finite."""
  axes = tuple(axes)
  if len(axes) != ndim:
    raise ValueError(f"sweep_arm: the slice has {ndim} directions, got {len(axes)} axes")
  for k, a in enumerate(axes):
    validation.real_array(f"axes[{k}]", a, (None,), "sweep_arm")
    if np.size(a) < 1 or not np.all(np.isfinite(a)):
      bad = int(np.size(a) - np.isfinite(a).sum())
      raise ValueError(f"sweep_arm: axes[{k}] must hold at least one point, all finite; got "
                       f"{np.size(a)} points, {bad} not finite")
  return tuple(np.asarray(a, np.float64) for a in axes)


def _checked_devices(devices):
  """``devices`` if it is one of the forms :func:`resolve_devices` takes."""
  if devices is None or (isinstance(devices, numbers.Integral) and not isinstance(devices, bool)):
    return devices
  if isinstance(devices, str):
    ok = devices == "all"
  elif hasattr(devices, "__iter__"):
    devices = list(devices)
    ok = all(isinstance(d, jax.Device) for d in devices)
  else:
    ok = False
  if not ok:
    raise ValueError(f"sweep_arm: devices must be None, 'all', a number of local devices or a "
                     f"list of jax devices, got {devices!r}")
  return devices


def _check_memory(shape, dtype) -> None:
  """ValueError for a grid whose result arrays do not fit in the memory available now."""
  needed, available = sweep_arm_output_bytes(shape, dtype), available_memory_bytes()
  if available and needed > available:
    raise ValueError(
        f"sweep_arm: the {' x '.join(map(str, shape))} grid needs {needed} bytes "
        f"({needed / GIB:.1f} GiB) for its result arrays, more than the {available} bytes "
        f"({available / GIB:.1f} GiB) of memory available; use a coarser grid")


@functools.lru_cache(maxsize=16)
def _arm_kernel(scene: Scene, with_alpha: bool, budget: int, exact_per_group: int,
                devices: tuple):
  """The batched cell kernel of :func:`sweep_arm`, one object per static
  configuration (so that the grid driver reuses its compilation)."""
  n = scene.n

  def kernel(context, *coords):
    limits, dt, alpha, clearance, base, directions = context
    sigma = base + jnp.stack(coords, -1) @ directions       # (C, 2n) e-states
    return classify_arm_states(scene, limits, sigma[:, :n], sigma[:, n:], dt,
                               alpha if with_alpha else None, clearance, budget=budget,
                               exact_per_group=exact_per_group)

  return shard_cells(kernel, cell_mesh(devices))


def sweep_arm(scene: Scene, slice_: EStateSlice, axes, *, limits: JointLimits | None = None,
              dt=0.002, alpha=None, clearance=None, budget: int = 48,
              exact_per_group: int = 2, devices=None, rows_per_chunk: int | None = None,
              progress: bool = False, checkpoint: str | os.PathLike | None = None,
              resume: bool = True, on_chunk=None) -> ArmSweepResult:
  """Labels every cell of a grid over an e-state slice of the arm in ``scene``.

  "Not certified" (STOP_COLLIDES, UNDECIDED) with obstacles is an inner
  approximation of the IVS set, not the set itself (module docstring).

  Args:
    scene: the scene.
    slice_: the :class:`EStateSlice` (``slice_.n == scene.n``).
    axes: d 1-D arrays of slice coordinates (:func:`slice_axes` makes
      uniform ones).
    limits: joint limits (default ``scene.limits``); their dtype is the
      computation's.
    dt: control period [s].
    alpha: ASB2 acceleration scale in (0, 1], or None (ASB1 only).
    clearance: e_c [m] (default ``scene.clearance``).
    budget: distance evaluations per cell and stop (certified ASB check).
    exact_per_group: see :func:`jaxsafe.asb.asb_check`.
    devices: ``None``/``"all"`` (all local devices), an int, or a list of devices.
    rows_per_chunk: rows of the first axis per chunk (default: the whole grid,
      or 64 with a progress bar or a checkpoint).
    progress: tqdm progress bar over the chunks.
    checkpoint: ``.npz`` path; each finished chunk is written there and a rerun
      resumes from it with exactly the uninterrupted result.
    resume: ``True``: a checkpoint of another map raises
      :class:`jaxsafe.sweep.CheckpointMismatch` naming what differs
      (scene file / model, limits, dt, slice, grid, alpha, clearance, budget);
      ``False``: overwrite it.
    on_chunk: called as ``on_chunk(chunk, num_chunks)`` after each chunk is stored.

  Returns:
    :class:`ArmSweepResult`.

  Raises:
    ValueError: before any compile, naming the argument: the checks of
      :func:`jaxsafe.asb.asb_check`, an axis that is not finite, unknown
      ``devices``, or a grid whose result arrays need more memory than is
      available now (:func:`sweep_arm_output_bytes`).
  """
  limits = scene.limits if limits is None else limits
  if slice_.n != scene.n or limits.n != scene.n:
    raise ValueError(f"the scene has {scene.n} joints ({scene.joint_names}); the slice has "
                     f"{slice_.n}, the limits {limits.n}")
  # asb_check's own argument checks (the slice's base state as the candidate)
  check_asb_arguments("sweep_arm", scene, limits, slice_.base[:scene.n], slice_.base[scene.n:],
                      dt=dt, alpha=1.0 if alpha is None else alpha, clearance=clearance,
                      mode="certified", budget=budget, num_steps=None, advance=1.0,
                      tolerance=None, slots=None, exact_per_group=exact_per_group, batched=False)
  axes = _checked_axes(axes, slice_.ndim)
  dt = float(dt)
  clearance = float(scene.clearance if clearance is None else clearance)
  devices = resolve_devices(_checked_devices(devices))
  dtype = limits.dtype
  _check_memory(tuple(a.size for a in axes), dtype)

  kernel = _arm_kernel(scene, alpha is not None, int(budget), int(exact_per_group),
                       tuple(devices))
  context = (limits, jnp.asarray(dt, dtype), jnp.asarray(1.0 if alpha is None else alpha, dtype),
             jnp.asarray(clearance, dtype), jnp.asarray(slice_.base, dtype),
             jnp.asarray(slice_.directions, dtype))
  params = {f"limits.{f.name}": getattr(limits, f.name) for f in dataclasses.fields(limits)}
  params.update(scene_digest(scene))
  params.update({"dt": np.float64(dt), "alpha": "none" if alpha is None else np.float64(alpha),
                 "clearance": np.float64(clearance), "slice.base": slice_.base,
                 "slice.directions": slice_.directions, "mode": "certified",
                 "budget": np.int64(budget), "exact_per_group": np.int64(exact_per_group)})
  grid = sweep_grid(kernel, axes, context=context,
                    name=KERNEL_NAME, params=params, dtype=dtype,
                    rows_per_chunk=rows_per_chunk, progress=progress,
                    checkpoint=checkpoint, resume=resume, on_chunk=on_chunk, desc="sweep_arm",
                    batched=True)
  return ArmSweepResult(axes=axes, slice=slice_, seconds=grid.seconds,
                        compile_seconds=grid.compile_seconds,
                        devices=tuple(str(d) for d in devices),
                        cells_computed=grid.cells_computed, **grid.values._asdict())
