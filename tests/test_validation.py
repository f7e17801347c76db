"""Issue 12: every public entry point checks its arguments before any work.

Each bad argument raises a ValueError naming it, the expected and the received
value, BEFORE tracing: the kernels behind the checks are replaced by functions
that fail when reached, so a test passes only if the check comes first.
Integer arrays are accepted (cast to float downstream); complex, object and
string arrays are refused. Traced values pass the checks (only their shapes
and dtypes are known) and become in-graph reasons (tests/test_asb.py).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsafe import asb, qp, validation
from jaxsafe.asb import check as asb_check_module
from jaxsafe.limits import JointLimits
from jaxsafe.qp import layer as qp_layer
from jaxsafe.scene import Scene
from jaxsafe.scene import clearance as scene_clearance
from jaxsafe.scene import kinematics as scene_kinematics
from jaxsafe.sweep import grid as grid_module
from jaxsafe.sweep import sweep_grid, sweep_joint

XML = """
<mujoco>
  <worldbody>
    <geom name="post" type="sphere" size="0.05" pos="0 0.8 0"/>
    <body name="link">
      <joint name="swing" axis="0 0 1" range="-3 3"/>
      <geom name="rod" type="capsule" size="0.01" fromto="0.1 0 0 1 0 0"/>
      <body name="tip" pos="1 0 0">
        <joint name="bend" axis="0 0 1" range="-2 2"/>
        <geom name="tip_rod" type="capsule" size="0.01" fromto="0.05 0 0 0.5 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def _unreachable(*args, **kwargs):
  raise AssertionError("the work started before the arguments were checked")


@pytest.fixture(scope="module")
def scene():
  return Scene.from_mjcf(XML)


@pytest.fixture(scope="module")
def limits():
  return JointLimits.create(q_min=[-3.0, -2.0], q_max=[3.0, 2.0], v_max=1.0, a_max=2.0,
                            names=["swing", "bend"], dtype=jnp.float64)


@pytest.fixture
def no_work(monkeypatch):
  for module, names in (
      (scene_clearance, ("distances", "pair_distance_values", "screened_distance_values",
                         "clearance_values", "obstacle_rows", "body_clearances",
                         "obstacle_constraints")),
      (scene_kinematics, ("mjx_kinematics", "robot_kinematics")),
      (asb_check_module, ("prepare_candidate",)),
      (qp_layer, ("_solve",)),
      (grid_module, ("_cells",)),
  ):
    for name in names:
      monkeypatch.setattr(module, name, _unreachable)


SCENE_METHODS = ("kinematics", "robot_kinematics", "distances", "pair_distance_values",
                 "screened_distance_values", "clearance_values", "obstacle_rows",
                 "body_clearances")


@pytest.mark.parametrize("method", SCENE_METHODS + ("obstacle_constraints",))
@pytest.mark.parametrize("q, words", [
    (np.full(1, 0.7), ("q must have shape (2,)", "got (1,)", "swing")),   # no broadcast
    (np.zeros(3), ("got (3,)",)),
    (np.zeros((4, 2)), ("got (4, 2)",)),
    (np.zeros(2, complex), ("q must be a real", "complex")),
    (np.array(["a", "b"]), ("q must be a real",)),
])
def test_scene_methods_refuse_wrong_q(scene, no_work, method, q, words):
  args = (q, 0.01) if method == "obstacle_constraints" else (q,)
  with pytest.raises(ValueError) as e:
    getattr(scene, method)(*args)
  for word in words:
    assert word in str(e.value)
  assert f"Scene.{method}" in str(e.value)


@pytest.mark.parametrize("kwargs, words", [
    (dict(dt=0.0), ("dt", "> 0", "0.0")),
    (dict(dt=np.nan), ("dt",)),
    (dict(dt=0.01, clearance=-0.1), ("clearance", ">= 0", "-0.1")),
    (dict(dt=0.01, exact_per_group=-1), ("exact_per_group",)),
])
def test_obstacle_constraints_refuse_bad_scalars(scene, no_work, kwargs, words):
  with pytest.raises(ValueError) as e:
    scene.obstacle_constraints(np.zeros(2), **kwargs)
  assert all(w in str(e.value) for w in words), str(e.value)


GOOD = dict(dt=0.002, alpha=1.0, clearance=0.0)


