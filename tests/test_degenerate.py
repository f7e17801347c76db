"""Pairs that can never be safe or never change, decided at load (jaxsafe.scene.degenerate):
the claims against dense MuJoCo C sampling (mj_geomDistance), the three modes, the one-line
CLI refusal, and every bundled model still loading."""

import glob
import os
import textwrap

import mujoco
import numpy as np
import pytest

from jaxsafe import cli
from jaxsafe.scene import BUNDLED_SCENES, Scene, load_bundled_scene, models_dir
from jaxsafe.scene.degenerate import NeverSafePairsError


def _ur5e_like(clearance=None):
  """Menagerie UR5e's trap: a pan-only shoulder capsule 3 mm above the floor at every pan
  angle; the upper arm (pan + lift) is an ordinary pair."""
  custom = ("" if clearance is None else
            f'<custom><numeric name="jaxsafe/clearance" data="{clearance}"/></custom>')
  return textwrap.dedent(f"""\
    <mujoco>
      <compiler angle="radian"/>
      {custom}
      <worldbody>
        <geom name="floor" type="plane" size="0 0 1"/>
        <geom name="post" type="box" size="0.05 0.05 0.5" pos="0.6 0 0.5"/>
        <body name="shoulder_link" pos="0 0 0.063">
          <joint name="pan" axis="0 0 1" range="-6.28 6.28"/>
          <geom name="shoulder" type="capsule" size="0.06" fromto="0 0 0 0 0 0.1"/>
          <body name="upper_arm_link" pos="0 0 0.16">
            <joint name="lift" axis="0 1 0" range="-3 3"/>
            <geom name="upper" type="capsule" size="0.05" fromto="0 0 0 0 0 0.4"/>
          </body>
        </body>
      </worldbody>
    </mujoco>""")


def _mj_distances(m, ga, gb, qpos_adr, points):
  d = mujoco.MjData(m)
  out = []
  for q in points:
    d.qpos[:] = m.qpos0
    d.qpos[qpos_adr] = q
    mujoco.mj_kinematics(m, d)
    out.append(mujoco.mj_geomDistance(m, d, ga, gb, 10.0, None))
  return np.asarray(out)


def test_a_pan_only_link_above_the_floor_is_constant_and_refused_above_it():
  with pytest.raises(NeverSafePairsError) as info:
    Scene.from_mjcf(_ur5e_like(clearance=0.01))
  text = str(info.value)
  for word in ("geom 'shoulder' (body 'shoulder_link') - geom 'floor' (body 'world')",
               "constant distance 0.003 m", "e_c = 0.01 m",
               '<contact><exclude body1="world" body2="shoulder_link"/></contact>',
               'degenerate_pairs="exclude"'):
    assert word in text, (word, text)
  assert "\n" not in text and "'upper'" not in text
  # at the model's e_c = 0 it loads; the pair is listed, and never safe above 3 mm
  scene = Scene.from_mjcf(_ur5e_like())
  (r,) = scene.degenerate_pairs
  assert (r.kind, r.robot_geom, r.env_geom, r.joints) == ("constant", "shoulder", "floor", ())
  m = scene.mj_model
  pan = np.random.default_rng(0).uniform(-6.28, 6.28, (64, 1))
  ref = _mj_distances(m, *r.geoms, scene.qpos_adr[:1], pan)   # MuJoCo C at random pan angles
  np.testing.assert_allclose(ref, r.distance_min, atol=1e-12)
  assert abs(r.distance_min - 0.003) < 1e-9
  assert scene.never_safe_pairs(0.01) == (r,) and scene.never_safe_pairs(0.002) == ()
  # exclude drops exactly that pair; keep looks for none
  excluded = Scene.from_mjcf(_ur5e_like(clearance=0.01), degenerate_pairs="exclude")
  assert tuple(r.geoms) not in {tuple(p) for p in excluded.pairs.tolist()}
  assert excluded.num_pairs == scene.num_pairs - 1 and excluded.never_safe_pairs(0.01) == ()
  kept = Scene.from_mjcf(_ur5e_like(clearance=0.01), degenerate_pairs="keep")
  assert kept.num_pairs == scene.num_pairs and kept.degenerate_pairs == ()
  with pytest.raises(ValueError, match="degenerate_pairs must be one of"):
    Scene.from_mjcf(_ur5e_like(), degenerate_pairs="drop")


def _swing(obstacle, clearance=0.0, joints=1):
  """A sphere (r = 0.02) on a 0.3 m lever about z (joint range [-3, 3]); with joints=2 a
  second hinge about y on the lever's end carries it."""
  inner = ('<geom name="bob" type="sphere" size="0.02" pos="0.3 0 0"/>' if joints == 1 else
           '<inertial pos="0 0 0" mass="0.1" diaginertia="1e-3 1e-3 1e-3"/>'
           '<body pos="0.25 0 0"><joint name="tilt" axis="0 1 0" range="-1 1"/>'
           '<geom name="bob" type="sphere" size="0.02" pos="0.05 0 0"/></body>')
  return (f'<mujoco><compiler angle="radian"/><custom><numeric name="jaxsafe/clearance" '
          f'data="{clearance}"/></custom><worldbody>{obstacle}<body name="arm" pos="0 0 1">'
          f'<joint name="swing" axis="0 0 1" range="-3 3"/>{inner}</body></worldbody></mujoco>')


