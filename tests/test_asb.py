"""ASB check (Sect. 4.5): hand-built cases with known answers, invalid inputs,
and agreement with a slow MuJoCo-C reference loop (mj_kinematics +
mj_geomDistance at every control step of an independently iterated stop (32))."""

import functools
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsafe import asb, deceleration
from jaxsafe.asb import Reason, certified
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene, load_bundled_scene

def _jit_check(scene, **options):
  """``check(limits, q, qdot, dt, alpha, clearance)``, jitted here at the call site."""
  return jax.jit(functools.partial(asb.asb_check, scene, **options))


# One hinge about z; a 1 m thin link sweeping the horizontal plane; obstacles
# placed at known angles (radius 0.8 m from the axis).
def _sweep_xml(obstacle_angle, obstacle_radius=0.005, link_radius=0.005):
  x, y = 0.8 * np.cos(obstacle_angle), 0.8 * np.sin(obstacle_angle)
  return f"""
  <mujoco>
    <worldbody>
      <geom name="post" type="sphere" size="{obstacle_radius}" pos="{x} {y} 0"/>
      <body name="link">
        <joint name="swing" axis="0 0 1" range="-3 3"/>
        <geom name="rod" type="capsule" size="{link_radius}" fromto="0.1 0 0 1 0 0"/>
      </body>
    </worldbody>
  </mujoco>"""


def _sweep_limits(dtype=jnp.float64):
  return JointLimits.create(q_min=[-3.0], q_max=[3.0], v_max=[2.0], a_max=[1.0],
                            names=["swing"], dtype=dtype)


def _np_stop(limits, q, qdot, dt, alpha=1.0, max_steps=100000):
  """Independent reference of the stop (32): iterate the command sequence."""
  a_min = np.asarray(limits.a_min) * alpha
  a_max = np.asarray(limits.a_max) * alpha
  qs, v = [np.array(q, float)], np.array(qdot, float)
  for _ in range(max_steps):
    if not np.any(v != 0):
      break
    v = np.where(v >= -a_min * dt, v + a_min * dt,
                 np.where(v <= -a_max * dt, v + a_max * dt, 0.0))
    qs.append(qs[-1] + dt * v)
  return np.array(qs)


def _mj_reference(scene, limits, q, qdot, dt, clearance, alpha=1.0):
  """Slow reference: stop at every control step, MuJoCo C distances.

  Returns per candidate (safe, reason in {"pos", "col", None}, first step).
  Self pairs (two robot geoms) use ``scene.self_clearance``. A bounding-sphere lower bound skips pairs that are certainly far (exact maths:
  distance >= |c_a - c_b| - r_a - r_b; for planes n.(c_a - p) - r_a).
  """
  m = scene.mj_model
  m.opt.ccd_tolerance = 1e-12
  m.opt.ccd_iterations = 1000
  d = mujoco.MjData(m)
  ft = np.zeros(6)
  lo = np.asarray(limits.q_min + limits.envelope)
  hi = np.asarray(limits.q_max - limits.envelope)
  ga, gb = scene.pairs[:, 0], scene.pairs[:, 1]
  rb = m.geom_rbound
  plane = m.geom_type[gb] == mujoco.mjtGeom.mjGEOM_PLANE
  c_pair = _pair_clearances(scene, clearance)
  out = []
  for i in range(len(q)):
    traj = _np_stop(limits, q[i], qdot[i], dt, alpha)
    verdict = (True, None, -1)
    for k, qk in enumerate(traj):
      if np.any(qk < lo) or np.any(qk > hi):
        verdict = (False, "pos", k)
        break
      d.qpos[scene.qpos_adr] = qk
      mujoco.mj_kinematics(m, d)
      ca, cb = d.geom_xpos[ga], d.geom_xpos[gb]
      lb = np.linalg.norm(ca - cb, axis=1) - rb[ga] - rb[gb]
      nz = d.geom_xmat[gb][:, 6:9]
      lb = np.where(plane, np.einsum("ij,ij->i", nz, ca - cb) - rb[ga], lb)
      hit = False
      for p in np.flatnonzero(lb < c_pair + 1e-9):
        if mujoco.mj_geomDistance(m, d, ga[p], gb[p], 10.0, ft) < c_pair[p]:
          hit = True
          break
      if hit:
        verdict = (False, "col", k)
        break
    out.append(verdict)
  return out


def _pair_clearances(scene, clearance):
  """(P,) clearance of each pair: ``clearance``, or ``scene.self_clearance`` for self pairs."""
  return np.where(scene.pair_is_self, scene.self_clearance, clearance)


