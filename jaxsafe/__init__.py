"""jaxsafe: batched, differentiable motion safety for multibody robots.

An implementation of Rubrecht, Padois et al. (2012), "Motion safety and
constraints compatibility for multibody robots", in JAX and MuJoCo MJX.

The pipeline, in the order data flows (Fig. 4 of the paper):
limits -> constraints (e-state (10)-(15), control constraints F_P, F_P', F_V,
F_A as :class:`ControlConstraints`) -> scene (MJCF, kinematics, distances and
the F_O rows (22)) -> asb (maximum-deceleration stops (32), certified checks)
-> qp and control_law (the QP (2)-(3)) -> sweep (IVS maps) -> cli.
"""

import jaxsafe._quiet  # noqa: F401  (first: silences mujoco-mjx's "Failed to import warp" lines)
from jaxsafe import validation  # noqa: F401  (argument checks shared by the public functions)
from jaxsafe.limits import JointLimits
from jaxsafe.constraints import (ESTATE_CONSTRAINTS, ControlConstraints, EStateCheck,
                                 acceleration_bounds, compatible_position_bounds,
                                 describe_violations, estate_check, is_incompatible,
                                 joint_command_bounds, joint_constraints,
                                 naive_position_bounds, reduced_position_limits,
                                 velocity_bounds, velocity_limit_bounds)
from jaxsafe.deceleration import (StopProfile, continuous_stop_distance,
                                  discrete_stop_distance,
                                  max_deceleration_command, stop_profile,
                                  stop_state, stop_steps, stop_trajectory)
from jaxsafe.fallback import command_or_stop
from jaxsafe.joint_loop import JointLoopTrace, joint_closed_loop, push_toward_limit
from jaxsafe.geometry import (SUPPORTED_GEOM_TYPES, GeomDistance, check_supported,
                              geom_distance)
from jaxsafe.scene import (BUNDLED_SCENES, BodyClearances, Scene, SceneDistances,
                           load_bundled_scene)
from jaxsafe.asb import (REASON_NAMES, AsbResult, BothStopsResult, Reason,
                         asb1_and_asb2_check, asb_check, asb_check_one, describe,
                         describe_result, make_asb_checker, mixable_asb_check,
                         reason_counts, stop_horizon_steps, summarize, summarize_results)
from jaxsafe.qp import QPSolution, QPStatus, solve_least_squares, solve_qp
from jaxsafe.control_law import CommandResult, CommandStatus, project_command
from jaxsafe.sweep import (IVS, LABEL_NAMES, VIABLE, VS, Boundaries, CellVerdict,
                           CheckpointMismatch, GridResult, Region, SweepResult,
                           classify_joint_state, classify_state, ivs_boundaries,
                           sweep_grid, sweep_joint)

__version__ = "0.1.0"

__all__ = [
    "JointLimits",
    # e-state and control constraints
    "ESTATE_CONSTRAINTS", "EStateCheck", "estate_check", "describe_violations",
    "ControlConstraints", "joint_constraints", "joint_command_bounds",
    "naive_position_bounds", "compatible_position_bounds",
    "velocity_limit_bounds", "acceleration_bounds",
    "is_incompatible", "reduced_position_limits",
    # deceleration (32) and the fallback rule
    "StopProfile", "max_deceleration_command", "stop_profile", "stop_steps",
    "stop_state", "stop_trajectory", "continuous_stop_distance",
    "discrete_stop_distance", "command_or_stop",
    # joint loop
    "JointLoopTrace", "joint_closed_loop", "push_toward_limit",
    # geometry and scenes
    "SUPPORTED_GEOM_TYPES", "GeomDistance", "check_supported", "geom_distance",
    "BUNDLED_SCENES", "Scene", "SceneDistances", "BodyClearances", "load_bundled_scene",
    # ASB checks
    "REASON_NAMES", "AsbResult", "BothStopsResult", "Reason", "asb_check", "asb_check_one",
    "asb1_and_asb2_check", "stop_horizon_steps", "describe_result", "reason_counts",
    "summarize_results",
    # QP layer and the control law (2)-(3)
    "QPSolution", "QPStatus", "solve_qp", "solve_least_squares",
    "CommandResult", "CommandStatus", "project_command",
    # sweeps
    "Region", "CellVerdict", "SweepResult", "Boundaries", "GridResult", "CheckpointMismatch",
    "classify_joint_state", "sweep_joint", "sweep_grid", "ivs_boundaries",
    # old names, kept for one release
    "velocity_bounds", "describe", "summarize", "mixable_asb_check", "make_asb_checker",
    "classify_state", "VS", "IVS", "VIABLE", "LABEL_NAMES",
]
