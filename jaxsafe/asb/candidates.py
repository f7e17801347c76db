"""Random candidate e-states for ASB checks (tests, benchmarks, the command line)."""

from __future__ import annotations

import numpy as np

from jaxsafe import validation
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene

__all__ = ["random_candidates"]


def random_candidates(scene: Scene, limits: JointLimits, batch: int, seed: int = 0,
                      speed_fraction: float = 1.0, base=None, spread=None):
  """Uniform random e-states inside the controller limits (numpy, float64).

  Args:
    scene: the scene (its number of joints ``scene.n``).
    limits: joint limits: positions uniform in the controller limits (10)-(11),
      velocities uniform in ``speed_fraction * [v_min, v_max]``.
    batch: number of candidates B.
    seed: numpy random seed.
    speed_fraction: scale of the velocities.
    base: centre of the set: a keyframe name of the scene (:meth:`Scene.keyframe`)
      or an e-state ``(q (n,), qdot (n,))``. Positions are then uniform in
      ``[q - spread, q + spread]`` and velocities in
      ``qdot + speed_fraction * [v_min, v_max]``, each cut to the limits.
      Default: the whole controller limits.
    spread: half-width of the positions about ``base`` [rad or m], one value or
      (n,); required with ``base`` (0: every candidate at the base q).

  Returns:
    (q, qdot), each (B, n).

  Raises:
    ValueError: bad arguments, ``spread`` without ``base`` or the reverse, or a
      base whose box about it misses the controller limits (naming the joint).
  """
  who = "random_candidates"
  validation.integer("batch", batch, who, low=0)
  validation.integer("seed", seed, who, low=0)
  validation.real_scalar("speed_fraction", speed_fraction, who, low=0.0)
  if limits.n != scene.n:
    raise ValueError(f"{who}: limits have {limits.n} joints, the scene has {scene.n}")
  rng = np.random.default_rng(seed)
  lo, hi = (np.asarray(x, float) for x in limits.controller_position_limits())
  v_lo, v_hi = np.asarray(limits.v_min, float) * speed_fraction, np.asarray(limits.v_max, float) * speed_fraction
  if (base is None) != (spread is None):
    raise ValueError(f"{who}: base and spread go together (spread [rad] is the half-width of "
                     "the positions about base)")
  if base is not None:
    if isinstance(base, (str, int, np.integer)):
      base_q, base_qdot = scene.keyframe(base)
    else:
      if len(base) != 2:
        raise ValueError(f"{who}: base must be a keyframe name or a pair (q, qdot), got {base!r}")
      base_q, base_qdot = base
      validation.real_array("base q", base_q, (scene.n,), who, what="joint positions")
      validation.real_array("base qdot", base_qdot, (scene.n,), who, what="joint velocities")
    validation.real_array("spread", spread, () if np.ndim(spread) == 0 else (scene.n,), who,
                          what="one value or one per joint")
    spread = np.broadcast_to(np.asarray(spread, float), (scene.n,))
    if not np.all(np.isfinite(spread) & (spread >= 0)):
      raise ValueError(f"{who}: spread must be finite and >= 0 [rad or m], got {spread.tolist()}")
    if not (np.all(np.isfinite(base_q)) and np.all(np.isfinite(base_qdot))):
      raise ValueError(f"{who}: base (q, qdot) has non-finite entries")
    base_q, base_qdot = np.asarray(base_q, float), np.asarray(base_qdot, float)
    lo, hi = np.maximum(lo, base_q - spread), np.minimum(hi, base_q + spread)
    v_lo, v_hi = (np.maximum(np.asarray(limits.v_min, float), base_qdot + v_lo),
                  np.minimum(np.asarray(limits.v_max, float), base_qdot + v_hi))
    names = scene.joint_names
    for what, a, b in (("positions", lo, hi), ("velocities", v_lo, v_hi)):
      empty = [f"{names[i]} [{a[i]:.4g}, {b[i]:.4g}]" for i in np.flatnonzero(a > b)]
      if empty:
        raise ValueError(f"{who}: the base's {what} with spread {spread.tolist()} miss the "
                         f"controller limits (10)-(11) at joint(s) {'; '.join(empty)}")
  q = rng.uniform(lo, hi, size=(batch, scene.n))
  qdot = rng.uniform(v_lo, v_hi, size=(batch, scene.n))
  return q, qdot
