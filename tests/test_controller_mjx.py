"""The controller in MJX dynamics: velocity servos, execution error and the envelope e_j.

Experiment 1 (fold-up to the joint limits, compatible F_P', Sect. 5.2) on
first-order velocity servos of time constant TAU, stepped with ``mjx.step``
(4 substeps per period). Exact execution never passes the controller limits
(test_controller.py); here the servo's lag makes the robot pass them, by no
more than the envelope the analysis predicts (``tau v_max + a_max tau^2``,
:func:`jaxsafe.controller.servo.predicted_joint_envelope`), so with that
envelope the robot stays inside its physical limits, and without an envelope
(e_j = 0, the exact-execution analysis) it leaves them. The same for the
obstacle envelope e_c on experiment 3's plane
(:func:`jaxsafe.controller.servo.predicted_clearance_envelope`).
"""

import dataclasses

import numpy as np
import pytest

from jaxsafe.controller import StepReason
from jaxsafe.paper.experiments import experiment, run_experiment_mjx, trace_metrics
from jaxsafe.controller.servo import predicted_clearance_envelope, predicted_joint_envelope

TAU = 0.02       # servo time constant [s]
SUBSTEPS = 4
DURATION = 2.0   # the elbow reaches its limit at ~1.5 s


def _run(envelope):
  exp = experiment(1, "compatible", duration=DURATION)
  exp = dataclasses.replace(exp, limits=exp.limits.replace(
      envelope=np.full(exp.limits.n, envelope)))
  trace, tracking = run_experiment_mjx(exp, TAU, SUBSTEPS)
  return exp, trace_metrics(exp, trace), tracking


@pytest.fixture(scope="module")
def predicted():
  exp = experiment(1, "compatible")
  return float(np.max(np.asarray(predicted_joint_envelope(exp.limits, TAU))))


@pytest.mark.slow
def test_overshoot_stays_inside_the_predicted_envelope(predicted):
  exp, m, tracking = _run(predicted)
  print("predicted e_j", predicted, "overshoot past the controller limit",
        m["max_joint_limit_overshoot_rad"])
  assert np.abs(np.asarray(tracking.tracking_error)).max() > 1e-4  # execution error is real
  # the servo does carry the robot past the controller limit, by less than e_j
  assert 0.0 < m["max_joint_limit_overshoot_rad"] <= predicted
  assert m["max_physical_limit_overshoot_rad"] == 0.0
  # past the limit with the servo still moving, F_P' and F_A have no common
  # command: those steps (and only those) send the stop
  reason = np.asarray(tracking.info.reason)
  assert set(np.unique(reason)) <= {StepReason.OK, StepReason.INCOMPATIBLE_BOX}


@pytest.mark.slow
def test_a_too_small_envelope_is_left():
  exp, m, _ = _run(0.0)
  print("overshoot past the physical limit without envelope [rad]:",
        m["max_physical_limit_overshoot_rad"])
  assert m["max_physical_limit_overshoot_rad"] > 0.0


def _run_plane(clearance):
  # experiment 3's task with Algorithm 1 (no SAT): the stops end at e_c, the servo carries the
  # robot past it while braking
  exp = experiment(3, "alg1", duration=3.0)
  exp = dataclasses.replace(exp, config=exp.config.replace(clearance=clearance))
  trace, _ = run_experiment_mjx(exp, TAU, SUBSTEPS)
  return exp, trace_metrics(exp, trace)


@pytest.mark.slow
def test_obstacle_overshoot_stays_inside_the_predicted_envelope():
  """Sect. 5.1.2 for obstacles: the servo enters e_c by less than
  ``max_p Lp[p] . e_j`` (predicted_clearance_envelope) and never reaches the plane."""
  exp, m = _run_plane(0.05)
  predicted = predicted_clearance_envelope(exp.scene, exp.limits, TAU)
  print("predicted e_c", predicted, "entered e_c by", m["max_clearance_overshoot_m"])
  assert 0.0 < m["max_clearance_overshoot_m"] <= min(predicted, 0.05)
  assert m["collisions"] == 0 and m["min_distance_m"] > 0.0


@pytest.mark.slow
def test_obstacle_envelope_too_small_is_left():
  _, m = _run_plane(0.0)
  print("min distance without envelope [m]:", m["min_distance_m"])
  assert m["collisions"] > 0 and m["min_distance_m"] < 0.0
