"""Tests of jaxsafe.distance.geometry against MuJoCo C and an independent brute force.

References:
  * MuJoCo C ``mujoco.mj_geomDistance`` on a model with the two geoms on mocap
    bodies (float64 tolerance 1e-6 m, float32 1e-4 m).
  * Where MuJoCo C does not compute the minimal-translation penetration depth
    (see ``MUJOCO_EXACT`` below: capsule-box once the capsule axis enters the
    box, box-box in deep penetration), an independent numpy brute force: for
    convex A, B the signed distance equals
        max_{|n| = 1}  min_{b in B} n.b - max_{a in A} n.a
    (separating-axis duality, valid separated and penetrating), evaluated with
    exact support functions on 6000 random directions and refined by a
    derivative-free local random search from the best ones.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxsafe.distance import geometry
from jaxsafe.distance.geometry import GeomDistance, SUPPORTED_GEOM_TYPES, check_supported, geom_distance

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
# canonical order (type_a <= type_b); the swapped order is the same kernel
# with points/normal exchanged, tested in test_swap_symmetry.
PAIRS = [p for p in ALL_PAIRS if p[0] <= p[1] and geometry.is_supported_pair(*p)]
# pairs for which MuJoCo C uses its general convex solver (nativeccd): its
# penetration depths are EPA approximations (measured errors up to ~1e-3 m for
# sphere-ellipsoid), so penetrating cases use the brute force reference.
MUJOCO_CONVEX = {frozenset(p) for p in [
    (SPHERE, ELLIPSOID), (CAPSULE, ELLIPSOID), (ELLIPSOID, ELLIPSOID),
    (ELLIPSOID, CYLINDER), (ELLIPSOID, BOX), (CAPSULE, CYLINDER),
    (CYLINDER, CYLINDER), (CYLINDER, BOX)]}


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


def brute_force_distance(A, B, starts=10, rounds=70, samples=64):
  """Signed distance by maximising the separation over unit directions.

  Dense random directions plus the geoms' axes and their cross products, then
  from the best ``starts`` of them a derivative-free local random search
  (``samples`` directions per round in a cap of shrinking radius; robust at
  the kinks of the separation function).
  """
  if A[0] == PLANE:
    return float(np_separation(_DIRS[:1], A, B)[0])
  if B[0] == PLANE:
    return brute_force_distance(B, A)
  rng = np.random.default_rng(5)
  axes = list(A[3].T) + list(B[3].T)
  seeds = axes + [np.cross(u, v) for u in A[3].T for v in B[3].T]
  seeds += [B[2] - A[2]]
  seeds = np.array([s for s in seeds if np.linalg.norm(s) > 1e-9])
  dirs = np.concatenate([_DIRS, seeds, -seeds])
  dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
  vals = np_separation(dirs, A, B)
  top = np.argsort(-vals)[:starts]
  cur = dirs[top].copy()
  best = vals[top]
  rad = np.full(starts, 0.1)
  for _ in range(rounds):
    pert = rng.normal(size=(starts, samples, 3))
    pert -= np.sum(pert * cur[:, None], -1, keepdims=True) * cur[:, None]
    pert /= np.linalg.norm(pert, axis=-1, keepdims=True)
    scale = rad[:, None, None] * rng.uniform(0.05, 1.0, size=(starts, samples, 1))
    cand = cur[:, None] + scale * pert
    cand /= np.linalg.norm(cand, axis=-1, keepdims=True)
    v = np_separation(cand.reshape(-1, 3), A, B).reshape(starts, samples)
    k = np.argmax(v, axis=1)
    vk = v[np.arange(starts), k]
    up = vk > best
    cur[up] = cand[np.arange(starts), k][up]
    best[up] = vk[up]
    rad = np.where(up, np.minimum(rad * 1.5, 0.3), rad * 0.55)
  return float(best.max())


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
  if frozenset(pair) in MUJOCO_CONVEX:
    return mj_dist > 1e-6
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


N_CASES = 192  # multiple of 24 (finite-difference batch) and of 4


@functools.lru_cache(maxsize=None)
def cases(ta, tb):
  return make_cases(ta, tb, N_CASES, seed=1000 * ta + tb)


def _rotate(mat, w):
  """exp([w]x) @ mat: world-frame rotation perturbation (smooth at w = 0)."""
  th2 = jnp.sum(w * w)
  small = th2 < 1e-12
  th = jnp.sqrt(jnp.where(small, 1.0, th2))
  a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
  b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / th ** 2)
  kx = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]],
                 mat.dtype)
  rot = jnp.eye(3, dtype=mat.dtype) + a * kx + b * kx @ kx
  return rot @ mat


def np_rotate(mat, w):
  return Rotation.from_rotvec(w).as_matrix() @ mat


@functools.lru_cache(maxsize=None)
def batched(ta, tb):
  """jit(vmap(value_and_grad)) of the distance w.r.t. (pa, wa, pb, wb).

  One compiled function per pair and dtype serves values, witness points,
  gradients and the finite differences (all with batch size N_CASES).
  """
  sa = np.asarray(SIZES[ta])
  sb = np.asarray(SIZES[tb])
  def one(pa, wa, pb, wb, ma, mb):
    r = geom_distance(ta, jnp.asarray(sa, pa.dtype), pa, _rotate(ma, wa), tb,
                      jnp.asarray(sb, pa.dtype), pb, _rotate(mb, wb))
    return r.distance, r
  vg = jax.value_and_grad(one, argnums=(0, 1, 2, 3), has_aux=True)
  return jax.jit(jax.vmap(vg))


def evaluate(ta, tb, pa, ma, pb, mb, dtype):
  """(GeomDistance, grads) as numpy for batches of N_CASES poses."""
  args = [jnp.asarray(x, dtype) for x in (pa, ma, pb, mb)]
  z = jnp.zeros_like(args[0])
  (_, res), grads = batched(ta, tb)(args[0], z, args[2], z, args[1], args[3])
  return jax.tree.map(np.asarray, res), [np.asarray(g) for g in grads]


@functools.lru_cache(maxsize=None)
def run_full(ta, tb, dtype):
  c = cases(ta, tb)
  return evaluate(ta, tb, c["pa"], c["ma"], c["pb"], c["mb"], dtype)


def run(ta, tb, dtype):
  return run_full(ta, tb, dtype)[0]


@functools.lru_cache(maxsize=None)
def reference(ta, tb):
  """Per case: reference bracket [lo, hi] of the exact signed distance.

  MuJoCo where it is exact (lo = hi = mj_geomDistance). Elsewhere lo is the
  brute force maximum (a lower bound: every direction gives one) and, for
  the pairs that MuJoCo solves by GJK/EPA, hi is MuJoCo's EPA value (EPA grows
  a polytope inside the Minkowski difference, so its depth is not larger than
  the exact one: an upper bound of the signed distance); otherwise hi = lo.
  Returns (ref, lo, hi, src) with ref = lo and src True where brute force was
  used.
  """
  c = cases(ta, tb)
  lo = c["mj"].copy()
  hi = c["mj"].copy()
  src = np.zeros(len(lo), bool)
  for i in range(len(lo)):
    if not mujoco_exact(ta, tb, lo[i], c["pa"][i], c["ma"][i], c["pb"][i],
                        c["mb"][i]):
      A = (ta, SIZES[ta], c["pa"][i], c["ma"][i])
      B = (tb, SIZES[tb], c["pb"][i], c["mb"][i])
      lo[i] = brute_force_distance(A, B)
      hi[i] = max(lo[i], c["mj"][i]) if frozenset((ta, tb)) in MUJOCO_CONVEX else lo[i]
      src[i] = True
  return lo, lo, hi, src


def bracket_error(x, lo, hi):
  """Distance of x from the reference bracket [lo, hi] (0 inside)."""
  return np.maximum(np.maximum(lo - x, x - hi), 0.0)


# ----------------------------------------------------------------------------
# tests
# ----------------------------------------------------------------------------


# The general convex solver takes 30-90 s of XLA compile per pair family and per
# program on 2 cores. The fast set keeps one of its families in float64 (an
# ellipsoid's smooth support; the solver's code is the same for every family) and
# capsule-cylinder (its own kernel, whose MuJoCo reference is GJK/EPA as well; in
# float32 too); every family, and float32 for all of them, run in the slow set
# (CI: -m slow).
FAST_CONVEX = {frozenset((CAPSULE, CYLINDER)), frozenset((SPHERE, ELLIPSOID))}
PAIRS_F64 = [pytest.param(p, marks=pytest.mark.slow)
             if frozenset(p) in MUJOCO_CONVEX - FAST_CONVEX else p for p in PAIRS]
PAIRS_F32 = [pytest.param(p, marks=pytest.mark.slow)
             if frozenset(p) in MUJOCO_CONVEX - {frozenset((CAPSULE, CYLINDER))} else p
             for p in PAIRS]


@pytest.mark.parametrize("pair", PAIRS_F64, ids=pair_id)
def test_float64_matches_reference(pair):
  ta, tb = pair
  res = run(ta, tb, jnp.float64)
  ref, lo, hi, src = reference(ta, tb)
  err = bracket_error(res.distance, lo, hi)
  assert np.all(np.isfinite(res.distance))
  worst = int(np.argmax(err))
  assert err[worst] <= 1e-6, (
      f"{pair_id(pair)}: max |error| {err[worst]:.3g} m at case {worst} "
      f"(ours {res.distance[worst]:.9f}, ref [{lo[worst]:.9f}, {hi[worst]:.9f}], "
      f"{'brute force' if src[worst] else 'MuJoCo'})")
  # the test set must contain separated, penetrating and grazing cases
  assert np.sum(ref > 1e-3) > 10 and np.sum(ref < -1e-3) > 10
  assert np.sum(np.abs(ref) < 2e-5) >= 5




@pytest.mark.parametrize("pair", PAIRS_F32, ids=pair_id)
def test_float32_accurate_and_conservative(pair):
  """float32 within 1e-4 m of the reference and never above the exact value."""
  ta, tb = pair
  res32 = run(ta, tb, jnp.float32)
  res64 = run(ta, tb, jnp.float64)
  _, lo, hi, _ = reference(ta, tb)
  assert res32.distance.dtype == np.float32
  err = bracket_error(res32.distance.astype(np.float64), lo, hi)
  assert err.max() <= 1e-4, f"{pair_id(pair)}: float32 max error {err.max():.3g}"
  excess = res32.distance.astype(np.float64) - np.minimum(hi, res64.distance)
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


@pytest.mark.parametrize("pair", PAIRS_F64, ids=pair_id)
def test_witness_points(pair):
  ta, tb = pair
  c = cases(ta, tb)
  res = run(ta, tb, jnp.float64)
  ref = reference(ta, tb)[0]
  np.testing.assert_allclose(np.linalg.norm(res.normal, axis=-1), 1.0, atol=1e-9)
  # convention: point_b - point_a = distance * normal (all cases)
  np.testing.assert_allclose(res.point_b - res.point_a,
                             res.distance[:, None] * res.normal, atol=1e-9)
  # on the surfaces for separated pairs; the general convex solver's witnesses
  # are GJK closest points (converged to ~1e-6 m on curved rims)
  tol = 1e-5 if frozenset(pair) in MUJOCO_CONVEX else 1e-6
  sep = ref > 1e-6
  for i in np.flatnonzero(sep):
    gap = np.linalg.norm(res.point_b[i] - res.point_a[i])
    assert abs(gap - ref[i]) <= 1e-6, (pair_id(pair), i, gap, ref[i])
    da = np_surface_distance(ta, SIZES[ta], c["pa"][i], c["ma"][i], res.point_a[i])
    db = np_surface_distance(tb, SIZES[tb], c["pb"][i], c["mb"][i], res.point_b[i])
    assert da <= tol and db <= tol, (pair_id(pair), i, da, db)


CONVEX_SOLVER_PAIRS = MUJOCO_CONVEX


@pytest.mark.parametrize("pair", PAIRS_F64, ids=pair_id)
def test_gradients_envelope_and_finite_differences(pair):
  """d distance / d pose: finite, = envelope value, = finite differences.

  Rotations are world-frame perturbations exp([w]x) @ mat about the geom's
  origin; by the envelope theorem d/d pos_b = normal, d/d pos_a = -normal and
  d/d w_b = (point_b - pos_b) x normal.
  """
  ta, tb = pair
  c = cases(ta, tb)
  res, grads = run_full(ta, tb, jnp.float64)
  for g in grads:
    assert np.all(np.isfinite(g)), pair_id(pair)
  ref = reference(ta, tb)[0]
  n = res.normal
  nongraze = np.flatnonzero(np.abs(ref[: N_CASES - N_CASES // 3]) > 1e-3)
  np.testing.assert_allclose(grads[0][nongraze], -n[nongraze], atol=1e-7)
  np.testing.assert_allclose(grads[2][nongraze], n[nongraze], atol=1e-7)
  lever = res.point_b - c["pb"]
  np.testing.assert_allclose(grads[3][nongraze],
                             np.cross(lever, n)[nongraze], atol=1e-6)
  # central finite differences on the 12 pose coordinates of 10 cases,
  # evaluated as one batch of 10 * 24 = N_CASES poses
  convex = frozenset(pair) in CONVEX_SOLVER_PAIRS
  h = 1e-4 if convex else 1e-6
  rng = np.random.default_rng(7)
  idx = rng.choice(nongraze, size=N_CASES // 24, replace=False)
  P = {k: [] for k in ("pa", "ma", "pb", "mb")}
  for i in idx:
    for arg in range(4):
      for j in range(3):
        for sgn in (1.0, -1.0):
          e = np.zeros(3)
          e[j] = sgn * h
          pa, ma, pb, mb = c["pa"][i], c["ma"][i], c["pb"][i], c["mb"][i]
          if arg == 0: pa = pa + e
          if arg == 1: ma = np_rotate(ma, e)
          if arg == 2: pb = pb + e
          if arg == 3: mb = np_rotate(mb, e)
          for k, v in zip(P, (pa, ma, pb, mb)):
            P[k].append(v)
  fres, _ = evaluate(ta, tb, *(np.asarray(P[k]) for k in P), jnp.float64)
  d = fres.distance.reshape(len(idx), 4, 3, 2)
  fd = (d[..., 0] - d[..., 1]) / (2 * h)  # (cases, arg, coord)
  an = np.stack([g[idx] for g in grads], axis=1)  # (cases, arg, coord)
  tol = 1e-4 if convex else 2e-5
  err = np.abs(fd - an)
  assert err.max() <= tol, (pair_id(pair), err.max(),
                            np.unravel_index(err.argmax(), err.shape))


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


@pytest.mark.parametrize("pair", [(CAPSULE, BOX), (SPHERE, CYLINDER),
                                  (PLANE, CAPSULE)], ids=pair_id)
def test_swap_symmetry(pair):
  """geom_distance(b, a) is geom_distance(a, b) with points/normal swapped."""
  ta, tb = pair
  c = cases(ta, tb)
  sa, sb = jnp.asarray(SIZES[ta]), jnp.asarray(SIZES[tb])
  ab_f = jax.jit(jax.vmap(lambda pa, ma, pb, mb: geom_distance(
      ta, sa, pa, ma, tb, sb, pb, mb)))
  ba_f = jax.jit(jax.vmap(lambda pa, ma, pb, mb: geom_distance(
      tb, sb, pb, mb, ta, sa, pa, ma)))
  args = [jnp.asarray(c[k]) for k in ("pa", "ma", "pb", "mb")]
  ab, ba = ab_f(*args), ba_f(*args)
  np.testing.assert_allclose(ab.distance, ba.distance, atol=1e-12)
  np.testing.assert_allclose(ab.point_a, ba.point_b, atol=1e-12)
  np.testing.assert_allclose(ab.point_b, ba.point_a, atol=1e-12)
  np.testing.assert_allclose(ab.normal, -ba.normal, atol=1e-12)


@pytest.mark.parametrize("pair", PAIRS_F64, ids=pair_id)
def test_degenerate_configurations_finite(pair):
  """Coincident centres, identical/aligned poses: finite values and grads."""
  ta, tb = pair
  eye = np.eye(3)
  rx = Rotation.from_euler("x", 90, degrees=True).as_matrix()
  poses = [
      (np.zeros(3), eye, np.zeros(3), eye),  # coincident, aligned
      (np.zeros(3), eye, np.zeros(3), rx),  # coincident, rotated
      (np.zeros(3), eye, np.array([0.0, 0.0, 2.0]), eye),  # on the axis
      (np.zeros(3), eye, np.array([2.0, 0.0, 0.0]), eye),  # side by side
  ]
  reps = N_CASES // len(poses)
  pa, ma, pb, mb = (np.asarray([p[k] for p in poses] * reps) for k in range(4))
  pa[-1, 0] = np.nan  # a non-finite input must give a NaN distance
  mb[-5, 1, 1] = np.inf
  res, grads = evaluate(ta, tb, pa, ma, pb, mb, jnp.float64)
  assert np.isnan(res.distance[-1]) and np.isnan(res.distance[-5]), pair_id(pair)
  ok = np.ones(N_CASES, bool)
  ok[[-1, -5]] = False
  assert np.all(np.isfinite(res.distance[ok])), pair_id(pair)
  np.testing.assert_allclose(np.linalg.norm(res.normal[ok], axis=-1), 1.0,
                             atol=1e-9)
  for g in grads:
    assert np.all(np.isfinite(g[ok])), pair_id(pair)
  # coincident centres always overlap (planes pass through the centre)
  assert np.all(res.distance[0::4][:-1] < 0) and np.all(res.distance[1::4] < 0)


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


CAPSULE_CYLINDER_SIZES = [((0.05, 0.3), (0.2, 0.25)), ((0.08, 0.37), (0.27, 0.1)),
                          ((0.02, 0.05), (0.05, 0.4)), ((0.12, 1e-3), (0.3, 0.02))]
# near-centred long capsules in a flat cylinder (sizes: the second pair above):
# g has two maxima of nearly equal height on the circle n.u = 0, and refining only
# the best sample's bracket misses by 0.15-0.25 mm (position, capsule quaternion)
CAPSULE_CYLINDER_TIES = [
    ([0.0083697, 0.00411564, -0.00199445], [0.72006403, 0.35143132, -0.17355008, 0.57261173]),
    ([-0.00197383, 0.0027847, 0.00011874], [0.72759757, -0.54097086, 0.41611712, -0.0692737]),
    ([-0.00819247, 0.00400911, -0.00029198], [-0.03073048, 0.55172115, 0.38708219, 0.73812383])]


@functools.lru_cache(maxsize=None)
def deep_capsule_cylinder_cases(n_per_size=50, seed=91):
  """Capsule-cylinder poses mostly in deep penetration (centres within a few cm,
  a quarter with parallel axes), four size pairs (long, flat disc, thin needle,
  sphere-like), then the :data:`CAPSULE_CYLINDER_TIES`; with MuJoCo C's value
  (GJK/EPA: an upper bound when penetrating), the brute-force maximum of the
  separation (a lower bound) and the kernel's result (one compiled batch)."""
  rng = np.random.default_rng(seed)
  out = {k: [] for k in ("sa", "pa", "ma", "sb", "pb", "mb", "mj", "brute")}
  poses = [(sizes, None, None) for sizes in CAPSULE_CYLINDER_SIZES for _ in range(n_per_size)]
  poses += [(CAPSULE_CYLINDER_SIZES[1], pos, quat) for pos, quat in CAPSULE_CYLINDER_TIES]
  models = {}
  for i, ((ca, cb), pa, qa) in enumerate(poses):
    if (ca, cb) not in models:
      xml = (f'<mujoco><worldbody><body name="a" mocap="true"><geom type="capsule" '
             f'size="{ca[0]} {ca[1]}"/></body><body name="b" mocap="true"><geom '
             f'type="cylinder" size="{cb[0]} {cb[1]}"/></body></worldbody></mujoco>')
      m = mujoco.MjModel.from_xml_string(xml)
      models[(ca, cb)] = (m, mujoco.MjData(m))
    qb = np.array([1.0, 0.0, 0.0, 0.0])
    if qa is None:
      qa, qb = random_quat(rng), random_quat(rng)
      if i % 4 == 0:
        qa = qb
      pa = rng.normal(size=3) * rng.choice([0.01, 0.05, 0.15])
    mj, xp, xm = mj_distance(*models[(ca, cb)], np.asarray(pa), np.asarray(qa), np.zeros(3), qb)
    sa, sb = np.array([*ca, 0.0]), np.array([*cb, 0.0])
    brute = brute_force_distance((CAPSULE, sa, xp[0], xm[0]), (CYLINDER, sb, xp[1], xm[1]))
    for k, v in zip(out, (sa, xp[0], xm[0], sb, xp[1], xm[1], mj, brute)):
      out[k].append(v)
  out = {k: np.asarray(v) for k, v in out.items()}
  f = jax.jit(jax.vmap(lambda sa, pa, ma, sb, pb, mb: geom_distance(
      CAPSULE, sa, pa, ma, CYLINDER, sb, pb, mb)))
  res = f(*(jnp.asarray(out[k]) for k in ("sa", "pa", "ma", "sb", "pb", "mb")))
  return out, jax.tree.map(np.asarray, res)


