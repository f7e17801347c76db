"""Tests of jaxsafe.geometry against MuJoCo C and an independent brute force.

References:
  * MuJoCo C ``mujoco.mj_geomDistance`` on a model with the two geoms on mocap
    bodies (float64 tolerance 1e-6 m, float32 1e-4 m).
  * Where MuJoCo C does not compute the minimal-translation penetration depth
    (see ``MUJOCO_EXACT`` below: capsule-box once the capsule axis enters the
    box, box-box in deep penetration), an independent numpy brute force: for
    convex A, B the signed distance equals
        max_{|n| = 1}  min_{b in B} n.b - max_{a in A} n.a
    (separating-axis duality, valid separated and penetrating), evaluated with
    exact support functions on 6000 random directions and refined by
    Nelder-Mead from the best ones.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from jaxsafe import geometry
from jaxsafe.geometry import GeomDistance, SUPPORTED_GEOM_TYPES, check_supported, geom_distance

jax.config.update("jax_enable_x64", True)

G = mujoco.mjtGeom
PLANE, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX, MESH = (
    int(G.mjGEOM_PLANE), int(G.mjGEOM_SPHERE), int(G.mjGEOM_CAPSULE),
    int(G.mjGEOM_ELLIPSOID), int(G.mjGEOM_CYLINDER), int(G.mjGEOM_BOX),
    int(G.mjGEOM_MESH))
NAMES = {PLANE: "plane", SPHERE: "sphere", CAPSULE: "capsule",
         ELLIPSOID: "ellipsoid", CYLINDER: "cylinder", BOX: "box"}
SIZES = {
    PLANE: (1.0, 1.0, 0.1),
    SPHERE: (0.15, 0.0, 0.0),
    CAPSULE: (0.1, 0.3, 0.0),
    ELLIPSOID: (0.2, 0.3, 0.1),
    CYLINDER: (0.2, 0.25, 0.0),
    BOX: (0.3, 0.2, 0.1),
}
PRIMITIVES = [PLANE, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX]
ALL_PAIRS = [(a, b) for a in PRIMITIVES for b in PRIMITIVES
             if not (a == PLANE and b == PLANE)]
PAIRS = [p for p in ALL_PAIRS if geometry.is_supported_pair(*p)]


def pair_id(p):
  return f"{NAMES[p[0]]}-{NAMES[p[1]]}"


# ----------------------------------------------------------------------------
# MuJoCo C reference
# ----------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def mj_model(ta, tb):
  def body(t, name):
    s = " ".join(str(x) for x in SIZES[t])
    return (f'<body name="{name}" mocap="true">'
            f'<geom name="g{name}" type="{NAMES[t]}" size="{s}"/></body>')
  xml = f"<mujoco><worldbody>{body(ta, 'a')}{body(tb, 'b')}</worldbody></mujoco>"
  return mujoco.MjModel.from_xml_string(xml)


def mj_distance(m, d, pa, qa, pb, qb, distmax=10.0):
  """MuJoCo C signed distance and the geoms' world poses."""
  d.mocap_pos[0], d.mocap_quat[0] = pa, qa
  d.mocap_pos[1], d.mocap_quat[1] = pb, qb
  mujoco.mj_kinematics(m, d)
  fromto = np.zeros(6)
  dist = mujoco.mj_geomDistance(m, d, 0, 1, distmax, fromto)
  return dist, d.geom_xpos.copy(), d.geom_xmat.copy().reshape(-1, 3, 3)


# ----------------------------------------------------------------------------
# independent brute force (support functions, numpy)
# ----------------------------------------------------------------------------


def np_support(t, s, p, R, n):
  """World support points of a geom for directions n (k, 3)."""
  d = n @ R  # local directions (k, 3)
  sgn = lambda x: np.where(x >= 0, 1.0, -1.0)
  unit = d / np.linalg.norm(d, axis=-1, keepdims=True)
  if t == SPHERE:
    loc = s[0] * unit
  elif t == CAPSULE:
    loc = s[0] * unit
    loc[:, 2] += sgn(d[:, 2]) * s[1]
  elif t == BOX:
    loc = sgn(d) * np.asarray(s)
  elif t == CYLINDER:
    dxy = d.copy()
    dxy[:, 2] = 0
    nn = np.linalg.norm(dxy, axis=-1, keepdims=True)
    loc = s[0] * np.where(nn > 0, dxy / np.where(nn > 0, nn, 1), 0)
    loc[:, 2] += sgn(d[:, 2]) * s[1]
  elif t == ELLIPSOID:
    y = np.asarray(s) * d
    loc = np.asarray(s) * y / np.linalg.norm(y, axis=-1, keepdims=True)
  else:
    raise NotImplementedError(t)
  return p + loc @ R.T


