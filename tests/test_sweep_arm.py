"""Arm-wide IVS maps: the closed form without obstacles, obstacles, resume, checkpoints,
devices, the command line, and every certified cell against a dense MuJoCo C rollout."""

import argparse
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsafe.asb import Reason

from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene, load_bundled_scene, models_dir
from jaxsafe.sweep import CheckpointMismatch, Region, ivs_boundaries, sweep_joint
from jaxsafe.sweep import arm as arm_module
from jaxsafe.sweep.arm import rows_for_process, slice_axes, sweep_arm, sweep_arm_output_bytes
from jaxsafe.sweep.arm.boundaries import region_contours
from jaxsafe.sweep.arm.labels import (ARM_LABEL_NAMES, CERTIFIED_LABELS, VIOLATING_LABELS,
                                      ArmRegion, with_asb2_verdict)
from jaxsafe.sweep.arm.slices import (affine_slice, direction_speed_slice, joint_pair_slice,
                                     joint_phase_slice)

DT = 0.002
GRID = (12, 12)
ROWS = 4          # three chunks of 48 cells: every map here compiles one chunk shape
ALPHA = 0.5       # ASB2's acceleration scale: every empty-scene map here checks both stops
ROOT = pathlib.Path(__file__).resolve().parent.parent


def _empty_setup():
  # no self pairs: the azimuth of the upright arm moves no geom, and the compile is shorter
  scene = load_bundled_scene("empty", self_collision=False)
  sl = joint_phase_slice(np.zeros(scene.n), 0, names=scene.joint_names)
  return scene, sl, slice_axes(sl, scene.limits, GRID)


@pytest.fixture(scope="module")
def empty_map():
  """The azimuth's (q, qdot) plane without obstacles, ASB1 and ASB2 (one compile for the
  module: every other empty-scene map here reuses this scene object and kernel)."""
  scene, sl, axes = _empty_setup()
  return scene, sl, axes, sweep_arm(scene, sl, axes, dt=DT, alpha=ALPHA, devices=1,
                                    rows_per_chunk=ROWS)


def _one_joint(limits, i=0, scale=1.0):
  """Joint i alone, its position limits the controller's (shrunk by e_j), its
  accelerations scaled by ``scale`` (ASB2's alpha)."""
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  return JointLimits.create(lo[i], hi[i], float(limits.v_max[i]), scale * float(limits.a_max[i]),
                            v_min=float(limits.v_min[i]), a_min=scale * float(limits.a_min[i]))


def _closed_form_labels(limits, axes, i=0, scale=1.0):
  return sweep_joint(_one_joint(limits, i, scale), DT, axes[0], axes[1]).label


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


# which labels say "this stop is certified", per stop
ASB1_VIABLE = (ArmRegion.CERTIFIED, ArmRegion.ASB1_ONLY)
ASB2_VIABLE = (ArmRegion.CERTIFIED, ArmRegion.ASB2_ONLY)


@pytest.mark.parametrize("stop", ["asb1", "asb2"])
def test_no_obstacle_slice_equals_the_one_joint_closed_form(empty_map, stop):
  scene, _, axes, res = empty_map
  viable, scale = (ASB1_VIABLE, 1.0) if stop == "asb1" else (ASB2_VIABLE, ALPHA)
  expected = _closed_form_labels(scene.limits, axes, scale=scale)
  got = np.select([np.isin(res.label, VIOLATING_LABELS), np.isin(res.label, viable)],
                  [Region.VS, Region.VIABLE], Region.IVS)
  np.testing.assert_array_equal(got, expected)
  counts = res.counts()
  assert counts["certified"] > 0 and counts["stop_leaves_limits"] > 0
  assert counts["asb1_only"] > 0   # the band between the two stops' boundaries
  assert counts["violating_envelope"] > 0 and counts["violating_velocity"] > 0
  assert counts["undecided"] == 0 and counts["stop_collides"] == 0


