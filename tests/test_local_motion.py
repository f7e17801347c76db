"""The local motion bound of the certified ASB check (``jaxsafe.scene.motion``).

Checked against brute force with MuJoCo C: points of the robot geoms and pair
distances (``mj_geomDistance``) along monotone joint paths never move more
than the bound from the path's start, on random arms with hinge and slide
joints, two joints on one body, self pairs and every environment geom type.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsafe.scene import Scene, kinematics, load_bundled_scene
from jaxsafe.scene import motion

from arm_models import random_arm, surface_points


@pytest.fixture(scope="module")
def arms():
  rng = np.random.default_rng(11)
  out = [Scene.from_mjcf(random_arm(rng), self_collision=True) for _ in range(3)]
  return out + [load_bundled_scene("plane"), load_bundled_scene("cutterhead")]


def _levers(scene, q):
  fk = kinematics.robot_kinematics(scene, jnp.asarray(q))
  return np.asarray(motion.local_levers(scene.local_motion, *fk))


def _geom_rows(scene, lever, dq):
  """(G, n) per-joint coefficients of a geom's point motion: min(L, lever + growth |dq|)."""
  plan = scene.local_motion
  return np.minimum(plan.L, lever + plan.growth @ np.abs(dq))


def _paths(scene, rng, count):
  """Random straight (so joint-wise monotone) paths inside the joint ranges, 17 points each."""
  r = scene.mj_model.jnt_range[scene.joint_ids]
  for _ in range(count):
    q0 = rng.uniform(r[:, 0], r[:, 1])
    q1 = np.clip(q0 + rng.uniform(-1, 1, scene.n) * rng.uniform(0.02, 1.0), r[:, 0], r[:, 1])
    yield q0 + np.linspace(0, 1, 17)[:, None] * (q1 - q0)


def test_levers_bound_distances_to_the_joint_axes(arms):
  """lever[g, j] >= distance of every point of geom g from hinge j's axis (MuJoCo C
  anchors and axes), <= the global bound L, 1 for slides, 0 where j does not move g."""
  rng = np.random.default_rng(0)
  for scene in arms:
    m, d = scene.mj_model, mujoco.MjData(scene.mj_model)
    plan = scene.local_motion
    tight = 0.0
    for path in _paths(scene, rng, 6):
      q = path[0]
      lever = _levers(scene, q)
      assert np.all(lever <= plan.L + 1e-9)
      d.qpos[scene.qpos_adr] = q
      mujoco.mj_kinematics(m, d)
      for gi, g in enumerate(scene.robot_geoms):
        pts = d.geom_xpos[g] + surface_points(m, g, rng) @ d.geom_xmat[g].reshape(3, 3).T
        for k, jj in enumerate(scene.joint_ids):
          if not plan.moves[gi, k]:
            assert lever[gi, k] == 0
          elif not plan.hinge[k]:
            assert lever[gi, k] == 1
          else:
            r = pts - d.xanchor[jj]
            dist = np.linalg.norm(np.cross(d.xaxis[jj], r), axis=1).max()
            assert dist <= lever[gi, k] + 1e-12, (scene, g, k)
            tight = max(tight, dist / lever[gi, k])
    assert tight > 0.9  # the hull points are reached