def np_separation(n, A, B):
  """min_b n.b - max_a n.a for directions n (k, 3): a lower bound on sd."""
  n = n / np.linalg.norm(n, axis=-1, keepdims=True)
  if A[0] == PLANE:  # half-space below the plane: only its normal separates
    na = A[3][:, 2]
    sb = np_support(*B, -na[None])[0]
    return np.full(len(n), na @ (sb - A[2]))
  return (np.sum(n * np_support(*B, -n), -1) - np.sum(n * np_support(*A, n), -1))


_DIRS = np.random.default_rng(123).normal(size=(6000, 3))


def brute_force_distance(A, B):
  """Signed distance by maximising the separation over unit directions."""
  if A[0] == PLANE:
    return float(np_separation(_DIRS[:1], A, B)[0])
  if B[0] == PLANE:
    return brute_force_distance(B, A)
  vals = np_separation(_DIRS, A, B)
  best = -np.inf
  for k in np.argsort(-vals)[:4]:
    res = minimize(lambda x: -np_separation(x[None], A, B)[0], _DIRS[k],
                   method="Nelder-Mead",
                   options=dict(xatol=1e-11, fatol=1e-13, maxiter=3000))
    best = max(best, -res.fun)
  return best


# ----------------------------------------------------------------------------
# where MuJoCo C computes the exact (minimal translation) signed distance
# ----------------------------------------------------------------------------


def np_segment_box_gap(pc, mc, half_len, pbox, mbox, hbox):
  """Sampled distance between a capsule axis and a box (>= the exact one)."""
  ts = np.linspace(-1.0, 1.0, 4001)
  pts = pc + ts[:, None] * (mc[:, 2] * half_len)
  loc = (pts - pbox) @ mbox
  e = np.maximum(np.abs(loc) - np.asarray(hbox), 0.0)
  return np.sqrt((e * e).sum(-1)).min()


def mujoco_exact(ta, tb, mj_dist, pa, ma, pb, mb):
  """Whether mj_geomDistance is exact for this pair and pose.

  Measured (see module docstring): MuJoCo's capsule-box collider reports the
  depth of a sphere at the closest axis point, which is the minimal translation
  only while the capsule's axis segment stays outside the box (checked here by
  sampling the axis). MuJoCo's box-box collider is exact (measured on 2000
  random poses, deep penetration included) except when one box contains the
  other, where it returns exactly 0.
  """
  pair = {ta, tb}
  if pair == {CAPSULE, BOX}:
    if ta == BOX:
      pa, ma, pb, mb = pb, mb, pa, ma
    return np_segment_box_gap(pa, ma, SIZES[CAPSULE][1], pb, mb, SIZES[BOX]) > 1e-3
  if pair == {BOX}:
    return mj_dist != 0.0
  return True


# ----------------------------------------------------------------------------
# random configurations
# ----------------------------------------------------------------------------


def random_quat(rng):
  return Rotation.random(random_state=rng).as_quat()[[3, 0, 1, 2]]


