"""Random arms and surface samples shared by the motion-bound tests."""

import mujoco
import numpy as np

_ENV = ('<geom name="floor" type="plane" size="0 0 1" pos="0 0 -0.6"/>'
        '<geom name="post" type="box" size="0.05 0.07 0.3" pos="0.5 0.2 0.1" euler="0 0.3 0.2"/>'
        '<geom name="ball" type="sphere" size="0.08" pos="-0.3 0.4 0.3"/>'
        '<geom name="drum" type="cylinder" size="0.1 0.2" pos="0.1 -0.5 0.2" euler="0.4 0 0"/>'
        '<geom name="bar" type="capsule" size="0.03" fromto="-0.5 -0.3 0.6 0.4 0.3 0.7"/>')


def random_arm(rng, links=4):
  """A random tree-free serial arm: hinges with random axes and anchors, a second
  joint (hinge or slide) on some bodies, capsule / sphere / box links."""
  body = ""
  for i in range(links):
    pos = rng.uniform(-0.25, 0.25, size=3) if i else np.zeros(3)
    body += f'<body name="b{i}" pos="{pos[0]} {pos[1]} {pos[2]}">'
    axis, jpos = rng.normal(size=3), rng.uniform(-0.05, 0.05, size=3)
    body += (f'<joint name="j{i}" axis="{axis[0]} {axis[1]} {axis[2]}" '
             f'pos="{jpos[0]} {jpos[1]} {jpos[2]}" range="-3 3"/>')
    if i == 1:  # two joints on one body: a hinge after the first
      a2 = rng.normal(size=3)
      body += f'<joint name="j{i}b" axis="{a2[0]} {a2[1]} {a2[2]}" pos="0.02 0 0" range="-2 2"/>'
    if i == 2:
      a2 = rng.normal(size=3)
      body += f'<joint name="j{i}s" type="slide" axis="{a2[0]} {a2[1]} {a2[2]}" range="-0.2 0.2"/>'
    tip = rng.uniform(-0.35, 0.35, size=3)
    kind = ("capsule", "sphere", "box", "capsule")[i % 4]
    if kind == "capsule":
      body += (f'<geom name="g{i}" type="capsule" size="0.03" '
               f'fromto="0 0 0 {tip[0]} {tip[1]} {tip[2]}"/>')
    elif kind == "sphere":
      body += f'<geom name="g{i}" type="sphere" size="0.05" pos="{tip[0]} {tip[1]} {tip[2]}"/>'
    else:
      body += (f'<geom name="g{i}" type="box" size="0.04 0.03 0.08" '
               f'pos="{tip[0]} {tip[1]} {tip[2]}" euler="0.3 0.2 0.1"/>')
  body += "</body>" * links
  return (f'<mujoco><option><flag filterparent="disable"/></option>'
          f'<worldbody>{_ENV}{body}</worldbody></mujoco>')


def surface_points(m, g, rng, count=48):
  """Points on robot geom g's surface, in its frame."""
  t, size = m.geom_type[g], m.geom_size[g]
  u = rng.normal(size=(count, 3))
  u /= np.linalg.norm(u, axis=1, keepdims=True)
  if t == mujoco.mjtGeom.mjGEOM_SPHERE:
    return size[0] * u
  if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
    z = rng.uniform(-size[1], size[1], count)
    return size[0] * u + np.stack([0 * z, 0 * z, z], 1) * (rng.uniform(size=(count, 1)) < 0.8)
  corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * size
  return np.concatenate([corners, np.clip(u[8:] * 2, -1, 1) * size])