def test_capsule_cylinder_deep_penetration_exact():
  """The capsule-cylinder kernel (``jaxsafe.distance.capsule_cylinder``) against an
  independent brute force and MuJoCo C in deep penetration: never below the
  brute-force maximum of the separation (it finds the maximiser; this includes
  the two-maxima ties), never above MuJoCo's EPA value (a certified lower bound of
  the signed distance)."""
  c, res = deep_capsule_cylinder_cases()
  dist = res.distance
  assert np.sum(dist < -0.05) > len(dist) // 2  # deep cases dominate
  below = c["brute"] - dist
  assert below.max() <= 1e-9, (below.max(), int(below.argmax()))
  penetrating = c["mj"] < -1e-6
  above = (dist - c["mj"])[penetrating]
  assert above.max() <= 1e-9, above.max()
  np.testing.assert_allclose(res.point_b - res.point_a, dist[:, None] * res.normal, atol=1e-12)


def test_capsule_cylinder_known_values():
  """Hand-computed depths (the smallest separating translation) and a separated value."""
  cyl, cap = np.array([0.2, 0.25, 0.0]), np.array([0.05, 0.1, 0.0])
  eye = np.eye(3)
  rx = Rotation.from_euler("y", 90, degrees=True).as_matrix()
  # coaxial at the centre: sideways R + r = 0.25 (along the axis 0.4);
  # across the axis, raised 0.2: up out through the cap H - 0.2 + r = 0.1;
  # separated above the cap: 0.4 - 0.25 - 0.05
  poses = [([0, 0, 0], eye), ([0, 0, 0.2], rx), ([0.05, 0, 0.4], rx)]
  expected = [-0.25, -0.1, 0.1]
  f = jax.jit(jax.vmap(lambda pa, ma: geom_distance(
      CAPSULE, jnp.asarray(cap), pa, ma, CYLINDER, jnp.asarray(cyl), jnp.zeros(3), jnp.eye(3))))
  r = f(jnp.asarray([p for p, _ in poses], jnp.float64), jnp.asarray([m for _, m in poses]))
  np.testing.assert_allclose(r.distance, expected, atol=1e-12)
  np.testing.assert_allclose(np.abs(np.asarray(r.normal[1])), [0, 0, 1], atol=1e-9)


