"""What a_max may a user declare? The torque-feasible deceleration maps (jaxsafe.sweep.torque)
and their command, against a dense MuJoCo C (mj_inverse) evaluation of every stop, float64."""

import json

import numpy as np
import pytest

from jaxsafe import cli
from jaxsafe.dynamics.limits import TorqueLimits
from jaxsafe.scene import Scene, models_dir
from jaxsafe.sweep.arm import slice_axes
from jaxsafe.sweep.arm.slices import joint_phase_slice
from jaxsafe.sweep.torque import amax_map_slice, amax_map_states
from test_torque import SLIDE_XML, dense_reference, slide_scene

DT = 0.02
OPTS = dict(dt=DT, low=0.25, high=2.0, iterations=5)


@pytest.fixture(scope="module")
def slide():
  return slide_scene()


def _c_feasible(scene, limits, tl, q, v, scale, num_steps):
  """Dense MuJoCo C torques of the stop (32) at ``scale`` times the declared
  accelerations stay inside the range (every period, 6 times a period, 3 motions)."""
  lim = limits.replace(a_max=limits.a_max * scale, a_min=limits.a_min * scale)
  lo, hi = dense_reference(scene, lim, q, v, DT, num_steps, points=4)
  return bool(np.all(hi <= np.asarray(tl.tau_max)) and np.all(lo >= np.asarray(tl.tau_min)))


@pytest.mark.slow
def test_slice_map_is_certified_against_dense_c(slide, tmp_path):
  """Every state's scale makes a stop MuJoCo C finds inside the range; the declared a_max
  is flagged wherever C finds it infeasible; the region's scale is feasible from every
  state; a state with no certified scale makes the region's None; a rerun resumes from
  the checkpoint with the same map. (The torque limits are traced: one compile.)"""
  limits = slide.limits
  sl = joint_phase_slice([0.1, 0.0], "swing", [0.3, 0.0], names=slide.joint_names)
  axes = slice_axes(sl, limits, (5, 4), pad=0.0)
  n_steps = int(np.ceil(2.0 / (0.25 * 2.0 * DT)))   # the slowest stop: swing at v_max, low
  q, v = sl.states(*np.meshgrid(*axes, indexing="ij"))
  cells = list(np.ndindex(5, 4))
  run = lambda tl, **kw: amax_map_slice(slide, sl, axes, torque_limits=tl, rows_per_chunk=3,
                                        **OPTS, **kw)
  limits_of = lambda swing: TorqueLimits.create([300.0, swing], names=slide.joint_names)

  # a swing range the declared a_max exceeds at some states
  tl = limits_of(38.0)
  cp = tmp_path / "amax.npz"
  m = run(tl, checkpoint=cp)
  c = m.cells
  assert c.scale.shape == (5, 4) and c.declared_margin.shape == (5, 4, 2)
  assert c.in_region.all() and m.states == 20
  c_declared = np.array([_c_feasible(slide, limits, tl, q[ij], v[ij], 1.0, n_steps)
                         for ij in cells]).reshape(5, 4)
  assert 2 <= (~c_declared).sum() <= 18
  assert not np.any(c.declared_feasible & ~c_declared)      # never "feasible" where C is not
  assert np.all(c.declared_joint[~c.declared_feasible] == 1)   # the swing runs short
  assert m.declared_infeasible == int((~c.declared_feasible).sum())
  assert m.declared_infeasible_fraction == m.declared_infeasible / 20
  for ij in cells:   # the safety property: a reported scale is executable
    if c.scale[ij] > 0:
      assert _c_feasible(slide, limits, tl, q[ij], v[ij], c.scale[ij], n_steps), ij
  assert np.all(c.scale[c.declared_feasible] >= 1)
  assert m.summary()["binding_joint_counts"] == {"lift": 0, "swing": m.declared_infeasible}
  # the figure: the swing's a_max in rad/s², the declared value marked and named
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  from jaxsafe.plotting.torque import plot_amax_map
  fig = plot_amax_map(slide, m)
  ax, bar = fig.axes[0], fig.axes[-1]
  assert ax.get_xlabel() == "q of swing [rad]" and ax.get_ylabel() == "q̇ of swing [rad/s]"
  assert "a_max of swing [rad/s²]" in bar.get_ylabel()
  texts = [t.get_text() for t in ax.get_legend().get_texts()]
  assert "declared a_max = 2 rad/s² (contour: the map equals it)" in texts
  plt.close(fig)
  # resumed: nothing computed again, the same map
  again = run(tl, checkpoint=cp)
  assert again.cells_computed == 0
  np.testing.assert_array_equal(again.cells.scale, c.scale)

  # a region scale, verified: every state's stop at it is executable (C)
  tl = limits_of(42.0)
  m = run(tl)
  assert m.no_feasible_scale == 0 and m.region_scale is not None
  assert 0.25 <= m.region_scale <= m.cells.scale.min()
  np.testing.assert_allclose(m.region_a_max, m.region_scale * np.asarray(limits.a_max))
  assert m.summary()["region_a_max"]["swing"] == pytest.approx(2.0 * m.region_scale)
  for ij in cells:
    assert _c_feasible(slide, limits, tl, q[ij], v[ij], m.region_scale, n_steps), ij

  # too weak to hold the arm at rest at some states: no scale there, no region scale
  weak = limits_of(30.0)
  w = run(weak)
  bad = w.cells.scale == 0
  assert bad.any() and w.no_feasible_scale == int(bad.sum())
  assert w.region_scale is None and w.region_a_max is None and w.summary()["region_scale"] is None
  for ij in zip(*np.nonzero(bad)):   # C agrees: the declared stop is not executable there
    assert not _c_feasible(slide, limits, weak, q[ij], v[ij], 1.0, n_steps)
  if w.region_scale_feasible_states is not None:
    for ij in zip(*np.nonzero(~bad)):
      assert _c_feasible(slide, limits, weak, q[ij], v[ij], w.region_scale_feasible_states,
                         n_steps)


