"""Exact support functions of MuJoCo geom primitives (world frame).

``support(type, size, pos, mat, direction)`` returns a point of the geom that
maximises ``direction . x``. Directions need not be unit. For a zero direction
any surface point is returned (finite, no NaN).

A mesh geom is its convex hull (as MuJoCo collides it), given as a
:class:`MeshHull` in the geom frame; its support point is the hull vertex
with the largest ``direction . v`` (plus the support point of the primitive
part, if any). Vertex lists padded with copies of a hull vertex (to a common
count for batching) have the same support function.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from typing import NamedTuple

import mujoco
import numpy as np

from jaxsafe.distance._util import normalize

Array = jax.Array
G = mujoco.mjtGeom


class MeshHull(NamedTuple):
  """Convex hull of a mesh geom in its geom frame (static data of the mesh kernels).

  Attributes:
    vertices: (K, 3) hull vertices [m] (padding: copies of a hull vertex).
    normals: (F, 3) outward unit face normals of the hull (padding: copies of
      one), candidate separating directions for penetrating pairs.
    params: None, or (8,) :func:`primitive_params`: the geom is then the
      Minkowski sum of the polytope and that primitive part. One form for
      every convex geom (``jaxsafe.scene.hulls.hull_table``: a mesh is its
      hull with zero params, a box its corners, a capsule its axis segment
      plus a ball), so that one compiled kernel serves every pair with a mesh.
    edges: None, or (K, D, 3) the polytope's edges at each vertex (vectors to
      its neighbours, padded with copies of one): their cross products are the
      polytopes' edge-edge separating axes.
  """

  vertices: Array
  normals: Array
  params: Array | None = None
  edges: Array | None = None


def primitive_params(geom_type: int, size) -> np.ndarray:
  """(8,) ``(ball radius, disc radius, box half sizes (3), ellipsoid radii (3))``.

  Every convex primitive is a Minkowski sum of a ball, a disc in the local xy
  plane, a box and an ellipsoid (sphere: ball; capsule: ball + box (0, 0, h);
  cylinder: disc + box (0, 0, h); box; ellipsoid), so its support function is
  the sum of theirs. A mesh's primitive part is 0 (its hull carries it).
  """
  size = np.asarray(size, float)
  out = np.zeros(8)
  if geom_type == G.mjGEOM_SPHERE:
    out[0] = size[0]
  elif geom_type == G.mjGEOM_CAPSULE:
    out[0], out[4] = size[0], size[1]
  elif geom_type == G.mjGEOM_CYLINDER:
    out[1], out[4] = size[0], size[1]
  elif geom_type == G.mjGEOM_BOX:
    out[2:5] = size[:3]
  elif geom_type == G.mjGEOM_ELLIPSOID:
    out[5:8] = size[:3]
  elif geom_type != G.mjGEOM_MESH:
    raise ValueError(f"no support function for geom type {geom_type}")
  return out


def _params_support(p: Array, d: Array) -> Array:
  """Support point of the Minkowski sum :func:`primitive_params` ``p`` (local frame)."""
  dt = d.dtype
  ex = jnp.array([1.0, 0.0, 0.0], dt)
  dxy = d * jnp.array([1.0, 1.0, 0.0], dt)
  return (p[0] * normalize(d, ex) + p[1] * normalize(dxy, ex) + _sgn(d) * p[2:5]
          + p[5:8] * normalize(p[5:8] * d, ex))


def hull_vertices(data) -> Array:
  """The (K, 3) vertices of a :class:`MeshHull` (or of a bare (K, 3) vertex array)."""
  return data.vertices if isinstance(data, MeshHull) else data


def hull_radius(data) -> Array:
  """A bound of the shape's extent about the geom origin [m]: the largest vertex
  norm, plus the norms of the primitive part's terms."""
  v = hull_vertices(data)
  r = jnp.sqrt(jnp.max(v[:, 0] ** 2 + v[:, 1] ** 2 + v[:, 2] ** 2))
  p = getattr(data, "params", None)
  if p is not None:
    r = r + p[0] + p[1] + jnp.sqrt(jnp.sum(p[2:5] ** 2)) + jnp.max(p[5:8])
  return r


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
    if data is None:
      raise ValueError("a mesh geom needs its hull vertices (data_a / data_b)")
    v = jnp.asarray(hull_vertices(data), dt)
    # written out, not v @ d: a small matrix-vector product is a kernel of its own on CPU
    x = v[jnp.argmax(v[:, 0] * d[0] + v[:, 1] * d[1] + v[:, 2] * d[2])]
    if getattr(data, "params", None) is not None:
      x = x + _params_support(jnp.asarray(data.params, dt), d)
    return x
  raise ValueError(f"no support function for geom type {geom_type}")


def support(geom_type: int, size: Array, pos: Array, mat: Array, direction: Array,
            data=None) -> Array:
  """World support point of a geom in world ``direction``."""
  return pos + mat @ support_local(geom_type, size, mat.T @ direction, data)
