"""Exact, batched, differentiable QP layer for the control law (2)-(3).

Public API: :func:`solve_qp`, :func:`solve_least_squares`, :class:`QPSolution`,
:class:`QPStatus`. See :mod:`jaxsafe.qp.layer` for the method and the
differentiation convention.
"""

from jaxsafe.qp.layer import default_tolerances, solve_least_squares, solve_qp
from jaxsafe.qp.status import QPSolution, QPStatus, status_message

__all__ = [
    "QPSolution",
    "QPStatus",
    "default_tolerances",
    "solve_least_squares",
    "solve_qp",
    "status_message",
]
