"""Convex hulls of a model's mesh geoms, as MuJoCo collides them (static, numpy).

MuJoCo collides a mesh geom through the convex hull of its vertices. At
compile time it recentres and reorients each mesh (about its inertial frame)
and folds that offset into ``geom_pos`` / ``geom_quat``, so ``mesh_vert`` is
already in the geom frame. The hull is MuJoCo's own (``mesh_graph``: the
hull's vertex ids and faces, computed by qhull when the model compiles); a mesh
without one (no graph stored) gets scipy's hull of the same vertices.

:func:`hull_table` writes every geom of a scene's mesh pairs in one form (a
polytope plus a primitive Minkowski part), padded to common counts with copies
of a vertex / face normal, which leaves support functions unchanged
(``jaxsafe.distance.support``), so one vmapped kernel serves each kind of pair.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from jaxsafe.distance.support import MeshHull, primitive_params

__all__ = ["geom_hull", "hull_edges", "hull_table", "hull_radius_np", "enclosing_capsule", "geom_radius",
           "SceneHulls", "bounding_capsules", "scene_hulls", "MESH"]

MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)


def _hull_ids(m: mujoco.MjModel, mesh: int):
  """(vertex ids (k,), faces (f, 3)) of mesh ``mesh``'s hull, in its vertex numbering."""
  adr = int(m.mesh_graphadr[mesh])
  if adr >= 0:
    graph = m.mesh_graph[adr:]
    nv, nf = int(graph[0]), int(graph[1])
    vert_globalid = graph[2 + nv: 2 + 2 * nv]
    face_globalid = graph[2 + 3 * nv + 3 * nf: 2 + 3 * nv + 6 * nf].reshape(nf, 3)
    return np.asarray(vert_globalid, int), np.asarray(face_globalid, int)
  from scipy.spatial import ConvexHull  # only for a mesh MuJoCo stored no hull of
  verts = m.mesh_vert[m.mesh_vertadr[mesh]: m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
  hull = ConvexHull(np.asarray(verts, float))
  return np.asarray(hull.vertices, int), np.asarray(hull.simplices, int)


def geom_hull(m: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
  """(vertices (k, 3), outward unit face normals (f, 3)) of mesh geom ``g``'s hull,
  in the geom frame [m].

  Raises:
    ValueError: naming the geom, if it is not a mesh or its hull is degenerate
      (flat or a single point: it has no interior).
  """
  name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"<geom {g}>"
  if int(m.geom_type[g]) != MESH:
    raise ValueError(f"geom {name!r} is not a mesh")
  mesh = int(m.geom_dataid[g])
  start, count = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
  allv = np.asarray(m.mesh_vert[start:start + count], float)
  try:
    ids, faces = _hull_ids(m, mesh)
  except Exception as e:   # qhull refuses flat / degenerate point sets
    raise ValueError(f"mesh geom {name!r}: its vertices have no convex hull with an "
                     f"interior ({e})") from None
  verts = allv[ids]
  centre = verts.mean(axis=0)
  a, b, c = allv[faces[:, 0]], allv[faces[:, 1]], allv[faces[:, 2]]
  cross = np.cross(b - a, c - a)
  area = np.linalg.norm(cross, axis=1)
  keep = area > 1e-12 * max(1.0, float(np.max(np.abs(verts))) ** 2)
  if not np.any(keep) or len(verts) < 4:
    raise ValueError(f"mesh geom {name!r}: its convex hull is degenerate (flat or a point)")
  normals = cross[keep] / area[keep, None]
  outward = np.sum(normals * (a[keep] - centre), axis=1) >= 0
  normals = np.where(outward[:, None], normals, -normals)
  return verts, normals


def hull_edges(m: mujoco.MjModel, g: int) -> list[np.ndarray]:
  """Per hull vertex of mesh geom ``g`` (the order of :func:`geom_hull`), the (d, 3)
  vectors to its neighbours along the hull's edges, in the geom frame [m]."""
  mesh = int(m.geom_dataid[g])
  start, count = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
  allv = np.asarray(m.mesh_vert[start:start + count], float)
  ids, faces = _hull_ids(m, mesh)
  nbr = {int(i): set() for i in ids}
  for f in faces:
    for k in range(3):
      a, b = int(f[k]), int(f[(k + 1) % 3])
      nbr.setdefault(a, set()).add(b)
      nbr.setdefault(b, set()).add(a)
  return [allv[sorted(nbr[int(i)])] - allv[int(i)] if nbr[int(i)] else np.zeros((1, 3))
          for i in ids]


def hull_radius_np(verts: np.ndarray) -> float:
  """Largest vertex norm of a hull (its extent about the geom origin) [m]."""
  return float(np.max(np.linalg.norm(np.asarray(verts, float), axis=1)))


def _primitive_core(geom_type: int, size) -> tuple[np.ndarray, np.ndarray, list]:
  """(vertices, normals, edges per vertex) of a primitive's polytope core: the geom is
  that polytope plus the Minkowski part ``params`` of :func:`hull_table`."""
  size = np.asarray(size, float)
  z = np.array([[0.0, 0.0, 1.0]])
  if geom_type == BOX:
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    verts = corners * size[:3]
    edges = [np.stack([-2 * verts[k, i] * np.eye(3)[i] for i in range(3)]) for k in range(8)]
    return verts, np.concatenate([np.eye(3), -np.eye(3)]), edges
  if geom_type in (CAPSULE, CYLINDER):   # the axis segment
    verts = np.array([[0.0, 0.0, -size[1]], [0.0, 0.0, size[1]]])
    return verts, np.concatenate([z, -z]), [verts[1:] - verts[:1], verts[:1] - verts[1:]]
  return np.zeros((1, 3)), z, [np.zeros((1, 3))]   # sphere, ellipsoid: a point


def _primitive_part(geom_type: int, size) -> np.ndarray:
  """The :func:`~jaxsafe.distance.support.primitive_params` left after the core of
  :func:`_primitive_core` (a box: none; capsule, sphere: the ball; cylinder: the disc)."""
  p = primitive_params(geom_type, size)
  p[2:5] = 0.0   # box half sizes / capsule and cylinder half-lengths: in the core
  return p


def hull_table(m: mujoco.MjModel, geoms) -> MeshHull:
  """Every geom of ``geoms`` as one kind of shape: ``MeshHull((N, K, 3), (N, F, 3),
  (N, 8), (N, K, D, 3))`` (numpy), a polytope (vertices, outward face normals, edges
  at each vertex) plus a primitive Minkowski part ``params``.

  A mesh: its hull (:func:`geom_hull`), zero params. A box: its 8 corners. A
  capsule / cylinder: the axis segment plus a ball / a disc; a sphere: a point
  plus a ball; an ellipsoid: a point plus the ellipsoid. So sphere, capsule, box
  and mesh are dilated polytopes (``geometry.is_polytope_pair``). Rows are padded
  with copies of their first vertex / normal / edge (support functions
  unchanged). A plane gets zeros (never read). K, F, D >= 1.
  """
  rows = []
  for g in geoms:
    t = int(m.geom_type[g])
    if t == MESH:
      v, nrm = geom_hull(m, int(g))
      rows.append((v, nrm, hull_edges(m, int(g)), np.zeros(8)))
    elif t == PLANE:
      rows.append((np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), [np.zeros((1, 3))], np.zeros(8)))
    else:
      rows.append(_primitive_core(t, m.geom_size[g]) + (_primitive_part(t, m.geom_size[g]),))
  K = max(len(r[0]) for r in rows) if rows else 1
  F = max(len(r[1]) for r in rows) if rows else 1
  D = max((len(e) for r in rows for e in r[2]), default=1)
  V = np.zeros((len(rows), K, 3))
  N = np.zeros((len(rows), F, 3))
  E = np.zeros((len(rows), K, D, 3))
  P = np.zeros((len(rows), 8))
  pad = lambda x, n: np.concatenate([x, np.repeat(x[:1], n - len(x), axis=0)])
  for i, (v, nrm, edges, params) in enumerate(rows):
    V[i], N[i], P[i] = pad(v, K), pad(nrm, F), params
    for k in range(K):   # padded vertices repeat vertex 0: its edges
      E[i, k] = pad(edges[k if k < len(v) else 0], D)
  return MeshHull(V, N, P, E)


def enclosing_capsule(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
  """(end 0 (3,), end 1 (3,), radius): a capsule containing the hull of ``verts``.

  Along the geom axis (x, y or z; MuJoCo aligns a mesh's frame with its
  principal axes) giving the smallest radius: the segment spans the vertices'
  projections and passes through the centre of their perpendicular extent,
  the radius is the largest vertex distance from it (a point's distance to a
  segment is convex, so the hull lies inside if its vertices do), padded by
  1e-12 relative for rounding.
  """
  v = np.asarray(verts, float)
  best = None
  for ax in range(3):
    others = [i for i in range(3) if i != ax]
    centre = np.zeros(3)
    centre[others] = 0.5 * (v[:, others].min(axis=0) + v[:, others].max(axis=0))
    e = np.eye(3)[ax]
    p0 = centre + v[:, ax].min() * e
    p1 = centre + v[:, ax].max() * e
    r = float(np.max(np.linalg.norm(v[:, others] - centre[others], axis=1)))
    if best is None or r < best[2]:
      best = (p0, p1, r)
  p0, p1, r = best
  return p0, p1, r * (1 + 1e-12) + 1e-12 * hull_radius_np(v)


def geom_radius(m: mujoco.MjModel, g: int) -> float:
  """Radius about the geom origin of a ball containing geom ``g``: MuJoCo's
  ``geom_rbound``, for a mesh its hull's largest vertex norm (tighter; the
  ``geom_rbound`` of a mesh bounds its bounding box)."""
  if int(m.geom_type[g]) == MESH:
    return hull_radius_np(geom_hull(m, g)[0]) * (1 + 1e-12)
  return float(m.geom_rbound[g])


class SceneHulls(NamedTuple):
  """A scene's geoms of its mesh pairs in hull form, with a capsule around each.

  Attributes:
    shapes: :func:`hull_table` rows.
    capsule_pos, capsule_rot, capsule_size: (N, 3), (N, 3, 3), (N, 3) a capsule
      containing each geom, in its geom frame (centre, rotation whose z is the
      capsule axis, MuJoCo capsule size (radius, half-length, 0)):
      :func:`bounding_capsules`. Their distance bounds the geoms' from below.
  """

  shapes: MeshHull
  capsule_pos: np.ndarray
  capsule_rot: np.ndarray
  capsule_size: np.ndarray


def bounding_capsules(m: mujoco.MjModel, geoms):
  """(pos (N, 3), rot (N, 3, 3), size (N, 3)): a capsule containing each geom, in its
  frame. A sphere / capsule is its own; a cylinder: its axis segment with its
  radius; a box: its longest axis with the radius of its cross-section's corner;
  an ellipsoid: the ball of its largest radius; a mesh: :func:`enclosing_capsule`;
  a plane: zeros (never read). Radii padded by 1e-12 relative."""
  N = len(geoms)
  pos, rot, size = np.zeros((N, 3)), np.tile(np.eye(3), (N, 1, 1)), np.zeros((N, 3))
  cyclic = [np.eye(3)[:, [1, 2, 0]], np.eye(3)[:, [2, 0, 1]], np.eye(3)]   # z -> x, y, z
  for i, g in enumerate(geoms):
    t, s = int(m.geom_type[g]), np.asarray(m.geom_size[g], float)
    if t in (CAPSULE, CYLINDER):
      size[i, :2] = s[0], s[1]
    elif t == BOX:
      ax = int(np.argmax(s))
      others = [k for k in range(3) if k != ax]
      size[i, :2] = np.linalg.norm(s[others]), s[ax]
      rot[i] = cyclic[ax]
    elif t in (int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)):
      size[i, 0] = np.max(s)
    elif t == MESH:
      p0, p1, r = enclosing_capsule(geom_hull(m, int(g))[0])
      ax = int(np.argmax(np.abs(p1 - p0))) if np.any(p1 != p0) else 2
      pos[i], size[i, :2], rot[i] = 0.5 * (p0 + p1), (r, 0.5 * abs(p1[ax] - p0[ax])), cyclic[ax]
    size[i, 0] *= 1 + 1e-12
  return pos, rot, size


def scene_hulls(m: mujoco.MjModel, geoms) -> SceneHulls:
  """The :class:`SceneHulls` of ``geoms``."""
  return SceneHulls(hull_table(m, geoms), *bounding_capsules(m, geoms))
