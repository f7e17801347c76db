"""Figures a person reads at a glance: 1-joint IVS maps and summaries of ASB verdicts.

Every figure states its units, explains every category it draws in a legend
placed outside the data, and puts one title over all its panels.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from jaxsafe.asb import REASON_NAMES, AsbResult, Reason, reason_counts
from jaxsafe.sweep import LABEL_NAMES, Boundaries, Region, SweepResult

__all__ = ["plot_sweep", "plot_sweep_figure", "plot_boundary_gap", "plot_asb_summary",
           "region_counts_text", "REGION_COLORS", "REASON_COLORS", "REASON_TEXT"]

# Indexed by Region: VS, IVS, viable.
REGION_COLORS = ("#d9534f", "#f0ad4e", "#5cb85c")
REGION_TEXT = ("VS: violates a limit now (10)-(13)",
               "IVS: violation inevitable, even the maximum deceleration (32) overshoots",
               "viable: the maximum-deceleration stop stays inside the limits")

# The two IVS boundaries: solid black (discrete, exact) and dotted blue (continuous).
_DISCRETE_STYLE = dict(color="k", ls="-", lw=1.5)
_CONTINUOUS_STYLE = dict(color="#1f5bd6", ls=(0, (1.5, 1.5)), lw=1.8)
_COMPATIBLE_STYLE = dict(colors="w", linewidths=1.3, linestyles="dashdot")

# Indexed by Reason. Safe is green, definite violations warm, undecidable grey.
REASON_COLORS = ("#2ca02c", "#000000", "#8c564b", "#8c564b", "#7b2cbf", "#ff7f0e",
                 "#d62728", "#7f7f7f", "#17becf", "#000000", "#e377c2")
REASON_TEXT = (
    "certified clear of e_c and inside the joint limits until rest",
    "not safe: non-finite or invalid input",
    "not safe: starts outside the position limits",
    "not safe: starts outside the velocity limits",
    "not safe: already closer than e_c at t = 0",
    "not safe: a joint leaves its position limits during the stop",
    "not safe: closer than e_c during the stop",
    "not safe (undecided): the distance-evaluation budget ran out before the whole stop "
    "was certified",
    "not safe: the stop lasts longer than the sampled horizon",
    "not safe: a distance was not finite",
    "not safe: the stop needs more torque than the actuators' range (not certified inside it)",
)


# ------------------------------------------------------------------ IVS maps
def region_counts_text(result: SweepResult) -> str:
  """One line of region counts, e.g. ``"VS: 120 (3.0 %), IVS: ..."``."""
  counts = result.counts()
  total = result.label.size
  return ", ".join(f"{n}: {counts[n]} ({100 * counts[n] / total:.1f} %)"
                   for n in LABEL_NAMES)


def _boundary_gap(boundaries: Boundaries):
  """(v, gap) with gap = |discrete - continuous| boundary position [rad], both sides."""
  gap = np.fmax(np.abs(boundaries.discrete_upper - boundaries.continuous_upper),
                np.abs(boundaries.discrete_lower - boundaries.continuous_lower))
  return boundaries.v, gap


def _gap_note(result: SweepResult, boundaries: Boundaries) -> str:
  v, gap = _boundary_gap(boundaries)
  inside = (v >= result.v[0]) & (v <= result.v[-1]) & np.isfinite(gap)
  if not inside.any():
    return ""
  i = np.flatnonzero(inside)[np.argmax(gap[inside])]
  step = abs(result.q[1] - result.q[0]) if result.q.size > 1 else np.nan
  return (f"boundary gap = |q̇| dt / 2: at most {gap[i] * 1e3:.2g} mrad "
          f"(|q̇| = {abs(v[i]):.3g} rad/s); grid step in q: {step * 1e3:.2g} mrad")


def _draw_map(ax, result: SweepResult, boundaries, show_naive, show_compatible):
  """Regions, overlays and boundaries on ``ax``; returns the legend handles."""
  extent = (result.q[0], result.q[-1], result.v[0], result.v[-1])
  ax.imshow(result.label.T, origin="lower", extent=_cell_extent(result), aspect="auto",
            cmap=ListedColormap(REGION_COLORS), vmin=-0.5, vmax=2.5,
            interpolation="nearest")
  counts = result.counts()
  handles = [Patch(color=c, label=f"{t} [{counts[n]} cells]")
             for c, t, n in zip(REGION_COLORS, REGION_TEXT, LABEL_NAMES)]
  naive = np.asarray(result.naive_infeasible, bool)
  if show_naive:
    # every VS cell is naive-infeasible too; hatch only the others, the news
    naive_safe = naive & (result.label != Region.VS)
    if naive_safe.any():
      ax.contourf(result.q, result.v, naive_safe.T.astype(float), levels=[0.5, 1.5],
                  colors="none", hatches=["////"])
      # a legend entry only for a hatch that is drawn
      handles.append(Patch(facecolor="none", edgecolor="k", hatch="////", label=(
          f"naive F_P ∩ F_V ∩ F_A empty (25), hatched outside VS: {int(naive_safe.sum())} "
          f"cells ({int(naive.sum())} in all)")))
  admissible = np.asarray(result.compatible_admissible, bool)
  if show_compatible and admissible.any() and not admissible.all():
    ax.contour(result.q, result.v, admissible.T.astype(float), levels=[0.5],
               **_COMPATIBLE_STYLE)
    handles.append(Line2D([], [], color="#999999", ls="-.", lw=1.3, label=(
        f"(white) edge of the velocities the compatible F_P' (26)-(29) admits: "
        f"{int(admissible.sum())} cells, {int((admissible & (result.label == Region.IVS)).sum())} of them IVS")))
  if boundaries is not None:
    for key, style, label in (
        ("discrete", _DISCRETE_STYLE, "discrete IVS boundary (exact): the stop (32) ends at the limit"),
        ("continuous", _CONTINUOUS_STYLE, "continuous IVS boundary: q_lim − q = q̇² / (2 |a|)")):
      _plot_boundary(ax, result, boundaries, key, style)
      handles.append(Line2D([], [], label=label, **style))
  ax.set_xlim(extent[0], extent[1])
  ax.set_ylim(extent[2], extent[3])
  ax.set_xlabel("joint position q [rad]")
  ax.set_ylabel("joint velocity q̇ [rad/s]")
  return handles


def _cell_extent(result: SweepResult):
  """imshow extent with each cell centred on its grid point."""
  dq = (result.q[-1] - result.q[0]) / max(result.q.size - 1, 1)
  dv = (result.v[-1] - result.v[0]) / max(result.v.size - 1, 1)
  return (result.q[0] - dq / 2, result.q[-1] + dq / 2, result.v[0] - dv / 2, result.v[-1] + dv / 2)


def _plot_boundary(ax, result, boundaries, key, style):
  inside = (boundaries.v >= result.v[0]) & (boundaries.v <= result.v[-1])
  v = np.where(inside, boundaries.v, np.nan)
  for side in ("upper", "lower"):
    ax.plot(getattr(boundaries, f"{key}_{side}"), v, **style)


def _zoom_inset(ax, result: SweepResult, boundaries: Boundaries):
  """An inset magnifying the upper boundaries at 3/4 of the top velocity."""
  v, gap = _boundary_gap(boundaries)
  top = min(result.v[-1], np.nanmax(np.where(np.isfinite(boundaries.discrete_upper), v, np.nan)))
  v0 = 0.75 * top
  if not (np.isfinite(v0) and v0 > 0):
    return
  q0 = float(np.interp(v0, v, np.nan_to_num(boundaries.discrete_upper)))
  g = float(np.interp(v0, v, np.nan_to_num(gap)))
  dq = abs(result.q[1] - result.q[0])
  dv = abs(result.v[1] - result.v[0])
  half_q = max(4 * g, 1.5 * dq)
  half_v = max(2.5 * dv, 0.02 * (result.v[-1] - result.v[0]))
  inset = ax.inset_axes([0.07, 0.52, 0.34, 0.36])
  _draw_map(inset, result, boundaries, show_naive=False, show_compatible=True)
  inset.set_xlim(q0 - half_q, q0 + half_q)
  inset.set_ylim(v0 - half_v, v0 + half_v)
  inset.set_xlabel("")
  inset.set_ylabel("")
  inset.tick_params(labelsize=7)
  inset.xaxis.set_major_locator(MaxNLocator(3))   # readable ticks in a narrow inset
  inset.yaxis.set_major_locator(MaxNLocator(4))
  inset.set_title(f"zoom: boundaries {g * 1e3:.2g} mrad = |q̇| dt / 2 apart", fontsize=8,
                  backgroundcolor="w")
  ax.indicate_inset_zoom(inset, edgecolor="k", alpha=0.8)


def plot_sweep(result: SweepResult, boundaries: Boundaries | None = None,
               ax=None, title: str | None = None, show_naive: bool = True,
               show_compatible: bool = True, zoom: bool = True, legend: bool = True):
  """Draws a 1-joint e-state map: regions, boundaries and the naive/compatible overlays.

  Args:
    result: a :class:`jaxsafe.sweep.SweepResult`.
    boundaries: optional :class:`jaxsafe.sweep.Boundaries` to overlay (the
      discrete one solid black, the continuous one dotted blue).
    ax: matplotlib axes (a new figure when None).
    title: axes title.
    show_naive: hatch the cells where naive F_P, F_V, F_A are incompatible (25).
    show_compatible: outline the velocities the compatible bound F_P' admits.
    zoom: with boundaries, an inset magnifying them (they lie |q̇| dt / 2 apart).
    legend: a legend below the axes, every category explained.

  Returns:
    The matplotlib axes.
  """
  if ax is None:
    _, ax = plt.subplots(figsize=(9, 8), constrained_layout=True)
  handles = _draw_map(ax, result, boundaries, show_naive, show_compatible)
  if boundaries is not None and zoom and result.q.size > 1 and result.v.size > 1:
    _zoom_inset(ax, result, boundaries)
    note = _gap_note(result, boundaries)
    if note:
      handles.append(Patch(color="none", label=note))
  if title:
    ax.set_title(title)
  if legend:
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.1), ncol=1,
              fontsize=8, frameon=False, borderaxespad=0.0)
  return ax


def plot_boundary_gap(boundaries: Boundaries, dt: float | None = None, ax=None,
                      grid_step: float | None = None):
  """Draws discrete minus continuous IVS boundary position against the velocity.

  The discrete stop (32) travels |q̇| dt / 2 less than the continuous
  q̇² / (2 |a|), so its boundary lies that much nearer the limit.

  Args:
    boundaries: :class:`jaxsafe.sweep.Boundaries`.
    dt: control period [s]; draws the reference line |q̇| dt / 2 when given.
    ax: matplotlib axes (a new figure when None).
    grid_step: a sweep's position step [rad], named in the legend for comparison.

  Returns:
    The matplotlib axes.
  """
  if ax is None:
    _, ax = plt.subplots(figsize=(5, 4), constrained_layout=True)
  v = boundaries.v
  up = (boundaries.discrete_upper - boundaries.continuous_upper) * 1e3
  down = (boundaries.continuous_lower - boundaries.discrete_lower) * 1e3
  ax.plot(v, up, color="k", lw=3.0, label="q̇ > 0, upper limit")
  ax.plot(v, down, color="#d62728", lw=3.0, label="q̇ < 0, lower limit")
  if dt is not None:
    # drawn over the computed gaps: they coincide
    ax.plot(v, np.abs(v) * dt / 2 * 1e3, color="gold", ls="--", lw=1.2,
            label=f"|q̇| dt / 2 (dt = {dt * 1e3:g} ms)")
  if grid_step is not None:
    ax.plot([], [], color="none", label=f"(grid step in q: {grid_step * 1e3:.3g} mrad)")
  ax.set_xlabel("joint velocity q̇ [rad/s]")
  ax.set_ylabel("discrete boundary nearer the limit\nthan the continuous one by [mrad]")
  ax.set_ylim(bottom=0)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.15), frameon=False,
            borderaxespad=0.0)
  return ax


def plot_sweep_figure(result: SweepResult, boundaries: Boundaries, dt: float,
                      title: str | None = None):
  """The map with its zoom (left) and the boundary gap (right), one title over both.

  Args:
    result: a :class:`jaxsafe.sweep.SweepResult`.
    boundaries: :class:`jaxsafe.sweep.Boundaries` (same limits and dt).
    dt: control period [s].
    title: figure title (default: the region counts).

  Returns:
    The matplotlib figure.
  """
  fig, (ax, ax_gap) = plt.subplots(1, 2, figsize=(14, 8), constrained_layout=True,
                                   width_ratios=(2.1, 1))
  plot_sweep(result, boundaries, ax=ax)
  ax.set_title("(a) e-state map", fontsize=10)
  step = abs(result.q[1] - result.q[0]) if result.q.size > 1 else None
  plot_boundary_gap(boundaries, dt, ax=ax_gap, grid_step=step)
  ax_gap.set_title("(b) discrete vs continuous IVS boundary", fontsize=10)
  fig.suptitle(title or region_counts_text(result))
  return fig


# --------------------------------------------------------------- ASB summary
def _pair_label(scene, pair: int) -> str:
  if scene is None:
    return f"pair {pair}"
  a, b = scene.pair_names(pair)
  return f"{a}–{b}"


def plot_asb_summary(result: AsbResult, clearance: float, title: str | None = None,
                     show_stop_time: bool = True, scene=None, zoom_mm: float = 12.0):
  """ASB verdicts of a batch: the smallest margin to the clearance along each stop, by verdict.

  The margin of a pair is its distance minus its own clearance (e_c for a
  robot-environment pair, ``scene.self_clearance`` for a robot-robot pair):
  ``AsbResult.min_margin``, >= 0 for every safe stop. (Plotting distances
  against e_c instead would put safe stops whose closest pair is a self pair
  below the e_c line.) Panels: (a) histogram of the smallest margin along
  each stop; with ``show_stop_time`` also (b) that margin against the stop
  duration and (c) a zoom on 0 ± ``zoom_mm``, where collisions and undecided
  stops lie. A value shared by many stops (a pair whose distance does not
  change, e.g. a turret above the floor) is annotated with its pair.

  Args:
    result: a batched :class:`jaxsafe.asb.AsbResult` (its ``min_margin``
      [m], ``reason``, ``min_margin_pair`` and ``stop_time`` [s]).
    clearance: the clearance e_c [m] of the environment pairs (legend).
    title: figure title, over all panels.
    show_stop_time: add panels (b) and (c).
    scene: the :class:`~jaxsafe.scene.Scene`, for pair names and the self
      clearance (optional).
    zoom_mm: half height of panel (c) [mm].

  Returns:
    The matplotlib figure.
  """
  margin = np.asarray(result.min_margin, np.float64)
  reason = np.asarray(result.reason)
  counts = reason_counts(result)
  finite = np.isfinite(margin)
  present = [r for r, name in enumerate(REASON_NAMES) if name in counts]
  drawn = [r for r in present if ((reason == r) & finite).any()]
  ncols = 3 if show_stop_time else 1
  fig, axes = plt.subplots(1, ncols, figsize=(6.0 * ncols if ncols > 1 else 7.5, 5.6),
                           constrained_layout=True, squeeze=False)
  axes = axes[0]
  ax = axes[0]
  lo = np.min(margin[finite]) if finite.any() else -0.1
  hi = np.max(margin[finite]) if finite.any() else 1.0
  bins = np.linspace(min(lo, -clearance * 0.5), max(hi, clearance * 0.5) * 1.001, 61)
  ax.axvline(0.0, color="k", ls="--", lw=1.0, zorder=0)
  if drawn:
    ax.hist([margin[(reason == r) & finite] for r in drawn], bins=bins, stacked=True,
            color=[REASON_COLORS[r] for r in drawn], zorder=2)
  _annotate_repeated_value(ax, result, finite, scene)
  ax.set_xlabel("smallest margin along the stop: distance − clearance [m]")
  ax.set_ylabel("stops (candidates)")
  ax.set_title("(a) smallest margin of each stop", fontsize=10)
  if show_stop_time:
    stop_time = np.asarray(result.stop_time, np.float64)
    ax_b, ax_c = axes[1], axes[2]
    margin_mm = margin * 1e3
    for r in drawn:
      sel = (reason == r) & finite
      # violations and undecided stops on top: they are what the reader looks for
      z = 2 if r == Reason.SAFE else 3
      ax_b.scatter(stop_time[sel], margin[sel], s=8, color=REASON_COLORS[r], zorder=z)
      near = sel & (np.abs(margin_mm) <= zoom_mm)
      ax_c.scatter(stop_time[near], margin_mm[near], s=14, color=REASON_COLORS[r], zorder=z,
                   edgecolors="w", linewidths=0.3)
    ax_b.axhline(0.0, color="k", ls="--", lw=1.0, zorder=0)
    ax_b.axhspan(-zoom_mm * 1e-3, zoom_mm * 1e-3, color="#dddddd", zorder=0)
    ax_b.set_xlabel("stop duration until rest [s]")
    ax_b.set_ylabel("smallest margin along the stop [m]")
    ax_b.set_title(f"(b) against the stop duration (grey band: zoomed in (c))", fontsize=10)
    ax_c.axhline(0.0, color="k", ls="--", lw=1.0, zorder=0)
    ax_c.axhspan(-zoom_mm, 0.0, color="#f6d5d5", zorder=0)
    ax_c.set_ylim(-zoom_mm, zoom_mm)
    ax_c.set_xlim(ax_b.get_xlim())
    ax_c.set_xlabel("stop duration until rest [s]")
    ax_c.set_ylabel("smallest margin [mm]")
    ax_c.set_title(f"(c) zoom: margin within ±{zoom_mm:g} mm (red: inside the clearance)",
                   fontsize=10)
  handles = [Patch(color=REASON_COLORS[r], label=f"{REASON_NAMES[r]} ({counts[REASON_NAMES[r]]}): "
                   f"{REASON_TEXT[r]}") for r in drawn]
  self_text = ""
  if scene is not None and np.any(scene.pair_is_self):
    self_text = f"; robot-robot pairs: self clearance {scene.self_clearance:g} m"
  handles.append(Line2D([], [], color="k", ls="--", lw=1.0,
                        label=f"margin 0: distance = clearance (e_c = {clearance:g} m{self_text})"))
  undrawn = [r for r in present if r not in drawn]
  if undrawn:
    handles.append(Patch(color="none", label="not drawn (no finite distance: rejected start "
                         "or no pairs): " + ", ".join(
        f"{REASON_NAMES[r]} ({counts[REASON_NAMES[r]]}): {REASON_TEXT[r]}" for r in undrawn)))
  fig.legend(handles=handles, loc="outside lower center", ncol=2 if ncols > 1 else 1,
             fontsize=8, frameon=False)
  total = reason.size
  safe = int((reason == Reason.SAFE).sum())
  fig.suptitle(title or f"maximum-deceleration stops (ASB): {safe} of {total} safe")
  return fig


def _annotate_repeated_value(ax, result: AsbResult, finite, scene, share: float = 0.05):
  """Labels a histogram spike made by stops that share one minimum (same pair, same value)."""
  d = np.asarray(result.min_margin, np.float64)[finite]
  pair = np.asarray(result.min_margin_pair)[finite]
  if d.size == 0:
    return
  values, index, number = np.unique(np.round(d, 9), return_inverse=True, return_counts=True)
  k = int(np.argmax(number))
  if number[k] < max(5, share * d.size):
    return
  pairs = np.unique(pair[index.ravel() == k])
  names = ", ".join(_pair_label(scene, int(p)) for p in pairs[:3])
  ax.annotate(f"{number[k]} stops share one minimum,\n{values[k]:.3g} m, of {names}:\n"
              "a pair whose distance\nthese stops do not change",
              xy=(values[k], ax.get_ylim()[1] * 0.9), xytext=(-10, -4),
              textcoords="offset points", ha="right", va="top", fontsize=8,
              arrowprops=dict(arrowstyle="->", lw=0.8))
