"""Scene: pair finding (MuJoCo's rules), kinematics, distances, F_O rows (22).

References: MuJoCo C (mj_kinematics, mj_geomDistance, mj_collision with large
margins for the pair rules, mjx.kinematics), central finite differences.
"""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsafe.scene import BUNDLED_SCENES, Scene, load_bundled_scene

RNG_SEED = 1234

# A different arm: 4 joints (slide + hinges with off-centre anchors and tilted
# bodies), mounted on a fixed body, with its own obstacles; no jaxsafe numerics.
OTHER_ARM = """
<mujoco model="other_arm">
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <geom name="post" type="box" size="0.05 0.05 0.4" pos="0.6 0.3 0.4"/>
    <geom name="ball" type="sphere" size="0.08" pos="-0.4 0.5 0.6"/>
    <geom name="bar" type="capsule" size="0.03" fromto="-0.5 -0.6 0.2 0.5 -0.6 0.9"/>
    <body name="mount" pos="0 0 0.1" euler="0 0 0.3">
      <geom name="mount_geom" type="box" size="0.1 0.1 0.05" contype="0" conaffinity="0"/>
      <body name="carriage" pos="0 0 0.1">
        <joint name="lift" type="slide" axis="0 0 1" range="0 0.3"/>
        <geom name="carriage_geom" type="box" size="0.06 0.06 0.04"/>
        <body name="upper" pos="0 0 0.05" quat="0.9659 0 0.2588 0">
          <joint name="shoulder" type="hinge" axis="0 1 0" pos="0 0 0.02" range="-2 2"/>
          <geom name="upper_geom" type="capsule" size="0.04" fromto="0 0 0 0 0 0.4"/>
          <body name="lower" pos="0.02 0 0.4">
            <joint name="elbow" type="hinge" axis="1 0 0" pos="0 0.03 0" range="-2 2"/>
            <geom name="lower_geom" type="capsule" size="0.035" fromto="0 0 0 0.3 0 0.1"/>
            <body name="hand" pos="0.3 0 0.1">
              <joint name="twist" type="hinge" axis="1 0 0" range="-3 3"/>
              <geom name="hand_geom" type="sphere" size="0.05" pos="0.05 0 0"/>
              <geom name="finger" type="box" size="0.04 0.01 0.02" pos="0.1 0.02 0"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _random_q(scene, count, seed, lo=None, hi=None):
  rng = np.random.default_rng(seed)
  m = scene.mj_model
  r = m.jnt_range[scene.joint_ids]
  lo = r[:, 0] if lo is None else lo
  hi = r[:, 1] if hi is None else hi
  return rng.uniform(lo, hi, size=(count, scene.n))


def _mj_distances(scene, q, distmax=50.0):
  """Reference: MuJoCo C mj_kinematics + mj_geomDistance for every pair."""
  m = scene.mj_model
  m.opt.ccd_tolerance = 1e-12
  m.opt.ccd_iterations = 1000
  d = mujoco.MjData(m)
  out = np.zeros((len(q), scene.num_pairs))
  pts = np.zeros((len(q), scene.num_pairs, 6))
  ft = np.zeros(6)
  for i, qi in enumerate(q):
    d.qpos[:] = m.qpos0
    d.qpos[scene.qpos_adr] = qi
    mujoco.mj_kinematics(m, d)
    for p, (a, b) in enumerate(scene.pairs):
      out[i, p] = mujoco.mj_geomDistance(m, d, a, b, distmax, ft)
      pts[i, p] = ft
  return out, pts


@pytest.fixture(scope="module")
def scenes():
  return {name: load_bundled_scene(name) for name in BUNDLED_SCENES}


@pytest.fixture(scope="module")
def other_arm():
  return Scene.from_mjcf(OTHER_ARM)


@pytest.fixture(scope="module")
def dist_fns(scenes, other_arm):
  fns = dict(scenes)
  fns["other"] = other_arm
  return {k: (s, jax.jit(jax.vmap(s.pair_distance_values))) for k, s in fns.items()}


# ------------------------------------------------------------------- loading
def test_bundled_scenes_load_with_limits(scenes):
  for name, s in scenes.items():
    assert s.n == 6, name
    assert s.joint_names[0] == "j1_azimuth"
    lim = s.limits
    np.testing.assert_allclose(lim.v_max, [1.5, 1.5, 1.5, 2, 2, 2])
    np.testing.assert_allclose(lim.a_max, [1, 1, 1, 2, 2, 2])
    np.testing.assert_allclose(lim.envelope, 0.1)
    np.testing.assert_allclose(lim.q_min, s.mj_model.jnt_range[:, 0])
    assert s.clearance == pytest.approx(0.1)
  # the robot is defined once (arm6.xml) and included
  assert scenes["cutterhead"].mj_model.nbody > scenes["empty"].mj_model.nbody
  ch = scenes["cutterhead"]
  names = {ch.pair_names(p)[1] for p in range(ch.num_pairs)}
  assert {"wheel", "cutter_1", "holder_1", "spoke_up", "beam_diag", "side_wall",
          "floor", "pedestal"} <= names


def test_pairs_follow_mujoco_collision_rules():
  """The robot-environment pairs equal the candidate pairs of MuJoCo's rules."""
  xml = """
  <mujoco>
    <worldbody>
      <geom name="g_floor" type="plane" size="0 0 1"/>
      <geom name="g_nomatch" type="sphere" size="0.1" pos="2 0 0" contype="4" conaffinity="4"/>
      <geom name="g_visual" type="box" size="0.1 0.1 0.1" pos="0 2 0" contype="0" conaffinity="0"/>
      <geom name="g_onlyaff" type="box" size="0.1 0.1 0.1" pos="0 -2 0" contype="0" conaffinity="1"/>
      <body name="fixed" pos="1 1 1">
        <geom name="g_fixed" type="capsule" size="0.1 0.2"/>
      </body>
      <body name="excluded_env" pos="-1 1 1">
        <geom name="g_excl" type="sphere" size="0.1"/>
      </body>
      <body name="link1" pos="0 0 0.5">
        <joint name="a" axis="0 0 1"/>
        <geom name="r1" type="capsule" size="0.05" fromto="0 0 0 0.5 0 0"/>
        <geom name="r1_visual" type="sphere" size="0.05" contype="0" conaffinity="0"/>
        <body name="welded_to_link1" pos="0.5 0 0">
          <geom name="r_weld" type="sphere" size="0.06"/>
        </body>
        <body name="link2" pos="0.5 0 0">
          <joint name="b" axis="0 1 0"/>
          <geom name="r2" type="capsule" size="0.04" fromto="0 0 0 0.4 0 0"/>
        </body>
      </body>
    </worldbody>
    <contact>
      <exclude body1="excluded_env" body2="link2"/>
      <pair geom1="r1_visual" geom2="g_visual"/>
    </contact>
  </mujoco>"""
  scene = Scene.from_mjcf(xml)
  m = scene.mj_model
  got = {scene.pair_names(p) for p in range(scene.num_pairs)}
  # reference: MuJoCo's own enumeration of candidate pairs (mjx geom_pairs,
  # the rules of mj_collision without the bounding-volume broadphase)
  from mujoco.mjx._src.collision_driver import geom_pairs
  robot = {"link1", "welded_to_link1", "link2"}
  ref = set()
  for g1, g2, _ in geom_pairs(m):
    b1 = m.body(m.geom_bodyid[g1]).name
    b2 = m.body(m.geom_bodyid[g2]).name
    if (b1 in robot) != (b2 in robot):
      if b2 in robot:
        g1, g2 = g2, g1
      ref.add((m.geom(g1).name, m.geom(g2).name))
  assert got == ref
  # and spelled out: visual/unmatched/excluded skipped, explicit pair kept
  assert ("r1_visual", "g_visual") in got
  assert not any(b == "g_nomatch" for _, b in got)
  assert ("r2", "g_excl") not in got and ("r1", "g_excl") in got
  assert ("r_weld", "g_fixed") in got and ("r_weld", "g_onlyaff") in got
  assert not any(a == "r1_visual" and b != "g_visual" for a, b in got)
  # robot bodies: the subtree of the robot joints, including the welded child
  assert set(scene.body_names()) == robot


