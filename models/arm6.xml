<!--
  arm6: a 6-DOF serial manipulator sized like a large hydraulic maintenance arm
  (the paper's robot is a Maestro 100 daN hydraulic manipulator, Rubrecht et al. 2012, Sect. 5.1).

  Reach about 2.0 m from the shoulder (upper arm 0.9 m, forearm 0.8 m, wrist + tool 0.5 m),
  link radii 0.06-0.15 m. Collision geometry: capsules and spheres on the moving links, a box pedestal.

  Contact bits: robot geoms contype=1 conaffinity=3, environment geoms (class "env") contype=2 conaffinity=1,
  so MuJoCo pairs robot-environment and robot-robot (self), never environment-environment.
  The turret and the upper arm sit on the pedestal: <exclude> removes those two permanent contacts.
  Self pairs: MuJoCo's parent filter skips adjacent links (they touch at their joints). Over random
  configurations inside the limits MuJoCo C reports two robot-robot contacts: the tool folding back onto
  the wrist housing (j5 beyond about 1.5 rad, a real collision, kept) and the wrist sphere on the
  forearm's end cap, which is excluded below (a permanent contact at distance 0).

  jaxsafe reads the joint limits from jnt_range and <custom><numeric name="jaxsafe/...">:
    jaxsafe/v_max [rad/s], jaxsafe/a_max [rad/s^2] (one value per joint, in joint order),
    jaxsafe/envelope [rad] (e_j, Sect. 5.1.2), jaxsafe/clearance [m] (e_c, Sect. 5.1.2).
  Experiment 2 of the paper uses ±1 rad, 1 rad/s^2, e_j = 0.1 rad, e_c = 0.1 m.

  This file is a complete model (loadable alone) and is meant to be <include>d by the scenes.
-->
<mujoco model="arm6">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002"/>

  <default>
    <default class="robot">
      <geom contype="1" conaffinity="3" rgba="0.95 0.55 0.1 1"/>
      <joint type="hinge" damping="1"/>
    </default>
    <default class="env">
      <geom contype="2" conaffinity="1" rgba="0.55 0.58 0.62 1"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" rgba="0.2 0.2 0.2 1"/>
    </default>
  </default>

  <custom>
    <numeric name="jaxsafe/v_max" data="1.5 1.5 1.5 2.0 2.0 2.0"/>
    <numeric name="jaxsafe/a_max" data="1.0 1.0 1.0 2.0 2.0 2.0"/>
    <numeric name="jaxsafe/envelope" data="0.1"/>
    <numeric name="jaxsafe/clearance" data="0.1"/>
  </custom>

  <worldbody>
    <body name="base" pos="0 0 0">
      <geom name="pedestal" class="env" type="box" size="0.22 0.22 0.25" pos="0 0 0.25"/>
      <body name="link1" pos="0 0 0.5" childclass="robot">
        <joint name="j1_azimuth" axis="0 0 1" range="-2.8 2.8"/>
        <geom name="turret" type="sphere" size="0.15" pos="0 0 0.2"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="j2_shoulder" axis="0 1 0" range="-1.6 1.6"/>
          <geom name="upper_arm" type="capsule" size="0.13" fromto="0 0 0.12 0 0 0.9"/>
          <geom name="shoulder_mark" class="visual" type="cylinder" size="0.14 0.02" euler="1.5708 0 0"/>
          <body name="link3" pos="0 0 0.9">
            <joint name="j3_elbow" axis="0 1 0" range="-2.5 2.5"/>
            <geom name="elbow" type="sphere" size="0.12"/>
            <geom name="forearm" type="capsule" size="0.11" fromto="0 0 0.12 0 0 0.8"/>
            <body name="link4" pos="0 0 0.8">
              <joint name="j4_roll" axis="0 0 1" range="-3.0 3.0"/>
              <geom name="wrist_housing" type="capsule" size="0.1" fromto="0 0 0.06 0 0 0.12"/>
              <body name="link5" pos="0 0 0.2">
                <joint name="j5_pitch" axis="0 1 0" range="-2.0 2.0"/>
                <geom name="wrist" type="sphere" size="0.09"/>
                <body name="link6" pos="0 0 0.15">
                  <joint name="j6_tool" axis="0 0 1" range="-3.0 3.0"/>
                  <geom name="tool" type="capsule" size="0.06" fromto="0 0 0.0 0 0 0.2"/>
                  <geom name="gripper" type="sphere" size="0.08" pos="0 0 0.26"/>
                  <site name="tcp" pos="0 0 0.34"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- "home": the arm raised and bent forward, inside the limits (a base for slices and
       candidate sets: jaxsafe sweep --keyframe home, asb-check --keyframe home) -->
  <keyframe>
    <key name="home" qpos="0 -0.3 1.2 0 0.7 0"/>
  </keyframe>

  <contact>
    <exclude body1="base" body2="link1"/>
    <exclude body1="base" body2="link2"/>
    <!-- The wrist sphere (centred on the j5 axis, at the link5 origin 0.2 m past the forearm's end)
         touches the forearm's end cap (0.8 m + 0.11 m) at EVERY configuration: j4 turns about the
         forearm axis through the sphere centre and j5 about the sphere centre, so the distance is 0 m
         whatever q. A joint contact, like the adjacent links MuJoCo's parent filter skips, except that
         link4 sits between them. -->
    <exclude body1="link3" body2="link5"/>
  </contact>
</mujoco>
