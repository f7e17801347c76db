"""The safe reactive controller of Rubrecht et al. (2012): Algorithms 1 and 2 (Sect. 4.5).

Modules:
  config: :class:`ControllerConfig`, the four modes (naive, compatible, alg1, alg2).
  segment: the certified check of an executed step and the stop after it.
  step: the optax-style ``init`` / ``step`` pair (:func:`make_controller`).
  loop: exact-execution closed loops (``lax.scan``) and the batched safety filter.
  servo: closed loops in MJX dynamics on joint velocity servos; the envelope they need.
  control_law: one step of the control law (2)-(3) (joint box, F_O and F_C rows, QP).
  fallback: the one rule "no admissible command -> send (32)".
  joint_loop: the joint-space closed loop of Experiment 1.

The paper's experiments and the safety campaign are in :mod:`jaxsafe.paper`; the
controller's figures in :mod:`jaxsafe.plotting.controller`.
"""

from jaxsafe.controller.config import MODES, ControllerConfig
from jaxsafe.controller.loop import LoopTrace, closed_loop, closed_loop_batch, filter_batch
from jaxsafe.controller.segment import segment_and_stop_check, virtual_predecessor_velocity
from jaxsafe.controller.servo import (MjxTrace, mjx_closed_loop, mjx_closed_loop_batch,
                                      predicted_clearance_envelope, predicted_joint_envelope,
                                      servo_model)
from jaxsafe.controller.step import (STEP_REASON_NAMES, Controller, ControllerParams,
                                     ControllerState, StepInfo, StepReason, make_controller,
                                     site_jacobian, smooth_avoidance_rows)

__all__ = ["MODES", "ControllerConfig", "Controller", "ControllerParams", "ControllerState", "StepInfo",
           "StepReason", "STEP_REASON_NAMES", "make_controller", "site_jacobian",
           "smooth_avoidance_rows", "segment_and_stop_check", "virtual_predecessor_velocity",
           "LoopTrace", "closed_loop", "closed_loop_batch", "filter_batch",
           "MjxTrace", "mjx_closed_loop", "mjx_closed_loop_batch", "predicted_joint_envelope",
           "servo_model", "predicted_clearance_envelope"]
