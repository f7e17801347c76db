"""Torques along the maximum-deceleration stop (32): limits from the model, MJX and
interval torques against MuJoCo C (``mj_inverse``), the torque check against a dense
C evaluation of each stop, and the heavy-payload arm where a constant a_max is not
executable."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsafe.asb import AsbResult, Reason, asb_check, describe_result
from jaxsafe.asb import torque as T
from jaxsafe.dynamics import interval as iv
from jaxsafe.dynamics import rne
from jaxsafe.dynamics.limits import TorqueLimits
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene, models_dir

DT = 0.01

# The bundled arm with a 40 kg payload at the tool and force-limited actuators: the
# shoulder's and elbow's ranges hold the arm at rest everywhere, but not the declared
# a_max braking from every state (gear 100 x 22 = 2200 N m; elbow by actuatorfrcrange).
_ACTUATORS = """
  <actuator>
    <motor joint="j1_azimuth" gear="1" ctrlrange="-800 800"/>
    <motor joint="j2_shoulder" gear="100" forcerange="-22 22"/>
    <general joint="j3_elbow" forcerange="-5000 5000"/>
    <motor joint="j4_roll" forcerange="-300 300"/>
    <motor joint="j5_pitch" forcerange="-400 400"/>
    <motor joint="j6_tool" forcerange="-50 50"/>
  </actuator>
</mujoco>"""


def payload_arm_xml(mass=40.0, gravity=True):
  xml = open(f"{models_dir()}/arm6.xml").read()
  xml = xml.replace(
      '<site name="tcp" pos="0 0 0.34"/>',
      '<site name="tcp" pos="0 0 0.34"/><body name="payload" pos="0 0 0.34">'
      f'<geom name="payload" type="sphere" size="0.05" mass="{mass}" contype="0" '
      'conaffinity="0"/></body>')
  xml = xml.replace('<joint name="j3_elbow" axis="0 1 0" range="-2.5 2.5"/>',
                    '<joint name="j3_elbow" axis="0 1 0" range="-2.5 2.5" '
                    'actuatorfrcrange="-1000 1000"/>')
  if not gravity:
    xml = xml.replace('<option timestep="0.002"/>', '<option timestep="0.002" gravity="0 0 0"/>')
  return xml.replace("</mujoco>", _ACTUATORS)


# A slide (vertical, against gravity) carrying a hinge arm; a second hinge "wrist"
# with a nonzero ref is held out of the robot set (at qpos0, at rest).
SLIDE_XML = """
<mujoco>
  <compiler angle="radian"/>
  <option gravity="0 0 {g}"/>
  <custom><numeric name="jaxsafe/v_max" data="0.5 1.5"/><numeric name="jaxsafe/a_max" data="1 2"/>
          <numeric name="jaxsafe/tau_max" data="{tau}"/></custom>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" pos="0 0 -1"/>
    <body name="carriage">
      <joint name="lift" type="slide" axis="0 0 1" range="-0.5 0.5" damping="3" armature="0.2"/>
      <geom type="box" size="0.1 0.1 0.1" mass="20"/>
      <body name="arm" pos="0.1 0 0.05" euler="0.2 0 0">
        <joint name="swing" axis="0 1 0" pos="0.02 0 0" range="-2 2" stiffness="5" springref="0.3"/>
        <geom type="capsule" fromto="0 0 0 0.6 0 0.1" size="0.04" mass="6"/>
        <body name="hand" pos="0.6 0 0.1">
          <joint name="wrist" axis="0 0 1" ref="0.4" range="-1 1"/>
          <geom type="box" size="0.05 0.05 0.05" pos="0.1 0 0" mass="3"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def slide_scene(g=-9.81, tau="400 150"):
  return Scene.from_mjcf(SLIDE_XML.format(g=g, tau=tau), joints=["lift", "swing"])


@pytest.fixture(scope="module")
def payload():
  return Scene.from_mjcf(payload_arm_xml())


@pytest.fixture(scope="module")
def slide():
  return slide_scene()


