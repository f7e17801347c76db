"""A generic grid driver: one cell kernel over an N-D grid, chunked, checkpointed.

A *cell kernel* labels one cell of a grid from its coordinates::

    kernel(context, x_0, x_1, ..., x_{d-1}) -> NamedTuple of per-cell arrays

It is written for one cell (scalars in, fixed-shape fields out) and must be
jit-able; :func:`sweep_grid` vmaps it over the outer product of the axes and
compiles it once per chunk size (a kernel that batches itself takes the
chunk's cells as flat arrays instead, ``batched=True``). ``context`` is a pytree of arrays passed as a
traced argument (limits, dt: new values do not recompile); static context (a
scene's model, a mode string) is bound by closure.

The grid is cut into chunks of rows of the leading axis (all other axes
whole). With a checkpoint every finished chunk is written to an ``.npz``
atomically, and a rerun resumes from it with exactly the result of an
uninterrupted run: chunks are the same computations in any order. The
checkpoint carries a fingerprint of everything that decides a cell: the
kernel's name, the axes, the dtype, the chunking, the output fields and every
parameter the caller names (limits, dt, a scene file's hash, ...). A checkpoint
whose fingerprint differs is refused with a ValueError naming what differs;
``resume=False`` starts over and overwrites it.

:data:`stop_requested` stops every running sweep before its next chunk, as a
KeyboardInterrupt there would (the command line sets it on SIGINT / SIGTERM:
Python swallows a KeyboardInterrupt raised inside a garbage-collector callback).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import threading
import time
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation

__all__ = ["CheckpointMismatch", "GridResult", "sweep_grid", "grid_fingerprint",
           "grid_output_bytes", "stop_requested"]

# Once set, every sweep_grid raises KeyboardInterrupt before its compile and each chunk
# (the finished chunks are in the checkpoint); whoever sets it clears it.
stop_requested = threading.Event()

# Keys of the checkpoint file besides the kernel's fields.
_FINGERPRINT, _DONE = "fingerprint", "done"
# Fingerprint entries the driver writes itself.
_DRIVER_KEYS = ("kernel", "axes", "dtype", "rows_per_chunk", "fields")


class CheckpointMismatch(ValueError):
  """A checkpoint exists but was written by another sweep (or is not one)."""


class GridResult(NamedTuple):
  """A labelled grid.

  Attributes:
    values: the kernel's NamedTuple, each field a NumPy array of shape
      ``(N_0, ..., N_{d-1}) + field shape``.
    axes: the d axes, NumPy (N_i,) each, as given.
    seconds: wall time of the chunks computed by this call, compilation
      excluded [s].
    compile_seconds: time spent compiling [s].
    cells_computed: cells computed by this call (the others came from the
      checkpoint of an interrupted run).
  """

  values: Any
  axes: tuple
  seconds: float
  compile_seconds: float
  cells_computed: int = 0


def _digest(value) -> str:
  """A hash of a parameter: strings, numbers, arrays and pytrees of them."""
  h = hashlib.sha256()
  if isinstance(value, (str, bytes)):
    h.update(b"str:" + (value.encode() if isinstance(value, str) else value))
    return h.hexdigest()
  leaves, treedef = jax.tree_util.tree_flatten(value)
  h.update(str(treedef).encode())
  for leaf in leaves:
    arr = np.asarray(leaf)
    h.update(f"{arr.dtype.str}{arr.shape}".encode())
    h.update(np.ascontiguousarray(arr).tobytes())
  return h.hexdigest()


def grid_fingerprint(name: str, axes, dtype, rows_per_chunk: int, fields,
                     params: Mapping[str, Any]) -> dict[str, str]:
  """What decides every cell of a sweep, one digest per named entry.

  Args:
    name: the kernel's name.
    axes: the grid axes.
    dtype: dtype the axes are computed in.
    rows_per_chunk: the chunking (the checkpoint's ``done`` refers to it).
    fields: ``{field: (dtype, shape)}`` of the kernel's output.
    params: the caller's parameters; keys must not be one of the driver's
      (``kernel``, ``axes``, ``dtype``, ``rows_per_chunk``, ``fields``).

  Returns:
    ``{entry: sha256 hex digest}``.
  """
  clash = sorted(set(params) & set(_DRIVER_KEYS))
  if clash:
    raise ValueError(f"sweep_grid: params may not use the driver's keys {clash}")
  out = {
      "kernel": _digest(name),
      "axes": _digest([np.asarray(a) for a in axes]),
      "dtype": _digest(str(np.dtype(dtype))),
      "rows_per_chunk": _digest(int(rows_per_chunk)),
      "fields": _digest(json.dumps({k: [str(d), list(s)] for k, (d, s) in fields.items()})),
  }
  out.update({str(k): _digest(v) for k, v in params.items()})
  return out


def grid_output_bytes(kernel: Callable, shape: Sequence[int], *, context=None, dtype=None,
                      batched: bool = False) -> int:
  """Bytes of the host arrays :func:`sweep_grid` allocates for a grid of ``shape``.

  Traces the kernel's output shapes only (``jax.eval_shape``: no compilation,
  no work), so a caller can refuse a grid beyond memory before it starts.
  """
  dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
  cell = (1,) if batched else ()
  one = jax.eval_shape(kernel, context, *(jax.ShapeDtypeStruct(cell, dtype) for _ in shape))
  cells = int(np.prod([int(s) for s in shape], dtype=object))
  per_cell = sum(np.dtype(s.dtype).itemsize * int(np.prod(s.shape[len(cell):], dtype=object))
                 for s in jax.tree_util.tree_leaves(one))
  return cells * per_cell


@functools.lru_cache(maxsize=32)
def _jitted_cells(kernel, ndim, batched):
  """One jitted function per kernel: a second sweep with the same kernel object
  and chunk shapes reuses its compilation."""
  return jax.jit(_cells(kernel, ndim, batched))


def _cells(kernel, ndim, batched):
  """The kernel over the outer product of d axes: ``fn(context, rows, *rest)``."""
  if batched:
    def fn(context, *axes):
      grids = jnp.meshgrid(*axes, indexing="ij")
      out = kernel(context, *(g.reshape(-1) for g in grids))
      return jax.tree_util.tree_map(lambda x: x.reshape(grids[0].shape + x.shape[1:]), out)
    return fn
  fn = kernel
  for i in reversed(range(ndim)):
    fn = jax.vmap(fn, (None,) + tuple(0 if j == i else None for j in range(ndim)))
  return fn


def _load_checkpoint(path, fingerprint, fields, shape, num_chunks):
  try:
    return _read_checkpoint(path, fingerprint, fields, shape, num_chunks)
  except CheckpointMismatch:
    raise
  except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
    raise CheckpointMismatch(
        f"sweep_grid: checkpoint {path} is not a readable sweep checkpoint "
        f"({type(e).__name__}: {e}); delete it or pass resume=False to start over") from e


def _read_checkpoint(path, fingerprint, fields, shape, num_chunks):
  saved = np.load(path, allow_pickle=False)
  if not isinstance(saved, np.lib.npyio.NpzFile):
    raise CheckpointMismatch(f"sweep_grid: {path} is a single .npy array, not a sweep "
                             "checkpoint; delete it or pass resume=False to overwrite it")
  with saved:
    if _FINGERPRINT not in saved.files or _DONE not in saved.files:
      raise CheckpointMismatch(
          f"sweep_grid: {path} is not a sweep checkpoint (no fingerprint); delete it or "
          "pass resume=False to overwrite it")
    try:
      old = json.loads(str(saved[_FINGERPRINT]))
    except json.JSONDecodeError:
      old = {}
    if old != fingerprint:
      differ = sorted(k for k in set(old) | set(fingerprint) if old.get(k) != fingerprint.get(k))
      raise CheckpointMismatch(
          f"sweep_grid: checkpoint {path} was written by a different sweep: "
          f"{', '.join(differ)} differ{'s' if len(differ) == 1 else ''}; delete it or pass "
          "resume=False to start over")
    out = {f: saved[f].copy() for f in fields}
    done = saved[_DONE].copy()
  # the fingerprint matches: arrays of another shape or dtype were edited in
  expected = {f: (d, shape + s) for f, (d, s) in fields.items()}
  expected[_DONE] = (np.dtype(bool), (num_chunks,))
  for f, (d, s) in expected.items():
    got = done if f == _DONE else out[f]
    if got.shape != s or got.dtype != d:
      raise CheckpointMismatch(
          f"sweep_grid: checkpoint {path} is invalid: its {f} has shape {got.shape} and dtype "
          f"{got.dtype}, this sweep's {s} and {d}; delete it or pass resume=False to start over")
  return out, done


def _save_checkpoint(path, fingerprint, out, done):
  tmp = str(path) + ".tmp.npz"
  try:
    np.savez(tmp, **{_FINGERPRINT: json.dumps(fingerprint, sort_keys=True), _DONE: done}, **out)
    os.replace(tmp, path)   # atomic: a reader sees the old or the new file, never half of one
  except BaseException:     # Ctrl-C or a full disk mid-write: no half file left behind
    with contextlib.suppress(OSError):
      os.remove(tmp)
    raise


def _stop_if_requested():
  if stop_requested.is_set():
    raise KeyboardInterrupt("jaxsafe.sweep.grid.stop_requested is set")


def _empty(dtype, shape):
  dtype = np.dtype(dtype)
  if dtype == np.bool_:
    return np.zeros(shape, dtype)
  if np.issubdtype(dtype, np.integer):
    return np.full(shape, -1, dtype)
  return np.full(shape, np.nan, dtype)


def sweep_grid(
    kernel: Callable,
    axes: Sequence,
    *,
    context=None,
    name: str | None = None,
    params: Mapping[str, Any] | None = None,
    dtype=None,
    rows_per_chunk: int | None = None,
    progress: bool = False,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = True,
    on_chunk: Callable[[int, int], None] | None = None,
    desc: str = "sweep",
    batched: bool = False,
) -> GridResult:
  """Evaluates a cell kernel on every cell of the outer product of ``axes``.

  Args:
    kernel: ``kernel(context, x_0, ..., x_{d-1})`` for one cell (scalar
      coordinates) returning a NamedTuple of fixed-shape arrays; jit-able.
    axes: d >= 1 one-dimensional arrays of coordinates.
    context: pytree of arrays passed to every call (traced, not baked in).
    name: the kernel's name in the fingerprint (default: its module and
      qualified name; name closures explicitly).
    params: everything else that decides a cell and is not in the axes
      (e.g. ``{"limits.q_min": ..., "dt": dt, "scene_sha256": ...}``); each
      entry is hashed into the checkpoint's fingerprint and named when a
      checkpoint does not match.
    dtype: dtype of the coordinates on the device (default: JAX's float).
    rows_per_chunk: rows of the leading axis per compiled call (default: all,
      or 64 with a progress bar or a checkpoint).
    progress: show a tqdm progress bar over the chunks.
    checkpoint: an ``.npz`` path; each finished chunk is saved there
      atomically, and a call with the same fingerprint resumes from it.
    resume: with ``False`` an existing checkpoint is ignored and overwritten;
      with ``True`` (default) one with another fingerprint raises
      :class:`CheckpointMismatch` (a ValueError) naming what differs.
    on_chunk: called as ``on_chunk(chunk, num_chunks)`` after each chunk is
      stored (and checkpointed).
    desc: label of the progress bar.
    batched: the kernel takes a batch of cells instead of one: it is called
      once per chunk with d arrays of shape (C,), the coordinates of the
      chunk's C cells (row-major), and returns fields of shape (C, ...). For
      kernels that batch themselves (e.g. an ASB check that keeps its lanes
      busy); C is the same for every chunk but a shorter last one.

  Returns:
    :class:`GridResult`.
  """
  validation.integer("rows_per_chunk", rows_per_chunk, "sweep_grid", low=1, optional=True)
  if not callable(kernel):
    raise ValueError(f"sweep_grid: kernel must be callable, got {type(kernel).__name__}")
  axes = tuple(np.asarray(a) for a in axes)
  if not axes or any(a.ndim != 1 or a.size < 1 for a in axes):
    raise ValueError(f"sweep_grid: axes must be non-empty 1-D arrays, got shapes "
                     f"{[a.shape for a in axes]}")
  dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
  name = name or f"{getattr(kernel, '__module__', '?')}.{getattr(kernel, '__qualname__', repr(kernel))}"
  shape = tuple(a.size for a in axes)
  n_rows = shape[0]
  if rows_per_chunk is None:
    rows_per_chunk = 64 if (progress or checkpoint) else n_rows
  rows_per_chunk = max(1, min(int(rows_per_chunk), n_rows))
  chunks = [(s, min(s + rows_per_chunk, n_rows)) for s in range(0, n_rows, rows_per_chunk)]

  cell = (1,) if batched else ()
  one = jax.eval_shape(kernel, context, *(jax.ShapeDtypeStruct(cell, dtype) for _ in axes))
  if not hasattr(one, "_fields"):
    raise ValueError(f"sweep_grid: the kernel must return a NamedTuple, got {type(one).__name__}")
  fields = {f: (np.dtype(s.dtype), tuple(s.shape)[len(cell):]) for f, s in zip(one._fields, one)}
  reserved = sorted(set(fields) & {_FINGERPRINT, _DONE})
  if reserved:
    raise ValueError(f"sweep_grid: kernel fields may not be named {reserved}")
  fingerprint = grid_fingerprint(name, axes, dtype, rows_per_chunk, fields, params or {})

  out = {f: _empty(d, shape + s) for f, (d, s) in fields.items()}
  done = np.zeros(len(chunks), bool)
  if checkpoint is not None and resume and os.path.exists(checkpoint):
    out, done = _load_checkpoint(checkpoint, fingerprint, fields, shape, len(chunks))

  cells = _jitted_cells(kernel, len(axes), batched)
  rest = tuple(jnp.asarray(a, dtype) for a in axes[1:])
  compiled = {}

  def compiled_for(rows):
    if rows not in compiled:
      compiled[rows] = cells.lower(context, jax.ShapeDtypeStruct((rows,), dtype), *rest).compile()
    return compiled[rows]

  _stop_if_requested()
  t0 = time.perf_counter()
  for s, e in chunks[:1] + chunks[-1:]:
    compiled_for(e - s)
  compile_seconds = time.perf_counter() - t0

  todo = [c for c in range(len(chunks)) if not done[c]]
  computed_rows = sum(chunks[c][1] - chunks[c][0] for c in todo)
  if progress:
    from tqdm.auto import tqdm
    todo = tqdm(todo, desc=desc, unit="chunk", initial=len(chunks) - len(todo),
                total=len(chunks))
  t1 = time.perf_counter()
  for c in todo:
    _stop_if_requested()
    s, e = chunks[c]
    values = jax.device_get(compiled_for(e - s)(context, jnp.asarray(axes[0][s:e], dtype), *rest))
    for f in fields:
      out[f][s:e] = getattr(values, f)
    done[c] = True
    if checkpoint is not None:
      _save_checkpoint(checkpoint, fingerprint, out, done)
    if on_chunk is not None:
      on_chunk(c, len(chunks))
  seconds = time.perf_counter() - t1
  per_row = int(np.prod([len(a) for a in axes[1:]], dtype=np.int64))
  return GridResult(values=type(one)(**out), axes=axes, seconds=seconds,
                    compile_seconds=compile_seconds, cells_computed=computed_rows * per_row)
