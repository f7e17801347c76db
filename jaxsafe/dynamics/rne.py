"""Joint torques of a robot motion: MJX inverse dynamics at points, enclosures over boxes.

The torque the actuators must supply at the robot joints for a motion
``(q, qdot, qddot)`` (constraints off: no contact, no joint limit active) is
MuJoCo's inverse dynamics (``mj_inverse``)::

    tau = M(q) qddot + C(q, qdot) qdot + g(q) - qfrc_passive(q, qdot)

with the armature in ``M`` and the joint damping and stiffness in the passive
force. Two evaluations:

* :func:`mjx_torques` -- at one state, through ``mjx.inverse`` (tested equal
  to ``mujoco.mj_inverse``);
* :func:`torque_enclosure` -- over a BOX of states (intervals of q, qdot and
  qddot), by the recursive Newton-Euler algorithm in interval arithmetic
  (``jaxsafe.dynamics.interval``): the returned interval holds the torque of
  every state of the box, rounding included. It follows MuJoCo's kinematic
  conventions (body frames, joint anchors, ``qpos0``) so that a box of one
  state gives ``mj_inverse``'s torque.

Joints held out of the robot set stay at ``qpos0`` with zero velocity (as
everywhere in jaxsafe); bodies no robot joint moves do not load the robot joints.
Model features whose forces are not modelled here are refused by name
(:func:`dynamics_plan`).
"""

from __future__ import annotations

import copy
import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from jaxsafe.dynamics import interval as iv
from jaxsafe.scene.kinematics import cast_floats
from jaxsafe.scene.pairs import HINGE, SLIDE, object_name

__all__ = ["DynamicsPlan", "dynamics_plan", "torque_enclosure", "body_frame_enclosure",
           "world_frame_enclosure", "intersect", "mjx_torques",
           "constraint_free_model"]


@dataclasses.dataclass(frozen=True, eq=False)
class _Body:
  parent: int            # index into DynamicsPlan.bodies, -1: a body no robot joint moves
  parent_rot: np.ndarray  # (3, 3) the static parent's world rotation (parent == -1)
  body_pos: np.ndarray
  body_rot: np.ndarray
  parent_ipos: np.ndarray  # the moving parent's com offset (zeros for a static parent)
  joint: int             # robot joint index on this body, -1: none
  kind: int              # HINGE or SLIDE
  jnt_pos: np.ndarray
  jnt_axis: np.ndarray
  qpos0: float
  mass: float
  ipos: np.ndarray
  irot: np.ndarray
  inertia: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class DynamicsPlan:
  """Static model data of the robot's Newton-Euler recursion (numpy, float64).

  Attributes:
    bodies: the bodies some robot joint moves, parents first.
    gravity: (3,) [m/s^2] (0 where the model disables gravity).
    armature, damping, stiffness, springref: (n,) per robot joint (damping
      and stiffness 0 where the model disables them).
    joint_names: the robot joints.
  """

  bodies: tuple
  gravity: np.ndarray
  armature: np.ndarray
  damping: np.ndarray
  stiffness: np.ndarray
  springref: np.ndarray
  joint_names: tuple


def _quat_mat(q):
  out = np.zeros(9)
  mujoco.mju_quat2Mat(out, np.asarray(q, float))
  return out.reshape(3, 3)


def constraint_free_model(m: mujoco.MjModel) -> mujoco.MjModel:
  """A copy of ``m`` with constraints (contacts, limits, equalities) disabled:
  the inverse dynamics of a free motion."""
  m2 = copy.copy(m)
  m2.opt.disableflags = int(m2.opt.disableflags) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
  return m2