# ------------------------------------------------------------ reference (numpy, C)
def reference_stop(limits, q0, v0, dt, alpha=1.0):
  """Samples of (32) step by step (independent of jaxsafe's closed form): q (K+1, n), v."""
  a_up = -np.asarray(limits.a_min) * alpha   # braking when moving up
  a_dn = np.asarray(limits.a_max) * alpha
  qs, vs = [np.array(q0, float)], [np.array(v0, float)]
  while np.any(vs[-1] != 0):
    v = vs[-1]
    nxt = np.where(v >= a_up * dt, v - a_up * dt, np.where(v <= -a_dn * dt, v + a_dn * dt, 0.0))
    qs.append(qs[-1] + dt * nxt)
    vs.append(nxt)
  return np.array(qs), np.array(vs)


def c_torque(m, d, adr, dof, q, v, a):
  d.qpos[:] = m.qpos0
  d.qvel[:] = 0
  d.qacc[:] = 0
  d.qpos[adr], d.qvel[dof], d.qacc[dof] = q, v, a
  mujoco.mj_inverse(m, d)
  return d.qfrc_inverse[dof].copy()


def dense_reference(scene, limits, q0, v0, dt, num_steps, points=6):
  """Per period k = 0..num_steps: (lo, hi) of the torques of the executed stop
  (constant acceleration over the period; positions on the samples' linear
  interpolation, on a ramp from (q_k, qdot_k), and on the one continuous ramp
  from (q_0, qdot_0), which runs ahead of the samples), by MuJoCo C at ``points`` times."""
  m = rne.constraint_free_model(scene.mj_model)
  d = mujoco.MjData(m)
  adr, dof = scene.qpos_adr, m.jnt_dofadr[scene.joint_ids]
  qs, vs = reference_stop(limits, q0, v0, dt)
  K = len(qs) - 1
  assert K <= num_steps
  lo = np.full((num_steps + 1, scene.n), np.inf)
  hi = -lo
  for k in range(num_steps + 1):
    qk, vk = qs[min(k, K)], vs[min(k, K)]
    vn = vs[min(k + 1, K)]
    a = (vn - vk) / dt
    ramp = qk + 0.5 * dt * (vs[0] - vk)     # the continuous ramp's position at k dt
    for s in np.linspace(0.0, dt, points):
      for q, v in ((qk + s * vk + 0.5 * s * s * a, vk + s * a), (qk + s * vn, vk + s * a),
                   (ramp + s * vk + 0.5 * s * s * a, vk + s * a)):
        t = c_torque(m, d, adr, dof, q, v, a)
        lo[k], hi[k] = np.minimum(lo[k], t), np.maximum(hi[k], t)
  return lo, hi


def random_states(limits, rng, B, speed=1.0, inset=0.15):
  lo, hi = limits.controller_position_limits()
  q = rng.uniform(np.asarray(lo) + inset, np.asarray(hi) - inset, (B, limits.n))
  v = rng.uniform(-1, 1, (B, limits.n)) * np.asarray(limits.v_max) * speed
  return q, v


# -------------------------------------------------------------------- limits
def test_torque_limits_from_the_model_actuators_joint_range_and_numeric(payload, slide):
  tl = T.scene_torque_limits(payload)
  # ctrlrange motor; gear 100 x forcerange 22; actuatorfrcrange 1000 below the
  # actuator's 5000; plain forceranges
  np.testing.assert_array_equal(np.asarray(tl.tau_max), [800, 2200, 1000, 300, 400, 50])
  np.testing.assert_array_equal(np.asarray(tl.tau_min), -np.asarray(tl.tau_max))
  assert tl.names == payload.joint_names
  # the argument only tightens
  tl2 = T.scene_torque_limits(payload, tau_max=[900, 2000, 2000, 100, 400, 50])
  np.testing.assert_array_equal(np.asarray(tl2.tau_max), [800, 2000, 1000, 100, 400, 50])
  # a <numeric name="jaxsafe/tau_max"> per robot joint
  np.testing.assert_array_equal(np.asarray(T.scene_torque_limits(slide).tau_max), [400, 150])
  # two actuators on one joint add up, each gear times its range (asymmetric)
  xml = ('<mujoco><worldbody><geom name="f" type="plane" size="1 1 1"/><body pos="0 0 1">'
         '<joint name="a"/><geom size=".1"/></body></worldbody><actuator>'
         '<motor joint="a" gear="-2" forcerange="-1 3"/><motor joint="a" forcerange="-4 5"/>'
         '</actuator></mujoco>')
  tl3 = T.scene_torque_limits(Scene.from_mjcf(xml))
  assert float(tl3.tau_min[0]) == -10 and float(tl3.tau_max[0]) == 7


