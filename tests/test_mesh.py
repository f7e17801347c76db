"""Mesh geoms (their convex hulls, as MuJoCo collides them): distances, scenes, bounds.

References:
  * MuJoCo C ``mj_geomDistance`` (float64, separated pairs within 1e-6 m);
  * an independent one: scipy's hull of the same vertices, a QP over convex
    combinations of the vertex sets (SLSQP) for separated pairs, and the
    separating-axis maximum over the polytopes' face normals and edge-edge
    cross products (exact for polytopes) for penetrating ones;
  * finite motion (the hull's vertices moved by joint rotations) for the
    motion bounds; a dense MuJoCo C rollout of the stop for the ASB.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial import ConvexHull

from jaxsafe.distance import geometry
from jaxsafe.scene import Scene
from jaxsafe.scene import hulls, motion
from mesh_models import cloud, mesh_arm_xml, vertex_attr, write_obj, write_stl

jax.config.update("jax_enable_x64", True)

MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
PARTNERS = {"sphere": "size='0.12'", "capsule": "size='0.08 0.2'", "box": "size='0.2 0.12 0.08'",
            "cylinder": "size='0.15 0.2'", "ellipsoid": "size='0.15 0.2 0.08'",
            "mesh": "mesh='m2'", "plane": "size='0 0 1'"}
NAMES = list(PARTNERS)


def _pair_model():
  rng = np.random.default_rng(3)
  pts1 = cloud(rng, 20, (0.2, 0.1, 0.15))
  pts2 = cloud(rng, 12, (0.1, 0.2, 0.1))
  bodies = "".join(f'<body name="p_{k}" mocap="true" pos="{i + 2} 0 0">'
                   f'<geom name="{k}" type="{k}" {v}/></body>' for i, (k, v) in
                   enumerate(PARTNERS.items()))
  xml = f"""<mujoco><asset><mesh name="m1" vertex="{vertex_attr(pts1)}"/>
    <mesh name="m2" vertex="{vertex_attr(pts2)}"/></asset>
    <worldbody><body name="a" mocap="true"><geom name="hull" type="mesh" mesh="m1"/></body>
    {bodies}</worldbody></mujoco>"""
  m = mujoco.MjModel.from_xml_string(xml)
  m.opt.ccd_tolerance = 1e-12
  m.opt.ccd_iterations = 1000
  return m


def _unit(rng):
  q = rng.normal(size=4)
  return q / np.linalg.norm(q)


@pytest.fixture(scope="module")
def cases():
  """Random poses of the hull against every partner (about half penetrating), with
  MuJoCo C's distance, world poses and the partners' world vertex sets."""
  m = _pair_model()
  d = mujoco.MjData(m)
  rng = np.random.default_rng(4)
  rows = []
  for k in range(len(NAMES)):
    for _ in range(12):
      d.mocap_pos[:] = m.body_pos[1:]
      d.mocap_pos[0] = rng.normal(size=3) * 0.03
      d.mocap_quat[0] = _unit(rng)
      d.mocap_pos[k + 1] = rng.normal(size=3) * rng.choice([0.12, 0.25, 0.5])
      d.mocap_quat[k + 1] = _unit(rng)
      mujoco.mj_kinematics(m, d)
      ft = np.zeros(6)
      ref = mujoco.mj_geomDistance(m, d, 0, k + 1, 10.0, ft)
      rows.append((k, ref, d.geom_xpos.copy(), d.geom_xmat.reshape(-1, 3, 3).copy()))
  return m, rows


@pytest.fixture(scope="module")
def kernel(cases):
  """The scene path's kernels, jitted once each: ``hull_distance`` (polytope search for
  sphere, capsule, box and mesh partners, the general one for cylinder and ellipsoid)
  on ``hull_table`` rows, and the plane's closed form."""
  m, _ = cases
  table = hulls.hull_table(m, np.arange(m.ngeom))
  row = lambda i, dt: jax.tree.map(lambda x: jnp.asarray(x)[i].astype(dt), table)

  def pairs(polytope):
    def one(gb, pa, ma, pb, mb):
      return geometry.hull_distance(pa, ma, row(0, pa.dtype), pb, mb, row(gb, pa.dtype),
                                    polytope=polytope).distance
    return jax.jit(jax.vmap(one))

  def plane(gb, pa, ma, pb, mb):
    return geometry.geom_distance(PLANE, jnp.ones(3, pa.dtype), pb, mb, MESH, jnp.zeros(3, pa.dtype),
                                  pa, ma, data_b=row(0, pa.dtype)).distance
  fns = {"polytope": pairs(True), "general": pairs(False), "plane": jax.jit(jax.vmap(plane))}

  def kind(name):
    if name == "plane":
      return "plane"
    return "polytope" if geometry.is_polytope_pair(MESH, int(m.geom_type[NAMES.index(name) + 1])) \
        else "general"

  def run(rows, dtype, only=tuple(fns)):
    out = np.full(len(rows), np.nan)
    kinds = np.array([kind(NAMES[r[0]]) for r in rows])
    for k in only:
      f = fns[k]
      sel = np.flatnonzero(kinds == k)
      cast = lambda x: jnp.asarray(np.stack(x), dtype)
      gb = jnp.asarray([rows[i][0] + 1 for i in sel])
      out[sel] = np.asarray(f(gb, cast([rows[i][2][0] for i in sel]),
                              cast([rows[i][3][0] for i in sel]),
                              cast([rows[i][2][rows[i][0] + 1] for i in sel]),
                              cast([rows[i][3][rows[i][0] + 1] for i in sel])), float)
    return out

  return run