def _refuse_unmodelled(m, joint_ids, names, moved):
  """ValueError naming what would add forces the recursion does not model."""
  B = mujoco.mjtObj.mjOBJ_BODY
  dofs = m.jnt_dofadr[joint_ids]
  checks = [
      ("body_gravcomp", [object_name(m, B, b) for b in np.flatnonzero(moved)
                         if m.body_gravcomp[b] != 0], "gravity compensation on bodies"),
      ("dof_frictionloss", [names[k] for k, d in enumerate(dofs) if m.dof_frictionloss[d] > 0],
       "dry friction (frictionloss) on joints"),
  ]
  for field, what in (("dof_dampingpoly", "polynomial damping"),
                      ("jnt_stiffnesspoly", "polynomial stiffness")):
    if hasattr(m, field):
      arr = getattr(m, field)
      idx = dofs if field.startswith("dof") else joint_ids
      checks.append((field, [names[k] for k, i in enumerate(idx) if np.any(arr[i] != 0)],
                     f"{what} on joints"))
  for field, bad, what in checks:
    if bad:
      raise ValueError(f"torque dynamics: the model has {what} {bad} ({field}); their forces "
                       "are not modelled: remove them or extend jaxsafe.dynamics.rne")
  if moved.any() and (m.opt.density > 0 or m.opt.viscosity > 0):
    raise ValueError("torque dynamics: the model has fluid forces (option density / viscosity "
                     "> 0), not modelled: set them to 0")
  tendon = [object_name(m, mujoco.mjtObj.mjOBJ_TENDON, t) for t in range(m.ntendon)
            if m.tendon_stiffness[t] != 0 or m.tendon_damping[t] != 0]
  if tendon:
    raise ValueError(f"torque dynamics: tendons {tendon} have stiffness or damping, not "
                     "modelled: remove it or extend jaxsafe.dynamics.rne")
  if m.nflex:
    raise ValueError("torque dynamics: models with flexes are not supported")


def dynamics_plan(m: mujoco.MjModel, joint_ids, names) -> DynamicsPlan:
  """The :class:`DynamicsPlan` of the robot joints ``joint_ids`` (hinge or slide) of ``m``.

  Raises:
    ValueError: a body carrying two robot joints, or forces the recursion
      does not model (gravity compensation, dry friction, fluid forces,
      tendon springs or dampers, polynomial springs or dampers, flexes), naming them.
  """
  joint_ids = np.asarray(joint_ids, int)
  B = mujoco.mjtObj.mjOBJ_BODY
  robot_on = {}
  for k, j in enumerate(joint_ids):
    b = int(m.jnt_bodyid[j])
    if b in robot_on:
      raise ValueError(f"torque dynamics: body {object_name(m, B, b)!r} carries two robot "
                       f"joints ({names[robot_on[b]]!r}, {names[k]!r}); put each on its own body")
    robot_on[b] = k
  moved = np.zeros(m.nbody, bool)
  for b in range(1, m.nbody):
    moved[b] = b in robot_on or moved[m.body_parentid[b]]
  _refuse_unmodelled(m, joint_ids, names, moved)
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)       # static bodies at qpos0
  index = {}
  bodies = []
  for b in np.flatnonzero(moved):
    p = int(m.body_parentid[b])
    k = robot_on.get(int(b), -1)
    j = joint_ids[k] if k >= 0 else -1
    bodies.append(_Body(
        parent=index.get(p, -1), parent_rot=d.xmat[p].reshape(3, 3).copy(),
        body_pos=m.body_pos[b].copy(), body_rot=_quat_mat(m.body_quat[b]),
        parent_ipos=m.body_ipos[p].copy() if p in index else np.zeros(3),
        joint=k, kind=int(m.jnt_type[j]) if k >= 0 else -1,
        jnt_pos=m.jnt_pos[j].copy() if k >= 0 else np.zeros(3),
        jnt_axis=m.jnt_axis[j].copy() if k >= 0 else np.zeros(3),
        qpos0=float(m.qpos0[m.jnt_qposadr[j]]) if k >= 0 else 0.0,
        mass=float(m.body_mass[b]), ipos=m.body_ipos[b].copy(),
        irot=_quat_mat(m.body_iquat[b]), inertia=m.body_inertia[b].copy()))
    index[int(b)] = len(bodies) - 1
  flags = int(m.opt.disableflags)
  off = lambda bit: bool(flags & int(bit))
  D = mujoco.mjtDisableBit
  dofs = m.jnt_dofadr[joint_ids]
  gravity = np.zeros(3) if off(D.mjDSBL_GRAVITY) else np.asarray(m.opt.gravity, float).copy()
  damping = np.zeros(len(joint_ids)) if off(D.mjDSBL_DAMPER) else m.dof_damping[dofs].copy()
  stiffness = (np.zeros(len(joint_ids)) if off(D.mjDSBL_SPRING)
               else m.jnt_stiffness[joint_ids].copy())
  return DynamicsPlan(bodies=tuple(bodies), gravity=gravity,
                      armature=m.dof_armature[dofs].copy(), damping=damping,
                      stiffness=stiffness, springref=m.qpos_spring[m.jnt_qposadr[joint_ids]].copy(),
                      joint_names=tuple(names))


