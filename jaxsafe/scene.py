"""A robot arm in a static scene: collision pairs, kinematics, distances, F_O rows.

A :class:`Scene` is built once from an MJCF model (``Scene.from_mjcf``). It
decides which bodies are the robot, finds the (robot geom, environment geom)
pairs MuJoCo itself would collide, and evaluates, for one joint configuration
``q`` (vmap for batches):

* :meth:`Scene.distances` -- signed distance, witness points and normal of every
  pair, and the closest pair of every robot body;
* :meth:`Scene.obstacle_rows` -- the collision-avoidance control constraint
  F_O (22) of Rubrecht et al. (2012), one row per robot body (the paper keeps
  the shortest distance of each segment): ``J_AB qdot(k+1) <= d / dt``.

Robot vs environment. The robot joints are the hinge/slide joints named in
``joints`` (default: all of them). Robot bodies are the bodies in the kinematic
subtree of a robot joint; everything else -- the world body, fixed bodies,
bodies moved only by other joints -- is environment. Other joints are held at
``qpos0``.

Pairs follow MuJoCo's rules (``mj_collision``): a geom pair is checked if its
``contype``/``conaffinity`` bits match, its bodies are not in an ``<exclude>``,
and the bodies are not welded together (same ``body_weldid``); MuJoCo's
parent-child filter (skipping a body and its parent unless one is welded to the
world; disabled by ``<flag filterparent="disable"/>``) is applied too -- for
robot-environment pairs it can only matter for the robot's root link mounted on
a moving environment body. Explicit ``<pair>`` elements are always kept (their
geoms need no matching bits). Visual geoms (``contype = conaffinity = 0``) are
ignored unless named in a ``<pair>``. Robot-robot and environment-environment
pairs are never returned.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from jaxsafe.geometry import GeomDistance, geom_clearance, geom_distance, is_fast_clearance_pair
from jaxsafe.limits import JointLimits

__all__ = ["Scene", "SceneDistances", "load_bundled_scene", "BUNDLED_SCENES",
           "models_dir"]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)

BUNDLED_SCENES = ("cutterhead", "plane", "empty")


def models_dir() -> str:
  """Directory of the bundled MJCF models.

  ``jaxsafe/models`` in an installed wheel (``pyproject.toml`` maps the
  repository's ``models/`` there), else ``models/`` next to the package (a
  source checkout or an editable install).
  """
  here = os.path.dirname(os.path.abspath(__file__))
  for candidate in (os.path.join(here, "models"), os.path.join(os.path.dirname(here), "models")):
    if os.path.isfile(os.path.join(candidate, "arm6.xml")):
      return candidate
  raise FileNotFoundError(
      f"jaxsafe: the bundled MJCF models (arm6.xml, scene_*.xml) are neither in "
      f"{os.path.join(here, 'models')} nor in {os.path.join(os.path.dirname(here), 'models')}")


def load_bundled_scene(name: str = "cutterhead", **kwargs) -> "Scene":
  """Loads ``models/scene_<name>.xml`` (one of :data:`BUNDLED_SCENES`)."""
  if name not in BUNDLED_SCENES:
    raise ValueError(f"unknown bundled scene {name!r}; choose from {BUNDLED_SCENES}")
  return Scene.from_mjcf(os.path.join(models_dir(), f"scene_{name}.xml"),
                         **kwargs)


class SceneDistances(NamedTuple):
  """Distances of all pairs at one configuration.

  Attributes:
    distance: (P,) signed distance of each pair [m] (negative: penetration).
    point_a: (P, 3) witness point on the robot geom [m].
    point_b: (P, 3) witness point on the environment geom [m].
    normal: (P, 3) unit normal from the robot geom to the environment geom.
    body_distance: (nbody,) smallest pair distance of each robot body [m]
      (+inf for a body without pairs).
    body_pair: (nbody,) int32 index into ``scene.pairs`` of that closest pair
      (-1 for a body without pairs).
  """

  distance: jax.Array
  point_a: jax.Array
  point_b: jax.Array
  normal: jax.Array
  body_distance: jax.Array
  body_pair: jax.Array


def _name(m, objtype, i):
  n = mujoco.mj_id2name(m, objtype, i)
  return n if n else f"<{mujoco.mjtObj(objtype).name[6:].lower()} {i}>"


def _float_leaves(tree, dtype):
  def cast(x):
    if isinstance(x, (jax.Array, np.ndarray)) and jnp.issubdtype(x.dtype, jnp.floating):
      return jnp.asarray(x, dtype)
    return x
  return jax.tree_util.tree_map(cast, tree)


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
  """A robot in a static environment (build with :meth:`from_mjcf`).

  A Scene is static model data: pass it to functions as a closure or a static
  argument (it hashes by identity), not as a traced pytree.

  Attributes:
    mj_model: the MuJoCo model.
    mjx_model: the MJX model (device arrays in the default float dtype).
    joint_names: names of the n robot joints, in model order.
    joint_ids: (n,) MuJoCo joint ids; qpos_adr: (n,) their qpos addresses.
    pairs: (P, 2) int MuJoCo geom ids (robot geom, environment geom).
    robot_bodies: (nbody,) MuJoCo body ids of the robot bodies with pairs.
    pair_body: (P,) index into ``robot_bodies`` of each pair's robot body.
    robot_geoms: (G,) MuJoCo geom ids of the robot geoms in pairs.
    pair_robot_geom: (P,) index into ``robot_geoms`` of each pair's robot geom.
    motion_bound: (G, n) coefficients L [m/rad for hinges, 1 for slides]: over
      any joint motion, a point of robot geom g moves at most
      ``sum_j L[g, j] |dq_j|`` when every joint moves monotonically.
    clearance: default clearance e_c [m] (``<numeric name="jaxsafe/clearance">``, else 0).
  """

  mj_model: mujoco.MjModel
  mjx_model: object
  joint_names: tuple
  joint_ids: np.ndarray
  qpos_adr: np.ndarray
  pairs: np.ndarray
  robot_bodies: np.ndarray
  pair_body: np.ndarray
  robot_geoms: np.ndarray
  pair_robot_geom: np.ndarray
  motion_bound: np.ndarray
  joint_ancestor: np.ndarray  # (nbody, n) bool: joint j moves robot body b
  clearance: float
  _limits: JointLimits | None
  _limits_error: str | None
  _groups: tuple  # ((type_a, type_b, pair indices np.ndarray), ...)
  _fk: dict  # static data of the fast forward kinematics (see _fk_plan)

  # ------------------------------------------------------------------ loading
  @classmethod
  def from_mjcf(cls, path_or_xml, *, joints: Sequence[str] | None = None,
                assets: dict | None = None) -> "Scene":
    """Loads a scene from an MJCF file path, an XML string or an ``MjModel``.

    Args:
      path_or_xml: path to an ``.xml`` file, an MJCF string (starting with
        ``<``), or a ``mujoco.MjModel``.
      joints: names of the robot joints (hinge or slide). Default: all hinge
        and slide joints of the model.
      assets: optional assets dict for ``MjModel.from_xml_string``.

    Raises:
      ValueError: unknown or unsupported joint, no robot joint, a collision
        geom of an unsupported type or pair of types (naming the geom), a
        plane on a robot body, or bad ``jaxsafe/*`` custom numerics.
    """
    if isinstance(path_or_xml, mujoco.MjModel):
      m = path_or_xml
    elif isinstance(path_or_xml, (str, os.PathLike)) and str(path_or_xml).lstrip().startswith("<"):
      m = mujoco.MjModel.from_xml_string(str(path_or_xml), assets or {})
    else:
      path = os.fspath(path_or_xml)
      if not os.path.exists(path):
        raise ValueError(f"MJCF file {path!r} does not exist")
      m = mujoco.MjModel.from_xml_path(path)
    return cls._from_model(m, joints)

  @classmethod
  def _from_model(cls, m: mujoco.MjModel, joints) -> "Scene":
    J = mujoco.mjtObj.mjOBJ_JOINT
    if joints is None:
      joint_ids = [j for j in range(m.njnt) if m.jnt_type[j] in (_HINGE, _SLIDE)]
      if not joint_ids:
        raise ValueError("the model has no hinge or slide joint to use as robot joints")
    else:
      joint_ids = []
      for name in joints:
        j = mujoco.mj_name2id(m, J, name)
        if j < 0:
          raise ValueError(f"joint {name!r} is not in the model")
        if m.jnt_type[j] not in (_HINGE, _SLIDE):
          raise ValueError(f"joint {name!r} has type {mujoco.mjtJoint(m.jnt_type[j]).name};"
                           " robot joints must be hinge or slide")
        joint_ids.append(j)
      if len(set(joint_ids)) != len(joint_ids):
        raise ValueError(f"joints {list(joints)} contain duplicates")
      joint_ids = sorted(joint_ids)
    joint_ids = np.asarray(joint_ids, int)
    n = len(joint_ids)
    names = tuple(_name(m, J, j) for j in joint_ids)

    # robot bodies: kinematic subtree of the robot joints' bodies
    parent = m.body_parentid
    def ancestors(b):
      out = [b]
      while b != 0:
        b = parent[b]
        out.append(b)
      return out
    jbody = m.jnt_bodyid[joint_ids]
    is_robot = np.zeros(m.nbody, bool)
    ancestor = np.zeros((m.nbody, n), bool)  # joint j moves body b
    for b in range(1, m.nbody):
      anc = set(ancestors(b))
      for k, jb in enumerate(jbody):
        if jb in anc:
          ancestor[b, k] = True
      is_robot[b] = ancestor[b].any()

    pairs = _find_pairs(m, is_robot)
    if len(pairs) == 0:
      raise ValueError("no (robot geom, environment geom) collision pair in the model:"
                       " check contype/conaffinity, <exclude> and the robot joints")
    G = mujoco.mjtObj.mjOBJ_GEOM
    no_data = {int(mujoco.mjtGeom.mjGEOM_MESH), int(mujoco.mjtGeom.mjGEOM_HFIELD),
               int(mujoco.mjtGeom.mjGEOM_SDF)}
    for g in np.unique(pairs):
      if int(m.geom_type[g]) in no_data:
        raise ValueError(
            f"collision geom {_name(m, G, g)!r} has type "
            f"{mujoco.mjtGeom(m.geom_type[g]).name[7:].lower()}, which jaxsafe scenes do not "
            "support (use sphere, capsule, box, cylinder, ellipsoid or plane primitives, or "
            "make it visual with contype=conaffinity=0)")
    for ga in np.unique(pairs[:, 0]):
      if m.geom_type[ga] == _PLANE:
        raise ValueError(f"geom {_name(m, G, ga)!r}: a plane cannot be a robot geom")
    groups = {}
    for p, (ga, gb) in enumerate(pairs):
      groups.setdefault((int(m.geom_type[ga]), int(m.geom_type[gb])), []).append(p)
    for (ta, tb), idx in groups.items():
      ga, gb = pairs[idx[0]]
      z3 = jnp.zeros(3)
      try:  # the kernel table decides at trace time: trace once per type pair
        jax.eval_shape(lambda: geom_distance(ta, z3, z3, jnp.eye(3), tb, z3, z3, jnp.eye(3)))
      except ValueError as e:
        tn = lambda t: mujoco.mjtGeom(t).name[7:].lower()
        raise ValueError(
            f"unsupported collision geoms: robot geom {_name(m, G, ga)!r} ({tn(ta)}) and "
            f"environment geom {_name(m, G, gb)!r} ({tn(tb)}) form a collision pair "
            f"({len(idx)} pair(s) of these types) that jaxsafe distances cannot evaluate: {e}"
        ) from e
    groups = tuple((ta, tb, np.asarray(idx)) for (ta, tb), idx in sorted(groups.items()))

    robot_bodies = np.unique(m.geom_bodyid[pairs[:, 0]])
    pair_body = np.searchsorted(robot_bodies, m.geom_bodyid[pairs[:, 0]])
    robot_geoms = np.unique(pairs[:, 0])
    pair_robot_geom = np.searchsorted(robot_geoms, pairs[:, 0])
    motion_bound = _motion_bound(m, joint_ids, robot_geoms, ancestor)

    limits, limits_error, clearance = _limits_from_model(m, joint_ids, names)
    mjx_model = _put_model(m)
    fk = _fk_plan(m, joint_ids, is_robot, robot_geoms, pairs)
    return cls(mj_model=m, mjx_model=mjx_model, joint_names=names,
               joint_ids=joint_ids, qpos_adr=m.jnt_qposadr[joint_ids].copy(),
               pairs=pairs, robot_bodies=robot_bodies, pair_body=pair_body,
               robot_geoms=robot_geoms, pair_robot_geom=pair_robot_geom,
               motion_bound=motion_bound,
               joint_ancestor=ancestor[robot_bodies],
               clearance=clearance, _limits=limits, _limits_error=limits_error,
               _groups=groups, _fk=fk)

  # --------------------------------------------------------------- properties
  @property
  def n(self) -> int:
    """Number of robot joints."""
    return len(self.joint_names)

  @property
  def num_pairs(self) -> int:
    return len(self.pairs)

  @property
  def limits(self) -> JointLimits:
    """Joint limits from ``jnt_range`` and the ``jaxsafe/*`` custom numerics.

    Raises:
      ValueError: if the model does not define them (say which is missing).
    """
    if self._limits is None:
      raise ValueError(self._limits_error)
    return self._limits

  def pair_names(self, p: int) -> tuple[str, str]:
    """(robot geom name, environment geom name) of pair ``p``."""
    G = mujoco.mjtObj.mjOBJ_GEOM
    ga, gb = self.pairs[int(p)]
    return _name(self.mj_model, G, ga), _name(self.mj_model, G, gb)

  def body_names(self) -> tuple[str, ...]:
    B = mujoco.mjtObj.mjOBJ_BODY
    return tuple(_name(self.mj_model, B, b) for b in self.robot_bodies)

  @functools.lru_cache(maxsize=None)
  def _mjx_model_as(self, dtype):
    return _float_leaves(self.mjx_model, dtype)

  @functools.lru_cache(maxsize=None)
  def _base_data(self, dtype):
    m = self._mjx_model_as(dtype)
    d = mjx.make_data(m)
    return _float_leaves(d, dtype)

  def _qpos(self, q):
    qpos0 = jnp.asarray(self.mj_model.qpos0, q.dtype)
    return qpos0.at[self.qpos_adr].set(q)

  # ---------------------------------------------------------------- kinematics
  def kinematics(self, q):
    """MJX forward kinematics (``mjx.kinematics``) at robot joints ``q``.

    Args:
      q: (n,) robot joint positions [rad or m]; other joints at ``qpos0``.

    Returns:
      the ``mjx.Data`` with ``xpos``, ``xmat``, ``xanchor``, ``xaxis``,
      ``geom_xpos``, ``geom_xmat`` filled, in the dtype of ``q``.
    """
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
      q = q.astype(jnp.result_type(float))
    m = self._mjx_model_as(q.dtype)
    d = self._base_data(q.dtype).replace(qpos=self._qpos(q))
    return mjx.kinematics(m, d)

  def robot_kinematics(self, q):
    """Fast forward kinematics of the robot geoms only (same maths as ``mjx.kinematics``).

    The environment is static, so only the robot bodies carrying pair geoms
    and their ancestors are computed, with rotation matrices; tested equal to
    ``mjx.kinematics`` and ``mujoco.mj_kinematics``.

    Args:
      q: (n,) robot joint positions.

    Returns:
      (geom_xpos (G, 3), geom_xmat (G, 3, 3), joint_anchor (n, 3), joint_axis (n, 3))
      for ``robot_geoms`` and the robot joints, in the dtype of ``q``.
    """
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
      q = q.astype(jnp.result_type(float))
    dt = q.dtype
    fk = self._fk
    pos, rot = {}, {}
    anchors = [None] * self.n
    axes = [None] * self.n
    for b, parent, bpos, brot, joints in fk["bodies"]:
      if parent in pos:
        pp, rp = pos[parent], rot[parent]
      else:
        pp, rp = (jnp.asarray(x, dt) for x in fk["static_pose"][parent])
      p = pp + rp @ jnp.asarray(bpos, dt)
      r = rp @ jnp.asarray(brot, dt)
      for k, jtype, jpos, jaxis, q0 in joints:
        angle = q[k] - q0
        jpos = jnp.asarray(jpos, dt)
        jaxis = jnp.asarray(jaxis, dt)
        anchor = p + r @ jpos
        axis_w = r @ jaxis
        anchors[k], axes[k] = anchor, axis_w
        if jtype == _HINGE:
          r = r @ _axis_angle_matrix(jaxis, angle)
          p = anchor - r @ jpos
        else:
          p = p + axis_w * angle
      pos[b], rot[b] = p, r
    gpos = jnp.stack([pos[b] + rot[b] @ jnp.asarray(gp, dt) for b, gp, _ in fk["geoms"]])
    gmat = jnp.stack([rot[b] @ jnp.asarray(gr, dt) for b, _, gr in fk["geoms"]])
    zero = jnp.zeros(3, dt)
    anchors = jnp.stack([a if a is not None else zero for a in anchors])
    axes = jnp.stack([a if a is not None else zero for a in axes])
    return gpos, gmat, anchors, axes

  def _pair_distances(self, gpos, gmat) -> GeomDistance:
    """Distances of all pairs from the robot geom poses (G, 3), (G, 3, 3)."""
    dtype = gpos.dtype
    m = self.mj_model
    P = self.num_pairs
    out_d = jnp.zeros((P,), dtype)
    out_pa = jnp.zeros((P, 3), dtype)
    out_pb = jnp.zeros((P, 3), dtype)
    out_n = jnp.zeros((P, 3), dtype)
    env_pos, env_mat = self._fk["env_pose"]
    for ta, tb, idx in self._groups:
      ra = self.pair_robot_geom[idx]
      gb = self.pairs[idx, 1]
      fn = jax.vmap(functools.partial(_distance_ab, ta, tb))
      res = fn(jnp.asarray(m.geom_size[self.pairs[idx, 0]], dtype), gpos[ra], gmat[ra],
               jnp.asarray(m.geom_size[gb], dtype), jnp.asarray(env_pos[gb], dtype),
               jnp.asarray(env_mat[gb], dtype))
      out_d = out_d.at[idx].set(res.distance)
      out_pa = out_pa.at[idx].set(res.point_a)
      out_pb = out_pb.at[idx].set(res.point_b)
      out_n = out_n.at[idx].set(res.normal)
    return GeomDistance(out_d, out_pa, out_pb, out_n)

  def screened_distance_values(self, q, exact_per_group: int = 2):
    """Pair distances where costly pairs are bounded below, exact only where it matters.

    A pair of a robot capsule or box with an environment cylinder or
    ellipsoid needs the iterative convex kernel of ``jaxsafe.geometry``. Such a pair gets a lower bound instead: the
    cylinder/ellipsoid lies inside two boxes (its bounding box and the same
    box turned 45 degrees about its axis), so its distance is at least the
    larger of the two box distances. In each such type group the
    ``exact_per_group`` pairs with the smallest bounds get the exact distance.

    Args:
      q: (n,) robot joint positions.
      exact_per_group: exact evaluations per screened type group (static).

    Returns:
      (d (P,), exact (P,) bool): ``d <= true distance`` everywhere, equal where
      ``exact``.
    """
    return self._screened_values(q, exact_per_group, clearance=False)

  def clearance_values(self, q, exact_per_group: int = 2):
    """Pair values for safety checks (the ASB hot path): fast, never "too safe".

    Every pair gets :func:`jaxsafe.geometry.geom_clearance`: the exact signed
    distance, except capsule-cylinder / capsule-box pairs whose capsule axis
    enters the cylinder / box, which get a negative upper bound of it (so a value below a
    clearance ``>= 0`` is always a real violation). Pairs that would still need
    the iterative convex kernel (a robot capsule/box with an environment
    ellipsoid, a robot box with an environment cylinder) are screened as in
    :meth:`screened_distance_values`; in the bundled scenes there are none.

    Args:
      q: (n,) robot joint positions.
      exact_per_group: evaluations of the iterative kernel per screened type
        group (static).

    Returns:
      (d (P,), evaluated (P,) bool): where ``evaluated``, ``d`` is the
      ``geom_clearance`` value (a lower bound within rounding when ``d > 0``);
      elsewhere a box lower bound of the distance.
    """
    return self._screened_values(q, exact_per_group, clearance=True)

  def _screened_values(self, q, exact_per_group, clearance):
    dist_fn = _clearance_ab if clearance else _distance_ab
    gpos, gmat, _, _ = self.robot_kinematics(q)
    dtype = gpos.dtype
    m = self.mj_model
    P = self.num_pairs
    out_d = jnp.zeros((P,), dtype)
    exact = jnp.zeros((P,), bool)
    env_pos, env_mat = self._fk["env_pose"]
    for ta, tb, idx in self._groups:
      ra = self.pair_robot_geom[idx]
      gb = self.pairs[idx, 1]
      sa = jnp.asarray(m.geom_size[self.pairs[idx, 0]], dtype)
      pa, ma = gpos[ra], gmat[ra]
      sb = jnp.asarray(m.geom_size[gb], dtype)
      pb = jnp.asarray(env_pos[gb], dtype)
      mb = jnp.asarray(env_mat[gb], dtype)
      screen = _screened(ta, tb) and not (clearance and is_fast_clearance_pair(ta, tb))
      if not screen or exact_per_group >= len(idx):
        res = jax.vmap(functools.partial(dist_fn, ta, tb))(sa, pa, ma, sb, pb, mb)
        out_d = out_d.at[idx].set(res.distance)
        exact = exact.at[idx].set(True)
        continue
      box1, box2, rot2 = _bounding_boxes(tb, m.geom_size[gb], env_mat[gb])
      box_fn = jax.vmap(functools.partial(_distance_ab, ta, _BOX))
      lb = jnp.maximum(
          box_fn(sa, pa, ma, jnp.asarray(box1, dtype), pb, mb).distance,
          box_fn(sa, pa, ma, jnp.asarray(box2, dtype), pb, jnp.asarray(rot2, dtype)).distance)
      _, sel = jax.lax.top_k(-lb, exact_per_group)
      res = jax.vmap(functools.partial(dist_fn, ta, tb))(
          sa[sel], pa[sel], ma[sel], sb[sel], pb[sel], mb[sel])
      # never above the bound's certified value (both are lower/exact values)
      d_group = lb.at[sel].set(res.distance)
      out_d = out_d.at[idx].set(d_group)
      exact = exact.at[jnp.asarray(idx)[sel]].set(True)
    return out_d, exact

  def pair_distance_values(self, q) -> jax.Array:
    """(P,) signed pair distances [m] at ``q`` (the cheapest query)."""
    gpos, gmat, _, _ = self.robot_kinematics(q)
    return self._pair_distances(gpos, gmat).distance

  def distances(self, q) -> SceneDistances:
    """Signed distances of all pairs at ``q``, and the closest pair per robot body.

    Args:
      q: (n,) robot joint positions.

    Returns:
      :class:`SceneDistances` (arrays in the dtype of ``q``).
    """
    gpos, gmat, _, _ = self.robot_kinematics(q)
    res = self._pair_distances(gpos, gmat)
    body_d, body_p = self._per_body(res.distance)
    return SceneDistances(res.distance, res.point_a, res.point_b, res.normal,
                          body_d, body_p)

  def _per_body(self, distance):
    mask = jnp.asarray(self.pair_body[None, :] == np.arange(len(self.robot_bodies))[:, None])
    masked = jnp.where(mask, distance[None, :], jnp.inf)
    body_p = jnp.argmin(masked, axis=1).astype(jnp.int32)
    body_d = jnp.min(masked, axis=1)
    has = mask.any(axis=1)
    return body_d, jnp.where(has, body_p, -1)

  def point_jacobian(self, anchors, axes, point, body_index):
    """(3, n) Jacobian of a world point rigidly attached to robot body ``body_index``.

    ``J[:, j] = axis_j x (point - anchor_j)`` for hinges, ``axis_j`` for
    slides, 0 for joints that do not move the body (world anchors and axes
    from :meth:`robot_kinematics`).
    """
    types = self.mj_model.jnt_type[self.joint_ids]
    hinge = jnp.cross(axes, point[None, :] - anchors)
    cols = jnp.where(jnp.asarray(types == _HINGE)[:, None], hinge, axes)
    moves = jnp.asarray(self.joint_ancestor)[body_index]  # (n,)
    return jnp.where(moves[:, None], cols, 0.0).T

  def obstacle_rows(self, q):
    """F_O rows (22), one per robot body: ``J_AB qdot(k+1) <= d / dt``.

    ``J_AB = normal^T J_A`` is the line Jacobian of the robot witness point A
    of the body's closest pair along the direction A -> B; it equals
    ``-d distance / d q`` for that pair (environment static).

    Args:
      q: (n,) robot joint positions.

    Returns:
      (J_AB (nbody, n), d (nbody,) [m]); bodies are ``scene.robot_bodies``.
    """
    gpos, gmat, anchors, axes = self.robot_kinematics(q)
    res = self._pair_distances(gpos, gmat)
    body_d, body_p = self._per_body(res.distance)
    p = jnp.maximum(body_p, 0)
    pa = res.point_a[p]
    nrm = res.normal[p]
    jac = jax.vmap(lambda pt, b: self.point_jacobian(anchors, axes, pt, b))(
        pa, jnp.arange(len(self.robot_bodies)))
    rows = jnp.einsum("bi,bij->bj", nrm, jac)
    return rows, body_d


_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_SCREEN_ENV = {int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)}
_SCREEN_ROBOT = {int(mujoco.mjtGeom.mjGEOM_CAPSULE), _BOX}


def _screened(ta, tb) -> bool:
  return ta in _SCREEN_ROBOT and tb in _SCREEN_ENV


def _bounding_boxes(tb, size, mat):
  """Two boxes containing each cylinder/ellipsoid: (half sizes 1, half sizes 2,
  world rotation of box 2 = geom frame turned 45 degrees about its z)."""
  size = np.asarray(size, float)
  if tb == int(mujoco.mjtGeom.mjGEOM_CYLINDER):
    a = b = size[:, 0]
    c = size[:, 1]
  else:
    a, b, c = size[:, 0], size[:, 1], size[:, 2]
  box1 = np.stack([a, b, c], axis=1)
  diag = np.sqrt(0.5 * (a**2 + b**2))  # extent of an ellipse along the diagonals
  box2 = np.stack([diag, diag, c], axis=1)
  cz, sz = np.cos(np.pi / 4), np.sin(np.pi / 4)
  rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
  rot2 = np.einsum("gij,jk->gik", np.asarray(mat).reshape(-1, 3, 3), rz)
  return box1, box2, rot2


def _axis_angle_matrix(axis, angle):
  """Rotation matrix about a unit ``axis`` by ``angle`` (Rodrigues)."""
  x, y, z = axis[0], axis[1], axis[2]
  zero = jnp.zeros_like(angle)
  K = jnp.stack([jnp.stack([zero, -z + zero, y + zero]),
                 jnp.stack([z + zero, zero, -x + zero]),
                 jnp.stack([-y + zero, x + zero, zero])])
  s, c = jnp.sin(angle), jnp.cos(angle)
  return jnp.eye(3, dtype=K.dtype) + s * K + (1 - c) * (K @ K)


def _quat_to_mat(quat):
  out = np.zeros(9)
  mujoco.mju_quat2Mat(out, np.asarray(quat, float))
  return out.reshape(3, 3)


def _fk_plan(m, joint_ids, is_robot, robot_geoms, pairs):
  """Static data for :meth:`Scene.robot_kinematics` (numpy, from the model)."""
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  J = mujoco.mjtObj.mjOBJ_JOINT
  sel = {int(j): k for k, j in enumerate(joint_ids)}
  needed = set()
  for g in robot_geoms:
    b = int(m.geom_bodyid[g])
    while is_robot[b]:
      needed.add(b)
      b = int(m.body_parentid[b])
  for j in joint_ids:  # bodies of the robot joints (for anchors / axes)
    b = int(m.jnt_bodyid[j])
    while is_robot[b]:
      needed.add(b)
      b = int(m.body_parentid[b])
  bodies = []
  static_pose = {}
  for b in sorted(needed):
    parent = int(m.body_parentid[b])
    if not is_robot[parent]:
      static_pose[parent] = (d.xpos[parent].copy(), d.xmat[parent].reshape(3, 3).copy())
    joints = []
    for jj in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
      t = int(m.jnt_type[jj])
      if jj in sel:
        joints.append((sel[jj], t, m.jnt_pos[jj].copy(), m.jnt_axis[jj].copy(),
                       float(m.qpos0[m.jnt_qposadr[jj]])))
      elif t == int(mujoco.mjtJoint.mjJNT_FREE):
        raise ValueError(f"free joint {_name(m, J, jj)!r} inside the robot's kinematic tree"
                         " is not supported")
      # other joints are held at qpos0: identity transform
    bodies.append((b, parent, m.body_pos[b].copy(), _quat_to_mat(m.body_quat[b]), tuple(joints)))
  geoms = tuple((int(m.geom_bodyid[g]), m.geom_pos[g].copy(), _quat_to_mat(m.geom_quat[g]))
                for g in robot_geoms)
  env_pose = (d.geom_xpos.copy(), d.geom_xmat.reshape(-1, 3, 3).copy())
  return dict(bodies=tuple(bodies), static_pose=static_pose, geoms=geoms, env_pose=env_pose)


def _put_model(m: mujoco.MjModel):
  """mjx.put_model; if MJX's own collision table rejects a geom pair (jaxsafe only
  needs MJX kinematics), retries on a copy without contact bits."""
  try:
    return mjx.put_model(m)
  except NotImplementedError:
    import copy
    m2 = copy.copy(m)
    m2.geom_contype[:] = 0
    m2.geom_conaffinity[:] = 0
    try:
      return mjx.put_model(m2)
    except NotImplementedError as e:
      raise ValueError(f"mujoco.mjx cannot load this model: {e}") from e


def _distance_ab(ta, tb, sa, pa, ma, sb, pb, mb):
  return geom_distance(ta, sa, pa, ma, tb, sb, pb, mb)


def _clearance_ab(ta, tb, sa, pa, ma, sb, pb, mb):
  return geom_clearance(ta, sa, pa, ma, tb, sb, pb, mb)


def _find_pairs(m: mujoco.MjModel, is_robot: np.ndarray) -> np.ndarray:
  """(robot geom, env geom) pairs by MuJoCo's rules (see the module docstring)."""
  found = []
  seen = set()
  body = m.geom_bodyid
  def add(ga, gb):
    key = (int(ga), int(gb))
    if key not in seen:
      seen.add(key)
      found.append(key)
  # explicit <pair>: always kept
  for i in range(m.npair):
    g1, g2 = int(m.pair_geom1[i]), int(m.pair_geom2[i])
    r1, r2 = is_robot[body[g1]], is_robot[body[g2]]
    if r1 and not r2:
      add(g1, g2)
    elif r2 and not r1:
      add(g2, g1)
  exclude = set(int(s) for s in m.exclude_signature)
  filterparent = not (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT))
  weld = m.body_weldid
  parent = m.body_parentid
  robot_geoms = [g for g in range(m.ngeom) if is_robot[body[g]]]
  env_geoms = [g for g in range(m.ngeom) if not is_robot[body[g]]]
  for ga in robot_geoms:
    for gb in env_geoms:
      ba, bb = int(body[ga]), int(body[gb])
      if not ((m.geom_contype[ga] & m.geom_conaffinity[gb]) or
              (m.geom_contype[gb] & m.geom_conaffinity[ga])):
        continue
      b1, b2 = min(ba, bb), max(ba, bb)
      if ((b1 << 16) + b2) in exclude:
        continue
      w1, w2 = weld[ba], weld[bb]
      if w1 == w2:
        continue
      if filterparent and w1 != 0 and w2 != 0 and (
          w1 == weld[parent[w2]] or w2 == weld[parent[w1]]):
        continue
      add(ga, gb)
  return np.asarray(sorted(found), dtype=int).reshape(-1, 2)


def _motion_bound(m, joint_ids, robot_geoms, ancestor) -> np.ndarray:
  """(G, n) bound L[g, j] on the speed of any point of geom g per unit |qdot_j|.

  For a hinge j, a point P of geom g moves at ``|axis_j x (P - anchor_j)| <=
  |P - anchor_j|`` per rad. ``|P - anchor_j|`` is bounded over all
  configurations by the triangle inequality along the kinematic chain from the
  body of joint j to the body of g: the anchor's offset in its body, then for
  each body on the way its offset from its parent (``body_pos``) plus, for
  each of its hinge joints, twice the anchor offset ``|jnt_pos|`` (a rotation
  about an off-origin anchor moves the body origin by at most that much) and,
  for each slide joint, its largest displacement from ``qpos0``; finally
  ``|geom_pos| + geom_rbound``. For a slide joint j the bound is 1.
  Joints not in the robot are held at qpos0 but treated the same way.
  """
  n = len(joint_ids)
  L = np.zeros((len(robot_geoms), n))
  parent = m.body_parentid

  def joint_extent(jj):
    if m.jnt_type[jj] == _HINGE:
      return 2.0 * np.linalg.norm(m.jnt_pos[jj])
    if m.jnt_type[jj] == _SLIDE:
      adr = m.jnt_qposadr[jj]
      lo, hi = (m.jnt_range[jj] if m.jnt_limited[jj] else (-np.inf, np.inf))
      return max(abs(lo - m.qpos0[adr]), abs(hi - m.qpos0[adr]))
    # ball/free joints (held fixed at qpos0 for the robot, but be safe)
    return 2.0 * np.linalg.norm(m.jnt_pos[jj]) if m.jnt_type[jj] == int(mujoco.mjtJoint.mjJNT_BALL) else np.inf

  def body_hop(b):
    """Bound on |origin(b) - origin(parent(b))| over configurations."""
    hop = np.linalg.norm(m.body_pos[b])
    for jj in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
      hop += joint_extent(jj)
    return hop

  for gi, g in enumerate(robot_geoms):
    b = m.geom_bodyid[g]
    tail = np.linalg.norm(m.geom_pos[g]) + m.geom_rbound[g]
    for k, jj in enumerate(joint_ids):
      if not ancestor[b, k]:
        continue
      if m.jnt_type[jj] == _SLIDE:
        L[gi, k] = 1.0
        continue
      jb = m.jnt_bodyid[jj]
      # anchor of jj to the origin of its body: its own offset plus the later
      # joints of the same body
      dist = np.linalg.norm(m.jnt_pos[jj])
      for kk in range(jj + 1, m.body_jntadr[jb] + m.body_jntnum[jb]):
        dist += joint_extent(kk)
      c = b
      while c != jb:
        dist += body_hop(c)
        c = parent[c]
      L[gi, k] = dist + tail
  if not np.all(np.isfinite(L)):
    raise ValueError("a joint without finite range lies between a robot joint and a robot geom:"
                     " the motion bound is infinite")
  return L


def _limits_from_model(m, joint_ids, names):
  """JointLimits from jnt_range and <custom><numeric name="jaxsafe/...">."""
  def numeric(key):
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, key)
    if i < 0:
      return None
    adr, size = m.numeric_adr[i], m.numeric_size[i]
    return np.asarray(m.numeric_data[adr:adr + size], float)

  n = len(joint_ids)
  all_ids = [j for j in range(m.njnt) if m.jnt_type[j] in (_HINGE, _SLIDE)]

  def per_joint(key, value):
    if value.size == 1:
      return np.full(n, value[0])
    if value.size == n:
      return value
    if value.size == len(all_ids):
      return value[[all_ids.index(j) for j in joint_ids]]
    raise ValueError(f"<numeric name={key!r}> has {value.size} values; expected 1, {n} "
                     f"(robot joints) or {len(all_ids)} (hinge/slide joints of the model)")

  clearance = numeric("jaxsafe/clearance")
  if clearance is not None and (clearance.size != 1 or not clearance[0] >= 0):
    raise ValueError(f"<numeric name='jaxsafe/clearance'> must be one value >= 0 [m], got {clearance}")
  clearance = float(clearance[0]) if clearance is not None else 0.0

  v_max, a_max = numeric("jaxsafe/v_max"), numeric("jaxsafe/a_max")
  missing = [k for k, v in (("jaxsafe/v_max", v_max), ("jaxsafe/a_max", a_max)) if v is None]
  unlimited = [names[k] for k, j in enumerate(joint_ids) if not m.jnt_limited[j]]
  if missing or unlimited:
    why = []
    if missing:
      why.append("the model has no " + " and no ".join(f"<numeric name={k!r}>" for k in missing))
    if unlimited:
      why.append(f"joints {unlimited} have no range")
    return None, "scene.limits unavailable: " + "; ".join(why) + \
        " (build jaxsafe.limits.JointLimits.create(...) yourself)", clearance
  env = numeric("jaxsafe/envelope")
  limits = JointLimits.create(
      q_min=m.jnt_range[joint_ids, 0], q_max=m.jnt_range[joint_ids, 1],
      v_max=per_joint("jaxsafe/v_max", v_max), a_max=per_joint("jaxsafe/a_max", a_max),
      envelope=0.0 if env is None else per_joint("jaxsafe/envelope", env), names=names)
  return limits, None, clearance
