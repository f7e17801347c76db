"""Affine slices of the arm's e-state space: ``(q, qdot) = base + sum_k x_k D_k``.

A grid cell with coordinates ``x = (x_0, ..., x_{d-1})`` is the e-state
``sigma = base + x @ directions`` with ``sigma = (q, qdot)`` of length 2n.
One rule covers every map: (q_i, qdot_i) with the other joints held, (q_i, q_j)
at a fixed joint velocity, a speed along a joint-space direction against a
position, and N-D grids (d > 2).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxsafe import validation

__all__ = ["EStateSlice", "affine_slice", "joint_phase_slice", "joint_pair_slice",
           "direction_speed_slice"]


class EStateSlice(NamedTuple):
  """A d-dimensional affine slice of the e-state space (NumPy float64).

  Attributes:
    base: (2n,) e-state ``(q, qdot)`` at x = 0 [rad, rad/s].
    directions: (d, 2n) one row per grid axis [e-state units per axis unit].
    axis_labels: d axis names with units, for figures (e.g. ``"q_2 [rad]"``).
    description: the fixed part of the e-state, in words (figure titles).
  """

  base: np.ndarray
  directions: np.ndarray
  axis_labels: tuple
  description: str

  @property
  def n(self) -> int:
    """Number of joints."""
    return self.base.shape[0] // 2

  @property
  def ndim(self) -> int:
    return self.directions.shape[0]

  def states(self, *coords):
    """(q, qdot), each ``coords[0].shape + (n,)``, of the cells at ``coords`` (NumPy)."""
    x = np.stack(np.broadcast_arrays(*(np.asarray(c, float) for c in coords)), -1)
    sigma = self.base + x @ self.directions
    return sigma[..., :self.n], sigma[..., self.n:]


def affine_slice(base_q, base_qdot, directions, axis_labels=None, description="") -> EStateSlice:
  """A general slice: ``(q, qdot) = (base_q, base_qdot) + sum_k x_k directions[k]``.

  Args:
    base_q: (n,) joint positions at x = 0 [rad].
    base_qdot: (n,) joint velocities at x = 0 [rad/s].
    directions: (d, 2n) rows ``(dq, dqdot)`` per grid axis.
    axis_labels: d names with units (default ``"x_k"``).
    description: the fixed part of the e-state, for titles.

  Raises:
    ValueError: on mismatched shapes, non-finite values or a zero direction.
  """
  base_q = np.asarray(base_q, float).reshape(-1)
  base_qdot = np.asarray(base_qdot, float).reshape(-1)
  n = base_q.size
  if base_qdot.size != n:
    raise ValueError(f"base_q has {n} joints, base_qdot {base_qdot.size}")
  directions = np.atleast_2d(np.asarray(directions, float))
  if directions.ndim != 2 or directions.shape[1] != 2 * n:
    raise ValueError(f"directions must have shape (d, {2 * n}) for {n} joints, got "
                     f"{directions.shape}")
  for name, a in (("base_q", base_q), ("base_qdot", base_qdot), ("directions", directions)):
    if not np.all(np.isfinite(a)):
      raise ValueError(f"{name} has non-finite entries")
  if np.any(np.all(directions == 0, axis=1)):
    raise ValueError("a slice direction is zero")
  d = directions.shape[0]
  labels = tuple(axis_labels) if axis_labels is not None else tuple(f"x_{k}" for k in range(d))
  if len(labels) != d:
    raise ValueError(f"{d} directions but {len(labels)} axis labels")
  return EStateSlice(np.concatenate([base_q, base_qdot]), directions, labels, description)


def _joint(who, n, i, name, names):
  """The int index of joint ``i`` (an integer in [0, n), or a name in ``names``)."""
  if names is not None and len(names) != n:
    raise ValueError(f"{who}: names has {len(names)} entries for {n} joints")
  if isinstance(i, (int, np.integer)) and not isinstance(i, (bool, np.bool_)) and i < 0:
    raise ValueError(f"{who}: joint index {name} = {i} out of range for {n} joints")
  return validation.index(f"joint {name}", i, n, who, names=names)


def _unit(n, i):
  e = np.zeros(n)
  e[i] = 1.0
  return e


def _joint_array(who, name, value, n):
  """(n,) float64 copy of a per-joint array; ValueError naming it otherwise."""
  validation.real_array(name, value, (n,), who, what=f"one entry per joint, {n} joints")
  return np.asarray(value, float).reshape(-1)


def _positions(who, q):
  validation.real_array("q", q, (None,), who, what="joint positions")
  return np.asarray(q, float)


def _fmt(v, unit):
  return "(" + ", ".join(f"{x:.3g}" for x in v) + f") {unit}"


def _joint_name(names, i):
  return names[i] if names else f"joint {i}"


def joint_phase_slice(q, i, qdot=None, names=None) -> EStateSlice:
  """The (q_i, qdot_i) plane with the other joints at ``q`` and ``qdot``.

  Args:
    q: (n,) positions of the other joints [rad] (entry i is ignored).
    i: the swept joint.
    qdot: (n,) velocities of the other joints [rad/s] (default 0; entry i ignored).
    names: joint names for the labels.
  """
  who = "joint_phase_slice"
  q = _positions(who, q)
  n = q.size
  i = _joint(who, n, i, "i", names)
  e = _unit(n, i)
  qdot = np.zeros(n) if qdot is None else _joint_array(who, "qdot", qdot, n)
  base_q, base_qdot = q * (1 - e), qdot * (1 - e)
  z = np.zeros(n)
  j = _joint_name(names, i)
  desc = f"{j} swept; q = {_fmt(base_q, 'rad')}, q̇ = {_fmt(base_qdot, 'rad/s')}"
  return affine_slice(base_q, base_qdot, [np.r_[e, z], np.r_[z, e]],
                      (f"q of {j} [rad]", f"q̇ of {j} [rad/s]"), desc)


def joint_pair_slice(q, i, j, qdot=None, names=None) -> EStateSlice:
  """The (q_i, q_j) plane at the joint velocity ``qdot`` (other joints at ``q``)."""
  who = "joint_pair_slice"
  q = _positions(who, q)
  n = q.size
  i, j = _joint(who, n, i, "i", names), _joint(who, n, j, "j", names)
  ei, ej = _unit(n, i), _unit(n, j)
  if i == j:
    raise ValueError("joint_pair_slice needs two different joints")
  qdot = np.zeros(n) if qdot is None else _joint_array(who, "qdot", qdot, n)
  base_q = q * (1 - ei) * (1 - ej)
  z = np.zeros(n)
  a, b = _joint_name(names, i), _joint_name(names, j)
  desc = f"{a} x {b}; q = {_fmt(base_q, 'rad')}, q̇ = {_fmt(qdot, 'rad/s')}"
  return affine_slice(base_q, qdot, [np.r_[ei, z], np.r_[ej, z]],
                      (f"q of {a} [rad]", f"q of {b} [rad]"), desc)


def direction_speed_slice(q, i, direction, names=None) -> EStateSlice:
  """Position q_i against a speed s along a joint-space ``direction``: qdot = s w.

  Args:
    q: (n,) positions of the other joints [rad] (entry i is ignored).
    i: the joint whose position is swept.
    direction: (n,) joint-space direction w (normalised to |w| = 1); the
      speed axis is in rad/s along it.
  """
  who = "direction_speed_slice"
  q = _positions(who, q)
  n = q.size
  i = _joint(who, n, i, "i", names)
  e = _unit(n, i)
  w = _joint_array(who, "direction", direction, n)
  # scaled by its largest entry first: the norm of 1e300-entries overflows
  top = np.max(np.abs(w)) if np.all(np.isfinite(w)) else np.nan
  if not top > 0:
    raise ValueError(f"{who}: direction must be a finite nonzero ({n},) vector, got {w}")
  w = w / top
  w = w / np.linalg.norm(w)
  base_q = q * (1 - e)
  z = np.zeros(n)
  a = _joint_name(names, i)
  desc = f"q̇ = s · {_fmt(w, '')}; q = {_fmt(base_q, 'rad')}"
  return affine_slice(base_q, z, [np.r_[e, z], np.r_[z, w]],
                      (f"q of {a} [rad]", "speed s along w [rad/s]"), desc)
