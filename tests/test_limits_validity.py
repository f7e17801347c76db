"""Limits the checks can trust: invalid values and ranges are refused, never called safe.

Found by an adversarial review (2026-12-18): a certified ``asb_check`` said
"safe" for a stop that ends 1.6 cm inside an obstacle, because the limits let
a slide joint travel beyond the MJCF ``range`` that the scene's motion bound
(``scene.motion.motion_bound``: a slide between a hinge and a geom lengthens
the hinge's lever) was built for; and NaN or inconsistent limits made by
``JointLimits.replace`` gave "safe". Concrete bad limits are now refused before
any work with an error naming the joint and the field; traced ones (limits as
a ``jit`` argument) give NON_FINITE_INPUT (invalid input), never SAFE.
References: MuJoCo C's ``mj_geomDistance`` along the closed-form stop (32).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxsafe
from jaxsafe import asb, controller, validation
from jaxsafe.asb import Reason
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene

# A hinge, then a slide along the link carrying a sphere: the slide's range
# enters the hinge's lever. The stop below slides 0.49 m and swings 0.5 rad into
# the obstacle (MuJoCo C: -0.016 m at its end).
SLIDE_LEVER = """
<mujoco>
  <worldbody>
    <geom name="obstacle" type="sphere" size="0.05" pos="0.66108 0.45228 0"/>
    <body name="link">
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
      <joint name="swing" type="hinge" axis="0 0 1" range="-3 3"/>
      <body name="carriage" pos="0.3 0 0">
        <joint name="rail" type="slide" axis="1 0 0" range="0 {top}"/>
        <geom name="tip" type="sphere" size="0.05"/>
      </body>
    </body>
  </worldbody>
