"""The controller with the torque-checked ASB (ControllerConfig.torque_limits, issue 34):
on the heavy-payload arm the plain Algorithm 1 sends commands whose reserve stop the
motors cannot make (a dense MuJoCo C evaluation of that stop says so); the torque-aware
one sends the stop instead, reason TORQUE_LIMIT, and only ever keeps stops C finds
executable."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsafe.asb.check import stop_horizon_steps
from jaxsafe.asb.torque import scene_torque_limits
from jaxsafe.controller import ControllerConfig, StepReason, make_controller
from jaxsafe.deceleration import max_deceleration_command
from jaxsafe.dynamics.limits import TorqueLimits
from jaxsafe.scene import Scene, models_dir
from test_torque import dense_reference, payload_arm_xml

DT = 0.01
JOINTS = ["j2_shoulder", "j3_elbow"]   # the others held out, at qpos0


def _steps(controller, q, v):
  """One step from each state, the desired joint velocity its own (hold the speed)."""
  def one(q0, v0):
    state = controller.init(q0, v0)
    _, new = controller.step(state, q0, v0, v0)
    return new.info
  return jax.tree_util.tree_map(np.asarray, jax.jit(jax.vmap(one))(q, v))


@pytest.mark.slow
def test_torque_aware_controller_keeps_only_stops_the_motors_can_make():
  scene = Scene.from_mjcf(payload_arm_xml(), joints=JOINTS)
  limits = scene.limits
  tl = scene_torque_limits(scene)
  plain = ControllerConfig(mode="alg1", dt=DT, task="joint", damping=1e-6)
  aware = plain.replace(torque_limits="model", torque_steps_per_box=2)
  rng = np.random.default_rng(7)
  B = 32
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  q = rng.uniform(lo + 0.1, hi - 0.1, (B, 2))
  v = rng.uniform(-0.95, 0.95, (B, 2)) * np.asarray(limits.v_max)
  a = _steps(make_controller(scene, limits, plain), q, v)
  b = _steps(make_controller(scene, limits, aware), q, v)
  # the same QP: the same candidates
  np.testing.assert_array_equal(a.candidate, b.candidate)
  n_steps = stop_horizon_steps(limits, DT)
  tmax, tmin = np.asarray(tl.tau_max), np.asarray(tl.tau_min)
  c_margin = np.full(B, -np.inf)
  for i in range(B):
    if np.all(np.isfinite(a.candidate[i])):   # the reserve stop from sigma(k+1)
      cand = a.candidate[i]
      rlo, rhi = dense_reference(scene, limits, q[i] + DT * cand, cand, DT, n_steps, points=3)
      c_margin[i] = np.min(np.minimum(tmax - rhi, rlo - tmin) / tmax)
  c_ok = c_margin >= 0
  sent_a = a.reason == StepReason.OK
  sent_b = b.reason == StepReason.OK
  # the plain controller sends candidates whose reserve stop the motors cannot make ...
  assert np.sum(sent_a & ~c_ok) >= 2
  # ... the torque-aware one never does (the safety property), and says why
  assert not np.any(sent_b & ~c_ok)
  assert np.all(b.reason[sent_a & ~c_ok] == StepReason.TORQUE_LIMIT)
  assert np.all(b.asb_took_over[sent_a & ~c_ok]) and np.all(b.sent_stop[sent_a & ~c_ok])
  # what it sends instead is the stop (32) of the command last sent
  stop = np.asarray(jax.vmap(lambda w: max_deceleration_command(limits, w, DT))(v))
  rejected = b.reason == StepReason.TORQUE_LIMIT
  np.testing.assert_allclose(b.command[rejected], stop[rejected], rtol=0, atol=1e-12)
  # not needlessly strict: a stop clear by 3 % of the range is kept
  clear = sent_a & (c_margin > 0.03)
  assert clear.sum() >= 2 and np.all(sent_b[clear])
  # torque limits only take away: every other verdict is the plain one's
  same = ~rejected
  np.testing.assert_array_equal(a.reason[same], b.reason[same])


def test_torque_limits_option_is_checked_by_name():
  with pytest.raises(ValueError, match="needs mode 'alg1' or 'alg2', got mode='compatible'"):
    ControllerConfig(mode="compatible", torque_limits="model")
  with pytest.raises(ValueError, match="tau_max = -2.0 must be > 0"):
    ControllerConfig(torque_limits=[1.0, -2.0])
  with pytest.raises(ValueError, match="torque_limits must be None, 'model'"):
    ControllerConfig(torque_limits="motors")
  with pytest.raises(ValueError, match="torque_steps_per_box"):
    ControllerConfig(torque_limits="model", torque_steps_per_box=0)
  # hashable (a static jit argument) in every form
  tl = TorqueLimits.create([10.0, 20.0], tau_min=[-5.0, -20.0])
  for spec in ("model", [10.0, 20.0], 7.0, tl):
    hash(ControllerConfig(torque_limits=spec))
  assert ControllerConfig(torque_limits=tl).torque_limits == ((-5.0, -20.0), (10.0, 20.0))
  bare = Scene.from_mjcf(f"{models_dir()}/arm6.xml", joints=JOINTS)
  with pytest.raises(ValueError, match=r"no torque limit for joints \['j2_shoulder', 'j3_elbow'\]"):
    make_controller(bare, bare.limits, ControllerConfig(task="joint", torque_limits="model"))
  with pytest.raises(ValueError, match="3 tau_max values for the 2 joints"):
    make_controller(bare, bare.limits, ControllerConfig(task="joint", torque_limits=[1, 2, 3]))
  with pytest.raises(ValueError, match="limits of 1 joints, the scene has 2"):
    make_controller(bare, bare.limits, ControllerConfig(
        task="joint", torque_limits=TorqueLimits.create([1.0])))
