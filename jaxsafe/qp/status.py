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
  """The KKT conditions hold on the original data within ``kkt_tol``
  (scaled primal and dual residuals, multiplier signs): ``x`` is a
  minimizer (the unique one when P is positive definite on the free
  variables)."""
  INFEASIBLE_BOUNDS = 1
  """Some ``lb_i > ub_i``, ``lb_i = +inf`` or ``ub_i = -inf``: the box is empty."""
  INFEASIBLE = 2
  """The box and the rows have no common point, certified: a row with
  ``h_k = -inf``, or a Farkas dual ray ``y`` whose weighted row ``y^T G``
  is impossible over the box, checked on the original data
  (:mod:`jaxsafe.qp.certificate`). Never for a problem without rows."""
  NOT_CONVERGED = 3
  """Neither SOLVED nor INFEASIBLE could be certified within the work
  budget (``max_iter`` changes per inner solve, ``max_outer`` proximal
  iterations). Also the outcome of an unbounded problem (a singular P and q
  descending along a null direction that no constraint stops): the outer
  iterations walk along it until the budget ends; unboundedness is not
  reported, as it cannot be told from a huge minimizer in floating point."""
  NONFINITE_INPUT = 4
  """NaN in any input, or +-inf in P, q or G (bounds and h may be infinite)."""
  NOT_POSITIVE_DEFINITE = 5
  """P is not positive semidefinite: an eigenvalue below ``-t``, ``t = 100 n
  eps max P_ii`` (rounding; :func:`jaxsafe.qp.linalg.is_positive_semidefinite`:
  the pivots of ``P + 2 t I``); the problem is not convex. Between ``-t`` and 0
  either this or a solve. (A singular but semidefinite P, e.g. least squares
  with zero damping, is solved.)"""


_MESSAGES = {
    QPStatus.SOLVED: "solved",
    QPStatus.INFEASIBLE_BOUNDS: "infeasible: empty box (lb > ub)",
    QPStatus.INFEASIBLE: "infeasible: the box and G x <= h have no common point",
    QPStatus.NOT_CONVERGED: "not converged: work budget exhausted before a certified answer",
    QPStatus.NONFINITE_INPUT: "non-finite input (NaN, or inf in P, q or G)",
    QPStatus.NOT_POSITIVE_DEFINITE: "P is not positive semidefinite (not convex)",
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
    iterations: int32 scalar, active-set changes made (all inner solves).
    equality_multipliers: (m_eq,) multipliers of ``A_eq x = b_eq`` (any
      sign), with ``P x + q + G^T mu + A_eq^T nu + z = 0``.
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
  equality_multipliers: jax.Array
