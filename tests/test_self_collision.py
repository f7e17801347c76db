"""Self-collision: robot-robot pairs by MuJoCo's rules, their relative motion
bound, F_O rows, and ASB verdicts against MuJoCo C (mj_collision, mj_geomDistance)."""

import functools
import importlib.util
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsafe import asb
from jaxsafe.asb import Reason
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene, load_bundled_scene

_HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location("asb_reference", os.path.join(_HERE, "test_asb.py"))
asb_reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(asb_reference)  # the MuJoCo-C reference loop of test_asb.py


# The issue's 3-link planar arm: link 3 folds back over link 1. With link 3
# ending at (0.375, -0.139) in its frame, links 1 and 3 overlap at rest
# (mj_collision: -0.039 m); ``link3_end`` moves it to test clear arms.
def _planar_arm(link3_end="0.375 -0.139", extra=""):
  return f"""
  <mujoco model="planar3">
    <worldbody>
      <body name="link1">
        <joint name="j1" axis="0 0 1" range="-3 3"/>
        <geom name="link1" type="capsule" size="0.05" fromto="0 0 0 0.5 0 0"/>
        <body name="link2" pos="0.5 0 0">
          <joint name="j2" axis="0 0 1" range="-3 3"/>
          <geom name="link2" type="capsule" size="0.05" fromto="0 0 0 -0.4 0.2 0"/>
          <body name="link3" pos="-0.4 0.2 0">
            <joint name="j3" axis="0 0 1" range="-3 3"/>
            <geom name="link3" type="capsule" size="0.05" fromto="0 0 0 {link3_end} 0"/>
          </body>
        </body>
      </body>
    </worldbody>
    {extra}
  </mujoco>"""


# link 3 at -0.2 rad: clear of link 1 at rest (about 1.3 cm)
CLEAR_END = f"{0.4 * np.cos(-0.2)} {0.4 * np.sin(-0.2)}"


def _limits(scene, dtype=jnp.float64):
  n = scene.n
  return JointLimits.create(q_min=[-3.0] * n, q_max=[3.0] * n, v_max=[1.0] * n,
                            a_max=[0.5] * n, names=scene.joint_names, dtype=dtype)


@pytest.fixture(scope="module")
def overlapping():
  scene = Scene.from_mjcf(_planar_arm())
  return scene, jax.jit(functools.partial(asb.asb_check, scene))


@pytest.fixture(scope="module")
def clear_arm():
  scene = Scene.from_mjcf(_planar_arm(CLEAR_END))
  lim = _limits(scene)
  cert = jax.jit(functools.partial(asb.asb_check, scene, budget=64))
  samp = jax.jit(functools.partial(asb.asb_check, scene, mode="sampled",
                                   num_steps=asb.stop_horizon_steps(lim, 0.02)))
  return scene, lim, cert, samp


def _mj_self_contacts(m, d):
  return {tuple(sorted((int(c.geom1), int(c.geom2)))): float(c.dist) for c in d.contact[:d.ncon]}


# ---------------------------------------------------------------- pair rules
def test_issue_arm_overlap_is_a_self_pair_with_mujocos_distance(overlapping):
  scene, _ = overlapping
  m = scene.mj_model
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  contacts = _mj_self_contacts(m, d)
  assert contacts.keys() == {(0, 2)} and contacts[(0, 2)] == pytest.approx(-0.039, abs=1e-6)
  # links 1-2 and 2-3 touch at their joints: MuJoCo's parent filter skips them
  np.testing.assert_array_equal(scene.pairs, [[0, 2]])
  assert scene.pair_is_self.tolist() == [True]
  assert scene.pair_names(0) == ("link1", "link3")
  dist = scene.distances(jnp.zeros(3))
  assert float(dist.distance[0]) == pytest.approx(-0.039, abs=1e-9)


