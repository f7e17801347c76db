"""Figures of arm-wide IVS maps (:func:`jaxsafe.sweep.arm.sweep_arm`), read at a glance,
and an offscreen picture of the arm in its scene at one cell."""

from __future__ import annotations

import os

import matplotlib.pyplot as plt
import mujoco
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from jaxsafe.sweep.arm import ArmSweepResult
from jaxsafe.sweep.arm_boundaries import region_contours
from jaxsafe.sweep.arm_labels import ARM_LABEL_TEXT, ArmRegion

__all__ = ["plot_arm_map", "render_arm_state", "ARM_REGION_COLORS", "INNER_APPROXIMATION_NOTE"]

# Indexed by ArmRegion: violating now in reds, not certified in oranges / grey,
# certified in greens.
ARM_REGION_COLORS = (
    "#8b1a1a",   # violating position
    "#d9534f",   # violating velocity
    "#6a1b9a",   # violating collision
    "#ad1457",   # violating self-collision
    "#f4a6a6",   # violating envelope
    "#f0ad4e",   # stop leaves the limits (IVS)
    "#e8743b",   # stop collides (not certified)
    "#b0b0b0",   # undecided
    "#5cb85c",   # certified
    "#9fd89f",   # ASB1 only
    "#2e7d32",   # ASB2 only
)

INNER_APPROXIMATION_NOTE = ("with obstacles, 'not certified by the maximum-deceleration stop' "
                            "is an inner approximation of the IVS set, not the set itself")


def plot_arm_map(result: ArmSweepResult, ax=None, title: str | None = None,
                 boundaries: bool = True, note: bool = True):
  """Draws a 2-D arm map: regions coloured and named, borders, fixed e-state in the title.

  Args:
    result: a 2-D :class:`ArmSweepResult`.
    ax: matplotlib axes (a new figure when None).
    title: first title line (default: the slice's description, i.e. the
      fixed part of the e-state).
    boundaries: draw the borders of the certified and violating-now sets.
    note: state under the plot that "not certified" is an inner approximation.

  Returns:
    The matplotlib axes.
  """
  if result.label.ndim != 2:
    raise ValueError(f"plot_arm_map draws 2-D maps, got a {result.label.ndim}-D one")
  if ax is None:
    _, ax = plt.subplots(figsize=(8.5, 7), constrained_layout=True)
  x, y = result.axes
  dx, dy = (x[-1] - x[0]) / max(x.size - 1, 1), (y[-1] - y[0]) / max(y.size - 1, 1)
  extent = (x[0] - dx / 2, x[-1] + dx / 2, y[0] - dy / 2, y[-1] + dy / 2)
  ax.imshow(result.label.T, origin="lower", extent=extent, aspect="auto",
            cmap=ListedColormap(ARM_REGION_COLORS), vmin=-0.5, vmax=len(ArmRegion) - 0.5,
            interpolation="nearest")
  total = result.label.size
  handles = [Patch(color=ARM_REGION_COLORS[r],
                   label=f"{ARM_LABEL_TEXT[r]}: {100 * np.sum(result.label == r) / total:.1f} %")
             for r in ArmRegion if np.any(result.label == r)]
  if boundaries:
    styles = {"certified": dict(color="k", lw=1.6, ls="-"),
              "violating_now": dict(color="k", lw=1.0, ls=":")}
    names = {"certified": "border of the certified set",
             "violating_now": "border of violating now"}
    for name, lines in region_contours(result.axes, result.label).items():
      for line in lines:
        ax.plot(line[:, 0], line[:, 1], **styles[name])
      if lines:
        handles.append(Line2D([], [], label=names[name], **styles[name]))
  ax.set_xlim(extent[0], extent[1])
  ax.set_ylim(extent[2], extent[3])
  ax.set_xlabel(result.slice.axis_labels[0])
  ax.set_ylabel(result.slice.axis_labels[1])
  ax.set_title(title if title is not None else result.slice.description, fontsize=10)
  ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2,
            fontsize=8, frameon=False,
            title=("Note: " + INNER_APPROXIMATION_NOTE) if note else None,
            title_fontsize=7)
  return ax


def render_arm_state(scene, q, path, *, width: int = 640, height: int = 480,
                     azimuth: float = 135.0, elevation: float = -20.0) -> str | None:
  """Renders the arm at joint positions ``q`` in its scene to a PNG (offscreen MuJoCo).

  Needs an OpenGL context for ``mujoco.Renderer`` (``MUJOCO_GL=egl`` or
  ``osmesa`` on a machine without a display). Where none can be made nothing
  is written and the reason is returned instead: callers report it and go on.

  Args:
    scene: the :class:`jaxsafe.scene.Scene`.
    q: (n,) robot joint positions [rad] (the other qpos at the model's qpos0).
    path: the PNG file to write.
    width, height: image size [px] (at most the model's offscreen buffer).
    azimuth, elevation: free camera angles [deg], looking at the model's centre.

  Returns:
    None when the image was written, else a one-line reason.
  """
  m = scene.mj_model
  d = mujoco.MjData(m)
  d.qpos[scene.qpos_adr] = np.asarray(q, float)
  mujoco.mj_kinematics(m, d)
  width = min(int(width), int(m.vis.global_.offwidth))
  height = min(int(height), int(m.vis.global_.offheight))
  try:
    renderer = mujoco.Renderer(m, height, width)
  except Exception as e:  # no OpenGL platform here: every backend fails differently
    first = (str(e).strip().splitlines() or [""])[0]
    return f"offscreen rendering unavailable ({type(e).__name__}: {first})"
  try:
    camera = mujoco.MjvCamera()
    camera.lookat[:] = m.stat.center
    camera.distance = 2.2 * m.stat.extent
    camera.azimuth, camera.elevation = azimuth, elevation
    renderer.update_scene(d, camera=camera)
    image = renderer.render()
  finally:
    renderer.close()
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  plt.imsave(path, image)
  return None
