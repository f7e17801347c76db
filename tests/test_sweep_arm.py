"""Arm-wide IVS maps: the closed form without obstacles, obstacles, resume, checkpoints,
devices, the command line, and every certified cell against a dense MuJoCo C rollout."""

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene, load_bundled_scene, models_dir
from jaxsafe.sweep import CheckpointMismatch, Region, sweep_joint
from jaxsafe.sweep.arm import rows_for_process, slice_axes, sweep_arm
from jaxsafe.sweep.arm_boundaries import region_contours
from jaxsafe.sweep.arm_labels import CERTIFIED_LABELS, VIOLATING_LABELS, ArmRegion
from jaxsafe.sweep.arm_slice import (affine_slice, direction_speed_slice, joint_pair_slice,
                                     joint_phase_slice)

DT = 0.002
GRID = (12, 12)
ROWS = 4          # three chunks of 48 cells: every map here compiles one chunk shape
ROOT = pathlib.Path(__file__).resolve().parent.parent


def _empty_setup():
  scene = load_bundled_scene("empty")
  sl = joint_phase_slice(np.zeros(scene.n), 0, names=scene.joint_names)
  return scene, sl, slice_axes(sl, scene.limits, GRID)


@pytest.fixture(scope="module")
def empty_map():
  scene, sl, axes = _empty_setup()
  return scene, sl, axes, sweep_arm(scene, sl, axes, dt=DT, devices=1, rows_per_chunk=ROWS)


def _closed_form_labels(limits, axes, i=0):
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  one = JointLimits.create(lo[i], hi[i], float(limits.v_max[i]), float(limits.a_max[i]),
                           v_min=float(limits.v_min[i]), a_min=float(limits.a_min[i]))
  return sweep_joint(one, DT, axes[0], axes[1]).label


def test_slices_are_affine_maps():
  sl = joint_phase_slice(np.arange(6.0), 2, qdot=np.ones(6))
  q, qdot = sl.states(0.3, -0.5)
  np.testing.assert_allclose(q, [0, 1, 0.3, 3, 4, 5])
  np.testing.assert_allclose(qdot, [1, 1, -0.5, 1, 1, 1])
  q, qdot = joint_pair_slice(np.zeros(3), 0, 2, qdot=[0.1, 0.2, 0.3]).states(0.5, -0.5)
  np.testing.assert_allclose(q, [0.5, 0, -0.5])
  np.testing.assert_allclose(qdot, [0.1, 0.2, 0.3])
  q, qdot = direction_speed_slice(np.zeros(2), 1, [3.0, 4.0]).states(0.2, 2.0)
  np.testing.assert_allclose(qdot, [1.2, 1.6])
  # N-D: three directions
  sl3 = affine_slice(np.zeros(2), np.zeros(2), np.eye(4)[:3])
  assert sl3.ndim == 3
  with pytest.raises(ValueError, match="shape"):
    affine_slice(np.zeros(2), np.zeros(2), np.eye(3))
  with pytest.raises(ValueError, match="zero"):
    affine_slice(np.zeros(1), np.zeros(1), [[0.0, 0.0]])


def test_no_obstacle_slice_equals_the_one_joint_closed_form(empty_map):
  scene, _, axes, res = empty_map
  expected = _closed_form_labels(scene.limits, axes)
  got = np.select([np.isin(res.label, VIOLATING_LABELS), res.label == ArmRegion.STOP_LEAVES_LIMITS,
                   res.label == ArmRegion.CERTIFIED], [Region.VS, Region.IVS, Region.VIABLE], -1)
  np.testing.assert_array_equal(got, expected)
  counts = res.counts()
  assert counts["certified"] > 0 and counts["stop_leaves_limits"] > 0
  assert counts["violating_envelope"] > 0 and counts["violating_velocity"] > 0
  assert counts["undecided"] == 0 and counts["stop_collides"] == 0


def test_boundaries_are_arrays_between_certified_and_not(empty_map):
  _, _, axes, res = empty_map
  lines = region_contours(axes, res.label)
  assert lines["certified"] and lines["violating_now"]
  for line in lines["certified"]:
    assert line.ndim == 2 and line.shape[1] == 2
  # each border point lies between a certified cell centre and a non-certified one
  cert = np.isin(res.label, CERTIFIED_LABELS)
  dx = axes[0][1] - axes[0][0]
  for x, y in np.concatenate(lines["certified"]):
    i = np.clip(np.searchsorted(axes[0], x) - 1, 0, len(axes[0]) - 2)
    j = np.clip(np.searchsorted(axes[1], y) - 1, 0, len(axes[1]) - 2)
    block = cert[i:i + 2, j:j + 2]
    assert block.any() and not block.all(), (x, y, dx)


