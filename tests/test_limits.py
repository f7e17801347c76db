"""JointLimits: validation with errors that name the joint and the field; pytree use."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsafe.limits import JointLimits


def test_defaults_mirror_max_values():
  limits = JointLimits.create([-1, -2], [1, 2], v_max=[1.5, 1.0], a_max=2.0)
  np.testing.assert_array_equal(limits.v_min, [-1.5, -1.0])
  np.testing.assert_array_equal(limits.a_min, [-2.0, -2.0])
  assert limits.n == 2
  assert limits.names == ("joint0", "joint1")


@pytest.mark.parametrize("kwargs, message", [
    (dict(q_min=[-1, 1], q_max=[1, 1], v_max=1, a_max=1), "joint 1 ('joint1'): q_min = 1.0 must be < q_max = 1.0"),
    (dict(q_min=[-1, 2], q_max=[1, 1], v_max=1, a_max=1), "joint 1 ('joint1'): q_min"),
    (dict(q_min=-1, q_max=1, v_max=[1, -1], a_max=1), "joint 1 ('joint1'): v_max = -1.0 must be > 0"),
    (dict(q_min=-1, q_max=1, v_max=1, a_max=1, a_min=0.5), "a_min = 0.5 must be < 0"),
    (dict(q_min=-1, q_max=1, v_max=1, v_min=0.0, a_max=1), "v_min = 0.0 must be < 0"),
    (dict(q_min=[-1, -1, -1], q_max=[1, 1], v_max=1, a_max=1), "mismatched lengths"),
    (dict(q_min=-1, q_max=np.inf, v_max=1, a_max=1), "q_max = inf is not finite"),
    (dict(q_min=-1, q_max=1, v_max=np.nan, a_max=1), "v_max = nan is not finite"),
    (dict(q_min=-1, q_max=1, v_max=1, a_max=1, envelope=1.0), "envelope = 1.0 leaves no room"),
    (dict(q_min=-1, q_max=1, v_max=1, a_max=1, envelope=-0.1), "envelope = -0.1 must be >= 0"),
    (dict(q_min=[[-1]], q_max=1, v_max=1, a_max=1), "1-D array"),
])
def test_invalid_limits_are_named(kwargs, message):
  with pytest.raises(ValueError, match=None) as info:
    JointLimits.create(**kwargs)
  assert message in str(info.value)


def test_names_appear_in_errors():
  with pytest.raises(ValueError, match="'elbow'"):
    JointLimits.create([-1, 1], [1, 0], 1, 1, names=["shoulder", "elbow"])


def test_is_a_pytree_under_jit_and_vmap():
  limits = JointLimits.create([-1, -2], [1, 2], 1.5, 2.0, envelope=0.1)
  doubled = jax.jit(lambda l: l.replace(q_max=2 * l.q_max))(limits)
  np.testing.assert_allclose(doubled.q_max, [2, 4])
  assert doubled.names == limits.names
  stacked = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), limits)
  widths = jax.vmap(lambda l: l.q_max - l.q_min)(stacked)
  assert widths.shape == (2, 2)
  lo, hi = limits.controller_position_limits()
  np.testing.assert_allclose(lo, [-0.9, -1.9])
  np.testing.assert_allclose(hi, [0.9, 1.9])


def test_dtype_is_respected():
  limits = JointLimits.create(-1, 1, 1, 1, dtype=jnp.float32)
  assert limits.q_min.dtype == jnp.float32
  assert limits.astype(jnp.float64).a_max.dtype == jnp.float64


# ------------------------------------------------ review 4 (inputs): F09, F10, F15
def test_replace_casts_to_the_limits_dtype_and_names_the_field():
  """F09: 1e39 stayed a float64 1e39 inside float32 limits; wrong shapes gave numpy's words."""
  L32 = JointLimits.create(-1.0, 1.0, 1.5, 2.0, dtype=jnp.float32)
  with pytest.raises(ValueError, match="JointLimits.replace: joint 0 .*v_max = inf is not finite"):
    L32.replace(v_max=np.array([1e39]))
  r = L32.replace(v_max=np.array([1.0]))
  assert r.v_max.dtype == jnp.float32
  assert L32.replace(v_max=2.0).v_max.shape == (1,)          # a scalar is broadcast
  with pytest.raises(ValueError, match=r"JointLimits.replace: v_max must have shape \(1,\)"):
    L32.replace(v_max=np.ones(2))
  with pytest.raises(ValueError, match="JointLimits.replace: names has 2 entries, expected 1"):
    L32.replace(names=("a", "b"))
  with pytest.raises(ValueError, match="JointLimits.replace: v_max must be real numbers"):
    L32.replace(v_max=np.array([True]))
  # traced replacements keep working (and keep the dtype)
  out = jax.jit(lambda a: L32.replace(a_max=L32.a_max * a).a_max)(jnp.float64(0.5))
  assert out.dtype == jnp.float32 and float(out[0]) == 1.0


@pytest.mark.parametrize("kwargs, words", [
    (dict(v_max=True), "JointLimits.create: v_max must be real numbers"),
    (dict(q_max="1"), "JointLimits.create: q_max must be real numbers"),
    (dict(a_max=1 + 2j), "JointLimits.create: a_max must be real numbers"),
    (dict(q_min=None), "JointLimits.create: q_min is required, got None"),
    (dict(envelope=None), "JointLimits.create: envelope is required"),
    (dict(names="a"), "names must be a sequence of joint names, got the single string 'a'"),
    (dict(q_min=[-1, -1], names=["a", "a"]), r"names must be distinct, \['a'\] repeat"),
    (dict(names=[3]), "names must be strings, got 3"),
    (dict(a_max=1e-40, dtype=jnp.float32), r"a_max = [0-9.e-]+ is subnormal in float32"),
])
def test_create_refuses_bools_strings_none_and_bad_names(kwargs, words):
  """F10 / F15: True was 1.0, "1" was 1.0, "ab" was two names; a subnormal a_max flushed to 0."""
  args = dict(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0)
  args.update(kwargs)
  with pytest.raises(ValueError) as e:
    JointLimits.create(**args)
  assert __import__("re").search(words, str(e.value)), str(e.value)
  JointLimits.create(np.float32(-1), jnp.asarray(1.0), np.int64(2), 2, names=("j",))  # still fine
