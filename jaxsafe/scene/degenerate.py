"""Robot-environment pairs that can never be safe or never change, found when a scene loads.

Two kinds, both decided from the motion bound (``jaxsafe.scene.motion``), with
no sampling claim:

* **constant**: the pair's motion bound row is zero (``pair_motion_bound``
  with ``plane_pair_factors``): no robot joint can change its distance, e.g. a
  link turned only by a pan joint about a floor's normal. Its distance is the
  one at ``qpos0``. (A geom on a body no robot joint moves is environment and
  never in a robot-environment pair: ``jaxsafe.scene.pairs``.)
* **never safe**: the distance is below the clearance e_c at every
  configuration the joints can reach. Proved for pairs changed by at most
  :data:`MAX_JOINTS` robot joints, each with a finite range (an unlimited
  hinge: one turn, the distance being 2 pi periodic): the distance is
  evaluated (``mujoco.mj_geomDistance``) on a grid with spacing h_j over those
  joints' ranges (the other joints do not change it), and every reachable q
  lies within h_j / 2 of a grid point along each joint, so
  ``max_q d(q) <= max_grid d + sum_j Lp_j h_j / 2`` (``Lp`` bounds the
  distance's change per unit motion of each joint along a monotone path). The
  pair is never safe when that bound is below e_c by :data:`TOLERANCE`. A
  constant pair below e_c is never safe too. Pairs moved by more joints are
  not decided (not reported).

The grid stops at the first point whose distance reaches the bound's
threshold, so a pair that is safe somewhere costs one ``mj_kinematics`` and
one ``mj_geomDistance`` (MuJoCo C, no JIT compile).
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import mujoco
import numpy as np

from jaxsafe.scene.pairs import HINGE, object_name

__all__ = ["MODES", "MAX_JOINTS", "TOLERANCE", "DegeneratePair", "NeverSafePairsError",
           "find_degenerate_pairs", "refusal_message"]

MODES = ("error", "exclude", "keep")
MAX_JOINTS = 3
# grid points per joint, by the number of joints that change the pair
GRID_POINTS = {1: 65, 2: 25, 3: 9}
# [m] margin of the "never safe" proof against mj_geomDistance's convergence
# tolerance (GJK on convex pairs): a pair is refused only when clearly below e_c
TOLERANCE = 1e-5
_FAR = 1e3   # [m] distmax of a constant pair's distance


class DegeneratePair(NamedTuple):
  """One robot-environment pair that is constant or never safe.

  Attributes:
    geoms: (robot geom id, environment geom id).
    robot_geom, env_geom, robot_body, env_body: their MJCF names.
    kind: ``"constant"`` (no robot joint changes its distance; never safe
      where that distance is below e_c) or ``"never_safe"`` (changes, but is
      proved below e_c at every reachable configuration).
    distance_min: smallest distance found [m] (a constant pair: its distance).
    distance_max: proved upper bound on its distance over the joints' ranges [m]
      (a constant pair: its distance).
    joints: the robot joints that change it (empty for a constant pair).
    excluded: dropped from the scene (``degenerate_pairs="exclude"``).
  """

  geoms: tuple
  robot_geom: str
  env_geom: str
  robot_body: str
  env_body: str
  kind: str
  distance_min: float
  distance_max: float
  joints: tuple
  excluded: bool = False

  def describe(self) -> str:
    names = f"geom {self.robot_geom!r} (body {self.robot_body!r}) - geom {self.env_geom!r} " \
            f"(body {self.env_body!r})"
    if self.kind == "constant":
      return f"{names}: constant distance {self.distance_min:.4g} m (no robot joint changes it)"
    return (f"{names}: distance between {self.distance_min:.4g} and at most "
            f"{self.distance_max:.4g} m over the range of joints {list(self.joints)}")


def _joint_ranges(m, joint_ids, ks):
  """(len(ks), 2) ranges of robot joints ks, or None where one is an unlimited slide."""
  out = []
  for k in ks:
    j = joint_ids[k]
    if m.jnt_limited[j]:
      out.append(m.jnt_range[j])
    elif m.jnt_type[j] == HINGE:
      out.append((-np.pi, np.pi))
    else:
      return None
  return np.asarray(out, float)


def find_degenerate_pairs(m: mujoco.MjModel, joint_ids, joint_names, env_pairs,
                          pair_motion: np.ndarray, clearance: float) -> list[DegeneratePair]:
  """The constant and the never-safe pairs among ``env_pairs`` (module docstring).

  Args:
    m: the model; joint_ids: (n,) robot joints; joint_names: their names.
    env_pairs: (P, 2) (robot geom, environment geom) ids.
    pair_motion: (P, n) pair motion bound (``motion.pair_motion_bound`` with plane factors).
    clearance: e_c [m] (>= 0).
  """
  G, B = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  qpos_adr = m.jnt_qposadr[np.asarray(joint_ids, int)]
  out = []

  def report(p, kind, lo, hi, ks):
    ga, gb = (int(g) for g in env_pairs[p])
    out.append(DegeneratePair(
        (ga, gb), object_name(m, G, ga), object_name(m, G, gb),
        object_name(m, B, m.geom_bodyid[ga]), object_name(m, B, m.geom_bodyid[gb]),
        kind, float(lo), float(hi), tuple(joint_names[k] for k in ks)))

  for p, (ga, gb) in enumerate(env_pairs):
    ks = np.flatnonzero(pair_motion[p] > 0)
    if len(ks) == 0:
      d.qpos[:] = m.qpos0
      mujoco.mj_kinematics(m, d)
      dist = mujoco.mj_geomDistance(m, d, int(ga), int(gb), _FAR, None)
      report(p, "constant", dist, dist, ks)
      continue
    if len(ks) > MAX_JOINTS:
      continue
    ranges = _joint_ranges(m, joint_ids, ks)
    if ranges is None:
      continue
    count = GRID_POINTS[len(ks)]
    h = (ranges[:, 1] - ranges[:, 0]) / (count - 1)
    threshold = clearance - TOLERANCE - float(np.sum(pair_motion[p, ks] * h / 2))
    if not np.isfinite(threshold):
      continue
    distmax = max(threshold, 0.0) + 0.01   # any distance >= threshold ends the search
    axes = [np.linspace(lo, hi, count) for lo, hi in ranges]
    d.qpos[:] = m.qpos0
    lowest, highest = np.inf, -np.inf
    for point in itertools.product(*axes):
      d.qpos[qpos_adr[ks]] = point
      mujoco.mj_kinematics(m, d)
      dist = mujoco.mj_geomDistance(m, d, int(ga), int(gb), distmax, None)
      if not dist < threshold:   # NaN too: not proved
        break
      lowest, highest = min(lowest, dist), max(highest, dist)
    else:
      report(p, "never_safe", lowest, highest + (clearance - TOLERANCE - threshold), ks)
  return out


def refusal_message(reports, clearance: float, who: str = "Scene.from_mjcf",
                    option: str = "degenerate_pairs=\"{}\"") -> str:
  """One line naming each never-safe pair, with the MJCF ``<exclude>`` that removes it
  (``option``: how the caller spells the switch, e.g. ``--degenerate-pairs {}``)."""
  excludes = []
  for r in reports:
    tag = f'<exclude body1="{r.env_body}" body2="{r.robot_body}"/>'
    if tag not in excludes:
      excludes.append(tag)
  return (f"{who}: {len(reports)} robot-environment pair(s) can never be safe at the clearance "
          f"e_c = {clearance:g} m (every configuration the joints reach is below it, so every "
          f"state would be unsafe): " + "; ".join(r.describe() for r in reports) +
          f". Remove them in the MJCF with <contact>{''.join(excludes)}</contact> (an exclude "
          "drops every geom pair of its two bodies), or load with " + option.format("exclude") +
          " (drops exactly these pairs) or " + option.format("keep"))


class NeverSafePairsError(ValueError):
  """A scene refused for its never-safe pairs (``reports``, at ``clearance`` [m])."""

  def __init__(self, reports, clearance, who="Scene.from_mjcf"):
    super().__init__(refusal_message(reports, clearance, who))
    self.reports, self.clearance = tuple(reports), float(clearance)
