"""The torque margin along one stop, per joint: the figure a safety engineer signs off.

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

__all__ = ["plot_stop_torques"]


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
