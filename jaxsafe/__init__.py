"""jaxsafe: batched, differentiable motion safety for multibody robots.

An implementation of Rubrecht, Padois et al. (2012), "Motion safety and
constraints compatibility for multibody robots", in JAX and MuJoCo MJX.

The pipeline, in the order data flows (Fig. 4 of the paper):
limits -> constraints (e-state (10)-(15), control constraints F_P, F_P', F_V,
F_A as :class:`ControlConstraints`) -> scene (MJCF, kinematics, distances and
the F_O rows (22)) -> asb (maximum-deceleration stops (32), certified checks)
-> qp and control_law (the QP (2)-(3)) -> sweep (IVS maps) -> cli.
"""

import importlib

import jaxsafe._quiet  # noqa: F401  (first: silences mujoco-mjx's "Failed to import warp" lines)

# Public names by submodule, imported on first use (PEP 562): `import jaxsafe`
# (and so `jaxsafe --help`, and the command line's Ctrl-C handler) does not wait
# seconds for JAX and MuJoCo.
_SUBMODULE_NAMES = {
    "jaxsafe.limits": ("JointLimits",),
    "jaxsafe.constraints": (
        "ESTATE_CONSTRAINTS", "ControlConstraints", "EStateCheck", "acceleration_bounds",
        "compatible_position_bounds", "describe_violations", "estate_check", "is_incompatible",
        "joint_command_bounds", "joint_constraints", "naive_position_bounds",
        "reduced_position_limits", "velocity_bounds", "velocity_limit_bounds"),
    "jaxsafe.deceleration": (
        "StopProfile", "continuous_stop_distance", "discrete_stop_distance",
        "max_deceleration_command", "stop_profile", "stop_state", "stop_steps",
        "stop_trajectory"),
    "jaxsafe.fallback": ("command_or_stop",),
    "jaxsafe.joint_loop": ("JointLoopTrace", "joint_closed_loop", "push_toward_limit"),
    "jaxsafe.geometry": ("SUPPORTED_GEOM_TYPES", "GeomDistance", "check_supported",
                         "geom_distance"),
    "jaxsafe.scene": ("BUNDLED_SCENES", "BodyClearances", "Scene", "SceneDistances",
                      "load_bundled_scene"),
    "jaxsafe.asb": (
        "REASON_NAMES", "AsbResult", "BothStopsResult", "Reason", "asb1_and_asb2_check",
        "asb_check", "asb_check_one", "describe", "describe_result", "make_asb_checker",
        "mixable_asb_check", "reason_counts", "stop_horizon_steps", "summarize",
        "summarize_results"),
    "jaxsafe.qp": ("QPSolution", "QPStatus", "solve_least_squares", "solve_qp"),
    "jaxsafe.control_law": ("CommandResult", "CommandStatus", "project_command"),
    "jaxsafe.sweep": (
        "IVS", "LABEL_NAMES", "VIABLE", "VS", "Boundaries", "CellVerdict",
        "CheckpointMismatch", "GridResult", "Region", "SweepResult", "classify_joint_state",
        "classify_state", "ivs_boundaries", "sweep_grid", "sweep_joint"),
}
_LOCATION = {name: module for module, names in _SUBMODULE_NAMES.items() for name in names}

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


def __getattr__(name):
  """A public name from its submodule, else the submodule ``jaxsafe.<name>``."""
  if name in _LOCATION:
    value = getattr(importlib.import_module(_LOCATION[name]), name)
  elif not name.startswith("__"):
    try:
      value = importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as e:
      if e.name != f"{__name__}.{name}":   # a missing dependency of the submodule
        raise
      raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
  else:
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
  globals()[name] = value   # the next access is a plain lookup
  return value


def __dir__():
  return sorted(set(globals()) | set(__all__))