@pytest.mark.parametrize("change, words", [
    (dict(q=np.zeros((3, 1))), ("q must have shape (B, 2)", "got (3, 1)")),
    (dict(q=np.zeros(2)), ("q must have shape (B, 2)", "got (2,)")),
    (dict(qdot=np.zeros((4, 2))), ("shapes differ",)),
    (dict(qdot=np.zeros((3, 2), complex)), ("qdot must be a real",)),
    (dict(dt=0.0), ("dt must be a finite number > 0", "0.0")),
    (dict(dt=-1.0), ("dt",)),
    (dict(dt=np.inf), ("dt",)),
    (dict(dt=np.zeros(2)), ("dt must have shape ()",)),
    (dict(alpha=0.0), ("alpha must be a finite number in (0, 1]", "0.0")),
    (dict(alpha=1.5), ("alpha", "1.5")),
    (dict(clearance=-0.01), ("clearance must be a finite number >= 0",)),
    (dict(budget=0), ("budget must be an integer >= 1", "0")),
    (dict(budget=2.5), ("budget must be an integer",)),
    (dict(num_steps=0), ("num_steps",)),
    (dict(slots=0), ("slots",)),
    (dict(phases=3), ("phases must be an integer <= 2", "3")),
    (dict(phases=0), ("phases",)),
    (dict(advance=2.0), ("advance",)),
    (dict(tolerance=-1e-3), ("tolerance",)),
    (dict(exact_per_group=-1), ("exact_per_group",)),
    (dict(mode="bogus"), ("mode",)),
])
def test_asb_check_refuses_bad_arguments_before_tracing(scene, limits, no_work, change, words):
  args = dict(q=np.zeros((3, 2)), qdot=np.zeros((3, 2)), **GOOD)
  args.update(change)
  pos = [args.pop(k) for k in ("q", "qdot", "dt", "alpha", "clearance")]
  with pytest.raises(ValueError) as e:
    asb.asb_check(scene, limits, *pos, **args)
  assert all(w in str(e.value) for w in words), str(e.value)
  assert "asb_check" in str(e.value) or "mode" in str(e.value)


def test_asb_check_one_and_both_stops_refuse_bad_arguments(scene, limits, no_work):
  with pytest.raises(ValueError, match=r"asb_check_one: q must have shape \(2,\)"):
    asb.asb_check_one(scene, limits, np.zeros(1), np.zeros(1), 0.002)
  with pytest.raises(ValueError, match="asb_check_one: alpha"):
    asb.asb_check_one(scene, limits, np.zeros(2), np.zeros(2), 0.002, alpha=-1.0)
  with pytest.raises(ValueError, match="asb1_and_asb2_check: alpha"):
    asb.asb1_and_asb2_check(scene, limits, np.zeros((1, 2)), np.zeros((1, 2)), 0.002, 0.0)
  one = JointLimits.create(q_min=[-1.0], q_max=[1.0], v_max=1.0, a_max=1.0)
  with pytest.raises(ValueError, match="limits have 1 joints, the scene has 2"):
    asb.asb_check(scene, one, np.zeros((1, 2)), np.zeros((1, 2)), 0.002)


@pytest.mark.parametrize("call, words", [
    (lambda: qp.solve_qp(np.eye(2, dtype=complex), np.zeros(2)), ("solve_qp: P must be a real",)),
    (lambda: qp.solve_qp(np.eye(2), np.zeros(2), max_iter=-1), ("max_iter must be an integer >= 0",)),
    (lambda: qp.solve_qp(np.eye(2), np.zeros(2), tol=-1.0), ("tol",)),
    (lambda: qp.solve_qp(np.eye(2), np.zeros(2), kkt_tol=np.nan), ("kkt_tol",)),
    (lambda: qp.solve_qp(np.eye(2), np.zeros(2), kkt_tol=10.0), ("kkt_tol", "0.1")),
    (lambda: qp.solve_qp(np.eye(2), np.zeros(2), G=np.zeros((1, 2), object), h=np.zeros(1)),
     ("G must be a real",)),
    (lambda: qp.solve_least_squares(np.eye(2), np.zeros(2), damping=-1.0),
     ("solve_least_squares: damping must be a finite number >= 0",)),
    (lambda: qp.solve_least_squares(np.eye(2), np.zeros(2, complex)),
     ("solve_least_squares: b must be a real",)),
])
def test_qp_refuses_bad_arguments_before_tracing(no_work, call, words):
  with pytest.raises(ValueError) as e:
    call()
  assert all(w in str(e.value) for w in words), str(e.value)


