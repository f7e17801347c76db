"""Keyframes: a scene's <key> as the robot's (q, qdot), against mujoco.mj_resetDataKeyframe;
their use as the base of a slice and the centre of a candidate set; bad keys refused by name
(the API and the CLI's one-line errors)."""

import json
import textwrap

import mujoco
import numpy as np
import pytest

from jaxsafe import asb, cli
from jaxsafe.cli.sweep import build_slice
from jaxsafe.scene import BUNDLED_SCENES, Scene, load_bundled_scene

# A free box first (its 7 qpos / 6 dofs shift the arm's addresses: qpos adr != dof adr),
# then a 3-joint arm whose wrist is held when joints=["pan", "lift"].
KEYED_XML = textwrap.dedent("""\
  <mujoco>
    <compiler angle="radian"/>
    <custom>
      <numeric name="jaxsafe/v_max" data="1"/>
      <numeric name="jaxsafe/a_max" data="1"/>
    </custom>
    <worldbody>
      <geom name="floor" type="plane" size="0 0 1"/>
      <body name="crate" pos="1 1 0.2">
        <freejoint name="crate_free"/>
        <geom name="crate_geom" type="box" size="0.1 0.1 0.1" contype="0" conaffinity="0"/>
      </body>
      <geom name="post" type="sphere" size="0.05" pos="0.6 0 0.5"/>
      <body name="link1" pos="0 0 0.3">
        <joint name="pan" axis="0 0 1" range="-2 2"/>
        <geom name="l1" type="capsule" size="0.04" fromto="0 0 0.05 0 0 0.2"/>
        <body name="link2" pos="0 0 0.25">
          <joint name="lift" axis="0 1 0" range="-1.5 1.5"/>
          <geom name="l2" type="capsule" size="0.03" fromto="0 0 0 0.3 0 0"/>
          <body name="link3" pos="0.35 0 0">
            <joint name="wrist" axis="1 0 0" range="-3 3"/>
            <geom name="l3" type="sphere" size="0.03"/>
          </body>
        </body>
      </body>
    </worldbody>
    <keyframe>
      <key name="home" qpos="1 1 0.2 1 0 0 0  0.4 -0.7 1.1" qvel="0 0 0 0 0 0  0.3 -0.2 0.5"/>
      <key qpos="1 1 0.2 1 0 0 0  -1.9 0.1 0"/>
      <key name="beyond" qpos="1 1 0.2 1 0 0 0  0.0 1.7 0"/>
    </keyframe>
  </mujoco>""")


@pytest.fixture(scope="module")
def keyed():
  return Scene.from_mjcf(KEYED_XML)


def test_keyframe_matches_mj_reset_data_keyframe(keyed):
  m = keyed.mj_model
  d = mujoco.MjData(m)
  dof = m.jnt_dofadr[keyed.joint_ids]
  assert not np.array_equal(dof, keyed.qpos_adr)   # the free joint shifts them apart
  for k, name in enumerate(keyed.keyframe_names[:2]):
    mujoco.mj_resetDataKeyframe(m, d, k)
    for key in (name, k):
      q, qdot = keyed.keyframe(key)
      np.testing.assert_array_equal(q, d.qpos[keyed.qpos_adr], err_msg=f"q of key {key!r}")
      np.testing.assert_array_equal(qdot, d.qvel[dof], err_msg=f"qdot of key {key!r}")
  assert keyed.keyframe_names == ("home", "<key 1>", "beyond")
  # a subset of the joints reads only theirs (the held wrist stays at qpos0 in the scene)
  arm2 = Scene.from_mjcf(KEYED_XML, joints=["pan", "lift"])
  q, qdot = arm2.keyframe("home")
  np.testing.assert_array_equal(q, [0.4, -0.7])
  np.testing.assert_array_equal(qdot, [0.3, -0.2])


def test_bad_keys_are_refused_by_name(keyed):
  with pytest.raises(ValueError, match=r"no keyframe named 'hom'.*\['home', '<key 1>', 'beyond'\]"):
    keyed.keyframe("hom")
  with pytest.raises(ValueError, match=r"keyframe 'beyond'.*lift q = 1\.7 outside its range "
                                       r"\[-1\.5, 1\.5\]"):
    keyed.keyframe("beyond")
  with pytest.raises(ValueError, match="index 3 out of range"):
    keyed.keyframe(3)
  with pytest.raises(ValueError, match="key name"):
    keyed.keyframe(0.5)
  with pytest.raises(ValueError, match="it has no <keyframe> keys"):
    Scene.from_mjcf(KEYED_XML.replace("<keyframe>", "<!--").replace("</keyframe>", "-->")
                    ).keyframe("home")


@pytest.mark.parametrize("name", BUNDLED_SCENES + ("mesh_clutter",))
def test_bundled_models_have_a_home_inside_the_limits(name):
  # the keyframe reader on the compiled model alone (a mesh Scene takes seconds to load)
  from jaxsafe.scene import models_dir
  from jaxsafe.scene.custom import limits_from_model
  from jaxsafe.scene.keyframes import keyframe_state
  m = mujoco.MjModel.from_xml_path(f"{models_dir()}/scene_{name}.xml")
  ids = np.flatnonzero(m.jnt_type == int(mujoco.mjtJoint.mjJNT_HINGE))
  names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ids)
  q, qdot = keyframe_state(m, ids, names, "home")
  lim = limits_from_model(m, ids, names)[0]
  assert np.all(q > np.asarray(lim.q_min) + np.asarray(lim.envelope))
  assert np.all(q < np.asarray(lim.q_max) - np.asarray(lim.envelope))
  assert np.any(q != 0) and np.all(qdot == 0)