NAMES_ARR = np.array(NAMES)


def _world(v, p, R):
  return np.asarray(v) @ R.T + p


def _qp_distance(A, B):
  """min |x - y| over x in conv(A), y in conv(B) (SLSQP on the barycentric weights)."""
  na, nb = len(A), len(B)
  fun = lambda w: np.sum((w[:na] @ A - w[na:] @ B) ** 2)
  jac = lambda w: np.concatenate([2 * A @ (w[:na] @ A - w[na:] @ B),
                                  -2 * B @ (w[:na] @ A - w[na:] @ B)])
  cons = [{"type": "eq", "fun": lambda w: np.sum(w[:na]) - 1},
          {"type": "eq", "fun": lambda w: np.sum(w[na:]) - 1}]
  w0 = np.concatenate([np.full(na, 1 / na), np.full(nb, 1 / nb)])
  r = minimize(fun, w0, jac=jac, bounds=[(0, 1)] * (na + nb), constraints=cons,
               method="SLSQP", options={"ftol": 1e-16, "maxiter": 500})
  return float(np.sqrt(max(r.fun, 0.0)))


def _edges(points):
  if len(points) == 1:
    return np.zeros((0, 3))
  if len(points) == 2:
    return points[1:] - points[:1]
  h = ConvexHull(points)
  e = {tuple(sorted((s[i], s[(i + 1) % 3]))) for s in h.simplices for i in range(3)}
  return np.array([points[b] - points[a] for a, b in e])


def _faces(points):
  return ConvexHull(points).equations[:, :3] if len(points) > 3 else np.zeros((0, 3))


def _sat(A, B):
  """max over the polytopes' separating axes of min_B n.b - max_A n.a (exact when the
  two convex hulls overlap; a lower bound otherwise)."""
  ea, eb = _edges(A), _edges(B)
  dirs = [_faces(A), _faces(B)]
  if len(ea) and len(eb):
    dirs.append(np.cross(ea[:, None], eb[None]).reshape(-1, 3))
  D = np.concatenate(dirs)
  D = D[np.linalg.norm(D, axis=1) > 1e-12]
  D = D / np.linalg.norm(D, axis=1)[:, None]
  D = np.concatenate([D, -D])
  return float(np.max((B @ D.T).min(0) - (A @ D.T).max(0)))