def _reference_labels(limits, q, qdot, dt, alpha):
  """Labels of joint-limit-only e-states (B, n), from NumPy alone: the start
  checks in the ASB's order (position, then velocity), then the two stops (32)
  iterated step by step against the controller limits."""
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  inside = lambda x, a, b: np.all((x >= a) & (x <= b), axis=-1)
  stays1, stays2 = (inside(_np_stop(limits, q, qdot, dt, a), lo, hi).all(axis=0)
                    for a in (1.0, alpha))
  return np.select(
      [~inside(q, np.asarray(limits.q_min), np.asarray(limits.q_max)), ~inside(q, lo, hi),
       ~inside(qdot, np.asarray(limits.v_min), np.asarray(limits.v_max)),
       stays1 & stays2, stays1, stays2],
      [ArmRegion.VIOLATING_POSITION, ArmRegion.VIOLATING_ENVELOPE, ArmRegion.VIOLATING_VELOCITY,
       ArmRegion.CERTIFIED, ArmRegion.ASB1_ONLY, ArmRegion.ASB2_ONLY],
      ArmRegion.STOP_LEAVES_LIMITS)


def test_alpha_labels_equal_an_independent_numpy_reference(empty_map):
  scene, sl, axes, res = empty_map
  q, qdot = sl.states(*np.meshgrid(*axes, indexing="ij"))
  expected = _reference_labels(scene.limits, q.reshape(-1, scene.n), qdot.reshape(-1, scene.n),
                               DT, ALPHA).reshape(res.label.shape)
  np.testing.assert_array_equal(res.label, expected)
  # the reasons say the same: ASB2 fails exactly where the label is asb1_only
  only1 = res.label == ArmRegion.ASB1_ONLY
  assert only1.any()
  assert np.all(res.asb1_reason[only1] == Reason.SAFE)
  assert np.all(res.asb2_reason[only1] == Reason.POSITION_LIMIT)


def test_asb2_verdict_rule_names_the_only_certified_stop():
  label1 = jnp.array([ArmRegion.CERTIFIED, ArmRegion.CERTIFIED, ArmRegion.STOP_COLLIDES,
                      ArmRegion.UNDECIDED, ArmRegion.STOP_LEAVES_LIMITS,
                      ArmRegion.VIOLATING_COLLISION], jnp.int8)
  safe1 = jnp.array([True, True, False, False, False, False])
  safe2 = jnp.array([True, False, True, True, False, False])
  got = np.asarray(with_asb2_verdict(label1, safe1, safe2))
  assert got.dtype == np.int8
  np.testing.assert_array_equal(got, [ArmRegion.CERTIFIED, ArmRegion.ASB1_ONLY,
                                      ArmRegion.ASB2_ONLY, ArmRegion.ASB2_ONLY,
                                      ArmRegion.STOP_LEAVES_LIMITS,
                                      ArmRegion.VIOLATING_COLLISION])


