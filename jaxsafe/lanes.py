"""Lane compaction: batched loops whose examples need different step counts.

A ``jax.vmap`` of a ``while_loop`` runs every lane until the slowest one is
done: a batch whose typical example needs 4 steps and whose worst needs 12
pays 12 steps for every lane. :func:`compacted_while` keeps a fixed number of
*slots* busy instead: lanes step in the slots; when enough of them are done,
their final states are written out and waiting lanes take their slots. The
work then follows the total number of steps the lanes need, not the batch
size times the slowest lane. Shapes stay static, so it jits; the loop body is
still written for one example and vmapped over the slots, here, in one place.

Worth it where a step's cost grows with the lanes it runs on (CPU; GPU
batches far beyond what fills the device). Where a step over the whole batch
costs about as much as over a few hundred lanes, the plain lockstep loop
(:func:`lockstep_while`) is as fast.

Contract for both: ``step(operand, state)`` leaves a state with
``done(state)`` unchanged, and every lane is done after finitely many steps
(count the steps in the state and include the budget in ``done``).
"""

from __future__ import annotations

from typing import Any, Callable

import math
import os

import jax
import jax.numpy as jnp

__all__ = ["compacted_while", "lockstep_while", "packed_lanes"]


_PACKED_ENV = "JAXSAFE_PACKED_LANES"


def packed_lanes() -> bool:
  """Whether :func:`compacted_while` moves lanes as packed rows (:func:`_pack`), decided
  at trace time. Off by default: on the CPU packed rows ran 1.3x slower and compiled
  1.5x slower (the per-leaf gathers fuse with their users; benchmarks/RESULTS.md),
  and on a GPU, where the per-round gathers, transposes and scatters of the
  whole batch are a third of the time at 10^6 candidates, they are not measured
  yet. ``JAXSAFE_PACKED_LANES=1`` turns them on (``0`` / ``auto``: off)."""
  env = os.environ.get(_PACKED_ENV, "auto").strip().lower()
  if env in ("", "auto", "0"):
    return False
  if env != "1":
    raise ValueError(f"{_PACKED_ENV} must be 0, 1 or 'auto', got {env!r}")
  return True


def _pack(tree, rows: int):
  """A pytree of (rows, ...) arrays as one (rows, width) matrix per dtype, and its layout.

  Gathers and scatters of whole lanes then move one contiguous row per matrix
  instead of one slice per leaf (on a GPU each leaf's gather was a kernel,
  with a transpose of the whole batch per round for the leaves laid out
  minor-axis first).
  """
  leaves, treedef = jax.tree_util.tree_flatten(tree)
  groups: dict = {}
  layout = []
  for leaf in leaves:
    key = jnp.dtype(leaf.dtype)
    members = groups.setdefault(key, [])
    offset = sum(math.prod(m.shape[1:]) for m in members)
    members.append(leaf)
    layout.append((key, offset, leaf.shape[1:]))
  mats = {k: jnp.concatenate([m.reshape(rows, math.prod(m.shape[1:])) for m in ms], axis=1)
          for k, ms in groups.items()}
  return mats, (treedef, tuple(layout))


def _unpack(mats, spec):
  treedef, layout = spec
  leaves = []
  for key, offset, shape in layout:
    m = mats[key]
    width = math.prod(shape)
    leaves.append(m[:, offset:offset + width].reshape((m.shape[0],) + tuple(shape)))
  return jax.tree_util.tree_unflatten(treedef, leaves)


def lockstep_while(step: Callable, done: Callable, init: Callable, operands: Any):
  """``vmap`` of a while loop: every lane steps until all are done.

  Args:
    step: ``(operand, state) -> state`` for ONE lane.
    done: ``state -> bool`` for one lane.
    init: ``operand -> state`` for one lane.
    operands: pytree of arrays with a leading batch axis.

  Returns:
    Final states, with a leading batch axis.
  """
  def one(op):
    return jax.lax.while_loop(lambda s: ~done(s), lambda s: step(op, s), init(op))

  return jax.vmap(one)(operands)


