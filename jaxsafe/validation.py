"""Input validation shared by the public functions: clear errors before long work.

Rules (issue 12): shapes and dtypes are known at trace time and always checked;
values are checked only where they are concrete. A traced value (under
``jit`` / ``vmap`` / ``grad``) passes through unchanged, and the in-graph
checks turn a bad one into a status or reason (e.g. ``NON_FINITE_INPUT``),
never into a silent broadcast. Integer and boolean arrays are accepted (they
are cast to the float dtype downstream); complex, object and string arrays
are refused. Every error names the function, the argument, what was expected
and what was received.
"""

from __future__ import annotations

import numbers
import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


def is_traced(x) -> bool:
  """True where ``x`` (or a leaf of the pytree ``x``) is a JAX tracer."""
  return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def is_concrete(x) -> bool:
  """True where ``x`` has a value now (not a tracer under jit / vmap)."""
  if is_traced(x):
    return False
  try:
    np.asarray(x)
  except (jax.errors.TracerArrayConversionError,
          jax.errors.ConcretizationTypeError):
    return False
  return True


# Integer options (budgets, slots, step counts) become int32 in the graph: a
# larger one wraps around (10**12 budget -> a negative int32: nothing decided).
INT32_MAX = int(np.iinfo(np.int32).max)


class Range(NamedTuple):
  """The admissible interval of a number (finite, and ``low <= x <= high`` or open)."""

  low: float | None = None
  high: float | None = None
  low_open: bool = False
  high_open: bool = False

  def contains(self, x):
    """Elementwise bool: ``x`` finite and in the interval (traced or concrete)."""
    x = jnp.asarray(x)
    ok = jnp.isfinite(x)
    if self.low is not None:
      ok = ok & ((x > self.low) if self.low_open else (x >= self.low))
    if self.high is not None:
      ok = ok & ((x < self.high) if self.high_open else (x <= self.high))
    return ok


# One home for the ranges of the numbers that every layer takes (the API's
# checks, the CLI's options, the controller's traced parameters read them here).
RANGES = {
    "dt": Range(0.0, None, low_open=True),            # control period [s]
    "alpha": Range(0.0, 1.0, low_open=True),          # deceleration scale of (32)
    "clearance": Range(0.0),                          # e_c [m]
    "budget": Range(1),                               # ASB distance evaluations
    "damping": Range(0.0),                            # lambda of (2)
    "smooth_gain": Range(0.0),                        # a of (35) [m/s]
}


def in_range(name: str, value, who: str | None = None, *, dtype=None,
             label: str | None = None) -> None:
  """:func:`real_scalar` with the range ``RANGES[name]``; ``label`` names the value
  in the message (a CLI option, ``--dt``), default ``name``."""
  r = RANGES[name]
  real_scalar(name if label is None else label, value, who, low=r.low, high=r.high,
              low_open=r.low_open, high_open=r.high_open, dtype=dtype)


def _prefix(who):
  return f"{who}: " if who else ""


def _dtype_of(x):
  dtype = getattr(x, "dtype", None)
  if dtype is None:
    try:
      dtype = np.asarray(x).dtype
    except Exception:  # ragged lists and the like
      return np.dtype(object)
  return np.dtype(dtype)


def _shape_text(shape):
  """``(B, 6)`` for a batch of 6-vectors, ``(n,)`` for a vector of any length."""
  open_axis = "B" if len(shape) > 1 else "n"
  return ("(" + ", ".join(open_axis if s is None else str(s) for s in shape)
          + ("," if len(shape) == 1 else "") + ")")


def real_array(name: str, value, shape, who: str | None = None, what: str = "") -> None:
  """Raises ValueError unless ``value`` is a real array of ``shape``.

  Args:
    name: the argument's name in the message.
    value: array-like (concrete or traced).
    shape: the expected shape; ``None`` entries match any size.
    who: the public function, named in the message.
    what: optional explanation of the axes, e.g. ``"joints ('a', 'b')"``.
  """
  dtype = _dtype_of(value)
  if dtype.kind not in "biuf":
    raise ValueError(f"{_prefix(who)}{name} must be a real (float or integer) array, "
                     f"got dtype {dtype}")
  got = tuple(np.shape(value))
  if len(got) != len(shape) or any(s is not None and s != g for s, g in zip(shape, got)):
    extra = f" ({what})" if what else ""
    raise ValueError(f"{_prefix(who)}{name} must have shape {_shape_text(shape)}{extra}, "
                     f"got {got}")


def scalar_type(name: str, value, who: str | None = None) -> None:
  """Raises ValueError unless ``value`` is a real scalar (shape (), not a bool); no value check."""
  real_array(name, value, (), who)
  if _dtype_of(value).kind == "b":
    raise ValueError(f"{_prefix(who)}{name} must be a real number, got the bool {value!r}")