def _mesh_points(m, g):
  """Every vertex of mesh geom g as MuJoCo stores it (geom frame), not only the hull's."""
  mesh = m.geom_dataid[g]
  return m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]].astype(float)


def _independent(m, row):
  """Signed distance of the hull to a polytope partner or a dilated point/segment core
  (scipy only), or None for the smooth partners without one (cylinder, ellipsoid, plane)."""
  k, _, pos, mat = row
  name, g = NAMES[k], k + 1
  A = _world(_mesh_points(m, 0), pos[0], mat[0])   # all vertices: scipy finds the hull
  size = m.geom_size[g]
  radius = 0.0
  if name == "mesh":
    B = _world(_mesh_points(m, g), pos[g], mat[g])
  elif name == "box":
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * size
    B = _world(corners, pos[g], mat[g])
  elif name == "sphere":
    B, radius = pos[g][None], size[0]
  elif name == "capsule":
    B, radius = np.stack([pos[g] - size[1] * mat[g][:, 2], pos[g] + size[1] * mat[g][:, 2]]), size[0]
  else:
    return None
  core = _qp_distance(A, B)
  if core < 1e-7:
    core = _sat(A, B)
  return core - radius


def test_hull_is_mujocos_and_in_the_geom_frame(cases):
  """The hull's world vertices are MuJoCo's mesh vertices placed by geom_xpos/xmat, and
  scipy's hull of all mesh vertices has the same vertex set."""
  m, rows = cases
  v, nrm = hulls.geom_hull(m, 0)
  allv = m.mesh_vert[m.mesh_vertadr[0]:m.mesh_vertadr[0] + m.mesh_vertnum[0]].astype(float)
  sp = ConvexHull(allv)
  assert sorted(map(tuple, allv[sp.vertices])) == sorted(map(tuple, v))
  np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-12)
  # outward: every vertex on the inner side of every face plane
  offs = np.einsum("fi,fi->f", nrm, v[[np.argmax(v @ n) for n in nrm]])
  assert np.all(v @ nrm.T <= offs + 1e-12)
  # geom frame: the hull placed by geom_xpos / geom_xmat is where MuJoCo collides it
  d = mujoco.MjData(m)
  d.mocap_pos[:] = m.body_pos[1:]
  d.mocap_quat[0] = np.array([0.8, 0.2, -0.3, 0.1]) / np.linalg.norm([0.8, 0.2, -0.3, 0.1])
  mujoco.mj_kinematics(m, d)
  ft = np.zeros(6)
  far = mujoco.mj_geomDistance(m, d, 0, 1, 10.0, ft)  # hull vs the sphere at (2, 0, 0)
  A = _world(v, d.geom_xpos[0], d.geom_xmat[0].reshape(3, 3))
  assert far == pytest.approx(_qp_distance(A, d.geom_xpos[1][None]) - 0.12, abs=1e-6)


def test_mesh_distances_vs_mujoco_and_independent(cases, kernel):
  """float64: separated pairs within 1e-6 m of MuJoCo C; penetrating pairs never above
  MuJoCo's value; against the independent hull reference within 1e-6 m (separated, and
  penetrating mesh-mesh), never above it otherwise."""
  m, rows = cases
  out = kernel(rows, jnp.float64)
  ref = np.array([r[1] for r in rows])
  names = NAMES_ARR[[r[0] for r in rows]]
  assert np.sum(ref < 0) >= 15 and np.sum(ref > 0) >= 30, "both regimes covered"
  sep = ref > 1e-6
  np.testing.assert_allclose(out[sep], ref[sep], atol=1e-6)
  assert np.all(out[~sep] <= ref[~sep] + 1e-9), "never optimistic vs MuJoCo in penetration"
  # MuJoCo's mesh-mesh penetration is its polytope solver's: exact there
  mm = ~sep & (names == "mesh")
  np.testing.assert_allclose(out[mm], ref[mm], atol=1e-6)
  for i, row in enumerate(rows):
    ind = _independent(m, row)
    if ind is None:
      continue
    assert out[i] <= ind + 1e-7, (names[i], out[i], ind)
    if ind > 1e-6 or names[i] == "mesh":
      assert out[i] == pytest.approx(ind, abs=1e-6), (names[i], out[i], ind)
    else:   # mesh vs primitive penetration: a conservative lower bound, close
      assert out[i] >= ind - 1e-3, (names[i], out[i], ind)


