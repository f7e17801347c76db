"""jaxsafe: batched, differentiable motion safety for multibody robots.

An implementation of Rubrecht, Padois et al. (2012), "Motion safety and
constraints compatibility for multibody robots", in JAX and MuJoCo MJX.
"""

from jaxsafe.constraints import (ESTATE_CONSTRAINTS, EStateCheck, describe_violations,
                                 acceleration_bounds,
                                 compatible_position_bounds, estate_check,
                                 is_incompatible, naive_position_bounds,
                                 reduced_position_limits, velocity_bounds,
                                 velocity_limit_bounds)
from jaxsafe.deceleration import (StopProfile, continuous_stop_distance,
                                  discrete_stop_distance,
                                  max_deceleration_command, stop_profile,
                                  stop_state, stop_steps, stop_trajectory)
from jaxsafe.joint_loop import JointLoopTrace, joint_closed_loop, push_toward_limit
from jaxsafe.geometry import (SUPPORTED_GEOM_TYPES, GeomDistance, check_supported,
                              geom_distance)
from jaxsafe.limits import JointLimits
from jaxsafe.qp import QPSolution, QPStatus, solve_least_squares, solve_qp
from jaxsafe.control_law import CommandResult, CommandStatus, project_command
from jaxsafe.scene import BUNDLED_SCENES, Scene, SceneDistances, load_bundled_scene
from jaxsafe.asb import (REASON_NAMES, AsbResult, Reason, asb_check, asb_check_one,
                         describe, make_asb_checker, mixable_asb_check,
                         stop_horizon_steps, summarize)
from jaxsafe.sweep import (IVS, LABEL_NAMES, VIABLE, VS, CellVerdict,
                           SweepResult, classify_state, ivs_boundaries,
                           sweep_joint)

__version__ = "0.1.0"

__all__ = [
    "JointLimits",
    # e-state and control constraints
    "ESTATE_CONSTRAINTS", "EStateCheck", "estate_check", "describe_violations",
    "naive_position_bounds", "compatible_position_bounds",
    "velocity_limit_bounds", "acceleration_bounds", "velocity_bounds",
    "is_incompatible", "reduced_position_limits",
    # deceleration
    "StopProfile", "max_deceleration_command", "stop_profile", "stop_steps",
    "stop_state", "stop_trajectory", "continuous_stop_distance",
    "discrete_stop_distance",
    # joint loop
    "JointLoopTrace", "joint_closed_loop", "push_toward_limit",
    # QP layer and the control law (2)-(3)
    "QPSolution", "QPStatus", "solve_qp", "solve_least_squares",
    "CommandResult", "CommandStatus", "project_command",
    # geometry and scenes
    "SUPPORTED_GEOM_TYPES", "GeomDistance", "check_supported", "geom_distance",
    "BUNDLED_SCENES", "Scene", "SceneDistances", "load_bundled_scene",
    # ASB checks
    "REASON_NAMES", "AsbResult", "Reason", "asb_check", "asb_check_one", "describe",
    "make_asb_checker", "mixable_asb_check", "stop_horizon_steps", "summarize",
    # sweeps
    "VS", "IVS", "VIABLE", "LABEL_NAMES", "CellVerdict", "SweepResult",
    "classify_state", "sweep_joint", "ivs_boundaries",
]