def _mj_pair_distance(scene, q, p):
  m = scene.mj_model
  d = mujoco.MjData(m)
  d.qpos[scene.qpos_adr] = q
  mujoco.mj_kinematics(m, d)
  return mujoco.mj_geomDistance(m, d, scene.pairs[p, 0], scene.pairs[p, 1], 10.0, np.zeros(6))


# --------------------------------------------------------- hand-built cases
DT = 0.1  # a coarse control period makes the between-sample case easy to build
# Stop from qdot = 1 rad/s at 1 rad/s^2: commands 0.9, 0.8, ..., 0.1 -> q_k:
Q_SAMPLES = np.cumsum([0.0] + [DT * v for v in np.arange(0.9, 0.05, -0.1)])


@pytest.fixture(scope="module")
def sweep_cases():
  """Scenes + jitted checkers for: clears, hits, hits only between samples."""
  stop_angle = Q_SAMPLES[-1]                        # 0.45 rad
  mid = 0.5 * (Q_SAMPLES[2] + Q_SAMPLES[3])          # between samples 2 and 3
  cases = {
      "clear": _sweep_xml(stop_angle + 0.3),
      "hit": _sweep_xml(0.5 * (Q_SAMPLES[4] + Q_SAMPLES[5]), obstacle_radius=0.06),
      "between": _sweep_xml(mid),
  }
  out = {}
  for name, xml in cases.items():
    scene = Scene.from_mjcf(xml)
    out[name] = (scene, _jit_check(scene, budget=64),
                 _jit_check(scene, mode="sampled", num_steps=40))
  return out


def _run(checker, limits, q, qdot, dt=DT, clearance=0.0):
  return checker(limits, jnp.asarray(q, limits.dtype), jnp.asarray(qdot, limits.dtype),
                 dt, 1.0, clearance)


def test_stop_that_clearly_clears(sweep_cases):
  scene, cert, samp = sweep_cases["clear"]
  lim = _sweep_limits()
  for checker in (cert, samp):
    r = _run(checker, lim, [[0.0]], [[1.0]])
    assert bool(r.safe[0]), asb.describe_result(scene, r, 0)
    assert float(r.stop_time[0]) == pytest.approx(1.0)
  r = _run(cert, lim, [[0.0]], [[1.0]])
  # the start's distances certify the whole stop by one endpoint (d0 - M >= e_c):
  # no evaluation at its end (the 11 samples of the stop would be 11)
  assert int(r.evaluations[0]) == 1
  assert float(r.certified_until[0]) == pytest.approx(1.0)


def test_stop_that_clearly_hits(sweep_cases):
  scene, cert, samp = sweep_cases["hit"]
  lim = _sweep_limits()
  ref = _mj_reference(scene, lim, np.array([[0.0]]), np.array([[1.0]]), DT, 0.0)[0]
  assert ref[:2] == (False, "col")
  for checker in (cert, samp):
    r = _run(checker, lim, [[0.0]], [[1.0]])
    assert not bool(r.safe[0])
    assert int(r.reason[0]) == Reason.COLLISION
    assert scene.pair_names(int(r.violation_pair[0])) == ("rod", "post")
  r = _run(samp, lim, [[0.0]], [[1.0]])
  assert float(r.violation_time[0]) == pytest.approx(ref[2] * DT)
  r = _run(cert, lim, [[0.0]], [[1.0]])
  # certified: first violation in (certified_until, violation_time]
  assert float(r.certified_until[0]) < ref[2] * DT <= float(r.violation_time[0]) + DT
  assert "collision of 'rod' with 'post'" in asb.describe_result(scene, r, 0)


def test_hit_only_between_samples_is_caught(sweep_cases):
  scene, cert, samp = sweep_cases["between"]
  lim = _sweep_limits()
  # the reference at control samples sees no violation ...
  ref = _mj_reference(scene, lim, np.array([[0.0]]), np.array([[1.0]]), DT, 0.0)[0]
  assert ref[0], "the construction must be clear at every sample"
  rs = _run(samp, lim, [[0.0]], [[1.0]])
  assert bool(rs.safe[0])  # the sampled mode misses it, as the paper's check would
  # ... but the certified mode finds it, between samples 2 and 3
  rc = _run(cert, lim, [[0.0]], [[1.0]])
  assert not bool(rc.safe[0])
  assert int(rc.reason[0]) == Reason.COLLISION
  t = float(rc.violation_time[0])
  assert 2 * DT < t < 3 * DT
  # and MuJoCo C confirms the rod penetrates the post at that time
  q_t = Q_SAMPLES[2] + (t / DT - 2) * (Q_SAMPLES[3] - Q_SAMPLES[2])
  assert _mj_pair_distance(scene, [q_t], int(rc.violation_pair[0])) < 0