# ----------------------------------------------------------------------------
# geom_clearance: fast conservative capsule-cylinder kernel
# (jaxsafe.distance.segment_cylinder). References: MuJoCo C, an independent
# numpy point-cylinder closed form minimised along the capsule axis (dense grid
# + bounded scalar refinement: an upper bound of the exact distance), exact
# grazing constructions, and the exact geom_distance when penetrating.
# ----------------------------------------------------------------------------

CAP_R, CAP_L = SIZES[CAPSULE][:2]
CYL_R, CYL_H = SIZES[CYLINDER][:2]


def np_point_cylinder(p):
  """Signed distance of local points (..., 3) to the solid cylinder (numpy)."""
  r = np.hypot(p[..., 0], p[..., 1])
  z = np.abs(p[..., 2])
  out = np.hypot(np.maximum(r - CYL_R, 0.0), np.maximum(z - CYL_H, 0.0))
  return np.where((r > CYL_R) | (z > CYL_H), out, np.maximum(r - CYL_R, z - CYL_H))


def np_capsule_cylinder_upper(pa, ma, pb, mb):
  """Upper bound (evaluated points) of the capsule-cylinder distance, per case."""
  from scipy.optimize import minimize_scalar
  out = np.zeros(len(pa))
  ts = np.linspace(-CAP_L, CAP_L, 4001)
  for i in range(len(pa)):
    c = mb[i].T @ (pa[i] - pb[i])
    u = mb[i].T @ ma[i][:, 2]
    f = lambda t: float(np_point_cylinder(c + t * u))
    vals = np_point_cylinder(c[None] + ts[:, None] * u[None])
    k = int(np.argmin(vals))
    lo, hi = ts[max(k - 1, 0)], ts[min(k + 1, len(ts) - 1)]
    res = minimize_scalar(f, bounds=(lo, hi), method="bounded",
                          options=dict(xatol=1e-13))
    out[i] = min(vals[k], res.fun) - CAP_R
  return out


