"""A robot arm in a static scene, loaded from MJCF: the frozen :class:`Scene`.

A :class:`Scene` is built once from an MJCF model (``Scene.from_mjcf``). It
decides which bodies are the robot and finds the (robot geom, environment geom)
pairs and, unless switched off, the (robot geom, robot geom) self pairs MuJoCo
itself would collide (rules: ``jaxsafe.scene.pairs``); joint
limits and the clearance e_c come from the MJCF's
``<custom><numeric name="jaxsafe/...">``. For one joint configuration ``q``
(vmap for batches) its methods evaluate:

* :meth:`Scene.distances` -- exact signed distance, witness points and normal
  of every pair, and the closest pair of every robot body;
* :meth:`Scene.clearance_values` -- the pair values the ASB checks;
* :meth:`Scene.obstacle_constraints` -- the collision-avoidance control
  constraint F_O (22) of Rubrecht et al. (2012) with the envelope e_c, one row
  per robot body (the paper keeps the shortest distance of each segment);
  :meth:`Scene.body_clearances` gives the same rows with the per-body values.

The methods delegate to ``jaxsafe.scene.kinematics`` (forward kinematics) and
``jaxsafe.scene.clearance`` (pair loop, screening, F_O rows).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Sequence

import mujoco
import numpy as np

from jaxsafe import validation
from jaxsafe.limits import JointLimits
from jaxsafe.scene import clearance as scene_clearance
from jaxsafe.scene.custom import (check_numeric_names, limits_from_model, self_clearance,
                                  self_collision_switch)
from jaxsafe.scene import degenerate as scene_degenerate
from jaxsafe.scene import directional as scene_directional
from jaxsafe.scene import hulls as scene_hulls
from jaxsafe.scene import keyframes as scene_keyframes
from jaxsafe.scene import kinematics as scene_kinematics
from jaxsafe.scene import motion as scene_motion
from jaxsafe.scene import urdf as scene_urdf
from jaxsafe.scene.pairs import (HINGE, check_joint_equalities, find_pairs, find_self_pairs,
                                 joint_moves_body, object_name, pair_type_groups,
                                 robot_joint_ids)

__all__ = ["Scene"]

@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Scene:
  """A robot in a static environment (build with :meth:`from_mjcf`).

  A Scene is static model data: pass it to functions as a closure or a static
  argument (it hashes by identity), not as a traced pytree.

  Attributes:
    mj_model: the MuJoCo model.
    mjx_model: the MJX model (device arrays in the default float dtype).
    joint_names: names of the n robot joints, in model order.
    joint_ids: (n,) MuJoCo joint ids; qpos_adr: (n,) their qpos addresses.
    pairs: (P, 2) int MuJoCo geom ids: first the environment pairs (robot
      geom, environment geom), then the self pairs (robot geom, robot geom).
    pair_is_self: (P,) bool, a self pair.
    self_collision: whether self pairs were looked for.
    robot_bodies: (nbody,) MuJoCo body ids of the robot bodies with environment pairs.
    pair_body: (P,) index into ``robot_bodies`` of each environment pair's robot
      body (-1 for a self pair).
    robot_geoms: (G,) MuJoCo geom ids of the robot geoms in pairs.
    pair_robot_geom: (P,) index into ``robot_geoms`` of each pair's first geom.
    pair_robot_geom_b: (P,) index into ``robot_geoms`` of a self pair's second
      geom (-1 for an environment pair).
    motion_bound: (G, n) coefficients L [m/rad for hinges, 1 for slides]: over
      any joint motion, a point of robot geom g moves at most
      ``sum_j L[g, j] |dq_j|`` when every joint moves monotonically.
    joint_travel_range: (n, 2) the model range (``jnt_range``) of each robot
      slide joint whose travel the motion bound relies on (a slide between a
      hinge and a geom lengthens the hinge's lever), ``(-inf, inf)`` for the
      other joints: limits that let such a joint leave it are refused
      (:func:`jaxsafe.validation.limits_within_travel_range`).
    pair_motion_bound: (P, n): a pair's distance changes by at most
      ``sum_j pair_motion_bound[p, j] |dq_j|`` (``motion.pair_motion_bound``,
      tightened for plane pairs by ``motion.plane_pair_factors``).
    joint_ancestor: (nbody, n) bool, joint j moves robot body b.
    geom_joint_ancestor: (G, n) bool, joint j moves robot geom g.
    clearance: default clearance e_c [m] (``<numeric name="jaxsafe/clearance">``, else 0).
    self_clearance: clearance of the self pairs [m] (``<numeric
      name="jaxsafe/self_clearance">``, else 0): e_c is an envelope around the
      environment (Sect. 5.1.2); links of one arm may pass closer.
    pair_groups: ``((type_a, type_b, pair indices), ...)``, environment pairs by geom types.
    self_pair_groups: the same for the self pairs (indices into ``pairs``).
    kinematics_plan: static data of the fast forward kinematics.
    local_motion: static data of the local motion bound near a known
      configuration (``motion.local_pair_motion``), never above ``pair_motion_bound``.
    directional: static data of the directional bound of the environment
      pairs (``jaxsafe.scene.directional``).
    source: the MJCF file, or None when loaded from a string or an MjModel.
    hulls: None without mesh geoms in pairs; else the robot geoms then the
      environment geoms of the environment pairs (sorted ids) in hull form
      (``jaxsafe.scene.hulls.SceneHulls``: a mesh is the convex hull MuJoCo
      collides it through, in its geom frame), for the pairs with a mesh.
    degenerate_pairs: the robot-environment pairs found constant or never safe
      at load (``jaxsafe.scene.degenerate.DegeneratePair``; ``excluded`` where
      ``degenerate_pairs="exclude"`` dropped them; empty with ``"keep"``).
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
  joint_travel_range: np.ndarray
  joint_ancestor: np.ndarray
  clearance: float
  pair_groups: tuple
  pair_is_self: np.ndarray
  self_collision: bool
  pair_robot_geom_b: np.ndarray
  pair_motion_bound: np.ndarray
  geom_joint_ancestor: np.ndarray
  self_pair_groups: tuple
  self_clearance: float
  kinematics_plan: scene_kinematics.KinematicsPlan
  local_motion: scene_motion.LocalMotion
  directional: scene_directional.DirectionalPlan
  source: str | None
  hulls: object
  degenerate_pairs: tuple
  _limits: JointLimits | None
  _limits_error: str | None

  # ------------------------------------------------------------------ loading
  @classmethod
  def from_mjcf(cls, path_or_xml, *, joints: Sequence[str] | None = None,
                assets: dict | None = None, self_collision: bool | None = None,
                degenerate_pairs: str = "error") -> "Scene":
    """Loads a scene from an MJCF file path, an XML string or an ``MjModel``.

    Args:
      path_or_xml: path to an ``.xml`` (or ``.urdf``: :meth:`from_urdf` also reads its
        velocity limits and adds obstacles) file, an MJCF string
        (starting with ``<``), or a ``mujoco.MjModel``. Give a path when the
        model has ``<include>``, ``meshdir``/``assetdir`` or mesh files: MuJoCo
        resolves them relative to it. Mesh geoms count as their convex hull
        (as MuJoCo collides them, ``jaxsafe.scene.hulls``).
      joints: names of the robot joints (hinge or slide). Default: all hinge
        and slide joints of the model.
      assets: optional assets dict for ``MjModel.from_xml_string``.
      self_collision: check robot-robot pairs (MuJoCo's rules,
        ``jaxsafe.scene.pairs``). Default: ``<custom><numeric
        name="jaxsafe/self_collision" data="0"/>`` switches them off, else on.
      degenerate_pairs: what to do with robot-environment pairs that can never
        be safe (below the clearance e_c at every configuration the robot
        joints reach, proved for pairs changed by at most 3 joints) or never
        change (no robot joint changes their distance;
        ``jaxsafe.scene.degenerate``): ``"error"`` (default) refuses a scene
        with a never-safe pair, naming each and the ``<contact><exclude>`` that
        removes it, and keeps the constant pairs that clear e_c (listed in
        :attr:`degenerate_pairs`; :meth:`never_safe_pairs` tells at another
        clearance); ``"exclude"`` drops both kinds; ``"keep"`` looks for none.

    Raises:
      ValueError: unknown or unsupported joint, no robot joint, a collision
        geom of an unsupported type (hfield, sdf) or pair of types (naming the
        geom), a mesh without a convex hull of volume, a plane on a robot
        body, an active ``<equality joint>`` coupling a robot joint (naming it:
        ``pairs.check_joint_equalities``), bad ``jaxsafe/*`` custom numerics,
        or (``degenerate_pairs="error"``) a pair that can never be safe.
    """
    source = None
    if isinstance(path_or_xml, mujoco.MjModel):
      m = path_or_xml
    elif isinstance(path_or_xml, (str, os.PathLike)) and str(path_or_xml).lstrip().startswith("<"):
      m = mujoco.MjModel.from_xml_string(str(path_or_xml), assets or {})
    elif isinstance(path_or_xml, (str, os.PathLike)):
      source = os.fspath(path_or_xml)
      if not os.path.exists(source):
        raise ValueError(f"MJCF file {source!r} does not exist")
      if os.path.isdir(source):
        raise ValueError(f"Scene.from_mjcf: {source!r} is a directory, not an MJCF file")
      m = mujoco.MjModel.from_xml_path(source)
    else:
      raise ValueError(f"Scene.from_mjcf: path_or_xml must be a file path (str or os.PathLike), "
                       f"an MJCF string or a mujoco.MjModel, got {type(path_or_xml).__name__}")
    return cls._from_model(m, joints, source, self_collision, degenerate_pairs)

  @classmethod
  def from_urdf(cls, path, *, a_max=None, v_max=None, envelope=None, obstacles=None,
                obstacle_assets: dict | None = None, joints: Sequence[str] | None = None,
                self_collision: bool | None = None, degenerate_pairs: str = "error") -> "Scene":
    """Loads a URDF robot through MuJoCo's own URDF compiler, adding what it drops.

    What it adds to ``Scene.from_mjcf(path)`` (``jaxsafe.scene.urdf``):

    * ``v_max`` of :attr:`limits` from each joint's ``<limit velocity>`` read
      from the URDF XML (MuJoCo has no joint velocity limit and drops it);
      ``v_min = -v_max``. A joint without one (attribute missing, 0 or not
      finite) gets no default: :attr:`limits` raises naming it, until
      ``v_max=`` gives it;
    * torque limits: each joint's ``<limit effort>`` as its
      ``actuatorfrcrange = [-effort, effort]``, which
      ``jaxsafe.asb.torque.scene_torque_limits`` reads (MuJoCo 3.x sets the
      same; set here so it does not depend on the version). A joint without
      effort (missing or 0) has no torque limit: the torque check refuses it
      by name unless ``tau_max`` is given there;
    * ``obstacles``: an MJCF file or string, the URDF robot attached to its world
      at the origin, names unchanged: its geoms, assets, ``<contact><exclude>``
      (naming the URDF's links, e.g. ``<exclude body1="world" body2="link1"/>``)
      and ``jaxsafe/clearance``, ``jaxsafe/self_clearance``, ``jaxsafe/envelope``,
      ``jaxsafe/tau_max`` numerics;
    * a check that the compiled model agrees with the URDF: each robot joint
      a moving URDF joint of the same kind, its ``lower``/``upper`` the
      compiled range, its effort the compiled ``actuatorfrcrange``.

    What it does not add: a URDF has no acceleration limit, so ``a_max``
    [rad/s^2 or m/s^2] must be given here (one value or one per robot joint)
    for :attr:`limits` to exist; no clearance (0 unless the obstacles' MJCF
    has ``jaxsafe/clearance``); no velocity-dependent or asymmetric limits. A
    continuous joint has no range: :attr:`limits` names it (give it a range in
    the URDF). The URDF's visual geometry is skipped as MuJoCo skips it
    (``contype = conaffinity = 0`` or ``discardvisual``).

    Args:
      path: the ``.urdf`` file (mesh files resolve relative to it).
      a_max: acceleration limit(s), required for :attr:`limits`.
      v_max: velocity limit(s) replacing the URDF's (one value or one per robot joint).
      envelope: position envelope e_j [rad or m] (default: the obstacles'
        ``jaxsafe/envelope``, else 0).
      obstacles: MJCF file path or string (``<mujoco>...``) of the environment.
      obstacle_assets: assets dict for an obstacles string.
      joints, self_collision, degenerate_pairs: as in :meth:`from_mjcf`.

    Raises:
      ValueError: as :meth:`from_mjcf`; a URDF that is not ``<robot>`` XML, a
        compiled model that disagrees with the URDF (naming the joint), bad
        ``a_max``/``v_max``, or obstacles with ``jaxsafe/v_max`` or ``a_max``.
    """
    path = os.fspath(path)
    m, urdf_joints = scene_urdf.load_urdf(path, obstacles, obstacle_assets)
    scene = cls._from_model(m, joints, path, self_collision, degenerate_pairs)
    scene_urdf.check_against_model(m, urdf_joints, scene.joint_ids, scene.joint_names,
                                   f"URDF {path!r}: ")
    limits, error = scene_urdf.urdf_limits(m, urdf_joints, scene.joint_ids, scene.joint_names,
                                           a_max=a_max, v_max=v_max, envelope=envelope)
    return dataclasses.replace(scene, _limits=limits, _limits_error=error)

  @classmethod
  def _from_model(cls, m: mujoco.MjModel, joints, source=None, self_collision=None,
                  degenerate_pairs="error") -> "Scene":
    if degenerate_pairs not in scene_degenerate.MODES:
      raise ValueError(f"Scene.from_mjcf: degenerate_pairs must be one of "
                       f"{scene_degenerate.MODES}, got {degenerate_pairs!r}")
    check_numeric_names(m)
    joint_ids = robot_joint_ids(m, joints)
    check_joint_equalities(m, joint_ids)
    names = tuple(object_name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joint_ids)
    ancestor = joint_moves_body(m, joint_ids)
    is_robot = ancestor.any(axis=1)
    env_pairs = find_pairs(m, is_robot)
    limits, limits_error, clearance = limits_from_model(m, joint_ids, names)
    pair_type_groups(m, env_pairs)   # unsupported geoms refused by name before any distance
    env_pairs, degenerate = cls._degenerate_pairs(m, joint_ids, names, ancestor, env_pairs,
                                                  clearance, degenerate_pairs)
    self_collision = self_collision_switch(m, self_collision)
    self_pairs = find_self_pairs(m, ancestor) if self_collision else np.zeros((0, 2), int)
    if len(env_pairs) + len(self_pairs) == 0:
      raise ValueError("no collision pair in the model:"
                       " check contype/conaffinity, <exclude> and the robot joints")
    groups = pair_type_groups(m, env_pairs)
    P_env = len(env_pairs)
    self_groups = tuple((ta, tb, idx + P_env) for ta, tb, idx in
                        pair_type_groups(m, self_pairs, self_pairs=True))
    pairs = np.concatenate([env_pairs, self_pairs]).astype(int)
    is_self = np.arange(len(pairs)) >= P_env
    robot_bodies = np.unique(m.geom_bodyid[env_pairs[:, 0]])
    robot_geoms = np.unique(np.concatenate([env_pairs[:, 0], self_pairs.ravel()]))
    geom_a = np.searchsorted(robot_geoms, pairs[:, 0])
    geom_b = np.where(is_self, np.searchsorted(robot_geoms, pairs[:, 1]), -1)
    geom_ancestor = ancestor[m.geom_bodyid[robot_geoms]]
    pose_geoms = np.concatenate([robot_geoms, np.unique(env_pairs[:, 1])]).astype(int)
    hulls = (scene_hulls.scene_hulls(m, pose_geoms)
             if np.any(m.geom_type[pose_geoms] == scene_hulls.MESH) else None)
    L, travel_range = scene_motion.motion_bound(m, joint_ids, robot_geoms, ancestor)
    plane_factor = scene_motion.plane_pair_factors(m, joint_ids, ancestor, pairs, is_self)
    Lp = scene_motion.pair_motion_bound(L, geom_a, geom_b, geom_ancestor) * plane_factor
    plan = scene_kinematics.kinematics_plan(m, joint_ids, ancestor, robot_geoms)
    directional = scene_directional.directional_plan(
        m, pairs, is_self, robot_geoms, geom_a, geom_ancestor,
        m.jnt_type[joint_ids] == HINGE, scene_motion.downstream_joints(m, joint_ids, ancestor),
        plan.env_pose)
    return cls(mj_model=m, mjx_model=scene_kinematics.put_mjx_model(m), joint_names=names,
               joint_ids=joint_ids, qpos_adr=m.jnt_qposadr[joint_ids].copy(),
               pairs=pairs, robot_bodies=robot_bodies,
               pair_body=np.where(is_self, -1, np.searchsorted(
                   robot_bodies, m.geom_bodyid[pairs[:, 0]])),
               robot_geoms=robot_geoms, pair_robot_geom=geom_a,
               motion_bound=L, joint_travel_range=travel_range,
               joint_ancestor=ancestor[robot_bodies], clearance=clearance,
               pair_groups=groups, pair_is_self=is_self, self_collision=self_collision,
               pair_robot_geom_b=geom_b,
               pair_motion_bound=Lp,
               local_motion=scene_motion.local_motion(m, joint_ids, robot_geoms, ancestor, L,
                                                      geom_a, geom_b, geom_ancestor,
                                                      plane_factor, Lp),
               geom_joint_ancestor=geom_ancestor, self_pair_groups=self_groups,
               self_clearance=self_clearance(m),
               kinematics_plan=plan, directional=directional,
               source=source, hulls=hulls, degenerate_pairs=degenerate,
               _limits=limits, _limits_error=limits_error)

  @staticmethod
  def _degenerate_pairs(m, joint_ids, names, ancestor, env_pairs, clearance, mode):
    """(environment pairs kept, reports): the constant and never-safe pairs
    (``jaxsafe.scene.degenerate``), refused, dropped or kept as ``mode`` says."""
    if mode == "keep" or len(env_pairs) == 0:
      found = []
    else:
      geoms = np.unique(env_pairs[:, 0])
      L, _ = scene_motion.motion_bound(m, joint_ids, geoms, ancestor)
      geom_a = np.searchsorted(geoms, env_pairs[:, 0])
      Lp = (scene_motion.pair_motion_bound(L, geom_a, np.full(len(env_pairs), -1),
                                           ancestor[m.geom_bodyid[geoms]])
            * scene_motion.plane_pair_factors(m, joint_ids, ancestor, env_pairs,
                                              np.zeros(len(env_pairs), bool)))
      found = scene_degenerate.find_degenerate_pairs(m, joint_ids, names, env_pairs, Lp,
                                                     clearance)
    never = [r for r in found if r.distance_max < clearance]
    if mode == "error" and never:
      raise scene_degenerate.NeverSafePairsError(never, clearance)
    if mode == "exclude" and found:
      drop = {r.geoms for r in found}
      env_pairs = np.asarray([p for p in env_pairs.tolist() if tuple(p) not in drop],
                             int).reshape(-1, 2)
      found = [r._replace(excluded=True) for r in found]
    return env_pairs, tuple(found)

  def never_safe_pairs(self, clearance=None) -> tuple:
    """The pairs of :attr:`degenerate_pairs` still in the scene that can never be safe
    at ``clearance`` [m] (default ``self.clearance``): a constant pair whose distance
    is below it, a never-safe pair whose proved largest distance is."""
    c = self.clearance if clearance is None else float(clearance)
    return tuple(r for r in self.degenerate_pairs if not r.excluded and r.distance_max < c)

  def __repr__(self) -> str:
    name = (os.path.basename(self.source) if self.source
            else self.mj_model.names.split(b"\0", 1)[0].decode())
    return (f"Scene({name!r}, joints={self.joint_names}, pairs={self.num_pairs} "
            f"({self.num_self_pairs} self), "
            f"bodies={self.body_names()})")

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

  @property
  def num_self_pairs(self) -> int:
    return int(self.pair_is_self.sum())

  def pair_names(self, p: int) -> tuple[str, str]:
    """(robot geom name, environment or second robot geom name) of pair ``p``."""
    G = mujoco.mjtObj.mjOBJ_GEOM
    ga, gb = self.pairs[int(p)]
    return object_name(self.mj_model, G, ga), object_name(self.mj_model, G, gb)

  @property
  def keyframe_names(self) -> tuple[str, ...]:
    """Names of the model's ``<keyframe><key>`` entries (an unnamed one as ``<key i>``)."""
    return scene_keyframes.keyframe_names(self.mj_model)

  def keyframe(self, key) -> tuple[np.ndarray, np.ndarray]:
    """The robot e-state ``(q (n,), qdot (n,))`` [rad, rad/s] of a model keyframe.

    ``q`` is the key's qpos at the robot joints' qpos addresses, ``qdot`` its
    qvel at their dof addresses (what ``mujoco.mj_resetDataKeyframe`` writes
    there); the scene keeps every other joint at ``qpos0``
    (``jaxsafe.scene.keyframes``). Use it as the base of a slice or the centre
    of a candidate set (``asb.random_candidates(..., base=name)``).

    Args:
      key: the key's name, or its index.

    Raises:
      ValueError: an unknown key (listing :attr:`keyframe_names`), or a key whose
        robot ``q`` is outside a joint's range (naming the joint).
    """
    return scene_keyframes.keyframe_state(self.mj_model, self.joint_ids, self.joint_names, key)

  def body_names(self) -> tuple[str, ...]:
    B = mujoco.mjtObj.mjOBJ_BODY
    return tuple(object_name(self.mj_model, B, b) for b in self.robot_bodies)

  # ---------------------------------------------------------------- kinematics
  def kinematics(self, q):
    """MJX forward kinematics at ``q`` (:func:`jaxsafe.scene.kinematics.mjx_kinematics`)."""
    validation.scene_method_args(self, "Scene.kinematics", q)
    return scene_kinematics.mjx_kinematics(self, q)

  def robot_kinematics(self, q):
    """Fast forward kinematics of the robot geoms only (same maths as ``mjx.kinematics``).

    Only the robot bodies carrying pair geoms and their ancestors are computed
    (the environment is static); tested equal to ``mjx.kinematics`` and
    ``mujoco.mj_kinematics``.

    Args:
      q: (n,) robot joint positions.

    Returns:
      (geom_xpos (G, 3), geom_xmat (G, 3, 3), joint_anchor (n, 3), joint_axis (n, 3))
      for ``robot_geoms`` and the robot joints, in the dtype of ``q``.
    """
    validation.scene_method_args(self, "Scene.robot_kinematics", q)
    return scene_kinematics.robot_kinematics(self, q)

  def site_kinematics(self, site, q):
    """World position of a site on a robot body and its (3, n) linear Jacobian.

    The fast kinematics path (:func:`jaxsafe.scene.kinematics.site_kinematics`).

    Args:
      site: the site's MJCF name or MuJoCo id.
      q: (n,) robot joint positions.

    Returns:
      (site_xpos (3,), jacobian (3, n)) in the dtype of ``q``.
    """
    validation.scene_method_args(self, "Scene.site_kinematics", q)
    if isinstance(site, str):
      site_id = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_SITE, site)
      if site_id < 0:
        raise ValueError(f"Scene.site_kinematics: no site named {site!r} in the scene")
    else:
      site_id = int(site)
      if not 0 <= site_id < self.mj_model.nsite:
        raise ValueError(f"Scene.site_kinematics: site id {site_id} outside [0, "
                         f"{self.mj_model.nsite})")
    return scene_kinematics.site_kinematics(self, site_id, q)

  def point_jacobian(self, anchors, axes, point, body_index):
    """(3, n) Jacobian of a world point rigidly attached to robot body ``body_index``.

    (:func:`jaxsafe.scene.kinematics.point_jacobian`; anchors and axes from
    :meth:`robot_kinematics`.)
    """
    return scene_kinematics.point_jacobian(self, anchors, axes, point, body_index)

  # ----------------------------------------------------------------- distances
  def distances(self, q) -> scene_clearance.SceneDistances:
    """Exact signed distances of all pairs at ``q``, and the closest pair per robot body.

    Args:
      q: (n,) robot joint positions.

    Returns:
      :class:`SceneDistances` (arrays in the dtype of ``q``).
    """
    validation.scene_method_args(self, "Scene.distances", q)
    return scene_clearance.distances(self, q)

  def pair_distance_values(self, q):
    """(P,) exact signed pair distances [m] at ``q`` (the cheapest exact query)."""
    validation.scene_method_args(self, "Scene.pair_distance_values", q)
    return scene_clearance.pair_distance_values(self, q)

  def screened_distance_values(self, q, exact_per_group: int = 2):
    """Pair distances where costly pairs are bounded below, exact only where it matters.

    A pair of a robot capsule or box with an environment cylinder or
    ellipsoid needs an iterative kernel (``jaxsafe.distance.convex``, or the
    searches of ``jaxsafe.distance.capsule_cylinder``, several times a closed form).
    Such a pair gets a lower bound instead: the cylinder/ellipsoid lies inside
    two boxes (its bounding box and the same box turned 45 degrees about its
    axis), so its distance is at least the larger of the two box distances. In
    each such type group the ``exact_per_group`` pairs with the smallest bounds
    get the exact distance.

    Args:
      q: (n,) robot joint positions.
      exact_per_group: exact evaluations per screened type group (static).

    Returns:
      (d (P,), exact (P,) bool): ``d <= true distance`` everywhere, equal where
      ``exact``.
    """
    validation.scene_method_args(self, "Scene.screened_distance_values", q, exact_per_group=exact_per_group)
    return scene_clearance.screened_distance_values(self, q, exact_per_group)

  def clearance_values(self, q, exact_per_group: int = 2):
    """Pair values for safety checks (the ASB hot path): fast, never "too safe".

    Every pair gets :func:`jaxsafe.distance.geometry.geom_clearance`: the exact signed
    distance, except capsule-cylinder / capsule-box pairs whose capsule axis
    enters the cylinder / box, which get a negative upper bound of it (so a value below a
    clearance ``>= 0`` is always a real violation). Pairs that would still need
    the iterative convex kernel (a robot capsule/box with an environment
    ellipsoid, a robot box with an environment cylinder, any pair with a mesh
    but a plane: capsule bounds) are screened as in
    :meth:`screened_distance_values`; in the bundled arm6 scenes there are none.

    Args:
      q: (n,) robot joint positions.
      exact_per_group: evaluations of the iterative kernel per screened type
        group (static).

    Returns:
      (d (P,), evaluated (P,) bool): where ``evaluated``, ``d`` is the
      ``geom_clearance`` value (a lower bound within rounding when ``d > 0``);
      elsewhere a box lower bound of the distance.
    """
    validation.scene_method_args(self, "Scene.clearance_values", q, exact_per_group=exact_per_group)
    return scene_clearance.clearance_values(self, q, exact_per_group)

  # ----------------------------------------------------------------- F_O (22)
  def obstacle_rows(self, q):
    """F_O rows (22) on EXACT distances, without envelope: ``J_AB qdot(k+1) <= d / dt``.

    The exact-distance variant (``geom_distance`` for every pair); a controller
    wants :meth:`obstacle_constraints` (clearance values, envelope e_c).
    ``J_AB = normal^T J_A`` is the line Jacobian of the robot witness point A
    of the body's closest pair along the direction A -> B; it equals
    ``-d distance / d q`` for that pair (environment static).

    Args:
      q: (n,) robot joint positions.

    Self pairs (A, B both on the robot) add one row each after the body
    rows: ``normal^T (J_A - J_B)``, again ``-d distance / d q``.

    Returns:
      (J_AB (nbody + S, n), d (nbody + S,) [m]); bodies are
      ``scene.robot_bodies``, then the S self pairs in ``scene.pairs`` order.
    """
    validation.scene_method_args(self, "Scene.obstacle_rows", q)
    return scene_clearance.obstacle_rows(self, q)

  def body_clearances(self, q, exact_per_group: int = 2) -> scene_clearance.BodyClearances:
    """Per robot body: closest pair by clearance value, its value and F_O row.

    One forward kinematics, one pass of ``geom_clearance`` over the pairs
    (screened as in :meth:`clearance_values`). ``.constraints(dt, e_c)`` gives
    :meth:`obstacle_constraints` from the same evaluation, so a controller
    step that also wants the distances runs the kinematics once.

    Args:
      q: (n,) robot joint positions.
      exact_per_group: as in :meth:`clearance_values` (static).

    Returns:
      :class:`jaxsafe.scene.BodyClearances`.
    """
    validation.scene_method_args(self, "Scene.body_clearances", q, exact_per_group=exact_per_group)
    return scene_clearance.body_clearances(self, q, exact_per_group)

  def obstacle_constraints(self, q, dt, clearance=None, exact_per_group: int = 2):
    """F_O (22) with the envelope e_c: ``J_AB qdot(k+1) <= (d - e_c) / dt``, per body.

    ``d`` is the value of the body's closest pair by
    :func:`jaxsafe.distance.geometry.geom_clearance` -- the value the ASB checks, so the
    controller and the ASB agree on what "too close" means. When separated it
    is the exact distance (never above it, rounding included); when a
    capsule's axis enters a cylinder or box it is a negative UPPER bound of
    the signed distance (the true penetration is at least as deep). Both make
    the row safe: it never allows more motion toward the obstacle than the
    exact distance would, and below ``e_c`` it demands motion away. Screened
    pairs (see :meth:`clearance_values`) contribute a box lower bound with that
    box's witness points -- the F_O row of a larger obstacle, so conservative.

    Args:
      q: (n,) robot joint positions [rad or m].
      dt: control period [s] (may be traced).
      clearance: envelope e_c [m] (may be traced); default ``self.clearance``.
      exact_per_group: as in :meth:`clearance_values` (static).

    Returns:
      ``jaxsafe.constraints.ControlConstraints`` with one row per robot body,
      then one per self pair with ``scene.self_clearance`` as its envelope
      (``ControlConstraints.from_rows``: no box).
    """
    validation.scene_method_args(self, "Scene.obstacle_constraints", q, exact_per_group=exact_per_group, dt=dt, clearance=clearance)
    return scene_clearance.obstacle_constraints(self, q, dt, clearance, exact_per_group)