def real_scalar(name: str, value, who: str | None = None, *, low=None, high=None,
                low_open: bool = False, high_open: bool = False, dtype=None) -> None:
  """Raises ValueError unless ``value`` is a real scalar, finite and in range (if concrete).

  A bool is refused (``True`` is no period or scale). With ``dtype``, the value
  cast to it is checked too (1e-50 is 0 in float32). A traced scalar is checked
  for shape and dtype only.
  """
  scalar_type(name, value, who)
  if not is_concrete(value):
    return
  v = float(np.asarray(value))
  lo = "" if low is None else ("(" if low_open else "[") + f"{low:g}"
  hi = "" if high is None else f"{high:g}" + (")" if high_open else "]")
  expected = (f"in {lo}, {hi}" if low is not None and high is not None
              else f"{'>' if low_open else '>='} {low:g}" if low is not None
              else f"{'<' if high_open else '<='} {high:g}" if high is not None else "")

  def bad(x):
    out = not np.isfinite(x)
    if low is not None:
      out |= x <= low if low_open else x < low
    if high is not None:
      out |= x >= high if high_open else x > high
    return out

  if bad(v):
    raise ValueError(f"{_prefix(who)}{name} must be a finite number {expected}".rstrip()
                     + f", got {v!r}")
  if dtype is not None:
    with np.errstate(over="ignore", under="ignore"):
      cast = float(np.asarray(v, np.dtype(dtype)))
    if bad(cast):
      raise ValueError(f"{_prefix(who)}{name} = {v!r} is {cast!r} in {np.dtype(dtype)}: it must "
                       f"stay a finite number {expected}".rstrip())


def integer(name: str, value, who: str | None = None, *, low: int | None = None,
            high: int | None = None, optional: bool = False) -> None:
  """Raises ValueError unless ``value`` is a Python/NumPy integer in [``low``, ``high``];
  None if optional. ``high=INT32_MAX`` for an option that becomes an int32 in the graph."""
  if value is None and optional:
    return
  if isinstance(value, bool) or not isinstance(value, numbers.Integral):
    raise ValueError(f"{_prefix(who)}{name} must be an integer{' or None' if optional else ''}, "
                     f"got {value!r}")
  if low is not None and value < low:
    raise ValueError(f"{_prefix(who)}{name} must be an integer >= {low}, got {value}")
  if high is not None and value > high:
    why = " (it is an int32 in the compiled graph)" if high >= INT32_MAX - 1 else ""
    raise ValueError(f"{_prefix(who)}{name} must be an integer <= {high}{why}, got {value}")


def int32_option(name: str, value, who: str | None = None, *, low: int | None = None,
                 optional: bool = False) -> None:
  """:func:`integer` for an option that becomes an int32 in the graph (<= INT32_MAX)."""
  integer(name, value, who, low=low, high=INT32_MAX, optional=optional)


def index(name: str, value, size: int, who: str | None = None, names=None) -> int:
  """The Python int of an index into ``size`` entries (negative from the end), or of a
  name in ``names``; raises ValueError naming the argument unless it is an integer
  (not a bool, float or string) in range."""
  if names is not None and isinstance(value, str):
    if value not in names:
      raise ValueError(f"{_prefix(who)}{name} = {value!r} is not one of {tuple(names)}")
    return list(names).index(value)
  if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
    try:   # a concrete 0-d integer array (numpy or jax) is an index too
      if isinstance(value, (bool, np.bool_, str, bytes)):
        raise TypeError
      arr = np.asarray(value)
      if arr.ndim != 0 or arr.dtype.kind not in "iu":
        raise TypeError
      value = operator.index(arr.item())
    except Exception:
      also = " or a joint name" if names is not None else ""
      raise ValueError(f"{_prefix(who)}{name} must be an integer{also}, got {value!r}") from None
  value = int(value)
  if not -size <= value < size:
    raise ValueError(f"{_prefix(who)}{name} = {value} is out of range for {size} entries")
  return value % size if size else value


def boolean(name: str, value, who: str | None = None) -> None:
  """Raises ValueError unless ``value`` is a flag: a Python or NumPy bool, a concrete 0-d
  bool array, or the integer 0 or 1 (a string such as ``"no"`` is truthy: refused)."""
  if isinstance(value, (bool, np.bool_)):
    return
  if isinstance(value, numbers.Integral) and value in (0, 1):
    return
  if (not isinstance(value, (str, bytes)) and is_concrete(value) and np.ndim(value) == 0
      and _dtype_of(value).kind == "b"):
    return
  raise ValueError(f"{_prefix(who)}{name} must be True or False, got {value!r}")


