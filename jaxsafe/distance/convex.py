"""Signed distance of general convex pairs from exact support functions.

Used for the pairs without a closed form or a structured kernel: cylinder vs
box/cylinder, ellipsoid vs sphere/capsule/ellipsoid/cylinder/box, and a mesh
(its convex hull, ``support.MeshHull``) vs every convex primitive and mesh
(capsule-cylinder: ``capsule_cylinder``, which reuses :func:`circle_search`).

For convex A, B the signed distance (negative = minus the penetration depth,
the smallest separating translation) is

    sd = max_{|n| = 1} g(n),   g(n) = min_{b in B} n.b - max_{a in A} n.a

(separating-axis duality, valid separated and penetrating). ``g`` is evaluated
exactly with support functions, and every ``g(n)`` is a lower bound of ``sd``:
whatever direction the search returns, the reported distance is never larger
than the exact one (conservative by construction, up to rounding).

Search (fixed iteration counts, no data-dependent Python control flow):
  1. GJK (Gilbert-Johnson-Keerthi) with a branch-free simplex sub-problem
     (all 15 faces of the tetrahedron enumerated), on the geoms and on copies
     shrunk about their centres (factors 0.9, 0.6): separated pairs give the
     exact direction; shrunk copies separate in shallow penetration.
  2. Structural candidates: g is smooth except on the great circles
     perpendicular to "kink axes" (box axes, cylinder/capsule axes: the
     support point jumps there) and at isolated points (cylinder caps, a
     hull's face normals: the separating axes of polytopes). The
     maximum is at the intersection of two circles (cross products of axes,
     face normals), on one circle (1-D search: 24 samples + golden section),
     or at a smooth point.
  3. Smooth ascent (gradient steps + a quadratic-model Newton step on the
     tangent plane, monotone) from the best candidates and the GJK seeds.
  4. Witness points: b is moved out along n until it clears a by a small gap,
     GJK gives the closest points, moved back they are the contact pair.
The distance's gradient is that of n.(point_b - point_a) with the witnesses
fixed in their geoms' frames (envelope theorem), its value g(n).

Accuracy (tests, random poses incl. grazing): separated pairs within 1e-7 m of
MuJoCo C; penetrating pairs within 1e-6 m of the bracket [brute-force
maximisation of g, MuJoCo's EPA value].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from jax import lax

from jaxsafe._loops import fixed_loop
from jaxsafe.distance._types import GeomDistance
from jaxsafe.distance._util import normalize
from jaxsafe.distance.simplex import closest_simplex_point
from jaxsafe.distance.support import hull_radius, support

Array = jax.Array
G = mujoco.mjtGeom
_sg = lax.stop_gradient

GJK_ITERATIONS = 32
ASCENT_ITERATIONS = 30
ASCENT_STARTS = 1
SHRINK_FACTORS = (1.0, 0.9, 0.6)
WITNESS_GAP = 1e-3  # relative to the geoms' size norms
CIRCLE_SAMPLES = 24
CIRCLE_ITERATIONS = 32

# ----------------------------------------------------------------------------
# GJK
# ----------------------------------------------------------------------------


def gjk(sup_a, sup_b, v0: Array, iterations: int = GJK_ITERATIONS):
  """Closest points of A and B (separated case).

  Args:
    sup_a, sup_b: world support functions direction -> point.
    v0: (3,) initial guess of b - a.

  Returns:
    (point_a, point_b, v): v = point_b - point_a (zero if the sets overlap).
  """
  dt = v0.dtype
  pa0 = sup_a(v0)
  pb0 = sup_b(-v0)
  A = jnp.tile(pa0, (4, 1))
  B = jnp.tile(pb0, (4, 1))
  lam = jnp.array([1.0, 0.0, 0.0, 0.0], dt)

  def body(_, state):
    A, B, lam = state
    v = lam @ (B - A)
    d = normalize(v, jnp.array([0.0, 0.0, 1.0], dt))
    na = sup_a(d)
    nb = sup_b(-d)
    slot = jnp.argmin(lam)
    A = A.at[slot].set(na)
    B = B.at[slot].set(nb)
    lam = closest_simplex_point(B - A)
    return A, B, lam

  A, B, lam = fixed_loop(iterations, body, (A, B, lam))
  A, B, lam = _sg(A), _sg(B), _sg(lam)
  return lam @ A, lam @ B, lam @ (B - A)


# ----------------------------------------------------------------------------
# separation function and its ascent
# ----------------------------------------------------------------------------


def _separation(sup_a, sup_b, n: Array):
  """g(n) = min_b n.b - max_a n.a, with the support points (a, b)."""
  a = sup_a(n)
  b = sup_b(-n)
  return n @ (b - a), a, b


def _tangent_basis(n: Array):
  dt = n.dtype
  e = jnp.where(jnp.abs(n[0]) < 0.9, jnp.array([1.0, 0.0, 0.0], dt),
                jnp.array([0.0, 1.0, 0.0], dt))
  t1 = normalize(jnp.cross(n, e), jnp.array([0.0, 0.0, 1.0], dt))
  t2 = jnp.cross(n, t1)
  return t1, t2


def ascend(gfun, sup_a, sup_b, n0: Array, iterations: int = ASCENT_ITERATIONS,
           radius0: float = 0.05) -> Array:
  """Monotone ascent of g on the unit sphere from n0 (returns the best n).

  Each iteration evaluates g at (i) steps of angle {2, 1, 1/2} x radius along
  the projected supergradient (the tangential part of ``b - a``, which is the
  gradient where g is smooth) and (ii) the Newton step of a quadratic model
  fitted to g at n, n +- radius t1, n +- radius t2, n + radius (t1 + t2)/sqrt2
  (fast final convergence at smooth maxima). The best candidate is kept if it
  improves g; the radius then follows the accepted step, else shrinks by 4.
  """
  dt = n0.dtype

  def move(n, t, ang):
    m = n * jnp.cos(ang) + t * jnp.sin(ang)
    return m / jnp.linalg.norm(m)

  def body(_, state):
    n, gval, rad = state
    _, a, b = _separation(sup_a, sup_b, n)
    w = b - a
    t1, t2 = _tangent_basis(n)
    tg = normalize(w - (w @ n) * n, t1)
    # gradient steps and probes of a quadratic model on the tangent plane
    # (coordinates x, y along t1, t2), evaluated in one batch
    r = rad
    d = 0.7071067811865476
    first = jnp.stack([move(n, tg, rad * 2.0), move(n, tg, rad),
                       move(n, tg, rad * 0.5), move(n, t1, r), move(n, -t1, r),
                       move(n, t2, r), move(n, -t2, r),
                       move(n, d * (t1 + t2), r)])
    gf = jax.vmap(gfun)(first)
    gp = gf[3:]
    gx = (gp[0] - gp[1]) / (2 * r)
    gy = (gp[2] - gp[3]) / (2 * r)
    hxx = (gp[0] + gp[1] - 2 * gval) / (r * r)
    hyy = (gp[2] + gp[3] - 2 * gval) / (r * r)
    # g(d(1,1)r) = g0 + d r (gx+gy) + d^2 r^2 (hxx + 2 hxy + hyy)/2
    hxy = ((gp[4] - gval - d * r * (gx + gy)) / (d * d * r * r)
           - 0.5 * (hxx + hyy))
    det = hxx * hyy - hxy * hxy
    neg_def = (hxx < 0) & (det > 0)
    det_s = jnp.where(neg_def, det, 1.0)
    sx = jnp.where(neg_def, -(hyy * gx - hxy * gy) / det_s, 0.0)
    sy = jnp.where(neg_def, -(hxx * gy - hxy * gx) / det_s, 0.0)
    slen = jnp.sqrt(sx * sx + sy * sy)
    lim = jnp.maximum(4.0 * r, 0.3)
    fac = jnp.where(slen > lim, lim / jnp.where(slen > 0, slen, 1.0), 1.0)
    sx, sy = sx * fac, sy * fac
    slen = slen * fac
    sdir = normalize(sx * t1 + sy * t2, tg)
    c_newton = move(n, sdir, slen)
    cands = jnp.concatenate([first, c_newton[None]])
    angs = jnp.concatenate([rad * jnp.array([2.0, 1.0, 0.5], dt),
                            jnp.full(5, r, dt), slen[None]])
    gs = jnp.concatenate([gf, gfun(c_newton)[None]])
    k = jnp.argmax(gs)
    better = gs[k] > gval
    new_rad = jnp.where(better, jnp.clip(1.5 * angs[k], 1e-9, 0.5), rad * 0.25)
    return (jnp.where(better, cands[k], n), jnp.where(better, gs[k], gval),
            jnp.maximum(new_rad, 1e-12))

  n, _, _ = fixed_loop(iterations, body,
                          (n0, gfun(n0), jnp.asarray(radius0, dt)))
  return n


_INV_PHI = 0.6180339887498949


def circle_search(gfun, axis: Array, samples: int = CIRCLE_SAMPLES,
                  iterations: int = CIRCLE_ITERATIONS, peaks: int = 1) -> Array:
  """Maximiser of g on the great circle perpendicular to ``axis``.

  ``samples`` equally spaced angles, then golden-section search in the
  bracket of two sample spacings around each of the ``peaks`` best sampled
  local maxima (a sample not below its two neighbours; ``peaks = 1`` is the
  best sample), and the best result. More than one peak guards against two
  maxima of nearly equal height where the samples rank the lower one first.
  """
  dt = axis.dtype
  e1, e2 = _tangent_basis(normalize(axis, jnp.array([0.0, 0.0, 1.0], dt)))
  circ = lambda psi: jnp.cos(psi) * e1 + jnp.sin(psi) * e2
  psis = jnp.arange(samples, dtype=dt) * (2 * jnp.pi / samples)
  vals = jax.vmap(lambda p: gfun(circ(p)))(psis)
  peak = (vals >= jnp.roll(vals, 1)) & (vals >= jnp.roll(vals, -1))
  order = jnp.argsort(-jnp.where(peak, vals, -jnp.inf), stable=True)[:peaks]
  step = 2 * jnp.pi / samples

  def golden(j):
    lo, hi = psis[j] - step, psis[j] + step
    x1 = hi - _INV_PHI * (hi - lo)
    x2 = lo + _INV_PHI * (hi - lo)
    f1, f2 = gfun(circ(x1)), gfun(circ(x2))

    def body(_, st):
      lo, hi, x1, x2, f1, f2 = st
      left = f1 >= f2  # maximum in [lo, x2]
      nlo = jnp.where(left, lo, x1)
      nhi = jnp.where(left, x2, hi)
      nx1 = jnp.where(left, nhi - _INV_PHI * (nhi - nlo), x2)
      nx2 = jnp.where(left, x1, nlo + _INV_PHI * (nhi - nlo))
      fnew = gfun(circ(jnp.where(left, nx1, nx2)))
      nf1 = jnp.where(left, fnew, f2)
      nf2 = jnp.where(left, f1, fnew)
      return nlo, nhi, nx1, nx2, nf1, nf2

    lo, hi, x1, x2, f1, f2 = fixed_loop(iterations, body,
                                           (lo, hi, x1, x2, f1, f2))
    return jnp.where(f1 >= f2, x1, x2), jnp.maximum(f1, f2)

  if peaks == 1:
    best, _ = golden(order[0])
  else:
    found, fvals = jax.vmap(golden)(order)
    best = found[jnp.argmax(fvals)]
  return circ(best)


def _generic(geom_type: int, data) -> bool:
  """A mesh shape with a primitive part (``MeshHull.params``): any convex geom."""
  return geom_type == int(G.mjGEOM_MESH) and getattr(data, "params", None) is not None


def _kink_axes(geom_type: int, mat: Array, data=None) -> list[Array]:
  """Axes u such that the support function kinks on the circle n.u = 0 (a
  shape with a primitive part: all three, as a box's)."""
  if geom_type == int(G.mjGEOM_BOX) or _generic(geom_type, data):
    return [mat[:, 0], mat[:, 1], mat[:, 2]]
  if geom_type in (int(G.mjGEOM_CYLINDER), int(G.mjGEOM_CAPSULE)):
    return [mat[:, 2]]
  return []


def _point_directions(geom_type: int, mat: Array, data=None) -> list[Array]:
  """Isolated kinks/structural directions (cylinder caps, ellipsoid axes, a
  hull's face normals: (F, 3) in one entry)."""
  if geom_type == int(G.mjGEOM_CYLINDER):
    return [mat[:, 2]]
  if geom_type == int(G.mjGEOM_ELLIPSOID):
    return [mat[:, 0], mat[:, 1], mat[:, 2]]
  out = []
  if _generic(geom_type, data):   # cylinder caps, ellipsoid axes
    out = [mat[:, 0], mat[:, 1], mat[:, 2]]
  if geom_type == int(G.mjGEOM_MESH) and hasattr(data, "normals"):
    nrm = jnp.asarray(data.normals, mat.dtype)
    out.append(nrm[:, 0:1] * mat[:, 0] + nrm[:, 1:2] * mat[:, 1] + nrm[:, 2:3] * mat[:, 2])
  return out


def _extent(geom_type: int, size: Array, data) -> Array:
  """A length scale of a geom (its size norm; a mesh's hull radius)."""
  if geom_type == int(G.mjGEOM_MESH):
    return hull_radius(data).astype(size.dtype)
  return jnp.sqrt(jnp.sum(size * size))


EDGE_ROUNDS = 2
POLYTOPE_EDGE_ROUNDS = 2
POLYTOPE_STARTS = 3


def _has_edges(data) -> bool:
  return getattr(data, "edges", None) is not None


def _support_edges(mat: Array, data, n: Array, axes: bool = True) -> Array:
  """(D (+3), 3) world edge directions at the support vertex along ``n`` (``axes``: a
  shape with a primitive part adds its three axes, e.g. a cylinder's)."""
  v = jnp.asarray(data.vertices, n.dtype)
  loc = mat.T @ n
  i = jnp.argmax(v[:, 0] * loc[0] + v[:, 1] * loc[1] + v[:, 2] * loc[2])
  e = jnp.asarray(data.edges, n.dtype)[i]
  w = e[:, 0:1] * mat[:, 0] + e[:, 1:2] * mat[:, 1] + e[:, 2:3] * mat[:, 2]
  if axes and getattr(data, "params", None) is not None:
    w = jnp.concatenate([w, mat.T])
  return w


def _edge_refinement(gfun, n, g, ma, da, mb, db, rounds: int = EDGE_ROUNDS, axes: bool = True,
                     project: bool = True):
  """Polytope separating axes near ``n``: the cross products of the hull edges at the
  two support vertices (edge-edge contacts, where g peaks on two kink circles) and
  (``project``) ``n`` projected onto each edge's kink circle, kept where g grows.
  Each round starts from the best so far (a lower bound whatever it returns)."""
  for _ in range(rounds):
    ea = _support_edges(ma, da, n, axes) if _has_edges(da) else jnp.zeros((0, 3), n.dtype)
    eb = _support_edges(mb, db, -n, axes) if _has_edges(db) else jnp.zeros((0, 3), n.dtype)
    parts = []
    if ea.shape[0] and eb.shape[0]:
      parts.append(jnp.cross(ea[:, None, :], eb[None, :, :]).reshape(-1, 3))
    if project:
      e = jnp.concatenate([ea, eb])
      parts.append(n - (e @ n)[:, None] * e / jnp.maximum(jnp.sum(e * e, axis=1), 1e-30)[:, None])
    P = jax.vmap(lambda d: normalize(d, n))(jnp.concatenate(parts))
    P = jnp.concatenate([P, -P])
    gp = jax.vmap(gfun)(P)
    k = jnp.argmax(gp)
    better = gp[k] > g
    n = jnp.where(better, P[k], n)
    g = jnp.where(better, gp[k], g)
  return _sg(n), _sg(g)


def convex_distance(ta: int, sa, pa, ma, tb: int, sb, pb, mb, da=None, db=None,
                    polytope: bool = False) -> GeomDistance:
  """Signed distance of two convex geoms (see module docstring).

  ``polytope`` (static; meshes given as ``MeshHull`` with a ball radius as their
  only primitive part, ``params[0]``): each shape is a polytope dilated by a
  ball, so the signed distance is a polytope pair's minus the radii: GJK on
  the cores (exact when they are apart), their face normals and edge-edge
  axes when they overlap (separating-axis theorem); no kink circles, no
  ascent.
  """
  dt = pa.dtype
  z = jnp.array([0.0, 0.0, 1.0], dt)
  # search on constants (no gradient through the search)
  sa_, pa_, ma_, sb_, pb_, mb_ = (_sg(x) for x in (sa, pa, ma, sb, pb, mb))
  sup_a = lambda d: support(ta, sa_, pa_, ma_, d, da)
  sup_b = lambda d: support(tb, sb_, pb_, mb_, d, db)
  gfun = lambda n: _separation(sup_a, sup_b, n)[0]
  # --- GJK on the geoms (polytope: their cores) and on copies shrunk about
  # their centres: the shrunk copies separate in shallow penetration and give
  # the direction
  c0 = pb_ - pa_
  core = lambda d_: d_._replace(params=None) if polytope else d_
  gjk_a = lambda d: support(ta, sa_, pa_, ma_, d, core(da))
  gjk_b = lambda d: support(tb, sb_, pb_, mb_, d, core(db))
  def gjk_scaled(f):
    sa_f = lambda d: pa_ + f * (gjk_a(d) - pa_)
    sb_f = lambda d: pb_ + f * (gjk_b(d) - pb_)
    return gjk(sa_f, sb_f, c0)
  factors = jnp.asarray(SHRINK_FACTORS, dt)
  _, _, v_all = jax.vmap(gjk_scaled)(factors)
  seeds = jax.vmap(lambda u: normalize(u, normalize(c0, z)))(v_all)
  if polytope:
    P = jnp.concatenate([_point_directions(ta, ma_, core(da))[-1],
                         _point_directions(tb, mb_, core(db))[-1], c0[None]])
    P = jax.vmap(lambda d: normalize(d, z))(P)
    C = jnp.concatenate([P, -P, seeds])
    gc = jax.vmap(gfun)(C)
    # refine from the few best candidates (a deep edge-edge contact need not have
    # its edges at the support vertices of the best face normal)
    top = jnp.argsort(-gc)[:POLYTOPE_STARTS]
    ns, gs = jax.vmap(lambda n0, g0: _edge_refinement(
        gfun, n0, g0, ma_, da, mb_, db, rounds=POLYTOPE_EDGE_ROUNDS, axes=False,
        project=False))(
            _sg(C[top]), _sg(gc[top]))
    k = jnp.argmax(gs)
    n, g = ns[k], gs[k]
    return _witness(sup_a, sup_b, ta, tb, sa_, pa_, ma_, sb_, pb_, mb_, da, db, c0, n, g,
                    pa, ma, pb, mb)
  # --- structural candidates: kink circles and their intersections
  kinks = _kink_axes(ta, ma_, da) + _kink_axes(tb, mb_, db)
  points = (_point_directions(ta, ma_, da) + _point_directions(tb, mb_, db) + [c0])
  for i in range(len(kinks)):
    for j in range(i + 1, len(kinks)):
      points.append(jnp.cross(kinks[i], kinks[j]))
  for t, m_, d_ in ((ta, ma_, da), (tb, mb_, db)):   # c0 seen from a cylinder/capsule axis
    axes = [m_[:, 2]] if _generic(t, d_) else _kink_axes(t, m_)[:1]
    for u in axes if t != int(G.mjGEOM_BOX) else []:
      points.append(c0 - (c0 @ u) * u)
  P = jnp.concatenate([jnp.reshape(x, (-1, 3)) for x in points])
  P = jax.vmap(lambda d: normalize(d, z))(P)
  cands = [P, -P]
  if kinks:
    K = jnp.stack(kinks)
    cands.append(jax.vmap(lambda u: circle_search(gfun, u))(K))
  cands.append(seeds)
  C = jnp.concatenate(cands)
  gc = jax.vmap(gfun)(C)
  # --- smooth ascent from the best candidates and from the GJK seeds
  top = jnp.argsort(-gc)[:ASCENT_STARTS]
  starts = jnp.concatenate([C[top], seeds])
  S = jax.vmap(lambda m: ascend(gfun, sup_a, sup_b, m))(starts)
  gs = jax.vmap(gfun)(S)
  allc = jnp.concatenate([C, S])
  gall = jnp.concatenate([gc, gs])
  best = jnp.argmax(gall)
  n = _sg(allc[best])
  g = _sg(gall[best])
  if _has_edges(da) or _has_edges(db):
    n, g = _edge_refinement(gfun, n, g, ma_, da, mb_, db)
  return _witness(sup_a, sup_b, ta, tb, sa_, pa_, ma_, sb_, pb_, mb_, da, db, c0, n, g,
                  pa, ma, pb, mb)


def _witness(sup_a, sup_b, ta, tb, sa_, pa_, ma_, sb_, pb_, mb_, da, db, c0, n, g,
             pa, ma, pb, mb) -> GeomDistance:
  """The result for the best direction ``n`` and its value ``g``: witnesses, gradient."""
  # --- witness points: move b out along n until it clears a by a small gap
  # eps (possible since g <= sd) and take GJK's closest points; moved back,
  # they are the contact pair (also where support sets are not unique:
  # cylinder sides, box faces).
  size_scale = _extent(ta, sa_, da) + _extent(tb, sb_, db)
  eps = WITNESS_GAP * size_scale
  shift = (jnp.maximum(-g, 0.0) + eps) * n
  xa, xb, _ = gjk(sup_a, lambda d: sup_b(d) + shift, c0 + shift)
  xb = xb - shift
  # --- differentiable distance: value g (a certified lower bound), gradient
  # of n.(point_b - point_a) with the witnesses fixed in their geoms' frames
  # (envelope theorem: d sd = n . (d point_b - d point_a)).
  la = ma_.T @ (xa - pa_)
  lb = mb_.T @ (xb - pb_)
  wa = pa + ma @ la
  wb = pb + mb @ lb
  dw = n @ (wb - wa)
  dist = g + (dw - _sg(dw))
  return GeomDistance(dist, wb - dist * n, wb, n)


def _kernel(ta, tb):
  def k(sa, pa, ma, sb, pb, mb, da, db):
    return convex_distance(ta, sa, pa, ma, tb, sb, pb, mb, da, db)
  return k


_CONVEX = [int(G.mjGEOM_SPHERE), int(G.mjGEOM_CAPSULE), int(G.mjGEOM_ELLIPSOID),
           int(G.mjGEOM_CYLINDER), int(G.mjGEOM_BOX)]
KERNELS = {(a, b): _kernel(a, b) for a in _CONVEX for b in _CONVEX if a <= b}
_MESH = int(G.mjGEOM_MESH)
KERNELS.update({(a, _MESH): _kernel(a, _MESH) for a in _CONVEX + [_MESH]})
