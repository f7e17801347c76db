"""How a batch of QP lanes is run: the lane-schedule policy, in one place.

Three schedules take the same steps and find the same working sets; only the
speed differs (:mod:`jaxsafe.qp.working_set`):

* ``"lockstep"``: a ``vmap`` of the loop; every lane steps until the slowest
  is done (:func:`jaxsafe.lanes.lockstep_while`).
* ``"compact"``: finished lanes leave a fixed number of slots and waiting ones
  take their place (:func:`jaxsafe.lanes.compacted_while`).
* ``"native"``: each lane runs its own loop in a compiled CPU kernel
  (:mod:`jaxsafe.qp.native`; needs numba; the program then calls back into
  the host and cannot be exported).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsafe.qp import native

__all__ = ["SCHEDULES", "XLA_SCHEDULES", "COMPACT_SLOTS", "NATIVE_MIN_BATCH", "batch_schedule",
           "xla_schedule", "any_lane"]

SCHEDULES = ("auto", "lockstep", "compact", "native")
XLA_SCHEDULES = ("auto", "lockstep", "compact")
# Slots of the compacted loop, and the batch from which compaction pays on
# CPU: the fastest of 256..1024 slots and 1/8..1/2 refill measured for
# p = 7, batch 4096, on 2 CPU cores.
COMPACT_SLOTS = 256
# Below this batch the callback into the kernel (~0.2 ms) costs more than
# the XLA loop it replaces (value and gradient, n = 7, 2-core CPU: lockstep
# 0.41 vs 0.57 ms at 64 problems, 1.34 vs 0.91 ms at 256).
NATIVE_MIN_BATCH = 128


def xla_schedule(schedule: str, batch: int) -> str:
  """``"lockstep"`` or ``"compact"`` for ``schedule`` in auto / lockstep / compact.

  ``"auto"`` compacts on CPU, where a step's cost grows with the lanes it
  touches, for batches of at least :data:`COMPACT_SLOTS`; on GPU, where a
  step over a few thousand lanes costs about the same as over a few hundred,
  lockstep.
  """
  if schedule not in XLA_SCHEDULES:
    raise ValueError(f"schedule must be one of {XLA_SCHEDULES}, got {schedule!r}")
  if schedule == "auto":
    return "compact" if jax.default_backend() == "cpu" and batch >= COMPACT_SLOTS else "lockstep"
  return schedule


def batch_schedule(schedule: str, batch: int) -> str:
  """How a batch of ``batch`` problems runs: ``"lockstep"``, ``"compact"`` or ``"native"``.

  ``"auto"``: ``"native"`` on CPU for batches of :data:`NATIVE_MIN_BATCH` or
  more, else as :func:`xla_schedule` (compact on CPU from
  :data:`COMPACT_SLOTS`, which is also the fallback when numba is missing;
  lockstep on GPU).
  """
  if schedule not in SCHEDULES:
    raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
  if schedule == "native":
    if not native.available():
      raise ValueError('schedule="native" needs numba: pip install numba')
    return schedule
  if (schedule == "auto" and jax.default_backend() == "cpu" and batch >= NATIVE_MIN_BATCH
      and native.available()):
    return "native"
  return xla_schedule(schedule, batch)


@jax.custom_batching.custom_vmap
def any_lane(flag):
  """``flag`` for one problem; under ``jax.vmap``, whether ANY lane's flag is set.

  The batched result is one unbatched bool, so a ``lax.cond`` on it stays a
  branch instead of becoming a select that runs both sides on every lane:
  work that few lanes need (the proximal lanes' tangent) is skipped
  when none does. Not differentiable (a bool).
  """
  return flag


@any_lane.def_vmap
def _any_lane_batched(axis_size, in_batched, flag):
  del axis_size
  (batched,) = in_batched
  return (jnp.any(flag) if batched else flag), False
