"""The safe reactive controller in batched exact-execution closed loops (issue 13).

Random and adversarial joint-velocity commands (a policy to guard) from random
viable starts (at rest, inside the controller limits, clear of the plane by
more than e_c): Algorithms 1 and 2 never leave the joint limits, every executed
step's segment and the stop after it are certified clear of e_c by the ASB's
continuous-time check, and a step whose QP is not solved, or with a NaN, sends
exactly the stop. The naive mode in the same harness violates the limits.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsafe.controller import (ControllerConfig, StepReason, closed_loop_batch,
                                make_controller, segment_and_stop_check)
from jaxsafe.controller.control_law import CommandStatus
from jaxsafe.paper.campaign import (campaign_command, campaign_counts, campaign_params,
                                         viable_starts)
from jaxsafe.paper.experiments import experiment, run_experiment, trace_metrics
from jaxsafe.deceleration import max_deceleration_command
from jaxsafe.limits import JointLimits
from jaxsafe.scene import load_bundled_scene

JOINTS = ("j2_shoulder", "j3_elbow", "j5_pitch")
DT = 0.01
STEPS = 150
E_C = 0.05


@functools.lru_cache(maxsize=None)
def _scene():
  scene = load_bundled_scene("plane", joints=JOINTS)
  limits = JointLimits.create(scene.limits.q_min, scene.limits.q_max, 1.5, 1.0, envelope=0.1,
                              names=scene.joint_names)
  return scene, limits


def _harness(mode, batch=8):
  """The campaign's commands and starts (:mod:`jaxsafe.paper.campaign`), checked
  here by the test's own verdicts (the campaign's counts are tested against them)."""
  scene, limits = _scene()
  config = ControllerConfig(mode=mode, dt=DT, task="joint", clearance=E_C, damping=1e-6,
                            smooth_avoidance=(mode == "alg2"), alpha=0.9)
  controller = make_controller(scene, limits, config)
  q0 = viable_starts(scene, limits, E_C, batch)
  params = campaign_params(scene.n, batch, STEPS, seed=0)
  run = jax.jit(lambda q0, p: closed_loop_batch(controller, q0, jnp.zeros_like(q0),
                                                campaign_command, STEPS, p))
  return scene, limits, jax.block_until_ready(run(jnp.asarray(q0), params)), params


def _check_stop_rule(limits, trace, params):
  """Every step not OK sent (32) of the previous command; NaN steps are not OK."""
  qdot = np.asarray(trace.qdot)
  reason = np.asarray(trace.info.reason)
  stop = np.asarray(jax.vmap(jax.vmap(lambda v: max_deceleration_command(limits, v, DT)))(
      jnp.asarray(qdot[:, :-1])))
  not_ok = reason != StepReason.OK
  np.testing.assert_array_equal(qdot[:, 1:][not_ok], stop[not_ok])
  nan_step = np.asarray(params["nan_step"])
  assert np.all(reason[np.arange(len(nan_step)), nan_step] == StepReason.NON_FINITE)
  assert np.all(np.isfinite(qdot))


# Each mode compiles its own closed loop (minutes on 2 cores): Algorithm 2 runs in
# the slow set (CI: -m slow).
@pytest.mark.parametrize("mode", ["alg1", pytest.param("alg2", marks=pytest.mark.slow)])
def test_algorithms_are_safe_in_batched_closed_loop(mode):
  scene, limits, trace, params = _harness(mode)
  q = np.asarray(trace.q)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  assert np.all((q >= lo) & (q <= hi)), "joint-limit violation"
  _check_stop_rule(limits, trace, params)
  # Each executed segment q(k) -> q(k+1) and the stop after it: certified clear of e_c.
  n = scene.n
  seg_q = jnp.asarray(q[:, :-1].reshape(-1, n))
  seg_v = jnp.asarray(np.asarray(trace.qdot)[:, 1:].reshape(-1, n))
  check = jax.jit(jax.vmap(lambda a, b: segment_and_stop_check(scene, limits, a, b, DT, 1.0,
                                                               E_C)[0]))
  safe = np.asarray(check(seg_q, seg_v))
  assert safe.all(), f"{(~safe).sum()} executed segments not certified"
  # the adversarial episodes did push the ASB to act
  assert np.asarray(trace.info.sent_stop).sum() > len(params["nan_step"])
  # the campaign's counts (benchmarks/controller_campaign.py) agree with these checks
  # (same segments in the same order: reuse the verdicts above)
  counts = campaign_counts(limits, trace, params, DT, certify=lambda a, b: safe)
  assert counts["joint_limit_violations"] == 0 and counts["uncertified_segments"] == 0
  assert counts["not_ok_not_stop"] == 0 and counts["unsolved_qp"] == 0
  assert counts["nan_steps_caught"] == len(params["nan_step"])
  assert counts["stops_sent"] == int(np.asarray(trace.info.sent_stop).sum())


# The suite's time: compiles the naive closed loop (~12 s); CI runs it (-m slow).
@pytest.mark.slow
def test_naive_mode_violates_in_the_same_harness():
  scene, limits, trace, params = _harness("naive")
  q = np.asarray(trace.q)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  over = np.maximum(np.maximum(q - hi, lo - q), 0)
  assert over.max() > 0.05
  _check_stop_rule(limits, trace, params)
  counts = campaign_counts(limits, trace, params, DT)
  assert counts["joint_limit_violations"] == int(np.sum(np.any(over > 0, axis=-1))) > 0
  assert counts["max_joint_limit_overshoot_rad"] == over.max()


# compiles Algorithm 2's closed loop (~25 s on 2 cores); the rule itself is tested fast in
# test_constraints.py::test_reduced_deceleration_makes_the_gentler_stop_compatible
@pytest.mark.slow
def test_algorithm2_joint_limits_compatible_with_asb2():
  """Algorithm 2 folds up to the joint limits of experiment 1 without a take-over.

  F_P' is built for ASB2's reduced deceleration alpha (ControllerConfig.position_deceleration):
  built for the full one, every command at its edge has an ASB2 stop that overshoots
  the limit, and Algorithm 2 sends the stop at each step near the limit (chatter)."""
  exp = experiment(1, "alg2", duration=3.0)
  assert exp.config.position_deceleration == exp.config.alpha == 0.9
  trace = run_experiment(exp)
  m = trace_metrics(exp, trace)
  assert m["asb_takeovers"] == 0 and m["infeasible_steps"] == 0
  assert m["max_joint_limit_overshoot_rad"] == 0.0
  # a joint did reach its limit (the test is not a robot that stays away)
  q = np.asarray(trace.q)
  lo, hi = (np.asarray(x) for x in exp.limits.controller_position_limits())
  assert np.min(np.minimum(q - lo, hi - q)) < 1e-3


def test_position_deceleration_is_the_gentlest_checked_stop():
  config = ControllerConfig(mode="alg2", alpha=0.8, stop_alpha=0.9)
  assert config.position_deceleration == 0.8
  assert config.replace(mode="alg1").position_deceleration == 0.9
  assert config.replace(mode="compatible", stop_alpha=1.0).position_deceleration == 1.0


def test_algorithm2_has_the_sat_rows_by_default_with_distances_from_the_clearance():
  """Algorithm 2 as printed (35)-(36): F_C on unless switched off; d_s and d_i above e_c
  by the paper's experiment 3 offsets (e_c 0.05, d_s 0.07, d_i 0.15 m)."""
  from jaxsafe.controller.config import SAT_INFLUENCE_OFFSET, SAT_SECURITY_OFFSET
  paper = ControllerConfig(mode="alg2").resolved(0.05)
  assert paper.uses_smooth_rows and paper.smooth_avoidance is True
  assert paper.security_distance == pytest.approx(0.07) and paper.influence_distance == pytest.approx(0.15)
  other = ControllerConfig(mode="alg2").resolved(0.2)
  assert other.security_distance == pytest.approx(0.2 + SAT_SECURITY_OFFSET)
  assert other.influence_distance == pytest.approx(0.2 + SAT_INFLUENCE_OFFSET)
  given = ControllerConfig(mode="alg2", security_distance=0.3).resolved(0.1)
  assert given.security_distance == 0.3
  assert given.influence_distance == pytest.approx(0.3 + SAT_INFLUENCE_OFFSET - SAT_SECURITY_OFFSET)
  for config in (ControllerConfig(mode="alg1"), ControllerConfig(mode="alg2", obstacles=False),
                 ControllerConfig(mode="alg2", smooth_avoidance=False)):
    assert not config.uses_smooth_rows and config.resolved(0.05).smooth_avoidance is False
  with pytest.raises(ValueError, match="influence_distance d_i must exceed"):
    ControllerConfig(mode="alg2", influence_distance=0.1, security_distance=0.2)
  with pytest.raises(ValueError, match="smooth_avoidance must be True or False"):
    ControllerConfig(mode="alg2", smooth_avoidance="yes")
  # make_controller fills them in from the clearance it uses
  scene, limits = _scene()
  ctrl = make_controller(scene, limits, ControllerConfig(mode="alg2", dt=DT, task="joint",
                                                         clearance=0.08))
  assert ctrl.config.smooth_avoidance is True
  assert ctrl.config.security_distance == pytest.approx(0.08 + SAT_SECURITY_OFFSET)