def _frame_with_z(u, rng):
  """A rotation matrix whose third column is the unit vector u."""
  x = np.cross(u, rng.normal(size=3))
  x /= np.linalg.norm(x)
  return np.stack([x, np.cross(u, x), u], axis=1)


def grazing_capsule_cylinder(n, seed):
  """Capsules at exactly known distances eps from the cylinder's side, rim, caps.

  In the cylinder frame: a surface point q with an outward normal n of the
  normal cone at q (side: radial; cap: +-z; rim: any mix of the two). The
  capsule axis lies in the plane normal to n through q + (r + eps) n, so the
  cylinder (inside the half-space n.(x - q) <= 0) is exactly eps away.
  Returns world poses (pa, ma, pb, mb) and the exact distances.
  """
  rng = np.random.default_rng(seed)
  out = dict(pa=[], ma=[], pb=[], mb=[], exact=[])
  kinds = ["side", "rim", "cap"]
  eps_list = [1e-1, 1e-2, 1e-4, 1e-6, 1e-8]
  for i in range(n):
    kind = kinds[i % 3]
    phi = rng.uniform(0, 2 * np.pi)
    radial = np.array([np.cos(phi), np.sin(phi), 0.0])
    sz = rng.choice([-1.0, 1.0])
    if kind == "side":
      q = CYL_R * radial + rng.uniform(-CYL_H, CYL_H) * np.array([0, 0, 1.0])
      nrm = radial
    elif kind == "cap":
      q = rng.uniform(0, CYL_R) * radial + sz * CYL_H * np.array([0, 0, 1.0])
      nrm = np.array([0, 0, sz])
    else:
      beta = rng.uniform(0, np.pi / 2)
      q = CYL_R * radial + sz * CYL_H * np.array([0, 0, 1.0])
      nrm = np.cos(beta) * radial + np.sin(beta) * np.array([0, 0, sz])
    eps = eps_list[(i // 3) % len(eps_list)]
    u = np.cross(nrm, rng.normal(size=3))
    u /= np.linalg.norm(u)
    t0 = rng.uniform(-CAP_L, CAP_L)
    centre = q + (CAP_R + eps) * nrm - t0 * u
    mb = Rotation.random(random_state=rng).as_matrix()
    pb = rng.normal(size=3) * 0.5
    out["pa"].append(pb + mb @ centre)
    out["ma"].append(mb @ _frame_with_z(u, rng))
    out["pb"].append(pb)
    out["mb"].append(mb)
    out["exact"].append(eps)
  return {k: np.asarray(v) for k, v in out.items()}


@functools.lru_cache(maxsize=None)
def clearance_fn(ta, tb):
  sa, sb = np.asarray(SIZES[ta]), np.asarray(SIZES[tb])
  def one(pa, ma, pb, mb):
    return geometry.geom_clearance(ta, jnp.asarray(sa, pa.dtype), pa, ma, tb,
                                   jnp.asarray(sb, pa.dtype), pb, mb)
  return jax.jit(jax.vmap(one))


def clearance(ta, tb, pa, ma, pb, mb, dtype):
  args = [jnp.asarray(x, dtype) for x in (pa, ma, pb, mb)]
  return jax.tree.map(np.asarray, clearance_fn(ta, tb)(*args))


@functools.lru_cache(maxsize=None)
def separated_capsule_cylinder():
  """~300 separated poses: random (MuJoCo reference) and exact grazing ones."""
  c = make_cases(CAPSULE, CYLINDER, 300, seed=77)
  sep = c["mj"] > 1e-9
  g = grazing_capsule_cylinder(180, seed=78)
  pa = np.concatenate([c["pa"][sep], g["pa"]])
  ma = np.concatenate([c["ma"][sep], g["ma"]])
  pb = np.concatenate([c["pb"][sep], g["pb"]])
  mb = np.concatenate([c["mb"][sep], g["mb"]])
  upper = np_capsule_cylinder_upper(pa, ma, pb, mb)
  ns = int(sep.sum())
  mj = np.concatenate([c["mj"][sep], g["exact"]])
  exact = np.concatenate([np.full(ns, np.nan), g["exact"]])
  return pa, ma, pb, mb, mj, upper, exact


def test_clearance_capsule_cylinder_separated_exact_and_conservative():
  pa, ma, pb, mb, mj, upper, exact = separated_capsule_cylinder()
  assert len(pa) >= 300 and np.all(upper > 0)
  # the numpy reference itself: agrees with MuJoCo and the exact constructions
  np.testing.assert_allclose(upper, mj, atol=1e-6)
  known = np.isfinite(exact)
  np.testing.assert_allclose(upper[known], exact[known], atol=1e-12)
  for dtype, tol in ((jnp.float64, 1e-9), (jnp.float32, 1e-4)):
    for ta, tb in ((CAPSULE, CYLINDER), (CYLINDER, CAPSULE)):
      args = (pa, ma, pb, mb) if ta == CAPSULE else (pb, mb, pa, ma)
      r = clearance(ta, tb, *args, dtype)
      d = r.distance.astype(np.float64)
      assert r.distance.dtype == dtype
      np.testing.assert_allclose(d, upper, atol=tol)
      np.testing.assert_allclose(d, mj, atol=max(tol, 1e-6))
      # never above the exact value (upper >= exact; grazing values are exact)
      assert np.all(d <= upper), (dtype, np.max(d - upper))
      assert np.all(d[known] <= exact[known]), (dtype, np.max(d[known] - exact[known]))
      # witness convention point_b - point_a == distance * normal
      gap = r.point_b - r.point_a - r.distance[:, None] * r.normal
      assert np.max(np.abs(gap)) < (1e-9 if dtype == jnp.float64 else 1e-4)
      np.testing.assert_allclose(np.linalg.norm(r.normal, axis=1), 1.0, atol=1e-5)


def test_clearance_capsule_cylinder_penetrating_is_negative_upper_bound():
  """Touching/penetrating: negative and never below the exact geom_distance."""
  rng = np.random.default_rng(79)
  c = make_cases(CAPSULE, CYLINDER, 96, seed=80)
  # deep cases: the capsule axis through the cylinder (shifts of up to 0.15 m)
  pa = np.concatenate([c["pa"], c["pb"] + rng.normal(size=(96, 3)) * 0.08])
  ma = np.concatenate([c["ma"], c["ma"]])
  pb = np.concatenate([c["pb"], c["pb"]])
  mb = np.concatenate([c["mb"], c["mb"]])
  # 192 = N_CASES poses: the compiled convex kernel of the tests above serves
  exact = evaluate(CAPSULE, CYLINDER, pa, ma, pb, mb, jnp.float64)[0].distance
  pen = exact < 0
  assert pen.sum() >= 100
  r64 = clearance(CAPSULE, CYLINDER, pa, ma, pb, mb, jnp.float64)
  r32 = clearance(CAPSULE, CYLINDER, pa, ma, pb, mb, jnp.float32)
  for r, tol in ((r64, 1e-9), (r32, 1e-4)):  # float32: minus its rounding margin
    d = r.distance.astype(np.float64)
    assert np.all(d[pen] < 0)
    assert np.all(d[pen] >= exact[pen] - tol), np.min(d[pen] - exact[pen])
  # the axis-inside cases are upper bounds, strictly above the true depth
  assert np.any(r64.distance[pen] > exact[pen] + 1e-3)
  # where the capsule's axis stays outside, the value is exact (dilation)
  np.testing.assert_allclose(r64.distance[~pen], exact[~pen], atol=1e-6)


def test_clearance_gradient_and_other_pairs_unchanged():
  pa, ma, pb, mb, *_ = separated_capsule_cylinder()
  pa, ma, pb, mb = (jnp.asarray(x[:24]) for x in (pa, ma, pb, mb))
  sa, sb = jnp.asarray(SIZES[CAPSULE]), jnp.asarray(SIZES[CYLINDER])
  f = lambda a, b, cc, d: geometry.geom_clearance(CAPSULE, sa, a, b, CYLINDER, sb, cc, d)
  grad = jax.jit(jax.vmap(jax.grad(lambda *x: f(*x).distance, argnums=(0, 2))))
  ga, gb = grad(pa, ma, pb, mb)
  fv = jax.jit(jax.vmap(f))
  nrm = fv(pa, ma, pb, mb).normal
  np.testing.assert_allclose(ga, -nrm, atol=1e-7)  # envelope theorem
  np.testing.assert_allclose(gb, nrm, atol=1e-7)
  h = 1e-6
  e = jnp.zeros_like(pa).at[:, 0].set(h)
  fd = (fv(pa + e, ma, pb, mb).distance - fv(pa - e, ma, pb, mb).distance) / (2 * h)
  np.testing.assert_allclose(fd, ga[:, 0], atol=1e-6)
  # every other pair: the geom_distance kernel itself
  c = cases(SPHERE, BOX)
  a = clearance(SPHERE, BOX, c["pa"][:48], c["ma"][:48], c["pb"][:48], c["mb"][:48],
                jnp.float64)
  b = run(SPHERE, BOX, jnp.float64)   # the geom_distance results of the tests above
  np.testing.assert_allclose(a.distance, b.distance[:48], atol=1e-12)
  assert geometry.is_fast_clearance_pair(CAPSULE, CYLINDER)
  assert geometry.is_fast_clearance_pair(CYLINDER, CAPSULE)
  assert geometry.is_fast_clearance_pair(BOX, CAPSULE)
  assert not geometry.is_fast_clearance_pair(CYLINDER, BOX)


def test_clearance_capsule_box_vs_exact():
  """Capsule-box bisection kernel vs the exact closed-form geom_distance
  (itself tested against MuJoCo C and the brute force above)."""
  rng = np.random.default_rng(82)
  c = cases(CAPSULE, BOX)
  pa = np.concatenate([c["pa"], c["pb"] + rng.normal(size=(len(c["pa"]), 3)) * 0.1])
  ma, pb, mb = (np.concatenate([c[k], c[k]]) for k in ("ma", "pb", "mb"))
  exact = np.asarray(jax.jit(jax.vmap(lambda w, x, y, z: geom_distance(
      CAPSULE, jnp.asarray(SIZES[CAPSULE]), w, x, BOX, jnp.asarray(SIZES[BOX]), y, z
  ).distance))(*(jnp.asarray(v) for v in (pa, ma, pb, mb))))
  sep = exact > 0
  assert sep.sum() >= 80 and (~sep).sum() >= 100
  for dtype, tol in ((jnp.float64, 1e-9), (jnp.float32, 1e-4)):
    for ta, tb in ((CAPSULE, BOX), (BOX, CAPSULE)):
      args = (pa, ma, pb, mb) if ta == CAPSULE else (pb, mb, pa, ma)
      r = clearance(ta, tb, *args, dtype)
      d = r.distance.astype(np.float64)
      np.testing.assert_allclose(d[sep], exact[sep], atol=tol)
      assert np.all(d[sep] <= exact[sep] + (1e-12 if dtype == jnp.float64 else 0.0))
      assert np.all(d[~sep] < 0) and np.all(d[~sep] >= exact[~sep] - tol)
      gap = r.point_b - r.point_a - r.distance[:, None] * r.normal
      assert np.max(np.abs(gap[sep])) < (1e-9 if dtype == jnp.float64 else 1e-4)


def np_point_cylinder_subgradient(p):
  """A subgradient of :func:`np_point_cylinder` at local points (k, 3) (numpy).

  The gradient outside; inside and on the surface the normal of the nearer
  face (radial part 0 on the axis).
  """
  rho = np.hypot(p[:, 0], p[:, 1])
  er, ez = rho - CYL_R, np.abs(p[:, 2]) - CYL_H
  radial = np.zeros_like(p)
  on_axis = rho == 0
  radial[:, :2] = p[:, :2] / np.where(on_axis, 1.0, rho)[:, None]
  axial = np.zeros_like(p)
  axial[:, 2] = np.where(p[:, 2] >= 0, 1.0, -1.0)
  cr, cz = np.maximum(er, 0.0), np.maximum(ez, 0.0)
  d_out = np.hypot(cr, cz)
  d_safe = np.where(d_out > 0, d_out, 1.0)[:, None]
  g_out = (cr[:, None] * radial + cz[:, None] * axial) / d_safe
  g_in = np.where((er >= ez)[:, None], radial, axial)
  return np.where((d_out > 0)[:, None], g_out, g_in)


def test_point_cylinder_sd_and_slope_sign():
  """Closed-form point-cylinder sd vs numpy; slope sign vs a subgradient; convexity."""
  from jaxsafe.distance import closed_form as cf
  from jaxsafe.distance import segment_cylinder as sc
  rng = np.random.default_rng(81)
  p = rng.normal(size=(400, 3)) * 0.3
  p[:40, :2] = 0.0  # on the axis
  p[40:80, 2] = np.sign(p[40:80, 2]) * CYL_H  # on the caps' planes
  a = rng.normal(size=(400, 3))
  a /= np.linalg.norm(a, axis=1, keepdims=True)
  R, H = jnp.float64(CYL_R), jnp.float64(CYL_H)
  sd = jax.jit(jax.vmap(lambda x: cf.cylinder_point(jnp.zeros(3), jnp.eye(3), R, H, x)[0]))(
      jnp.asarray(p))
  np.testing.assert_allclose(sd, np_point_cylinder(p), atol=1e-14)
  g = np_point_cylinder_subgradient(p)
  slope = np.asarray(jax.jit(jax.vmap(lambda x, u: sc._slope(x, u, R, H)))(
      jnp.asarray(p), jnp.asarray(a)))
  ga = np.sum(np.asarray(g) * a, axis=1)
  assert np.all(np.sign(slope) == np.sign(np.where(np.abs(ga) < 1e-15, 0.0, ga)))
  # the subgradient inequality sd(p + s a) >= sd(p) + s g.a (convexity)
  for s in (-0.05, 0.05):
    assert np.all(np_point_cylinder(p + s * a) >= np_point_cylinder(p) + s * ga - 1e-12)


@pytest.mark.parametrize("kernel", [geometry.geom_distance, geometry.geom_clearance],
                         ids=["distance", "clearance"])
def test_sphere_as_capsule_kernel_equals_the_sphere_kernel(kernel):
  """kernel_types / kernel_sizes (the grouping of jaxsafe.scene.clearance.pair_values): a sphere
  evaluated as a capsule of half-length 0 gives the sphere kernels' distance."""
  T = mujoco.mjtGeom
  sphere, capsule, plane = int(T.mjGEOM_SPHERE), int(T.mjGEOM_CAPSULE), int(T.mjGEOM_PLANE)
  assert geometry.kernel_types(sphere, int(T.mjGEOM_BOX)) == (sphere, int(T.mjGEOM_BOX))
  assert geometry.kernel_types(sphere, int(T.mjGEOM_CYLINDER))[0] == sphere
  rng = np.random.default_rng(5)
  sizes = {sphere: [0.07, 0.3, 0.2], capsule: [0.05, 0.2, 0.0], plane: [0.0, 0.0, 0.01]}
  for ta, tb in ((sphere, sphere), (sphere, capsule), (capsule, sphere), (plane, sphere)):
    ka, kb = geometry.kernel_types(ta, tb)
    assert sphere not in (ka, kb)
    for _ in range(20):
      pos = rng.uniform(-0.3, 0.3, (2, 3))
      mat = Rotation.random(2, random_state=rng).as_matrix()
      sa, sb = np.array(sizes[ta]), np.array(sizes[tb])
      own = kernel(ta, sa, pos[0], mat[0], tb, sb, pos[1], mat[1])
      ka_s = geometry.kernel_sizes([ta], [sa])[0]
      kb_s = geometry.kernel_sizes([tb], [sb])[0]
      assert ka_s[1] == 0.0 or ta != sphere   # the stale size[1] of a sphere is not used
      merged = kernel(ka, ka_s, pos[0], mat[0], kb, kb_s, pos[1], mat[1])
      np.testing.assert_allclose(float(merged.distance), float(own.distance), atol=1e-12)


def test_small_products_match_matmul():
  """The product-sums the FK and the kernels use instead of small dots equal matmul."""
  from jaxsafe.distance._util import mat_mat, mat_t_vec, mat_vec
  rng = np.random.default_rng(3)
  a = rng.normal(size=(5, 4, 3, 3))
  b = rng.normal(size=(5, 4, 3, 3))
  v = rng.normal(size=(4, 3))
  np.testing.assert_allclose(mat_mat(a, b), a @ b, rtol=1e-13, atol=1e-14)
  np.testing.assert_allclose(mat_vec(a, v), np.einsum("...ij,...j->...i", a, v),
                             rtol=1e-13, atol=1e-14)
  np.testing.assert_allclose(mat_t_vec(a, v), np.einsum("...ji,...j->...i", a, v),
                             rtol=1e-13, atol=1e-14)
  jac = rng.normal(size=(6, 3, 7))   # non-square: a normal times a (3, n) Jacobian
  nrm = rng.normal(size=(6, 3))
  np.testing.assert_allclose(mat_t_vec(jac, nrm), np.einsum("bi,bij->bj", nrm, jac),
                             rtol=1e-13, atol=1e-14)