def test_pair_rules_follow_mujoco():
  # filterparent disabled: adjacent links pair too; <exclude> removes a pair;
  # explicit <pair> is kept even with no matching bits
  off = Scene.from_mjcf(_planar_arm(extra='<option><flag filterparent="disable"/></option>'))
  assert {tuple(p) for p in off.pairs} == {(0, 1), (1, 2), (0, 2)}
  ex = Scene.from_mjcf(_planar_arm(extra=(
      '<option><flag filterparent="disable"/></option>'
      '<contact><exclude body1="link1" body2="link2"/></contact>')), self_collision=True)
  assert {tuple(p) for p in ex.pairs} == {(1, 2), (0, 2)}
  bits = _planar_arm().replace('type="capsule"', 'type="capsule" contype="0" conaffinity="0"')
  with pytest.raises(ValueError, match="no collision pair"):
    Scene.from_mjcf(bits)
  explicit = Scene.from_mjcf(bits.replace("</worldbody>", "</worldbody><contact>"
                                          '<pair geom1="link3" geom2="link1"/></contact>'))
  np.testing.assert_array_equal(explicit.pairs, [[0, 2]])
  # the switch: argument, or the MJCF numeric
  assert Scene.from_mjcf(_planar_arm(CLEAR_END) + "", self_collision=True).num_self_pairs == 1
  numeric = '<custom><numeric name="jaxsafe/self_collision" data="0"/></custom>'
  with pytest.raises(ValueError, match="no collision pair"):
    Scene.from_mjcf(_planar_arm(extra=numeric))
  with pytest.raises(ValueError, match="no collision pair"):
    Scene.from_mjcf(_planar_arm(), self_collision=False)


def test_self_pairs_cover_mujoco_contacts_of_the_bundled_arm():
  """Every robot-robot contact MuJoCo C reports at random configurations inside
  the limits is a pair of the scene (and the arm does fold onto itself)."""
  scene = load_bundled_scene("cutterhead")
  m = scene.mj_model
  d = mujoco.MjData(m)
  lim = scene.limits
  rng = np.random.default_rng(0)
  body = m.geom_bodyid
  robot = set(int(g) for g in scene.robot_geoms)
  pairs = {tuple(sorted(p)) for p in scene.pairs[scene.pair_is_self]}
  seen = set()
  for q in rng.uniform(np.asarray(lim.q_min), np.asarray(lim.q_max), size=(1500, scene.n)):
    d.qpos[scene.qpos_adr] = q
    mujoco.mj_forward(m, d)
    for key in _mj_self_contacts(m, d):
      if key[0] in robot and key[1] in robot and body[key[0]] != body[key[1]]:
        assert key in pairs, [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in key]
        seen.add(key)
  assert seen, "the bundled arm never touches itself"


# ------------------------------------------------------------- motion bound
def _random_arm(rng, links=4):
  """A random serial arm in 3D: random hinge axes and link offsets."""
  body = ""
  for i in range(links):
    axis = rng.normal(size=3)
    pos = rng.uniform(-0.3, 0.3, size=3) if i else np.zeros(3)
    tip = rng.uniform(-0.4, 0.4, size=3)
    jpos = rng.uniform(-0.05, 0.05, size=3)
    body += (f'<body name="b{i}" pos="{pos[0]} {pos[1]} {pos[2]}">'
             f'<joint name="j{i}" axis="{axis[0]} {axis[1]} {axis[2]}" '
             f'pos="{jpos[0]} {jpos[1]} {jpos[2]}" range="-3 3"/>'
             f'<geom name="g{i}" type="capsule" size="0.03" fromto="0 0 0 {tip[0]} {tip[1]} {tip[2]}"/>')
  body += "</body>" * links
  return (f'<mujoco><option><flag filterparent="disable"/></option>'
          f'<worldbody>{body}</worldbody></mujoco>')