@pytest.mark.parametrize("kinds", [("polytope", "plane"),
                                   pytest.param(("general",), marks=pytest.mark.slow)])
def test_mesh_distances_float32_never_optimistic(cases, kernel, kinds):
  """float32 never above the float64 value (rounding margin), and close to it."""
  m, rows = cases
  ref = kernel(rows, jnp.float64)
  out = kernel(rows, jnp.float32, kinds)
  sel = ~np.isnan(out)
  assert sel.sum() >= 24
  assert np.all(out[sel] <= ref[sel] + 1e-9)
  assert np.max(ref[sel] - out[sel]) < 2e-4


def test_nonfinite_pose_or_hull_gives_nan():
  v = np.eye(4, 3)
  for pos, verts in ((jnp.array([jnp.nan, 0, 0]), v), (jnp.zeros(3), np.where(v > 0, np.inf, v))):
    h = geometry.MeshHull(jnp.asarray(verts), jnp.asarray(np.eye(3)))
    r = geometry.geom_distance(PLANE, jnp.ones(3), jnp.zeros(3), jnp.eye(3), MESH, jnp.zeros(3),
                               pos, jnp.eye(3), data_b=h)
    assert np.isnan(float(r.distance))
  with pytest.raises(ValueError, match="hull"):
    geometry.geom_distance(MESH, jnp.zeros(3), jnp.zeros(3), jnp.eye(3), MESH, jnp.zeros(3),
                           jnp.ones(3), jnp.eye(3))


# ----------------------------------------------------------------- scenes
@pytest.fixture(scope="module")
def arm():
  return Scene.from_mjcf(mesh_arm_xml())


def _mj_pairs(scene, q):
  m = scene.mj_model
  m.opt.ccd_tolerance = 1e-12
  m.opt.ccd_iterations = 1000
  d = mujoco.MjData(m)
  d.qpos[scene.qpos_adr] = q
  mujoco.mj_kinematics(m, d)
  ft = np.zeros(6)
  return np.array([mujoco.mj_geomDistance(m, d, a, b, 10.0, ft) for a, b in scene.pairs])


@pytest.fixture(scope="module")
def arm_distances(arm):
  return jax.jit(jax.vmap(arm.pair_distance_values))


# compile-heavy (the mesh kernels over a whole arm): CI runs it with -m slow
@pytest.mark.slow
def test_mesh_arm_scene_distances_match_mujoco(arm, arm_distances):
  """Every pair type with a mesh (each primitive, a mesh obstacle, the floor, self pairs)."""
  types = {tuple(sorted(arm.mj_model.geom_type[p])) for p in arm.pairs}
  assert len(types) == 7 and arm.num_self_pairs > 0
  rng = np.random.default_rng(0)
  qs = rng.uniform(-2.5, 2.5, (6, arm.n))
  out = np.asarray(arm_distances(jnp.asarray(qs)))
  for q, o in zip(qs, out):
    ref = _mj_pairs(arm, q)
    sep = ref > 1e-6
    np.testing.assert_allclose(o[sep], ref[sep], atol=1e-6)
    assert np.all(o[~sep] <= ref[~sep] + 1e-9)