@pytest.mark.parametrize("stop", ["asb1", "asb2"])
def test_no_obstacle_boundary_is_the_one_joint_closed_form_curve(empty_map, stop):
  """The drawn border of the certified set, row by row, crosses each grid row
  of velocity v halfway between the two cells that bracket the closed-form
  viable interval [L(v), U(v)]: U = q_max' - D(v) for v > 0, L = q_min' + D(|v|)
  for v < 0 (D the discrete stop distance, ``ivs_boundaries``), else the
  controller limits q_min', q_max'; and between rows it closes at the velocity limits."""
  scene, _, axes, res = empty_map
  viable, scale = (ASB1_VIABLE, 1.0) if stop == "asb1" else (ASB2_VIABLE, ALPHA)
  one = _one_joint(scene.limits, scale=scale)
  lo, hi = float(one.q_min[0]), float(one.q_max[0])
  x, v = axes
  b = ivs_boundaries(one, DT, v)
  lower = np.where(v < 0, b.discrete_lower, lo)
  upper = np.where(v > 0, b.discrete_upper, hi)
  lines = region_contours(axes, res.label, sets={stop: viable})[stop]
  points = np.concatenate(lines)
  inside = (v >= float(one.v_min[0])) & (v <= float(one.v_max[0]))
  rows = 0
  for j in np.flatnonzero(inside):
    k_lo = np.searchsorted(x, lower[j])             # first cell >= L
    k_hi = np.searchsorted(x, upper[j], "right")    # one past the last cell <= U
    if k_lo >= k_hi:
      continue                                      # no viable cell in this row
    expected = [(x[k_lo - 1] + x[k_lo]) / 2, (x[k_hi - 1] + x[k_hi]) / 2]
    on_row = np.sort(points[np.isclose(points[:, 1], v[j], rtol=0, atol=1e-9), 0])
    np.testing.assert_allclose(np.unique(on_row.round(12)), expected, rtol=0, atol=1e-12,
                               err_msg=f"row {j}, v = {v[j]:.4f} rad/s")
    rows += 1
  assert rows >= 6
  first, last = np.flatnonzero(inside)[[0, -1]]
  np.testing.assert_allclose([points[:, 1].min(), points[:, 1].max()],
                             [(v[first - 1] + v[first]) / 2, (v[last] + v[last + 1]) / 2],
                             rtol=0, atol=1e-12)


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
    sweep_arm(scene, sl, axes, dt=DT, alpha=ALPHA, devices=1, rows_per_chunk=ROWS,
              checkpoint=ckpt, on_chunk=interrupt)
  assert np.load(ckpt)["done"].tolist() == [True, True, False]
  resumed = sweep_arm(scene, sl, axes, dt=DT, alpha=ALPHA, devices=1, rows_per_chunk=ROWS,
                      checkpoint=ckpt)
  for f in ("label", "asb1_reason", "asb2_reason", "min_distance", "stop_time", "evaluations"):
    np.testing.assert_array_equal(getattr(resumed, f), getattr(full, f), err_msg=f)

  common = dict(devices=1, rows_per_chunk=ROWS, checkpoint=ckpt)
  with pytest.raises(CheckpointMismatch, match="alpha"):
    sweep_arm(scene, sl, axes, dt=DT, alpha=0.6, **common)
  common["alpha"] = ALPHA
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
    sweep_arm(Scene.from_mjcf(models / "scene_empty.xml", self_collision=False), sl, axes,
              dt=DT, **common)
  arm = (models / "arm6.xml").read_text()
  (models / "scene_empty.xml").write_text(text)
  (models / "arm6.xml").write_text(arm.replace('size="0.22 0.22 0.25"', 'size="0.3 0.3 0.25"'))
  with pytest.raises(CheckpointMismatch, match="scene.model_sha256"):
    sweep_arm(Scene.from_mjcf(models / "scene_empty.xml", self_collision=False), sl, axes,
              dt=DT, **common)


def test_bad_arguments_and_grids_beyond_memory_are_refused_before_any_compile(empty_map,
                                                                             monkeypatch):
  scene, sl, axes, full = empty_map
  # the estimate is the arrays the map returns
  fields = ("label", "asb1_reason", "asb2_reason", "min_distance", "stop_time", "evaluations")
  assert sweep_arm_output_bytes(GRID, scene.limits.dtype) == sum(
      getattr(full, f).nbytes for f in fields)

  def no_compile(*a, **k):
    raise AssertionError("compiled")
  monkeypatch.setattr(arm_module, "_arm_kernel", no_compile)
  huge = (np.linspace(-1, 1, 10**6), np.linspace(-1, 1, 10**6))
  with pytest.raises(ValueError, match=r"sweep_arm: the 1000000 x 1000000 grid needs \d+ bytes"):
    sweep_arm(scene, sl, huge)
  # the checks of asb_check, by argument name
  for kwargs, word in ((dict(clearance=-1.0), "clearance"), (dict(clearance=np.nan), "clearance"),
                       (dict(alpha=2.0), "alpha"), (dict(dt=0.0), "dt"), (dict(budget=0), "budget"),
                       (dict(exact_per_group=-1), "exact_per_group"), (dict(devices="x"), "devices"),
                       (dict(devices=True), "devices")):
    with pytest.raises(ValueError, match=f"sweep_arm: {word}"):
      sweep_arm(scene, sl, axes, **kwargs)
  with pytest.raises(ValueError, match=r"sweep_arm: axes\[0\] .* 1 not finite"):
    sweep_arm(scene, sl, (np.array([0.0, np.nan, 1.0]), axes[1]))
  # the axes helper: whole sizes >= 2 and a pad >= 0 (2.5 was cut to 2, -1 reversed the axes)
  for grid, pad, word in (((2.5, 5), 0.1, r"grid\[0\] must be an integer"),
                          ((5, 1), 0.1, r"grid\[1\] must be an integer >= 2"),
                          ((5,), 0.1, "grid needs 2 sizes"), ((5, 5), -1.0, "pad"),
                          ((5, 5), np.nan, "pad")):
    with pytest.raises(ValueError, match=f"slice_axes: {word}"):
      slice_axes(sl, scene.limits, grid, pad)


