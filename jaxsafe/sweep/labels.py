"""Labels of a 1-joint e-state map (Sect. 2.3, Fig. 3)."""

from __future__ import annotations

import enum

__all__ = ["Region", "LABEL_NAMES"]


class Region(enum.IntEnum):
  """What a grid cell is (``SweepResult.label``, int8)."""

  VS = 0
  """Violates an e-state constraint now, (10)-(13), or is not finite."""
  IVS = 1
  """Instant-safe, but even the maximum deceleration (32) leaves the position
  limits before coming to rest: an inevitable violation e-state."""
  VIABLE = 2
  """The maximum-deceleration stop stays inside the limits."""


# The names the sweeps have always exported.
LABEL_NAMES = ("VS", "IVS", "viable")   # indexed by Region
