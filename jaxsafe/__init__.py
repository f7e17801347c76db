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

# The public names, each once, by the submodule that defines it (the one list:
# ``__all__`` is made from it). Imported on first use (PEP 562): `import jaxsafe`
# (and so `jaxsafe --help`, and the command line's Ctrl-C handler) does not wait
# seconds for JAX and MuJoCo.
_SUBMODULE_NAMES = {
    "jaxsafe.limits": ("JointLimits",),
    # e-state (10)-(15) and control constraints (18)-(29)
    "jaxsafe.constraints": (
        "ESTATE_CONSTRAINTS", "EStateCheck", "estate_check", "describe_violations",
        "ControlConstraints", "joint_constraints", "joint_command_bounds",
        "naive_position_bounds", "compatible_position_bounds", "velocity_limit_bounds",
        "acceleration_bounds", "is_incompatible", "reduced_position_limits"),
    # the maximum-deceleration stop (32) and the fallback rule
    "jaxsafe.deceleration": (
        "StopProfile", "max_deceleration_command", "stop_profile", "stop_steps", "stop_state",
        "stop_trajectory", "continuous_stop_distance", "discrete_stop_distance"),
    "jaxsafe.controller.fallback": ("command_or_stop",),
    "jaxsafe.controller.joint_loop": ("JointLoopTrace", "joint_closed_loop", "push_toward_limit"),
    # geometry and scenes
    "jaxsafe.distance.geometry": ("SUPPORTED_GEOM_TYPES", "GeomDistance", "check_supported",
                         "geom_distance"),
    "jaxsafe.scene": ("BUNDLED_SCENES", "Scene", "SceneDistances", "BodyClearances",
                      "load_bundled_scene"),
    # ASB checks (Sect. 4.5)
    "jaxsafe.asb": (
        "REASON_NAMES", "AsbResult", "BothStopsResult", "Reason", "asb_check", "asb_check_one",
        "asb1_and_asb2_check", "stop_horizon_steps", "describe_result", "reason_counts",
        "summarize_results"),
    # the QP layer and the control law (2)-(3)
    "jaxsafe.qp": ("QPSolution", "QPStatus", "solve_qp", "solve_least_squares"),
    "jaxsafe.controller.control_law": ("CommandResult", "CommandStatus", "project_command"),
    # the safe controller (Algorithms 1 and 2)
    "jaxsafe.controller": ("ControllerConfig", "ControllerParams", "Controller", "StepReason",
                           "make_controller",
                           "filter_batch", "closed_loop", "closed_loop_batch"),
    # sweeps (IVS maps)
    "jaxsafe.sweep": (
        "Region", "CellVerdict", "SweepResult", "Boundaries", "GridResult", "CheckpointMismatch",
        "classify_joint_state", "sweep_joint", "sweep_grid", "ivs_boundaries"),
}
_LOCATION = {name: module for module, names in _SUBMODULE_NAMES.items() for name in names}

__version__ = "0.1.0"

__all__ = [name for names in _SUBMODULE_NAMES.values() for name in names]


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
