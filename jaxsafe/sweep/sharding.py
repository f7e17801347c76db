"""Cells split over devices: a batched cell kernel inside ``jax.shard_map``.

A batched kernel ``fn(context, *coords)`` (coords (C,) each, fields (C, ...)
out) runs on each device of a 1-D mesh on its own C / D cells; lane
compaction inside the kernel (e.g. the ASB's ``lanes.compacted_while``) then
works per device. Every cell is computed by the same kernel whatever shard it
lands on, so the labels do not depend on the number of devices.

Several hosts: start every process with ``jax.distributed.initialize()`` (see
:func:`jaxsafe.sweep.arm.sweep_arm` for the commands); each process sweeps its
own block of rows on its local devices.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["CELL_AXIS", "cell_mesh", "resolve_devices", "shard_cells"]

CELL_AXIS = "cells"


def resolve_devices(devices=None) -> list:
  """The devices to use: ``None`` or ``"all"``: all local devices; an int k:
  the first k local devices; else a sequence of ``jax.Device``."""
  local = jax.local_devices()
  if devices is None or devices == "all":
    return list(local)
  if isinstance(devices, (int, np.integer)):
    if not 1 <= devices <= len(local):
      raise ValueError(f"devices = {devices}: this host has {len(local)} local devices")
    return list(local[:int(devices)])
  devices = list(devices)
  if not devices:
    raise ValueError("devices is empty")
  return devices


def cell_mesh(devices: Sequence) -> Mesh:
  """A 1-D mesh over ``devices`` whose axis :data:`CELL_AXIS` splits the cells."""
  return Mesh(np.asarray(list(devices)), (CELL_AXIS,))


def shard_cells(fn, mesh: Mesh):
  """``fn`` with its cells split along the batch axis over ``mesh``.

  Args:
    fn: ``fn(context, *coords) -> NamedTuple`` of (C, ...) fields; context
      is replicated on every device.
    mesh: from :func:`cell_mesh`.

  Returns:
    A function of the same signature. C is padded to a multiple of the number
    of devices with copies of the first cell (dropped again); with one device
    it is ``fn`` itself.
  """
  count = mesh.devices.size
  if count == 1:
    return fn
  cells = PartitionSpec(CELL_AXIS)

  def sharded(context, *coords):
    size = coords[0].shape[0]
    pad = (-size) % count
    if pad:
      coords = tuple(jnp.concatenate([c, jnp.broadcast_to(c[:1], (pad,))]) for c in coords)
    coords = tuple(jax.lax.with_sharding_constraint(c, NamedSharding(mesh, cells))
                   for c in coords)
    per_device = jax.shard_map(fn, mesh=mesh, in_specs=(PartitionSpec(),) + (cells,) * len(coords),
                               out_specs=cells, check_vma=False)
    out = per_device(context, *coords)
    return jax.tree_util.tree_map(lambda a: a[:size], out)

  return sharded
