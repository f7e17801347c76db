"""The torque margin along one stop, per joint: the figure a safety engineer signs off;
and the map of the a_max the motors can make (:func:`plot_amax_map`).

One panel per robot joint: the certified torque enclosure of every box of the
stop (shaded), the torques at the control samples (MJX, line), and the
actuators' range (dashed); the title states the smallest certified margin.
Units on every axis, one legend outside the panels (house style of
``jaxsafe.plotting``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from jaxsafe.asb import torque as asb_torque
from jaxsafe.asb.check import stop_horizon_steps
from jaxsafe.scene.pairs import SLIDE

__all__ = ["plot_stop_torques", "plot_amax_map"]


def plot_stop_torques(scene, limits, torque_limits, q, qdot, dt, alpha=1.0, *,
                      num_steps: int | None = None, steps_per_box: int = 1,
                      title: str | None = None):
  """Figure of the torques along the maximum-deceleration stop (32) from ``(q, qdot)`` (n,).

  The stop must last at most ``num_steps`` (default :func:`stop_horizon_steps`);
  the verdict in the title is the enclosure's (``torque_check`` adds the start checks).

  Returns:
    the matplotlib Figure (one panel per joint).
  """
  if num_steps is None:
    num_steps = stop_horizon_steps(limits, dt, alpha)
  q = jnp.asarray(q, limits.dtype)[None]
  qdot = jnp.asarray(qdot, limits.dtype)[None]
  bounds = jax.jit(functools.partial(asb_torque.stop_torque_bounds, scene, limits, dt=dt,
                                     alpha=alpha, num_steps=num_steps,
                                     steps_per_box=steps_per_box))
  lo, hi, t0 = (np.asarray(x) for x in bounds(q[0], qdot[0]))
  samples = jax.jit(functools.partial(asb_torque.stop_torques, scene, limits, dt=dt,
                                      alpha=alpha, num_steps=num_steps))
  tau, ts = samples(q, qdot)
  tau, ts = np.asarray(tau[0]), np.asarray(ts)
  tmin, tmax = np.asarray(torque_limits.tau_min), np.asarray(torque_limits.tau_max)
  margin = np.asarray(asb_torque.box_margins(lo, hi, torque_limits)).min(axis=0)
  n = scene.n
  ncols = min(n, 3)
  nrows = -(-n // ncols)
  fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.2 * nrows + 0.8),
                           constrained_layout=True, squeeze=False)
  box_t = np.concatenate([t0, [t0[-1] + steps_per_box * dt]])
  types = scene.mj_model.jnt_type[scene.joint_ids]
  for j in range(n):
    ax = axes.flat[j]
    unit = "N" if types[j] == SLIDE else "N m"
    ax.stairs(hi[:, j], box_t, baseline=lo[:, j], fill=True, color="#9ecae1", alpha=0.8)
    ax.plot(ts, tau[:, j], color="#08519c", lw=1.2)
    ax.axhline(tmax[j], color="#d62728", ls="--", lw=1)
    ax.axhline(tmin[j], color="#d62728", ls="--", lw=1)
    ax.set_title(f"{scene.joint_names[j]}: margin ≥ {margin[j]:.4g} {unit}", fontsize=9)
    ax.set_xlabel("time along the stop [s]")
    ax.set_ylabel(f"joint torque [{unit}]")
  for ax in list(axes.flat)[n:]:
    ax.set_visible(False)
  verdict = "certified feasible" if bool(np.all(margin >= 0)) else "NOT certified feasible"
  fig.suptitle(title or f"Torques along the stop (32), alpha = {alpha:g}, dt = {dt * 1e3:g} ms: "
               f"{verdict}")
  handles = [Patch(color="#9ecae1", label="certified enclosure over each period's box of states"),
             Line2D([], [], color="#08519c", label="torque at the control samples (mjx.inverse)"),
             Line2D([], [], color="#d62728", ls="--", label="actuators' range [tau_min, tau_max]")]
  fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
  return fig


def _accel_unit(scene, j):
  return "m/s²" if scene.mj_model.jnt_type[scene.joint_ids[j]] == SLIDE else "rad/s²"


def plot_amax_map(scene, result, joint=None, title: str | None = None):
  """The torque-feasible a_max over a region (:mod:`jaxsafe.sweep.torque`), declared marked.

  A 2-D slice: the colour is ``scale x declared a_max`` of ``joint`` (default:
  the slice's first swept joint) [rad/s² or m/s²]; every joint's a_max scales by
  the same factor. The black contour is where it equals the declared a_max
  (the black mark on the colour bar): below it the declared value is not
  certified executable. Grey: states outside the joint limits (not in the
  region); hatched: no certified scale (not even the bracket's low end). States
  (no slice): a histogram of the scale. A table gives the declared and the
  region's a_max per joint.

  Returns:
    the matplotlib Figure.
  """
  from matplotlib.colors import ListedColormap
  names = scene.joint_names
  c = result.cells
  scale = np.asarray(c.scale, float)
  inr = np.asarray(c.in_region, bool)
  fig, (ax, tab) = plt.subplots(1, 2, figsize=(12, 6.2), constrained_layout=True,
                                gridspec_kw=dict(width_ratios=(2.2, 1)))
  handles = []
  if result.slice is not None and scale.ndim == 2:
    if joint is None:
      joint = int(np.flatnonzero(np.any(result.slice.directions[:, :scene.n] != 0, axis=0)
                                 | np.any(result.slice.directions[:, scene.n:] != 0, axis=0))[0])
    j = names.index(joint) if isinstance(joint, str) else int(joint)
    unit = _accel_unit(scene, j)
    a_decl = float(result.declared_a_max[j])
    x, y = result.axes
    accel = np.where(inr & (scale > 0), scale * a_decl, np.nan)
    mesh = ax.pcolormesh(x, y, accel.T, shading="nearest", cmap="viridis",
                         vmin=result.low * a_decl, vmax=result.high * a_decl)
    bar = fig.colorbar(mesh, ax=ax, pad=0.01)
    bar.set_label(f"largest torque-feasible a_max of {names[j]} [{unit}]\n"
                  "(all joints scaled together from the declared values)")
    bar.ax.axhline(a_decl, color="k", lw=2)
    ax.pcolormesh(x, y, np.where(~inr, 1.0, np.nan).T, shading="nearest",
                  cmap=ListedColormap(["#d9d9d9"]), vmin=0, vmax=1)
    low_bad = inr & (scale <= 0)
    if low_bad.any():
      ax.pcolor(*np.meshgrid(x, y, indexing="ij"), np.where(low_bad, 1.0, np.nan),
                shading="nearest",
                hatch="xx", cmap=ListedColormap(["#ffffff"]), edgecolor="#d62728",
                vmin=0, vmax=1)
    if np.any(inr & (scale > 0) & (scale < 1)) and np.any(inr & (scale >= 1)):
      ax.contour(x, y, np.where(inr, scale, np.nan).T, levels=[1.0], colors="k",
                 linewidths=1.8)
    handles = [Line2D([], [], color="k", lw=1.8,
                      label=f"declared a_max = {a_decl:g} {unit} (contour: the map equals it)"),
               Patch(color="#d9d9d9", label="outside the joint limits (not in the region)")]
    if low_bad.any():
      handles.append(Patch(facecolor="white", edgecolor="#d62728", hatch="xx",
                           label=f"no certified scale (not even {result.low:g} x declared)"))
    ax.set_xlabel(result.slice.axis_labels[0])
    ax.set_ylabel(result.slice.axis_labels[1])
    ax.set_title(result.slice.description, fontsize=9)
  else:
    vals = scale[inr]
    ax.hist(vals[vals > 0], bins=30, color="#6baed6", edgecolor="white",
            label="states feasible at some scale")
    ax.axvline(1.0, color="k", lw=1.8, label="declared a_max (scale 1)")
    if result.region_scale_feasible_states is not None:
      ax.axvline(result.region_scale_feasible_states, color="#d62728", ls="--", lw=1.5,
                 label="scale verified for every feasible state")
    ax.set_xlabel("largest torque-feasible a_max / declared a_max (all joints together) [1]")
    ax.set_ylabel("states [count]")
    handles = ax.get_legend_handles_labels()[0]
    if np.any(inr & (scale <= 0)):
      handles.append(Patch(color="#d62728", label=f"{int(np.sum(inr & (scale <= 0)))} states "
                           f"with no certified scale (not even {result.low:g} x declared)"))
  ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2,
            fontsize=8, frameon=False)
  # the table: per joint, declared and region a_max
  tab.axis("off")
  rows = [[names[k], f"{result.declared_a_max[k]:g}",
           "none" if result.region_a_max is None else f"{result.region_a_max[k]:.3g}",
           _accel_unit(scene, k), str(int(result.binding_joint_counts[k]))]
          for k in range(scene.n)]
  t = tab.table(cellText=rows, colLabels=["joint", "declared\na_max", "region\na_max", "unit",
                                          "states binding\nat declared"], loc="upper center")
  t.auto_set_font_size(False)
  t.set_fontsize(8)
  t.auto_set_column_width(range(5))
  t.scale(1.0, 1.6)
  for (r, _), cell in t.get_celld().items():
    if r == 0:
      cell.set_height(cell.get_height() * 1.8)
  frac = result.declared_infeasible_fraction
  region = ("no a_max is certified for every state (some state has no certified scale, "
            f"not even {result.low:g} x declared)" if result.region_scale is None
            else f"a_max x {result.region_scale:.3g} is certified for every state")
  tab.text(0.0, 0.25, f"{result.states} states in the region\n"
           f"declared a_max not certified executable: {result.declared_infeasible} "
           f"({100 * frac:.1f} %)\n{region}\n(certified at the sampled states, not between)",
           fontsize=8, va="top", transform=tab.transAxes, wrap=True)
  fig.suptitle(title or "What a_max may a user declare? The largest constant deceleration "
               "whose stop (32) the motors can make")
  return fig
