"""Torque limits of the robot joints: what the actuators can apply at each joint.

Read from the MJCF model (:func:`torque_limits_from_model`), per robot joint,
as the intersection of every limit the model declares:

* the actuators with a joint transmission on it: each contributes
  ``gear * forcerange`` where ``forcelimited``, or ``gear * gain * ctrlrange``
  for a plain motor (fixed gain, no bias, no activation dynamics) with
  ``ctrllimited``; the joint's range is their sum (an actuator with neither
  limit makes the sum unbounded). Actuators with other transmissions
  (tendons, sites, ...) are not counted: less capacity, never more;
* the joint's ``actuatorfrcrange`` (``jnt_actfrcrange`` where
  ``jnt_actfrclimited``): MuJoCo clamps the actuators' total force to it;
* ``<custom><numeric name="jaxsafe/tau_max">`` (one value, one per robot
  joint, or one per hinge/slide joint of the model): ``[-tau_max, tau_max]``;
* the ``tau_max`` argument, the same.

A joint with no finite range from any of them is refused by name.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsafe import validation
from jaxsafe.scene.custom import custom_numeric
from jaxsafe.scene.pairs import HINGE, SLIDE, object_name

__all__ = ["TorqueLimits", "torque_limits_from_model"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TorqueLimits:
  """Per-joint actuator torque range ``[tau_min, tau_max]`` (a pytree).

  Build with :meth:`create` (validated) or :func:`torque_limits_from_model`.

  Attributes:
    tau_min: (n,) most negative torque (< 0) [N m for hinges, N for slides].
    tau_max: (n,) most positive torque (> 0).
    names: joint names (static), used in messages.
  """

  tau_min: jax.Array
  tau_max: jax.Array
  names: tuple[str, ...] = dataclasses.field(default=(), metadata=dict(static=True))

  @classmethod
  def create(cls, tau_max, tau_min=None, names=None, dtype=None) -> "TorqueLimits":
    """Validated limits; ``tau_min = -tau_max`` when not given; scalars broadcast.

    Raises:
      ValueError: naming the joint, for a non-finite value, ``tau_max <= 0``,
        ``tau_min >= 0``, mismatched lengths or names.
    """
    who = "TorqueLimits.create"
    hi = _vector(who, "tau_max", tau_max)
    lo = -hi if tau_min is None else _vector(who, "tau_min", tau_min)
    n = max(hi.size, lo.size)
    if hi.size not in (1, n) or lo.size not in (1, n):
      raise ValueError(f"{who}: tau_max has {hi.size} values and tau_min {lo.size}")
    hi, lo = np.broadcast_to(hi, (n,)).copy(), np.broadcast_to(lo, (n,)).copy()
    if names is None:
      names = tuple(f"joint{i}" for i in range(n))
    names = tuple(names)
    if len(names) != n or not all(isinstance(x, str) for x in names):
      raise ValueError(f"{who}: names must be {n} joint names, got {names!r}")
    _check(who, lo, hi, names)
    dtype = jnp.dtype(dtype or jnp.result_type(float))
    out = cls(jnp.asarray(lo, dtype), jnp.asarray(hi, dtype), names)
    _check(f"{who} (in {dtype})", np.asarray(out.tau_min, float),
           np.asarray(out.tau_max, float), names)
    return out

  @property
  def n(self) -> int:
    return self.tau_max.shape[-1]

  @property
  def dtype(self):
    return self.tau_max.dtype

  def astype(self, dtype) -> "TorqueLimits":
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

  def check(self, who: str = "TorqueLimits") -> None:
    """ValueError naming the joint where concrete values are invalid; no-op when traced."""
    if not validation.is_concrete((self.tau_min, self.tau_max)):
      return
    lo, hi = np.asarray(self.tau_min, float), np.asarray(self.tau_max, float)
    if lo.shape != hi.shape or lo.ndim != 1:
      raise ValueError(f"{who}: tau_min and tau_max must have shape (n,), got "
                       f"{lo.shape} and {hi.shape}")
    _check(who, lo, hi, self.names)

  def valid(self):
    """In-graph form of :meth:`check` (bool scalar)."""
    return (jnp.all(jnp.isfinite(self.tau_min)) & jnp.all(jnp.isfinite(self.tau_max))
            & jnp.all(self.tau_min < 0) & jnp.all(self.tau_max > 0))


def _vector(who, name, value):
  if value is None or isinstance(value, (bool, np.bool_, str, bytes)):
    raise ValueError(f"{who}: {name} must be real numbers, got {value!r}")
  arr = np.asarray(value)
  if arr.dtype.kind not in "iuf" or arr.ndim > 1:
    raise ValueError(f"{who}: {name} must be a real scalar or (n,) array, got {value!r}")
  return arr.astype(float).reshape(-1)


def _check(who, lo, hi, names):
  for i in range(len(hi)):
    name = f" ({names[i]!r})" if i < len(names) else ""
    for field, v in (("tau_max", hi[i]), ("tau_min", lo[i])):
      if not np.isfinite(v):
        raise ValueError(f"{who}: joint {i}{name}: {field} = {v} is not finite")
    if not hi[i] > 0:
      raise ValueError(f"{who}: joint {i}{name}: tau_max = {hi[i]} must be > 0 (the "
                       "joint must be able to brake both ways)")
    if not lo[i] < 0:
      raise ValueError(f"{who}: joint {i}{name}: tau_min = {lo[i]} must be < 0 (the "
                       "joint must be able to brake both ways)")


def _actuator_ranges(m, joint_ids):
  """(n, 2) sum of the joint-transmission actuators' ranges per robot joint
  ((-inf, inf) where one is unbounded or there is none), and their names."""
  T = mujoco.mjtTrn
  joint_trn = (int(T.mjTRN_JOINT), int(T.mjTRN_JOINTINPARENT))
  index = {int(j): k for k, j in enumerate(joint_ids)}
  total = np.zeros((len(joint_ids), 2))
  count = np.zeros(len(joint_ids), int)
  bounded = np.ones(len(joint_ids), bool)
  for a in range(m.nu):
    if int(m.actuator_trntype[a]) not in joint_trn or int(m.actuator_trnid[a, 0]) not in index:
      continue
    k = index[int(m.actuator_trnid[a, 0])]
    count[k] += 1
    rng = None
    if m.actuator_forcelimited[a]:
      rng = np.asarray(m.actuator_forcerange[a], float)
    plain_motor = (m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
                   and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
                   and m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE)
    if plain_motor and m.actuator_ctrllimited[a]:
      c = np.sort(m.actuator_gainprm[a, 0] * np.asarray(m.actuator_ctrlrange[a], float))
      rng = c if rng is None else np.array([max(rng[0], c[0]), min(rng[1], c[1])])
    if rng is None:
      bounded[k] = False
      continue
    g = m.actuator_gear[a, 0] * rng
    total[k] += [g.min(), g.max()]
  total[~bounded | (count == 0)] = [-np.inf, np.inf]
  return total


def torque_limits_from_model(m: mujoco.MjModel, joint_ids, names, tau_max=None,
                             dtype=None) -> TorqueLimits:
  """The :class:`TorqueLimits` of the robot joints (module docstring: the sources).

  Args:
    m: the MuJoCo model (e.g. ``scene.mj_model``).
    joint_ids: (n,) robot joint ids (``scene.joint_ids``); names: their names.
    tau_max: optional scalar or (n,) symmetric limit, intersected with the model's.
    dtype: float dtype of the result.

  Raises:
    ValueError: naming the joint where no finite range can be read, or where
      the intersection leaves no braking torque in one direction; a bad
      ``jaxsafe/tau_max`` numeric or argument.
  """
  who = "torque_limits_from_model"
  joint_ids = np.asarray(joint_ids, int)
  n = len(joint_ids)
  rng = _actuator_ranges(m, joint_ids)
  for k, j in enumerate(joint_ids):
    if m.jnt_actfrclimited[j]:
      lo, hi = m.jnt_actfrcrange[j]
      rng[k] = [max(rng[k, 0], lo), min(rng[k, 1], hi)]
  sym = []
  value = custom_numeric(m, "jaxsafe/tau_max")
  if value is not None:
    all_ids = [j for j in range(m.njnt) if m.jnt_type[j] in (HINGE, SLIDE)]
    if value.size == 1:
      value = np.full(n, value[0])
    elif value.size == len(all_ids) and value.size != n:
      value = value[[all_ids.index(j) for j in joint_ids]]
    elif value.size != n:
      raise ValueError(f"<numeric name='jaxsafe/tau_max'> has {value.size} values; expected "
                       f"1, {n} (robot joints) or {len(all_ids)} (hinge/slide joints)")
    sym.append(("<numeric name='jaxsafe/tau_max'>", value))
  if tau_max is not None:
    arr = _vector(who, "tau_max", tau_max)
    if arr.size not in (1, n):
      raise ValueError(f"{who}: tau_max has {arr.size} values, expected 1 or {n} ({tuple(names)})")
    sym.append(("tau_max", np.broadcast_to(arr, (n,))))
  for source, v in sym:
    for k in range(n):
      if not (np.isfinite(v[k]) and v[k] > 0):
        raise ValueError(f"{who}: joint {names[k]!r}: {source} = {v[k]} must be finite and > 0")
      rng[k] = [max(rng[k, 0], -v[k]), min(rng[k, 1], v[k])]
  missing = [names[k] for k in range(n) if not np.all(np.isfinite(rng[k]))]
  if missing:
    raise ValueError(
        f"{who}: no torque limit for joints {missing}: give each a force-limited actuator "
        "(forcerange, or ctrlrange on a motor), an actuatorfrcrange, "
        "<custom><numeric name='jaxsafe/tau_max'>, or the tau_max argument")
  J = mujoco.mjtObj.mjOBJ_JOINT
  for k in range(n):
    if not (rng[k, 0] < 0 < rng[k, 1]):
      raise ValueError(f"{who}: joint {names[k]!r} ({object_name(m, J, joint_ids[k])}): "
                       f"its torque range [{rng[k, 0]:g}, {rng[k, 1]:g}] cannot brake both ways "
                       "(it must hold 0 inside)")
  return TorqueLimits.create(tau_max=rng[:, 1], tau_min=rng[:, 0], names=tuple(names),
                             dtype=dtype)