def test_float32_is_conservative_on_hand_cases(sweep_cases):
  lim32 = _sweep_limits(jnp.float32)
  for name, (scene, _, _) in sweep_cases.items():
    cert = _jit_check(scene, budget=64)
    r = _run(cert, lim32, [[0.0]], [[1.0]])
    assert bool(r.safe[0]) == (name == "clear"), name


def test_joint_limit_during_stop(sweep_cases):
  scene, cert, samp = sweep_cases["clear"]
  lim = JointLimits.create(q_min=[-3.0], q_max=[0.3], v_max=[2.0], a_max=[1.0],
                           envelope=0.05, names=["swing"])
  for checker in (cert, samp):
    r = _run(checker, lim, [[0.0]], [[1.0]])
    assert int(r.reason[0]) == Reason.POSITION_LIMIT
    assert int(r.violation_joint[0]) == 0
    k = int(np.argmax(Q_SAMPLES > 0.25))  # first sample beyond q_max - envelope
    # the exact crossing inside step k (q linear between samples, Sect. 2)
    frac = (0.25 - Q_SAMPLES[k - 1]) / (Q_SAMPLES[k] - Q_SAMPLES[k - 1])
    assert float(r.violation_time[0]) == pytest.approx((k - 1 + frac) * DT, abs=1e-9)


def _crossing_time(limit):
  k = int(np.argmax(Q_SAMPLES > limit))
  return (k - 1 + (limit - Q_SAMPLES[k - 1]) / (Q_SAMPLES[k] - Q_SAMPLES[k - 1])) * DT


def test_first_violation_in_time_and_undecided_before_the_limit(sweep_cases):
  """Collision before the joint limit -> COLLISION; limit first -> POSITION_LIMIT at
  its crossing; a walk out of budget before the limit -> UNDECIDED (waiting on the pair)."""
  scene, cert, samp = sweep_cases["hit"]
  late = JointLimits.create(q_min=[-3.0], q_max=[0.5], v_max=[2.0], a_max=[1.0],
                            envelope=0.05, names=["swing"])   # crossing at 0.45 rad: after the hit
  early = late.replace(q_max=late.q_max * 0 + 0.25)          # crossing at 0.2 rad: before it
  for checker in (cert, samp):
    r = _run(checker, late, [[0.0]], [[1.0]])
    assert int(r.reason[0]) == Reason.COLLISION, asb.describe_result(scene, r, 0)
    r = _run(checker, early, [[0.0]], [[1.0]])
    assert int(r.reason[0]) == Reason.POSITION_LIMIT, asb.describe_result(scene, r, 0)
    assert float(r.violation_time[0]) == pytest.approx(_crossing_time(0.2), abs=1e-9)
  tiny = _jit_check(scene, budget=2)
  r = _run(tiny, late, [[0.0]], [[1.0]])
  assert int(r.reason[0]) == Reason.UNDECIDED, asb.describe_result(scene, r, 0)
  assert int(r.undecided_pair[0]) == 0
  assert float(r.certified_until[0]) < float(r.undecided_time[0]) <= _crossing_time(0.45) + 1e-12
  assert "waiting on 'rod' with 'post'" in asb.describe_result(scene, r, 0)