def choice(name: str, value, allowed, who: str | None = None) -> None:
  """Raises ValueError unless ``value`` is one of ``allowed``."""
  if not isinstance(value, (str, type(None))) or value not in allowed:
    raise ValueError(f"{_prefix(who)}{name} must be one of "
                     f"{', '.join(map(repr, allowed))}, got {value!r}")


def positive_scalar(name: str, value, dtype=None, who: str | None = None):
  """Raises ValueError if a concrete ``value`` is not a real finite number > 0 (also
  once cast to ``dtype``, where given: 1e-50 is 0 in float32); a bool or a
  non-scalar is refused, traced or not.

  Traced values cannot be checked at trace time; they pass through with
  non-positive or non-finite entries replaced by NaN, so every verdict built
  on them is "not safe".
  """
  if is_concrete(value):
    real_scalar(name, value, who, low=0.0, low_open=True, dtype=dtype)
    return value
  scalar_type(name, value, who)
  value = jnp.asarray(value)
  return jnp.where(jnp.isfinite(value) & (value > 0), value, jnp.nan)


def control_period(who: str, dt, dtype=None):
  """:func:`positive_scalar` for the control period ``dt`` [s], and a concrete dt
  whose square stays finite in ``dtype`` (the closed forms (26)-(32) use dt^2;
  1e300 s would raise OverflowError deep inside). Returns dt (traced: NaN where
  invalid)."""
  dt = positive_scalar("dt", dt, dtype, who)
  if is_concrete(dt):
    d = float(np.asarray(dt))
    big = float(np.finfo(np.dtype(dtype) if dtype is not None else np.float64).max)
    if not d * d < big:
      raise ValueError(f"{who}: dt = {d!r} s is too large: dt^2 overflows in "
                       f"{np.dtype(dtype) if dtype is not None else np.float64}")
  return dt


def joint_vector(name: str, value, n: int, dtype, batched: bool = False, who: str | None = None):
  """Converts to an array of ``n`` joints (last axis); raises on a wrong shape or dtype."""
  kind = _dtype_of(value).kind
  if kind not in "biuf":
    raise ValueError(f"{_prefix(who)}{name} must be a real (float or integer) array, "
                     f"got dtype {_dtype_of(value)}")
  arr = jnp.asarray(value, dtype)
  if arr.ndim == 0 or arr.shape[-1] != n or (not batched and arr.ndim != 1):
    expected = f"(..., {n})" if batched else f"({n},)"
    raise ValueError(
        f"{_prefix(who)}{name} must have shape {expected} (one entry per joint), got {arr.shape}")
  return arr


def broadcastable(who: str, **arrays) -> None:
  """Raises ValueError naming the arrays unless their shapes broadcast together
  (leading batch axes of joint arrays: (4, n) with (1, n) or (n,), not with (3, n))."""
  shapes = {k: tuple(np.shape(v)) for k, v in arrays.items() if v is not None}
  try:
    np.broadcast_shapes(*shapes.values())
  except ValueError:
    raise ValueError(f"{who}: the batch axes of {', '.join(shapes)} do not broadcast: "
                     + ", ".join(f"{k} {s}" for k, s in shapes.items())) from None


def joint_positions(scene, name: str, value, who: str, batched: bool = False) -> None:
  """Raises ValueError unless ``value`` is a real (n,) (or (B, n)) array for ``scene``'s joints."""
  shape = (None, scene.n) if batched else (scene.n,)
  real_array(name, value, shape, who, what=f"one entry per joint {tuple(scene.joint_names)}")


def single_joint(who: str, limits):
  """Returns ``limits`` if they are for one joint; raises ValueError otherwise."""
  if limits.n != 1:
    raise ValueError(
        f"{who} maps one joint; got limits for {limits.n} joints ({limits.names}). "
        "Select one, e.g. with jax.tree_util.tree_map(lambda x: x[i:i+1], limits)")
  return limits


def scene_method_args(scene, who: str, q, *, exact_per_group=0, dt=1.0, clearance=None) -> None:
  """The argument checks of the ``Scene`` methods (q of shape (n,), dt > 0, e_c >= 0)."""
  joint_positions(scene, "q", q, who)
  int32_option("exact_per_group", exact_per_group, who, low=0)
  real_scalar("dt", dt, who, low=0.0, low_open=True)
  if clearance is not None:
    real_scalar("clearance", clearance, who, low=0.0)