def test_missing_or_bad_torque_limits_name_the_joint():
  bare = Scene.from_mjcf(f"{models_dir()}/arm6.xml")
  with pytest.raises(ValueError, match="j1_azimuth.*j6_tool"):
    T.scene_torque_limits(bare)
  # one actuator without any limit leaves its joint unbounded
  xml = payload_arm_xml().replace('<motor joint="j4_roll" forcerange="-300 300"/>',
                                  '<motor joint="j4_roll"/>')
  with pytest.raises(ValueError, match=r"no torque limit for joints \['j4_roll'\]"):
    T.scene_torque_limits(Scene.from_mjcf(xml))
  with pytest.raises(ValueError, match="j2_shoulder.*must be finite and > 0"):
    T.scene_torque_limits(bare, tau_max=[1, 0, 1, 1, 1, 1])
  with pytest.raises(ValueError, match="joint 1 \\('b'\\): tau_max = nan is not finite"):
    TorqueLimits.create([1.0, np.nan], names=("a", "b"))
  with pytest.raises(ValueError, match="joint 0 \\('a'\\): tau_min = 1.0 must be < 0"):
    TorqueLimits.create([2.0], tau_min=[1.0], names=("a",))
  with pytest.raises(ValueError, match="jaxsafe/tau_max.* 4 values"):
    T.scene_torque_limits(slide_scene(tau="1 2 3 4"))


def test_unmodelled_forces_are_refused_by_name():
  xml = payload_arm_xml().replace('<joint name="j4_roll" axis="0 0 1" range="-3.0 3.0"/>',
                                  '<joint name="j4_roll" axis="0 0 1" range="-3.0 3.0" '
                                  'frictionloss="2"/>')
  with pytest.raises(ValueError, match=r"frictionloss.*\['j4_roll'\]"):
    T.torque_model(Scene.from_mjcf(xml))
  xml = payload_arm_xml().replace('<body name="payload" pos="0 0 0.34">',
                                  '<body name="payload" pos="0 0 0.34" gravcomp="1">')
  with pytest.raises(ValueError, match=r"gravity compensation.*\['payload'\]"):
    T.torque_model(Scene.from_mjcf(xml))


# ------------------------------------------------ point torques against MuJoCo C
# the two slide cases compile their own kernels (~20 s each): in the slow set (CI: -m slow)
@pytest.mark.parametrize("case", ["arm_gravity",
                                  pytest.param("slide_no_gravity", marks=pytest.mark.slow),
                                  pytest.param("slide_held_out", marks=pytest.mark.slow)])
def test_sample_torques_match_mj_inverse(case, payload, slide):
  """MJX (stop_torques) and the interval recursion at a point both equal mj_inverse at
  the stop's samples, float64, 1e-9 relative."""
  scene = {"arm_gravity": payload, "slide_held_out": slide}.get(case)
  if scene is None:
    scene = slide_scene(g=0.0)
  limits = scene.limits
  rng = np.random.default_rng(3)
  q, v = random_states(limits, rng, 3)
  steps = 6
  tau, _ = jax.jit(functools.partial(T.stop_torques, scene, limits, dt=DT, num_steps=steps))(
      q, v)
  m = rne.constraint_free_model(scene.mj_model)
  d = mujoco.MjData(m)
  dof = m.jnt_dofadr[scene.joint_ids]
  plan = T.torque_model(scene).plan
  point = jax.jit(lambda a, b, c: rne.torque_enclosure(plan, iv.point(a), iv.point(b),
                                                       iv.point(c)))
  for i in range(3):
    qs, vs = reference_stop(limits, q[i], v[i], DT)
    for k in range(steps + 1):
      a = (vs[min(k + 1, len(vs) - 1)] - vs[min(k, len(vs) - 1)]) / DT
      ref = c_torque(m, d, scene.qpos_adr, dof, qs[min(k, len(qs) - 1)], vs[min(k, len(vs) - 1)], a)
      scale = np.abs(ref).max()
      assert scale > 1.0
      np.testing.assert_allclose(np.asarray(tau[i, k]), ref, rtol=0, atol=1e-9 * scale)
      e = point(jnp.asarray(qs[min(k, len(qs) - 1)]), jnp.asarray(vs[min(k, len(vs) - 1)]),
                jnp.asarray(a))
      np.testing.assert_allclose(np.asarray(e.m), ref, rtol=0, atol=1e-9 * scale)
      assert np.all(np.asarray(e.r) <= 1e-9 * scale)
  if case == "slide_held_out":   # the held-out wrist and the slide's gravity matter
    assert plan.bodies[-1].joint == -1 and abs(float(tau[0, 0, 0])) > 9.81 * 29 * 0.5


