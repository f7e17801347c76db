"""Figures a person reads at a glance: IVS maps and closed-loop trajectories."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from jaxsafe.sweep import LABEL_NAMES, Boundaries, SweepResult

__all__ = ["plot_sweep", "REGION_COLORS"]

# VS, IVS, viable.
REGION_COLORS = ("#d9534f", "#f0ad4e", "#5cb85c")


def plot_sweep(result: SweepResult, boundaries: Boundaries | None = None,
               ax=None, title: str | None = None, show_naive: bool = True):
  """Draws a 1-joint e-state map: regions, boundaries and the naive-infeasible set.

  Args:
    result: a :class:`jaxsafe.sweep.SweepResult`.
    boundaries: optional :class:`jaxsafe.sweep.Boundaries` to overlay.
    ax: matplotlib axes (a new figure when None).
    title: axes title.
    show_naive: outline the cells where naive F_P, F_V, F_A are incompatible.

  Returns:
    The matplotlib axes.
  """
  if ax is None:
    _, ax = plt.subplots(figsize=(8, 6.5), constrained_layout=True)
  cmap = ListedColormap(REGION_COLORS)
  extent = (result.q[0], result.q[-1], result.v[0], result.v[-1])
  ax.imshow(result.label.T, origin="lower", extent=extent, aspect="auto",
            cmap=cmap, vmin=-0.5, vmax=2.5, interpolation="nearest")
  handles = [Patch(color=c, label=f"{n}") for c, n in zip(REGION_COLORS, (
      "VS: violating now", "IVS: inevitable violation", "viable"))]
  # Where the one-step naive constraints are empty among instant-safe cells
  # (condition (25)): the thin band where naive F_P already fails.
  naive = result.naive_infeasible & (result.label != 0)
  if show_naive and naive.any():
    ax.contourf(result.q, result.v, naive.T.astype(float), levels=[0.5, 1.5],
                colors="none", hatches=["xxxx"])
    handles.append(Patch(facecolor="none", edgecolor="k", hatch="xxxx",
                         label="naive F_P ∩ F_V ∩ F_A empty, (25)"))
  if boundaries is not None:
    inside = (boundaries.v >= result.v[0]) & (boundaries.v <= result.v[-1])
    v = np.where(inside, boundaries.v, np.nan)
    for key, style, label in (
        ("discrete", dict(color="k", ls="-", lw=1.6), "discrete boundary: stop (32) ends at the limit"),
        ("continuous", dict(color="#1f3b9a", ls="--", lw=1.4), "continuous boundary: q_lim − q = ±q̇²/(2|a|)")):
      line, = ax.plot(getattr(boundaries, f"{key}_upper"), v, **style)
      ax.plot(getattr(boundaries, f"{key}_lower"), v, **style)
      line.set_label(label)
      handles.append(line)
  ax.set_xlim(extent[0], extent[1])
  ax.set_ylim(extent[2], extent[3])
  ax.set_xlabel("joint position q [rad]")
  ax.set_ylabel("joint velocity q̇ [rad/s]")
  if title:
    ax.set_title(title)
  ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12),
            ncol=2, fontsize=8, frameon=False)
  return ax


def region_counts_text(result: SweepResult) -> str:
  counts = result.counts()
  total = result.label.size
  return ", ".join(f"{n}: {counts[n]} ({100 * counts[n] / total:.1f} %)"
                   for n in LABEL_NAMES)