def test_invalid_and_violating_inputs_are_not_safe(sweep_cases):
  scene, cert, samp = sweep_cases["hit"]
  lim = _sweep_limits()
  q = np.array([[np.nan], [3.5], [0.0], [0.5 * (Q_SAMPLES[4] + Q_SAMPLES[5])], [-1.0], [0.0]])
  qdot = np.array([[0.0], [0.0], [2.5], [0.0], [0.0], [np.inf]])
  want = [Reason.NON_FINITE_INPUT, Reason.INITIAL_POSITION_LIMIT,
          Reason.INITIAL_VELOCITY_LIMIT, Reason.INITIAL_COLLISION, Reason.SAFE,
          Reason.NON_FINITE_INPUT]
  for checker in (cert, samp):
    r = _run(checker, lim, q, qdot)
    assert [int(x) for x in r.reason] == [int(w) for w in want]
    assert [bool(x) for x in r.safe] == [w == Reason.SAFE for w in want]
  r = _run(cert, lim, q, qdot)
  assert int(r.evaluations[4]) == 1  # at rest and clear: one evaluation
  # non-finite dt / alpha
  r = cert(lim, jnp.zeros((1, 1)), jnp.zeros((1, 1)), jnp.nan, 1.0, 0.0)
  assert int(r.reason[0]) == Reason.NON_FINITE_INPUT
  r = cert(lim, jnp.zeros((1, 1)), jnp.zeros((1, 1)), DT, 1.5, 0.0)
  assert int(r.reason[0]) == Reason.NON_FINITE_INPUT
  with pytest.raises(ValueError, match=r"shape \(B, 1\)"):
    asb.asb_check(scene, lim, jnp.zeros((2, 3)), jnp.zeros((2, 3)), DT)
  with pytest.raises(ValueError, match="mode"):
    asb.asb_check(scene, lim, jnp.zeros((2, 1)), jnp.zeros((2, 1)), DT, mode="bogus")


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_at_rest_on_a_limit_is_inside(sweep_cases, dtype):
  """Red-team review 6: a joint resting exactly ON its controller limit is inside the
  closed limits (its stop is no motion at all); one ulp past it is not; moving on
  from it is a POSITION_LIMIT, at t = 0."""
  scene, cert, samp = sweep_cases["clear"]
  lim = JointLimits.create(q_min=[-1.0], q_max=[1.0], v_max=[2.0], a_max=[1.0],
                           envelope=0.05, names=["swing"], dtype=dtype)
  lo, hi = (float(np.asarray(x)[0]) for x in lim.controller_position_limits())
  past = float(np.nextafter(np.asarray(hi, np.dtype(dtype)), np.dtype(dtype).type(2.0)))
  q = [[hi], [lo], [past], [hi]]
  qdot = [[0.0], [0.0], [0.0], [0.01]]
  want = [Reason.SAFE, Reason.SAFE, Reason.INITIAL_POSITION_LIMIT, Reason.POSITION_LIMIT]
  for checker in (cert, samp):
    r = _run(checker, lim, q, qdot)
    assert [int(x) for x in r.reason] == [int(w) for w in want], [
        asb.describe_result(scene, r, i) for i in range(4)]
    assert float(r.violation_time[3]) == 0.0


def test_tiny_budget_is_undecided_never_safe(sweep_cases):
  scene, _, _ = sweep_cases["between"]
  lim = _sweep_limits()
  tiny = _jit_check(scene, budget=2)
  r = _run(tiny, lim, [[0.0]], [[1.0]])
  assert not bool(r.safe[0])
  assert int(r.reason[0]) == Reason.UNDECIDED
  assert "undecided" in asb.describe_result(scene, r, 0)


def test_asb2_reduced_deceleration_and_asb1_and_asb2(sweep_cases):
  scene, _, _ = sweep_cases["clear"]
  lim = _sweep_limits()
  q, qdot = jnp.zeros((1, 1)), jnp.ones((1, 1))
  r1, r2, both = asb.asb1_and_asb2_check(scene, lim, q, qdot, DT, 0.5, 0.0)
  assert float(r2.stop_time[0]) == pytest.approx(2 * float(r1.stop_time[0]))
  ref2 = _np_stop(lim, [0.0], [1.0], DT, alpha=0.5)
  assert len(ref2) - 1 == pytest.approx(float(r2.stop_time[0]) / DT)
  # ASB2 goes farther: 0.95 rad vs 0.45 rad, the post at 0.75 rad is hit
  assert bool(r1.safe[0]) and not bool(r2.safe[0]) and not bool(both[0])


# ------------------------------------------------ agreement with reference
def _reference_setup(name):
  scene = load_bundled_scene(name)
  lim = scene.limits
  # larger decelerations keep the reference loop short (stops <= 0.75 s)
  lim = lim.replace(a_min=lim.a_min * 2, a_max=lim.a_max * 2)
  return scene, lim


# The plane scene (plane, pedestal boxes, self pairs: closed-form pairs) in the fast
# set; the cutter-head scene (198 pairs, the convex solver) compiles for minutes on
# 2 cores: slow set (CI: -m slow).
@pytest.fixture(scope="module",
                params=["plane", pytest.param("cutterhead", marks=pytest.mark.slow)])
def reference_scene(request):
  return _reference_setup(request.param)


@pytest.fixture(scope="module")
def cutterhead():
  return _reference_setup("cutterhead")


def _candidates(scene, lim, count, seed):
  q, qdot = asb.random_candidates(scene, lim, 4 * count, seed, speed_fraction=1.0)
  # keep starts that are clear by MuJoCo C (the interesting ones)
  m = scene.mj_model
  d = mujoco.MjData(m)
  keep = []
  c_pair = _pair_clearances(scene, scene.clearance)
  for i in range(len(q)):
    d.qpos[scene.qpos_adr] = q[i]
    mujoco.mj_kinematics(m, d)
    if all(mujoco.mj_geomDistance(m, d, a, b, 10.0, None) > c
           for (a, b), c in zip(scene.pairs, c_pair)):
      keep.append(i)
    if len(keep) == count:
      break
  return q[keep], qdot[keep]


