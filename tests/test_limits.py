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