def test_joint_subset_and_bad_joints():
  path = os.path.join(os.path.dirname(__file__), "..", "models", "scene_cutterhead.xml")
  s3 = Scene.from_mjcf(path, joints=["j2_shoulder", "j3_elbow", "j5_pitch"])
  assert s3.joint_names == ("j2_shoulder", "j3_elbow", "j5_pitch")
  np.testing.assert_allclose(s3.limits.v_max, [1.5, 1.5, 2.0])  # picked from the 6 values
  assert "link1" not in s3.body_names()  # turret now belongs to the environment
  with pytest.raises(ValueError, match="'nope'"):
    Scene.from_mjcf(path, joints=["nope"])
  with pytest.raises(ValueError, match="does not exist"):
    Scene.from_mjcf("/no/such/file.xml")


def test_ball_joint_moving_robot_bodies_is_refused_unless_held_on_purpose():
  # red-team review 4: the default (every hinge/slide joint) held a wrist ball
  # joint at qpos0 without a word, so a stop was "safe" that the real joint
  # could swing into the post
  xml = """
  <mujoco><compiler autolimits="true"/>
    <custom><numeric name="jaxsafe/v_max" data="1"/><numeric name="jaxsafe/a_max" data="2"/></custom>
    <worldbody>
      <geom name="post" type="sphere" size="0.05" pos="0.3 0 0.2"/>
      <body name="ball_base" pos="0 -1 0"><joint name="env_ball" type="ball"/>
        <geom name="crate" type="box" size="0.1 0.1 0.1"/></body>
      <body name="l1" pos="0 0 0.1"><joint name="j1" axis="0 0 1" range="-1 1"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        <body name="wrist" pos="0.2 0 0"><joint name="wrist_ball" type="ball"/>
          <geom name="tool" type="capsule" fromto="0 0 0.02 0 0 0.12" size="0.02"/></body>
      </body>
    </worldbody>
  </mujoco>"""
  with pytest.raises(ValueError, match=r"\['wrist_ball'\] move robot bodies"):
    Scene.from_mjcf(xml)   # env_ball moves no robot body: not named
  held = Scene.from_mjcf(xml, joints=["j1"])   # chosen: held at qpos0, as documented
  assert held.joint_names == ("j1",)