# the directional bound: one more certifier to compile (~30 s), in the slow set
@pytest.mark.parametrize("motion_bound",
                         ["local", pytest.param("directional", marks=pytest.mark.slow)])
def test_verdicts_agree_with_mujoco_c_reference_loop(reference_scene, motion_bound):
  """Sampled mode == C loop; certified mode never safe when the C loop is not,
  and every extra 'not safe' is a hit MuJoCo C confirms or an undecided case."""
  scene, lim = reference_scene
  dt = 0.01
  n_cand = int(os.environ.get("JAXSAFE_ASB_REF_CANDIDATES", "100"))
  q, qdot = _candidates(scene, lim, n_cand, seed=5)
  ref = _mj_reference(scene, lim, q, qdot, dt, scene.clearance)
  ref_safe = np.array([r[0] for r in ref])
  num_steps = asb.stop_horizon_steps(lim, dt)
  samp = _jit_check(scene, mode="sampled", num_steps=num_steps)
  cert = _jit_check(scene, motion_bound=motion_bound)
  rs = samp(lim, jnp.asarray(q), jnp.asarray(qdot), dt)
  rc = cert(lim, jnp.asarray(q), jnp.asarray(qdot), dt)
  s_safe, c_safe = np.asarray(rs.safe), np.asarray(rc.safe)
  assert 0.1 < ref_safe.mean() < 0.95, ref_safe.mean()  # a mix of verdicts
  np.testing.assert_array_equal(s_safe, ref_safe)
  for i in np.flatnonzero(~ref_safe):  # same kind and step as the reference
    kind = Reason.POSITION_LIMIT if ref[i][1] == "pos" else Reason.COLLISION
    assert int(rs.reason[i]) == kind
    t, k = float(rs.violation_time[i]), ref[i][2]
    if kind == Reason.POSITION_LIMIT:  # the exact crossing, inside step k
      assert (k - 1) * dt - 1e-12 <= t <= k * dt + 1e-12, (t, k)
    else:
      assert t == pytest.approx(k * dt)
      # the pair reported is past its own clearance there (self pairs have theirs)
      p = int(rs.violation_pair[i])
      q_k = _np_stop(lim, q[i], qdot[i], dt)[k]
      assert _mj_pair_distance(scene, q_k, p) < _pair_clearances(scene, scene.clearance)[p], \
          asb.describe_result(scene, rs, i)
  assert not np.any(c_safe & ~ref_safe)
  for i in np.flatnonzero(~c_safe & ref_safe):
    reason = int(rc.reason[i])
    assert reason in (Reason.COLLISION, Reason.UNDECIDED), asb.describe_result(scene, rc, i)
    if reason == Reason.COLLISION:  # a between-sample hit: confirm with MuJoCo C
      t = float(rc.violation_time[i])
      traj = _np_stop(lim, q[i], qdot[i], dt)
      k = int(np.floor(t / dt))
      q_t = traj[k] + (t / dt - k) * (traj[min(k + 1, len(traj) - 1)] - traj[k])
      p = int(rc.violation_pair[i])
      assert _mj_pair_distance(scene, q_t, p) < _pair_clearances(scene, scene.clearance)[p]
  assert np.mean(np.asarray(rc.reason) == Reason.UNDECIDED) < 0.05
  # far fewer distance evaluations than sampling every dt
  assert np.asarray(rc.evaluations).mean() < 0.5 * (num_steps + 1)



def _slab_xml():
  """A 0.6 m link turning 3 mm above a slab (the distance hardly changes: what the
  F_O rows (22) lead to), and a post on the slab at 0.5 rad."""
  return """
  <mujoco>
    <worldbody>
      <geom name="slab" type="box" size="1 1 0.1" pos="0 0 -0.133"/>
      <geom name="post" type="cylinder" size="0.03 0.05" pos="0.439 0.240 -0.03"/>
      <body name="link">
        <joint name="yaw" axis="0 0 1" range="-3 3"/>
        <geom name="arm" type="capsule" size="0.03" fromto="0.1 0 0 0.6 0 0"/>
      </body>
    </worldbody>
  </mujoco>"""


