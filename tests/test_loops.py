"""jaxsafe._loops: fixed-trip loops unrolled on accelerators give the rolled results.

The GPU path unrolls the kernels' fixed-trip loops (bisections, GJK, ascent,
golden sections, pivots); here, on the CPU, the same programs are traced with
the unroll forced and compared with the rolled ones (the CPU default) and with
a plain Python loop.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxsafe import _loops, asb
from jaxsafe.distance import geometry
from jaxsafe._loops import fixed_loop, forced_unroll, loop_unroll
from jaxsafe.scene import load_bundled_scene

G = mujoco.mjtGeom


@pytest.mark.parametrize("trips", [0, 1, 5, 7, 16])
@pytest.mark.parametrize("unroll", [1, 3, 4])
def test_fixed_loop_equals_python_loop(trips, unroll):
  body = lambda i, c: (c[0] * 1.5 + jnp.sin(c[1]) + i, c[1] - 0.25 * i)
  expected = (jnp.float64(0.3), jnp.float64(-1.0))
  for i in range(trips):
    expected = body(i, expected)
  with forced_unroll(unroll):
    got = jax.jit(lambda c: fixed_loop(trips, body, c))((jnp.float64(0.3), jnp.float64(-1.0)))
  np.testing.assert_allclose(np.asarray(got), np.asarray(expected), rtol=1e-15)


def test_unrolled_program_has_fewer_loop_trips():
  body = lambda i, x: jnp.sin(x) + i
  with forced_unroll(4):
    text = jax.jit(lambda x: fixed_loop(16, body, x)).lower(jnp.ones(3)).as_text()
  with forced_unroll(16):
    straight = jax.jit(lambda x: fixed_loop(16, body, x)).lower(jnp.ones(3)).as_text()
  assert "stablehlo.while" in text and "stablehlo.while" not in straight


def test_policy_from_environment(monkeypatch):
  monkeypatch.delenv(_loops._ENV, raising=False)
  assert loop_unroll() == (1 if jax.default_backend() == "cpu" else _loops.ACCELERATOR_UNROLL)
  monkeypatch.setenv(_loops._ENV, "3")
  assert loop_unroll() == 3
  monkeypatch.setenv(_loops._ENV, "auto")
  assert loop_unroll() >= 1
  for bad in ("0", "-2", "fast"):
    monkeypatch.setenv(_loops._ENV, bad)
    with pytest.raises(ValueError, match="JAXSAFE_LOOP_UNROLL"):
      loop_unroll()
  with pytest.raises(ValueError, match="forced_unroll"):
    with forced_unroll(0):
      pass


def _random_poses(count, seed):
  rng = np.random.default_rng(seed)
  pos = rng.uniform(-0.4, 0.4, (count, 3))
  mats = Rotation.random(count, random_state=seed).as_matrix()
  return jnp.asarray(pos), jnp.asarray(mats)


# a convex-kernel pair (GJK, ascent, golden sections), a bisection pair (capsule-box
# clearance) and a closed form for contrast
# (the convex kernel's compile is long: those two in the slow set)
PAIRS = [pytest.param((G.mjGEOM_ELLIPSOID, [0.1, 0.2, 0.15], G.mjGEOM_BOX, [0.2, 0.1, 0.3]),
                      marks=pytest.mark.slow),
         pytest.param((G.mjGEOM_CYLINDER, [0.1, 0.2, 0.0], G.mjGEOM_BOX, [0.2, 0.1, 0.3]),
                      marks=pytest.mark.slow),
         (G.mjGEOM_CAPSULE, [0.05, 0.3, 0.0], G.mjGEOM_BOX, [0.2, 0.1, 0.3])]


@pytest.mark.parametrize("pair", PAIRS, ids=lambda p: f"{int(p[0])}-{int(p[2])}")
def test_distance_kernels_unrolled_equal_rolled(pair):
  ta, sa, tb, sb = pair
  pa, ma = _random_poses(24, 1)
  pb, mb = jnp.zeros(3), jnp.eye(3)
  sa, sb = jnp.asarray(sa, jnp.float64), jnp.asarray(sb, jnp.float64)

  def run(unroll):
    with forced_unroll(unroll):
      fn = jax.jit(jax.vmap(lambda p, m: geometry.geom_clearance(
          int(ta), sa, p, m, int(tb), sb, pb, mb).distance))
      return np.asarray(fn(pa, ma))

  rolled, unrolled = run(1), run(3)
  assert np.all(np.isfinite(rolled))
  np.testing.assert_allclose(unrolled, rolled, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def plane_candidates():
  scene = load_bundled_scene("plane")
  limits = scene.limits
  q, qdot = asb.random_candidates(scene, limits, 48, 3)
  return scene, limits, jnp.asarray(q), jnp.asarray(qdot)


def test_certified_check_unrolled_gives_same_verdicts(plane_candidates):
  scene, limits, q, qdot = plane_candidates

  def run(unroll):
    with forced_unroll(unroll):
      check = jax.jit(functools.partial(asb.asb_check, scene, budget=24, phases=1))
      return check(limits, q, qdot, 0.002)

  rolled, unrolled = run(1), run(2)
  np.testing.assert_array_equal(np.asarray(unrolled.reason), np.asarray(rolled.reason))
  np.testing.assert_array_equal(np.asarray(unrolled.evaluations), np.asarray(rolled.evaluations))
  np.testing.assert_allclose(np.asarray(unrolled.min_margin), np.asarray(rolled.min_margin),
                             rtol=0, atol=1e-12)
  # the batch decides something both ways (a test that cannot pass vacuously)
  assert 0 < int(np.asarray(rolled.safe).sum()) < len(q)
