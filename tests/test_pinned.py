"""Bitwise regression against results pinned before the pipeline reshaping.

``tests/data/pinned.npz`` was written by ``tests/data/make_pinned.py`` on the
code before the reshaping (issue 10). Each group below recomputes its arrays
through the public API with that same script and requires them to be equal bit
for bit: verdicts, distances, QP solutions, control-law commands and sweep
labels. A deliberate change of results regenerates the file and says why.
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


def _compare(pinned, fresh, prefix=""):
  assert fresh, "no arrays were recomputed"
  for key, value in fresh.items():
    if not key.startswith(prefix):
      continue
    assert key in pinned, f"{key} is not pinned"
    old = pinned[key]
    assert old.shape == value.shape and old.dtype == value.dtype, (key, old.shape, value.shape)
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
