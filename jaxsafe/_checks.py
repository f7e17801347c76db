"""Input checks shared by the public functions: clear errors before long work."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(x) -> bool:
  """True where ``x`` has a value now (not a tracer under jit / vmap)."""
  try:
    np.asarray(x)
  except (jax.errors.TracerArrayConversionError,
          jax.errors.ConcretizationTypeError):
    return False
  return True


def positive_scalar(name: str, value):
  """Raises ValueError if a concrete ``value`` is not a finite number > 0.

  Traced values cannot be checked at trace time; they pass through with
  non-positive or non-finite entries replaced by NaN, so every verdict built
  on them is "not safe".
  """
  if is_concrete(value):
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 0:
      raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
    if not (np.isfinite(arr) and arr > 0):
      raise ValueError(f"{name} must be a finite number > 0, got {arr.item()}")
    return value
  value = jnp.asarray(value)
  return jnp.where(jnp.isfinite(value) & (value > 0), value, jnp.nan)


def joint_vector(name: str, value, n: int, dtype, batched: bool = False):
  """Converts to an array of ``n`` joints (last axis); raises on a wrong shape."""
  arr = jnp.asarray(value, dtype)
  if arr.ndim == 0 or arr.shape[-1] != n or (not batched and arr.ndim != 1):
    expected = f"(B, {n})" if batched else f"({n},)"
    raise ValueError(
        f"{name} must have shape {expected} (one entry per joint), got {arr.shape}")
  return arr


def single_joint(who: str, limits):
  """Returns ``limits`` if they are for one joint; raises ValueError otherwise."""
  if limits.n != 1:
    raise ValueError(
        f"{who} maps one joint; got limits for {limits.n} joints ({limits.names}). "
        "Select one, e.g. with jax.tree_util.tree_map(lambda x: x[i:i+1], limits)")
  return limits