def test_candidates_centred_on_a_keyframe():
  scene = load_bundled_scene("empty")
  lim = scene.limits
  home, _ = scene.keyframe("home")
  q, qdot = asb.random_candidates(scene, lim, 400, 3, base="home", spread=0.2)
  lo, hi = (np.asarray(x) for x in lim.controller_position_limits())
  assert np.all(np.abs(q - home) <= 0.2) and np.all(q >= lo) and np.all(q <= hi)
  assert np.abs(q - home).max() > 0.15        # spread over the box, not stuck at the base
  assert np.all(qdot >= np.asarray(lim.v_min)) and np.all(qdot <= np.asarray(lim.v_max))
  # an explicit e-state, per-joint spread 0 on joint 0
  base_qdot = np.full(scene.n, 1.0)
  q, qdot = asb.random_candidates(scene, lim, 50, 0, base=(home, base_qdot),
                                  spread=[0.0] + [0.1] * (scene.n - 1), speed_fraction=0.1)
  assert np.all(q[:, 0] == home[0])
  assert np.all(np.abs(qdot - 1.0) <= 0.1 * np.abs(np.asarray(lim.v_min)).max() + 1e-12)
  with pytest.raises(ValueError, match="base and spread go together"):
    asb.random_candidates(scene, lim, 5, base="home")
  with pytest.raises(ValueError, match="no keyframe named 'away'"):
    asb.random_candidates(scene, lim, 5, base="away", spread=0.1)
  far = home.copy()
  far[2] = 10.0
  with pytest.raises(ValueError, match=r"positions .* miss the controller limits .*j3_elbow"):
    asb.random_candidates(scene, lim, 5, base=(far, np.zeros(scene.n)), spread=0.1)


def test_sweep_slice_base_from_a_keyframe():
  scene = load_bundled_scene("empty")
  home, _ = scene.keyframe("home")
  s = build_slice(scene, "phase:j2_shoulder", None, None, None, keyframe="home")
  expect = home.copy()
  expect[1] = 0.0    # the swept joint's own entry spans the grid
  np.testing.assert_array_equal(s.base[:scene.n], expect)
  # --q replaces the key's positions, the key still gives the velocities
  s = build_slice(scene, "pair:0,1", [0.1] * 6, None, None, keyframe="home")
  np.testing.assert_array_equal(s.base[2:6], [0.1] * 4)


def _refused(capsys, argv, command, *words):
  rc = cli.main(argv)
  err = capsys.readouterr().err
  assert rc == 2, err
  assert "Traceback" not in err
  lines = [line for line in err.splitlines() if line.strip()]
  assert len(lines) == 1 and lines[0].startswith(f"jaxsafe {command}: error: "), err
  for word in words:
    assert word in lines[0], (word, lines[0])


def test_cli_refuses_bad_keyframes_in_one_line(tmp_path, capsys):
  model = tmp_path / "keyed.xml"
  model.write_text(KEYED_XML)
  out = str(tmp_path / "out")
  _refused(capsys, ["asb-check", "--scene", "plane", "--keyframe", "hom", "--out", out],
           "asb-check", "--keyframe 'hom'", "no keyframe named 'hom'", "['home']")
  _refused(capsys, ["asb-check", "--scene", str(model), "--keyframe", "beyond", "--out", out],
           "asb-check", "'beyond'", "lift q = 1.7 outside its range")
  _refused(capsys, ["asb-check", "--scene", "plane", "--spread", "0.1", "--out", out],
           "asb-check", "--spread needs --keyframe")
  _refused(capsys, ["asb-check", "--scene", "plane", "--keyframe", "home", "--spread", "-1",
                    "--out", out], "asb-check", "--spread")
  np.savez(tmp_path / "s.npz", q=np.zeros((1, 6)), qdot=np.zeros((1, 6)))
  _refused(capsys, ["asb-check", "--scene", "plane", "--keyframe", "home", "--states",
                    str(tmp_path / "s.npz"), "--out", out], "asb-check", "--states")
  _refused(capsys, ["sweep", "--scene", str(model), "--slice", "phase:pan", "--keyframe",
                    "beyond", "--out", out], "sweep", "--keyframe 'beyond'", "lift")
  assert not (tmp_path / "out").exists()


def test_asb_check_around_the_home_keyframe(tmp_path):
  out = tmp_path / "asb"
  assert cli.main(["asb-check", "--scene", "empty", "--keyframe", "home", "--spread", "0.05",
                   "--batch", "8", "--mode", "sampled", "--out", str(out)]) == 0
  summary = json.loads((out / "summary.json").read_text())
  assert summary["keyframe"] == "home" and summary["spread"] == 0.05
  home, _ = load_bundled_scene("empty").keyframe("home")
  assert np.all(np.abs(np.load(out / "asb.npz")["q"] - home) <= 0.05 + 1e-12)
