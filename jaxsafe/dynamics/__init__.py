"""Robot dynamics for the torque check of a stop (issue 34).

Modules:
  limits: the joints' actuator torque ranges, read from the MJCF model.
  interval: midpoint-radius interval arithmetic, rounding included.
  rne: joint torques of a motion -- ``mjx.inverse`` at a state, and an
    interval Newton-Euler enclosure over a box of states.
"""

from jaxsafe.dynamics.limits import TorqueLimits, torque_limits_from_model

__all__ = ["TorqueLimits", "torque_limits_from_model"]