def test_directional_bound_decides_a_link_sliding_over_a_slab():
  """Near-constant close pairs (issue: 'decided without exhausting the budget'):
  with the local bound a 3 mm gap lets each evaluation certify ~5 mrad of travel,
  so stops of 0.1-0.5 rad run out of a budget of 16; the directional bound only charges
  the second-order drop and decides every one. Verdicts as MuJoCo C's loop
  (mj_geomDistance at every control step), hits between samples confirmed."""
  scene = Scene.from_mjcf(_slab_xml())
  lim = JointLimits.create(q_min=[-3.0], q_max=[3.0], v_max=[1.0], a_max=[1.0],
                           names=["yaw"])
  rng = np.random.default_rng(4)
  q = rng.uniform(0.0, 0.36, size=(24, 1))
  qdot = rng.uniform(-0.4, 1.0, size=(24, 1))
  dt = 0.01
  res = {mb: _jit_check(scene, budget=16, motion_bound=mb)(lim, jnp.asarray(q), jnp.asarray(qdot),
                                                           dt)
         for mb in ("local", "directional")}
  ref = _mj_reference(scene, lim, q, qdot, dt, 0.0)
  ref_safe = np.array([r[0] for r in ref])
  assert 0.2 < ref_safe.mean() < 0.9
  und = {mb: np.asarray(r.reason) == Reason.UNDECIDED for mb, r in res.items()}
  assert und["local"].sum() >= 4 and und["directional"].sum() == 0
  r = res["directional"]
  safe = np.asarray(r.safe)
  assert not np.any(safe & ~ref_safe)
  for i in np.flatnonzero(~safe & ref_safe):   # only hits between samples
    assert int(r.reason[i]) == Reason.COLLISION
    t = float(r.violation_time[i])
    traj = _np_stop(lim, q[i], qdot[i], dt)
    k = int(np.floor(t / dt))
    q_t = traj[k] + (t / dt - k) * (traj[min(k + 1, len(traj) - 1)] - traj[k])
    assert _mj_pair_distance(scene, q_t, int(r.violation_pair[i])) < 0
  assert np.asarray(r.evaluations).max() <= 10
  # where the local bound decided, the same verdict
  dec = ~und["local"]
  np.testing.assert_array_equal(np.asarray(res["local"].safe)[dec], safe[dec])


@pytest.mark.slow  # a cutter-head configuration: the scene's compile takes minutes
def test_penetration_upper_bound_is_never_certified_safe(cutterhead):
  """Capsule-box/cylinder values are negative UPPER bounds when the capsule axis
  penetrates (geom_clearance). With a negative clearance between the exact
  depth and that bound, a stationary robot must not be 'safe' (it violates);
  with a clearance >= 0 it is a collision at t = 0."""
  scene, lim = cutterhead
  # tool capsule axis inside the side wall: exact -0.2363 m, clearance value -0.16 m
  q = np.array([-1.77067824, 1.04596633, 1.09238011, 1.78321662, -0.02443621,
                2.04822694])
  exact = np.asarray(jax.jit(scene.pair_distance_values)(jnp.asarray(q)))
  fast, _ = jax.jit(scene.clearance_values)(jnp.asarray(q))
  p = int(np.argmin(exact))
  assert exact[p] < -0.2 < float(np.min(np.asarray(fast)))  # the premise
  check = _jit_check(scene)  # (sampled mode uses the same evaluate_pairs)
  for clearance in (-0.2, 0.0):
    r = check(lim, jnp.asarray(q[None]), jnp.zeros((1, scene.n)), 0.01, 1.0, clearance)
    assert not bool(r.safe[0]), (clearance, asb.describe_result(scene, r, 0))
    if clearance == 0.0:
      assert int(r.reason[0]) == Reason.INITIAL_COLLISION


def test_float32_joint_limit_verdict_is_conservative_at_the_limit(sweep_cases):
  """Stops ending within a few ulps of q_max: float32 never calls one safe that
  float64 (on the same float32 inputs) finds past the limit."""
  scene, cert, _ = sweep_cases["clear"]
  q_max, v0, dt = 0.3, 1.0, DT
  lim32 = JointLimits.create(q_min=[-3.0], q_max=[q_max], v_max=[2.0], a_max=[1.0],
                             names=["swing"], dtype=jnp.float32)
  stop = float(deceleration.discrete_stop_distance(jnp.float64(v0), 1.0, dt))
  q_starts = np.float32(q_max - stop) + np.arange(-40, 41, dtype=np.float32) * np.float32(2e-8)
  r = _run(cert, lim32, q_starts[:, None], np.full((q_starts.size, 1), v0, np.float32), dt)
  end64 = q_starts.astype(np.float64) + stop
  past = end64 > q_max
  assert past.any() and (~past).any()
  assert not np.any(np.asarray(r.safe) & past)