@pytest.fixture(scope="module")
def alg2_controller():
  scene, limits = _scene()
  config = ControllerConfig(mode="alg2", dt=DT, task="joint", clearance=E_C, damping=1e-6,
                            alpha=0.9, asb_budget=8)
  ctrl = make_controller(scene, limits, config)
  q0 = jnp.asarray(viable_starts(scene, limits, E_C, 1)[0])
  desired = 0.8 * limits.v_max * jnp.sign(jnp.arange(scene.n) - 2.5)
  return scene, limits, config, ctrl, jax.jit(ctrl.step), q0, desired


def _params(ctrl, change):
  return ctrl.params.replace(**change)


def test_changed_parameters_do_not_recompile(alg2_controller):
  """ControllerParams are array leaves: one compiled Algorithm 2 step serves every dt, alpha,
  damping, clearance, SAT distance and limits; out-of-range traced values send the stop."""
  scene, limits, config, ctrl, step, q0, desired = alg2_controller
  state = ctrl.init(q0)
  slower = limits.replace(v_max=limits.v_max * 0.5, v_min=limits.v_min * 0.5)
  commands = []
  for change in (dict(), dict(dt=0.5 * DT), dict(alpha=0.7, stop_alpha=0.95),
                 dict(clearance=E_C + 0.01, security_distance=0.09), dict(limits=slower)):
    cmd, new_state = step(state, q0, jnp.zeros_like(q0), desired, _params(ctrl, change))
    assert int(new_state.info.reason) == StepReason.OK, change
    commands.append(np.asarray(cmd))
  assert step._cache_size() == 1
  # the parameters act: from rest the step is bounded by a_max dt, so half dt, half the command
  np.testing.assert_allclose(commands[1], 0.5 * commands[0], rtol=1e-9)
  assert np.max(np.abs(commands[0])) > 1e-3
  for bad in (dict(dt=-1.0), dict(alpha=1.5), dict(clearance=jnp.nan),
              dict(security_distance=E_C - 0.01)):
    cmd, new_state = step(state, q0, jnp.zeros_like(q0), desired, _params(ctrl, bad))
    assert int(new_state.info.reason) == StepReason.INVALID_PARAMETERS, bad
    assert np.all(np.asarray(cmd) == 0.0)     # the stop from rest
  assert step._cache_size() == 1
  with pytest.raises(ValueError, match="params must be a ControllerParams"):
    ctrl.step(state, q0, jnp.zeros_like(q0), desired, {"dt": 0.1})


