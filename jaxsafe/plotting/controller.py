"""Figures of a closed-loop run (counterparts of Figs. 10, 11 and 13 of the paper)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_run"]


def plot_run(exp, trace, distance, title: str = "", self_distance=None):
  """Joint positions, velocities, accelerations with limits and envelopes; distance.

  Args:
    exp: the :class:`~jaxsafe.paper.experiments.Experiment`.
    trace: its :class:`~jaxsafe.controller.LoopTrace`.
    distance: (T + 1,) distance to the environment at each sample [m]
      (+inf: no environment pair).
    title: figure title.
    self_distance: optional (T + 1,) smallest distance between robot bodies [m].

  Returns:
    the matplotlib figure. Red markers: steps where the ASB took over.
  """
  dt = exp.config.dt
  q, qdot = np.asarray(trace.q), np.asarray(trace.qdot)
  t = np.arange(len(q)) * dt
  acc = np.diff(qdot, axis=0) / dt
  took = np.asarray(trace.info.asb_took_over)
  lim = exp.limits
  lo, hi = (np.asarray(x) for x in lim.controller_position_limits())
  fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
  for j in range(q.shape[1]):
    line, = ax[0].plot(t, q[:, j], label=exp.scene.joint_names[j])
    c = line.get_color()
    ax[0].axhline(np.asarray(lim.q_max)[j], color=c, lw=0.8)
    ax[0].axhline(np.asarray(lim.q_min)[j], color=c, lw=0.8)
    ax[0].axhline(hi[j], color=c, lw=0.8, ls="--")
    ax[0].axhline(lo[j], color=c, lw=0.8, ls="--")
    ax[1].plot(t, qdot[:, j], color=c)
    ax[2].plot(t[1:], acc[:, j], color=c, lw=0.8)
  for k, (name, lo_v, hi_v) in enumerate((("velocity", lim.v_min, lim.v_max),
                                          ("acceleration", lim.a_min, lim.a_max))):
    ax[k + 1].axhline(float(np.max(hi_v)), color="k", lw=0.8, ls=":")
    ax[k + 1].axhline(float(np.min(lo_v)), color="k", lw=0.8, ls=":")
  ax[0].set_ylabel("q [rad]\n(solid: limits, dashed: e_j)")
  ax[0].legend(loc="upper right", fontsize=8)
  ax[1].set_ylabel("qdot [rad/s]")
  ax[2].set_ylabel("qddot [rad/s^2]")
  distance = np.asarray(distance, float)
  shown = [distance] if np.isfinite(distance).any() else []
  if shown:
    ax[3].plot(t, distance, color="k", label="distance to the environment")
  e_c = exp.scene.clearance if exp.config.clearance is None else exp.config.clearance
  if shown:
    ax[3].axhline(e_c, color="r", ls="--", label="e_c")
  if self_distance is not None and np.isfinite(self_distance).any():
    self_distance = np.asarray(self_distance, float)
    shown.append(self_distance)
    ax[3].plot(t, self_distance, color="0.5", lw=0.8, label="distance between robot bodies")
    ax[3].axhline(exp.scene.self_clearance, color="0.5", ls="--", lw=0.8, label="self clearance")
  sat = exp.config.resolved(e_c)
  if sat.uses_smooth_rows:
    ax[3].axhline(sat.influence_distance, color="b", ls=":", label="d_i")
    ax[3].axhline(sat.security_distance, color="g", ls=":", label="d_s")
  if took.any():
    ts = t[1:][took]
    for a in ax[1:3]:
      a.plot(ts, np.zeros_like(ts), "rs", ms=3, label="ASB took over")
    if shown:
      ax[3].plot(ts, np.min(shown, axis=0)[1:][took], "rs", ms=3, label="ASB took over")
  ax[3].set_ylabel("distance [m]")
  ax[3].set_xlabel("t [s]")
  if shown:
    ax[3].set_ylim(min(0.0, float(np.min(shown))), min(1.0, float(np.max(shown)) + 0.05))
  ax[3].legend(loc="upper right", fontsize=8)
  fig.suptitle(title)
  fig.tight_layout()
  return fig