def test_tail_phase_only_where_it_narrows():
  """A second phase costs a second compiled copy of the step: by default only on GPU and
  for mid-size CPU batches, never where its slots would not be fewer; ``phases`` decides."""
  assert certified.tail_slots(512) == 64 and certified.tail_slots(125) == 32
  assert certified.tail_slots(8) == 8
  for backend in ("cpu", "gpu"):
    assert not certified.tail_phase(64, 8, backend)        # 8 slots: the tail would be 8 too
    assert not certified.tail_phase(10, 32, backend)
    assert not certified.tail_phase(1000, 125, backend, phases=1)
    assert certified.tail_phase(64, 64, backend, phases=2)
  assert certified.tail_phase(64, 64, "gpu") and not certified.tail_phase(64, 64, "cpu")
  assert not certified.tail_phase(256, 128, "cpu") and certified.tail_phase(257, 128, "cpu")
  assert certified.tail_phase(1000, 125, "cpu") and certified.tail_phase(1000, 125, "gpu")
  assert not certified.tail_phase(64 * 512, 512, "cpu") and certified.tail_phase(64 * 512, 512, "gpu")


@pytest.mark.slow  # four programs (two budgets, compacted and lockstep); test_lanes checks the compaction
@pytest.mark.parametrize("two_phases", [True, False], ids=["two_phases", "one_phase"])
def test_verdict_does_not_depend_on_the_batch(reference_scene, two_phases, monkeypatch):
  """Each candidate gets its whole budget whatever the batch holds: the
  compacted batch (few slots, many refills) equals a lockstep vmap of the
  one-candidate check, field by field, with the tail in a second phase
  (GPU, small CPU batches) or not (large CPU batches): ``tail_phase`` forced."""
  monkeypatch.setattr(certified, "tail_phase", lambda *args, **kwargs: two_phases)
  scene, lim = reference_scene
  dt = 0.01
  q, qdot = asb.random_candidates(scene, lim, 48, seed=11, speed_fraction=1.0)
  q, qdot = jnp.asarray(q), jnp.asarray(qdot)
  few_slots = _jit_check(scene, budget=32, slots=5)(lim, q, qdot, dt)
  one = jax.jit(jax.vmap(lambda a, b: asb.asb_check_one(scene, lim, a, b, dt, budget=32)))
  alone = one(q, qdot)
  assert len(set(np.asarray(alone.reason).tolist())) >= 3     # a mix of outcomes
  assert np.asarray(alone.evaluations).max() > 2 * np.median(np.asarray(alone.evaluations))
  # some candidates need more than the first phase of the two-phase driver
  assert np.sum(np.asarray(alone.evaluations) > certified.FIRST_PHASE_EVALUATIONS) >= 2
  for field in ("safe", "reason", "evaluations", "violation_pair"):
    np.testing.assert_array_equal(np.asarray(getattr(few_slots, field)),
                                  np.asarray(getattr(alone, field)), err_msg=field)
  np.testing.assert_allclose(np.asarray(few_slots.min_distance),
                             np.asarray(alone.min_distance), rtol=0, atol=1e-9)
  # A budget that many candidates exhaust at different times: with 8 slots a
  # refill waits for 2 finished lanes, so a lane out of budget sits in its
  # slot while the others step, and must not be stepped again.
  tight = _jit_check(scene, budget=4, slots=8)(lim, q, qdot, dt)
  tight_alone = jax.jit(jax.vmap(
      lambda a, b: asb.asb_check_one(scene, lim, a, b, dt, budget=4)))(q, qdot)
  assert np.sum(np.asarray(tight_alone.reason) == Reason.UNDECIDED) >= 3
  for field in ("safe", "reason", "evaluations"):
    np.testing.assert_array_equal(np.asarray(getattr(tight, field)),
                                  np.asarray(getattr(tight_alone, field)), err_msg=field)


def test_default_slots():
  # GPU: an eighth of the batch rounded up to a power of two, at least 32768,
  # never more than the batch (the measured optimum at B = 10^6 is 131072).
  assert asb.default_slots(10**6, "gpu") == 131072
  assert asb.default_slots(10**5, "gpu") == 32768
  assert asb.default_slots(2 * 10**6, "gpu") == 262144
  assert asb.default_slots(1000, "gpu") == 1000
  assert asb.default_slots(1, "gpu") == 1
  assert asb.default_slots(10**4, "cpu") == 512
  assert asb.default_slots(1000, "cpu") == 128
  assert asb.default_slots(50, "cpu") == 50
  for b in (1, 7, 1000, 32769, 10**5, 123457, 10**6, 3 * 10**6):
    s = asb.default_slots(b, "gpu")
    assert 1 <= s <= b and (s == b or s & (s - 1) == 0)


