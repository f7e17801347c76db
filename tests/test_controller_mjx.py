"""The controller in MJX dynamics: velocity servos, execution error and the envelope e_j.

Experiment 1 (fold-up to the joint limits, compatible F_P', Sect. 5.2) on
first-order velocity servos of time constant TAU, stepped with ``mjx.step``
(4 substeps per period). Exact execution never passes the controller limits
(test_controller.py); here the servo's lag makes the robot pass them, by no
more than the envelope the analysis predicts (``tau v_max + a_max tau^2``,
:func:`jaxsafe.controller.servo.predicted_joint_envelope`), so with that
envelope the robot stays inside its physical limits, and without an envelope
(e_j = 0, the exact-execution analysis) it leaves them.
"""

import dataclasses

import numpy as np
import pytest

from jaxsafe.controller import StepReason
from jaxsafe.controller.experiments import experiment, run_experiment_mjx, trace_metrics
from jaxsafe.controller.servo import predicted_joint_envelope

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
