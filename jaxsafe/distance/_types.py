"""Result type of every distance kernel."""

from __future__ import annotations

from typing import NamedTuple

import jax


class GeomDistance(NamedTuple):
  """Signed distance between two geoms, with witness points and normal.

  Convention (all kernels): ``point_b - point_a == distance * normal``.

  Attributes:
    distance: () signed distance [m]; > 0 separated, < 0 penetration depth
      (minimal translation that separates the two geoms, negated).
    point_a: (3,) world point on geom a [m] (for separated pairs the closest
      point; for penetrating pairs the point of a on its supporting plane along
      ``normal``).
    point_b: (3,) world point on geom b [m] (deepest point of b along
      ``-normal`` when penetrating).
    normal: (3,) unit vector from a to b: moving b along ``normal`` increases
      the distance at rate 1 (the envelope-theorem gradient direction).

  For a robot geom a and a static obstacle b, the collision-avoidance row of
  (22) is ``J_AB = normal^T J_A(point_a)`` (the line Jacobian of the robot
  point along A -> B), and ``d distance / d q = -J_AB``.
  """

  distance: jax.Array
  point_a: jax.Array
  point_b: jax.Array
  normal: jax.Array

  def swapped(self) -> "GeomDistance":
    """The same result seen from the other geom (b, a)."""
    return GeomDistance(self.distance, self.point_b, self.point_a, -self.normal)
