"""Mesh geoms for the mesh tests: random convex point clouds, OBJ/STL writers, a mesh arm."""

import struct

import numpy as np
from scipy.spatial import ConvexHull


def cloud(rng, count, scale, offset=(0.0, 0.0, 0.0)):
  """``count`` random points (a rounded, skewed blob) of half extents ``scale``."""
  p = rng.normal(size=(count, 3))
  p /= np.linalg.norm(p, axis=1, keepdims=True) ** rng.uniform(0.3, 1.0, (count, 1))
  return p * np.asarray(scale) + np.asarray(offset)


def vertex_attr(points):
  return " ".join(f"{x:.9g}" for x in np.asarray(points).ravel())


def hull_faces(points):
  """Outward-wound triangles of the points' convex hull (for OBJ/STL files)."""
  h = ConvexHull(points)
  faces = []
  for s, eq in zip(h.simplices, h.equations):
    a, b, c = points[s]
    faces.append(s if np.cross(b - a, c - a) @ eq[:3] > 0 else s[::-1])
  return np.asarray(faces)


def write_obj(path, points):
  faces = hull_faces(points)
  with open(path, "w") as f:
    for v in points:
      f.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
    for t in faces:
      f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def write_stl(path, points):
  """Binary STL of the points' hull (STL stores float32 triangle corners)."""
  faces = hull_faces(points)
  with open(path, "wb") as f:
    f.write(b"\0" * 80 + struct.pack("<I", len(faces)))
    for t in faces:
      f.write(struct.pack("<3f", 0, 0, 0))
      for v in points[t]:
        f.write(struct.pack("<3f", *v))
      f.write(b"\0\0")


def mesh_arm_xml(seed=0, links=3, extra=""):
  """A serial arm of ``links`` hinge links drawn as convex meshes (inline vertices), in a
  scene of every supported primitive and a mesh obstacle."""
  rng = np.random.default_rng(seed)
  assets, body = "", ""
  for i in range(links):
    pts = cloud(rng, 14, (0.035, 0.035, 0.16), (0.0, 0.0, 0.16))
    assets += f'<mesh name="link{i}" vertex="{vertex_attr(pts)}"/>'
    axis = ("0 0 1", "0 1 0", "1 0 0", "0 1 0")[i % 4]
    body += (f'<body name="b{i}" pos="0 0 {0.1 if i == 0 else 0.32}">'
             f'<joint name="j{i}" axis="{axis}" range="-2.9 2.9"/>'
             f'<geom name="g{i}" type="mesh" mesh="link{i}"/>')
  body += "</body>" * links
  rock = cloud(rng, 16, (0.08, 0.06, 0.07))
  assets += f'<mesh name="rock" vertex="{vertex_attr(rock)}"/>'
  n = links
  return f"""<mujoco><compiler angle="radian"/><option><flag filterparent="disable"/></option>
  <asset>{assets}</asset>
  <custom><numeric name="jaxsafe/v_max" data="{' '.join(['1.5'] * n)}"/>
    <numeric name="jaxsafe/a_max" data="{' '.join(['4'] * n)}"/></custom>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" pos="0 0 -0.02"/>
    <geom name="post" type="box" size="0.05 0.07 0.3" pos="0.55 0.2 0.3" euler="0 0.3 0.2"/>
    <geom name="drum" type="cylinder" size="0.1 0.2" pos="0.1 -0.6 0.4" euler="0.4 0 0"/>
    <geom name="ball" type="sphere" size="0.08" pos="-0.45 0.35 0.5"/>
    <geom name="egg" type="ellipsoid" size="0.06 0.1 0.08" pos="-0.3 -0.4 0.8"/>
    <geom name="bar" type="capsule" size="0.03" fromto="-0.6 0.5 0.9 0.2 0.6 1.0"/>
    <geom name="rock" type="mesh" mesh="rock" pos="0.35 -0.3 0.9"/>
    {body}{extra}
  </worldbody></mujoco>"""
