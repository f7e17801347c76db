"""A robot in a static scene: MJCF loading, kinematics, distances, F_O rows (22).

Modules (one pipeline stage each):
  model: the frozen :class:`Scene` loaded from MJCF, its limits and clearance.
  bundled: the bundled models (``models/``) and their loader.
  pairs: robot/environment split and MuJoCo's collision-pair rules.
  kinematics: fast forward kinematics of the robot geoms, point Jacobians,
    the ``mjx.kinematics`` wrapper.
  motion: the motion bounds of the certified ASB check (global and local).
  directional: the directional bound (a fixed separating direction moved to
    first order) of the environment pairs.
  keyframes: the model's <keyframe> keys as robot e-states (q, qdot).
  urdf: URDF robots through MuJoCo's compiler, with the velocity limits it drops
    and obstacles from MJCF.
  degenerate: robot-environment pairs that can never be safe or never change,
    decided when a scene loads.
  custom: the ``jaxsafe/*`` MJCF numerics (limits, clearances, self-collision switch).
  hulls: mesh geoms' convex hulls (as MuJoCo collides them) and the hull form
    of every geom of a mesh pair, with bounding capsules for screening.
  clearance: the batched pair loop (exact distances, screened distances,
    clearance values), the closest pair per body, and the F_O rows.
"""

from jaxsafe.scene.clearance import BodyClearances, SceneDistances
from jaxsafe.scene.bundled import BUNDLED_SCENES, load_bundled_scene, models_dir
from jaxsafe.scene.model import Scene

__all__ = ["Scene", "SceneDistances", "BodyClearances", "load_bundled_scene",
           "BUNDLED_SCENES", "models_dir"]