def _skew(u):
  return np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]], float)


def _stacked(plan: DynamicsPlan):
  """Per-body constants stacked (nb, ...) for the scans; a body without a robot joint
  is a hinge that never moves (angle 0, jnt_pos 0), a slide has jnt_pos 0."""
  bs = plan.bodies
  has = np.array([b.joint >= 0 for b in bs])
  hinge = np.array([b.joint >= 0 and b.kind == HINGE for b in bs])
  axis = np.array([b.jnt_axis if b.joint >= 0 else np.array([0.0, 0.0, 1.0]) for b in bs])
  jpos = np.array([b.jnt_pos if h else np.zeros(3) for b, h in zip(bs, hinge)])
  K = np.array([_skew(a) for a in axis])
  rot = np.array([b.body_rot for b in bs])
  pos = np.array([b.body_pos for b in bs])
  ipos = np.array([b.ipos for b in bs])
  irot = np.array([b.irot for b in bs])
  inertia = np.array([b.inertia for b in bs])
  prot = np.array([b.parent_rot for b in bs])
  # products of model constants in float64 here: each is then one cast (iv.constant's radius)
  derived = dict(
      rot_K=rot @ K, rot_K2=rot @ K @ K, axis_p=np.einsum("bij,bj->bi", rot, axis),
      anchor_p=pos + np.einsum("bij,bj->bi", rot, jpos), ipos_anchor=ipos - jpos,
      inertia_body=irot @ (inertia[:, :, None] * np.transpose(irot, (0, 2, 1))),
      acc_static=np.einsum("bji,j->bi", prot, -np.asarray(plan.gravity, float)))
  return dict(derived,
      parent=np.array([b.parent for b in bs], np.int32),
      joint=np.array([max(b.joint, 0) for b in bs], np.int32),
      has=has, hinge=hinge, slide=has & ~hinge,
      parent_rot=np.array([b.parent_rot for b in bs]), body_rot=np.array([b.body_rot for b in bs]),
      body_pos=np.array([b.body_pos for b in bs]),
      base=np.array([b.body_pos - b.parent_ipos for b in bs]), jnt_pos=jpos, jnt_axis=axis,
      K=K, K2=K @ K, qpos0=np.array([b.qpos0 for b in bs]),
      mass=np.array([b.mass for b in bs]), ipos=np.array([b.ipos for b in bs]),
      irot=np.array([b.irot for b in bs]), inertia=np.array([b.inertia for b in bs]))


def _index(a: iv.Interval, i):
  return iv.Interval(a.m[i], a.r[i])


def _where(c, a: iv.Interval, b: iv.Interval) -> iv.Interval:
  return iv.Interval(jnp.where(c, a.m, b.m), jnp.where(c, a.r, b.r))


