"""Figures of arm-wide IVS maps (:func:`jaxsafe.sweep.arm.sweep_arm`), read at a glance,
and an offscreen picture of the arm in its scene at one cell."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import matplotlib.pyplot as plt
import mujoco
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from jaxsafe.sweep.arm import ArmSweepResult
from jaxsafe.sweep.arm.boundaries import region_contours
from jaxsafe.sweep.arm.labels import ArmRegion, arm_label_text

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
  with_asb2 = bool(np.any(result.asb2_reason >= 0))
  handles = [Patch(color=ARM_REGION_COLORS[r],
                   label=f"{arm_label_text(r, with_asb2)}: "
                         f"{100 * np.sum(result.label == r) / total:.1f} %")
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


# Run in a child process: a GL backend that cannot start may abort its process.
# Arguments: model.mjb / qpos.npy folder, PNG path, width, height, azimuth, elevation, title.
_RENDER_SCRIPT = """
import sys
import numpy as np
import mujoco
folder, path, width, height, azimuth, elevation, title = sys.argv[1:8]
try:
    m = mujoco.MjModel.from_binary_path(folder + "/model.mjb")
    d = mujoco.MjData(m)
    d.qpos[:] = np.load(folder + "/qpos.npy")
    mujoco.mj_kinematics(m, d)
    # the camera frames the robot: its geoms' centre, back by three times their spread
    robot = np.load(folder + "/robot_geoms.npy")
    centre = d.geom_xpos[robot].mean(axis=0)
    spread = np.max(np.linalg.norm(d.geom_xpos[robot] - centre, axis=1) + m.geom_rbound[robot])
    width = min(int(width), int(m.vis.global_.offwidth))
    height = min(int(height), int(m.vis.global_.offheight))
    renderer = mujoco.Renderer(m, height, width)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = centre
    camera.distance = 3.0 * max(spread, 0.3)
    camera.azimuth, camera.elevation = float(azimuth), float(elevation)
    renderer.update_scene(d, camera=camera)
    image = renderer.render()
    renderer.close()
except Exception as e:
    first = (str(e).strip().splitlines() or [""])[0]
    print("jaxsafe-render-error:", f"{type(e).__name__}: {first}", file=sys.stderr, flush=True)
    sys.exit(3)
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
if not title:
    plt.imsave(path, image)
else:
    fig, ax = plt.subplots(figsize=(width / 100, height / 100 + 0.6), dpi=100,
                           constrained_layout=True)
    ax.imshow(image)
    ax.set_axis_off()
    ax.set_title(title, fontsize=8)
    fig.savefig(path)
"""


def render_arm_state(scene, q, path, *, title: str | None = None, width: int = 640,
                     height: int = 480, azimuth: float = -90.0, elevation: float = -15.0,
                     timeout: float = 120.0) -> str | None:
  """Renders the arm at joint positions ``q`` in its scene to a PNG (offscreen MuJoCo).

  ``mujoco.Renderer`` runs in a child process on MuJoCo's GL backend
  (``MUJOCO_GL``: glfw, egl or osmesa; EGL when it is not set and there is no
  display). Where no OpenGL context can be made nothing is written and the
  reason is returned instead: callers report it and go on.

  Args:
    scene: the :class:`jaxsafe.scene.Scene`.
    q: (n,) robot joint positions [rad] (the other qpos at the model's qpos0).
    path: the PNG file to write.
    title: written above the image (e.g. the cell's e-state and label).
    width, height: image size [px] (at most the model's offscreen buffer).
    azimuth, elevation: free camera angles [deg], looking at the robot's centre.
    timeout: seconds the child may take.

  Returns:
    None when the image was written, else a one-line reason.
  """
  m = scene.mj_model
  qpos = np.array(m.qpos0, float)
  qpos[scene.qpos_adr] = np.asarray(q, float)
  path = os.path.abspath(path)
  os.makedirs(os.path.dirname(path), exist_ok=True)
  env = dict(os.environ)
  if not env.get("MUJOCO_GL") and not env.get("DISPLAY"):
    env["MUJOCO_GL"] = "egl"
  backend = env.get("MUJOCO_GL") or "glfw"
  with tempfile.TemporaryDirectory() as folder:
    mujoco.mj_saveModel(m, os.path.join(folder, "model.mjb"), None)
    np.save(os.path.join(folder, "qpos.npy"), qpos)
    np.save(os.path.join(folder, "robot_geoms.npy"), np.asarray(scene.robot_geoms))
    try:
      proc = subprocess.run(
          [sys.executable, "-c", _RENDER_SCRIPT, folder, path, str(int(width)), str(int(height)),
           str(azimuth), str(elevation), title or ""],
          env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
      return f"offscreen rendering unavailable (MUJOCO_GL={backend}: no image in {timeout:g} s)"
  if proc.returncode == 0 and os.path.exists(path):
    return None
  lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
  marked = [ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("jaxsafe-render-error:")]
  why = (marked or lines or [f"exit code {proc.returncode}"])[-1]
  return f"offscreen rendering unavailable (MUJOCO_GL={backend}: {why})"
