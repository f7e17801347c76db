"""Continuous (Sect. 1.3) and exact discrete IVS boundaries of one joint, for plotting."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxsafe import validation
from jaxsafe.deceleration import continuous_stop_distance, discrete_stop_distance
from jaxsafe.limits import JointLimits

__all__ = ["Boundaries", "ivs_boundaries"]


class Boundaries(NamedTuple):
  """IVS boundaries of one joint as curves q(v) for plotting.

  Attributes:
    v: (K,) velocities [rad/s].
    continuous_upper: (K,) ``q_max - v^2 / (2 |a_min|)`` for v >= 0, NaN else.
    continuous_lower: (K,) ``q_min + v^2 / (2 a_max)`` for v <= 0, NaN else.
    discrete_upper: (K,) exact discrete-time boundary for v >= 0 [rad].
    discrete_lower: (K,) exact discrete-time boundary for v <= 0 [rad].
  """

  v: np.ndarray
  continuous_upper: np.ndarray
  continuous_lower: np.ndarray
  discrete_upper: np.ndarray
  discrete_lower: np.ndarray


def ivs_boundaries(limits: JointLimits, dt, v) -> Boundaries:
  """Continuous (Sect. 1.3) and exact discrete IVS boundaries for one joint."""
  limits = validation.single_joint("ivs_boundaries", limits)
  v = np.asarray(v, np.float64)
  q_min, q_max = float(limits.q_min[0]), float(limits.q_max[0])
  a_up, a_down = -float(limits.a_min[0]), float(limits.a_max[0])
  speed = np.abs(v)
  up, down = v >= 0, v <= 0
  disc_up = np.asarray(discrete_stop_distance(jnp.asarray(speed), a_up, dt))
  disc_down = np.asarray(discrete_stop_distance(jnp.asarray(speed), a_down, dt))
  return Boundaries(
      v=v,
      continuous_upper=np.where(up, q_max - np.asarray(continuous_stop_distance(speed, a_up)), np.nan),
      continuous_lower=np.where(down, q_min + np.asarray(continuous_stop_distance(speed, a_down)), np.nan),
      discrete_upper=np.where(up, q_max - disc_up, np.nan),
      discrete_lower=np.where(down, q_min + disc_down, np.nan),
  )