# ------------------------------------- the torque check against a dense C reference
@functools.lru_cache(maxsize=None)
def _compiled_check(scene, num_steps):
  """torque_check jitted once per scene and horizon: limits, torque limits and states traced."""
  return jax.jit(lambda lim, tl, q, v: T.torque_check(scene, lim, tl, q, v, DT,
                                                      num_steps=num_steps))


def _torque_run(scene, limits, tl, B_q, B_v, num_steps, dtype=jnp.float64):
  out = _compiled_check(scene, num_steps)(limits.astype(dtype), tl.astype(dtype),
                                          jnp.asarray(B_q, dtype), jnp.asarray(B_v, dtype))
  return jax.tree_util.tree_map(np.asarray, out)


def test_bounds_hold_the_dense_reference_slide_and_hinge(slide):
  """Between samples: every box's enclosure holds MuJoCo C's torques at dense times of
  its period (gravity on, a slide, a held-out joint, damping, armature, a spring)."""
  limits = slide.limits
  rng = np.random.default_rng(5)
  q, v = random_states(limits, rng, 4)
  n_steps = T.stop_horizon_steps(limits, DT)
  f = jax.jit(jax.vmap(functools.partial(T.stop_torque_bounds, slide, limits, dt=DT,
                                         num_steps=n_steps)))
  lo, hi, _ = map(np.asarray, f(jnp.asarray(q), jnp.asarray(v)))
  for i in range(4):
    rlo, rhi = dense_reference(slide, limits, q[i], v[i], DT, n_steps)
    assert np.all(lo[i] <= rlo) and np.all(rhi <= hi[i])
    # and not loose: within a few percent of the range of the torques
    assert np.max(hi[i] - rhi) < 0.05 * np.abs(rhi).max()


# the longest of the set (a 6-joint enclosure over every period of 24 stops): with -m slow
@pytest.mark.slow
def test_heavy_payload_constant_a_max_is_not_executable(payload):
  """The certified ASB says safe for stops the motors cannot make; the torque check
  refuses every stop the dense C reference finds infeasible, and accepts those the
  reference finds clear by more than 3 % of the range."""
  limits = payload.limits
  tl = T.scene_torque_limits(payload)
  rng = np.random.default_rng(11)
  B = 24
  q, v = random_states(limits, rng, B)
  n_steps = T.stop_horizon_steps(limits, DT)
  both = jax.jit(functools.partial(T.asb_torque_check, payload, limits, dt=DT,
                                   torque_limits=tl, torque_steps=n_steps))(q, v)
  res = jax.tree_util.tree_map(np.asarray, both.torque)
  asb = both.asb
  tmax, tmin = np.asarray(tl.tau_max), np.asarray(tl.tau_min)
  ref_margin = np.empty((B, 6))
  for i in range(B):
    rlo, rhi = dense_reference(payload, limits, q[i], v[i], DT, n_steps, points=3)
    ref_margin[i] = np.minimum(tmax - rhi, rlo - tmin).min(axis=0)
  ref_ok = (ref_margin >= 0).all(axis=1)
  # never feasible where the motors cannot (the safety property)
  assert not np.any(res.feasible & ~ref_ok)
  assert np.all(res.margin[res.feasible] <= ref_margin[res.feasible])
  # the declared a_max is optimistic: the ASB certifies stops that are not executable
  fooled = np.asarray(asb.safe) & ~ref_ok
  assert fooled.sum() >= 2
  assert np.all(res.reason[~ref_ok] == Reason.TORQUE_LIMIT)
  # tight: clear by 3 % of the range -> feasible
  clear = (ref_margin > 0.03 * tmax).all(axis=1)
  assert clear.sum() >= 5 and np.all(res.feasible[clear])
  assert 0 < ref_ok.sum() < B
  # the violated joint is one the reference finds short of torque
  for i in np.flatnonzero(~ref_ok):
    assert ref_margin[i, res.violation_joint[i]] < 0.03 * tmax[res.violation_joint[i]]
  # the combined check: not safe, torque_limit, for exactly the fooled stops; the
  # ASB part is asb_check's own verdict
  r = np.asarray(both.result.reason)
  plain = jax.jit(functools.partial(asb_check, payload, limits, dt=DT))(q[:4], v[:4])
  np.testing.assert_array_equal(np.asarray(plain.reason), np.asarray(asb.reason)[:4])
  assert np.all(r[fooled] == Reason.TORQUE_LIMIT) and not np.any(np.asarray(both.result.safe)[~ref_ok])
  np.testing.assert_array_equal(np.asarray(both.result.safe), np.asarray(asb.safe) & res.feasible)
  i = int(np.flatnonzero(fooled)[0])
  assert "not safe: torque_limit at joint" in describe_result(payload, both.result, i)