def make_cases(ta, tb, n, seed):
  """n random poses (mixed), plus grazing ones built from separated cases.

  Returns dict with MuJoCo distances and world poses (float64).
  """
  rng = np.random.default_rng(seed)
  m = mj_model(ta, tb)
  d = mujoco.MjData(m)
  out = dict(mj=[], pa=[], ma=[], pb=[], mb=[])
  def add(pa, qa, pb, qb):
    dist, xp, xm = mj_distance(m, d, pa, qa, pb, qb)
    out["mj"].append(dist)
    out["pa"].append(xp[0]); out["ma"].append(xm[0])
    out["pb"].append(xp[1]); out["mb"].append(xm[1])
    return dist
  n_graze = n // 3
  while len(out["mj"]) < n - n_graze:
    qa, qb = random_quat(rng), random_quat(rng)
    pa = rng.normal(size=3) * 0.05
    pb = rng.normal(size=3) * 0.3
    add(pa, qa, pb, qb)
  # grazing: translate a separated case along MuJoCo's witness segment so the
  # distance becomes eps (exact for translations along the contact normal)
  eps_list = [1e-3, 1e-5, 0.0, -1e-5, -1e-3]
  k = 0
  while len(out["mj"]) < n:
    qa, qb = random_quat(rng), random_quat(rng)
    pa = rng.normal(size=3) * 0.05
    pb = rng.normal(size=3) * 0.3
    fromto = np.zeros(6)
    d.mocap_pos[0], d.mocap_quat[0], d.mocap_pos[1], d.mocap_quat[1] = pa, qa, pb, qb
    mujoco.mj_kinematics(m, d)
    dist = mujoco.mj_geomDistance(m, d, 0, 1, 10.0, fromto)
    seg = fromto[3:] - fromto[:3]
    if dist < 1e-2 or np.linalg.norm(seg) < 1e-9:
      continue
    nrm = seg / np.linalg.norm(seg)
    eps = eps_list[k % len(eps_list)]
    k += 1
    add(pa, qa, pb - (dist - eps) * nrm, qb)
  return {key: np.asarray(v) for key, v in out.items()}


N_CASES = 240


@functools.lru_cache(maxsize=None)
def cases(ta, tb):
  return make_cases(ta, tb, N_CASES, seed=1000 * ta + tb)


@functools.lru_cache(maxsize=None)
def batched(ta, tb):
  sa = np.asarray(SIZES[ta])
  sb = np.asarray(SIZES[tb])
  def one(pa, ma, pb, mb):
    s_a = jnp.asarray(sa, pa.dtype)
    s_b = jnp.asarray(sb, pa.dtype)
    return geom_distance(ta, s_a, pa, ma, tb, s_b, pb, mb)
  return jax.jit(jax.vmap(one))


def run(ta, tb, dtype):
  c = cases(ta, tb)
  args = [jnp.asarray(c[k], dtype) for k in ("pa", "ma", "pb", "mb")]
  res = batched(ta, tb)(*args)
  return jax.tree.map(np.asarray, res)


@functools.lru_cache(maxsize=None)
def reference(ta, tb):
  """Per case: reference distance (MuJoCo where exact, else brute force)."""
  c = cases(ta, tb)
  ref = c["mj"].copy()
  src = np.zeros(len(ref), bool)  # True where brute force was used
  for i in range(len(ref)):
    if not mujoco_exact(ta, tb, ref[i], c["pa"][i], c["ma"][i], c["pb"][i],
                        c["mb"][i]):
      A = (ta, SIZES[ta], c["pa"][i], c["ma"][i])
      B = (tb, SIZES[tb], c["pb"][i], c["mb"][i])
      ref[i] = brute_force_distance(A, B)
      src[i] = True
  return ref, src


# ----------------------------------------------------------------------------
# tests
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_float64_matches_reference(pair):
  ta, tb = pair
  res = run(ta, tb, jnp.float64)
  ref, src = reference(ta, tb)
  err = np.abs(res.distance - ref)
  assert np.all(np.isfinite(res.distance))
  worst = int(np.argmax(err))
  assert err[worst] <= 1e-6, (
      f"{pair_id(pair)}: max |error| {err[worst]:.3g} m at case {worst} "
      f"(ours {res.distance[worst]:.9f}, ref {ref[worst]:.9f}, "
      f"{'brute force' if src[worst] else 'MuJoCo'})")
  # the test set must contain separated, penetrating and grazing cases
  assert np.sum(ref > 1e-3) > 10 and np.sum(ref < -1e-3) > 10
  assert np.sum(np.abs(ref) < 2e-5) >= 5


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_float32_accurate_and_conservative(pair):
  ta, tb = pair
  res32 = run(ta, tb, jnp.float32)
  res64 = run(ta, tb, jnp.float64)
  ref, _ = reference(ta, tb)
  assert res32.distance.dtype == np.float32
  err = np.abs(res32.distance.astype(np.float64) - ref)
  assert err.max() <= 1e-4, f"{pair_id(pair)}: float32 max error {err.max():.3g}"
  excess = res32.distance.astype(np.float64) - np.minimum(ref, res64.distance)
  assert excess.max() <= 1e-9, (
      f"{pair_id(pair)}: float32 distance exceeds exact by {excess.max():.3g} m")