def test_local_bound_covers_point_and_pair_motion(arms):
  """Along monotone paths from q0: the path length of every surface point of geom g
  is at most sum_j rows[g, j] |dq_j|, and the total variation of every pair
  distance (env and self, mj_geomDistance) at most local_pair_motion (what the
  two-endpoint certificate needs); never above the global bound, and below it
  (the bound is tighter, not the same)."""
  rng = np.random.default_rng(1)
  ft = np.zeros(6)
  ratio_global = []
  for scene in arms:
    m, d = scene.mj_model, mujoco.MjData(scene.mj_model)
    pair_motion = jax.jit(lambda lev, dq, s=scene: motion.local_pair_motion(s.local_motion,
                                                                          lev, dq))
    worst = 0.0
    for path in _paths(scene, rng, 8):
      lever = _levers(scene, path[0])
      offs = {g: surface_points(m, g, rng, 24) for g in scene.robot_geoms}
      pts, dist = [], []
      for q in path:
        d.qpos[scene.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        pts.append([d.geom_xpos[g] + offs[g] @ d.geom_xmat[g].reshape(3, 3).T
                    for g in scene.robot_geoms])
        dist.append([mujoco.mj_geomDistance(m, d, a, b, 10.0, ft) for a, b in scene.pairs])
      dist = np.array(dist)
      pts = np.array(pts)                                   # (K, G, points, 3)
      length = np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=-1), axis=0).max(axis=-1)
      variation = np.cumsum(np.abs(np.diff(dist, axis=0)), axis=0)
      for k in range(1, len(path)):
        dq = path[k] - path[0]
        rows = _geom_rows(scene, lever, dq)
        assert np.all(length[k - 1] <= rows @ np.abs(dq) + 1e-9)
        bound = np.asarray(pair_motion(jnp.asarray(lever), jnp.asarray(dq)))
        glob = scene.pair_motion_bound @ np.abs(dq)
        change = variation[k - 1]
        assert np.all(change <= bound + 1e-9), (scene, change - bound)
        assert np.all(bound <= glob + 1e-9)
        worst = max(worst, float(np.max(change / np.maximum(bound, 1e-12))))
        ratio_global.append(np.sum(bound) / np.sum(glob))
    assert worst > 0.3, scene  # not vacuous
  assert np.median(ratio_global) < 0.8


def test_growth_term_is_needed():
  """Without the growth of the lever along the motion (joints after the hinge
  unfolding the arm) the bound fails: a two-link arm folded onto the base axis."""
  xml = ('<mujoco><worldbody><geom name="wall" type="box" size="0.05 1 1" pos="1.5 0 0"/>'
         '<body name="a"><joint name="base" axis="0 0 1" range="-3 3"/>'
         '<geom type="capsule" size="0.02" fromto="0 0 0 0.5 0 0" contype="0" conaffinity="0"/>'
         '<body name="b" pos="0.5 0 0"><joint name="elbow" axis="0 0 1" range="-3.2 3.2"/>'
         '<geom name="tip" type="sphere" size="0.02" pos="0.5 0 0"/></body></body>'
         '</worldbody></mujoco>')
  scene = Scene.from_mjcf(xml)
  q0 = np.array([0.0, np.pi])           # the tip sits on the base axis
  lever = _levers(scene, q0)
  assert lever[0, 0] < 0.03              # a tiny lever about the base at q0
  dq = np.array([3.0, -0.5])             # turn the base while unfolding a little
  d = mujoco.MjData(scene.mj_model)
  tip = []
  for s in np.linspace(0, 1, 401):
    d.qpos[:] = q0 + s * dq
    mujoco.mj_kinematics(scene.mj_model, d)
    tip.append(d.geom_xpos[scene.robot_geoms[0]].copy())
  moved = np.sum(np.linalg.norm(np.diff(np.array(tip), axis=0), axis=1))  # path length
  with_growth = _geom_rows(scene, lever, dq) @ np.abs(dq)
  without = np.minimum(scene.local_motion.L, lever) @ np.abs(dq)
  assert moved <= with_growth[0] + 1e-12
  assert moved > without[0]


def test_float32_levers_not_below_float64(arms):
  """The float32 levers (with their rounding pad) are not below the float64 ones."""
  rng = np.random.default_rng(2)
  for scene in arms:
    for path in _paths(scene, rng, 4):
      fk64 = kinematics.robot_kinematics(scene, jnp.asarray(path[0]))
      fk32 = kinematics.robot_kinematics(scene, jnp.asarray(path[0], jnp.float32))
      l64 = np.asarray(motion.local_levers(scene.local_motion, *fk64))
      l32 = np.asarray(motion.local_levers(scene.local_motion, *fk32), np.float64)
      pad64 = 64 * np.finfo(np.float64).eps * 10
      assert np.all(l32 >= l64 - pad64)