def test_resume_gives_the_uninterrupted_result_and_changes_are_refused(empty_map, tmp_path):
  scene, sl, axes, full = empty_map
  ckpt = tmp_path / "map.npz"

  class Stop(Exception):
    pass

  def interrupt(chunk, _):
    if chunk == 1:
      raise Stop
  with pytest.raises(Stop):
    sweep_arm(scene, sl, axes, dt=DT, devices=1, rows_per_chunk=ROWS, checkpoint=ckpt,
              on_chunk=interrupt)
  assert np.load(ckpt)["done"].tolist() == [True, True, False]
  resumed = sweep_arm(scene, sl, axes, dt=DT, devices=1, rows_per_chunk=ROWS, checkpoint=ckpt)
  for f in ("label", "asb1_reason", "min_distance", "stop_time", "evaluations"):
    np.testing.assert_array_equal(getattr(resumed, f), getattr(full, f), err_msg=f)

  common = dict(devices=1, rows_per_chunk=ROWS, checkpoint=ckpt)
  with pytest.raises(CheckpointMismatch, match="limits.v_max"):
    sweep_arm(scene, sl, axes, dt=DT, limits=scene.limits.replace(v_max=scene.limits.v_max * 0.9),
              **common)
  with pytest.raises(CheckpointMismatch, match="dt"):
    sweep_arm(scene, sl, axes, dt=0.004, **common)
  with pytest.raises(CheckpointMismatch, match="clearance"):
    sweep_arm(scene, sl, axes, dt=DT, clearance=0.2, **common)
  with pytest.raises(CheckpointMismatch, match="slice.base"):
    sweep_arm(scene, joint_phase_slice(np.full(scene.n, 0.1), 0), axes, dt=DT, **common)
  with pytest.raises(CheckpointMismatch, match="axes"):
    sweep_arm(scene, sl, (axes[0], axes[1] * 0.5), dt=DT, **common)
  # the same scene file with one extra comment, and a moved pedestal
  models = tmp_path / "models"
  shutil.copytree(models_dir(), models)
  text = (models / "scene_empty.xml").read_text()
  (models / "scene_empty.xml").write_text(text + "\n<!-- edited -->\n")
  with pytest.raises(CheckpointMismatch, match="scene.file_sha256"):
    sweep_arm(Scene.from_mjcf(models / "scene_empty.xml"), sl, axes, dt=DT, **common)
  arm = (models / "arm6.xml").read_text()
  (models / "scene_empty.xml").write_text(text)
  (models / "arm6.xml").write_text(arm.replace('size="0.22 0.22 0.25"', 'size="0.3 0.3 0.25"'))
  with pytest.raises(CheckpointMismatch, match="scene.model_sha256"):
    sweep_arm(Scene.from_mjcf(models / "scene_empty.xml"), sl, axes, dt=DT, **common)


@pytest.mark.slow   # a second process compiles the sharded map
def test_four_devices_give_the_single_device_labels(empty_map, tmp_path):
  _, _, _, single = empty_map
  out = tmp_path / "labels.npz"
  code = textwrap.dedent(f"""
      import jax, numpy as np
      jax.config.update("jax_enable_x64", True)
      assert jax.device_count() == 4, jax.devices()
      from jaxsafe.sweep.arm import sweep_arm, slice_axes
      from jaxsafe.sweep.arm_slice import joint_phase_slice
      from jaxsafe.scene import load_bundled_scene
      scene = load_bundled_scene("empty")
      sl = joint_phase_slice(np.zeros(scene.n), 0, names=scene.joint_names)
      res = sweep_arm(scene, sl, slice_axes(sl, scene.limits, {GRID}), dt={DT},
                      devices="all", rows_per_chunk={ROWS})
      assert len(res.devices) == 4
      np.savez("{out}", label=res.label, reason=res.asb1_reason, d=res.min_distance)
  """)
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
             PYTHONPATH=str(ROOT))
  subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=ROOT, timeout=600)
  got = np.load(out)
  np.testing.assert_array_equal(got["label"], single.label)
  np.testing.assert_array_equal(got["reason"], single.asb1_reason)
  np.testing.assert_array_equal(got["d"], single.min_distance)


def test_rows_for_process_cover_the_axis():
  axis = np.arange(10.0)
  np.testing.assert_array_equal(np.concatenate([rows_for_process(axis, k, 3) for k in range(3)]),
                                axis)