def np_surface_distance(t, s, p, R, x):
  """|signed distance| of world point x to the geom surface (numpy, exact)."""
  loc = R.T @ (x - p)
  s = np.asarray(s)
  if t == PLANE:
    return abs(loc[2])
  if t == SPHERE:
    return abs(np.linalg.norm(loc) - s[0])
  if t == CAPSULE:
    z = np.clip(loc[2], -s[1], s[1])
    return abs(np.linalg.norm(loc - [0, 0, z]) - s[0])
  if t == BOX:
    q = np.abs(loc) - s
    return abs(np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0))
  if t == CYLINDER:
    q = np.array([np.linalg.norm(loc[:2]) - s[0], abs(loc[2]) - s[1]])
    return abs(np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0))
  if t == ELLIPSOID:
    # point on the surface iff |loc / r| == 1; convert to a length
    return abs(np.linalg.norm(loc / s) - 1.0) * s.min()
  raise NotImplementedError(t)


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_witness_points(pair):
  ta, tb = pair
  c = cases(ta, tb)
  res = run(ta, tb, jnp.float64)
  ref, _ = reference(ta, tb)
  np.testing.assert_allclose(np.linalg.norm(res.normal, axis=-1), 1.0, atol=1e-9)
  # convention: point_b - point_a = distance * normal (all cases)
  np.testing.assert_allclose(res.point_b - res.point_a,
                             res.distance[:, None] * res.normal, atol=1e-9)
  sep = ref > 1e-6
  for i in np.flatnonzero(sep):
    gap = np.linalg.norm(res.point_b[i] - res.point_a[i])
    assert abs(gap - ref[i]) <= 1e-6, (pair_id(pair), i, gap, ref[i])
    da = np_surface_distance(ta, SIZES[ta], c["pa"][i], c["ma"][i], res.point_a[i])
    db = np_surface_distance(tb, SIZES[tb], c["pb"][i], c["mb"][i], res.point_b[i])
    assert da <= 1e-6 and db <= 1e-6, (pair_id(pair), i, da, db)