def test_unsupported_geom_raises_naming_it():
  xml = """
  <mujoco>
    <asset><hfield name="ground" nrow="2" ncol="2" size="1 1 0.1 0.1"/></asset>
    <worldbody>
      <geom name="rock" type="hfield" hfield="ground" pos="1 0 0"/>
      <body name="l1"><joint name="a" axis="0 0 1"/>
        <geom name="arm" type="capsule" size="0.05" fromto="0 0 0 0.5 0 0"/></body>
    </worldbody>
  </mujoco>"""
  with pytest.raises(ValueError, match="rock.*hfield"):
    Scene.from_mjcf(xml)   # (a mesh is its convex hull: tests/test_mesh.py)


def test_missing_limits_raise_on_access(other_arm):
  with pytest.raises(ValueError, match="jaxsafe/v_max"):
    other_arm.limits


# --------------------------------------------------------------- kinematics
@pytest.mark.parametrize("which", ["cutterhead", "other"])
def test_kinematics_match_mujoco_and_mjx(which, scenes, other_arm):
  scene = other_arm if which == "other" else scenes[which]
  m = scene.mj_model
  d = mujoco.MjData(m)
  fk = jax.jit(scene.robot_kinematics)
  mjx_fk = jax.jit(lambda q: (lambda dd: (dd.geom_xpos, dd.geom_xmat))(scene.kinematics(q)))
  for q in _random_q(scene, 5, RNG_SEED):
    d.qpos[scene.qpos_adr] = q
    mujoco.mj_kinematics(m, d)
    gpos, gmat, anchor, axis = fk(jnp.asarray(q))
    g = scene.robot_geoms
    np.testing.assert_allclose(gpos, d.geom_xpos[g], atol=1e-12)
    np.testing.assert_allclose(gmat, d.geom_xmat[g].reshape(-1, 3, 3), atol=1e-12)
    np.testing.assert_allclose(anchor, d.xanchor[scene.joint_ids], atol=1e-12)
    np.testing.assert_allclose(axis, d.xaxis[scene.joint_ids], atol=1e-12)
    xpos, xmat = mjx_fk(jnp.asarray(q))
    np.testing.assert_allclose(xpos[g], d.geom_xpos[g], atol=1e-9)


SITED_ARM = (OTHER_ARM
             .replace('<geom name="floor"', '<site name="world_mark" pos="0.2 0 0.5"/>\n    <geom name="floor"')
             .replace('<geom name="lower_geom"', '<site name="elbow_mark" pos="0.1 0.02 -0.01" euler="0.3 0 1"/>'
                      '\n            <geom name="lower_geom"')
             .replace('<geom name="finger"', '<site name="tip" pos="0.14 0.02 0.01"/>\n              <geom name="finger"'))