@pytest.mark.parametrize("change, inside", [(dict(dt=0.5 * DT), False),
                                            (dict(damping=0.5, clearance=E_C + 0.01), True),
                                            (dict(limits="slower", stop_alpha=0.9), False)],
                         ids=str)
def test_changed_parameters_act_like_a_controller_made_with_them(change, inside):
  """The step with changed parameters gives the command of a controller made with them
  (compatible mode: the QP path; the ASB takes the same dt, alpha and e_c)."""
  scene, limits = _scene()
  config = ControllerConfig(mode="compatible", dt=DT, task="joint", clearance=E_C, damping=1e-6)
  ctrl = make_controller(scene, limits, config)
  q0 = jnp.asarray(viable_starts(scene, limits, E_C, 1)[0])
  qdot0 = 0.3 * limits.v_max * jnp.cos(jnp.arange(scene.n))
  # inside the box (the damping acts) or far outside (the box, i.e. dt and the limits, acts)
  desired = qdot0 + (0.002 if inside else 2.0) * jnp.sign(jnp.arange(scene.n) - 2.5)
  change = dict(change)
  if change.get("limits") == "slower":
    change["limits"] = limits.replace(a_max=limits.a_max * 0.5, a_min=limits.a_min * 0.5)
  cmd, _ = ctrl.step(ctrl.init(q0, qdot0), q0, qdot0, desired, _params(ctrl, change))
  made = dict(change)
  made_limits = made.pop("limits", limits)
  reference = make_controller(scene, made_limits, config.replace(**made))
  ref_cmd, _ = reference.step(reference.init(q0, qdot0), q0, qdot0, desired)
  np.testing.assert_allclose(np.asarray(cmd), np.asarray(ref_cmd), rtol=1e-12, atol=1e-14)
  base, _ = ctrl.step(ctrl.init(q0, qdot0), q0, qdot0, desired)
  assert np.max(np.abs(np.asarray(base) - np.asarray(cmd))) > 1e-6   # it changed something