@pytest.mark.slow
def test_gravity_free_arm_brakes_within_range():
  """Without gravity the same payload arm at low speed needs only the braking torques;
  they are bounded, and a stop from rest needs none (margin = the range)."""
  scene = Scene.from_mjcf(payload_arm_xml(gravity=False))
  limits = scene.limits
  tl = T.scene_torque_limits(scene)
  rng = np.random.default_rng(2)
  q, v = random_states(limits, rng, 3, speed=0.3)
  v[0] = 0.0
  n_steps = T.stop_horizon_steps(limits, DT)
  res = _torque_run(scene, limits, tl, q, v, n_steps)
  assert res.feasible.all()
  np.testing.assert_allclose(res.margin[0], np.asarray(tl.tau_max), rtol=1e-12)
  for i in (1, 2):
    rlo, rhi = dense_reference(scene, limits, q[i], v[i], DT, n_steps, points=3)
    ref = np.minimum(np.asarray(tl.tau_max) - rhi, rlo - np.asarray(tl.tau_min)).min(axis=0)
    assert np.all(res.margin[i] <= ref) and np.all(res.margin[i] > ref - 0.05 * np.asarray(tl.tau_max))


@pytest.mark.slow
def test_float32_is_conservative(slide):
  limits = slide.limits
  tl = T.scene_torque_limits(slide)
  rng = np.random.default_rng(8)
  q, v = random_states(limits, rng, 4)
  n_steps = T.stop_horizon_steps(limits, DT)
  r64 = _torque_run(slide, limits, tl, q, v, n_steps)
  r32 = _torque_run(slide, limits, tl, q, v, n_steps, jnp.float32)
  assert r32.margin.dtype == np.float32
  assert np.all(r32.margin <= r64.margin + 1e-9)
  assert np.all(r32.margin > r64.margin - 1e-3 * np.asarray(tl.tau_max))