def _set(a: iv.Interval, i, v: iv.Interval) -> iv.Interval:
  return iv.Interval(a.m.at[i].set(v.m), a.r.at[i].set(v.r))


def _pass_constants(plan: DynamicsPlan, dtype):
  """What both Newton-Euler passes start from: the stacked plan in ``dtype``, the
  body count, and interval constants / zeros of that dtype."""
  S = {k: jnp.asarray(v) if v.dtype.kind in "bi" else jnp.asarray(v, dtype)
       for k, v in _stacked(plan).items()}
  C = lambda x: iv.constant(x, dtype)
  zero = lambda *shape: iv.point(jnp.zeros(shape, dtype))
  return S, len(plan.bodies), C, zero


def _joint_motion(x, q, qd, qdd, C, z):
  """One body's joint, split by type: (angle, rate, acceleration) of a hinge and
  (displacement, rate, acceleration) of a slide, each zero for the other type."""
  k = x["joint"]
  hinge, slide = x["hinge"], x["slide"]
  qk = iv.sub(_index(q, k), C(x["qpos0"]))
  qdk, qddk = _index(qd, k), _index(qdd, k)
  return (_where(hinge, qk, z), _where(hinge, qdk, z), _where(hinge, qddk, z),
          _where(slide, qk, z), _where(slide, qdk, z), _where(slide, qddk, z))


def torque_enclosure(plan: DynamicsPlan, q: iv.Interval, qd: iv.Interval,
                     qdd: iv.Interval) -> iv.Interval:
  """Interval (n,) holding the joint torques of every state of a box.

  Args:
    plan: the :func:`dynamics_plan`.
    q, qd, qdd: intervals (n,) of the robot joint positions [rad or m],
      velocities and accelerations; each state of the box is any choice inside them.

  Returns:
    :class:`~jaxsafe.dynamics.interval.Interval` (n,): for every state of the
    box, the torque ``tau`` of the module docstring lies in it [N m or N].

  The intersection of two enclosures by the recursive Newton-Euler algorithm:
  in body frames (:func:`body_frame_enclosure`: tight at the distal joints,
  whose axes are exact there) and in world coordinates
  (:func:`world_frame_enclosure`: tight at the proximal joints, where
  gravity, exact in the world frame, dominates). Each holds the torque; so
  does their intersection.
  """
  a = body_frame_enclosure(plan, q, qd, qdd)
  return intersect(iv.lower(a), iv.upper(a), world_frame_enclosure(plan, q, qd, qdd))


def intersect(lo, hi, b: iv.Interval) -> iv.Interval:
  """The enclosure ``[lo, hi]`` intersected with ``b``, both holding the torque: what
  :func:`torque_enclosure` returns from its two enclosures (a caller that holds the
  body frame's bounds adds the world frame's only where it needs them)."""
  return iv.box(jnp.maximum(lo, iv.lower(b)), jnp.minimum(hi, iv.upper(b)))


