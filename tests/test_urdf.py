"""Scene.from_urdf: what MuJoCo's URDF compiler drops (velocity limits) read from the XML,
efforts as torque limits, obstacles from MJCF; checked against MuJoCo's own compile of the
same URDF, and bad input refused by name (API and CLI)."""

import os

import mujoco
import numpy as np
import pytest

from jaxsafe import cli
from jaxsafe.asb.torque import scene_torque_limits
from jaxsafe.scene import Scene
from jaxsafe.scene.urdf import check_against_model, urdf_joints

from mesh_models import cloud, write_stl

_INERTIAL = ('<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" '
             'ixz="0" iyz="0"/></inertial>')

# A fixed base (box), a mesh upper arm (STL), a cylinder forearm, a sphere hand on a
# prismatic joint; the wrist (elbow2) has no velocity limit.
URDF = f"""<robot name="arm">
  <mujoco><compiler discardvisual="true" strippath="false"/></mujoco>
  <link name="base"><collision><geometry><box size="0.2 0.2 0.05"/></geometry></collision></link>
  <link name="upper"><collision><geometry><mesh filename="meshes/upper.stl"/></geometry>
    </collision>{_INERTIAL}</link>
  <link name="fore"><collision><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.03"
    length="0.2"/></geometry></collision>{_INERTIAL}</link>
  <link name="hand"><collision><geometry><sphere radius="0.04"/></geometry></collision>
    {_INERTIAL}</link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" velocity="2.5" effort="40"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="12"/></joint>
  <joint name="slide" type="prismatic"><parent link="fore"/><child link="hand"/>
    <origin xyz="0 0 0.25"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.1" velocity="0.3" effort="50"/></joint>
</robot>"""

OBSTACLES = """<mujoco>
  <custom><numeric name="jaxsafe/clearance" data="0.03"/></custom>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" pos="0 0 -0.01"/>
    <geom name="post" type="box" size="0.05 0.05 0.4" pos="0.5 0 0.4"/>
    <body name="shelf" pos="-0.4 0.3 0.5" euler="0 0 45">
      <geom name="board" type="box" size="0.2 0.1 0.01" pos="0.1 0 0" euler="20 0 0"/>
    </body>
  </worldbody>
  <contact><exclude body1="world" body2="upper"/></contact>
</mujoco>"""


@pytest.fixture
def urdf(tmp_path):
  os.mkdir(tmp_path / "meshes")
  write_stl(tmp_path / "meshes" / "upper.stl",
            cloud(np.random.default_rng(3), 12, (0.03, 0.03, 0.1), (0, 0, 0.15)))
  path = tmp_path / "arm.urdf"
  path.write_text(URDF)
  return os.fspath(path)


def test_from_urdf_adds_velocities_and_efforts_and_matches_mujoco(urdf):
  plain = mujoco.MjModel.from_xml_path(urdf)      # MuJoCo's own compile
  scene = Scene.from_urdf(urdf, a_max=[3, 4, 5], v_max=None, obstacles=OBSTACLES)
  m = scene.mj_model
  names = ("shoulder", "elbow", "slide")
  assert scene.joint_names == names
  J = mujoco.mjtObj.mjOBJ_JOINT
  ids = [mujoco.mj_name2id(plain, J, n) for n in names]
  # the robot as MuJoCo compiles it: joints, ranges, bodies and collision geoms
  np.testing.assert_array_equal(m.jnt_range[scene.joint_ids], plain.jnt_range[ids])
  np.testing.assert_array_equal(m.jnt_type[scene.joint_ids], plain.jnt_type[ids])
  links = ("upper", "fore", "hand")
  body = lambda model, b: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
  robot = lambda model: sorted((body(model, b), int(t), tuple(np.round(s, 9))) for t, s, b in zip(
      model.geom_type, model.geom_size, model.geom_bodyid) if body(model, b) in links)
  assert len(robot(plain)) == 3
  assert robot(m) == robot(plain)
  assert int(mujoco.mjtGeom.mjGEOM_MESH) in m.geom_type[scene.robot_geoms]
  # the wrist has no velocity limit: no default, scene.limits names it
  with pytest.raises(ValueError, match=r"no velocity limit for joints \['elbow'\].*v_max="):
    scene.limits
  # efforts: the torque limits, as MuJoCo's own actuatorfrcrange of the same URDF
  tau = scene_torque_limits(scene)
  np.testing.assert_array_equal(np.asarray(tau.tau_max, float), plain.jnt_actfrcrange[ids, 1])
  np.testing.assert_array_equal(np.asarray(tau.tau_max, float), [40, 12, 50])
  # v_max from the URDF XML where it has one, replaced by v_max=
  scene = Scene.from_urdf(urdf, a_max=[3, 4, 5], v_max=[2.5, 1.0, 0.3], obstacles=OBSTACLES)
  lim = scene.limits
  np.testing.assert_array_equal(np.asarray(lim.v_max, float), [2.5, 1.0, 0.3])
  np.testing.assert_array_equal(np.asarray(lim.a_max, float), [3, 4, 5])
  np.testing.assert_array_equal(np.asarray(lim.q_min, float), plain.jnt_range[ids, 0])
  # the obstacles and their clearance joined; their <exclude> names a URDF link
  G = mujoco.mjtObj.mjOBJ_GEOM
  env = {mujoco.mj_id2name(m, G, int(g)) for g in scene.pairs[:, 1]}
  assert {"floor", "post", "board"} <= env and scene.clearance == 0.03
  # the obstacles placed as their MJCF alone places them (its angles in degrees)
  alone = mujoco.MjModel.from_xml_string(OBSTACLES.replace(
      '<contact><exclude body1="world" body2="upper"/></contact>', ""))
  d, da = mujoco.MjData(m), mujoco.MjData(alone)
  mujoco.mj_kinematics(m, d)
  mujoco.mj_kinematics(alone, da)
  for name in ("post", "board"):
    i, j = mujoco.mj_name2id(m, G, name), mujoco.mj_name2id(alone, G, name)
    np.testing.assert_allclose(d.geom_xmat[i], da.geom_xmat[j], atol=1e-12, err_msg=name)
    np.testing.assert_allclose(d.geom_xpos[i], da.geom_xpos[j], atol=1e-12, err_msg=name)
  upper = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "upper")
  env_pairs = scene.pairs[~scene.pair_is_self]
  on_upper = env_pairs[m.geom_bodyid[env_pairs[:, 0]] == upper]
  assert len(on_upper) and np.all(m.geom_bodyid[on_upper[:, 1]] != 0)   # none with the world's