@pytest.mark.slow
def test_states_map_and_its_figure(slide):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  from jaxsafe.plotting.torque import plot_amax_map
  limits = slide.limits
  tl = TorqueLimits.create([300.0, 38.0], names=slide.joint_names)
  rng = np.random.default_rng(4)
  q = rng.uniform(-0.4, 0.4, (6, 2))
  v = rng.uniform(-1, 1, (6, 2)) * np.asarray(limits.v_max)
  v[0, 1] = 3.0   # outside the velocity limits: not in the region
  m = amax_map_states(slide, q, v, torque_limits=tl, chunk=4, **OPTS)
  assert m.states == 5 and not m.cells.in_region[0]
  n_steps = int(np.ceil(2.0 / (0.25 * 2.0 * DT)))
  for i in range(1, 6):
    if m.cells.scale[i] > 0:
      assert _c_feasible(slide, limits, tl, q[i], v[i], m.cells.scale[i], n_steps)
  fig = plot_amax_map(slide, m)
  ax = fig.axes[0]
  assert ax.get_xlabel().startswith("largest torque-feasible a_max / declared a_max")
  texts = [t.get_text() for t in ax.get_legend().get_texts()]
  assert any("declared a_max" in t for t in texts)
  plt.close(fig)


def test_bad_input_is_refused_by_name_before_any_compile(slide):
  bare = Scene.from_mjcf(f"{models_dir()}/arm6.xml")
  sl = joint_phase_slice(np.zeros(6), 1, names=bare.joint_names)
  with pytest.raises(ValueError, match=r"no torque limit for joints \['j1_azimuth'"):
    amax_map_slice(bare, sl, (np.zeros(2), np.zeros(2)))
  tl = TorqueLimits.create([300.0, 45.0], names=slide.joint_names)
  sl2 = joint_phase_slice([0.0, 0.0], 1, names=slide.joint_names)
  with pytest.raises(ValueError, match="high"):
    amax_map_slice(slide, sl2, (np.zeros(2), np.zeros(2)), torque_limits=tl, low=1.0, high=0.5)
  with pytest.raises(ValueError, match="torque_limits have 1 joints"):
    amax_map_slice(slide, sl2, (np.zeros(2), np.zeros(2)), torque_limits=TorqueLimits.create([1.0]))
  with pytest.raises(ValueError, match="EStateSlice of the scene's 2 joints"):
    amax_map_slice(slide, sl, (np.zeros(2), np.zeros(2)), torque_limits=tl)
  with pytest.raises(ValueError, match="axes must be 2 non-empty finite"):
    amax_map_slice(slide, sl2, (np.zeros(2), np.array([np.nan])), torque_limits=tl)
  with pytest.raises(ValueError, match=r"q and qdot must both be \(B, 2\)"):
    amax_map_states(slide, np.zeros((3, 2)), np.zeros((2, 2)), torque_limits=tl)


def _refused(capsys, argv, *words):
  rc = cli.main(argv)
  err = capsys.readouterr().err
  assert rc == 2 and "Traceback" not in err, err
  line = err.strip().splitlines()[-1]
  assert line.startswith("jaxsafe torque-map: error: ")
  for w in words:
    assert w in line, line
  return line


def test_cli_bad_input_is_one_line(tmp_path, capsys):
  out = str(tmp_path / "o")
  _refused(capsys, ["torque-map", "--scene", "plane", "--slice", "phase:j2_shoulder", "--out", out],
           "no torque limit for joints ['j1_azimuth'", "give --tau-max")
  _refused(capsys, ["torque-map", "--scene", "plane", "--tau-max", "100", "--slice", "phase:nope",
                    "--out", out], "unknown joint 'nope'", "j2_shoulder")
  _refused(capsys, ["torque-map", "--scene", "plane", "--tau-max", "1", "2", "--slice",
                    "phase:0", "--out", out], "--tau-max takes one value or 6")
  _refused(capsys, ["torque-map", "--slice", "phase:0", "--low", "1", "--high", "0.5",
                    "--out", out], "--high must be")
  _refused(capsys, ["torque-map", "--scene", "nope.xml", "--random", "4", "--out", out],
           "--scene 'nope.xml'")
  assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_cli_torque_map_writes_the_map(tmp_path):
  path = tmp_path / "slide.xml"
  path.write_text(SLIDE_XML.format(g=-9.81, tau="300 45"))
  out = tmp_path / "out"
  rc = cli.main(["torque-map", "--scene", str(path), "--joints", "lift", "swing", "--slice",
                 "phase:swing", "--q", "0.1", "0",
                 "--qdot", "0.3", "0", "--grid", "4", "3", "--dt", str(DT), "--low", "0.25",
                 "--iterations", "4", "--steps-per-box", "2", "--no-progress", "--out", str(out)])
  assert rc == 0
  summary = json.loads((out / "summary.json").read_text())
  assert summary["states"] >= 1 and set(summary["declared_a_max"]) == {"lift", "swing"}
  assert summary["parameters"]["tau_max"] == {"lift": 300.0, "swing": 45.0}
  data = np.load(out / "amax.npz")
  assert data["cell_scale"].shape == (4, 3) and data["cell_declared_margin"].shape == (4, 3, 2)
  assert (out / "amax.png").stat().st_size > 10_000
  assert not (out / "amax.partial.npz").exists()
  assert not (out / "amax.partial.declared.npz").exists()