def body_frame_enclosure(plan: DynamicsPlan, q: iv.Interval, qd: iv.Interval,
                         qdd: iv.Interval) -> iv.Interval:
  """:func:`torque_enclosure` in the bodies' frames.

  Newton-Euler in each body's own frame (the body origin, MuJoCo's body axes):
  velocities and accelerations outward (the base accelerates at ``-gravity``),
  forces and moments inward. Only the joint's own rotation about its own axis
  is uncertain in a parent-to-child change of frame, and the joint axis is an
  exact constant in its body's frame: the distal joints' torques stay tight
  (in world coordinates a wide axis meets large forces). Both passes are ``lax.scan`` over
  the bodies (one body's code: a short compile).
  """
  dtype = q.m.dtype
  S, nb, C, zero = _pass_constants(plan, dtype)

  def forward(carry, x):
    w_all, a_all, acc_all = carry
    i, p = x["i"], x["parent"]
    pc = jnp.maximum(p, 0)
    static = p < 0
    # a static parent: at rest, accelerating at -gravity (in its own frame)
    w_p = _where(static, zero(3), _index(w_all, pc))
    a_p = _where(static, zero(3), _index(a_all, pc))
    acc_p = _where(static, C(x["acc_static"]), _index(acc_all, pc))
    th, qd_h, qdd_h, disp, qd_s, qdd_s = _joint_motion(x, q, qd, qdd, C, zero())
    axis, jpos = C(x["jnt_axis"]), C(x["jnt_pos"])
    # parent -> child rotation: body_rot (I + sin th K + (1 - cos th) K^2) (Rodrigues)
    Rb = C(x["body_rot"])
    R = iv.add(iv.add(Rb, iv.mul(iv.sin(th), C(x["rot_K"]))),
               iv.mul(iv.sub(C(1.0), iv.cos(th)), C(x["rot_K2"])))
    Rt = iv.transpose(R)
    # the anchor A (a slide's: the body origin), in the parent frame, and its motion
    u_p = C(x["axis_p"])
    r_A = iv.add(C(x["anchor_p"]), iv.mul(u_p, disp))
    acc_A = iv.add(iv.add(acc_p, iv.cross(a_p, r_A)), iv.cross(w_p, iv.cross(w_p, r_A)))
    acc_A = iv.add(iv.add(acc_A, iv.scale(2.0, iv.cross(w_p, iv.mul(u_p, qd_s)))),
                   iv.mul(u_p, qdd_s))
    # into the child frame; the hinge adds its rotation about the (constant) axis
    w_pi = iv.matvec(Rt, w_p)
    w_r = iv.mul(axis, qd_h)
    w_b = iv.add(w_pi, w_r)
    a_b = iv.add(iv.add(iv.matvec(Rt, a_p), iv.mul(axis, qdd_h)), iv.cross(w_pi, w_r))
    back = iv.neg(jpos)        # o_b - A in the body frame
    acc_b = iv.add(iv.add(iv.matvec(Rt, acc_A), iv.cross(a_b, back)),
                   iv.cross(w_b, iv.cross(w_b, back)))
    p_rel = iv.sub(r_A, iv.matvec(R, jpos))     # o_b - o_p in the parent frame
    # Newton and Euler: com acceleration, inertia about the com in the body frame
    ipos = C(x["ipos"])
    acc_c = iv.add(iv.add(acc_b, iv.cross(a_b, ipos)), iv.cross(w_b, iv.cross(w_b, ipos)))
    I = C(x["inertia_body"])
    force = iv.mul(C(x["mass"]), acc_c)
    moment = iv.add(iv.add(iv.matvec(I, a_b), iv.cross(w_b, iv.matvec(I, w_b))),
                    iv.cross(ipos, force))           # about the body origin
    carry = (_set(w_all, i, w_b), _set(a_all, i, a_b), _set(acc_all, i, acc_b))
    return carry, (R, p_rel, force, moment)

  xs = dict(S, i=jnp.arange(nb))
  init = (zero(nb, 3), zero(nb, 3), zero(nb, 3))
  _, (R_rel, p_rel, force, moment) = jax.lax.scan(forward, init, xs)

  # subtree sums, children first (a parent precedes its children), in the parent's
  # frame: f_p += R f_c, n_p += R n_c + p_rel x (R f_c)
  def backward(carry, i):
    f_all, n_all = carry
    R, p = _index(R_rel, i), S["parent"][i]
    f = iv.matvec(R, _index(f_all, i))
    n = iv.add(iv.matvec(R, _index(n_all, i)), iv.cross(_index(p_rel, i), f))
    pc = jnp.maximum(p, 0)
    f_all = _where(p >= 0, _set(f_all, pc, iv.add(_index(f_all, pc), f)), f_all)
    n_all = _where(p >= 0, _set(n_all, pc, iv.add(_index(n_all, pc), n)), n_all)
    return (f_all, n_all), None

  (f_tot, n_tot), _ = jax.lax.scan(backward, (force, moment), jnp.arange(nb)[::-1])
  # hinge: the moment about the anchor, n + (o_b - A) x f; slide: the force
  hinge = S["hinge"][:, None]
  jpos = C(S["jnt_pos"])
  lever = _where(hinge, iv.add(n_tot, iv.cross(iv.neg(jpos), f_tot)), f_tot)
  return _joint_torques(plan, q, qd, qdd, iv.dot(C(S["jnt_axis"]), lever))