def test_cli_resumes_after_sigterm_and_refuses_another_maps_checkpoint(
    empty_map, tmp_path, monkeypatch, capsys, interrupt_after_saves):
  """`jaxsafe sweep` follows sweep-joint's policy: SIGTERM saves and prints the command
  that resumes; that same command (no --resume needed) resumes; another map's
  checkpoint is refused and kept."""
  import jaxsafe.scene
  from jaxsafe import cli
  scene, _, _, full = empty_map
  monkeypatch.setattr(jaxsafe.scene, "load_bundled_scene", lambda name, **kw: scene)
  out = tmp_path / "map"
  argv = ["sweep", "--scene", "empty", "--slice", "phase:j1_azimuth", "--grid", *map(str, GRID),
          "--rows-per-chunk", str(ROWS), "--devices", "1", "--no-progress", "--out", str(out)]
  saves = interrupt_after_saves(1, lambda: signal.raise_signal(signal.SIGTERM))
  assert cli.main(argv + ["--alpha", str(ALPHA)]) == 143
  err = capsys.readouterr().err
  assert "interrupted (SIGTERM): 1 of 3 chunks saved" in err, err
  assert f"resume with: jaxsafe {' '.join(argv)} --alpha {ALPHA}" in err
  assert cli.main(argv + ["--alpha", "0.6"]) == 2
  err = capsys.readouterr().err
  assert "alpha differs" in err and "--restart" in err
  assert (out / "sweep.partial.npz").exists()
  assert cli.main(argv + ["--alpha", str(ALPHA), "--resume"]) == 0
  assert len(saves) == 3            # the two chunks left, not the whole map again
  np.testing.assert_array_equal(np.load(out / "sweep.npz")["label"], full.label)
  assert not (out / "sweep.partial.npz").exists()


@pytest.mark.slow   # a second process compiles the sharded map
def test_four_devices_give_the_single_device_labels(empty_map, tmp_path):
  _, _, _, single = empty_map
  out = tmp_path / "labels.npz"
  code = textwrap.dedent(f"""
      import jax, numpy as np
      jax.config.update("jax_enable_x64", True)
      assert jax.device_count() == 4, jax.devices()
      from jaxsafe.sweep.arm import sweep_arm, slice_axes
      from jaxsafe.sweep.arm.slices import joint_phase_slice
      from jaxsafe.scene import load_bundled_scene
      scene = load_bundled_scene("empty", self_collision=False)
      sl = joint_phase_slice(np.zeros(scene.n), 0, names=scene.joint_names)
      res = sweep_arm(scene, sl, slice_axes(sl, scene.limits, {GRID}), dt={DT}, alpha={ALPHA},
                      devices="all", rows_per_chunk={ROWS})
      assert len(res.devices) == 4
      np.savez("{out}", label=res.label, reason=res.asb1_reason, reason2=res.asb2_reason,
               d=res.min_distance, t=res.stop_time)
  """)
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
             PYTHONPATH=str(ROOT))
  subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=ROOT, timeout=600)
  got = np.load(out)
  np.testing.assert_array_equal(got["label"], single.label)
  np.testing.assert_array_equal(got["reason"], single.asb1_reason)
  np.testing.assert_array_equal(got["reason2"], single.asb2_reason)
  np.testing.assert_array_equal(got["d"], single.min_distance)
  np.testing.assert_array_equal(got["t"], single.stop_time)


def test_rows_for_process_cover_the_axis():
  axis = np.arange(10.0)
  np.testing.assert_array_equal(np.concatenate([rows_for_process(axis, k, 3) for k in range(3)]),
                                axis)