def test_urdf_velocities_are_read_from_the_xml(urdf):
  joints = urdf_joints(urdf)
  assert joints["shoulder"]["velocity"] == 2.5 and joints["slide"]["velocity"] == 0.3
  assert joints["elbow"]["velocity"] is None and joints["elbow"]["effort"] == 12
  text = URDF.replace('effort="12"', 'velocity="1.25" effort="12"')
  with open(urdf, "w") as f:
    f.write(text)
  lim = Scene.from_urdf(urdf, a_max=2.0).limits
  np.testing.assert_array_equal(np.asarray(lim.v_max, float), [2.5, 1.25, 0.3])
  # a velocity of 0 is "unknown", never "free" nor "frozen"
  with open(urdf, "w") as f:
    f.write(text.replace('velocity="2.5"', 'velocity="0"'))
  with pytest.raises(ValueError, match=r"no velocity limit for joints \['shoulder'\]"):
    Scene.from_urdf(urdf, a_max=2.0).limits
  with pytest.raises(ValueError, match="a URDF has no acceleration limits: pass a_max="):
    Scene.from_urdf(urdf, v_max=1.0).limits
  with pytest.raises(ValueError, match=r"a_max has 2 values; give one or 3"):
    Scene.from_urdf(urdf, a_max=[1, 2], v_max=1.0)


def test_a_compiled_model_that_disagrees_with_the_urdf_is_refused(urdf):
  joints = urdf_joints(urdf)
  other = mujoco.MjModel.from_xml_string(URDF.replace('lower="-2" upper="2"',
                                                      'lower="-2" upper="1.9"')
                                         .replace("meshes/upper.stl", "x")
                                         .replace('<mesh filename="x"/>', '<sphere radius="0.03"/>'))
  ids = np.arange(3)
  names = tuple(mujoco.mj_id2name(other, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ids)
  with pytest.raises(ValueError, match=r"joint 'elbow'.*\[-2.0, 2.0\].*\[-2.0, 1.9\]"):
    check_against_model(other, joints, ids, names)
  with pytest.raises(ValueError, match="joint 'wrist' of the compiled model is not a moving"):
    check_against_model(other, joints, ids, ("shoulder", "wrist", "slide"))


def test_bad_urdf_input_is_named(urdf, tmp_path):
  with pytest.raises(ValueError, match="does not exist"):
    Scene.from_urdf(tmp_path / "none.urdf")
  (tmp_path / "notrobot.urdf").write_text("<mujoco/>")
  with pytest.raises(ValueError, match="root element is <mujoco>"):
    Scene.from_urdf(tmp_path / "notrobot.urdf")
  with pytest.raises(ValueError, match="jaxsafe/v_max.*not read from the obstacles"):
    Scene.from_urdf(urdf, obstacles=OBSTACLES.replace(
        "<custom>", '<custom><numeric name="jaxsafe/v_max" data="1"/>'))
  with pytest.raises(ValueError, match="obstacles file .* does not exist"):
    Scene.from_urdf(urdf, obstacles=os.fspath(tmp_path / "none.xml"))


def test_cli_asb_check_on_a_urdf_names_the_missing_limits(urdf, tmp_path, capsys):
  out = os.fspath(tmp_path / "out")
  for extra, words in (([], ("no velocity limit for joints ['elbow']", "--v-max")),
                       (["--v-max", "1"], ("no acceleration limits", "--a-max"))):
    rc = cli.main(["asb-check", "--scene", urdf, "--out", out] + extra)
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for word in words:
      assert word in err, (word, err)