def test_sweeps_refuse_bad_arguments_before_compiling(no_work):
  one = JointLimits.create(q_min=[-1.0], q_max=[1.0], v_max=1.0, a_max=1.0)
  with pytest.raises(ValueError, match="dt must be a finite number > 0"):
    sweep_joint(one, 0.0, 10, 10)
  with pytest.raises(ValueError, match="rows_per_chunk must be an integer >= 1"):
    sweep_joint(one, 0.01, 10, 10, rows_per_chunk=0)
  with pytest.raises(ValueError, match="q_grid must have at least 2 points"):
    sweep_joint(one, 0.01, 1, 10)
  with pytest.raises(ValueError, match="v_grid has non-finite"):
    sweep_joint(one, 0.01, 5, [0.0, np.nan])
  with pytest.raises(ValueError, match="maps one joint"):
    sweep_joint(JointLimits.create([-1.0, -1.0], [1.0, 1.0], 1.0, 1.0), 0.01, 5, 5)
  with pytest.raises(ValueError, match="sweep_grid: rows_per_chunk"):
    sweep_grid(lambda c, x: x, [np.zeros(3)], rows_per_chunk=0)
  with pytest.raises(ValueError, match="sweep_grid: kernel must be callable"):
    sweep_grid(None, [np.zeros(3)])
  with pytest.raises(ValueError, match="sweep_grid: axes"):
    sweep_grid(lambda c, x: x, [np.zeros((2, 2))])


def test_checks_accept_integers_and_let_traced_values_through():
  validation.real_array("q", np.arange(3), (3,))             # integers are cast downstream
  validation.real_scalar("dt", 1, low=0.0, low_open=True)
  with pytest.raises(ValueError, match="flag must be an integer"):
    validation.integer("flag", True)

  @jax.jit
  def traced(alpha):
    validation.real_scalar("alpha", alpha, low=0.0, high=1.0, low_open=True)  # no value yet
    assert validation.is_traced(alpha) and not validation.is_concrete(alpha)
    return alpha
  assert float(traced(5.0)) == 5.0
  assert validation.is_concrete(np.ones(2)) and not validation.is_traced(np.ones(2))
  with pytest.raises(ValueError, match=r"alpha must have shape \(\)"):
    jax.jit(lambda a: validation.real_scalar("alpha", a))(jnp.ones(2))


def test_more_entry_points_name_their_bad_arguments(scene, limits):
  """Found by an adversarial review: each bad argument named, lists accepted as arrays."""
  with pytest.raises(ValueError, match="joints must be a list of joint names, got 'swing'"):
    Scene.from_mjcf(XML, joints="swing")     # a string is not iterated letter by letter
  with pytest.raises(ValueError, match="joints is empty"):
    Scene.from_mjcf(XML, joints=[])
  with pytest.raises(ValueError, match="random_candidates: batch must be an integer >= 0"):
    asb.random_candidates(scene, limits, -1)
  with pytest.raises(ValueError, match=r"solve_qp: P has shape \(0, 0\): at least one variable"):
    qp.solve_qp(np.zeros((0, 0)), np.zeros(0))
  res = asb.asb_check(scene, limits, [[0.0, 0.0]], [[0.0, 0.0]], 0.01, 1.0, 0.0, mode="sampled",
                      num_steps=2)                                # nested lists are arrays
  assert res.reason.shape == (1,)