def test_cli_writes_npz_summary_figure_and_skips_a_render_without_gl(empty_map, tmp_path,
                                                                     monkeypatch, capsys):
  import jaxsafe.scene
  from jaxsafe.cli import sweep as sweep_cli
  scene = empty_map[0]
  # the fixture's scene object: the CLI's map reuses the fixture's compiled kernel
  monkeypatch.setattr(jaxsafe.scene, "load_bundled_scene", lambda name, **kw: scene)

  # no OpenGL backend: the renderer's child process cannot start one (this process has
  # imported mujoco already, only the child reads MUJOCO_GL)
  monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
  parser = argparse.ArgumentParser()
  sweep_cli.add_parser(parser.add_subparsers())
  out = tmp_path / "cli"
  args = parser.parse_args(["sweep", "--scene", "empty", "--slice", "phase:j1_azimuth",
                            "--grid", *map(str, GRID), "--alpha", str(ALPHA),
                            "--rows-per-chunk", str(ROWS), "--devices", "1", "--no-progress",
                            "--render-cell", "6", "5", "--out", str(out)])
  assert args.func(args) == 0
  data = np.load(out / "sweep.npz")
  np.testing.assert_array_equal(data["label"], empty_map[3].label)
  np.testing.assert_array_equal(data["asb2_reason"], empty_map[3].asb2_reason)
  assert any(k.startswith("boundary_certified_") for k in data.files)
  summary = json.loads((out / "summary.json").read_text())
  assert sum(summary["counts"].values()) == GRID[0] * GRID[1]
  assert summary["counts"]["asb1_only"] > 0
  assert summary["devices"] and "inner approximation" in summary["note"]
  assert (out / "sweep.png").stat().st_size > 10_000
  assert not (out / "sweep.partial.npz").exists()
  # no OpenGL: one line says why, the rest is written, no image
  lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("render")]
  assert len(lines) == 1 and lines[0].startswith("render skipped: offscreen rendering "
                                                 "unavailable (MUJOCO_GL=no-such-backend: "), lines
  render = summary["render"]
  assert render["cell"] == [6, 5] and render["file"] is None
  assert "no-such-backend" in render["skipped"] and "\n" not in render["skipped"]
  assert render["label"] == ARM_LABEL_NAMES[empty_map[3].label[6, 5]]
  np.testing.assert_allclose(render["q"][0], empty_map[2][0][6])
  assert not list(out.glob("arm_cell_*.png"))
  with pytest.raises(ValueError, match="outside the grid"):
    bad = parser.parse_args(["sweep", "--scene", "empty", "--slice", "phase:0", "--grid", "4", "4",
                             "--render-cell", "4", "0", "--out", str(tmp_path / "bad")])
    bad.func(bad)
  for extra, words in ((["--clearance", "-1"], "--clearance must be a finite number >= 0"),
                       (["--rows-per-chunk", "0"], "--rows-per-chunk must be an integer >= 1"),
                       (["--devices", "abc"], "--devices must be 'all' or a number >= 1")):
    with pytest.raises(ValueError, match=words):   # the CLI's one-line errors (InputError)
      bad = parser.parse_args(["sweep", "--scene", "empty", "--slice", "phase:0", "--grid", "4",
                               "4", "--out", str(tmp_path / "bad"), *extra])
      bad.func(bad)


@pytest.mark.slow   # a child process starts OpenGL (seconds)
def test_render_writes_a_png_or_says_why_not(tmp_path):
  """On this machine as it is: with OpenGL an image, without one a one-line reason."""
  from jaxsafe.plotting.arm import render_arm_state
  path = tmp_path / "arm.png"
  why = render_arm_state(load_bundled_scene("empty"), np.zeros(6), path, title="q = 0",
                         width=160, height=120)
  if why is None:
    assert path.stat().st_size > 1000
  else:
    assert isinstance(why, str) and "\n" not in why and not path.exists()


# ----------------------------------------------------------- with obstacles
def _np_stop(limits, q, qdot, dt, alpha=1.0, max_steps=100000):
  """Independent stop (32): iterate the commands (as tests/test_asb.py); ``alpha``
  scales the accelerations (ASB2). q, qdot (..., n) -> positions (T, ..., n)."""
  a_min, a_max = alpha * np.asarray(limits.a_min), alpha * np.asarray(limits.a_max)
  qs, v = [np.array(q, float)], np.array(qdot, float)
  for _ in range(max_steps):
    if not np.any(v != 0):
      break
    v = np.where(v >= -a_min * dt, v + a_min * dt, np.where(v <= -a_max * dt, v + a_max * dt, 0.0))
    qs.append(qs[-1] + dt * v)
  return np.array(qs)


