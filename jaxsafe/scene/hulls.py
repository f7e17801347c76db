"""Convex hulls of a model's mesh geoms, as MuJoCo collides them (static, numpy).

MuJoCo collides a mesh geom through the convex hull of its vertices. At
compile time it recentres and reorients each mesh (about its inertial frame)
and folds that offset into ``geom_pos`` / ``geom_quat``, so ``mesh_vert`` is
already in the geom frame. The hull is MuJoCo's own (``mesh_graph``: the
hull's vertex ids and faces, computed by qhull when the model compiles); a mesh
without one (no graph stored) gets scipy's hull of the same vertices.

:func:`hull_table` pads every hull of a scene to a common vertex and face count
with copies of a hull vertex / face normal, which leaves support functions
unchanged (``jaxsafe.distance.support``), so one vmapped kernel serves all.
"""

from __future__ import annotations

import mujoco
import numpy as np

from jaxsafe.distance.support import MeshHull, primitive_params

__all__ = ["geom_hull", "hull_table", "hull_radius_np", "MESH"]

MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)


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


def hull_table(m: mujoco.MjModel, geoms) -> MeshHull:
  """Padded hulls of ``geoms``: ``MeshHull((N, K, 3), (N, F, 3))`` (numpy).

  Row i holds geom ``geoms[i]``'s hull (:func:`geom_hull`), padded with copies
  of its first vertex / normal, and zero ``params``; a convex primitive gets
  zero vertices and its ``support.primitive_params`` (the same shape, for the
  mesh-mesh kernel of ``geometry.kernel_types``); a plane zeros (never read).
  K, F >= 1.
  """
  hulls = [geom_hull(m, int(g)) if int(m.geom_type[g]) == MESH else None for g in geoms]
  K = max([1] + [len(h[0]) for h in hulls if h is not None])
  F = max([1] + [len(h[1]) for h in hulls if h is not None])
  edges = [hull_edges(m, int(g)) if h is not None else None for g, h in zip(geoms, hulls)]
  D = max([1] + [len(e) for es in edges if es is not None for e in es])
  E = np.zeros((len(hulls), K, D, 3))
  V = np.zeros((len(hulls), K, 3))
  N = np.zeros((len(hulls), F, 3))
  N[:, :, 2] = 1.0
  P = np.zeros((len(hulls), 8))
  for i, h in enumerate(hulls):
    if h is None:
      if int(m.geom_type[geoms[i]]) != PLANE:
        P[i] = primitive_params(int(m.geom_type[geoms[i]]), m.geom_size[geoms[i]])
      continue
    v, nrm = h
    V[i] = np.concatenate([v, np.repeat(v[:1], K - len(v), axis=0)])
    N[i] = np.concatenate([nrm, np.repeat(nrm[:1], F - len(nrm), axis=0)])
    for k in range(K):   # padded vertices repeat vertex 0: its edges
      e = edges[i][k if k < len(v) else 0]
      E[i, k] = np.concatenate([e, np.repeat(e[:1], D - len(e), axis=0)])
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