# ----------------------------------------------- review 4 (inputs): F05, F11, F12, F15, F16
@pytest.mark.parametrize("call, words", [
    (lambda s, L: asb.asb_check(s, L, np.zeros((1, 2)), np.zeros((1, 2)), 0.01, budget=10**12),
     "asb_check: budget must be an integer <= 2147483647"),
    (lambda s, L: asb.asb_check(s, L, np.zeros((1, 2)), np.zeros((1, 2)), 0.01, slots=2**31),
     "asb_check: slots must be an integer <= 2147483647"),
    (lambda s, L: asb.asb_check(s, L, np.zeros((1, 2)), np.zeros((1, 2)), 0.01, mode="sampled",
                                num_steps=2**40), "num_steps must be an integer <= 2147483647"),
    (lambda s, L: asb.asb_check(s, L, np.zeros((1, 2)), np.zeros((1, 2)), 0.01,
                                exact_per_group=2**32), "exact_per_group must be an integer <="),
    (lambda s, L: qp.solve_qp(np.eye(1), np.ones(1), max_outer=10**12),
     "solve_qp: max_outer must be an integer <= 2147483646"),
    (lambda s, L: qp.solve_qp(np.eye(1), np.ones(1), max_iter=2**31),
     "solve_qp: max_iter must be an integer <= 2147483647"),
    (lambda s, L: s.body_clearances(np.zeros(2), exact_per_group=2**31),
     "Scene.body_clearances: exact_per_group must be an integer <="),
])
def test_int32_options_are_bounded_before_tracing(scene, limits, no_work, call, words):
  """F05: 10**12 used to pass, then wrap around in int32 (nothing decided, no error)."""
  with pytest.raises(ValueError, match=words):
    call(scene, limits)


def test_asb_check_refuses_an_empty_batch_and_float32_underflow(scene, limits, no_work):
  """F12: B = 0 failed after tracing in a gather; F15: dt = 1e-50 is 0 in float32."""
  with pytest.raises(ValueError, match=r"asb_check: q and qdot hold no candidate \(batch size B = 0\)"):
    asb.asb_check(scene, limits, np.zeros((0, 2)), np.zeros((0, 2)), 0.01)
  L32 = limits.astype(jnp.float32)
  with pytest.raises(ValueError, match=r"asb_check: dt = 1e-50 is 0.0 in float32"):
    asb.asb_check(scene, L32, np.zeros((1, 2)), np.zeros((1, 2)), 1e-50)
  with pytest.raises(ValueError, match="asb_check: dt must be a real number, got the bool"):
    asb.asb_check(scene, limits, np.zeros((1, 2)), np.zeros((1, 2)), True)


def _fake_result(B, pair=-1, joint=-1, reason=asb.Reason.SAFE):
  i = lambda v: np.full(B, v, np.int32)
  f = lambda v: np.full(B, v, float)
  return asb.AsbResult(safe=np.full(B, reason == asb.Reason.SAFE), reason=i(int(reason)),
                       violation_time=f(np.inf), violation_pair=i(pair), violation_joint=i(joint),
                       certified_until=f(1.0), min_distance=f(0.1), min_distance_pair=i(pair),
                       min_margin=f(0.1), min_margin_pair=i(pair), stop_time=f(0.5),
                       evaluations=i(3), undecided_pair=i(-1), undecided_time=f(np.inf))


def test_describe_result_checks_the_scene_the_index_and_the_type(scene):
  """F11/F16: another scene's pair index, a non-integer index, BothStopsResult, None."""
  P = scene.num_pairs
  ok = _fake_result(2, pair=P - 1, reason=asb.Reason.INITIAL_COLLISION)
  assert "initial_collision of" in asb.describe_result(scene, ok, 1)
  assert asb.describe_result(scene, ok, np.int64(0)) == asb.describe_result(scene, ok, -2)
  with pytest.raises(ValueError, match=rf"violation_pair holds {P}, but the scene has {P} pairs"):
    asb.describe_result(scene, _fake_result(2, pair=P, reason=asb.Reason.COLLISION), 0)
  with pytest.raises(ValueError, match="violation_joint holds 5, but the scene has 2 joints"):
    asb.describe_result(scene, _fake_result(2, joint=5, reason=asb.Reason.POSITION_LIMIT), 0)
  for i in (1.5, "0", True):
    with pytest.raises(ValueError, match="candidate index i must be an integer"):
      asb.describe_result(scene, ok, i)
  with pytest.raises(IndexError, match="out of range for a batch of 2"):
    asb.describe_result(scene, ok, 2)
  both = asb.BothStopsResult(ok, _fake_result(2), np.zeros(2, bool))
  text = asb.describe_result(scene, both, 0)
  assert text.startswith("not safe: ASB1") and "ASB2 (scaled) safe" in text
  for f in (asb.summarize_results, asb.reason_counts):
    with pytest.raises(ValueError, match="result must be an AsbResult"):
      f(None)


