"""The generic grid driver: a toy kernel against a brute-force loop, resume, fingerprints."""

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import pytest

from jaxsafe.sweep.grid import CheckpointMismatch, sweep_grid

X = np.linspace(-1.0, 1.0, 11)
Y = np.linspace(0.0, 2.0, 7)
Z = np.array([-0.5, 0.1, 0.3, 0.9, 1.7])


class Toy(NamedTuple):
  value: jnp.ndarray     # ()  float
  above: jnp.ndarray     # ()  bool
  pair: jnp.ndarray      # (2,) float: a field with a shape of its own
  sign: jnp.ndarray      # ()  int8


def toy_kernel(context, x, y, z):
  w = context["w"]
  return Toy(value=w * x - y * z, above=x > y - z,
             pair=jnp.stack([x + z, jnp.sin(y)]), sign=jnp.sign(x * z).astype(jnp.int8))


def brute_force(w):
  value = np.empty((X.size, Y.size, Z.size))
  above = np.empty(value.shape, bool)
  pair = np.empty(value.shape + (2,))
  sign = np.empty(value.shape, np.int8)
  for i, x in enumerate(X):
    for j, y in enumerate(Y):
      for k, z in enumerate(Z):
        value[i, j, k] = w * x - y * z
        above[i, j, k] = x > y - z
        pair[i, j, k] = (x + z, np.sin(y))
        sign[i, j, k] = np.sign(x * z)
  return value, above, pair, sign


def run(tmp_path=None, w=1.5, **kw):
  checkpoint = None if tmp_path is None else tmp_path / "toy.npz"
  return sweep_grid(toy_kernel, (X, Y, Z), context={"w": jnp.asarray(w)}, name="toy",
                    params={"w": w}, dtype=jnp.float64, checkpoint=checkpoint, **kw)


def test_toy_kernel_on_a_3d_grid_equals_a_brute_force_loop():
  for rows in (None, 3):    # one chunk, and chunks of 3 rows with a shorter last one
    res = run(rows_per_chunk=rows).values
    value, above, pair, sign = brute_force(1.5)
    np.testing.assert_allclose(res.value, value, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(res.pair, pair, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(res.above, above)
    np.testing.assert_array_equal(res.sign, sign)
    assert res.value.dtype == np.float64 and res.sign.dtype == np.int8


def test_interrupted_and_resumed_equals_uninterrupted_bitwise(tmp_path):
  whole = run(rows_per_chunk=2).values

  def stop_after_two(chunk, num_chunks):
    if chunk == 1:
      raise KeyboardInterrupt("simulated interruption")

  with pytest.raises(KeyboardInterrupt):
    run(tmp_path, rows_per_chunk=2, on_chunk=stop_after_two)
  computed = []
  result = run(tmp_path, rows_per_chunk=2, on_chunk=lambda c, n: computed.append(c))
  resumed = result.values
  assert computed == [2, 3, 4, 5]          # chunks 0 and 1 came from the checkpoint
  # the cells this call computed (its speed), not those of the checkpoint
  assert result.cells_computed == (len(X) - 4) * len(Y) * len(Z)   # rows 4..10
  for f in Toy._fields:
    np.testing.assert_array_equal(getattr(resumed, f), getattr(whole, f), err_msg=f)
  # a finished checkpoint is reused whole
  computed.clear()
  again_result = run(tmp_path, rows_per_chunk=2, on_chunk=lambda c, n: computed.append(c))
  again = again_result.values
  assert computed == [] and again_result.cells_computed == 0
  np.testing.assert_array_equal(again.value, whole.value)


def test_a_checkpoint_of_another_sweep_is_refused_by_name(tmp_path):
  run(tmp_path, rows_per_chunk=4)
  with pytest.raises(CheckpointMismatch, match=r"\bw differs"):
    run(tmp_path, w=2.0, rows_per_chunk=4)
  with pytest.raises(ValueError, match="rows_per_chunk differs"):
    run(tmp_path, rows_per_chunk=5)
  with pytest.raises(ValueError, match="axes differs"):
    sweep_grid(toy_kernel, (X, Y, Z[:-1]), context={"w": jnp.asarray(1.5)}, name="toy",
               params={"w": 1.5}, dtype=jnp.float64, rows_per_chunk=4,
               checkpoint=tmp_path / "toy.npz")
  # resume=False starts over and overwrites; the new file then resumes
  res = run(tmp_path, w=2.0, rows_per_chunk=4, resume=False).values
  np.testing.assert_allclose(res.value, brute_force(2.0)[0], rtol=1e-15, atol=1e-15)
  computed = []
  run(tmp_path, w=2.0, rows_per_chunk=4, on_chunk=lambda c, n: computed.append(c))
  assert computed == []


def test_bad_kernels_and_params_are_named():
  with pytest.raises(ValueError, match="NamedTuple"):
    sweep_grid(lambda c, x: x * 2, (X,))
  with pytest.raises(ValueError, match="driver's keys"):
    sweep_grid(toy_kernel, (X, Y, Z), context={"w": 1.0}, params={"axes": 1})
  with pytest.raises(ValueError, match="1-D"):
    sweep_grid(toy_kernel, (X, Y, np.zeros((2, 2))), context={"w": 1.0})


def test_a_batched_kernel_gets_the_chunk_cells_flat_and_gives_the_same_grid():
  import jax
  seen = []

  def batched(context, x, y, z):
    seen.append(x.shape)
    return jax.vmap(toy_kernel, (None, 0, 0, 0))(context, x, y, z)

  per_cell = run(rows_per_chunk=4).values
  res = sweep_grid(batched, (X, Y, Z), context={"w": jnp.asarray(1.5)}, name="toy-batched",
                   dtype=jnp.float64, rows_per_chunk=4, batched=True).values
  assert (4 * Y.size * Z.size,) in seen and (3 * Y.size * Z.size,) in seen   # 11 = 4 + 4 + 3
  for f in Toy._fields:
    np.testing.assert_array_equal(getattr(res, f), getattr(per_cell, f), err_msg=f)
