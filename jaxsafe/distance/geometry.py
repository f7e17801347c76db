"""Exact signed distances between MuJoCo geom primitives (single pair).

Public API (one example; callers ``jax.vmap``):

* :data:`SUPPORTED_GEOM_TYPES` -- ``mujoco.mjtGeom`` ints accepted.
* :class:`GeomDistance` -- (distance, point_a, point_b, normal).
* :func:`geom_distance` -- dispatch on the static geom types.
* :func:`geom_clearance` -- the same, with fast conservative kernels for
  capsule-cylinder and capsule-box: exact when separated, a negative upper
  bound of the signed distance when the capsule axis penetrates (for safety
  checks).
* :func:`check_supported` -- load-time refusal of unsupported geoms.

Conventions follow MuJoCo: sizes as ``mjModel.geom_size``; capsule (radius,
half-length) and cylinder (radius, half-height) along local z; box half sizes;
ellipsoid radii; plane = the half-space below its local-z normal (infinite,
size ignored). Signed distance is negative when the geoms overlap; its
magnitude is then the penetration depth, the length of the smallest translation
that separates them (for the pairs where MuJoCo C computes something else in
deep penetration, see the module notes of ``jaxsafe.distance``).

Every kernel satisfies ``point_b - point_a == distance * normal`` up to the
rounding margin below, with ``normal`` the unit vector from a to b; gradients of
``distance`` with respect to poses equal the envelope-theorem value
(``normal``-based).

Pairs and methods (all exact up to rounding unless noted):

* sphere/capsule vs sphere/capsule: point/segment closest points (5 exact
  candidates for segment-segment), minus the radii.
* plane vs anything: support point of the geom along -normal.
* sphere/capsule vs box: point-box closed form; segment-box: minimiser of the
  convex piecewise-quadratic distance over 15 candidate parameters when
  separated, 6 separating axes (exact for box - segment zonotope) when not.
* sphere vs cylinder: point-cylinder closed form.
* capsule vs cylinder (``jaxsafe.distance.capsule_cylinder``): the axis
  segment's bisection when it is outside the cylinder; else the best of the
  separating directions where the separation can then peak (the two kink
  circles, the cap normals). A certified lower bound, measured equal to the
  brute-force maximum (tests).
* box-box: closest feature pairs when separated, 15 separating axes when not.
* cylinder vs box/cylinder, ellipsoid vs sphere/capsule/ellipsoid/cylinder/box:
  general convex solver (``jaxsafe.distance.convex``): certified lower bound
  max_n g(n) found by GJK + structural search + ascent; measured within 1e-6 m
  (tests). About 100x costlier than the closed forms.
* mesh (its convex hull, a :class:`MeshHull` as ``data_a``/``data_b``) vs
  every convex primitive and mesh: the convex solver with the hull's face
  normals and the edge-edge axes at the support vertices as candidates. The
  scenes call :func:`hull_distance` (every geom in hull form): a sphere,
  capsule, box or mesh partner is a dilated polytope, solved by GJK on the
  cores and the separating-axis theorem; a cylinder or ellipsoid partner by
  the general search. Separated: exact; penetrating: a certified lower bound,
  measured exact for mesh-mesh and within 1e-3 m otherwise
  (tests/test_mesh.py). Plane vs mesh: the lowest hull vertex (closed form).
* :func:`geom_clearance` only, capsule vs cylinder and capsule vs box:
  bisection on the convex, 1-Lipschitz point-solid signed distance along the
  capsule axis (``jaxsafe.distance.segment_cylinder``); exact unless the axis
  segment enters the solid, where it is a negative upper bound.

Rounding (float32 conservativeness): the returned distance is the computed one
minus ``jaxsafe.rounding.distance_rounding_bound`` = ``64 * eps(dtype) * scale``
where ``scale`` is the sum of the position norms and size norms of the two geoms
(plane sizes excluded; a mesh's size is its hull radius) plus 1 m; this
bounds the floating-point error of the closed-form kernels, so a float32 distance is never larger than the exact one
(tested against float64). In float64 the margin is ~1e-13 m.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe.distance import closed_form as cf
from jaxsafe.distance import capsule_cylinder, convex, polytope
from jaxsafe.distance import segment_cylinder as segcyl
from jaxsafe.distance._types import GeomDistance
from jaxsafe.distance.support import MeshHull, hull_radius, hull_vertices, support
from jaxsafe.rounding import distance_rounding_bound

__all__ = [
    "SUPPORTED_GEOM_TYPES",
    "MeshHull",
    "GeomDistance",
    "geom_distance",
    "geom_clearance",
    "is_fast_clearance_pair",
    "kernel_types",
    "kernel_sizes",
    "check_supported",
    "is_supported_pair",
    "is_polytope_pair",
    "hull_distance",
]

Array = jax.Array
G = mujoco.mjtGeom

_PLANE = int(G.mjGEOM_PLANE)
_SPHERE = int(G.mjGEOM_SPHERE)
_CAPSULE = int(G.mjGEOM_CAPSULE)
_ELLIPSOID = int(G.mjGEOM_ELLIPSOID)
_CYLINDER = int(G.mjGEOM_CYLINDER)
_BOX = int(G.mjGEOM_BOX)
_MESH = int(G.mjGEOM_MESH)

_TYPE_NAMES = {int(v): k for k, v in G.__members__.items()}

# ----------------------------------------------------------------------------
# kernels for canonical pairs (type_a <= type_b in mjtGeom numbering)
# ----------------------------------------------------------------------------


def _capsule_segment(size, pos, mat):
  """Start point and direction of the capsule/cylinder axis segment."""
  axis = mat[:, 2] * size[1]
  return pos - axis, 2.0 * axis


def _plane_sphere(sa, pa, ma, sb, pb, mb, da, db):
  return cf.dilate(*cf.plane_point(pa, ma, pb), radius_b=sb[0])


def _plane_capsule(sa, pa, ma, sb, pb, mb, da, db):
  p0, u = _capsule_segment(sb, pb, mb)
  return cf.dilate(*cf.plane_segment(pa, ma, p0, u), radius_b=sb[0])


def _plane_convex(type_b):
  def kernel(sa, pa, ma, sb, pb, mb, da, db):
    low = support(type_b, sb, pb, mb, -ma[:, 2], db)
    return cf.dilate(*cf.plane_support(pa, ma, low))
  return kernel


def _sphere_sphere(sa, pa, ma, sb, pb, mb, da, db):
  return cf.dilate(*cf.point_point(pa, pb), radius_a=sa[0], radius_b=sb[0])


def _sphere_capsule(sa, pa, ma, sb, pb, mb, da, db):
  p0, u = _capsule_segment(sb, pb, mb)
  # segment (capsule) as a, point (sphere) as b, then swap
  res = cf.dilate(*cf.segment_point(p0, u, pa), radius_a=sb[0], radius_b=sa[0])
  return res.swapped()


def _capsule_capsule(sa, pa, ma, sb, pb, mb, da, db):
  p1, d1 = _capsule_segment(sa, pa, ma)
  p2, d2 = _capsule_segment(sb, pb, mb)
  return cf.dilate(*cf.segment_segment(p1, d1, p2, d2), radius_a=sa[0],
                   radius_b=sb[0])


def _sphere_box(sa, pa, ma, sb, pb, mb, da, db):
  return cf.dilate(*cf.box_point(pb, mb, sb, pa), radius_b=sa[0]).swapped()


def _capsule_box(sa, pa, ma, sb, pb, mb, da, db):
  p0, u = _capsule_segment(sa, pa, ma)
  return cf.dilate(*cf.box_segment(pb, mb, sb, p0, u), radius_b=sa[0]).swapped()


def _sphere_cylinder(sa, pa, ma, sb, pb, mb, da, db):
  res = cf.cylinder_point(pb, mb, sb[0], sb[1], pa)
  return cf.dilate(*res, radius_b=sa[0]).swapped()


def _capsule_cylinder_clearance(sa, pa, ma, sb, pb, mb, da, db):
  res = segcyl.segment_cylinder(pb, mb, sb[0], sb[1], pa, ma[:, 2], sa[1])
  return cf.dilate(*res, radius_b=sa[0]).swapped()


def _capsule_box_clearance(sa, pa, ma, sb, pb, mb, da, db):
  res = segcyl.segment_box(pb, mb, sb, pa, ma[:, 2], sa[1])
  return cf.dilate(*res, radius_b=sa[0]).swapped()


_KERNELS: dict[tuple[int, int], Callable[..., GeomDistance]] = {
    (_PLANE, _SPHERE): _plane_sphere,
    (_PLANE, _CAPSULE): _plane_capsule,
    (_PLANE, _ELLIPSOID): _plane_convex(_ELLIPSOID),
    (_PLANE, _CYLINDER): _plane_convex(_CYLINDER),
    (_PLANE, _BOX): _plane_convex(_BOX),
    (_PLANE, _MESH): _plane_convex(_MESH),
    (_SPHERE, _SPHERE): _sphere_sphere,
    (_SPHERE, _CAPSULE): _sphere_capsule,
    (_SPHERE, _BOX): _sphere_box,
    (_SPHERE, _CYLINDER): _sphere_cylinder,
    (_CAPSULE, _CAPSULE): _capsule_capsule,
    (_CAPSULE, _BOX): _capsule_box,
    (_CAPSULE, _CYLINDER): capsule_cylinder.capsule_cylinder,
}


# box-box (exact polytope kernel), then the general convex solver for every
# remaining pair of convex primitives (closed forms above take precedence)
_KERNELS.update(polytope.KERNELS)
for _key, _fn in convex.KERNELS.items():
  _KERNELS.setdefault(_key, _fn)


# geom_clearance: conservative kernels replacing iterative exact ones
_CLEARANCE_KERNELS: dict[tuple[int, int], Callable[..., GeomDistance]] = {
    (_CAPSULE, _CYLINDER): _capsule_cylinder_clearance,
    (_CAPSULE, _BOX): _capsule_box_clearance,
}


# A sphere is a capsule of half-length 0. Against these partners the capsule
# kernels are closed form on both paths (geom_distance and geom_clearance),
# exact for a zero-length axis (closest_segment_params accepts points) and
# about as cheap as the sphere's, so one kernel serves the sphere and capsule
# pairs alike. Not against a box (the capsule's kernels cost several times the
# sphere's point-box closed form), a cylinder or an ellipsoid (closed forms
# that the capsule lacks).
_SPHERE_AS_CAPSULE_PARTNERS = frozenset({_PLANE, _SPHERE, _CAPSULE})


def kernel_types(type_a: int, type_b: int) -> tuple[int, int]:
  """The geom types whose kernel evaluates a ``(type_a, type_b)`` pair.

  Equal to the pair's own types except that a sphere counts as a capsule
  where its partner is a plane, sphere or capsule (same distance:
  the capsule's axis has length 0; evaluate with :func:`kernel_sizes`), and
  that a pair with a mesh (not a plane) is mesh-mesh: both geoms in hull form
  (``jaxsafe.scene.hulls.hull_table``), evaluated by :func:`hull_distance`
  (one compiled kernel for the dilated-polytope pairs, one for the others).
  Batched callers group pairs by these types: fewer distinct kernels to
  compile (a scene of spheres and capsules needs one, not four).
  """
  ta, tb = int(type_a), int(type_b)
  if _MESH in (ta, tb) and _PLANE not in (ta, tb):
    return _MESH, _MESH
  if ta == _SPHERE and tb in _SPHERE_AS_CAPSULE_PARTNERS:
    ta = _CAPSULE
  if tb == _SPHERE and ta in _SPHERE_AS_CAPSULE_PARTNERS:
    tb = _CAPSULE
  return ta, tb


def kernel_sizes(geom_type, geom_size) -> np.ndarray:
  """``geom_size`` rows for :func:`kernel_types`: a sphere's half-length (size[1]) set to 0."""
  size = np.array(geom_size, dtype=float)
  size[np.asarray(geom_type) == _SPHERE, 1:] = 0.0
  return size


def is_fast_clearance_pair(type_a: int, type_b: int) -> bool:
  """Whether :func:`geom_clearance` uses a fast kernel (not the convex solver)."""
  ta, tb = int(type_a), int(type_b)
  key = (ta, tb) if (ta, tb) in _KERNELS else (tb, ta)
  return (key in _CLEARANCE_KERNELS
          or (key in _KERNELS and _KERNELS[key] is not convex.KERNELS.get(key)))


def _has_kernel(ta: int, tb: int) -> bool:
  return (ta, tb) in _KERNELS or (tb, ta) in _KERNELS


def _closed_type_set() -> frozenset[int]:
  """Largest set of types whose every pair (plane-plane excepted) has a kernel."""
  types = {t for pair in _KERNELS for t in pair}
  while True:
    missing = {t: sum(not _has_kernel(t, s) for s in types
                      if not (t == s == _PLANE)) for t in types}
    worst = max(missing, key=missing.get)
    if missing[worst] == 0:
      return frozenset(types)
    types.discard(worst)


SUPPORTED_GEOM_TYPES: frozenset[int] = _closed_type_set()


def is_supported_pair(type_a: int, type_b: int) -> bool:
  """Whether :func:`geom_distance` accepts this pair of types."""
  return _has_kernel(int(type_a), int(type_b))


def _type_name(type_id: int) -> str:
  return _TYPE_NAMES.get(int(type_id), f"unknown type {type_id}")


def check_supported(type_id: int, geom_name: str) -> None:
  """Raises ValueError if geoms of ``type_id`` cannot be handled.

  Args:
    type_id: ``mujoco.mjtGeom`` value (``mjModel.geom_type[i]``).
    geom_name: the geom's name, used in the message.

  Raises:
    ValueError: naming the geom and its type, and listing supported types.
  """
  if int(type_id) not in SUPPORTED_GEOM_TYPES:
    names = ", ".join(sorted(_type_name(t) for t in SUPPORTED_GEOM_TYPES))
    raise ValueError(
        f"geom {geom_name!r} has type {_type_name(type_id)} ({int(type_id)}), "
        f"which jaxsafe distances do not support (supported: {names})")


def _pair_kernel(type_a: int, type_b: int):
  """(kernel, swap) for a pair of static types; raises on unsupported pairs."""
  ta, tb = int(type_a), int(type_b)
  known = {t for pair in _KERNELS for t in pair}
  for t in (ta, tb):
    if t not in known:
      raise ValueError(f"geom type {_type_name(t)} ({t}) is not supported by "
                       "jaxsafe distances")
  if ta == tb == _PLANE:
    raise ValueError("no distance between two planes (MuJoCo does not collide"
                     " planes with planes either)")
  if (ta, tb) in _KERNELS:
    return _KERNELS[(ta, tb)], False
  if (tb, ta) in _KERNELS:
    return _KERNELS[(tb, ta)], True
  raise ValueError(
      f"no distance kernel for the geom pair {_type_name(ta)} - {_type_name(tb)}")


def geom_distance(type_a: int, size_a, pos_a, mat_a, type_b: int, size_b, pos_b,
                  mat_b, *, data_a=None, data_b=None) -> GeomDistance:
  """Exact signed distance between two geoms (one pair; vmap for batches).

  Args:
    type_a: static ``mujoco.mjtGeom`` int of geom a.
    size_a: (3,) ``geom_size`` of a [m].
    pos_a: (3,) world position of a [m] (``mjData.geom_xpos``).
    mat_a: (3, 3) world rotation of a (``mjData.geom_xmat`` reshaped).
    type_b, size_b, pos_b, mat_b: the same for geom b.
    data_a, data_b: static extras; for meshes the (k, 3) vertices of the convex
      hull in the geom frame.

  Returns:
    GeomDistance with distance [m] (negative = penetration depth), witness
    points [m] and unit normal from a to b, in the dtype of the inputs.
    Non-finite inputs give a NaN distance (callers must treat NaN as "not
    safe").

  Raises:
    ValueError: if a type or the pair is not supported.
  """
  kernel, swap = _pair_kernel(type_a, type_b)
  return _evaluate(kernel, swap, type_a, size_a, pos_a, mat_a, type_b, size_b, pos_b,
                   mat_b, data_a, data_b)


_POLYTOPES = frozenset({_SPHERE, _CAPSULE, _BOX, _MESH})


def is_polytope_pair(type_a: int, type_b: int) -> bool:
  """Whether both geoms are polytopes dilated by a ball (sphere: a point, capsule: a
  segment, box, mesh hull), which :func:`hull_distance` solves with ``polytope=True``."""
  return int(type_a) in _POLYTOPES and int(type_b) in _POLYTOPES


def hull_distance(pos_a, mat_a, hull_a: MeshHull, pos_b, mat_b, hull_b: MeshHull, *,
                  polytope: bool) -> GeomDistance:
  """Signed distance of two convex geoms given in hull form (one pair; vmap for batches).

  The scenes' kernel for every pair with a mesh (``jaxsafe.scene.hulls.hull_table``
  writes any convex geom as a polytope plus a primitive Minkowski part), so one
  compiled kernel serves all such pairs: ``polytope=True`` (static) where both
  are dilated polytopes (:func:`is_polytope_pair`; the separating-axis search of
  ``jaxsafe.distance.convex``), else the general search. Value, witnesses,
  rounding margin and NaN guard as :func:`geom_distance` (also for
  :func:`geom_clearance`: no faster kernel applies to these pairs).
  """
  kernel = lambda sa, pa, ma, sb, pb, mb, da, db: convex.convex_distance(
      _MESH, sa, pa, ma, _MESH, sb, pb, mb, da, db, polytope=polytope)
  z = jnp.zeros(3, jnp.result_type(jnp.asarray(pos_a), jnp.asarray(pos_b)))
  return _evaluate(kernel, False, _MESH, z, pos_a, mat_a, _MESH, z, pos_b, mat_b, hull_a,
                   hull_b)


def geom_clearance(type_a: int, size_a, pos_a, mat_a, type_b: int, size_b, pos_b,
                   mat_b, *, data_a=None, data_b=None) -> GeomDistance:
  """Signed distance for safety checks: exact when separated, fast (one pair).

  Identical to :func:`geom_distance` except for capsule-cylinder and
  capsule-box pairs, which use the conservative bisection kernels of
  ``jaxsafe.distance.segment_cylinder`` (minimum of the convex, 1-Lipschitz
  point-to-solid signed distance along the capsule axis) instead of the
  general convex solver (capsule-cylinder: ~100x cheaper, compiles in well
  under a second) and of the exact piecewise-quadratic / separating-axis
  kernel (capsule-box: ~3x cheaper):

  * separated pairs: the exact distance to ~1e-14 m in float64, never above
    it (bracket half-width and rounding margin subtracted); float32 results
    never above the exact value either (rounding margin);
  * pairs whose capsule skin (not its axis segment) overlaps the other geom:
    exact as well (dilation by the radius is exact for convex sets);
  * pairs whose capsule axis segment touches or enters the cylinder/box: a
    NEGATIVE UPPER bound of the true signed distance, i.e. the true
    penetration is at least as deep. Any value below a clearance ``e_c >= 0``
    is therefore a real violation, which is all a safety verdict needs; do not
    use the value as a penetration depth (use :func:`geom_distance`).

  Witness points and normal follow :class:`GeomDistance` (for the bisection
  kernels: the capsule's surface point at the minimising axis point, and the
  cylinder/box point nearest to that axis point); gradients
  are the envelope-theorem ones. Args, returns and errors as
  :func:`geom_distance`.
  """
  ta, tb = int(type_a), int(type_b)
  if (ta, tb) in _CLEARANCE_KERNELS:
    kernel, swap = _CLEARANCE_KERNELS[(ta, tb)], False
  elif (tb, ta) in _CLEARANCE_KERNELS:
    kernel, swap = _CLEARANCE_KERNELS[(tb, ta)], True
  else:
    kernel, swap = _pair_kernel(ta, tb)
  return _evaluate(kernel, swap, type_a, size_a, pos_a, mat_a, type_b, size_b, pos_b,
                   mat_b, data_a, data_b)


def _extent_size(type_id, size, data):
  """The size whose norm scales a geom's rounding margin: a mesh's is its hull
  radius (``geom_size`` of a mesh is not a bound of its vertices)."""
  if int(type_id) == _MESH:
    if data is None:
      raise ValueError("a mesh geom needs its hull (data_a / data_b: a MeshHull or (K, 3) "
                       "vertices in the geom frame)")
    return hull_radius(data).astype(size.dtype)[None]
  return size


def _evaluate(kernel, swap, type_a, size_a, pos_a, mat_a, type_b, size_b, pos_b, mat_b,
              data_a, data_b) -> GeomDistance:
  """Casts, runs a canonical kernel, subtracts the rounding margin, NaN-guards."""
  dt = jnp.result_type(jnp.asarray(pos_a), jnp.asarray(pos_b), jnp.asarray(mat_a),
                       jnp.asarray(mat_b))
  if not jnp.issubdtype(dt, jnp.floating):
    dt = jnp.float32
  sa = jnp.asarray(size_a, dt)
  pa = jnp.asarray(pos_a, dt)
  ma = jnp.asarray(mat_a, dt).reshape(3, 3)
  sb = jnp.asarray(size_b, dt)
  pb = jnp.asarray(pos_b, dt)
  mb = jnp.asarray(mat_b, dt).reshape(3, 3)
  if swap:
    res = kernel(sb, pb, mb, sa, pa, ma, data_b, data_a).swapped()
  else:
    res = kernel(sa, pa, ma, sb, pb, mb, data_a, data_b)
  margin = distance_rounding_bound(_extent_size(type_a, sa, data_a), pa,
                                   _extent_size(type_b, sb, data_b), pb,
                                   int(type_a) == _PLANE, int(type_b) == _PLANE)
  # non-finite inputs must never produce a finite (possibly "safe") distance
  finite = (jnp.all(jnp.isfinite(sa)) & jnp.all(jnp.isfinite(pa))
            & jnp.all(jnp.isfinite(ma)) & jnp.all(jnp.isfinite(sb))
            & jnp.all(jnp.isfinite(pb)) & jnp.all(jnp.isfinite(mb)))
  for t, data in ((type_a, data_a), (type_b, data_b)):
    if int(t) == _MESH:
      finite = finite & jnp.all(jnp.isfinite(hull_vertices(data)))
  dist = jnp.where(finite, res.distance - margin, jnp.nan)
  return res._replace(distance=dist)
