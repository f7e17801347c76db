"""The MJCF models bundled with jaxsafe: the 6-DOF arm in three scenes."""

from __future__ import annotations

import os

from jaxsafe.scene.model import Scene

__all__ = ["BUNDLED_SCENES", "models_dir", "load_bundled_scene"]

BUNDLED_SCENES = ("cutterhead", "plane", "empty")


def models_dir() -> str:
  """Directory of the bundled MJCF models.

  ``jaxsafe/models`` in an installed wheel (``pyproject.toml`` maps the
  repository's ``models/`` there), else ``models/`` next to the package (a
  source checkout or an editable install).
  """
  package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  for candidate in (os.path.join(package, "models"),
                    os.path.join(os.path.dirname(package), "models")):
    if os.path.isfile(os.path.join(candidate, "arm6.xml")):
      return candidate
  raise FileNotFoundError(
      f"jaxsafe: the bundled MJCF models (arm6.xml, scene_*.xml) are neither in "
      f"{os.path.join(package, 'models')} nor in "
      f"{os.path.join(os.path.dirname(package), 'models')}")


def load_bundled_scene(name: str = "cutterhead", **kwargs) -> Scene:
  """Loads ``models/scene_<name>.xml`` (one of :data:`BUNDLED_SCENES`)."""
  if name not in BUNDLED_SCENES:
    raise ValueError(f"unknown bundled scene {name!r}; choose from {BUNDLED_SCENES}")
  return Scene.from_mjcf(os.path.join(models_dir(), f"scene_{name}.xml"), **kwargs)
