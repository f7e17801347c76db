"""Random candidate e-states for ASB checks (tests, benchmarks, the command line)."""

from __future__ import annotations

import numpy as np

from jaxsafe import validation
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene

__all__ = ["random_candidates"]


def random_candidates(scene: Scene, limits: JointLimits, batch: int, seed: int = 0,
                      speed_fraction: float = 1.0):
  """Uniform random e-states inside the controller limits (numpy, float64).

  Args:
    scene: the scene (its number of joints ``scene.n``).
    limits: joint limits: positions uniform in the controller limits (10)-(11),
      velocities uniform in ``speed_fraction * [v_min, v_max]``.
    batch: number of candidates B.
    seed: numpy random seed.
    speed_fraction: scale of the velocities.

  Returns:
    (q, qdot), each (B, n).
  """
  validation.integer("batch", batch, "random_candidates", low=0)
  validation.integer("seed", seed, "random_candidates", low=0)
  validation.real_scalar("speed_fraction", speed_fraction, "random_candidates", low=0.0)
  if limits.n != scene.n:
    raise ValueError(f"random_candidates: limits have {limits.n} joints, the scene has {scene.n}")
  rng = np.random.default_rng(seed)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  q = rng.uniform(lo, hi, size=(batch, scene.n))
  qdot = rng.uniform(np.asarray(limits.v_min), np.asarray(limits.v_max),
                     size=(batch, scene.n)) * speed_fraction
  return q, qdot