def _rotate(mat, w):
  """exp([w]x) @ mat (world-frame rotation perturbation)."""
  th = jnp.sqrt(jnp.sum(w * w) + 1e-300)
  k = w / th
  kx = jnp.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
  rot = jnp.eye(3) + jnp.sin(th) * kx + (1 - jnp.cos(th)) * kx @ kx
  return rot @ mat


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_gradients_envelope_and_finite_differences(pair):
  """d distance / d pose: finite, = envelope value, = finite differences."""
  ta, tb = pair
  c = cases(ta, tb)
  sa = jnp.asarray(SIZES[ta])
  sb = jnp.asarray(SIZES[tb])

  def dist(pa, wa, pb, wb, ma, mb):
    return geom_distance(ta, sa, pa, _rotate(ma, wa), tb, sb, pb,
                         _rotate(mb, wb)).distance

  grad = jax.jit(jax.grad(dist, argnums=(0, 1, 2, 3)))
  dist = jax.jit(dist)
  full = jax.jit(lambda pa, ma, pb, mb: geom_distance(ta, sa, pa, ma, tb, sb, pb, mb))
  rng = np.random.default_rng(7)
  idx = rng.choice(N_CASES * 2 // 3, size=12, replace=False)  # non-grazing
  z = jnp.zeros(3)
  h = 1e-6
  checked = 0
  for i in idx:
    pa, ma, pb, mb = (jnp.asarray(c[k][i]) for k in ("pa", "ma", "pb", "mb"))
    r = full(pa, ma, pb, mb)
    if abs(float(r.distance)) < 1e-3:
      continue
    g = grad(pa, z, pb, z, ma, mb)
    for gi in g:
      assert np.all(np.isfinite(gi))
    n = np.asarray(r.normal)
    # envelope theorem: translations move the distance along the normal, a
    # rotation w of b about its origin moves point_b by w x (point_b - pos_b)
    np.testing.assert_allclose(g[0], -n, atol=1e-7)
    np.testing.assert_allclose(g[2], n, atol=1e-7)
    lever_b = np.asarray(r.point_b) - np.asarray(pb)
    np.testing.assert_allclose(g[3], np.cross(lever_b, n), atol=1e-6)
    # finite differences on all 12 pose coordinates
    x0 = [pa, z, pb, z]
    for arg in range(4):
      for j in range(3):
        e = jnp.zeros(3).at[j].set(h)
        xp = list(x0); xp[arg] = x0[arg] + e
        xm = list(x0); xm[arg] = x0[arg] - e
        fd = (dist(*xp, ma, mb) - dist(*xm, ma, mb)) / (2 * h)
        assert abs(float(fd) - float(g[arg][j])) <= 2e-5, (
            pair_id(pair), int(i), arg, j, float(fd), float(g[arg][j]))
    checked += 1
  assert checked >= 5


def test_unsupported_type_names_geom():
  with pytest.raises(ValueError, match=r"'terrain'.*HFIELD"):
    check_supported(int(G.mjGEOM_HFIELD), "terrain")
  with pytest.raises(ValueError, match="SDF"):
    check_supported(int(G.mjGEOM_SDF), "bolt")
  for t in (SPHERE, CAPSULE, BOX, PLANE):
    check_supported(t, "ok")  # no error


def test_unsupported_pair_raises():
  eye = jnp.eye(3)
  with pytest.raises(ValueError, match="plane"):
    geom_distance(PLANE, jnp.ones(3), jnp.zeros(3), eye, PLANE, jnp.ones(3),
                  jnp.ones(3), eye)
  with pytest.raises(ValueError, match="HFIELD"):
    geom_distance(int(G.mjGEOM_HFIELD), jnp.ones(3), jnp.zeros(3), eye, SPHERE,
                  jnp.ones(3), jnp.ones(3), eye)


def test_swap_symmetry():
  """geom_distance(b, a) is geom_distance(a, b) with points/normal swapped."""
  c = cases(CAPSULE, BOX)
  i = 3
  pa, ma, pb, mb = (jnp.asarray(c[k][i]) for k in ("pa", "ma", "pb", "mb"))
  ab = geom_distance(CAPSULE, jnp.asarray(SIZES[CAPSULE]), pa, ma, BOX,
                     jnp.asarray(SIZES[BOX]), pb, mb)
  ba = geom_distance(BOX, jnp.asarray(SIZES[BOX]), pb, mb, CAPSULE,
                     jnp.asarray(SIZES[CAPSULE]), pa, ma)
  np.testing.assert_allclose(ab.distance, ba.distance, atol=1e-12)
  np.testing.assert_allclose(ab.point_a, ba.point_b, atol=1e-12)
  np.testing.assert_allclose(ab.normal, -ba.normal, atol=1e-12)


def test_known_values():
  """Hand-computed configurations (closed form)."""
  eye = jnp.eye(3)
  f64 = lambda x: jnp.asarray(x, jnp.float64)
  # sphere r=0.1 centred in a unit cube: depth = 0.5 + 0.1
  r = geom_distance(BOX, f64([.5, .5, .5]), f64([0, 0, 0]), eye, SPHERE,
                    f64([.1, 0, 0]), f64([0.2, 0, 0]), eye)
  np.testing.assert_allclose(r.distance, -0.4, atol=1e-12)
  np.testing.assert_allclose(r.normal, [1, 0, 0], atol=1e-12)
  # capsule (r .1, half .3) along y at x=.2 inside the cube: the minimal
  # translation is 0.3 along x (+0.1 radius); MuJoCo C reports -0.3 here.
  rx = jnp.asarray(Rotation.from_euler("x", 90, degrees=True).as_matrix())
  r = geom_distance(BOX, f64([.5, .5, .5]), f64([0, 0, 0]), eye, CAPSULE,
                    f64([.1, .3, 0]), f64([0.2, 0, 0]), rx)
  np.testing.assert_allclose(r.distance, -0.4, atol=1e-12)
  # sphere below a plane: negative
  r = geom_distance(PLANE, f64([1, 1, .1]), f64([0, 0, 0]), eye, SPHERE,
                    f64([.1, 0, 0]), f64([3, 4, -0.5]), eye)
  np.testing.assert_allclose(r.distance, -0.6, atol=1e-12)
  # crossing capsules: segment distance 0, depth = r1 + r2
  r = geom_distance(CAPSULE, f64([.1, .3, 0]), f64([0, 0, 0]), eye, CAPSULE,
                    f64([.1, .3, 0]), f64([0, 0, 0]), rx)
  np.testing.assert_allclose(r.distance, -0.2, atol=1e-12)
