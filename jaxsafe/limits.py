"""Joint limits of a serial robot: positions, velocities, accelerations and envelopes.

The limits are the e-state constraint bounds (10)-(15) of Rubrecht et al. (2012).
The controller works with positions shrunk by an envelope ``e_j`` (Sect. 5.1.2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe import validation

__all__ = ["JointLimits"]

_FIELDS = ("q_min", "q_max", "v_max", "a_max", "v_min", "a_min", "envelope")


# The rules of valid limits, one place for the concrete check (``_check_values``,
# naming the joint) and the in-graph one (``JointLimits.valid``): each a predicate
# on the fields (numpy or jax arrays) and its message.
_RULES = (
    (lambda a: a["q_min"] < a["q_max"], "q_min = {q_min} must be < q_max = {q_max}"),
    (lambda a: a["v_max"] > 0, "v_max = {v_max} must be > 0"),
    (lambda a: a["v_min"] < 0, "v_min = {v_min} must be < 0"),
    (lambda a: a["a_max"] > 0, "a_max = {a_max} must be > 0"),
    (lambda a: a["a_min"] < 0, "a_min = {a_min} must be < 0"),
    (lambda a: a["envelope"] >= 0, "envelope = {envelope} must be >= 0"),
    (lambda a: a["q_min"] + a["envelope"] < a["q_max"] - a["envelope"],
     "envelope = {envelope} leaves no room in [{q_min}, {q_max}]"),
)


def _field_array(who: str, field: str, value):
  """``value`` as a float64 numpy array; ValueError naming the field for None, a bool,
  a string, a complex or an object value (``True`` is no velocity, ``"1"`` no position)."""
  if value is None:
    raise ValueError(f"{who}: {field} is required, got None")
  try:
    kind = np.asarray(value).dtype.kind
  except Exception:   # ragged lists and the like
    kind = "O"
  if kind not in "iuf" or isinstance(value, (bool, np.bool_, str, bytes)):
    raise ValueError(f"{who}: {field} must be real numbers (float or integer; not bool, "
                     f"str, complex or None), got {value!r}")
  return np.asarray(value, dtype=np.float64)


def _check_names(who: str, names, n: int, allow_empty: bool = False) -> tuple:
  """The joint names as a tuple of n distinct strings (or ``()`` where
  ``allow_empty``: no names, as the plain constructor gives); ValueError otherwise."""
  if isinstance(names, (str, bytes)):
    raise ValueError(f"{who}: names must be a sequence of joint names, got the single "
                     f"string {names!r}")
  try:
    names = tuple(names)
  except TypeError:
    raise ValueError(f"{who}: names must be a sequence of joint names, got {names!r}") from None
  if allow_empty and not names:
    return ()
  bad = [x for x in names if not isinstance(x, str)]
  if bad:
    raise ValueError(f"{who}: names must be strings, got {bad[0]!r} in {names!r}")
  if len(names) != n:
    raise ValueError(f"{who}: names has {len(names)} entries, expected {n} (one per joint)")
  dup = sorted({x for x in names if names.count(x) > 1})
  if dup:
    raise ValueError(f"{who}: names must be distinct, {dup} repeat in {names!r}")
  return names


# XLA on CPU flushes subnormals to 0: a subnormal v or a limit would become 0 (checked
# in the limits' dtype, after the cast).
_NO_SUBNORMAL = ("v_max", "a_max", "v_min", "a_min")


def _check_values(arrays: dict, names, who: str) -> None:
  """ValueError naming the joint and the field unless the values are valid limits.

  ``arrays``: the seven fields as (n,) float arrays.
  """
  def fail(i, message):
    name = f" ({names[i]!r})" if i < len(names) else ""
    raise ValueError(f"{who}: joint {i}{name}: {message}")

  for field in _FIELDS:
    arr = arrays[field]
    for i in np.flatnonzero(~np.isfinite(arr)):
      fail(i, f"{field} = {arr[i]} is not finite")
  holds = [rule(arrays) for rule, _ in _RULES]
  for i in range(len(arrays["q_min"])):
    for ok, (_, message) in zip(holds, _RULES):
      if not ok[i]:
        fail(i, message.format(**{f: arrays[f][i] for f in _FIELDS}))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class JointLimits:
  """Per-joint limits; a pytree usable under ``jit`` and ``vmap``.

  Build it with :meth:`JointLimits.create`, which validates the values; the
  plain constructor does not (it is what ``jax.tree_util`` uses).

  Attributes:
    q_min: (n,) minimum joint position q_m [rad].
    q_max: (n,) maximum joint position q_M [rad].
    v_min: (n,) minimum joint velocity (negative) [rad/s].
    v_max: (n,) maximum joint velocity (positive) [rad/s].
    a_min: (n,) minimum joint acceleration (negative) [rad/s^2].
    a_max: (n,) maximum joint acceleration (positive) [rad/s^2].
    envelope: (n,) envelope e_j the controller keeps from q_min and q_max [rad].
    names: joint names (static), used in error messages.
  """

  q_min: jax.Array
  q_max: jax.Array
  v_min: jax.Array
  v_max: jax.Array
  a_min: jax.Array
  a_max: jax.Array
  envelope: jax.Array
  names: tuple[str, ...] = dataclasses.field(
      default=(), metadata=dict(static=True))

  @classmethod
  def create(
      cls,
      q_min,
      q_max,
      v_max,
      a_max,
      v_min=None,
      a_min=None,
      envelope=0.0,
      names: Sequence[str] | None = None,
      dtype=None,
  ) -> "JointLimits":
    """Validates the limits and builds them.

    Scalars are broadcast to the number of joints given by the longest input.
    ``v_min = -v_max`` and ``a_min = -a_max`` when not given.

    Raises:
      ValueError: naming the joint and the field, when lengths differ, a value
        is not finite, ``q_min >= q_max``, ``v_min >= 0``, ``v_max <= 0``,
        ``a_min >= 0``, ``a_max <= 0``, or the envelope is negative or leaves
        no room between the shrunk position limits.
    """
    raw = dict(q_min=q_min, q_max=q_max, v_max=v_max, a_max=a_max)
    raw["v_min"] = None if v_min is None else v_min
    raw["a_min"] = None if a_min is None else a_min
    raw["envelope"] = envelope
    arrays = {}
    for field, value in raw.items():
      if value is None and field in ("v_min", "a_min"):
        continue
      arr = _field_array("JointLimits.create", field, value)
      if arr.ndim > 1:
        raise ValueError(
            f"JointLimits.{field} must be a scalar or a 1-D array, got shape "
            f"{arr.shape}")
      arrays[field] = arr
    lengths = {f: a.shape[0] for f, a in arrays.items() if a.ndim == 1}
    n = max(lengths.values(), default=1)
    bad = {f: m for f, m in lengths.items() if m != n}
    if bad:
      raise ValueError(
          f"JointLimits fields have mismatched lengths: {lengths} (expected all "
          f"{n} or scalars)")
    arrays = {f: np.broadcast_to(a, (n,)).copy() for f, a in arrays.items()}
    if "v_min" not in arrays:
      arrays["v_min"] = -arrays["v_max"]
    if "a_min" not in arrays:
      arrays["a_min"] = -arrays["a_max"]
    names = (_check_names("JointLimits.create", names, n) if names is not None
             else tuple(f"joint{i}" for i in range(n)))

    _check_values(arrays, names, "JointLimits")
    dtype = jnp.dtype(dtype or jnp.result_type(float))
    if not jnp.issubdtype(dtype, jnp.floating):
      raise ValueError(f"JointLimits.create: dtype must be a floating type, got {dtype}")
    limits = cls(**{f: jnp.asarray(v, dtype=dtype) for f, v in arrays.items()},
                 names=names)
    # the cast may overflow (1e39 -> inf in float32) or underflow (1e-50 -> 0)
    limits.check(f"JointLimits.create (in {dtype})")
    return limits

  @property
  def n(self) -> int:
    """Number of joints."""
    return self.q_min.shape[-1]

  @property
  def dtype(self):
    return self.q_min.dtype

  def astype(self, dtype) -> "JointLimits":
    """The same limits in another floating dtype."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

  def replace(self, **changes) -> "JointLimits":
    """The limits with some fields changed; concrete values are validated as in
    :meth:`create` (traced ones, under ``jit``, by :meth:`valid` in the graph).

    A new field is cast to the limits' dtype first (1e39 is inf in float32: refused)
    and must have the field's shape (a scalar is broadcast to it); ``names`` must
    be one distinct string per joint.
    """
    who = "JointLimits.replace"
    unknown = sorted(set(changes) - set(_FIELDS) - {"names"})
    if unknown:
      raise ValueError(f"{who}: unknown fields {unknown}; the fields are {_FIELDS + ('names',)}")
    cast = {}
    for field, value in changes.items():
      if field == "names":
        cast[field] = _check_names(who, value, self.n, allow_empty=True)
        continue
      old = getattr(self, field)
      if validation.is_concrete(value):
        _field_array(who, field, value)   # refuses bool, str, complex, None
      else:
        validation.real_array(field, value, np.shape(value), who)
      shape = np.shape(old)
      if np.shape(value) not in (shape, ()):
        raise ValueError(f"{who}: {field} must have shape {shape} (one entry per joint "
                         f"{self.names}) or be a scalar, got {np.shape(value)}")
      with np.errstate(over="ignore"):   # an overflow to inf is refused by check below
        cast[field] = jnp.broadcast_to(jnp.asarray(value, self.dtype), shape)
    new = dataclasses.replace(self, **cast)
    new.check(who)
    return new

  def check(self, who: str = "JointLimits") -> None:
    """Raises ValueError naming the joint and the field where concrete values are
    invalid (the rules of :meth:`create`); a no-op for traced limits."""
    if not validation.is_concrete(tuple(getattr(self, f) for f in _FIELDS)):
      return
    arrays = {f: np.asarray(getattr(self, f)) for f in _FIELDS}
    shapes = {f: a.shape for f, a in arrays.items()}
    if len(set(shapes.values())) != 1 or arrays["q_min"].ndim != 1:
      raise ValueError(f"{who}: every field must have shape (n,), got {shapes}")
    for f, a in arrays.items():
      if not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"{who}: JointLimits.{f} must be floating, got {a.dtype}")
    _check_values({f: a.astype(np.float64) for f, a in arrays.items()}, self.names, who)
    for f in _NO_SUBNORMAL:
      a = arrays[f]
      for i in np.flatnonzero(np.abs(a) < np.finfo(a.dtype).tiny):
        name = f" ({self.names[i]!r})" if i < len(self.names) else ""
        raise ValueError(f"{who}: joint {i}{name}: {f} = {a[i]} is subnormal in {a.dtype} "
                         "(XLA on CPU flushes it to 0)")

  def valid(self):
    """In-graph form of :meth:`check`: a bool scalar, True where every rule holds."""
    fields = {f: getattr(self, f) for f in _FIELDS}
    ok = jnp.asarray(True)
    for x in fields.values():
      ok = ok & jnp.all(jnp.isfinite(x))
    for rule, _ in _RULES:
      ok = ok & jnp.all(rule(fields))
    return ok

  def controller_position_limits(self) -> tuple[jax.Array, jax.Array]:
    """Position limits the controller enforces: shrunk by the envelope e_j."""
    return self.q_min + self.envelope, self.q_max - self.envelope

  def scaled_accelerations(self, alpha) -> "JointLimits":
    """Limits with accelerations scaled by ``alpha`` (ASB2, Sect. 4.5.2)."""
    return self.replace(a_min=self.a_min * alpha, a_max=self.a_max * alpha)