</mujoco>"""
WIDE = dict(q_min=[-3.0, 0.0], q_max=[3.0, 1.0], v_max=[1.0, 2.0], a_max=[1.0, 4.0],
            names=["swing", "rail"])
Q, QDOT, DT = np.array([[0.0, 0.001]]), np.array([[1.0, 2.0]]), 0.01


def _mujoco_distance(scene, q):
  m = scene.mj_model
  d = mujoco.MjData(m)
  d.qpos[scene.qpos_adr] = q
  mujoco.mj_forward(m, d)
  a, b = scene.pairs[0]
  return mujoco.mj_geomDistance(m, d, int(a), int(b), 10.0, None)


def test_the_stop_really_collides_by_mujoco_c():
  scene = Scene.from_mjcf(SLIDE_LEVER.format(top=1))
  limits = JointLimits.create(**WIDE)
  qs, _ = jaxsafe.stop_trajectory(limits, jnp.asarray(Q[0]), jnp.asarray(QDOT[0]), DT, 120)
  assert _mujoco_distance(scene, np.asarray(qs[-1])) < -0.01
  # with the model range covering the limits, the certified check finds it
  res = asb.asb_check(scene, limits, Q, QDOT, DT, 1.0, 0.0)
  assert int(res.reason[0]) == Reason.COLLISION, jaxsafe.describe_result(scene, res, 0)


def test_limits_beyond_the_range_the_motion_bound_assumes_are_refused():
  scene = Scene.from_mjcf(SLIDE_LEVER.format(top=0.01))
  np.testing.assert_array_equal(scene.joint_travel_range,
                                [[-np.inf, np.inf], [0.0, 0.01]])   # the hinge: any range
  limits = JointLimits.create(**WIDE)
  with pytest.raises(ValueError) as e:
    asb.asb_check(scene, limits, Q, QDOT, DT, 1.0, 0.0)
  for words in ("asb_check", "joint 1 ('rail')", "[0.0, 1.0]", "[0.0, 0.01]", "jnt_range"):
    assert words in str(e.value), str(e.value)
  for call in (lambda: controller.make_controller(
                   scene, limits, controller.ControllerConfig(mode="alg1", task="joint")),
               lambda: asb.asb1_and_asb2_check(scene, limits, Q, QDOT, DT, 0.8)):
    with pytest.raises(ValueError, match="'rail'"):
      call()
  # traced limits: refused in the graph, in both modes
  for mode in ("certified", "sampled"):
    extra = dict(num_steps=200) if mode == "sampled" else {}
    check = jax.jit(lambda lim, mode=mode, extra=extra: asb.asb_check(
        scene, lim, Q, QDOT, DT, 1.0, 0.0, mode=mode, **extra))
    res = check(limits)
    assert not bool(res.safe[0]) and int(res.reason[0]) == Reason.NON_FINITE_INPUT, mode
    # limits inside the model range pass the same compiled check
    inside = JointLimits.create(**dict(WIDE, q_max=[3.0, 0.01]))
    assert int(check(inside).reason[0]) != Reason.NON_FINITE_INPUT


@pytest.mark.parametrize("change, words", [
    (dict(q_max=jnp.array([np.nan, 1.0])), "q_max = nan is not finite"),
    (dict(v_max=jnp.array([np.nan, 1.0])), "v_max = nan is not finite"),
    (dict(envelope=jnp.array([-1.0, 0.0])), "envelope = -1.0 must be >= 0"),
    (dict(a_max=jnp.array([-2.0, -2.0]), a_min=jnp.array([2.0, 2.0])), "a_max = -2.0 must be > 0"),
    (dict(q_min=jnp.array([4.0, 0.0])), "q_min = 4.0 must be < q_max = 3.0"),
])
def test_replace_validates_like_create(change, words):
  limits = JointLimits.create(**WIDE)
  with pytest.raises(ValueError) as e:
    limits.replace(**change)
  assert "JointLimits.replace: joint 0" in str(e.value) and words in str(e.value), str(e.value)


def test_invalid_traced_limits_are_never_safe():
  scene = Scene.from_mjcf(SLIDE_LEVER.format(top=1))
  good = JointLimits.create(**dict(WIDE, q_max=[3.0, 0.5]))
  q, qdot = np.array([[0.0, 0.4]]), np.array([[0.0, 1.0]])
  check = jax.jit(lambda lim: asb.asb_check(scene, lim, q, qdot, DT, 1.0, 0.0))
  assert int(check(good).reason[0]) == Reason.POSITION_LIMIT
  fields = dict(q_max=[np.nan, 0.5], v_max=[np.nan, 2.0], envelope=[-1.0, 0.0],
                a_max=[-1.0, -4.0], q_min=[3.5, 0.0])
  names = ("q_min", "q_max", "v_min", "v_max", "a_min", "a_max", "envelope")
  for field, value in fields.items():
    # the plain constructor does not validate: the graph must
    bad = JointLimits(**{**{f: getattr(good, f) for f in names}, field: jnp.asarray(value)},
                      names=good.names)
    res = check(bad)
    assert int(res.reason[0]) == Reason.NON_FINITE_INPUT, field
    with pytest.raises(ValueError, match="joint 0"):   # concrete: refused before work
      asb.asb_check(scene, bad, q, qdot, DT, 1.0, 0.0)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast")
@pytest.mark.parametrize("kwargs, words", [
    (dict(v_max=1e39), "v_max = inf is not finite"),          # overflows in float32
    (dict(a_max=1e-50), "a_max = 0.0 must be > 0"),          # underflows in float32
])
def test_create_checks_the_values_after_the_cast(kwargs, words):
  base = dict(q_min=-1.0, q_max=1.0, v_max=1.0, a_max=1.0)
  JointLimits.create(**{**base, **kwargs})                   # fine in float64
  with pytest.raises(ValueError) as e:
    JointLimits.create(**{**base, **kwargs}, dtype=jnp.float32)
  assert "float32" in str(e.value) and words in str(e.value), str(e.value)
  with pytest.raises(ValueError, match="dtype must be a floating type"):
    JointLimits.create(**base, dtype=jnp.int32)


def test_unlimited_slide_in_the_chain_is_named():
  xml = SLIDE_LEVER.format(top=1).replace('range="0 1"', 'limited="false"')
  with pytest.raises(ValueError, match=r"\['rail'\]"):
    Scene.from_mjcf(xml)


def test_closed_form_stop_arguments_are_checked():
  limits = JointLimits.create(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0)
  q, v = jnp.array([0.0]), jnp.array([1.2])
  for alpha in (0.0, -1.0, 2.0, np.nan):
    with pytest.raises(ValueError, match=r"alpha .* must be in \(0, 1\]"):
      jaxsafe.max_deceleration_command(limits, v, 0.002, alpha)
    with pytest.raises(ValueError, match="stop_profile: alpha"):
      jaxsafe.stop_profile(limits, q, v, 0.002, alpha)
  with pytest.raises(ValueError, match="max_deceleration_command: dt"):
    jaxsafe.max_deceleration_command(limits, v, -1.0)
  for steps in (-5, 2.5):
    with pytest.raises(ValueError, match="num_steps must be an integer"):
      jaxsafe.stop_trajectory(limits, q, v, 0.002, steps)
  lb, ub = jaxsafe.joint_command_bounds(limits, q, v, 0.002)
  for proposal in (jnp.array([1.0, 2.0]), jnp.asarray(1.0)):
    with pytest.raises(ValueError, match="command_or_stop: qdot, proposal, lb and ub"):
      jaxsafe.command_or_stop(limits, v, 0.002, proposal, lb, ub)
  # traced arguments still pass (the ASB checks make them a reason)
  jax.jit(lambda a: jaxsafe.max_deceleration_command(limits, v, 0.002, a))(0.5)
  validation.stop_arguments("x", jnp.float64(0.01), 1.0)


def test_describe_result_refuses_an_index_out_of_range():
  scene = Scene.from_mjcf(SLIDE_LEVER.format(top=1))
  limits = JointLimits.create(**WIDE)
  res = asb.asb_check(scene, limits, np.array([[0.0, 0.5]]), np.zeros((1, 2)), DT, 1.0, 0.0)
  assert jaxsafe.describe_result(scene, res, 0).startswith("safe"), \
      jaxsafe.describe_result(scene, res, 0)
  assert jaxsafe.describe_result(scene, res, -1) == jaxsafe.describe_result(scene, res, 0)
  for i in (1, 5, -2):
    with pytest.raises(IndexError, match="out of range for a batch of 1"):
      jaxsafe.describe_result(scene, res, i)


def test_controller_refuses_bad_active_joints_and_q_shapes():
  scene = Scene.from_mjcf(SLIDE_LEVER.format(top=1))
  limits = JointLimits.create(**WIDE)
  config = lambda joints: controller.ControllerConfig(mode="compatible", task="joint",
                                                      obstacles=False, active_joints=joints)
  for joints in ((-1,), (0, 0), (5,), (), ("swing",)):
    with pytest.raises(ValueError, match="active_joints must be distinct joint indices"):
      controller.make_controller(scene, limits, config(joints))
  ctrl = controller.make_controller(scene, limits, config((1,)))
  state = ctrl.init(jnp.zeros(2))
  with pytest.raises(ValueError, match=r"Controller.step: q must have shape \(2,\)"):
    ctrl.step(state, jnp.zeros(3), jnp.zeros(2), jnp.zeros(2))


def test_joint_function_scalars_and_options_are_named():
  """Review 4, F16: dt=1e300 raised OverflowError, dt=True was 1 s, use_envelope="no" was
  truthy, a q/qdot batch mismatch gave JAX's broadcasting error."""
  limits = JointLimits.create(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0, envelope=0.1)
  q, v = jnp.array([0.7]), jnp.array([1.2])
  with pytest.raises(ValueError, match=r"joint_command_bounds: dt = 1e\+300 s is too large"):
    jaxsafe.joint_command_bounds(limits, q, v, 1e300)
  with pytest.raises(ValueError, match="joint_command_bounds: dt must be a real number, got the bool"):
    jaxsafe.joint_command_bounds(limits, q, v, True)
  with pytest.raises(ValueError, match="estate_check: use_envelope must be True or False"):
    jaxsafe.estate_check(limits, q, v, use_envelope="no")
  flags = [jaxsafe.estate_check(limits, q, v, use_envelope=f).instant_safe
           for f in (False, 0, np.bool_(False), jnp.array(False))]   # flags, not strings
  assert len({bool(x[...]) for x in flags}) == 1
  with pytest.raises(ValueError, match=r"estate_check: the batch axes of q, qdot do not broadcast"):
    jaxsafe.estate_check(limits, jnp.zeros((4, 1)), jnp.zeros((3, 1)))
  assert jaxsafe.estate_check(limits, jnp.zeros((4, 1)), jnp.zeros((1, 1))).instant_safe.shape == (4,)
  lb, ub = jaxsafe.joint_command_bounds(limits, q, v, np.float32(0.002))   # numpy scalars pass
  traced = jax.jit(lambda d: jaxsafe.joint_command_bounds(limits, q, v, 0.002, deceleration=d))
  assert np.isnan(traced(2.0)[0]).all() and np.isfinite(traced(0.9)[0]).all()