def test_cli_writes_npz_summary_and_figure(empty_map, tmp_path):
  from jaxsafe.cli import sweep as sweep_cli
  parser = argparse.ArgumentParser()
  sweep_cli.add_parser(parser.add_subparsers())
  out = tmp_path / "cli"
  args = parser.parse_args(["sweep", "--scene", "empty", "--slice", "phase:j1_azimuth",
                            "--grid", *map(str, GRID), "--rows-per-chunk", str(ROWS),
                            "--devices", "1", "--no-progress", "--out", str(out)])
  assert args.func(args) == 0
  data = np.load(out / "sweep.npz")
  np.testing.assert_array_equal(data["label"], empty_map[3].label)
  assert any(k.startswith("boundary_certified_") for k in data.files)
  summary = json.loads((out / "summary.json").read_text())
  assert sum(summary["counts"].values()) == GRID[0] * GRID[1]
  assert summary["devices"] and "inner approximation" in summary["note"]
  assert (out / "sweep.png").stat().st_size > 10_000
  assert not (out / "sweep.partial.npz").exists()


# ----------------------------------------------------------- with obstacles
def _np_stop(limits, q, qdot, dt, max_steps=100000):
  """Independent stop (32): iterate the commands (as tests/test_asb.py)."""
  a_min, a_max = np.asarray(limits.a_min), np.asarray(limits.a_max)
  qs, v = [np.array(q, float)], np.array(qdot, float)
  for _ in range(max_steps):
    if not np.any(v != 0):
      break
    v = np.where(v >= -a_min * dt, v + a_min * dt, np.where(v <= -a_max * dt, v + a_max * dt, 0.0))
    qs.append(qs[-1] + dt * v)
  return np.array(qs)


def _dense_mujoco_violation(scene, limits, q, qdot, dt, clearance, substeps=8):
  """First violation of the stop at dense samples (``substeps`` per period,
  q linear in between), MuJoCo C kinematics and distances; None if none."""
  m = scene.mj_model
  m.opt.ccd_tolerance = 1e-12
  m.opt.ccd_iterations = 1000
  d = mujoco.MjData(m)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  ga, gb = scene.pairs[:, 0], scene.pairs[:, 1]
  traj = _np_stop(limits, q, qdot, dt)
  s = np.linspace(0, 1, substeps, endpoint=False)
  between = traj[:-1, None, :] + s[None, :, None] * (traj[1:] - traj[:-1])[:, None, :]
  dense = np.concatenate([between.reshape(-1, scene.n), traj[-1:]], 0)
  for qk in dense:
    if np.any(qk < lo) or np.any(qk > hi):
      return "position"
    d.qpos[scene.qpos_adr] = qk
    mujoco.mj_kinematics(m, d)
    far = np.linalg.norm(d.geom_xpos[ga] - d.geom_xpos[gb], axis=1) - m.geom_rbound[ga] - m.geom_rbound[gb]
    plane = m.geom_type[gb] == mujoco.mjtGeom.mjGEOM_PLANE
    for p in np.flatnonzero(plane | (far <= clearance + 0.05)):   # others are certainly far
      if mujoco.mj_geomDistance(m, d, ga[p], gb[p], 10.0, None) < clearance:
        return f"collision {scene.pair_names(p)}"
  return None


@pytest.fixture(scope="module")
def cutterhead_map():
  scene = load_bundled_scene("cutterhead")
  q = np.zeros(scene.n)
  sl = joint_phase_slice(q, 1, names=scene.joint_names)        # the shoulder tilts to +x
  axes = slice_axes(sl, scene.limits, GRID)
  return scene, sl, axes, sweep_arm(scene, sl, axes, dt=DT, devices=1, rows_per_chunk=ROWS)


@pytest.mark.slow   # the cutter-head scene (182 pairs) compiles for minutes on 2 cores
def test_moving_fast_toward_an_obstacle_is_not_certified_away_is(cutterhead_map):
  scene, _, axes, res = cutterhead_map
  label = res.label
  assert np.any(label == ArmRegion.STOP_COLLIDES)
  # the fastest speeds inside the velocity limits; qdot > 0 tilts the arm toward the cutter head
  v = axes[1]
  toward = np.flatnonzero(v <= float(scene.limits.v_max[1]))[-1]
  away = np.flatnonzero(v >= float(scene.limits.v_min[1]))[0]
  checked = 0
  for i in range(len(axes[0])):
    if label[i, toward] == ArmRegion.STOP_COLLIDES:
      assert label[i, away] in CERTIFIED_LABELS, (i, label[i])
      checked += 1
  assert checked >= 1, label


@pytest.mark.slow
def test_every_sampled_certified_cell_is_safe_in_a_dense_mujoco_rollout(cutterhead_map):
  scene, sl, axes, res = cutterhead_map
  cert = np.argwhere(np.isin(res.label, CERTIFIED_LABELS))
  rng = np.random.default_rng(0)
  pick = cert[rng.choice(len(cert), size=min(8, len(cert)), replace=False)]
  clearance = scene.clearance
  for i, j in pick:
    q, qdot = sl.states(axes[0][i], axes[1][j])
    bad = _dense_mujoco_violation(scene, scene.limits, q, qdot, DT, clearance)
    assert bad is None, f"cell {(i, j)} certified but {bad}"