@pytest.mark.slow
def test_mesh_arm_body_clearances_and_rows(arm):
  """body_clearances (the controller's and the ASB's path): screened mesh pairs get a
  capsule lower bound, the evaluated ones MuJoCo's distance; the F_O row of the closest
  pair is -d distance / dq."""
  q = jnp.array([0.3, 0.5, -0.7])
  bc = jax.jit(arm.body_clearances)(q)
  ref = _mj_pairs(arm, np.asarray(q))
  d, ev = np.asarray(bc.pair_distance), np.asarray(bc.pair_evaluated)
  assert np.all(d <= ref + 1e-9)
  assert 0 < np.sum(~ev) and np.all(ev[arm.pair_is_self])
  np.testing.assert_allclose(d[ev & (ref > 0)], ref[ev & (ref > 0)], atol=1e-6)
  # F_O row = -d distance / dq (finite differences of MuJoCo's distance of the pair)
  p = int(bc.pair[0])
  h = 1e-6
  fd = np.array([(_mj_pairs(arm, np.asarray(q) + h * e)[p] - _mj_pairs(arm, np.asarray(q) - h * e)[p])
                 / (2 * h) for e in np.eye(arm.n)])
  np.testing.assert_allclose(np.asarray(bc.jacobian[0]), -fd, atol=1e-5)


def test_mesh_motion_bounds_hold_under_finite_motion(arm):
  """Rotating one joint by a small angle moves no hull vertex further than the global
  bound L, nor than the local lever at the start, per radian."""
  m = arm.mj_model
  d = mujoco.MjData(m)
  rng = np.random.default_rng(5)
  plan = arm.local_motion
  verts = [hulls.geom_hull(m, int(g))[0] for g in arm.robot_geoms]
  lever_fn = jax.jit(lambda q: motion.local_levers(plan, *arm.robot_kinematics(q)))

  def world_verts(q):
    d.qpos[arm.qpos_adr] = q
    mujoco.mj_kinematics(m, d)
    return [_world(v, d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3))
            for v, g in zip(verts, arm.robot_geoms)]

  ratios = []
  for _ in range(8):
    q = rng.uniform(-2.5, 2.5, arm.n)
    lever = np.asarray(lever_fn(jnp.asarray(q)))
    base = world_verts(q)
    for j in range(arm.n):
      delta = 1e-4
      moved = world_verts(q + delta * np.eye(arm.n)[j])
      for gi in range(len(verts)):
        speed = np.max(np.linalg.norm(moved[gi] - base[gi], axis=1)) / delta
        assert speed <= arm.motion_bound[gi, j] * (1 + 1e-3) + 1e-9
        assert speed <= lever[gi, j] * (1 + 1e-3) + 1e-9
        if lever[gi, j] > 0:
          ratios.append(speed / lever[gi, j])
  assert max(ratios) > 0.5, "the lever is not vacuous"


@pytest.mark.slow
def test_mesh_arm_certified_asb_vs_mujoco_rollout(arm):
  """No "safe" of the certified check that a MuJoCo C rollout of the stop refutes."""
  import functools

  from jaxsafe import asb
  from test_asb import _mj_reference
  lim = arm.limits
  rng = np.random.default_rng(2)
  B, dt = 48, 0.01
  q = rng.uniform(-2.5, 2.5, (B, arm.n))
  qd = rng.uniform(-1.5, 1.5, (B, arm.n))
  r = jax.jit(functools.partial(asb.asb_check, arm))(lim, q, qd, dt)
  safe = np.asarray(r.safe)
  ref = _mj_reference(arm, lim, q, qd, dt, arm.clearance)
  refuted = [i for i in range(B) if safe[i] and not ref[i][0]]
  assert not refuted
  ref_safe = np.array([x[0] for x in ref])
  assert safe.sum() >= 0.5 * ref_safe.sum(), (safe.sum(), ref_safe.sum())


