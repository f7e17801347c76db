"""The directional motion bound of the certified ASB check (``jaxsafe.scene.directional``).

Checked against MuJoCo C (``mj_geomDistance``, ``mj_kinematics``): for random
configurations q0 of random arms (hinges with random axes and anchors, two
joints on one body, a slide) and of the bundled scenes, every environment
pair's distance anywhere in the box of monotone joint motions q0 + s |delta|
stays above ``g - U``; every surface point's motion towards the obstacle
stays below U; and the bound is far tighter than the local one for motions
tangent to the obstacle, which is what it is for.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsafe.scene import Scene, directional, kinematics, load_bundled_scene, motion
from arm_models import random_arm


@pytest.fixture(scope="module")
def scenes():
  """A random arm (every environment geom type) and the plane scene."""
  rng = np.random.default_rng(21)
  return [Scene.from_mjcf(random_arm(rng)), load_bundled_scene("plane")]


def _terms_fn(scene, every_pair=True):
  """jit: q, sign, reach -> (selected, g, U, local bound of those pairs) at q (clearance
  normals); ``every_pair``: all environment pairs selected, not only the closest."""
  from jaxsafe.scene import clearance
  plan = scene.directional
  if every_pair:
    plan = plan._replace(num_selected=plan.num_env)

  def f(q, sign, reach):
    gpos, gmat, anchors, axes = kinematics.robot_kinematics(scene, q)
    res, _ = clearance.pair_values(scene, gpos, gmat, True, None)
    sel, g, c = directional.directional_terms(plan, gpos, gmat, anchors, axes,
                                              res.normal, res.distance, sign)
    lever = motion.local_levers(scene.local_motion, gpos, gmat, anchors, axes)
    rows_geom, _ = motion.local_rows(scene.local_motion, lever, reach)
    U = directional.directional_bound(plan, sel, c, rows_geom, reach)
    local = motion.local_pair_motion(scene.local_motion, lever, reach)
    return sel, g, U, local[sel]
  return jax.jit(f)


def _box_samples(q0, delta, rng, count):
  """Corners, edges and random points of the box between q0 and q0 + delta."""
  n = len(q0)
  corners = rng.integers(0, 2, size=(count // 2, n)).astype(float)
  inner = rng.uniform(size=(count - count // 2, n))
  t = np.concatenate([np.zeros((1, n)), np.ones((1, n)), corners, inner])
  return q0 + t * delta


def test_directional_bound_holds_in_the_motion_box(scenes):
  """sd(q) (MuJoCo C) >= g(q0) - U(|delta|) for q anywhere in the box; g(q0) <= sd(q0)
  and equal to it for separated pairs."""
  _check_bound_in_boxes(scenes, trials=5)


@pytest.mark.slow   # more random arms
def test_directional_bound_holds_on_more_random_arms():
  rng = np.random.default_rng(22)
  _check_bound_in_boxes([Scene.from_mjcf(random_arm(rng)) for _ in range(3)], trials=6)


@pytest.mark.slow   # the cutter head's pair kernels compile for ~10 s and its 182 pairs
def test_directional_bound_holds_on_the_cutter_head():
  _check_bound_in_boxes([load_bundled_scene("cutterhead")], trials=4)


def _check_bound_in_boxes(scenes, trials):
  rng = np.random.default_rng(3)
  ft = np.zeros(6)
  tested = tight = 0
  for scene in scenes:
    m, d = scene.mj_model, mujoco.MjData(scene.mj_model)
    fn = _terms_fn(scene)
    r = m.jnt_range[scene.joint_ids]
    for trial in range(trials):
      q0 = rng.uniform(r[:, 0], r[:, 1])
      scale = rng.choice([0.01, 0.1, 0.5])
      delta = rng.uniform(-1, 1, scene.n) * scale
      delta[rng.uniform(size=scene.n) < 0.2] = 0.0
      sel, g, U, _ = (np.asarray(x) for x in fn(jnp.asarray(q0), jnp.asarray(np.sign(delta)),
                                                  jnp.asarray(np.abs(delta))))
      pairs = scene.pairs[sel]
      d.qpos[scene.qpos_adr] = q0
      mujoco.mj_kinematics(m, d)
      sd0 = np.array([mujoco.mj_geomDistance(m, d, a, b, 50.0, ft) for a, b in pairs])
      assert np.all(g <= sd0 + 1e-9), (scene, np.max(g - sd0))
      sep = (sd0 > 1e-3) & (sd0 < 10.0)
      assert np.allclose(g[sep], sd0[sep], atol=1e-6), (scene, np.max(np.abs(g - sd0)[sep]))
      for q in _box_samples(q0, delta, rng, 16):
        d.qpos[scene.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        sd = np.array([mujoco.mj_geomDistance(m, d, a, b, 50.0, ft) for a, b in pairs])
        ok = sd < 49.0        # within mj_geomDistance's distmax
        assert np.all(sd[ok] >= (g - U)[ok] - 1e-9), (scene, trial, np.min((sd - g + U)[ok]))
        tested += int(ok.sum())
        tight += int(np.sum(ok & (sd - (g - U) < 0.5 * U)))
  assert tested > 150 and tight > 0.02 * tested   # not vacuous: the bound is nearly reached


def _worst_distance(scene, path):
  """Smallest MuJoCo C distance of pair 0 along a path of configurations."""
  m, d = scene.mj_model, mujoco.MjData(scene.mj_model)
  worst = np.inf
  for q in path:
    d.qpos[scene.qpos_adr] = q
    mujoco.mj_kinematics(m, d)
    worst = min(worst, mujoco.mj_geomDistance(m, d, *scene.pairs[0], 5.0, np.zeros(6)))
  return worst


def test_directional_bound_is_tight_for_tangent_motion():
  """A link turning over a box 2 mm below it: the local bound charges the link's
  full speed, the directional one only the second-order drop ``r |dq|^2 / 2``;
  a link swinging up from a floor: first order the capsule radius, not the lever."""
  xml = ('<mujoco><worldbody><geom name="slab" type="box" size="1 1 0.1" pos="0 0 -0.132"/>'
         '<body name="link"><joint name="yaw" axis="0 0 1"/>'
         '<geom name="arm" type="capsule" size="0.03" fromto="0.1 0 0 0.6 0 0"/>'
         '</body></worldbody></mujoco>')
  scene = Scene.from_mjcf(xml)
  fn = _terms_fn(scene)
  for reach in (0.01, 0.1, 0.5):
    _, g, U, local = (np.asarray(x) for x in fn(jnp.zeros(1), jnp.ones(1), jnp.full(1, reach)))
    assert g[0] == pytest.approx(0.002, abs=1e-9)
    lever = 0.63                                  # tip distance from the axis
    assert U[0] <= 0.5 * lever * reach**2 * (1 + 1e-9) + 1e-12
    assert local[0] >= lever * reach * (1 - 1e-9)
    assert _worst_distance(scene, np.linspace(0, reach, 11)[:, None]) >= g[0] - U[0]

  xml2 = ('<mujoco><worldbody><geom name="floor" type="plane" size="0 0 1" pos="0 0 -0.632"/>'
          '<body name="link"><joint name="swing" axis="1 0 0"/>'
          '<geom name="arm" type="capsule" size="0.03" fromto="0 0 -0.1 0 0 -0.6"/>'
          '</body></worldbody></mujoco>')
  scene2 = Scene.from_mjcf(xml2)
  fn2 = _terms_fn(scene2)
  for reach in (0.01, 0.05, 0.2):
    _, g2, U2, local2 = (np.asarray(x) for x in fn2(jnp.zeros(1), jnp.ones(1),
                                                      jnp.full(1, reach)))
    assert g2[0] == pytest.approx(0.002, abs=1e-9)
    # side points of the capsule first move down at its radius per radian
    assert U2[0] <= (0.03 * reach + 0.5 * 0.63 * reach**2) * (1 + 1e-9) + 1e-12
    assert U2[0] < 0.5 * local2[0]
    assert _worst_distance(scene2, np.linspace(0, reach, 11)[:, None]) >= g2[0] - U2[0]


@pytest.mark.slow   # two more compiles of every pair kernel (~25 s)
def test_float32_directional_bound_is_conservative(scenes):
  """float32 g - U never above float64's for the same directions (rounding pads;
  the directions themselves may differ between dtypes, any one is valid)."""
  from jaxsafe.scene import clearance
  rng = np.random.default_rng(5)
  for scene in scenes:
    plan = scene.directional._replace(num_selected=scene.directional.num_env)
    normals = jax.jit(lambda q, s=scene: clearance.pair_values(
        s, *kinematics.robot_kinematics(s, q)[:2], True, None)[0].normal)

    def lower(q, normal, sign, reach, s=scene, plan=plan):
      gpos, gmat, anchors, axes = kinematics.robot_kinematics(s, q)
      dist = jnp.zeros(s.num_pairs, q.dtype)    # every pair selected, in order
      sel, g, c = directional.directional_terms(plan, gpos, gmat, anchors, axes, normal, dist,
                                                sign)
      lever = motion.local_levers(s.local_motion, gpos, gmat, anchors, axes)
      rows_geom, _ = motion.local_rows(s.local_motion, lever, reach)
      return g - directional.directional_bound(plan, sel, c, rows_geom, reach)
    lower = jax.jit(lower)
    r = scene.mj_model.jnt_range[scene.joint_ids]
    for _ in range(8):
      q0 = rng.uniform(r[:, 0], r[:, 1])
      delta = rng.uniform(-0.2, 0.2, scene.n)
      n = np.asarray(normals(jnp.asarray(q0)))
      args = (q0, n, np.sign(delta), np.abs(delta))
      lo64 = np.asarray(lower(*(jnp.asarray(a) for a in args)))
      lo32 = np.asarray(lower(*(jnp.asarray(a, jnp.float32) for a in args)), np.float64)
      fin = np.isfinite(lo64)
      assert fin.sum() > 0.5 * fin.size
      assert np.all(lo32[fin] <= lo64[fin] + 1e-12), np.max((lo32 - lo64)[fin])