def test_merge_keeps_the_first_violation_and_never_a_safe_reason_when_not_safe():
  B = 5
  asb = AsbResult(
      safe=np.array([True, True, True, False, False]),
      reason=np.array([0, 0, 0, Reason.COLLISION, Reason.INITIAL_COLLISION], np.int32),
      violation_time=np.array([np.inf, np.inf, np.inf, 0.5, 0.0]),
      violation_pair=np.array([-1, -1, -1, 3, 2], np.int32),
      violation_joint=np.full(B, -1, np.int32), certified_until=np.array([1, 1, 1, 0.4, 0.0]),
      min_distance=np.ones(B), min_distance_pair=np.zeros(B, np.int32), min_margin=np.ones(B),
      min_margin_pair=np.zeros(B, np.int32), stop_time=np.ones(B),
      evaluations=np.ones(B, np.int32), undecided_pair=np.full(B, -1, np.int32),
      undecided_time=np.full(B, np.inf))
  tq = T.TorqueResult(
      feasible=np.array([True, False, False, False, False]),
      reason=np.array([0, Reason.TORQUE_LIMIT, Reason.HORIZON_EXCEEDED, Reason.TORQUE_LIMIT,
                       Reason.TORQUE_LIMIT], np.int32),
      violation_joint=np.array([-1, 2, -1, 1, 1], np.int32),
      violation_time=np.array([np.inf, 0.3, np.inf, 0.2, 0.1]),
      margin=np.zeros((B, 2)), margin_time=np.zeros((B, 2)))
  r = jax.tree_util.tree_map(np.asarray, T._merge(asb, tq))
  np.testing.assert_array_equal(r.safe, [True, False, False, False, False])
  np.testing.assert_array_equal(r.reason, [0, Reason.TORQUE_LIMIT, Reason.HORIZON_EXCEEDED,
                                           Reason.TORQUE_LIMIT, Reason.INITIAL_COLLISION])
  assert np.all((r.reason == Reason.SAFE) == r.safe)
  np.testing.assert_array_equal(r.violation_joint, [-1, 2, -1, 1, -1])
  np.testing.assert_array_equal(r.violation_pair, [-1, -1, -1, -1, 2])
  np.testing.assert_array_equal(r.certified_until, [1, 0.3, 0.0, 0.2, 0.0])


def test_bad_states_are_not_feasible_and_bad_arguments_are_refused(slide):
  limits = slide.limits
  tl = T.scene_torque_limits(slide)
  n_steps = T.stop_horizon_steps(limits, DT)
  q = np.zeros((4, 2))
  v = np.array([[np.nan, 0], [0.0, 1.6], [0.45, 1.4], [0.0, 0.0]])
  res = _torque_run(slide, limits, tl, q, v, n_steps)
  assert list(res.reason[:2]) == [Reason.NON_FINITE_INPUT, Reason.INITIAL_VELOCITY_LIMIT]
  assert not res.feasible[:2].any() and np.isnan(res.margin[:2]).all()
  # half the deceleration: stops longer than the horizon (the limits are traced)
  slow = limits.replace(a_max=0.5 * limits.a_max, a_min=0.5 * limits.a_min)
  short = _torque_run(slide, slow, tl, q, v, n_steps)
  assert short.reason[2] == Reason.HORIZON_EXCEEDED and short.reason[3] == Reason.SAFE
  # a range too small to hold the arm at rest
  weak = TorqueLimits.create([400.0, 1.0], names=slide.joint_names)
  res = _torque_run(slide, limits, weak, q, v, n_steps)
  assert np.all(res.reason[2:] == Reason.TORQUE_LIMIT) and np.all(res.violation_joint[2:] == 1)
  assert np.all(res.violation_time[2:] == 0.0)
  with pytest.raises(ValueError, match="torque_limits have 1 joints, the scene has 2"):
    T.torque_check(slide, limits, TorqueLimits.create([1.0]), q, v, DT)
  with pytest.raises(ValueError, match="torque_limits must be a TorqueLimits"):
    T.torque_check(slide, limits, [1.0, 2.0], q, v, DT)
  with pytest.raises(ValueError, match="steps_per_box"):
    T.torque_check(slide, limits, tl, q, v, DT, steps_per_box=0)
  with pytest.raises(ValueError, match="dt"):
    T.torque_check(slide, limits, tl, q, v, -1.0)
  with pytest.raises(ValueError, match="no torque limit"):
    T.asb_torque_check(Scene.from_mjcf(SLIDE_XML.format(g=-9.81, tau="1 1").replace(
        '<numeric name="jaxsafe/tau_max" data="1 1"/>', ""), joints=["lift", "swing"]),
        limits, q, v, DT)