def world_frame_enclosure(plan: DynamicsPlan, q: iv.Interval, qd: iv.Interval,
                          qdd: iv.Interval) -> iv.Interval:
  """:func:`torque_enclosure` in world coordinates.

  Newton-Euler on the bodies' centres of mass: angular velocity and
  acceleration and com acceleration forward (the base accelerates at
  ``-gravity``), then each subtree's force and moment about its com backward;
  relative vectors are products of a rotation with a constant offset, so
  their width does not grow with the distance from the base.
  """
  dtype = q.m.dtype
  S, nb, C, zero = _pass_constants(plan, dtype)
  gravity = C(-np.asarray(plan.gravity, float))

  def forward(carry, x):
    R_all, w_all, a_all, acc_all = carry
    i, p = x["i"], x["parent"]
    pc = jnp.maximum(p, 0)
    static = p < 0
    R_p = _where(static, C(x["parent_rot"]), _index(R_all, pc))
    w_p = _where(static, zero(3), _index(w_all, pc))
    a_p = _where(static, zero(3), _index(a_all, pc))
    acc_p = _where(static, gravity, _index(acc_all, pc))
    th, qd_h, qdd_h, disp, qd_s, qdd_s = _joint_motion(x, q, qd, qdd, C, zero())
    B0 = iv.matmul(R_p, C(x["body_rot"]))
    u = iv.matvec(B0, C(x["jnt_axis"]))
    # Rodrigues: R = B0 (I + sin th K + (1 - cos th) K^2) about the joint axis
    R = iv.add(iv.add(B0, iv.mul(iv.sin(th), iv.matmul(B0, C(x["K"])))),
               iv.mul(iv.sub(C(1.0), iv.cos(th)), iv.matmul(B0, C(x["K2"]))))
    rho = iv.matvec(R, C(x["ipos_anchor"]))      # c_b - A (hinge anchor A)
    # r = c_b - c_p = R_p (body_pos - ipos_p) + B0 jnt_pos + R (ipos - jnt_pos) + u disp
    r = iv.add(iv.add(iv.matvec(R_p, C(x["base"])), iv.matvec(B0, C(x["jnt_pos"]))),
               iv.add(rho, iv.mul(u, disp)))
    w_r, a_r = iv.mul(u, qd_h), iv.mul(u, qdd_h)
    v_rel = iv.add(iv.cross(w_r, rho), iv.mul(u, qd_s))
    a_rel = iv.add(iv.add(iv.cross(a_r, rho), iv.cross(w_r, iv.cross(w_r, rho))),
                   iv.mul(u, qdd_s))
    w_b = iv.add(w_p, w_r)
    a_b = iv.add(iv.add(a_p, a_r), iv.cross(w_p, w_r))
    # a_c = a_p + alpha_p x r + w_p x (w_p x r) + 2 w_p x v_rel + a_rel
    acc_b = iv.add(iv.add(acc_p, iv.cross(a_p, r)), iv.cross(w_p, iv.cross(w_p, r)))
    acc_b = iv.add(iv.add(acc_b, iv.scale(2.0, iv.cross(w_p, v_rel))), a_rel)
    # Newton and Euler about the com, inertia in the principal frame R_I = R irot
    R_I = iv.matmul(R, C(x["irot"]))
    R_It = iv.transpose(R_I)
    J = C(x["inertia"])
    Ia = iv.matvec(R_I, iv.mul(J, iv.matvec(R_It, a_b)))
    Iw = iv.matvec(R_I, iv.mul(J, iv.matvec(R_It, w_b)))
    force = iv.mul(C(x["mass"]), acc_b)
    moment = iv.add(Ia, iv.cross(w_b, Iw))
    carry = (_set(R_all, i, R), _set(w_all, i, w_b), _set(a_all, i, a_b),
             _set(acc_all, i, acc_b))
    return carry, (r, rho, u, force, moment)

  xs = dict(S, i=jnp.arange(nb))
  init = (zero(nb, 3, 3), zero(nb, 3), zero(nb, 3), zero(nb, 3))
  _, (rel, rho, axis, force, moment) = jax.lax.scan(forward, init, xs)

  # subtree sums, children first: F_p += F_c, M_p += M_c + (c_c - c_p) x F_c
  def backward(carry, i):
    F_all, M_all = carry
    F, M = _index(F_all, i), _index(M_all, i)
    p = S["parent"][i]
    pc = jnp.maximum(p, 0)
    F_p = iv.add(_index(F_all, pc), F)
    M_p = iv.add(_index(M_all, pc), iv.add(M, iv.cross(_index(rel, i), F)))
    F_all = _where(p >= 0, _set(F_all, pc, F_p), F_all)
    M_all = _where(p >= 0, _set(M_all, pc, M_p), M_all)
    return (F_all, M_all), None

  (F_tot, M_tot), _ = jax.lax.scan(backward, (force, moment), jnp.arange(nb)[::-1])
  # hinge: moment about the anchor, M + (c_b - A) x F; slide: the force
  hinge = S["hinge"][:, None]
  lever = _where(hinge, iv.add(M_tot, iv.cross(rho, F_tot)), F_tot)
  return _joint_torques(plan, q, qd, qdd, iv.dot(axis, lever))


