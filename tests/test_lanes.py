"""Tests of jaxsafe.lanes against a plain Python loop (the reference)."""

import numpy as np
import pytest
import jax
import jax.numpy as jnp

from jaxsafe import lanes


def collatz_init(x):
  return dict(v=x, steps=jnp.asarray(0, jnp.int32), trace=jnp.asarray(0, jnp.int32))


def collatz_step(x, s):
  """One Collatz step; leaves a lane at 1 unchanged (the lanes contract)."""
  at_one = s["v"] == 1
  v = jnp.where(s["v"] % 2 == 0, s["v"] // 2, 3 * s["v"] + 1)
  return dict(v=jnp.where(at_one, s["v"], v),
              steps=s["steps"] + (~at_one).astype(jnp.int32),
              # depends on the operand and the order of the steps
              trace=jnp.where(at_one, s["trace"], (s["trace"] * 31 + v + x) % 100003))


def collatz_done(s):
  return s["v"] == 1


def python_reference(xs):
  out = []
  for x in xs:
    v, steps, trace = int(x), 0, 0
    while v != 1:
      v = v // 2 if v % 2 == 0 else 3 * v + 1
      steps += 1
      trace = (trace * 31 + v + int(x)) % 100003
    out.append((steps, trace))
  return np.array(out)


@pytest.mark.parametrize("count,slots,refill", [
    (97, 8, 0.25),    # batch not a multiple of the slots
    (64, 64, 0.25),   # one slot per lane
    (50, 200, 0.5),   # more slots than lanes (clipped)
    (40, 1, 0.25),    # one lane at a time
    (120, 16, 1.0),   # refill only when all slots are done
])
def test_compacted_matches_python_loop(count, slots, refill):
  rng = np.random.default_rng(count)
  xs = jnp.asarray(rng.integers(1, 5000, count), jnp.int32)
  ref = python_reference(np.asarray(xs))
  run = jax.jit(lambda x: lanes.compacted_while(collatz_step, collatz_done, collatz_init, x,
                                                slots=slots, refill_fraction=refill))
  got = run(xs)
  np.testing.assert_array_equal(np.asarray(got["steps"]), ref[:, 0])
  np.testing.assert_array_equal(np.asarray(got["trace"]), ref[:, 1])
  assert np.all(np.asarray(got["v"]) == 1)
  lock = jax.jit(lambda x: lanes.lockstep_while(collatz_step, collatz_done, collatz_init, x))(xs)
  for k in ("v", "steps", "trace"):
    np.testing.assert_array_equal(np.asarray(lock[k]), np.asarray(got[k]))


def test_lanes_done_at_start_and_pytree_operands():
  # x == 1 is done before any step; operands may be a pytree
  xs = jnp.asarray([1, 1, 7, 1, 27, 1, 1, 1], jnp.int32)
  ops = dict(x=xs, w=jnp.arange(8.0))
  init = lambda o: collatz_init(o["x"])
  step = lambda o, s: collatz_step(o["x"], s)
  got = lanes.compacted_while(step, collatz_done, init, ops, slots=3)
  np.testing.assert_array_equal(np.asarray(got["steps"]), python_reference(np.asarray(xs))[:, 0])


def test_compacted_under_outer_vmap():
  xs = jnp.asarray(np.random.default_rng(3).integers(1, 3000, (3, 20)), jnp.int32)
  run = jax.vmap(lambda x: lanes.compacted_while(collatz_step, collatz_done, collatz_init, x,
                                                 slots=4))
  got = jax.jit(run)(xs)
  for row, g in zip(np.asarray(xs), np.asarray(got["steps"])):
    np.testing.assert_array_equal(g, python_reference(row)[:, 0])


def test_num_active_runs_only_the_first_lanes():
  xs = jnp.asarray([27, 7, 97, 5, 3, 9], jnp.int32)
  got = jax.jit(lambda x, k: lanes.compacted_while(collatz_step, collatz_done, collatz_init, x,
                                                   slots=2, num_active=k))(xs, 4)
  ref = python_reference(np.asarray(xs))[:, 0]
  np.testing.assert_array_equal(np.asarray(got["steps"])[:4], ref[:4])
  np.testing.assert_array_equal(np.asarray(got["steps"])[4:], 0)   # never loaded


@pytest.mark.parametrize("packed", ["0", "1"])
def test_packed_and_per_leaf_lanes_agree(monkeypatch, packed):
  """Lanes moved as packed rows per dtype (the accelerator default) or leaf by leaf
  (the CPU default) give the reference's results, with mixed dtypes, a (k, 2)
  float leaf, an empty leaf and bool state leaves."""
  monkeypatch.setenv("JAXSAFE_PACKED_LANES", packed)
  assert lanes.packed_lanes() == (packed == "1")
  rng = np.random.default_rng(11)
  xs = jnp.asarray(rng.integers(1, 4000, 37), jnp.int32)
  ops = dict(x=xs, w=jnp.asarray(rng.normal(size=(37, 3, 2)), jnp.float32),
             e=jnp.zeros((37, 0), jnp.float32))

  def init(o):
    s = collatz_init(o["x"])
    return dict(s, acc=o["w"] * 0.0, odd=jnp.asarray(False))

  def step(o, s):
    c = collatz_step(o["x"], {k: s[k] for k in ("v", "steps", "trace")})
    live = s["v"] != 1
    return dict(c, acc=jnp.where(live, s["acc"] + o["w"], s["acc"]),
                odd=jnp.where(live, s["v"] % 2 == 1, s["odd"]))

  got = jax.jit(lambda o: lanes.compacted_while(step, collatz_done, init, o, slots=5))(ops)
  ref = python_reference(np.asarray(xs))
  np.testing.assert_array_equal(np.asarray(got["steps"]), ref[:, 0])
  np.testing.assert_array_equal(np.asarray(got["trace"]), ref[:, 1])
  np.testing.assert_allclose(np.asarray(got["acc"]),
                             np.asarray(ops["w"]) * ref[:, 0, None, None], rtol=1e-5)
  assert got["acc"].shape == (37, 3, 2) and got["odd"].dtype == jnp.bool_
  # every sequence's last step is 2 -> 1 (from an even value); lanes at 1 never step
  np.testing.assert_array_equal(np.asarray(got["odd"]), np.zeros(37, bool))


def test_packed_lanes_env_is_checked(monkeypatch):
  monkeypatch.setenv("JAXSAFE_PACKED_LANES", "yes")
  with pytest.raises(ValueError, match="JAXSAFE_PACKED_LANES"):
    lanes.packed_lanes()