# ------------------------------------------------------- MJCF as people write it
def test_menagerie_style_mjcf_with_include_meshdir_obj_stl(tmp_path):
  """include + meshdir + OBJ and STL files + default classes + a visual mesh: loads from
  the file path, the hulls are the files' points, distances match MuJoCo."""
  rng = np.random.default_rng(8)
  (tmp_path / "assets").mkdir()
  link = cloud(rng, 16, (0.04, 0.04, 0.15), (0, 0, 0.15))
  rock = cloud(rng, 14, (0.08, 0.08, 0.08))
  write_obj(tmp_path / "assets" / "link.obj", link)
  write_stl(tmp_path / "assets" / "rock.stl", rock)
  (tmp_path / "robot.xml").write_text("""<mujoco model="robot">
  <compiler meshdir="assets"/>
  <default><default class="visual"><geom contype="0" conaffinity="0" group="2"/></default>
    <default class="collision"><geom group="3" type="mesh"/></default></default>
  <asset><mesh name="link" file="link.obj"/><mesh name="rock" file="rock.stl"/></asset>
  <worldbody><body name="l1" pos="0 0 0.1"><joint name="a" axis="0 0 1" range="-3 3"/>
    <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
    <body name="l2" pos="0 0 0.3"><joint name="b" axis="0 1 0" range="-2 2"/>
      <geom class="visual" type="mesh" mesh="link" name="l2_visual"/>
      <geom class="collision" mesh="link" name="l2_collision"/></body></body></worldbody>
  </mujoco>""")
  (tmp_path / "scene.xml").write_text("""<mujoco><include file="robot.xml"/>
  <worldbody><geom name="floor" type="plane" size="0 0 1"/>
    <geom name="rock" type="mesh" mesh="rock" pos="0.3 0.1 0.4"/></worldbody></mujoco>""")
  scene = Scene.from_mjcf(os.fspath(tmp_path / "scene.xml"))
  names = {scene.pair_names(p) for p in range(scene.num_pairs)}
  assert names == {("l2_collision", "floor"), ("l2_collision", "rock")}
  m = scene.mj_model
  g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "rock")
  v = hulls.geom_hull(m, g)[0]
  # the STL's float32 points, recentred by MuJoCo (geom_pos holds the offset)
  want = np.asarray(rock, np.float32).astype(float)
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  world = _world(v, d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)) - np.array([0.3, 0.1, 0.4])
  hull_pts = want[ConvexHull(want).vertices]
  dist = np.linalg.norm(world[:, None] - hull_pts[None], axis=2)
  assert np.all(dist.min(axis=1) < 1e-5) and len(world) == len(hull_pts)
  q = np.array([0.4, 0.7])
  out = np.asarray(jax.jit(scene.pair_distance_values)(jnp.asarray(q)))
  np.testing.assert_allclose(out, _mj_pairs(scene, q), atol=1e-6)


def test_unsupported_features_refused_by_name():
  base = """<mujoco><asset>{asset}</asset><worldbody>{env}
    <body name="l1"><joint name="a" axis="0 0 1"/><joint name="f" type="slide" axis="1 0 0"
      range="0 0.04"/><geom name="arm" type="capsule" size="0.05" fromto="0 0 0 0.5 0 0"/>
    </body><body name="l2" pos="0 1 0"><joint name="c" axis="0 0 1"/>
      <geom name="arm2" type="capsule" size="0.05" fromto="0 0 0 0.5 0 0"/></body>
    </worldbody>{eq}</mujoco>"""
  hf = '<hfield name="ground" nrow="2" ncol="2" size="1 1 0.1 0.1"/>'
  with pytest.raises(ValueError, match="'terrain'.*hfield"):
    Scene.from_mjcf(base.format(asset=hf, env='<geom name="terrain" type="hfield" '
                                'hfield="ground" pos="2 0 0"/>', eq=""))
  eq = '<equality><joint name="couple" joint1="f" joint2="c"/></equality>'
  with pytest.raises(ValueError, match="'couple'.*'f'.*'c'"):
    Scene.from_mjcf(base.format(asset="", env='<geom name="post" type="sphere" size="0.1" '
                                'pos="2 0 0"/>', eq=eq))
  # both coupled joints held (not robot joints): loads
  s = Scene.from_mjcf(base.format(asset="", env='<geom name="post" type="sphere" size="0.1" '
                                  'pos="2 0 0"/>', eq=eq), joints=["a"])
  assert s.joint_names == ("a",)
  flat = '<mesh name="flat" vertex="0 0 0 1 0 0 0 1 0 1 1 0"/>'
  with pytest.raises(ValueError):
    Scene.from_mjcf(base.format(asset=flat, env='<geom name="sheet" type="mesh" mesh="flat" '
                                'pos="2 0 0"/>', eq=""))