def test_sat_security_distance_must_exceed_the_clearance():
  scene, limits = _scene()
  config = ControllerConfig(mode="alg2", dt=DT, task="joint", clearance=0.1,
                            smooth_avoidance=True, security_distance=0.07)
  with pytest.raises(ValueError, match="security_distance d_s = 0.07 m must exceed the clearance"):
    make_controller(scene, limits, config)


def test_experiment1_overshoot_naive_vs_compatible():
  # the elbow crosses its limit near its velocity limit at ~1.5 s; its stop ends before 3 s
  naive = experiment(1, "naive", duration=3.0)
  m_naive = trace_metrics(naive, run_experiment(naive))
  # the paper: up to 1.5^2 / (2 * 2) = 0.5625 rad past the limit with naive F_P
  assert 0.55 < m_naive["max_joint_limit_overshoot_rad"] <= 0.5625
  compatible = experiment(1, "compatible", duration=3.0)
  m_comp = trace_metrics(compatible, run_experiment(compatible))
  assert m_comp["max_joint_limit_overshoot_rad"] == 0.0
  assert m_comp["infeasible_steps"] == 0


@functools.lru_cache(maxsize=None)
def _experiment3(mode, smooth_policy, duration=3.0):
  # the arrival on the plane ends at ~1.6 s, the slide along it follows
  exp = experiment(3, mode, duration=duration, smooth_policy=smooth_policy)
  trace = run_experiment(exp)
  return exp, trace, trace_metrics(exp, trace)


def test_experiment3_sat_never_enters_the_envelope():
  """Sect. 5.4: Algorithm 2 with SAT never enters e_c (area III); the SAT shapes
  the arrival and the robot settles at d_s while it slides, without ASB take-overs."""
  exp, trace, m = _experiment3("alg2", "relax", duration=2.4)
  c = exp.config
  assert m["collisions"] == 0 and m["envelope_entries"] == 0
  assert c.clearance < c.security_distance - 0.015
  assert m["min_distance_m"] >= c.security_distance - 1e-3
  assert m["asb_takeovers"] == 0 and m["infeasible_steps"] == 0
  status = np.asarray(trace.info.command_status)
  # the arrival is faster than the SAT allows: its rows were loosened, then held as given
  assert np.sum(status == CommandStatus.SOLVED_WITH_RELAXED_SMOOTH_ROWS) > 10
  distance = m["_distance"][:-1]
  used = np.asarray(trace.info.smooth_rows_used)
  assert np.all(used[distance <= c.influence_distance])
  assert np.any(np.asarray(trace.info.active_smooth_rows).any(axis=1))


