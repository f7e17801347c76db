"""Bitwise regression against results pinned before the pipeline reshaping.

``tests/data/pinned.npz`` was written by ``tests/data/make_pinned.py`` on the
code before the reshaping (issue 10). Each group below recomputes its arrays
through the public API with that same script: integer and boolean arrays
(verdicts, reasons, statuses, sweep labels) must be equal, floating-point ones
(distances, QP solutions, control-law commands, margins) equal up to a few units
in the last place -- the rounding that XLA's code generation may change with
its optimization level or the CPU's vector width, never a change of method.
Witness points, normals and the F_O rows built on them get 1e-6 (m, or unit
vectors): where the closest features are not unique (a capsule parallel to a
cylinder's side) the iterative convex solver's witnesses slide along them with
the rounding (4e-8 seen between two CPUs) while the distance stays within an
ulp. A deliberate change of results regenerates the file and says why.
"""

import importlib.util
import os

import numpy as np
import pytest

_HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location("make_pinned", os.path.join(_HERE, "data", "make_pinned.py"))
make_pinned = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_pinned)


@pytest.fixture(scope="module")
def pinned():
  with np.load(os.path.join(_HERE, "data", "pinned.npz")) as data:
    return {k: data[k] for k in data.files}


# keys whose values are witness points or built on them (tolerance: module docstring)
WITNESS_KEYS = ("/point_a", "/point_b", "/normal", "/obstacle_rows/J")
WITNESS_TOLERANCE = 1e-6


def _compare(pinned, fresh, prefix=""):
  assert fresh, "no arrays were recomputed"
  for key, value in fresh.items():
    if not key.startswith(prefix):
      continue
    assert key in pinned, f"{key} is not pinned"
    old = pinned[key]
    assert old.shape == value.shape and old.dtype == value.dtype, (key, old.shape, value.shape)
    if np.issubdtype(old.dtype, np.inexact):
      # a few ulps of the array's scale (1-ulp differences of fused or reassociated sums seen)
      tol = 16 * np.finfo(old.dtype).eps
      finite = np.isfinite(old)
      scale = float(np.max(np.abs(old[finite]), initial=1.0))
      np.testing.assert_array_equal(np.isfinite(value), finite, err_msg=key)
      np.testing.assert_array_equal(value[~finite], old[~finite], err_msg=key)
      atol = WITNESS_TOLERANCE if key.endswith(WITNESS_KEYS) else tol * scale
      np.testing.assert_allclose(value[finite], old[finite], rtol=tol, atol=atol, err_msg=key)
    else:
      np.testing.assert_array_equal(value, old, err_msg=key)


def test_joint_constraints_and_sweeps_pinned(pinned):
  out = {}
  make_pinned.joint_entries(out)
  _compare(pinned, out)


@pytest.mark.slow
def test_qp_and_control_law_pinned(pinned):
  out = {}
  make_pinned.qp_entries(out)
  _compare(pinned, out)


@pytest.mark.slow
def test_scenes_and_asb_pinned(pinned):
  out = {}
  make_pinned.scene_entries(out)
  _compare(pinned, out)
