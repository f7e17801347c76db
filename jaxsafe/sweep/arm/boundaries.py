"""Boundaries between the regions of a 2-D arm map, as polylines in slice coordinates."""

from __future__ import annotations

import contourpy
import numpy as np

from jaxsafe.sweep.arm.labels import CERTIFIED_LABELS, VIOLATING_LABELS

__all__ = ["region_contours", "BOUNDARY_SETS"]

# The sets whose borders are drawn: certified (viable for sure) and violating now.
BOUNDARY_SETS = {
    "certified": CERTIFIED_LABELS,
    "violating_now": VIOLATING_LABELS,
}


def region_contours(axes, label, sets=None) -> dict[str, list[np.ndarray]]:
  """Borders of label sets on a 2-D grid, as polylines through cell centres.

  A border is the 0.5 level line of the set's indicator, linearly interpolated
  between cell centres: it runs halfway between a cell in the set and its
  neighbour outside.

  Args:
    axes: (x (Nx,), y (Ny,)) slice coordinates of the cell centres.
    label: (Nx, Ny) int labels (:class:`jaxsafe.sweep.ArmRegion`).
    sets: ``{name: labels}`` (default :data:`BOUNDARY_SETS`).

  Returns:
    ``{name: [polyline (K, 2) of (x, y)]}``.
  """
  x, y = (np.asarray(a, float) for a in axes)
  label = np.asarray(label)
  if label.shape != (x.size, y.size):
    raise ValueError(f"label has shape {label.shape}, the axes ({x.size}, {y.size})")
  out = {}
  for name, members in (sets or BOUNDARY_SETS).items():
    inside = np.isin(label, [int(m) for m in members]).astype(float)
    gen = contourpy.contour_generator(x, y, inside.T, line_type=contourpy.LineType.Separate)
    out[name] = [np.asarray(line) for line in gen.lines(0.5)]
  return out