def test_site_kinematics_match_mujoco_jacsite(scenes):
  """Scene.site_kinematics against MuJoCo C mj_kinematics + mj_comPos + mj_jacSite:
  a slide and hinges, sites on two bodies, and a scene using 3 of 6 joints (the
  others held at qpos0: their columns are dropped)."""
  sited = Scene.from_mjcf(SITED_ARM)
  planar = load_bundled_scene("plane", joints=("j2_shoulder", "j3_elbow", "j5_pitch"))
  for scene, sites in ((sited, ("elbow_mark", "tip")), (planar, ("tcp",)),
                       (scenes["cutterhead"], ("tcp",))):
    m = scene.mj_model
    d = mujoco.MjData(m)
    dofs = m.jnt_dofadr[scene.joint_ids]
    for name in sites:
      sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
      fn = jax.jit(lambda q: scene.site_kinematics(name, q))
      for q in _random_q(scene, 4, RNG_SEED):
        d.qpos[:] = m.qpos0
        d.qpos[scene.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, None, sid)
        pos, jac = fn(jnp.asarray(q))
        np.testing.assert_allclose(pos, d.site_xpos[sid], atol=1e-12)
        np.testing.assert_allclose(jac, jacp[:, dofs], atol=1e-12)
  with pytest.raises(ValueError, match="world_mark.*not on a body"):
    sited.site_kinematics("world_mark", jnp.zeros(sited.n))
  with pytest.raises(ValueError, match="no site named 'nope'"):
    sited.site_kinematics("nope", jnp.zeros(sited.n))
  with pytest.raises(ValueError, match="q"):
    sited.site_kinematics("tip", jnp.zeros(sited.n + 1))