def test_pair_motion_bound_against_brute_force_relative_motion():
  """|d(q1) - d(q0)| <= sum_j Lp[p, j] |dq_j| along straight joint paths, for
  every self pair of random arms (MuJoCo C distances at dense points of the path),
  and the joints common to both bodies get 0."""
  rng = np.random.default_rng(3)
  ft = np.zeros(6)
  for _ in range(3):
    scene = Scene.from_mjcf(_random_arm(rng))
    m = scene.mj_model
    d = mujoco.MjData(m)
    Lp = scene.pair_motion_bound
    ga, gb = scene.pairs[:, 0], scene.pairs[:, 1]
    assert scene.pair_is_self.all() and len(scene.pairs) == 6
    for p, (a, b) in enumerate(scene.pairs):
      common = scene.geom_joint_ancestor[scene.pair_robot_geom[p]] & \
          scene.geom_joint_ancestor[scene.pair_robot_geom_b[p]]
      assert np.all(Lp[p][common] == 0)
    worst = 0.0
    for _ in range(40):
      q0 = rng.uniform(-3, 3, size=scene.n)
      q1 = q0 + rng.uniform(-1, 1, size=scene.n) * rng.uniform(0.01, 1.0)
      path = q0 + np.linspace(0, 1, 9)[:, None] * (q1 - q0)
      dist = []
      for q in path:
        d.qpos[scene.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        dist.append([mujoco.mj_geomDistance(m, d, a, b, 10.0, ft) for a, b in zip(ga, gb)])
      dist = np.array(dist)
      for k in range(len(path)):  # every sub-path from the start
        bound = Lp @ np.abs(path[k] - q0)
        change = np.abs(dist[k] - dist[0])
        assert np.all(change <= bound + 1e-9), (change, bound)
        worst = max(worst, float(np.max(change / np.maximum(bound, 1e-12))))
    assert worst > 0.05  # the check is not vacuous


# -------------------------------------------------------------- F_O rows
def test_self_rows_are_the_relative_line_jacobian(overlapping):
  """Self-pair row = -d distance / d q (finite differences), after the body rows."""
  scene, _ = overlapping
  q = jnp.asarray([0.1, -0.2, 0.15])
  J, d = scene.obstacle_rows(q)
  assert J.shape == (len(scene.robot_bodies) + 1, 3)
  eps = 1e-6
  fd = [(scene.pair_distance_values(q.at[j].add(eps))[0]
         - scene.pair_distance_values(q.at[j].add(-eps))[0]) / (2 * eps) for j in range(3)]
  np.testing.assert_allclose(J[-1], -np.array(fd), atol=1e-6)
  assert float(d[-1]) == pytest.approx(float(scene.pair_distance_values(q)[0]))
  cons = scene.obstacle_constraints(q, 0.01, 0.0)
  np.testing.assert_allclose(cons.G[-1], J[-1], atol=1e-12)


# ---------------------------------------------------------------- verdicts
def test_issue_arm_at_rest_is_an_initial_self_collision(overlapping):
  scene, check = overlapping
  lim = _limits(scene)
  r = check(lim, jnp.zeros((1, 3)), jnp.zeros((1, 3)), 0.01, 1.0, 0.0)
  assert not bool(r.safe[0]) and int(r.reason[0]) == Reason.INITIAL_COLLISION
  assert int(r.violation_pair[0]) == 0
  text = asb.describe_result(scene, r, 0)
  assert "'link1'" in text and "'link3'" in text and "initial_collision" in text


def _dense_distances(scene, lim, q, qdot, dt, sub=20):
  """(times, (T, P) MuJoCo-C distances) at ``sub`` points per control step."""
  m = scene.mj_model
  d = mujoco.MjData(m)
  traj = asb_reference._np_stop(lim, q, qdot, dt)
  times, out = [], []
  for k in range(len(traj) - 1):
    for s in range(sub):
      qk = traj[k] + (s / sub) * (traj[k + 1] - traj[k])
      d.qpos[scene.qpos_adr] = qk
      mujoco.mj_kinematics(m, d)
      times.append((k + s / sub) * dt)
      out.append([mujoco.mj_geomDistance(m, d, a, b, 10.0, None) for a, b in scene.pairs])
  return np.array(times), np.array(out).reshape(len(times), -1)


def test_fold_into_itself_is_not_safe_and_moving_apart_is(clear_arm):
  scene, lim, cert, samp = clear_arm
  dt = 0.02
  q = np.zeros((2, 3))
  qdot = np.array([[0.5, 0.3, -1.0],     # j3 folds link 3 onto link 1
                   [0.5, -0.3, 1.0]])    # and away from it
  r = cert(lim, jnp.asarray(q), jnp.asarray(qdot), dt, 1.0, 0.0)
  assert int(r.reason[0]) == Reason.COLLISION and int(r.violation_pair[0]) == 0
  times, dist = _dense_distances(scene, lim, q[0], qdot[0], dt)
  t_mj = times[np.argmax(dist[:, 0] < 0)]
  assert dist[:, 0].min() < 0
  assert float(r.certified_until[0]) <= t_mj + 1e-9 <= float(r.violation_time[0]) + dt / 20
  assert bool(r.safe[1]), asb.describe_result(scene, r, 1)
  _, dist = _dense_distances(scene, lim, q[1], qdot[1], dt)
  assert dist.min() > 0


def test_no_false_safe_on_random_states_against_mujoco_c(clear_arm):
  """A few hundred random starts (clear by MuJoCo C): sampled == the C loop at
  every control step, and certified is never safe where the dense C loop is not."""
  scene, lim, cert, samp = clear_arm
  dt = 0.02
  q, qdot = asb_reference._candidates(scene, lim, 200, seed=11)  # clear by MuJoCo C
  ref = asb_reference._mj_reference(scene, lim, q, qdot, dt, 0.0)
  ref_safe = np.array([v[0] for v in ref])
  assert 0.1 < ref_safe.mean() < 0.95, ref_safe.mean()
  rs = samp(lim, jnp.asarray(q), jnp.asarray(qdot), dt, 1.0, 0.0)
  rc = cert(lim, jnp.asarray(q), jnp.asarray(qdot), dt, 1.0, 0.0)
  np.testing.assert_array_equal(np.asarray(rs.safe), ref_safe)
  for i in np.flatnonzero(np.asarray(rc.safe)):  # dense check of every certified stop
    _, dist = _dense_distances(scene, lim, q[i], qdot[i], dt, sub=8)
    assert dist.min() >= 0, (i, dist.min())
  assert not np.any(np.asarray(rc.safe) & ~ref_safe)
  assert np.mean(np.asarray(rc.reason) == Reason.UNDECIDED) < 0.05


def test_plane_pair_bound_against_mujoco_c():
  """Plane pairs: the azimuth joint (axis along the plane normal) gets 0, and the
  tightened rows still bound MuJoCo C's distance change along straight paths."""
  scene = load_bundled_scene("plane")
  m = scene.mj_model
  d = mujoco.MjData(m)
  plane = np.flatnonzero(m.geom_type[scene.pairs[:, 1]] == mujoco.mjtGeom.mjGEOM_PLANE)
  assert plane.size and np.all(scene.pair_motion_bound[plane, 0] == 0)
  lim = scene.limits
  rng = np.random.default_rng(4)
  ft = np.zeros(6)
  for _ in range(60):
    q0 = rng.uniform(np.asarray(lim.q_min), np.asarray(lim.q_max))
    q1 = np.clip(q0 + rng.uniform(-0.5, 0.5, size=scene.n), np.asarray(lim.q_min),
                 np.asarray(lim.q_max))
    dist = []
    for q in (q0, q1):
      d.qpos[scene.qpos_adr] = q
      mujoco.mj_kinematics(m, d)
      dist.append([mujoco.mj_geomDistance(m, d, scene.pairs[p, 0], scene.pairs[p, 1], 10.0, ft)
                   for p in plane])
    bound = scene.pair_motion_bound[plane] @ np.abs(q1 - q0)
    assert np.all(np.abs(np.subtract(*dist)) <= bound + 1e-9)


def test_self_pairs_equal_mujocos_candidate_pairs():
  """Self pairs == MuJoCo's own candidate pairs between robot geoms (mjx
  geom_pairs: mj_collision's rules without the bounding-volume broadphase)."""
  from mujoco.mjx._src.collision_driver import geom_pairs
  rng = np.random.default_rng(5)
  for scene in (load_bundled_scene("cutterhead"), Scene.from_mjcf(_random_arm(rng)),
                Scene.from_mjcf(_planar_arm())):
    m = scene.mj_model
    robot = set(int(g) for g in np.flatnonzero(
        np.isin(m.geom_bodyid, np.flatnonzero(scene_moving_bodies(scene)))))
    ref = {tuple(sorted((int(a), int(b)))) for a, b, _ in geom_pairs(m)
           if int(a) in robot and int(b) in robot}
    assert {tuple(p) for p in scene.pairs[scene.pair_is_self]} == ref


def scene_moving_bodies(scene):
  from jaxsafe.scene.pairs import joint_moves_body
  return joint_moves_body(scene.mj_model, scene.joint_ids).any(axis=1)


# A post 6 cm beside link 1 (environment pair, clearance e_c = 0.05 m) while link 3
# sits 1.3 cm from link 1 (self pair, clearance 0): the self pair is the closer one,
# the post the one that violates its envelope. The pair reported must be the
# violating one (smallest margin d - clearance), not the closest. One scene and its
# three compiled checks serve the tests below.
POST_CLEARANCE, POST_DT = 0.05, 0.02


@pytest.fixture(scope="module")
def arm_beside_post():
  post = """<worldbody><body name="post" pos="0.25 -0.16 0">
    <geom name="post" type="sphere" size="0.05"/></body></worldbody>"""
  scene = Scene.from_mjcf(_planar_arm(CLEAR_END, extra=post))
  lim = _limits(scene)
  checks = dict(
      certified=jax.jit(functools.partial(asb.asb_check, scene)),
      sampled=jax.jit(functools.partial(asb.asb_check, scene, mode="sampled",
                                        num_steps=asb.stop_horizon_steps(lim, POST_DT))),
      tiny=jax.jit(functools.partial(asb.asb_check, scene, budget=1)))
  return scene, lim, checks


def _mj_pair_distances(scene, q):
  m, d = scene.mj_model, mujoco.MjData(scene.mj_model)
  d.qpos[scene.qpos_adr] = q
  mujoco.mj_kinematics(m, d)
  return np.array([mujoco.mj_geomDistance(m, d, a, b, 10.0, None) for a, b in scene.pairs])


@pytest.mark.parametrize("mode", ["certified", "sampled"])
def test_reported_pair_is_the_one_past_its_own_clearance(arm_beside_post, mode):
  scene, lim, checks = arm_beside_post
  clearance, dt = POST_CLEARANCE, POST_DT
  names = lambda p: set(scene.pair_names(int(p)))
  # link 1 turned 0.12 rad onto the post (inside e_c, not touching); then at rest
  # turning onto it: a collision during the stop
  q = np.array([[-0.12, 0.0, 0.0], [0.0, 0.0, 0.0]])
  qdot = np.array([[0.0, 0.0, 0.0], [-0.5, 0.0, 0.0]])
  mj = _mj_pair_distances(scene, q[0])
  self_pair = int(np.flatnonzero(scene.pair_is_self)[np.argmin(mj[scene.pair_is_self])])
  post_pair = int(np.argmin(np.where(scene.pair_is_self, np.inf, mj)))
  assert names(post_pair) == {"post", "link1"}
  assert 0 < mj[self_pair] < mj[post_pair] < clearance  # the closest pair is not the violating one
  r = checks[mode](lim, jnp.asarray(q), jnp.asarray(qdot), dt, 1.0, clearance)
  assert int(r.reason[0]) == Reason.INITIAL_COLLISION
  assert int(r.violation_pair[0]) == post_pair, asb.describe_result(scene, r, 0)
  assert int(r.reason[1]) == Reason.COLLISION, asb.describe_result(scene, r, 1)
  assert names(r.violation_pair[1]) == {"post", "link1"}, asb.describe_result(scene, r, 1)
  times, dist = _dense_distances(scene, lim, q[1], qdot[1], dt)
  k = np.searchsorted(times, float(r.violation_time[1]) - 1e-12)
  assert dist[k, post_pair] < clearance and dist[:, self_pair].min() > 0  # MuJoCo C agrees
  if mode == "certified":
    # one evaluation, nothing certified yet: the walk waits on the smallest margin
    r = checks["tiny"](lim, jnp.asarray(q[1:]), jnp.asarray(qdot[1:]), dt, 1.0, clearance)
    assert int(r.reason[0]) == Reason.UNDECIDED
    assert names(r.undecided_pair[0]) == {"post", "link1"}, asb.describe_result(scene, r, 0)


def test_min_margin_is_each_pairs_own_margin_against_mujoco_c(arm_beside_post):
  """min_margin = min over the evaluated times of d_p - c_p (e_c for the post, 0 for the
  self pair): in sampled mode exactly the brute force over the samples (MuJoCo C),
  in certified mode never below the dense minimum and >= 0 for every safe stop,
  while min_distance (the self pair, 1.3 cm) sits below e_c for the safe ones."""
  scene, lim, checks = arm_beside_post
  clearance, dt = POST_CLEARANCE, POST_DT
  rng = np.random.default_rng(3)
  qdot = np.concatenate([rng.uniform(-0.8, 0.8, size=(12, 3)), [[-0.8, 0.0, 0.0]]])
  q = np.zeros_like(qdot)
  c = np.where(scene.pair_is_self, scene.self_clearance, clearance)
  rs = checks["sampled"](lim, jnp.asarray(q), jnp.asarray(qdot), dt, 1.0, clearance)
  rc = checks["certified"](lim, jnp.asarray(q), jnp.asarray(qdot), dt, 1.0, clearance)
  assert np.asarray(rc.safe).any() and not np.asarray(rc.safe).all()
  for i in range(len(q)):
    traj = asb_reference._np_stop(lim, q[i], qdot[i], dt)   # every sample, the rest included
    samples = np.array([_mj_pair_distances(scene, qk) for qk in traj])
    _, dense = _dense_distances(scene, lim, q[i], qdot[i], dt, sub=16)
    dense = np.vstack([dense, samples[-1:]])
    margins = samples - c
    assert float(rs.min_margin[i]) == pytest.approx(margins.min(), abs=1e-9)
    assert margins.min(axis=0)[int(rs.min_margin_pair[i])] == pytest.approx(margins.min(), abs=1e-9)
    assert float(rc.min_margin[i]) >= (dense - c).min() - 1e-9
    if bool(rc.safe[i]):
      assert float(rc.min_margin[i]) >= 0
      assert float(rc.min_distance[i]) < clearance   # the self pair: not a violation


# ------------------------------------------------ found by an adversarial review
def _self_clearance_arm(e_s):
  return Scene.from_mjcf(_planar_arm(CLEAR_END, extra=(
      f'<custom><numeric name="jaxsafe/self_clearance" data="{e_s}"/></custom>')))


def test_arm_map_refuses_a_checkpoint_of_another_self_clearance(tmp_path):
  """The self clearance decides cells (violating_self_collision vs certified): a map
  of the same arm with another e_s must not resume from the checkpoint (it did,
  and reported cells 5 cm from each other as certified under e_s = 8 cm)."""
  from jaxsafe.sweep import CheckpointMismatch
  from jaxsafe.sweep.arm import scene_digest, slice_axes, sweep_arm
  from jaxsafe.sweep.arm.slices import joint_phase_slice
  a, b = _self_clearance_arm(0.0), _self_clearance_arm(0.08)
  assert scene_digest(a) != scene_digest(b)
  limits = _limits(a)
  sl = joint_phase_slice(np.array([0.0, 2.4, 2.0]), 2)
  axes = slice_axes(sl, limits, (4, 4))
  ckpt = tmp_path / "map.npz"
  common = dict(limits=limits, dt=0.02, devices=1, budget=8)
  sweep_arm(a, sl, axes, checkpoint=ckpt, **common)
  with pytest.raises(CheckpointMismatch, match="scene.model_sha256"):
    sweep_arm(b, sl, axes, checkpoint=ckpt, **common)


def test_controller_runs_on_a_robot_checked_only_against_itself():
  """No environment pair at all (the planar arm has only its self pair): the step
  ran into an empty reduction; now its F_O rows are the self pairs' and
  min_distance (environment only) is +inf. closed_loop keeps the controller's
  dtype (float32 limits, float64 start state)."""
  from jaxsafe.controller import ControllerConfig, closed_loop, make_controller
  scene = _self_clearance_arm(0.0)
  assert len(scene.robot_bodies) == 0 and scene.num_self_pairs == 1
  for dtype in (jnp.float64, jnp.float32):
    ctrl = make_controller(scene, _limits(scene, dtype),
                           ControllerConfig(mode="alg1", task="joint", dt=0.02))
    q0 = np.zeros(scene.n)
    trace = closed_loop(ctrl, q0, np.zeros(scene.n),
                        lambda k, q, qdot, p: jnp.full(3, 0.8, q.dtype), 5)
    assert trace.q.dtype == dtype
    assert np.all(np.isinf(np.asarray(trace.info.min_distance)))
    assert np.all(np.isfinite(np.asarray(trace.q)))
    values = np.asarray(jax.vmap(scene.pair_distance_values)(trace.q.astype(jnp.float64)))
    assert values.min() >= 0.0