@pytest.mark.parametrize("joints", [1, 2])
def test_never_safe_is_proved_and_agrees_with_dense_mujoco_sampling(joints):
  # a sphere around the whole reach: the bob is inside at every configuration
  xml = _swing('<geom name="shell" type="sphere" size="0.36" pos="0 0 1"/>', joints=joints)
  with pytest.raises(NeverSafePairsError) as info:
    Scene.from_mjcf(xml)
  (r,) = info.value.reports
  assert r.kind == "never_safe" and len(r.joints) == joints and r.distance_max < 0
  m = mujoco.MjModel.from_xml_string(xml)
  rng = np.random.default_rng(1)
  lo, hi = m.jnt_range[:joints, 0], m.jnt_range[:joints, 1]
  q = np.concatenate([rng.uniform(lo, hi, (3000, joints)), [lo, hi]])
  ref = _mj_distances(m, *r.geoms, m.jnt_qposadr[:joints], q)
  assert ref.max() <= r.distance_max           # the proved bound holds on every sample
  assert ref.min() >= r.distance_min - 0.02    # the grid saw the low end (spacing 0.1 rad)
  assert ref.max() < 0                         # the claim itself: never clear of e_c = 0


@pytest.mark.parametrize("obstacle, clearance", [
    # the bob clears the ball away from angle 0: safe somewhere, so never reported
    ('<geom name="ball" type="sphere" size="0.1" pos="0.3 0 1"/>', 0.0),
    # constant 0.004 m in fact (the shell is centred on the axis) but the motion bound
    # cannot prove it stays below e_c = 0.005: undecided, never refused
    ('<geom name="shell" type="sphere" size="0.276" pos="0 0 1"/>', 0.005),
])
def test_pairs_not_proved_never_safe_are_not_reported(obstacle, clearance):
  scene = Scene.from_mjcf(_swing(obstacle, clearance))
  assert scene.degenerate_pairs == () and scene.num_pairs == 1


def _load_check(path, **kwargs):
  """The load-time check alone on a compiled model (a mesh Scene takes seconds to build)."""
  from jaxsafe.scene.custom import limits_from_model
  from jaxsafe.scene.pairs import find_pairs, joint_moves_body, robot_joint_ids
  m = mujoco.MjModel.from_xml_path(path) if os.path.isfile(path) else \
      mujoco.MjModel.from_xml_string(path)
  ids = robot_joint_ids(m, None)
  names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ids)
  ancestor = joint_moves_body(m, ids)
  clearance = limits_from_model(m, ids, names)[2]
  return Scene._degenerate_pairs(m, ids, names, ancestor, find_pairs(m, ancestor.any(axis=1)),
                                 clearance, kwargs.get("mode", "error"))


@pytest.mark.parametrize("path", sorted(glob.glob(os.path.join(models_dir(), "*.xml"))),
                         ids=os.path.basename)
def test_every_bundled_model_passes_the_check(path):
  _, reports = _load_check(path)
  assert [r for r in reports if r.distance_max < 0.1] == []
  if path.endswith("scene_cutterhead.xml"):
    # the turret turns only about the floor's normal: 0.55 m from it, kept (clear of e_c)
    (r,) = reports
    assert (r.kind, r.robot_geom, r.env_geom) == ("constant", "turret", "floor")
    assert abs(r.distance_min - 0.55) < 1e-9


def test_the_mesh_arm_without_its_exclude_is_refused():
  """arm7_mesh.xml's yaw link stands 5 mm above the base at every pan angle: below its
  e_c = 0.02 m, so the model needs its <exclude> (tools/make_mesh_arm.py writes it)."""
  with open(os.path.join(models_dir(), "arm7_mesh.xml")) as f:
    text = f.read()
  assert '<exclude body1="world" body2="link1"/>' in text
  with pytest.raises(NeverSafePairsError, match=r"'link1_hull' .* 'base' .*at most 0\.0"):
    _load_check(text.replace('<exclude body1="world" body2="link1"/>', ""))


def test_bundled_scenes_load_with_their_reports():
  scene = load_bundled_scene("cutterhead")
  assert [r.env_geom for r in scene.degenerate_pairs] == ["floor"]
  assert scene.never_safe_pairs() == () and len(scene.never_safe_pairs(0.6)) == 1
  for name in BUNDLED_SCENES:
    load_bundled_scene(name)


def test_cli_refuses_never_safe_pairs_in_one_line(tmp_path, capsys):
  for clearance, extra in ((0.01, []), (None, ["--clearance", "0.02"])):
    path = tmp_path / "ur.xml"
    path.write_text(_ur5e_like(clearance).replace(
        "<worldbody>", '<custom><numeric name="jaxsafe/v_max" data="1"/><numeric '
        'name="jaxsafe/a_max" data="1"/></custom><worldbody>'))
    rc = cli.main(["asb-check", "--scene", str(path), "--out", str(tmp_path / "out")] + extra)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and "note:" not in line]
    assert rc == 2 and "Traceback" not in err and len(lines) == 1, err
    for word in ("'shoulder'", "'floor'", "constant distance 0.003 m", "--degenerate-pairs exclude",
                 '<exclude body1="world" body2="shoulder_link"/>'):
      assert word in lines[0], (word, lines[0])
  rc = cli.main(["sweep", "--scene", str(path), "--slice", "phase:pan", "--clearance", "0.02",
                 "--out", str(tmp_path / "out")])
  err = capsys.readouterr().err
  assert rc == 2 and "constant distance 0.003 m" in err and len(err.strip().splitlines()) == 1
  assert not (tmp_path / "out").exists()