def qp_arguments(who: str, arrays: dict, *, max_iter=None, tol=None, kkt_tol=None,
                 damping=None, max_outer=None) -> None:
  """The argument checks of ``solve_qp`` / ``solve_least_squares`` (shapes are checked there).

  Arrays (None: absent; A_eq / b_eq included) must be real; ``max_iter`` and ``max_outer``
  integers >= 0 (0: no working-set change / no proximal outer iteration); ``tol``,
  ``kkt_tol`` in (0, 0.1) and ``damping`` >= 0 where given and concrete.
  """
  for name, value in arrays.items():
    if value is not None and _dtype_of(value).kind not in "biuf":
      raise ValueError(f"{who}: {name} must be a real (float or integer) array, "
                       f"got dtype {_dtype_of(value)}")
  for name in ("P", "A"):   # the matrix that gives the number of variables
    shape = np.shape(arrays[name]) if arrays.get(name) is not None else None
    if shape is not None and len(shape) >= 1 and shape[-1] == 0:
      raise ValueError(f"{who}: {name} has shape {shape}: at least one variable is needed")
  int32_option("max_iter", max_iter, who, low=0, optional=True)
  # the outer loop runs while k <= max_outer, k an int32: INT32_MAX would never end
  integer("max_outer", max_outer, who, low=0, high=INT32_MAX - 1, optional=True)
  # scaled tolerances: 0.1 or more would make SOLVED say nothing
  for name, value in (("tol", tol), ("kkt_tol", kkt_tol)):
    if value is not None:
      real_scalar(name, value, who, low=0.0, low_open=True, high=0.1, high_open=True)
  if damping is not None:
    real_scalar("damping", damping, who, low=0.0)


def joint_limits(who: str, limits, scene=None) -> None:
  """Concrete limits checked by :meth:`jaxsafe.JointLimits.check`, and with a
  ``scene``, :func:`limits_within_travel_range`."""
  limits.check(who)
  if scene is not None:
    limits_within_travel_range(who, scene, limits)


def limits_within_travel_range(who: str, scene, limits) -> None:
  """ValueError naming the joint where concrete position limits leave the model
  range that the scene's motion bound relies on (``Scene.joint_travel_range``:
  slide joints between a hinge and a geom). Traced limits: in the graph
  (``jaxsafe.asb.verdict``: NON_FINITE_INPUT, invalid input)."""
  if is_traced((limits.q_min, limits.q_max)):
    return
  rng = np.asarray(scene.joint_travel_range, np.float64)
  q_min, q_max = np.asarray(limits.q_min, np.float64), np.asarray(limits.q_max, np.float64)
  for k in np.flatnonzero((q_min < rng[:, 0]) | (q_max > rng[:, 1])):
    raise ValueError(
        f"{who}: joint {k} ({scene.joint_names[k]!r}): limits [{q_min[k]}, {q_max[k]}] leave "
        f"the model range [{rng[k, 0]}, {rng[k, 1]}] (jnt_range) that the scene's motion bound "
        "relies on for this slide joint (it lengthens the lever of a hinge before it); "
        "widen the joint's range in the model or narrow the limits")


def stop_arguments(who: str, dt, alpha=1.0, dtype=None, alpha_name: str = "alpha",
                   n: int | None = None):
  """``dt`` (finite, > 0) and ``alpha`` (in (0, 1]) of the closed-form stop (32).

  ``dt`` must be a real scalar, ``alpha`` a real scalar or, given ``n``, one
  value per joint, shape (n,) (not bools). Concrete values are checked here
  (also after the cast to ``dtype``); traced ones come back with NaN where
  invalid, the rule of :func:`joint_command_bounds`, so an invalid traced value
  gives NaN stops, never a shorter one. Returns ``(dt, alpha)``.
  """
  dt = control_period(who, dt, dtype)
  if n is not None and np.ndim(alpha) == 1:
    real_array(alpha_name, alpha, (n,), who, what="one per joint")
    if _dtype_of(alpha).kind == "b":
      raise ValueError(f"{_prefix(who)}{alpha_name} must be real numbers, got bools")
  else:
    scalar_type(alpha_name, alpha, who)   # traced or not
  if is_concrete(alpha):
    a = np.asarray(alpha, np.float64)
    cast = a if dtype is None else np.asarray(a, np.dtype(dtype)).astype(np.float64)
    if not np.all((0 < a) & (a <= 1) & (0 < cast) & (cast <= 1)):
      changed = f" ({cast.tolist()!r} in {np.dtype(dtype)})" if np.any(cast != a) else ""
      raise ValueError(f"{who}: {alpha_name} (the deceleration scale of (32)) must be in (0, 1], "
                       f"got {alpha!r}{changed}")
    return dt, alpha
  alpha = jnp.asarray(alpha)
  return dt, jnp.where((alpha > 0) & (alpha <= 1), alpha, jnp.nan)
