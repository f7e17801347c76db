"""Writes the bundled 7-DOF mesh arm (models/arm7_mesh.xml) and its cluttered scene
(models/scene_mesh_clutter.xml).

Every link collides through a convex mesh written inline (``<mesh vertex=...>``:
no external files): a tapered octagonal prism per link, MuJoCo takes its convex
hull. The joint layout follows a common 7-DOF anthropomorphic arm (yaw, pitch,
roll, pitch, roll, pitch, roll), straight up at q = 0.

  python tools/make_mesh_arm.py
"""

from __future__ import annotations

import os

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")

# (name, joint axis, length along body z [m], radius at the base, at the tip [m])
LINKS = [("link1", "0 0 1", 0.30, 0.075, 0.065),
         ("link2", "0 1 0", 0.30, 0.065, 0.060),
         ("link3", "0 0 1", 0.25, 0.060, 0.055),
         ("link4", "0 1 0", 0.25, 0.055, 0.050),
         ("link5", "0 0 1", 0.20, 0.050, 0.045),
         ("link6", "0 1 0", 0.12, 0.045, 0.040),
         ("link7", "0 0 1", 0.10, 0.040, 0.035)]
V_MAX = [2.0, 2.0, 2.2, 2.2, 2.6, 2.6, 2.6]
A_MAX = [8.0, 8.0, 10.0, 10.0, 12.0, 12.0, 12.0]
RANGE = [2.8, 1.7, 2.8, 2.9, 2.8, 2.9, 2.8]
HOME = [0.0, 0.35, 0.0, -1.2, 0.0, 0.85, 0.0]   # the "home" keyframe [rad]: elbow bent, in the limits
GAP = 0.01   # between a link's tip and the next joint (the parent filter skips neighbours)


def prism(length, r0, r1, sides=8):
  """Vertices of a tapered prism along z from GAP / 2 to length - GAP / 2."""
  ang = (np.arange(sides) + 0.5) * 2 * np.pi / sides
  ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(sides)], axis=1)
  lo = ring * r0 + [0, 0, GAP / 2]
  hi = ring * r1 + [0, 0, length - GAP / 2]
  return np.concatenate([lo, hi])


def arm_xml() -> str:
  assets = "\n".join(
      f'    <mesh name="{name}" vertex="{" ".join(f"{x:.5f}" for x in prism(L, r0, r1).ravel())}"/>'
      for name, _, L, r0, r1 in LINKS)
  body, indent = "", "    "
  for i, (name, axis, L, _, _) in enumerate(LINKS):
    pos = 0.05 if i == 0 else LINKS[i - 1][2]
    body += (f'{indent}<body name="{name}" pos="0 0 {pos}">\n'
             f'{indent}  <joint name="joint{i + 1}" axis="{axis}" range="{-RANGE[i]} {RANGE[i]}"/>\n'
             f'{indent}  <geom name="{name}_hull" class="collision" mesh="{name}"/>\n')
    indent += "  "
  for _ in LINKS:
    indent = indent[:-2]
    body += f"{indent}</body>\n"
  return f"""<!--
  A 7-DOF arm whose links collide through convex meshes (inline hulls, written by
  tools/make_mesh_arm.py; do not edit by hand). Joint limits: jnt_range and the
  jaxsafe/* numerics below.
-->
<mujoco model="arm7_mesh">
  <compiler angle="radian"/>
  <default>
    <default class="collision"><geom type="mesh" group="3" rgba="0.8 0.5 0.2 1"/></default>
    <default class="env"><geom group="1" rgba="0.5 0.5 0.5 1"/></default>
  </default>
  <asset>
{assets}
  </asset>
  <custom>
    <numeric name="jaxsafe/v_max" data="{' '.join(map(str, V_MAX))}"/>
    <numeric name="jaxsafe/a_max" data="{' '.join(map(str, A_MAX))}"/>
    <numeric name="jaxsafe/envelope" data="{' '.join(['0.05'] * 7)}"/>
    <numeric name="jaxsafe/clearance" data="0.02"/>
  </custom>
  <worldbody>
    <geom name="base" class="env" type="cylinder" size="0.09 0.025" pos="0 0 0.025"/>
{body}  </worldbody>
  <contact>
    <!-- the yaw link stands 5 mm above the base (and the floor of a scene) at every pan angle:
         never clear of e_c = 0.02 m, so Scene.from_mjcf would refuse the pair -->
    <exclude body1="world" body2="link1"/>
  </contact>
  <keyframe>
    <key name="home" qpos="{' '.join(map(str, HOME))}"/>
  </keyframe>
</mujoco>
"""


def rock(seed=0, count=14, scale=(0.09, 0.07, 0.06)):
  rng = np.random.default_rng(seed)
  p = rng.normal(size=(count, 3))
  p /= np.linalg.norm(p, axis=1, keepdims=True)
  return p * np.asarray(scale)


SCENE = """<!--
  The 7-DOF mesh arm (arm7_mesh.xml) in a cluttered cell: a floor, a table, a shelf,
  a column, a ball, an ellipsoidal lamp, a mesh rock and a rail (tools/make_mesh_arm.py).
-->
<mujoco model="arm7_mesh_clutter">
  <include file="arm7_mesh.xml"/>
  <asset>
    <mesh name="rock" vertex="{rock}"/>
  </asset>
  <worldbody>
    <geom name="floor" class="env" type="plane" size="0 0 1"/>
    <geom name="table" class="env" type="box" size="0.3 0.4 0.02" pos="0.75 0 0.4"/>
    <geom name="shelf" class="env" type="box" size="0.25 0.15 0.015" pos="-0.1 0.7 0.9"/>
    <geom name="column" class="env" type="cylinder" size="0.08 0.7" pos="-0.6 -0.5 0.7"/>
    <geom name="ball" class="env" type="sphere" size="0.1" pos="0.0 -0.75 1.1"/>
    <geom name="lamp" class="env" type="ellipsoid" size="0.12 0.08 0.05" pos="0.4 0.3 1.55"/>
    <geom name="rock" class="env" type="mesh" mesh="rock" pos="0.7 -0.2 0.5"/>
    <geom name="rail" class="env" type="capsule" size="0.03" fromto="-0.6 0.4 1.5 -0.1 0.6 1.6"/>
  </worldbody>
</mujoco>
"""


def main():
  with open(os.path.join(ROOT, "models", "arm7_mesh.xml"), "w") as f:
    f.write(arm_xml())
  with open(os.path.join(ROOT, "models", "scene_mesh_clutter.xml"), "w") as f:
    f.write(SCENE.format(rock=" ".join(f"{x:.5f}" for x in rock().ravel())))


if __name__ == "__main__":
  main()
