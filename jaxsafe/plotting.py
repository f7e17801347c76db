"""Figures a person reads at a glance: 1-joint IVS maps and summaries of ASB verdicts."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from jaxsafe.asb import REASON_NAMES, AsbResult, Reason, reason_counts
from jaxsafe.sweep import LABEL_NAMES, Boundaries, Region, SweepResult

__all__ = ["plot_sweep", "plot_asb_summary", "REGION_COLORS"]

# Indexed by Region: VS, IVS, viable.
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
  naive = result.naive_infeasible & (result.label != Region.VS)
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
  """One line of region counts, e.g. ``"VS: 120 (3.0 %), IVS: ..."``."""
  counts = result.counts()
  total = result.label.size
  return ", ".join(f"{n}: {counts[n]} ({100 * counts[n] / total:.1f} %)"
                   for n in LABEL_NAMES)


def plot_asb_summary(result: AsbResult, clearance: float, title: str | None = None,
                     show_stop_time: bool = True):
  """ASB verdicts of a batch: minimum clearance along each stop, by verdict.

  Args:
    result: a batched :class:`jaxsafe.asb.AsbResult` (its ``min_distance``
      [m], ``reason`` and ``stop_time`` [s] are drawn as they are).
    clearance: the required clearance e_c [m], drawn as a line.
    title: figure title.
    show_stop_time: add a second panel, minimum distance against stop duration.

  Returns:
    The matplotlib figure.
  """
  min_distance = np.asarray(result.min_distance, np.float64)
  reason = np.asarray(result.reason)
  counts = reason_counts(result)
  ncols = 2 if show_stop_time else 1
  fig, axes = plt.subplots(1, ncols, figsize=(6.5 * ncols, 4.5), constrained_layout=True,
                           squeeze=False)
  ax = axes[0, 0]
  finite = np.isfinite(min_distance)
  lo = np.nanmin(min_distance[finite]) if finite.any() else -0.1
  hi = np.nanmax(min_distance[finite]) if finite.any() else 1.0
  bins = np.linspace(min(lo, 0.0), max(hi, clearance * 1.5), 60)
  present = [r for r, name in enumerate(REASON_NAMES) if name in counts]
  colors = plt.get_cmap("tab10")
  color = lambda r: "#5cb85c" if r == Reason.SAFE else colors(r % 10)
  data = [np.clip(min_distance[(reason == r) & finite], bins[0], bins[-1]) for r in present]
  labels = [f"{REASON_NAMES[r]} ({counts[REASON_NAMES[r]]})" for r in present]
  ax.hist(data, bins=bins, stacked=True, label=labels, color=[color(r) for r in present])
  ax.axvline(clearance, color="k", ls="--", lw=1.2, label=f"clearance e_c = {clearance:g} m")
  ax.set_xlabel("minimum distance along the stop [m]")
  ax.set_ylabel("candidates")
  ax.legend(fontsize=8)
  ax.set_title("maximum-deceleration stops (ASB): verdicts")
  if show_stop_time:
    ax2 = axes[0, 1]
    stop_time = np.asarray(result.stop_time, np.float64)
    for r, lab in zip(present, labels):
      sel = (reason == r) & finite
      ax2.scatter(stop_time[sel], min_distance[sel], s=6, label=lab, color=color(r))
    ax2.axhline(clearance, color="k", ls="--", lw=1.2)
    ax2.set_xlabel("stop duration [s]")
    ax2.set_ylabel("minimum distance along the stop [m]")
    ax2.legend(fontsize=8, markerscale=2)
  if title:
    fig.suptitle(title)
  return fig