@pytest.mark.slow
def test_feasible_deceleration_scale_is_certified_and_torque_feasible(slide):
  """The scale found per state makes a stop the check and the dense C reference accept;
  a state whose declared a_max is infeasible gets a scale below 1."""
  limits = slide.limits
  tl = TorqueLimits.create([300.0, 25.0], names=slide.joint_names)
  q, v = random_states(limits, np.random.default_rng(0), 8)
  n_steps = T.stop_horizon_steps(limits, DT, 0.25)
  scale = np.asarray(jax.jit(functools.partial(
      T.feasible_deceleration_scale, slide, limits, tl, dt=DT, low=0.25, high=2.0,
      iterations=8, num_steps=n_steps))(q, v))
  declared = _torque_run(slide, limits, tl, q, v, n_steps)
  assert np.all(scale[declared.feasible] >= 1.0)
  reduced = np.flatnonzero(~declared.feasible & (scale > 0))
  assert len(reduced) >= 1 and np.all(scale[reduced] < 1)
  for i in np.flatnonzero(scale > 0):
    lim = limits.replace(a_max=limits.a_max * scale[i], a_min=limits.a_min * scale[i])
    # the batch's shape (one compile): state i in every row
    rows = np.zeros(len(q), int) + i
    assert _torque_run(slide, lim, tl, q[rows], v[rows], n_steps).feasible.all()
    rlo, rhi = dense_reference(slide, lim, q[i], v[i], DT, n_steps, points=3)
    assert np.all(rhi <= np.asarray(tl.tau_max)) and np.all(rlo >= np.asarray(tl.tau_min))


@pytest.mark.slow
def test_torque_margin_figure_has_units_legend_and_the_margin(slide):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  from jaxsafe.plotting.torque import plot_stop_torques
  limits = slide.limits
  tl = T.scene_torque_limits(slide)
  fig = plot_stop_torques(slide, limits, tl, [0.1, 0.2], [0.4, -1.2], DT)
  axes = [a for a in fig.axes if a.get_visible()]
  assert len(axes) == 2
  assert axes[0].get_ylabel() == "joint torque [N]" and axes[1].get_ylabel() == "joint torque [N m]"
  assert all(a.get_xlabel() == "time along the stop [s]" for a in axes)
  assert axes[0].get_title().startswith("lift: margin ≥ ")
  texts = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
  assert any("certified enclosure" in t for t in texts) and any("range" in t for t in texts)
  assert "certified feasible" in fig._suptitle.get_text()
  plt.close(fig)


def test_cli_torque_without_limits_is_one_line_error(tmp_path, capsys):
  from jaxsafe import cli
  rc = cli.main(["asb-check", "--scene", "plane", "--torque", "--out", str(tmp_path / "o")])
  err = capsys.readouterr().err
  assert rc == 2 and "Traceback" not in err
  assert "--torque: torque_limits_from_model: no torque limit for joints ['j1_azimuth'" in err
  rc = cli.main(["asb-check", "--scene", "plane", "--tau-max", "5", "--out", str(tmp_path / "p")])
  assert rc == 2 and "need --torque" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_torque_on_the_payload_arm(tmp_path):
  import json
  from jaxsafe import cli
  path = tmp_path / "payload.xml"
  path.write_text(payload_arm_xml())
  rc = cli.main(["asb-check", "--scene", str(path), "--torque", "--batch", "32", "--dt", "0.01",
                 "--out", str(tmp_path / "out")])
  assert rc == 0
  summary = json.loads((tmp_path / "out" / "summary.json").read_text())
  assert set(summary["torque"]["smallest_margin_per_joint"]) == set(
      Scene.from_mjcf(str(path)).joint_names)
  data = np.load(tmp_path / "out" / "asb.npz")
  assert data["torque_margin"].shape == (32, 6)
  assert np.all(data["safe"] <= data["torque_feasible"])