def _joint_torques(plan, q, qd, qdd, per_body):
  """Each robot joint's entry of the per-body axis torques, plus armature, damping, spring."""
  C = lambda x: iv.constant(x, q.m.dtype)
  body_of = np.zeros(q.m.shape[-1], int)
  for j, b in enumerate(plan.bodies):
    if b.joint >= 0:
      body_of[b.joint] = j
  t = _index(per_body, body_of)
  t = iv.add(t, iv.mul(C(plan.armature), qdd))
  t = iv.add(t, iv.mul(C(plan.damping), qd))
  return iv.add(t, iv.mul(C(plan.stiffness), iv.sub(q, C(plan.springref))))


def mjx_torques(mjx_model, qpos0, qpos_adr, dof_adr, q, qdot, qddot):
  """Joint torques at ONE state through ``mjx.inverse`` (the module docstring's ``tau``).

  Args:
    mjx_model: ``mjx.put_model`` of :func:`constraint_free_model` (any float dtype:
      cast to that of ``q``).
    qpos0: (nq,) the model's qpos0; qpos_adr, dof_adr: (n,) the robot joints'
      addresses (numpy).
    q, qdot, qddot: (n,) the robot joint state; other joints at qpos0, at rest.

  Returns:
    (n,) ``qfrc_inverse`` at the robot dofs [N m or N].
  """
  dtype = q.dtype
  mm = cast_floats(mjx_model, dtype)
  d = cast_floats(mjx.make_data(mm), dtype)
  qpos = jnp.asarray(qpos0, dtype).at[qpos_adr].set(q)
  qvel = jnp.zeros(mm.nv, dtype).at[dof_adr].set(qdot)
  qacc = jnp.zeros(mm.nv, dtype).at[dof_adr].set(qddot)
  d = d.replace(qpos=qpos, qvel=qvel, qacc=qacc)
  return mjx.inverse(mm, d).qfrc_inverse[dof_adr]