def test_slice_helpers_name_bad_joint_indices_and_arrays():
  """F16: 1.5 / True / a name without names, a short qdot, an overflowing direction."""
  from jaxsafe.sweep.arm import slices as arm_slice
  names = ("a", "b", "c")
  for i in (1.5, True, "b"):
    with pytest.raises(ValueError, match="joint_phase_slice: joint i must be an integer"):
      arm_slice.joint_phase_slice(np.zeros(3), i)
  assert arm_slice.joint_phase_slice(np.zeros(3), "b", names=names).axis_labels[0] == "q of b [rad]"
  with pytest.raises(ValueError, match="joint_phase_slice: joint i = 'x' is not one of"):
    arm_slice.joint_phase_slice(np.zeros(3), "x", names=names)
  with pytest.raises(ValueError, match=r"joint_phase_slice: qdot must have shape \(3,\)"):
    arm_slice.joint_phase_slice(np.zeros(3), 1, qdot=np.zeros(2))
  with pytest.raises(ValueError, match="names has 1 entries for 3 joints"):
    arm_slice.joint_pair_slice(np.zeros(3), 0, 1, names=("a",))
  sl = arm_slice.direction_speed_slice(np.zeros(3), 0, np.full(3, 1e300))
  np.testing.assert_allclose(sl.directions[1, 3:], np.full(3, 3 ** -0.5))


def test_scalar_checks_refuse_bools_and_check_the_cast():
  with pytest.raises(ValueError, match="x: dt must be a real number, got the bool True"):
    validation.real_scalar("dt", True, "x", low=0.0, low_open=True)
  with pytest.raises(ValueError, match="dt = 1e-50 is 0.0 in float32"):
    validation.real_scalar("dt", 1e-50, "x", low=0.0, low_open=True, dtype=jnp.float32)
  with pytest.raises(ValueError, match="x: dt = 1e[+]300 s is too large"):
    validation.control_period("x", 1e300)
  validation.real_scalar("dt", np.float32(0.002), "x", low=0.0, low_open=True, dtype=jnp.float32)
  assert validation.control_period("x", jnp.asarray(0.002)) is not None
  assert np.isnan(jax.jit(lambda d: validation.control_period("x", d))(-1.0))


def test_one_range_per_number_in_api_cli_and_traced_parameters():
  """dt, alpha and clearance: the API's check (asb.check_arguments' rule), the CLI's
  option check and the controller's traced ControllerParams.valid accept exactly the
  same values (jaxsafe.validation.RANGES, one home)."""
  import jax.numpy as jnp
  from jaxsafe import validation
  from jaxsafe.cli.common import InputError, check_range_option
  probes = {"dt": [-1.0, 0.0, 1e-9, 0.002, 1e3, float("inf"), float("nan")],
            "alpha": [-0.5, 0.0, 1e-6, 0.5, 1.0, 1.0 + 1e-9, float("nan")],
            "clearance": [-1e-9, 0.0, 0.05, 10.0, float("inf")]}
  for name, values in probes.items():
    for v in values:
      try:
        validation.in_range(name, v, "probe")
        api = True
      except ValueError:
        api = False
      try:
        check_range_option("--" + name, v, name)
        cli = True
      except InputError:
        cli = False
      traced = bool(validation.RANGES[name].contains(jnp.asarray(v)))
      assert api == cli == traced, (name, v, api, cli, traced)
  # and the controller's step reads the same table
  from jaxsafe.limits import JointLimits
  from jaxsafe.controller.step import ControllerParams
  lim = JointLimits.create(q_min=-1.0, q_max=1.0, v_max=1.0, a_max=1.0)
  base = ControllerParams(lim, *(jnp.asarray(x) for x in (0.01, 1.0, 0.9, 0.0, 0.1, 0.3, 0.2, 0.1)))
  assert bool(base.valid(False))
  assert not bool(base.replace(alpha=1.0 + 1e-6).valid(False))
  assert not bool(base.replace(dt=0.0).valid(False))
  assert not bool(base.replace(clearance=-1e-3).valid(False))
  assert bool(base.replace(clearance=0.0).valid(False))
