"""Figures: every category drawn is explained, titles span all panels (synthetic data, no jit)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxsafe.asb import REASON_NAMES, AsbResult, Reason  # noqa: E402
from jaxsafe.limits import JointLimits  # noqa: E402
from jaxsafe.plotting import (REASON_TEXT, plot_asb_summary, plot_sweep,  # noqa: E402
                              plot_sweep_figure)
from jaxsafe.sweep import Region, SweepResult, ivs_boundaries  # noqa: E402


def _sweep(nq=41, nv=31):
  q = np.linspace(-1.2, 1.2, nq)
  v = np.linspace(-1.8, 1.8, nv)
  Q, V = np.meshgrid(q, v, indexing="ij")
  vs = (np.abs(Q) > 1) | (np.abs(V) > 1.5)
  ivs = ~vs & (np.where(V > 0, 1 - Q, Q + 1) < V**2 / 4)
  label = np.where(vs, Region.VS, np.where(ivs, Region.IVS, Region.VIABLE)).astype(np.int8)
  naive = vs.copy()
  naive[nq // 2, nv // 2] = True   # one naive-infeasible cell outside VS (q = 0, q̇ = 0)
  return SweepResult(q, v, label, np.zeros_like(Q), naive, ~ivs & (np.abs(Q) <= 1), 0.0, 0.0)


def _legend_texts(obj):
  legends = obj.legends if hasattr(obj, "legends") else []
  legends = list(legends) + [a.get_legend() for a in getattr(obj, "axes", [])]
  return [t.get_text() for lg in legends if lg is not None for t in lg.get_texts()]


def test_sweep_figure_explains_regions_overlays_and_both_boundaries():
  result = _sweep()
  limits = JointLimits.create(-1.0, 1.0, 1.5, 2.0, names=["joint"])
  bounds = ivs_boundaries(limits, 0.002, np.linspace(-1.8, 1.8, 101))
  fig = plot_sweep_figure(result, bounds, 0.002, title="t")
  texts = " ".join(_legend_texts(fig))
  for word in ("VS", "IVS", "viable", "naive", "compatible", "discrete", "continuous",
               "|q̇| dt / 2"):
    assert word in texts
  assert "hatched outside VS: 1 cells" in texts     # the naive cell outside VS is counted
  assert fig._suptitle.get_text() == "t"
  assert len(fig.axes[0].child_axes) == 1   # the zoom inset
  plt.close(fig)
  # no naive-infeasible cell outside VS: no hatch, so no legend entry for one
  plain = _sweep()._replace(naive_infeasible=_sweep().label == Region.VS)
  fig = plot_sweep_figure(plain, bounds, 0.002, title="t")
  assert "naive" not in " ".join(_legend_texts(fig))
  plt.close(fig)


@pytest.mark.parametrize("grid", [(2, 2), (5, 3)])
def test_plot_sweep_small_grids_and_no_boundaries(grid):
  fig, axes = plt.subplots(1, 2)
  result = _sweep(*grid)
  limits = JointLimits.create(-1.0, 1.0, 1.5, 2.0, names=["joint"])
  plot_sweep(result, None, ax=axes[0], title="a")
  plot_sweep(result, ivs_boundaries(limits, 0.002, np.linspace(-1.8, 1.8, 11)), ax=axes[1])
  fig.canvas.draw()
  plt.close(fig)


def _asb(reasons, d, stop):
  reasons = np.asarray(reasons, np.int32)
  b = reasons.size
  return AsbResult(safe=reasons == 0, reason=reasons, violation_time=np.full(b, np.inf),
                   violation_pair=np.full(b, -1), violation_joint=np.full(b, -1),
                   certified_until=np.zeros(b), min_distance=np.asarray(d, float),
                   min_distance_pair=np.zeros(b, np.int32),
                   min_margin=np.asarray(d, float) - 0.1, min_margin_pair=np.zeros(b, np.int32),
                   stop_time=np.asarray(stop, float),
                   evaluations=np.ones(b, np.int32), undecided_pair=np.full(b, -1, np.int32),
                   undecided_time=np.full(b, np.inf))


def test_asb_summary_explains_every_reason_and_titles_all_panels():
  rng = np.random.default_rng(0)
  reasons = np.array([0] * 30 + [6] * 5 + [7] * 3 + [4] * 4 + [1] * 2)
  d = np.where(reasons == 0, 0.55, 0.1 + rng.uniform(-0.005, 0.005, reasons.size))
  d[reasons == 1] = np.nan
  stop = np.where(reasons == 1, np.nan, rng.uniform(0.5, 1.5, reasons.size))
  fig = plot_asb_summary(_asb(reasons, d, stop), 0.1, title="T")
  texts = " ".join(_legend_texts(fig))
  for r in (0, 6, 7, 4, 1):
    assert REASON_NAMES[r] in texts and REASON_TEXT[r] in texts
  assert "e_c = 0.1 m" in texts
  assert fig._suptitle.get_text() == "T"
  assert all(a.get_legend() is None for a in fig.axes)   # one legend, outside the panels
  # the 30 stops sharing 0.55 m are explained on the histogram
  assert any("30 stops share" in t.get_text() for t in fig.axes[0].texts)
  plt.close(fig)


@pytest.mark.parametrize("case", ["all_invalid", "no_pairs", "one"])
def test_asb_summary_degenerate_batches(case):
  if case == "all_invalid":
    res = _asb([Reason.NON_FINITE_INPUT] * 3, [np.nan] * 3, [np.nan] * 3)
  elif case == "no_pairs":
    res = _asb([0, 0], [np.inf, np.inf], [0.3, 0.4])
  else:
    res = _asb([6], [0.05], [1.0])
  for show in (True, False):
    fig = plot_asb_summary(res, 0.1, show_stop_time=show)
    fig.canvas.draw()
    plt.close(fig)