def _bundled_mesh_scene():
  from jaxsafe.scene import models_dir
  return Scene.from_mjcf(os.path.join(models_dir(), "scene_mesh_clutter.xml"))


def test_bundled_mesh_arm_loads():
  """models/scene_mesh_clutter.xml: the 7-DOF mesh arm, every robot geom a mesh, a pair
  of each obstacle type, clear of everything at q = 0 (MuJoCo C)."""
  scene = _bundled_mesh_scene()
  m = scene.mj_model
  assert scene.n == 7 and np.all(m.geom_type[scene.robot_geoms] == MESH)
  assert {int(m.geom_type[g]) for g in scene.pairs[:, 1]} == {0, 2, 3, 4, 5, 6, 7}
  assert np.all(_mj_pairs(scene, np.zeros(7)) > scene.clearance)


@pytest.mark.slow
def test_bundled_mesh_arm_distances_match_mujoco():
  scene = _bundled_mesh_scene()
  f = jax.jit(jax.vmap(scene.pair_distance_values))
  rng = np.random.default_rng(1)
  qs = rng.uniform(np.asarray(scene.limits.q_min), np.asarray(scene.limits.q_max), (4, 7))
  for q, o in zip(qs, np.asarray(f(jnp.asarray(qs)))):
    ref = _mj_pairs(scene, q)
    sep = ref > 1e-6
    np.testing.assert_allclose(o[sep], ref[sep], atol=1e-6)
    assert np.all(o[~sep] <= ref[~sep] + 1e-9)


def test_urdf_arm_with_stl_collision_mesh_loads(tmp_path):
  """MuJoCo compiles the URDF itself (Scene.from_mjcf on the .urdf path): collision meshes
  become mesh geoms whose hulls are the STL's points; limits come from the URDF's range."""
  rng = np.random.default_rng(9)
  link = cloud(rng, 12, (0.03, 0.03, 0.12), (0, 0, 0.12))
  write_stl(tmp_path / "link.stl", link)
  (tmp_path / "arm.urdf").write_text("""<robot name="arm">
  <mujoco><compiler discardvisual="true" strippath="false"/></mujoco>
  <link name="base"><collision><geometry><box size="0.2 0.2 0.05"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="upper"><collision><geometry><mesh filename="link.stl"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fore"><collision><geometry><cylinder radius="0.03" length="0.2"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="2" effort="10"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2" effort="10"/></joint>
</robot>""")
  m = mujoco.MjModel.from_xml_path(os.fspath(tmp_path / "arm.urdf"))
  meshes = np.flatnonzero(m.geom_type == MESH)
  assert len(meshes) == 1
  # the robot is the URDF; a fixed base link is environment (merged into the world)
  scene = Scene.from_mjcf(os.fspath(tmp_path / "arm.urdf"), self_collision=True)
  assert scene.joint_names == ("shoulder", "elbow")
  np.testing.assert_allclose(m.jnt_range, [[-1.5, 1.5], [-2, 2]])
  assert int(meshes[0]) in scene.robot_geoms and scene.hulls is not None
  v = hulls.geom_hull(m, int(meshes[0]))[0]
  want = np.asarray(link, np.float32).astype(float)
  assert len(v) == len(ConvexHull(want).vertices)
