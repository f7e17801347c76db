"""Exact support functions of MuJoCo geom primitives (world frame).

``support(type, size, pos, mat, direction)`` returns a point of the geom that
maximises ``direction . x``. Directions need not be unit. For a zero direction
any surface point is returned (finite, no NaN).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from jaxsafe.distance._util import normalize

Array = jax.Array
G = mujoco.mjtGeom


def _sgn(x: Array) -> Array:
  """sign with sign(0) = +1 (always picks a vertex)."""
  return jnp.where(x >= 0, 1.0, -1.0).astype(x.dtype)


def support_local(geom_type: int, size: Array, d: Array, data=None) -> Array:
  """Support point in the geom's local frame for local direction ``d``."""
  dt = d.dtype
  ex = jnp.array([1.0, 0.0, 0.0], dt)
  if geom_type == G.mjGEOM_SPHERE:
    return size[0] * normalize(d, ex)
  if geom_type == G.mjGEOM_CAPSULE:
    ez = jnp.array([0.0, 0.0, 1.0], dt)
    return size[0] * normalize(d, ex) + _sgn(d[2]) * size[1] * ez
  if geom_type == G.mjGEOM_BOX:
    return _sgn(d) * size
  if geom_type == G.mjGEOM_CYLINDER:
    dxy = jnp.concatenate([d[:2], jnp.zeros(1, dt)])
    ez = jnp.array([0.0, 0.0, 1.0], dt)
    return size[0] * normalize(dxy, ex) + _sgn(d[2]) * size[1] * ez
  if geom_type == G.mjGEOM_ELLIPSOID:
    # max d.x over x = diag(r) y, |y| = 1  ->  y = diag(r) d / |diag(r) d|
    y = normalize(size * d, ex)
    return size * y
  if geom_type == G.mjGEOM_MESH:
    verts = jnp.asarray(data, dt)
    return verts[jnp.argmax(verts @ d)]
  raise ValueError(f"no support function for geom type {geom_type}")


def support(geom_type: int, size: Array, pos: Array, mat: Array, direction: Array,
            data=None) -> Array:
  """World support point of a geom in world ``direction``."""
  return pos + mat @ support_local(geom_type, size, mat.T @ direction, data)
