"""What a QP solve says about itself: a status code and a solution record."""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax

__all__ = ["QPStatus", "QPSolution", "status_message"]


class QPStatus(enum.IntEnum):
  """Outcome of one QP solve (``QPSolution.status``, int32).

  Only ``SOLVED`` comes with a solution; every other status sets ``x`` to NaN
  so that it cannot be mistaken for an answer.
  """

  SOLVED = 0
  """KKT conditions hold within tolerance; ``x`` is the unique minimizer."""
  INFEASIBLE_BOUNDS = 1
  """Some ``lb_i > ub_i``, ``lb_i = +inf`` or ``ub_i = -inf``: the box is empty."""
  INFEASIBLE = 2
  """The box and the rows ``G x <= h`` have no common point (a row with
  ``h_k = -inf`` counts as such)."""
  NOT_CONVERGED = 3
  """The iteration budget ran out or the final KKT check failed."""
  NONFINITE_INPUT = 4
  """NaN in any input, or +-inf in P, q or G (bounds and h may be infinite)."""
  NOT_POSITIVE_DEFINITE = 5
  """P is not numerically positive definite (e.g. a singular A with zero
  damping): the minimizer is not unique, or not defined."""


_MESSAGES = {
    QPStatus.SOLVED: "solved",
    QPStatus.INFEASIBLE_BOUNDS: "infeasible: empty box (lb > ub)",
    QPStatus.INFEASIBLE: "infeasible: the box and G x <= h have no common point",
    QPStatus.NOT_CONVERGED: "not converged: iteration budget exhausted or KKT check failed",
    QPStatus.NONFINITE_INPUT: "non-finite input (NaN, or inf in P, q or G)",
    QPStatus.NOT_POSITIVE_DEFINITE: "P is not positive definite (singular least squares?)",
}


def status_message(status) -> str:
  """Human-readable text of a status code (a Python int or a concrete array)."""
  return _MESSAGES[QPStatus(int(status))]


class QPSolution(NamedTuple):
  """Result of one QP solve. Batched under ``vmap`` (leading batch axes).

  Attributes:
    x: (n,) minimizer; NaN unless ``status == SOLVED``. Differentiable.
    status: int32 scalar, a :class:`QPStatus`.
    bound_multipliers: (n,) signed multipliers ``z`` of ``lb <= x <= ub``:
      ``z_i > 0`` at an upper bound, ``< 0`` at a lower bound, 0 if free, with
      ``P x + q + G^T mu + z = 0``. Not differentiated (stop_gradient).
    row_multipliers: (m,) multipliers ``mu >= 0`` of ``G x <= h``.
    active_bounds: (n,) int32, -1 held at lb, +1 held at ub, 0 free (the
      solver's final working set; used by the derivative).
    active_rows: (m,) bool, rows of ``G x <= h`` in the working set.
    primal_residual: scalar, largest scaled violation of a constraint.
    dual_residual: scalar, largest scaled violation of stationarity or of
      a multiplier sign.
    iterations: int32 scalar, active-set changes made.
  """

  x: jax.Array
  status: jax.Array
  bound_multipliers: jax.Array
  row_multipliers: jax.Array
  active_bounds: jax.Array
  active_rows: jax.Array
  primal_residual: jax.Array
  dual_residual: jax.Array
  iterations: jax.Array