def _dense_mujoco_violation(scene, limits, q, qdot, dt, clearance, substeps=8):
  """First violation of the stop at dense samples (``substeps`` per period,
  q linear in between), MuJoCo C kinematics and distances; None if none.
  Environment pairs are judged by ``clearance`` (e_c), self pairs by the
  scene's ``self_clearance``, as the ASB does."""
  m = scene.mj_model
  m.opt.ccd_tolerance = 1e-12
  m.opt.ccd_iterations = 1000
  d = mujoco.MjData(m)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  ga, gb = scene.pairs[:, 0], scene.pairs[:, 1]
  pair_clearance = np.where(scene.pair_is_self, scene.self_clearance, clearance)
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
    for p in np.flatnonzero(plane | (far <= pair_clearance + 0.05)):   # others are certainly far
      if mujoco.mj_geomDistance(m, d, ga[p], gb[p], 10.0, None) < pair_clearance[p]:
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
  # the reference does see collisions: it finds one on stops the map says collide
  hits = np.argwhere(res.label == ArmRegion.STOP_COLLIDES)
  for i, j in hits[rng.choice(len(hits), size=min(3, len(hits)), replace=False)]:
    q, qdot = sl.states(axes[0][i], axes[1][j])
    bad = _dense_mujoco_violation(scene, scene.limits, q, qdot, DT, clearance)
    assert bad is not None and bad.startswith("collision"), (i, j, bad)


# A planar 3-link arm (link 3 folds back over link 1) beside a post, e_c = 0.05 m,
# self clearance 0.02 m: cells violating now by each kind of pair.
def _post_arm_xml():
  """test_self_collision's planar arm (link 3 clear of link 1) with a post and the clearances."""
  import importlib.util
  spec = importlib.util.spec_from_file_location(
      "self_collision_tests", ROOT / "tests" / "test_self_collision.py")
  arms = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(arms)
  extra = """<custom>
    <numeric name="jaxsafe/clearance" data="0.05"/>
    <numeric name="jaxsafe/self_clearance" data="0.02"/>
  </custom>
  <worldbody>
    <body name="post" pos="0.25 -0.2 0"><geom name="post" type="sphere" size="0.05"/></body>
  </worldbody>"""
  return arms._planar_arm(arms.CLEAR_END, extra=extra)


def _mj_label_now(scene, q):
  """The 'violating now' label from MuJoCo C distances alone: a penetration
  names its pair's kind; else the pair past its own clearance (smallest margin)."""
  m, d = scene.mj_model, mujoco.MjData(scene.mj_model)
  d.qpos[scene.qpos_adr] = q
  mujoco.mj_kinematics(m, d)
  dist = np.array([mujoco.mj_geomDistance(m, d, a, b, 10.0, None) for a, b in scene.pairs])
  c = np.where(scene.pair_is_self, scene.self_clearance, scene.clearance)
  if dist.min() < 0:
    p = int(np.argmin(dist))
    return ArmRegion.VIOLATING_SELF_COLLISION if scene.pair_is_self[p] else ArmRegion.VIOLATING_COLLISION
  p = int(np.argmin(dist - c))
  if dist[p] >= c[p]:
    return None
  return ArmRegion.VIOLATING_SELF_COLLISION if scene.pair_is_self[p] else ArmRegion.VIOLATING_ENVELOPE


def test_violating_now_is_split_by_the_pair_that_violates():
  from jaxsafe.sweep.arm import classify_arm_states
  scene = Scene.from_mjcf(_post_arm_xml())
  limits = JointLimits.create([-3.0] * 3, 3.0, 1.0, 0.5, names=scene.joint_names)
  rng = np.random.default_rng(7)
  q = np.concatenate([rng.uniform([-0.7, -0.3, -0.4], [0.0, 0.3, 0.4], size=(60, 3)),
                      [[0.0, 0.0, -0.02],    # link 3 1.3 cm from link 1: inside the self clearance
                       [-0.5, 0.0, 0.3],     # link 1 into the post
                       [-0.3, 0.0, 0.3],     # link 1 inside e_c of the post
                       [0.0, 0.0, -0.2]]])   # link 3 into link 1
  cell = classify_arm_states(scene, limits, jnp.asarray(q), jnp.zeros_like(jnp.asarray(q)), DT)
  expected = [_mj_label_now(scene, qi) for qi in q]
  label = np.asarray(cell.label)
  for i, e in enumerate(expected):
    if e is None:
      assert label[i] not in VIOLATING_LABELS, (i, q[i], ARM_LABEL_NAMES[label[i]])
    else:
      assert label[i] == e, (i, q[i], ARM_LABEL_NAMES[label[i]], ARM_LABEL_NAMES[e])
  assert list(label[-4:]) == [ArmRegion.VIOLATING_SELF_COLLISION, ArmRegion.VIOLATING_COLLISION,
                              ArmRegion.VIOLATING_ENVELOPE, ArmRegion.VIOLATING_SELF_COLLISION]