def test_old_names_are_gone():
  """Removed in 0.2.0 (CHANGELOG.md): one name per function."""
  import jaxsafe
  for name in ("describe", "summarize", "mixable_asb_check", "make_asb_checker"):
    assert not hasattr(asb, name), name
  for name in ("velocity_bounds", "classify_state", "VS", "IVS", "VIABLE"):
    assert name not in jaxsafe.__all__, name


# Two certifiers in one program (~20 s to compile on 2 cores): in the slow set (CI: -m slow).
@pytest.mark.slow
def test_start_evaluation_is_the_first_evaluation():
  """asb_check_one(start=...) with the clearance values and levers at q gives the
  same verdict, times and evaluation count as evaluating them itself; a start of
  the wrong shape or in sampled mode is refused by name."""
  from jaxsafe.scene import clearance, kinematics, motion
  scene = load_bundled_scene("plane")
  lim = scene.limits
  q, qdot = asb.random_candidates(scene, lim, 12, 5)

  def both(qi, vi):
    fk = kinematics.robot_kinematics(scene, qi)
    d, ev = scene.clearance_values(qi)
    start = asb.certifier_start(scene, fk, d, ev)
    plain = asb.asb_check_one(scene, lim, qi, vi, 0.002)
    given = asb.asb_check_one(scene, lim, qi, vi, 0.002, start=start)
    # the directional bound, with its terms for the signs of the start velocity
    d2, ev2, lever2, terms = clearance.clearance_values_and_directions(scene, qi, 2,
                                                                       jnp.sign(vi))
    plain_dir = asb.asb_check_one(scene, lim, qi, vi, 0.002, motion_bound="directional")
    given_dir = asb.asb_check_one(scene, lim, qi, vi, 0.002, motion_bound="directional",
                                  start=asb.CertifierStart(d2, ev2, lever2, terms))
    return plain, given, plain_dir, given_dir, start.lever, motion.local_levers(
        scene.local_motion, *fk)

  plain, given, plain_dir, given_dir, lever, lever_ref = jax.jit(jax.vmap(both))(
      jnp.asarray(q), jnp.asarray(qdot))
  np.testing.assert_array_equal(np.asarray(lever), np.asarray(lever_ref))
  assert len(set(np.asarray(plain.reason).tolist())) >= 2
  for a_res, b_res in ((plain, given), (plain_dir, given_dir)):
    for field, a in a_res._asdict().items():
      np.testing.assert_array_equal(np.asarray(a), np.asarray(getattr(b_res, field)),
                                    err_msg=field)
  d, ev = scene.clearance_values(jnp.asarray(q[0]))
  with pytest.raises(ValueError, match="start's lever has shape"):
    asb.asb_check_one(scene, lim, q[0], qdot[0], 0.002,
                      start=asb.CertifierStart(d, ev, jnp.zeros((2, 2))))
  with pytest.raises(ValueError, match="CertifierStart"):
    asb.asb_check_one(scene, lim, q[0], qdot[0], 0.002, start=(d, ev, jnp.zeros((2, 2))))
  with pytest.raises(ValueError, match="certified"):
    asb.asb_check_one(scene, lim, q[0], qdot[0], 0.002, mode="sampled", num_steps=4,
                      start=asb.CertifierStart(d, ev, jnp.zeros((2, 2))))


# A second certifier (the global bound) to compile: in the slow set (CI: -m slow).
@pytest.mark.slow
def test_local_and_global_motion_bounds_agree_where_both_decide():
  """Both motion bounds are rigorous: where both decide, the verdicts agree; the
  local one decides at least as many of these stops (budget 12, plane scene)."""
  scene = load_bundled_scene("plane")
  lim = scene.limits
  q, qdot = asb.random_candidates(scene, lim, 96, 8)
  res = {mb: _jit_check(scene, budget=12, motion_bound=mb)(lim, q, qdot, 0.002)
         for mb in ("local", "global")}
  und = {mb: np.asarray(r.reason) == Reason.UNDECIDED for mb, r in res.items()}
  both = ~und["local"] & ~und["global"]
  assert both.sum() > 48
  np.testing.assert_array_equal(np.asarray(res["local"].safe)[both],
                                np.asarray(res["global"].safe)[both])
  assert und["global"].sum() > und["local"].sum()
  with pytest.raises(ValueError, match="motion_bound"):
    asb.asb_check(scene, lim, q, qdot, 0.002, motion_bound="tight")