def test_motion_bound_is_an_upper_bound(other_arm, scenes):
  """Displacement of points of every robot geom <= sum_j L[g, j] |dq_j| (straight line)."""
  rng = np.random.default_rng(RNG_SEED)
  for scene in (other_arm, scenes["cutterhead"]):
    m = scene.mj_model
    d = mujoco.MjData(m)
    L = scene.motion_bound
    # points: geom centre plus points on its bounding sphere
    dirs = rng.normal(size=(40, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for _ in range(30):
      qa, qb = _random_q(scene, 2, rng.integers(1 << 30))
      pts = []
      for q in (qa, qb):
        d.qpos[scene.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        g = scene.robot_geoms
        local = dirs[None] * m.geom_rbound[g][:, None, None]
        pts.append(d.geom_xpos[g][:, None] + np.einsum("gij,gkj->gki",
                                                       d.geom_xmat[g].reshape(-1, 3, 3), local))
      moved = np.linalg.norm(pts[1] - pts[0], axis=-1).max(axis=1)
      bound = L @ np.abs(qb - qa)
      assert np.all(moved <= bound + 1e-12), (moved, bound)


# Each of these compiles several programs per scene; the second arm runs in the slow set.
_SLOW_OTHER = pytest.param("other", marks=pytest.mark.slow)


# ---------------------------------------------------------------- distances
def _grazing_configs(scene, geom_kind, count=1, seed=7, target=2e-3):
  """Configurations where a robot capsule grazes (distance ~ ``target``) an
  environment box edge ("box_edge") or cylinder side ("cyl_side"), found with
  MuJoCo C only: random search then bisection along one joint."""
  m = scene.mj_model
  d = mujoco.MjData(m)
  ft = np.zeros(6)
  want = mujoco.mjtGeom.mjGEOM_BOX if geom_kind == "box_edge" else mujoco.mjtGeom.mjGEOM_CYLINDER
  cand = [p for p, (a, b) in enumerate(scene.pairs)
          if m.geom_type[b] == want and m.geom_type[a] == mujoco.mjtGeom.mjGEOM_CAPSULE
          and m.geom(b).name != "pedestal"]

  def dist(q, p):
    d.qpos[scene.qpos_adr] = q
    mujoco.mj_kinematics(m, d)
    a, b = scene.pairs[p]
    dd = mujoco.mj_geomDistance(m, d, a, b, 10.0, ft)
    return dd, ft[3:].copy(), b

  def feature_ok(point, b):
    local = d.geom_xmat[b].reshape(3, 3).T @ (point - d.geom_xpos[b])
    size = m.geom_size[b]
    if geom_kind == "box_edge":
      return np.sum(np.abs(np.abs(local) - size) < 1e-6) >= 2
    radial = np.hypot(local[0], local[1])
    return abs(radial - size[0]) < 1e-6 and abs(local[2]) < size[1] - 1e-3

  rng = np.random.default_rng(seed)
  found = []
  for q in _random_q(scene, 1500, seed):
    for p in cand:
      dd, pb, b = dist(q, p)
      if 0.0 < dd < 0.15 and feature_ok(pb, b):
        # bisect along joint j toward contact
        for j in rng.permutation(scene.n):
          step = np.zeros(scene.n)
          step[j] = 0.3
          for sgn in (1, -1):
            q_far = q + sgn * step
            if dist(q_far, p)[0] < 0:
              lo, hi = q.copy(), q_far
              for _ in range(60):
                mid = 0.5 * (lo + hi)
                if dist(mid, p)[0] > target:
                  lo = mid
                else:
                  hi = mid
              dd2, pb2, b2 = dist(lo, p)
              if 0 < dd2 < 2 * target and feature_ok(pb2, b2):
                found.append((lo, p))
              break
          if len(found) and found[-1][1] == p:
            break
      if len(found) >= count:
        return found
  return found


# float32 of the cutter-head scene compiles its 28 capsule-cylinder pairs' convex
# solver a second time (minutes on 2 cores): slow set (CI: -m slow).
_DISTANCE_CASES = [pytest.param(name, dtype, tol, id=f"{name}-{jnp.dtype(dtype).name}",
                                marks=[pytest.mark.slow] if (name, dtype) == ("cutterhead",
                                                                             jnp.float32) else [])
                   for dtype, tol in ((jnp.float64, 1e-6), (jnp.float32, 1e-4))
                   for name in ("cutterhead", "plane", "empty", "other")]


@pytest.mark.parametrize("name,dtype,tol", _DISTANCE_CASES)
def test_distances_match_mj_geomDistance(name, dtype, tol, dist_fns):
  scene, fn = dist_fns[name]
  q = _random_q(scene, 6, RNG_SEED)
  ref, _ = _mj_distances(scene, q)
  got = np.asarray(fn(jnp.asarray(q, dtype)))
  err = np.abs(got - ref)
  worst = np.unravel_index(np.argmax(err), err.shape)
  assert err.max() <= tol, (name, scene.pair_names(worst[1]), err.max())
  if dtype == jnp.float32:  # conservative: never larger than the exact distance
    assert np.all(got <= ref + 1e-6), name


@pytest.fixture(scope="module")
def grazing(scenes):
  s = scenes["cutterhead"]
  return {k: _grazing_configs(s, k) for k in ("box_edge", "cyl_side")}


@pytest.mark.slow  # MuJoCo C searches for grazing cutter-head configurations (tens of seconds)
@pytest.mark.parametrize("kind", ["box_edge", "cyl_side"])
def test_grazing_box_edge_and_cylinder_side(kind, grazing, dist_fns):
  scene, fn = dist_fns["cutterhead"]
  cases = grazing[kind]
  assert cases, f"no grazing configuration found for {kind}"
  q = np.stack([c[0] for c in cases])
  ref, _ = _mj_distances(scene, q)
  for dtype, tol in ((jnp.float64, 1e-6), (jnp.float32, 1e-4)):
    got = np.asarray(fn(jnp.asarray(q, dtype)))
    for i, (_, p) in enumerate(cases):
      assert 0 < ref[i, p] < 5e-3
      assert abs(got[i, p] - ref[i, p]) <= tol, (kind, scene.pair_names(p), got[i, p], ref[i, p])


@pytest.mark.parametrize("which", ["plane", _SLOW_OTHER])
def test_distance_gradients_match_fd_and_obstacle_rows(which, scenes, other_arm):
  scene = other_arm if which == "other" else scenes[which]

  def everything(q):   # one program, one compile (the suite's time)
    return (scene.obstacle_rows(q), scene.distances(q),
            jax.jacobian(lambda x: scene.distances(x).body_distance)(q),
            jax.jacobian(scene.pair_distance_values)(q))
  all_fn = jax.jit(everything)
  pair_d = lambda q: all_fn(q)[1].distance
  checked = 0
  for q in _random_q(scene, 8, RNG_SEED):
    q = jnp.asarray(q)
    (rows, dd), res, grad, pair_jac = all_fn(q)
    nb = len(scene.robot_bodies)
    np.testing.assert_allclose(dd[:nb], res.body_distance)
    grad = np.asarray(grad)  # (nbody, n)
    # J_AB = -d distance / dq (the environment is static)
    ok = np.asarray(res.body_distance) > 1e-3
    np.testing.assert_allclose(rows[:nb][ok], -grad[ok], atol=1e-9)
    # self rows (after the body rows): -d distance / dq of each self pair
    self_idx = np.flatnonzero(scene.pair_is_self)
    np.testing.assert_allclose(dd[nb:], res.distance[self_idx])
    sgrad = np.asarray(pair_jac)[self_idx]
    sok = np.asarray(res.distance[self_idx]) > 1e-3
    np.testing.assert_allclose(rows[nb:][sok], -sgrad[sok], atol=1e-9)
    # central finite differences of the closest pair's distance (pair fixed)
    checked += _check_rows_by_fd(scene, pair_d, q, rows, res.body_pair, ok)
  assert checked > 20


def _check_rows_by_fd(scene, pair_fn, q, rows, body_pair, bodies):
  """rows[b] == -d pair_fn(q)[pair] / dq by central differences; returns the count."""
  eps = 1e-6
  q = np.asarray(q)
  rows, body_pair = np.asarray(rows), np.asarray(body_pair)
  # one evaluation per perturbed q (not per body and joint)
  plus = [np.asarray(pair_fn(jnp.asarray(q + eps * e))) for e in np.eye(scene.n)]
  minus = [np.asarray(pair_fn(jnp.asarray(q - eps * e))) for e in np.eye(scene.n)]
  checked = 0
  for b in np.flatnonzero(bodies):
    p = int(body_pair[b])
    for j in range(scene.n):
      fd = (plus[j][p] - minus[j][p]) / (2 * eps)
      assert abs(fd + rows[b, j]) < 1e-5, (scene.pair_names(p), j, fd, rows[b, j])
      checked += 1
  return checked


@pytest.mark.slow  # a second cutter-head program (the screened path)
def test_screened_distances_are_lower_bounds(dist_fns):
  """Cylinder pairs bounded by boxes: d <= exact everywhere, == where exact."""
  scene, fn = dist_fns["cutterhead"]
  q = _random_q(scene, 6, RNG_SEED + 1)
  exact = np.asarray(fn(jnp.asarray(q)))
  scr = jax.jit(jax.vmap(lambda x: scene.screened_distance_values(x, 2)))
  d, is_exact = (np.asarray(a) for a in scr(jnp.asarray(q)))
  assert np.all(d <= exact + 1e-12)
  np.testing.assert_allclose(d[is_exact], exact[is_exact], atol=1e-12)
  assert (~is_exact).any()


def test_clearance_values_match_exact_distances(dist_fns):
  """The ASB hot path: geom_clearance for every pair, no screening needed here.

  Equal to the exact distances where separated; where a pair penetrates,
  negative and never below the exact (deeper) value.
  """
  scene, fn = dist_fns["cutterhead"]
  q = _random_q(scene, 6, RNG_SEED + 1)
  exact = np.asarray(fn(jnp.asarray(q)))
  clr = jax.jit(jax.vmap(lambda x: scene.clearance_values(x, 2)))
  d, evaluated = (np.asarray(a) for a in clr(jnp.asarray(q)))
  assert evaluated.all()  # capsule-cylinder pairs are no longer screened
  sep = exact > 0
  np.testing.assert_allclose(d[sep], exact[sep], atol=1e-9)
  assert np.all(d[sep] <= exact[sep] + 1e-12)
  assert np.all(d[~sep] < 0) and np.all(d[~sep] >= exact[~sep] - 1e-9)


def test_bundled_models_are_found_and_packaged():
  import fnmatch
  import tomllib
  from jaxsafe.scene import BUNDLED_SCENES, models_dir
  d = models_dir()
  for name in ("arm6.xml",) + tuple(f"scene_{s}.xml" for s in BUNDLED_SCENES):
    assert os.path.isfile(os.path.join(d, name)), name
  # Wheels carry models/ as jaxsafe/models: every file there must match the
  # package-data globs, or a non-editable install would lack it.
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  with open(os.path.join(root, "pyproject.toml"), "rb") as f:
    tool = tomllib.load(f)["tool"]["setuptools"]
  assert tool["package-dir"]["jaxsafe.models"] == "models"
  assert "jaxsafe.models" in tool["packages"]
  for dirpath, _, files in os.walk(os.path.join(root, "jaxsafe")):
    if "__init__.py" in files:
      package = os.path.relpath(dirpath, root).replace(os.sep, ".")
      assert package in tool["packages"], f"{package} is missing from pyproject's packages"
  globs = tool["package-data"]["jaxsafe.models"]
  for name in os.listdir(os.path.join(root, "models")):
    assert any(fnmatch.fnmatch(name, g) for g in globs), f"models/{name} is not in package-data"


# ------------------------------------------------- F_O with the envelope (22)
DT = 0.002


@pytest.mark.parametrize("which", ["plane", _SLOW_OTHER])
def test_obstacle_constraints_rows_envelope_and_fd(which, scenes, other_arm):
  """Rows = -d(clearance value)/dq of each body's closest pair; h = (d - e_c) / dt."""
  scene = other_arm if which == "other" else scenes[which]
  e_c = 0.1
  # one program, one compile (the suite's time)
  all_fn = jax.jit(lambda q: (scene.body_clearances(q), scene.obstacle_constraints(q, DT, e_c),
                              scene.clearance_values(q), scene.obstacle_rows(q)))
  clr_fn = lambda q: all_fn(q)[2]
  checked = matched = 0
  for q in _random_q(scene, 8, RNG_SEED + 3):
    q = jnp.asarray(q)
    bc, cons, clr, exact = all_fn(q)
    d_pairs, evaluated = (np.asarray(a) for a in clr)
    assert evaluated.all()
    # d: the closest pair of each body by clearance_values
    for b in range(len(scene.robot_bodies)):
      mine = np.flatnonzero(scene.pair_body == b)
      p = mine[np.argmin(d_pairs[mine])]
      assert int(bc.pair[b]) == p
    # the same kernels in two compiled programs: equal up to XLA's fusion rounding (1-2 ulp seen)
    np.testing.assert_allclose(bc.distance, d_pairs[np.asarray(bc.pair)], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(bc.pair_distance, d_pairs, rtol=1e-14, atol=1e-15)
    # h = (d - e_c) / dt; no box
    nb = len(scene.robot_bodies)
    np.testing.assert_allclose(cons.h[:nb], (np.asarray(bc.distance) - e_c) / DT, rtol=1e-14)
    np.testing.assert_array_equal(cons.G[:nb], bc.jacobian)
    assert cons.G.shape == (nb + scene.num_self_pairs, scene.n)
    # then one row per self pair, with the scene's self clearance
    np.testing.assert_array_equal(cons.G[nb:], bc.self_jacobian)
    np.testing.assert_allclose(cons.h[nb:], (d_pairs[scene.pair_is_self] - scene.self_clearance)
                               / DT, rtol=1e-14)
    assert np.all(np.isneginf(cons.lb)) and np.all(np.isposinf(cons.ub))
    # central finite differences of the closest pair's clearance value (pair fixed)
    ok = np.asarray(bc.distance) > 1e-3
    checked += _check_rows_by_fd(scene, lambda x: clr_fn(x)[0], q, bc.jacobian, bc.pair, ok)
    # where the clearance path is exact (separated pairs) it is obstacle_rows'
    J_exact, d_exact = exact
    for b in np.flatnonzero(ok):
      np.testing.assert_allclose(bc.distance[b], d_exact[b], atol=1e-9)
      np.testing.assert_allclose(bc.jacobian[b], J_exact[b], atol=1e-7)
      matched += 1
  assert checked > 20 and matched > 10


def test_obstacle_constraints_use_the_envelope(scenes):
  """Default e_c = scene.clearance; a command that only keeps d >= 0 violates the rows."""
  scene = scenes["plane"]
  assert scene.clearance == pytest.approx(0.1)
  q = jnp.asarray(_random_q(scene, 1, RNG_SEED + 4)[0])
  # one jitted program (eager dispatch of the whole pipeline takes longer than its compile)
  bc, cons, no_envelope = jax.jit(lambda q, e_c: (
      scene.body_clearances(q), scene.obstacle_constraints(q, DT),
      scene.obstacle_constraints(q, DT, e_c)))(q, 0.0)
  nb = len(scene.robot_bodies)
  np.testing.assert_allclose(no_envelope.h[:nb], np.asarray(bc.distance) / DT, rtol=1e-14)
  np.testing.assert_allclose((no_envelope.h - cons.h)[:nb], scene.clearance / DT, rtol=1e-9)
  np.testing.assert_allclose(no_envelope.h[nb:], cons.h[nb:], rtol=1e-13)  # self rows: self_clearance only
  # the command saturating the envelope-free row of the closest body
  b = int(np.argmin(bc.distance))
  J = np.asarray(bc.jacobian[b])
  x = J * float(no_envelope.h[b]) / (J @ J)
  assert (np.asarray(no_envelope.G) @ x)[b] <= float(no_envelope.h[b]) * (1 + 1e-12)
  assert (np.asarray(cons.G) @ x)[b] > float(cons.h[b])


def test_obstacle_constraints_run_the_kinematics_once(scenes, monkeypatch):
  from jaxsafe.scene import kinematics
  scene = scenes["plane"]
  calls = []
  fk = kinematics.robot_kinematics
  monkeypatch.setattr(kinematics, "robot_kinematics", lambda *a: calls.append(1) or fk(*a))
  q = jnp.zeros(scene.n)
  jax.make_jaxpr(lambda q: scene.obstacle_constraints(q, DT))(q)
  assert len(calls) == 1
  # a new function, so that no earlier test's trace of body_clearances is reused
  jax.make_jaxpr(lambda q: scene.body_clearances(q))(q)
  assert len(calls) == 2


def test_scene_repr_is_short(scenes):
  text = repr(scenes["cutterhead"])
  assert "scene_cutterhead.xml" in text and "j1_azimuth" in text and "pairs=198 (16 self)" in text
  assert len(text) < 400


# ------------------------------------------------ review 4 (inputs): F07, F13, F16
def test_obstacle_rows_refuse_bad_dt_and_envelope_and_fail_closed_when_traced(scenes):
  """F07: dt = 0 gave h = +inf (no constraint), e_c < 0 loosened every row, NaN passed."""
  b = scenes["plane"].body_clearances(jnp.zeros(scenes["plane"].n))
  assert np.isfinite(np.asarray(b.constraints(0.002, 0.1).h)).any()
  for args, words in (((0.0, 0.1), "dt must be a finite number > 0"),
                      ((-1.0, 0.1), "dt must be a finite number > 0"),
                      ((0.002, -0.1), "clearance must be a finite number >= 0"),
                      ((0.002, np.nan), "clearance must be a finite number >= 0"),
                      ((0.002, 0.1, -1.0), "self_clearance must be a finite number >= 0"),
                      ((True, 0.1), "dt must be a real number")):
    with pytest.raises(ValueError, match="BodyClearances.constraints: " + words):
      b.constraints(*args)
  rows = jax.jit(lambda dt, e: b.constraints(dt, e).h)
  assert np.isfinite(np.asarray(rows(0.002, 0.1))).any()
  for dt, e in ((0.0, 0.1), (-1.0, 0.1), (0.002, -0.1), (0.002, np.inf)):
    assert np.isnan(np.asarray(rows(dt, e))).all(), (dt, e)   # the QP: NONFINITE_INPUT


def test_from_mjcf_refuses_unknown_numerics_and_bad_arguments(tmp_path):
  """F13: a typo (jaxsafe/clearence) left e_c = 0 silently; self_collision="no" was truthy."""
  xml = OTHER_ARM.replace("<worldbody>", '<custom><numeric name="jaxsafe/clearence" data="0.1"/>'
                          '</custom><worldbody>', 1)
  with pytest.raises(ValueError, match=r"unknown <numeric name='jaxsafe/clearence'>.*"
                                       r"'jaxsafe/clearance'"):
    Scene.from_mjcf(xml)
  with pytest.raises(ValueError, match="self_collision must be True, False or None, got 'no'"):
    Scene.from_mjcf(OTHER_ARM, self_collision="no")
  with pytest.raises(ValueError, match="is a directory, not an MJCF file"):
    Scene.from_mjcf(str(tmp_path))
  with pytest.raises(ValueError, match="path_or_xml must be a file path .* got int"):
    Scene.from_mjcf(3)
  inverted = OTHER_ARM.replace('range="-2 2"', 'range="2 -2"', 1).replace(
      "<worldbody>", '<custom><numeric name="jaxsafe/v_max" data="1"/>'
      '<numeric name="jaxsafe/a_max" data="1"/></custom><worldbody>', 1)
  with pytest.raises(ValueError, match=r"joints \['shoulder \[2, -2\]'\] have an inverted range"):
    Scene.from_mjcf(inverted).limits