def compacted_while(step: Callable, done: Callable, init: Callable, operands: Any,
                    slots: int, refill_fraction: float = 0.25, num_active=None):
  """Like :func:`lockstep_while`, with lanes compacted into ``slots`` slots.

  Lanes enter the slots in batch order. The slots step together until at
  least ``refill_fraction`` of their lanes are done; those lanes' states are
  written out and their slots refilled with waiting lanes. Each
  lane takes exactly the steps it would take alone, so the results equal
  :func:`lockstep_while` lane by lane (up to rounding differences between
  compiled programs).

  Args:
    step, done, init, operands: as for :func:`lockstep_while`.
    slots: static number of lanes stepped at once (clipped to the batch).
    refill_fraction: static share of idle slots that triggers a refill.
    num_active: optional traced count: only lanes ``0 .. num_active - 1`` run
      (sort the lanes that need work first); the others are never loaded and
      come back as zeros.

  Returns:
    Final states, with a leading batch axis.
  """
  num_lanes = jax.tree_util.tree_leaves(operands)[0].shape[0]
  slots = max(1, min(int(slots), num_lanes))
  active = (jnp.asarray(num_lanes, jnp.int32) if num_active is None
            else jnp.minimum(jnp.asarray(num_active, jnp.int32), num_lanes))
  refill_at = max(1, int(refill_fraction * slots))
  vstep, vdone, vinit = jax.vmap(step), jax.vmap(done), jax.vmap(init)
  packed = packed_lanes()
  if packed:
    packed_ops, ops_spec = _pack(operands, num_lanes)

  def gather(ids):
    rows = jnp.minimum(ids, num_lanes - 1)
    if packed:
      return _unpack({k: m[rows] for k, m in packed_ops.items()}, ops_spec)
    return jax.tree_util.tree_map(lambda a: a[rows], operands)

  def select(mask, new, old):
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b), new, old)

  ids0 = jnp.arange(slots, dtype=jnp.int32)
  ops0 = gather(ids0)
  state0 = vinit(ops0)
  if packed:
    packed0, state_spec = _pack(state0, slots)
    out0 = {k: jnp.zeros((num_lanes, m.shape[1]), m.dtype) for k, m in packed0.items()}
  else:
    out0 = jax.tree_util.tree_map(
        lambda a: jnp.zeros((num_lanes,) + a.shape[1:], a.dtype), state0)

  def write_out(out, target, state):
    if packed:
      rows, _ = _pack(state, slots)
      return {k: o.at[target].set(rows[k], mode="drop") for k, o in out.items()}
    return jax.tree_util.tree_map(lambda o, s: o.at[target].set(s, mode="drop"), out, state)

  # (next lane to load, lane id per slot, operands per slot, states, slot
  # holds a lane, output states)
  carry0 = (jnp.asarray(slots, jnp.int32), ids0, ops0, state0, ids0 < active, out0)

  def round_(c):
    ptr, ids, ops, state, live, out = c

    # Step until refill_at of the lanes in the slots are done (all of them
    # once fewer remain).
    wanted = jnp.minimum(refill_at, jnp.sum(live.astype(jnp.int32)))

    def stepping(st):
      return jnp.sum((live & vdone(st)).astype(jnp.int32)) < wanted

    state = jax.lax.while_loop(stepping, lambda st: vstep(ops, st), state)
    finished = live & vdone(state)
    target = jnp.where(finished, ids, num_lanes)    # out of range: dropped
    out = write_out(out, target, state)
    free = ~live | finished
    new_ids = jnp.where(free, ptr + jnp.cumsum(free.astype(jnp.int32)) - 1, ids)
    new_ids = new_ids.astype(jnp.int32)
    ptr = (ptr + jnp.sum(free.astype(jnp.int32))).astype(jnp.int32)
    # Slots that keep their lane gather it again (one gather, no select).
    ops = gather(new_ids)
    state = select(free, vinit(ops), state)
    live = jnp.where(free, new_ids < active, live)
    return ptr, new_ids, ops, state, live, out

  final = jax.lax.while_loop(lambda c: jnp.any(c[4]), round_, carry0)
  return _unpack(final[5], state_spec) if packed else final[5]
