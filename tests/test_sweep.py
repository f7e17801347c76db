"""1-joint IVS sweep against a brute-force step-by-step simulation; CLI outputs."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsafe import cli
from jaxsafe.limits import JointLimits
from jaxsafe.sweep import Region, classify_joint_state, ivs_boundaries, sweep_joint

VS, IVS, VIABLE = Region.VS, Region.IVS, Region.VIABLE

DT = 0.002
EXP1 = dict(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0)


def brute_force_labels(q_axis, v_axis, q_min, q_max, v_max, a_max, a_min, dt):
  """Simulates (32) one step at a time for every cell at once (NumPy, float64)."""
  q, v = np.meshgrid(q_axis, v_axis, indexing="ij")
  instant_safe = (q >= q_min) & (q <= q_max) & (v >= -v_max) & (v <= v_max)
  pos, vel = q.copy(), v.copy()
  left = np.zeros_like(instant_safe)
  for _ in range(100_000):
    moving = vel != 0
    if not moving.any():
      break
    vel = np.where(vel >= -a_min * dt, vel + a_min * dt,
                   np.where(vel <= -a_max * dt, vel + a_max * dt, 0.0))
    pos = pos + dt * vel
    left |= (pos > q_max) | (pos < q_min)
  return np.where(~instant_safe, VS, np.where(left, IVS, VIABLE))


@pytest.fixture(scope="module")
def exp1_sweep():
  limits = JointLimits.create(**EXP1, a_min=-2.5)   # asymmetric on purpose
  q_axis = np.linspace(-1.2, 1.2, 201)
  v_axis = np.linspace(-1.8, 1.8, 201)
  return limits, q_axis, v_axis, sweep_joint(limits, DT, q_axis, v_axis)


def test_labels_equal_brute_force_on_201x201(exp1_sweep):
  limits, q_axis, v_axis, result = exp1_sweep
  ref = brute_force_labels(q_axis, v_axis, -1.0, 1.0, 1.5, 2.0, -2.5, DT)
  mismatch = np.argwhere(result.label != ref)
  assert mismatch.size == 0, f"{len(mismatch)} cells differ, first at {mismatch[:5]}"
  counts = result.counts()
  assert all(counts[k] > 100 for k in ("VS", "IVS", "viable"))


def test_discrete_and_continuous_boundaries_differ_in_an_O_dt_band(exp1_sweep):
  limits, q_axis, v_axis, result = exp1_sweep
  b = ivs_boundaries(limits, DT, v_axis)
  up = v_axis >= 0
  gap = b.continuous_upper[up] - b.discrete_upper[up]    # continuous stops later
  assert np.all(gap <= 1e-12)
  assert np.all(-gap <= np.abs(v_axis[up]) * DT)          # |v| dt / 2 in fact
  # label flips from viable to IVS between the two boundaries only
  q, v = np.meshgrid(q_axis, v_axis, indexing="ij")
  cont_ivs = ((v > 0) & (1.0 - q < v**2 / (2 * 2.5))) | ((v < 0) & (q + 1.0 < v**2 / (2 * 2.0)))
  instant_safe = result.label != VS
  differ = instant_safe & (cont_ivs != (result.label == IVS))
  dist_to_cont = np.minimum(np.abs(1.0 - q - v**2 / 5.0), np.abs(q + 1.0 - v**2 / 4.0))
  assert np.all(dist_to_cont[differ] <= 1.5 * 1.8 * DT)


def test_nan_and_past_limit_states_are_never_viable():
  limits = JointLimits.create(**EXP1)
  for q, v in [(np.nan, 0.0), (0.0, np.nan), (np.inf, 0.0), (1.0001, -1.0), (0.0, 1.6)]:
    c = classify_joint_state(limits, q, v, DT)
    assert int(c.label) == VS, (q, v)
  assert int(classify_joint_state(limits, 0.0, 0.0, DT).label) == VIABLE
  # a traced non-positive dt gives "not viable" too
  label = jax.jit(lambda dt: classify_joint_state(limits, 0.0, 0.5, dt).label)(-1.0)
  assert int(label) != VIABLE


def test_float32_is_conservative_and_close(exp1_sweep):
  limits, q_axis, v_axis, r64 = exp1_sweep
  r32 = sweep_joint(limits.astype(jnp.float32), DT, q_axis, v_axis)
  assert not np.any((r32.label == VIABLE) & (r64.label != VIABLE))
  assert np.mean(r32.label != r64.label) < 1e-3


@pytest.mark.parametrize("dt", [DT, 0.05])
def test_naive_infeasible_and_compatible_admissible(dt):
  limits = JointLimits.create(**EXP1, a_min=-2.5)
  q_axis = np.linspace(-1.2, 1.2, 201)
  v_axis = np.linspace(-1.8, 1.8, 201)
  result = sweep_joint(limits, dt, q_axis, v_axis)
  q, v = np.meshgrid(q_axis, v_axis, indexing="ij")
  inside = result.label != VS
  # (25) among instant-safe states moving up (F_V does not bind below v_max)
  cond_25 = (v > (1.0 - q) / dt - (-2.5) * dt)
  up = inside & (v > 0)
  np.testing.assert_array_equal(result.naive_infeasible[up], cond_25[up])
  # F_P'-admissible states are viable (they stop inside the limits)
  assert np.all(result.label[result.compatible_admissible & inside] == VIABLE)
  assert np.sum(result.compatible_admissible & inside) > 0.5 * np.sum(result.label == VIABLE)
  if dt > 0.01:   # the (25) band is a dt wide: visible on this grid at 50 ms
    assert np.any(result.naive_infeasible & inside)


def test_bad_input():
  limits = JointLimits.create(**EXP1)
  with pytest.raises(ValueError, match="dt must be a finite number > 0"):
    sweep_joint(limits, 0.0, 11, 11)
  with pytest.raises(ValueError, match="one joint"):
    sweep_joint(JointLimits.create([-1, -1], [1, 1], 1, 1), DT, 11, 11)
  with pytest.raises(ValueError, match="q_grid has non-finite"):
    sweep_joint(limits, DT, [0.0, np.nan], 11)


def test_resume_from_checkpoint(tmp_path):
  limits = JointLimits.create(**EXP1)
  path = tmp_path / "partial.npz"
  full = sweep_joint(limits, DT, 40, 30, rows_per_chunk=8, checkpoint=path)
  saved = dict(np.load(path))
  saved["done"][2:] = False                   # pretend it stopped after 2 chunks
  saved["label"][16:] = -1
  np.savez(path, **saved)
  resumed = sweep_joint(limits, DT, 40, 30, rows_per_chunk=8, checkpoint=path)
  np.testing.assert_array_equal(resumed.label, full.label)
  # different limits: no reuse; refused by name, recomputed on request
  with pytest.raises(ValueError, match="limits.a_max differs"):
    sweep_joint(limits.replace(a_max=limits.a_max * 2), DT, 40, 30,
                rows_per_chunk=8, checkpoint=path)
  other = sweep_joint(limits.replace(a_max=limits.a_max * 2), DT, 40, 30,
                      rows_per_chunk=8, checkpoint=path, resume=False)
  assert not np.array_equal(other.label, full.label)


def test_cli_writes_npz_png_and_summary(tmp_path):
  out = tmp_path / "sweep"
  rc = cli.main(["sweep-joint", "--q-min", "-1", "--q-max", "1", "--v-max", "1.5",
                 "--a-max", "2", "--dt", "0.002", "--grid", "81", "61", "--out", str(out)])
  assert rc == 0
  data = np.load(out / "sweep.npz")
  assert set(["q", "v", "label", "naive_infeasible", "compatible_admissible"]) <= set(data.files)
  assert data["label"].shape == (81, 61)
  summary = json.loads((out / "summary.json").read_text())
  assert sum(summary["counts"].values()) == 81 * 61
  assert summary["counts"]["IVS"] == int(np.sum(data["label"] == IVS))
  assert "compile_s" in summary["timing"] and "run_s" in summary["timing"]
  assert (out / "sweep.png").stat().st_size > 10_000


def test_cli_rejects_bad_limits(tmp_path, capsys):
  rc = cli.main(["sweep-joint", "--q-min", "1", "--q-max", "-1", "--out", str(tmp_path)])
  assert rc == 2
  assert "q_min = 1.0 must be < q_max = -1.0" in capsys.readouterr().err
