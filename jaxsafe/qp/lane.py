"""What one lane of the working-set search takes and gives.

The dummy-problem rule (a lane that failed screening or is not positive
definite runs on a harmless problem) and the :class:`WorkingSet` record,
shared by the XLA path (:mod:`jaxsafe.qp.working_set`) and the compiled
kernel (:mod:`jaxsafe.qp.native`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["WorkingSet", "sanitize", "DUMMY_BOX", "DUMMY_H"]

# The harmless problem: P^{-1} = I, q = 0, box [-1, 1], rows 0 x <= 1
# (feasible at 0, solved before any step).
DUMMY_BOX = 1.0
DUMMY_H = 1.0


class WorkingSet(NamedTuple):
  """What the layer needs of the final working set A (one problem)."""

  inverse: jax.Array            # (n, n) P^{-1} (the identity on a dummy lane)
  H: jax.Array                  # (p, p) (C_A P^{-1} C_A^T)^{-1}, zero off A
  positive_definite: jax.Array  # bool, P passed the definiteness test
  u: jax.Array                  # (p,) signed multipliers, 0 off A
  active: jax.Array             # (p,) bool
  side: jax.Array               # (p,) +1 upper, -1 lower side
  infeasible: jax.Array         # bool
  iterations: jax.Array         # int32
  values: jax.Array             # (p,) C x at the final iterate
  blocking: jax.Array           # int32, the row found dependent when infeasible, else -1
  blocking_side: jax.Array      # its side (+1 upper)


def sanitize(flag, q, lb, ub, G, h, row_lo):
  """The harmless problem a flagged lane runs on (P^{-1} = I, feasible at 0)."""
  return (jnp.where(flag, 0, q), jnp.where(flag, -DUMMY_BOX, lb), jnp.where(flag, DUMMY_BOX, ub),
          jnp.where(flag, 0, G), jnp.where(flag, DUMMY_H, h), jnp.where(flag, -jnp.inf, row_lo))