# ------------------------------------------------------ the two-tier check (issue 34 speed)
def test_box_state_is_the_hull_of_its_periods(slide):
  """The box's states (end states shared by neighbouring periods) are the hull of
  _step_box over its periods, boxes past the horizon's end clamped."""
  limits = slide.limits
  q, v = random_states(limits, np.random.default_rng(3), 2)
  n_steps = 23
  periods = jax.jit(jax.vmap(lambda qi, vi, k: T._step_box(limits, qi, vi, DT, 1.0, k),
                             in_axes=(None, None, 0)))
  for spb in (1, 7):
    boxes = jax.jit(jax.vmap(lambda qi, vi, b: T._box_state(
        limits, qi, vi, jnp.asarray(DT), jnp.asarray(1.0), b, n_steps, spb),
        in_axes=(None, None, 0)))
    nb = -(-(n_steps + 1) // spb)
    ks = np.minimum(np.arange(nb)[:, None] * spb + np.arange(spb), n_steps)   # (nb, spb)
    for i in range(2):
      per = [np.asarray(x).reshape(nb, spb, -1) for x in periods(q[i], v[i], ks.reshape(-1))]
      got = boxes(jnp.asarray(q[i]), jnp.asarray(v[i]), jnp.arange(nb))
      for j, g in enumerate(got):
        w = iv.box(jnp.asarray(per[2 * j].min(1)), jnp.asarray(per[2 * j + 1].max(1)))
        # equal up to the last bits (two compiled programs may contract differently)
        for f in (iv.lower, iv.upper):
          np.testing.assert_allclose(np.asarray(f(g)), np.asarray(f(w)), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("share", ["none", "some", "all"])
def test_refine_where_touches_exactly_the_masked_boxes(share):
  rng = np.random.default_rng(1)
  B, nb, n = 7, 5, 2
  mask = {"none": np.zeros((B, nb), bool), "all": np.ones((B, nb), bool),
          "some": rng.uniform(size=(B, nb)) < 0.3}[share]
  lo = rng.normal(size=(B, nb, n))
  hi = lo + 1.0
  refine = lambda c, b, l, h: (l + 100 * c + b, h - 1.0)
  # chunk 3: several passes of the while loop, the last one partly padding
  got_lo, got_hi = T._refine_where(jnp.asarray(mask), refine, jnp.asarray(lo), jnp.asarray(hi), 3)
  c, b = np.meshgrid(np.arange(B), np.arange(nb), indexing="ij")
  np.testing.assert_array_equal(got_lo, np.where(mask[..., None], lo + (100 * c + b)[..., None], lo))
  np.testing.assert_array_equal(got_hi, np.where(mask[..., None], hi - 1.0, hi))


def test_two_tier_check_has_the_verdicts_of_both_enclosures_on_every_box(slide):
  """torque_check (the body frame on every box, the world frame only where the body
  frame cannot decide) gives the verdicts, violation joints and times of both
  enclosures on every box (the dense check); its margins are certified lower bounds,
  never above the dense ones. Torque ranges set from the boxes put boxes in each
  tier: decided by the body frame, decided only with the world frame, refused."""
  limits = slide.limits
  q, v = random_states(limits, np.random.default_rng(21), 4)
  n_steps = T.stop_horizon_steps(limits, DT)
  plan = T.torque_model(slide).plan

  def dense_one(tl, qi, vi):
    st = T._start(limits, tl, qi, vi, DT, 1.0, n_steps)
    def one_box(b):
      box = T._box_state(limits, st.q, st.qdot, st.dt, st.alpha, b, n_steps, 1)
      return rne.body_frame_enclosure(plan, *box), rne.torque_enclosure(plan, *box)
    body, both = jax.vmap(one_box)(jnp.arange(n_steps + 1))
    t0 = jnp.arange(n_steps + 1) * DT
    res = T._finish(st, iv.lower(both), iv.upper(both), t0, tl)
    return res, [T.box_margins(iv.lower(e), iv.upper(e), tl) for e in (body, both)]

  dense = jax.jit(jax.vmap(dense_one, in_axes=(None, 0, 0)))
  wide = TorqueLimits.create([1e9, 1e9], names=slide.joint_names)
  _, (m_body, m_both) = dense(wide, q, v)
  need = 1e9 - np.asarray(m_both).min(axis=1)                     # (B, n) per stop
  tl = TorqueLimits.create(np.quantile(need, 0.6, axis=0), names=slide.joint_names)
  ref, (m_body, m_both) = jax.tree_util.tree_map(np.asarray, dense(tl, q, v))
  tiered = _torque_run(slide, limits, tl, q, v, n_steps)
  for f in ("feasible", "reason", "violation_joint", "violation_time"):
    np.testing.assert_array_equal(getattr(tiered, f), getattr(ref, f), err_msg=f)
  assert 0 < ref.feasible.sum() < len(q)
  assert np.all(tiered.margin <= ref.margin + 1e-9 * np.asarray(tl.tau_max))
  body_ok, both_ok = (m_body >= 0).all(-1), (m_both >= 0).all(-1)
  assert body_ok.sum() > 0 and (both_ok & ~body_ok).sum() > 0 and (~both_ok).sum() > 0
