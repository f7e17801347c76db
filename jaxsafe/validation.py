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
  return "(" + ", ".join("B" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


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


def real_scalar(name: str, value, who: str | None = None, *, low=None, high=None,
                low_open: bool = False, high_open: bool = False) -> None:
  """Raises ValueError unless ``value`` is a real scalar, finite and in range (if concrete).

  A traced scalar is checked for shape and dtype only.
  """
  real_array(name, value, (), who)
  if not is_concrete(value):
    return
  v = float(np.asarray(value))
  lo = "" if low is None else ("(" if low_open else "[") + f"{low:g}"
  hi = "" if high is None else f"{high:g}" + (")" if high_open else "]")
  expected = (f"in {lo}, {hi}" if low is not None and high is not None
              else f"{'>' if low_open else '>='} {low:g}" if low is not None
              else f"{'<' if high_open else '<='} {high:g}" if high is not None else "")
  bad = not np.isfinite(v)
  if low is not None:
    bad |= v <= low if low_open else v < low
  if high is not None:
    bad |= v >= high if high_open else v > high
  if bad:
    raise ValueError(f"{_prefix(who)}{name} must be a finite number {expected}".rstrip()
                     + f", got {v!r}")


def integer(name: str, value, who: str | None = None, *, low: int | None = None,
            high: int | None = None, optional: bool = False) -> None:
  """Raises ValueError unless ``value`` is a Python/NumPy integer in [``low``, ``high``];
  None if optional."""
  if value is None and optional:
    return
  if isinstance(value, bool) or not isinstance(value, numbers.Integral):
    raise ValueError(f"{_prefix(who)}{name} must be an integer{' or None' if optional else ''}, "
                     f"got {value!r}")
  if low is not None and value < low:
    raise ValueError(f"{_prefix(who)}{name} must be an integer >= {low}, got {value}")
  if high is not None and value > high:
    raise ValueError(f"{_prefix(who)}{name} must be an integer <= {high}, got {value}")


def positive_scalar(name: str, value, dtype=None):
  """Raises ValueError if a concrete ``value`` is not a finite number > 0 (also
  once cast to ``dtype``, where given: 1e-50 is 0 in float32).

  Traced values cannot be checked at trace time; they pass through with
  non-positive or non-finite entries replaced by NaN, so every verdict built
  on them is "not safe".
  """
  if is_concrete(value):
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
      raise ValueError(f"{name} must be a real number, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if arr.ndim != 0:
      raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
    if not (np.isfinite(arr) and arr > 0):
      raise ValueError(f"{name} must be a finite number > 0, got {arr.item()}")
    if dtype is not None:
      cast = np.asarray(arr, np.dtype(dtype))
      if not (np.isfinite(cast) and cast > 0):
        raise ValueError(f"{name} = {arr.item()} is {cast.item()} in {np.dtype(dtype)}: "
                         "it must stay a finite number > 0")
    return value
  value = jnp.asarray(value)
  return jnp.where(jnp.isfinite(value) & (value > 0), value, jnp.nan)


def joint_vector(name: str, value, n: int, dtype, batched: bool = False):
  """Converts to an array of ``n`` joints (last axis); raises on a wrong shape or dtype."""
  kind = _dtype_of(value).kind
  if kind not in "biuf":
    raise ValueError(f"{name} must be a real (float or integer) array, got dtype {_dtype_of(value)}")
  arr = jnp.asarray(value, dtype)
  if arr.ndim == 0 or arr.shape[-1] != n or (not batched and arr.ndim != 1):
    expected = f"(B, {n})" if batched else f"({n},)"
    raise ValueError(
        f"{name} must have shape {expected} (one entry per joint), got {arr.shape}")
  return arr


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
  integer("exact_per_group", exact_per_group, who, low=0)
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
  integer("max_iter", max_iter, who, low=0, optional=True)
  integer("max_outer", max_outer, who, low=0, optional=True)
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


def stop_arguments(who: str, dt, alpha=1.0) -> None:
  """Concrete ``dt`` (finite, > 0) and ``alpha`` (in (0, 1]) of the closed-form stop (32);
  traced values pass (the ASB checks turn bad ones into NON_FINITE_INPUT)."""
  if is_concrete(dt):
    d = np.asarray(dt, np.float64)
    if not np.all(np.isfinite(d) & (d > 0)):
      raise ValueError(f"{who}: dt must be a finite number > 0, got {dt!r}")
  if is_concrete(alpha):
    a = np.asarray(alpha, np.float64)
    if not np.all(np.isfinite(a) & (a > 0) & (a <= 1)):
      raise ValueError(f"{who}: alpha (the deceleration scale of (32)) must be in (0, 1], "
                       f"got {alpha!r}")