@pytest.mark.slow
def test_experiment3_chatter_alg2_against_alg1_and_dropped_sat():
  """On the same task, Algorithm 1 and Algorithm 2 with the SAT dropped as printed reach
  e_c and then send the stop at most steps (chatter / deadlock); the loosened SAT does not."""
  _, _, relaxed = _experiment3("alg2", "relax")
  for mode, policy in (("alg1", "relax"), ("alg2", "drop")):
    exp, _, m = _experiment3(mode, policy)
    assert m["collisions"] == 0 and m["envelope_entries"] == 0       # safe, but at e_c
    assert m["min_distance_m"] < exp.config.clearance + 1e-3
    assert m["chatter"]["asb_takeovers_per_s"] > 50.0
    assert m["chatter"]["asb_takeovers_per_s"] > 20 * relaxed["chatter"]["asb_takeovers_per_s"] + 50
  _, _, dropped = _experiment3("alg2", "drop")
  assert dropped["chatter"]["task_stop_switches_per_s"] > 50.0
  assert relaxed["chatter"]["task_stop_switches_per_s"] == 0.0


# ------------------------------------------------------------- review 4 (inputs): F14
@pytest.mark.parametrize("change, words", [
    (dict(dt=np.inf), "dt must be a finite number > 0"),
    (dict(dt="0.002"), "dt must be a real"),
    (dict(dt=np.array([0.1, 0.2])), r"dt must have shape \(\)"),
    (dict(damping=-1.0), "damping must be a finite number >= 0"),
    (dict(damping=np.nan), "damping must be a finite number >= 0"),
    (dict(clearance=-0.1), "clearance must be a finite number >= 0"),
    (dict(asb_budget=0), "asb_budget must be an integer >= 1"),
    (dict(asb_budget=10**12), "asb_budget must be an integer <= 2147483647"),
    (dict(exact_per_group=-1), "exact_per_group must be an integer >= 0"),
    (dict(qp_max_iter=-1), "qp_max_iter must be an integer >= 0"),
    (dict(asb_mode="bogus"), "asb_mode must be one of 'certified', 'sampled'"),
    (dict(past_limit="bogus"), "past_limit must be one of"),
    (dict(position="bogus"), "position must be one of"),
    (dict(smooth_gain=-1.0), "smooth_gain must be a finite number >= 0"),
    (dict(smooth_gain=np.nan), "smooth_gain must be a finite number >= 0"),
    (dict(security_distance=-1.0), "security_distance must be a finite number >= 0"),
    (dict(obstacles="no"), "obstacles must be True or False"),
    (dict(active_joints=(True,)), "active_joints must be distinct joint indices"),
])
def test_config_fields_are_validated_by_name(change, words):
  """F14: these were accepted, then failed on the first trace naming an internal function
  (or never: smooth_gain = NaN, clearance < 0 in the compatible mode)."""
  with pytest.raises(ValueError, match="ControllerConfig: " + words):
    ControllerConfig(**change)


def test_make_controller_and_init_check_their_arguments():
  scene, limits = _scene()
  with pytest.raises(ValueError, match="make_controller: config must be a ControllerConfig"):
    make_controller(scene, limits, None)
  ctrl = make_controller(scene, limits, ControllerConfig(mode="compatible", dt=np.float32(DT)))
  for q0 in (0.0, np.zeros(scene.n + 1), np.zeros((2, scene.n))):
    with pytest.raises(ValueError, match=rf"Controller.init: q0 must have shape \({scene.n},\)"):
      ctrl.init(q0)
  with pytest.raises(ValueError, match="Controller.init: q0 must be a real"):
    ctrl.init(np.zeros(scene.n) + 0j)
  assert ctrl.init(np.zeros(scene.n, np.float32)).stop_q.shape == (scene.n,)
  # valid forms stay valid (red-team review 5): limits from the plain constructor
  # (names=()), active_joints as a list / range / numpy array (stored as a tuple)
  plain = JointLimits(*(getattr(limits, f) for f in
                        ("q_min", "q_max", "v_min", "v_max", "a_min", "a_max", "envelope")))
  assert plain.names == ()
  for active in ([0, np.int64(1)], range(2), np.array([0, 1])):
    config = ControllerConfig(mode="compatible", dt=DT, active_joints=active)
    assert config.active_joints == (0, 1) and hash(config)
    assert make_controller(scene, plain, config).init(np.zeros(scene.n)).stop_q.shape == (scene.n,)
